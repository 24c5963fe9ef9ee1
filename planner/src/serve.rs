//! `kinofleet-planner serve`: plans, publishes the schedule over iceoryx2, and stays up
//! answering status requests and path change requests (hot replanning) until interrupted
//! (SIGINT/SIGTERM end it cleanly).
//!
//! Replanning is transactional: a request is answered either with the new schedule (already
//! published, taking over at the stated switch time) or with the reason it was refused, in
//! which case the running schedule continues untouched. Requests that arrive while one is
//! being planned wait in the service and are merged into the next replan (answered alike);
//! if a merged batch fails, each of its requests is retried alone.

use crate::gates::gates;
use crate::replan::measure::{measure_robots, predicted_makespan, replan_finishes_no_later};
use crate::replan::{
    Measured, OrderBudget, PathChange, ReplanError, Replanned, RunningPlan, replan_measured,
};
use crate::schedule::{Plan, PlanConfig, PlanError};
use iceoryx2::port::update_connections::UpdateConnections as _;
use iceoryx2::prelude::*;
use kinofleet_shared::Fleet;
use kinofleet_shared::document::PathSpec;
use kinofleet_shared::ipc::replan::{
    MAX_REASON, REPLAN_ACCEPTED, ReplanResponseMsg, ReplanStage, decode_replan,
};
use kinofleet_shared::ipc::services::{
    executor_status_service, planner_status_service, replan_service, schedule_service,
};
use kinofleet_shared::ipc::zeroed::PublishError;
use kinofleet_shared::ipc::zeroed::publish_in_place;
use kinofleet_shared::ipc::{
    EXECUTOR_FINAL, EXECUTOR_PAUSED, EncodeError, ExecutorStatusMsg, IpcSetupError,
    MAX_TAKEOVER_REFUSALS, MESSAGE_VERSION, PlannerStatusMsg, REFUSAL_GIVEN_UP,
    REFUSAL_NOTHING_TO_REDO, REFUSAL_REPLANNED, REFUSAL_REPLANNING, SCHEDULE_RESETS_CLOCKS,
    ScheduleMsg, ServiceNames, TakeoverRefusalMsg, encode_gates, encode_schedule,
};
use kinofleet_shared::time::{ScheduleClock, monotonic_now_ns};
use std::time::{Duration, Instant};

/// Why serving failed.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// iceoryx2 could not set up a node, service or port.
    #[error("iceoryx2: {0}")]
    Ipc(#[from] IpcSetupError),
    /// An executor under this prefix is running a schedule: publishing a plan from the start
    /// poses would jump every robot back.
    #[error(
        "an executor under this prefix is running schedule {schedule_id} (robots up to {progress:.0} % along their paths); refusing to publish a plan from the start poses while the fleet is mid-path: stop the executor first"
    )]
    FleetMoving {
        /// The running schedule.
        schedule_id: u64,
        /// The furthest robot's progress, percent.
        progress: f32,
    },
    /// The first schedule could not be published (it does not fit a message, or iceoryx2
    /// refused the sample).
    #[error("cannot publish the schedule: {0}")]
    Publish(#[from] PublishError<EncodeError>),
}

/// How long `serve` listens for a running executor's status before it publishes.
const EXECUTOR_STATUS_WAIT: Duration = Duration::from_millis(500);

/// Refuses to start when an executor under `names` reports a running schedule (its status
/// service has a live publisher and its latest status names a schedule and is not final).
fn refuse_if_fleet_moving(
    node: &iceoryx2::node::Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<(), ServeError> {
    let service = executor_status_service(node, names).map_err(IpcSetupError::from)?;
    if service.dynamic_config().number_of_publishers() == 0 {
        return Ok(());
    }
    let subscriber = service
        .subscriber_builder()
        .create()
        .map_err(IpcSetupError::from)?;
    let began = Instant::now();
    while began.elapsed() < EXECUTOR_STATUS_WAIT {
        if let Ok(Some(status)) = subscriber.receive() {
            let running = status.schedule_id != 0 && status.flags & EXECUTOR_FINAL == 0;
            if !running {
                return Ok(());
            }
            let count = (status.robot_count as usize).min(status.progress.len());
            let progress = status.progress[..count]
                .iter()
                .fold(0.0_f32, |m, p| m.max(*p));
            return Err(ServeError::FleetMoving {
                schedule_id: status.schedule_id,
                progress: 100.0 * progress,
            });
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

/// Writes the running plan's schedule and its gates (its crossing order, enforced by the
/// executor on the robots' real progress) into a message.
fn encode_running(
    msg: &mut ScheduleMsg,
    running: &RunningPlan,
    schedule_id: u64,
    start_ns: u64,
    switch_ns: u64,
    resets_clocks: bool,
) -> Result<(), EncodeError> {
    let fleet = &running.fleet;
    encode_schedule(
        msg,
        fleet,
        &running.schedule,
        schedule_id,
        start_ns,
        switch_ns,
    )?;
    if resets_clocks {
        msg.flags |= SCHEDULE_RESETS_CLOCKS;
    }
    encode_gates(msg, &gates(fleet, &running.zones, &running.schedule))
}

/// What `serve` published.
#[derive(Debug, Clone, Copy)]
pub struct Served {
    /// The schedule id.
    pub schedule_id: u64,
    /// Its start on CLOCK_MONOTONIC, ns.
    pub start_ns: u64,
}

/// How `serve` runs.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// From publication to the schedule's start.
    pub start_delay: Duration,
    /// End after this long (`None`: until a termination signal).
    pub exit_after: Option<Duration>,
    /// Schedule seconds per real second, as the executor's `--time-scale` (switch times are
    /// predicted on the executor's clock).
    pub time_scale: f64,
    /// Shortest lead from a request to its switch time.
    pub min_lead: Duration,
    /// Longest local search improving a replan's crossing order (also at most a quarter of
    /// the lead).
    pub improve: Duration,
    /// Replan the remainder from the robots' real states when the delays of the robots under
    /// way (neither held nor lost) spread over this many schedule seconds (`None`: never).
    pub replan_delay: Option<f64>,
}

impl Default for ServeOptions {
    fn default() -> Self {
        ServeOptions {
            start_delay: Duration::from_secs(1),
            exit_after: None,
            time_scale: 1.0,
            min_lead: Duration::from_millis(40),
            improve: Duration::from_millis(10),
            replan_delay: Some(DEFAULT_REPLAN_DELAY),
        }
    }
}

/// Default delay (schedule s) of a robot that starts a replan from the robots' real states.
pub const DEFAULT_REPLAN_DELAY: f64 = 2.0;

/// Margin between the end of planning and the switch, for publication and delivery.
const DELIVERY_MARGIN: Duration = Duration::from_millis(5);
/// Replanning time assumed before the first replan has been measured.
const INITIAL_PLANNING_ESTIMATE: Duration = Duration::from_millis(25);
/// Smallest gap between two switch times.
const SWITCH_GAP_NS: u64 = 20_000_000;

/// Why one replanning attempt failed.
enum AttemptError {
    /// Planning ran out of its budget or missed the switch after planning this long: worth a
    /// longer lead.
    OutOfTime(String, Duration),
    /// The new schedule would finish after the running one is predicted to (a replan for
    /// delay only, [`Server::predicted_makespan`]): not published.
    NoGain(String),
    /// Anything else: refused.
    Other(String),
}

/// Replanning times `serve` remembers for its lead.
const PLANNING_HISTORY: usize = 9;
/// Attempts of one request, each with a longer lead when the one before ran out of time.
const ATTEMPTS: usize = 3;

/// An executor status older than this is not used to predict the robots, ns.
const STATUS_FRESH_NS: u64 = 500_000_000;
/// Shortest schedule time between two replans started by accumulated delay, s.
const DELAY_REPLAN_GAP: f64 = 10.0;
/// Shortest schedule time between two replans started by robots lost or found again, s; it
/// doubles after each that could not be published (a lost robot may block the others for
/// long: no order exists until they move), up to [`LONGEST_LOST_REPLAN_GAP`].
const LOST_REPLAN_GAP: f64 = 1.0;
/// Longest schedule time between two replans started by robots lost or found again, s.
pub const LONGEST_LOST_REPLAN_GAP: f64 = 16.0;
/// How long the executor must report the same robots lost before a replan follows, schedule
/// s: an executor that has just started counts every robot lost until its first report.
const LOST_SETTLE: f64 = 0.5;

/// Schedules `serve` remembers, newest last, to fall back on when the executor refuses one.
const REMEMBERED_SCHEDULES: usize = 8;
/// How often the path changes of a schedule refused at its take-over are planned again from
/// the schedule that kept running.
const TAKEOVER_RETRIES: u32 = 3;

/// A schedule `serve` published.
#[derive(Debug, Clone)]
struct Published {
    id: u64,
    plan: RunningPlan,
    /// The path changes it brought (none: the first schedule, or a re-timing).
    changes: Vec<PathChange>,
    /// How many take-over refusals of these changes it follows.
    retries: u32,
    /// Its switch on CLOCK_MONOTONIC, ns (0: the first schedule).
    switch_ns: u64,
    /// Whether it restarts every robot's clock at its switch ([`SCHEDULE_RESETS_CLOCKS`]).
    resets_clocks: bool,
    /// The robots it plans as lost ([`Measured::Lost`]), a bit per robot as in the
    /// executor's status.
    lost: u64,
}

/// Serving state: the running plan and what replanning learned about its own speed.
struct Server {
    running: RunningPlan,
    /// The schedules published, oldest first, the running one last.
    published: std::collections::VecDeque<Published>,
    /// Path changes of a schedule refused at its take-over, to plan again (with the retries
    /// so far).
    retry: Option<(Vec<PathChange>, u32)>,
    /// The retries of the changes being planned now (0: a request's).
    retrying: u32,
    /// The last schedule the executor reported refusing at its take-over (0: none).
    refused: u64,
    /// Schedules refused at their take-overs since the start.
    takeover_refusals: u64,
    /// The latest of them, oldest first, with what became of their path changes (what the
    /// status reports, so an operator told "accepted" learns the change did not happen so).
    refusals: std::collections::VecDeque<TakeoverRefusalMsg>,
    /// The executor's latest status (the robots' delays, who is held or lost).
    executor: Option<ExecutorStatusMsg>,
    /// Schedule time of the last replan started by accumulated delay.
    last_delay_replan: f64,
    /// Schedule time of the last replan started by robots lost or found again.
    last_lost_replan: f64,
    /// Schedule time from it to the next ([`LOST_REPLAN_GAP`], doubled by each failure).
    lost_replan_gap: f64,
    /// The robots the executor last reported lost short of their goals, and since when
    /// (schedule time).
    lost_seen: (u64, f64),
    schedule_id: u64,
    start_ns: u64,
    last_switch_ns: u64,
    /// The latest replanning times, oldest first (their median sets the lead).
    planning: std::collections::VecDeque<Duration>,
    options: ServeOptions,
}

impl Server {
    /// Keeps the running plan as schedule `id`, made by `changes` and published with its
    /// switch at `switch_ns` (resetting the clocks or not), planning the robots in `lost` as
    /// lost, for a fall-back.
    fn remember(
        &mut self,
        id: u64,
        changes: &[PathChange],
        (switch_ns, resets_clocks): (u64, bool),
        lost: u64,
    ) {
        self.published.push_back(Published {
            id,
            plan: self.running.clone(),
            changes: changes.to_vec(),
            retries: self.retrying,
            switch_ns,
            resets_clocks,
            lost,
        });
        while self.published.len() > REMEMBERED_SCHEDULES {
            self.published.pop_front();
        }
    }

    /// Reads the executor's take-over refusals: a schedule it refused never ran, so the
    /// planner falls back to the newest schedule published before it (what the executor kept
    /// running), plans the next change from that, and plans the path changes the refused
    /// schedules brought again (up to [`TAKEOVER_RETRIES`] times: the request was answered
    /// as accepted, and a later switch usually fits). Returns what it did, for the log.
    fn follow_refusals(&mut self, status: &ExecutorStatusMsg) -> Option<String> {
        let refused = status.last_refused_schedule;
        if refused == 0 || refused == self.refused {
            return None;
        }
        self.refused = refused;
        let position = self.published.iter().position(|p| p.id == refused)?;
        let kept = self.published.get(position.checked_sub(1)?)?.clone();
        let lost = merge_changes(self.published.range(position..).flat_map(|p| &p.changes));
        let retries = self.published[position].retries;
        let given_up = if lost.is_empty() || retries < TAKEOVER_RETRIES {
            String::new()
        } else {
            let robots: Vec<&str> = lost.iter().map(|c| c.robot.as_str()).collect();
            format!(
                "; the change of {} was refused {} times and is given up",
                robots.join(", "),
                retries + 1
            )
        };
        let outcome = if lost.is_empty() {
            REFUSAL_NOTHING_TO_REDO
        } else if retries < TAKEOVER_RETRIES {
            REFUSAL_REPLANNING
        } else {
            REFUSAL_GIVEN_UP
        };
        self.takeover_refusals += 1;
        let never_ran: Vec<u64> = self.published.range(position..).map(|p| p.id).collect();
        for id in never_ran {
            self.record_refusal(TakeoverRefusalMsg {
                schedule_id: id,
                outcome,
                ..TakeoverRefusalMsg::default()
            });
        }
        self.retry = (!lost.is_empty() && retries < TAKEOVER_RETRIES).then(|| (lost, retries + 1));
        let robot = self.published[position]
            .plan
            .fleet
            .robots
            .get(status.last_refusal_robot as usize)
            .map_or_else(|| "?".to_string(), |r| r.body.id.clone());
        self.published.truncate(position);
        self.running = kept.plan;
        let kept = kept.id;
        Some(format!(
            "the executor refused schedule {refused} at its take-over: robot {robot}: {} (by {:.3}); replanning continues from schedule {kept}{given_up}",
            kinofleet_shared::ipc::refusal_reason(status.last_refusal),
            status.last_refusal_by
        ))
    }

    /// Publishes the running schedule (the newest kept) once more, exactly as before: the
    /// schedule service's history, which a late subscriber receives (a restarted endpoint or
    /// executor), then holds the schedule that runs, not the one just refused. Without this a
    /// restarted endpoint knew only the refused schedule and rejected every setpoint of the
    /// running one (its robot never moved again, and the robots ordered after it waited for
    /// good). An executor that has the schedule already ignores it.
    fn publish_running_again(
        &self,
        publisher: &iceoryx2::port::publisher::Publisher<ipc::Service, ScheduleMsg, ()>,
    ) {
        let Some(p) = self.published.back() else {
            return;
        };
        if let Err(e) = publish_in_place(publisher, |msg| {
            encode_running(
                msg,
                &p.plan,
                p.id,
                self.start_ns,
                p.switch_ns,
                p.resets_clocks,
            )
        }) {
            eprintln!(
                "kinofleet-planner: cannot publish schedule {} again: {e}",
                p.id
            );
        }
    }

    /// Keeps `refusal` for the status, forgetting the oldest beyond what a status holds.
    fn record_refusal(&mut self, refusal: TakeoverRefusalMsg) {
        self.refusals
            .retain(|r| r.schedule_id != refusal.schedule_id);
        self.refusals.push_back(refusal);
        while self.refusals.len() > MAX_TAKEOVER_REFUSALS {
            self.refusals.pop_front();
        }
    }

    /// Settles every refusal whose changes were being planned again: carried by schedule
    /// `replanned_as` (0: given up).
    fn settle_refusals(&mut self, replanned_as: u64) {
        for r in self
            .refusals
            .iter_mut()
            .filter(|r| r.outcome == REFUSAL_REPLANNING)
        {
            r.replanned_as = replanned_as;
            r.outcome = if replanned_as == 0 {
                REFUSAL_GIVEN_UP
            } else {
                REFUSAL_REPLANNED
            };
        }
    }

    /// Where the executor's latest status puts each robot at schedule time `t_switch`, when
    /// the status is fresh and reports the schedule this plan continues ([`measure_robots`]:
    /// behind its schedule by its delay, from its command when that is off its schedule,
    /// standing when held or lost). Empty
    /// without such a status: the running schedule predicts. In particular while the newest
    /// schedule waits for its take-over, the status measures the one before it, whose delays
    /// the newest already plans for (it resets the clocks at its switch): counting them again
    /// would put the late robots behind where they will be.
    fn measured(&self, t_switch: f64) -> Vec<Option<Measured>> {
        let Some(status) = self.fresh_status() else {
            return Vec::new();
        };
        measure_robots(
            &self.running,
            &status,
            self.schedule_time(status.stamp_ns),
            t_switch,
        )
    }

    /// `measured` with every robot the running schedule plans as lost but that is no longer
    /// (found again) and stands on its schedule at `t_switch` measured standing there: on
    /// time it would be planned from its schedule, which has it stand until the others are
    /// through.
    fn found_again(
        &self,
        mut measured: Vec<Option<Measured>>,
        t_switch: f64,
    ) -> Vec<Option<Measured>> {
        let planned = self.published.back().map_or(0, |p| p.lost);
        for (i, m) in measured.iter_mut().enumerate() {
            if i >= u64::BITS as usize || planned >> i & 1 == 0 || m.is_some() {
                continue;
            }
            let state = self.running.state_at(i, t_switch);
            let length = self.running.fleet.robots[i].body.path.length();
            if state.v == 0.0 && state.s < length {
                *m = Some(Measured::Standing { s: state.s });
            }
        }
        measured
    }

    /// The executor's latest status when it is fresh and reports the schedule this plan
    /// continues ([`Self::measured`] says why).
    fn fresh_status(&self) -> Option<ExecutorStatusMsg> {
        let continued = self.published.back().map(|p| p.id);
        self.executor.filter(|s| {
            s.robot_count as usize == self.running.fleet.robots.len()
                && Some(s.schedule_id) == continued
                && monotonic_now_ns().saturating_sub(s.stamp_ns) < STATUS_FRESH_NS
                && s.flags & EXECUTOR_FINAL == 0
        })
    }

    /// Per robot, where the latest fresh status says it will get to whatever a new schedule
    /// says (`rest_s`: a VDA 5050 vehicle's released base, an executor command's stopping
    /// point); empty without such a status.
    fn committed(&self) -> Vec<f64> {
        let Some(status) = self.fresh_status() else {
            return Vec::new();
        };
        let n = (status.robot_count as usize).min(status.rest_s.len());
        status.rest_s[..n].iter().map(|&s| f64::from(s)).collect()
    }

    /// Whether the robots have fallen so far out of step that the remainder should be
    /// replanned from where they are: the delays of the robots still under way (neither held
    /// nor lost) spread over more than `ServeOptions::replan_delay` (a delay all share, as
    /// after a pause, leaves the schedule's order and timing intact), the fleet not paused, and
    /// no such replan in the last [`DELAY_REPLAN_GAP`] schedule seconds. Returns the spread.
    fn delay_replan_due(&self) -> Option<f32> {
        let limit = self.options.replan_delay?;
        let status = self.executor?;
        let now = self.schedule_time(monotonic_now_ns());
        let n = (status.robot_count as usize).min(status.delay.len());
        let standing = status.held_mask | status.lost_mask;
        let under_way: Vec<f32> = (0..n)
            .filter(|&i| standing >> i & 1 == 0 && status.progress[i] < 1.0)
            .map(|i| status.delay[i])
            .collect();
        let most = under_way.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let least = under_way.iter().copied().fold(f32::INFINITY, f32::min);
        let spread = most - least;
        let due = under_way.len() > 1
            && f64::from(spread) > limit
            && now - self.last_delay_replan > DELAY_REPLAN_GAP
            && status.flags & (EXECUTOR_FINAL | EXECUTOR_PAUSED) == 0;
        due.then_some(spread)
    }

    /// The robots the executor's fresh status reports lost short of their goals (a bit per
    /// robot; an endpoint may stop reporting once its robot has arrived), when they
    /// differ from those the running schedule plans as lost and have been reported for
    /// [`LOST_SETTLE`], the fleet is neither paused nor done, and no such replan started in
    /// the last `lost_replan_gap` schedule seconds: a robot ordered before others in zones it
    /// has not reached holds them for as long as it is lost, and one found again stands until
    /// its schedule's late departure.
    fn lost_replan_due(&mut self) -> Option<u64> {
        let status = self.fresh_status()?;
        let lost = lost_under_way(&status);
        let now = self.schedule_time(monotonic_now_ns());
        if lost != self.lost_seen.0 {
            self.lost_seen = (lost, now);
        }
        let planned = self.published.back().map_or(0, |p| p.lost);
        let due = lost != planned
            && now - self.lost_seen.1 >= LOST_SETTLE
            && now - self.last_lost_replan > self.lost_replan_gap
            && status.flags & EXECUTOR_PAUSED == 0;
        due.then_some(lost)
    }

    /// Replans the remainder from where the robots are, the robots in `lost` standing until
    /// the others are through ([`Measured::Lost`]), and logs the outcome. Published whenever it
    /// plans: the running schedule may hold robots behind a robot that does not move.
    fn replan_for_lost(
        &mut self,
        lost: u64,
        publisher: &iceoryx2::port::publisher::Publisher<ipc::Service, ScheduleMsg, ()>,
    ) {
        self.last_lost_replan = self.schedule_time(monotonic_now_ns());
        let ids: Vec<&str> = self
            .running
            .fleet
            .robots
            .iter()
            .enumerate()
            .filter(|(i, _)| lost >> i & 1 == 1)
            .map(|(_, r)| r.body.id.as_str())
            .collect();
        let who = if ids.is_empty() {
            "no robot is lost any more".to_string()
        } else {
            format!(
                "robots lost now: {} (planned standing until the others are through)",
                ids.join(", ")
            )
        };
        let now = self.last_lost_replan;
        if self
            .found_again(self.measured(now), now)
            .iter()
            .all(Option::is_none)
        {
            // Found again and already driving on its schedule, everyone on time: nothing to
            // re-time.
            if let Some(running) = self.published.back_mut() {
                running.lost = lost;
            }
            eprintln!("kinofleet-planner: {who}; every robot is on its schedule, which continues");
            return;
        }
        match self.attempt(&[], publisher, Instant::now(), None) {
            Ok(answer) => {
                self.lost_replan_gap = LOST_REPLAN_GAP;
                eprintln!(
                    "kinofleet-planner: {who}; replanned the remainder from the robots' states (schedule {}, makespan {:.2} s)",
                    answer.schedule_id, answer.makespan
                )
            }
            Err(reason) => {
                self.lost_replan_gap = (self.lost_replan_gap * 2.0).min(LONGEST_LOST_REPLAN_GAP);
                eprintln!(
                    "kinofleet-planner: {who}; no replan published, the running schedule continues (next try in {:.0} s): {reason}",
                    self.lost_replan_gap
                )
            }
        }
    }

    fn schedule_time(&self, ns: u64) -> f64 {
        ScheduleClock::new(self.start_ns, self.options.time_scale).schedule_time(ns)
    }

    fn status(&self, lower_bound: f64) -> PlannerStatusMsg {
        let mut status = PlannerStatusMsg::new(
            self.schedule_id,
            self.running.fleet.robots.len(),
            self.start_ns,
            self.running.schedule.makespan,
            lower_bound,
        );
        status.takeover_refusals = self.takeover_refusals;
        for (slot, refusal) in status.refusals.iter_mut().zip(&self.refusals) {
            *slot = *refusal;
        }
        status
    }

    /// Replans the remainder, paths unchanged, from where the robots are (their delays spread
    /// over `worst` schedule seconds), and logs the outcome. The new schedule is published
    /// only when it finishes no later than the running one is predicted to from the same status
    /// ([`Self::predicted_makespan`]): a replan from late states may order the robots worse
    /// than the running schedule, whose gates absorb the delays anyway.
    fn replan_for_delay(
        &mut self,
        worst: f32,
        publisher: &iceoryx2::port::publisher::Publisher<ipc::Service, ScheduleMsg, ()>,
    ) {
        self.last_delay_replan = self.schedule_time(monotonic_now_ns());
        let before = self.running.schedule.makespan;
        let predicted = self.predicted_makespan().unwrap_or(before);
        match self.attempt(&[], publisher, Instant::now(), Some(predicted)) {
            Ok(answer) => eprintln!(
                "kinofleet-planner: the robots' delays spread over {worst:.2} s: replanned the remainder from their states (schedule {}, makespan {before:.2} -> {:.2} s, the running schedule predicted {predicted:.2} s)",
                answer.schedule_id, answer.makespan
            ),
            Err(reason) => eprintln!(
                "kinofleet-planner: the robots' delays spread over {worst:.2} s; no replan from their states published, the running schedule continues: {reason}"
            ),
        }
    }

    /// When the running schedule will finish ([`predicted_makespan`]) by the executor's fresh
    /// status; `None` without one.
    fn predicted_makespan(&self) -> Option<f64> {
        let status = self.fresh_status()?;
        let n = (status.robot_count as usize).min(status.delay.len());
        let delays: Vec<Option<f64>> = (0..n)
            .map(|i| (status.progress[i] < 1.0).then(|| f64::from(status.delay[i])))
            .collect();
        Some(predicted_makespan(
            &self.running,
            &delays,
            self.schedule_time(status.stamp_ns),
        ))
    }

    /// Plans the path changes of a schedule refused at its take-over again
    /// ([`Self::follow_refusals`]), and logs the outcome.
    fn retry_refused(
        &mut self,
        publisher: &iceoryx2::port::publisher::Publisher<ipc::Service, ScheduleMsg, ()>,
    ) {
        let Some((changes, retries)) = self.retry.take() else {
            return;
        };
        let robots: Vec<&str> = changes.iter().map(|c| c.robot.as_str()).collect();
        self.retrying = retries;
        let outcome = self.attempt(&changes, publisher, Instant::now(), None);
        self.retrying = 0;
        self.settle_refusals(outcome.as_ref().map_or(0, |answer| answer.schedule_id));
        match outcome {
            Ok(answer) => eprintln!(
                "kinofleet-planner: planned the refused change of {} again (retry {retries}): schedule {} takes over at t = {:.3} s",
                robots.join(", "),
                answer.schedule_id,
                answer.switch_time
            ),
            Err(reason) => eprintln!(
                "kinofleet-planner: the refused change of {} cannot be planned again (retry {retries}), the running schedule continues: {reason}",
                robots.join(", ")
            ),
        }
    }

    /// Plans `changes` with a switch far enough ahead and publishes on success, though only
    /// a schedule finishing no later than `must_beat` when that is given. When the order search runs
    /// out of its budget, tries again with a lead (and budget) three and then nine times
    /// longer before refusing.
    fn attempt(
        &mut self,
        changes: &[PathChange],
        publisher: &iceoryx2::port::publisher::Publisher<ipc::Service, ScheduleMsg, ()>,
        received: Instant,
        must_beat: Option<f64>,
    ) -> Result<ReplanResponseMsg, String> {
        let mut result = Err(AttemptError::Other(String::new()));
        let mut lead = self.lead(Duration::ZERO);
        for _ in 0..ATTEMPTS {
            result = self.attempt_once(changes, publisher, received, lead, must_beat);
            match &result {
                // Long enough for what the attempt took, and for twice its search.
                Err(AttemptError::OutOfTime(_, planned)) => {
                    lead = self.lead(*planned).max(lead * 2)
                }
                _ => break,
            }
        }
        result.map_err(|e| match e {
            AttemptError::OutOfTime(reason, _)
            | AttemptError::NoGain(reason)
            | AttemptError::Other(reason) => reason,
        })
    }

    /// The lead from a request to its switch: at least `--min-lead-ms`, and room for one and
    /// a half times the typical replanning time (the median of the latest, so one slow
    /// replan, say one that needed the ready-to-stop fallback, does not lengthen the leads of
    /// those after it) or `at_least`'s, plus a margin.
    fn lead(&self, at_least: Duration) -> Duration {
        let mut recent: Vec<Duration> = self.planning.iter().copied().collect();
        recent.sort();
        let typical = recent
            .get(recent.len() / 2)
            .copied()
            .unwrap_or(INITIAL_PLANNING_ESTIMATE);
        self.options
            .min_lead
            .max(typical.max(at_least) * 3 / 2 + Duration::from_millis(15))
    }

    /// Remembers how long a completed replan took.
    fn learn_planning(&mut self, planned: Duration) {
        if self.planning.len() == PLANNING_HISTORY {
            self.planning.pop_front();
        }
        self.planning.push_back(planned);
    }

    fn attempt_once(
        &mut self,
        changes: &[PathChange],
        publisher: &iceoryx2::port::publisher::Publisher<ipc::Service, ScheduleMsg, ()>,
        received: Instant,
        lead: Duration,
        must_beat: Option<f64>,
    ) -> Result<ReplanResponseMsg, AttemptError> {
        let now = monotonic_now_ns();
        let switch_ns = (now + lead.as_nanos() as u64)
            .max(self.last_switch_ns + SWITCH_GAP_NS)
            .max(self.start_ns);
        let t_switch = self.schedule_time(switch_ns);
        let planning_started = Instant::now();
        // A replan that panics (a bug) must not take the fleet's planner down: the request is
        // refused with the panic's message and the running schedule continues.
        let running = &self.running;
        let measured = self.found_again(self.measured(t_switch), t_switch);
        let lost = lost_mask(&measured);
        let committed = self.committed();
        let resets = measured.iter().any(Option::is_some);
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let budget = OrderBudget {
                search: lead / 2,
                improve: self.options.improve.min(lead / 4),
            };
            replan_measured(running, changes, t_switch, budget, &measured, &committed)
        }))
        .map_err(|panic| {
            let what = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            eprintln!("kinofleet-planner: replanning panicked: {what}");
            AttemptError::Other(format!(
                "internal error: replanning panicked ({what}); please report"
            ))
        })?;
        let planned = planning_started.elapsed();
        let done: Replanned = outcome.map_err(|e| match e {
            ReplanError::Plan(PlanError::OutOfTime(_)) => {
                AttemptError::OutOfTime(e.to_string(), planned)
            }
            e => AttemptError::Other(e.to_string()),
        })?;
        // Learn from every completed replan, so the next lead is long enough.
        self.learn_planning(planned);
        if monotonic_now_ns() + DELIVERY_MARGIN.as_nanos() as u64 > switch_ns {
            return Err(AttemptError::OutOfTime(
                format!(
                    "too late: planning took {:.1} ms but the switch was due {:.1} ms after the request; the running schedule continues (the next lead will be longer)",
                    planned.as_secs_f64() * 1e3,
                    lead.as_secs_f64() * 1e3
                ),
                planned,
            ));
        }
        let makespan = done.running.schedule.makespan;
        if let Some(limit) = must_beat.filter(|&limit| !replan_finishes_no_later(makespan, limit)) {
            return Err(AttemptError::NoGain(format!(
                "the new schedule would finish at {makespan:.2} s, the running one is predicted to at {limit:.2} s"
            )));
        }
        let publish_started = Instant::now();
        let id = self.schedule_id + 1;
        publish_in_place(publisher, |msg| {
            encode_running(msg, &done.running, id, self.start_ns, switch_ns, resets)
        })
        .map_err(|e| AttemptError::Other(format!("cannot publish the new schedule: {e}")))?;
        let published = publish_started.elapsed();
        self.schedule_id = id;
        self.last_switch_ns = switch_ns;
        self.running = done.running;
        let ready_to_stop = done.ready_to_stop;
        self.remember(id, changes, (switch_ns, resets), lost);
        let mut stage_ns = [0u64; 8];
        let ns = |d: Duration| d.as_nanos() as u64;
        stage_ns[ReplanStage::Prepare as usize] = ns(done.times.prepare);
        stage_ns[ReplanStage::Zones as usize] = ns(done.times.zones);
        stage_ns[ReplanStage::Order as usize] = ns(done.times.order);
        stage_ns[ReplanStage::Synthesis as usize] = ns(done.times.synthesis);
        stage_ns[ReplanStage::Check as usize] = ns(done.times.check);
        stage_ns[ReplanStage::Publish as usize] = ns(published);
        stage_ns[ReplanStage::Total as usize] = ns(received.elapsed());
        let note = if ready_to_stop.is_empty() {
            String::new()
        } else {
            format!(
                "robots planned ready to stop (no crossing order at their largest speeds): {}",
                ready_to_stop.join(", ")
            )
        };
        Ok(ReplanResponseMsg {
            version: MESSAGE_VERSION,
            outcome: REPLAN_ACCEPTED,
            request_id: 0,
            schedule_id: id,
            switch_ns,
            switch_time: t_switch,
            makespan: self.running.schedule.makespan,
            stage_ns,
            zones_reused: done.zones_reused as u32,
            zones_recomputed: done.zones_recomputed as u32,
            merged: changes.len() as u32,
            reason_len: 0,
            reason: [0; MAX_REASON],
        }
        .with_reason(&note))
    }
}

/// The robots `status` reports lost short of their goals, a bit per robot.
fn lost_under_way(status: &ExecutorStatusMsg) -> u64 {
    let n = (status.robot_count as usize)
        .min(status.progress.len())
        .min(u64::BITS as usize);
    (0..n)
        .filter(|&i| status.lost_mask >> i & 1 == 1 && status.progress[i] < 1.0)
        .fold(0, |mask, i| mask | 1 << i)
}

/// The robots `measured` has lost ([`Measured::Lost`]), a bit per robot.
fn lost_mask(measured: &[Option<Measured>]) -> u64 {
    measured
        .iter()
        .take(u64::BITS as usize)
        .enumerate()
        .filter(|(_, m)| matches!(m, Some(Measured::Lost { .. })))
        .fold(0, |mask, (i, _)| mask | 1 << i)
}

/// `changes` in order as one set: a later path for a robot replaces an earlier one.
fn merge_changes<'a>(changes: impl Iterator<Item = &'a PathChange>) -> Vec<PathChange> {
    let mut merged: Vec<PathChange> = Vec::new();
    for c in changes {
        merged.retain(|m| m.robot != c.robot);
        merged.push(c.clone());
    }
    merged
}

/// Parses a request's changes (path JSON into `shared/FORMATS.md` path objects).
fn parse_changes(
    msg: &kinofleet_shared::ipc::replan::ReplanRequestMsg,
) -> Result<Vec<PathChange>, String> {
    decode_replan(msg)
        .map_err(|e| e.to_string())?
        .into_iter()
        .map(|c| {
            serde_json::from_str::<PathSpec>(&c.path_json)
                .map(|path| PathChange {
                    robot: c.robot.clone(),
                    path,
                })
                .map_err(|e| {
                    format!(
                        "robot {:?}: `path` is not a `shared/FORMATS.md` path object: {e}",
                        c.robot
                    )
                })
        })
        .collect()
}

/// Publishes `plan` starting `options.start_delay` from now, then answers status and replan
/// requests until a termination signal or `options.exit_after`. `on_published` is told once
/// the first schedule is out; `on_replan` gets every answer.
pub fn serve(
    fleet: &Fleet,
    plan: &Plan,
    config: &PlanConfig,
    names: &ServiceNames,
    options: ServeOptions,
    on_published: impl FnOnce(Served),
    mut on_replan: impl FnMut(&ReplanResponseMsg),
) -> Result<(), ServeError> {
    // iceoryx2 warns that it runs with its default configuration; keep that out of the
    // operator's log unless asked for (IOX2_LOG_LEVEL=Warn).
    set_log_level_from_env_or(LogLevel::Error);
    let node = kinofleet_shared::ipc::open_node()?;
    let publisher = schedule_service(&node, names)
        .map_err(IpcSetupError::from)?
        .publisher_builder()
        .create()
        .map_err(IpcSetupError::from)?;
    let status_server = planner_status_service(&node, names)
        .map_err(IpcSetupError::from)?
        .server_builder()
        .create()
        .map_err(IpcSetupError::from)?;
    let replan_server = replan_service(&node, names)
        .map_err(IpcSetupError::from)?
        .server_builder()
        .create()
        .map_err(IpcSetupError::from)?;
    refuse_if_fleet_moving(&node, names)?;
    // Ids are unique across planner restarts: the first is this instant on CLOCK_MONOTONIC
    // (ns), every replan adds one; a restarted planner starts later, above any id before.
    let first_id = monotonic_now_ns();
    let start_ns = monotonic_now_ns() + options.start_delay.as_nanos() as u64;
    let running = RunningPlan::new(fleet.clone(), plan, config.clone());
    publish_in_place(&publisher, |msg| {
        encode_running(msg, &running, first_id, start_ns, 0, false)
    })?;
    let exit_after = options.exit_after;
    let executor_status = executor_status_service(&node, names)
        .map_err(IpcSetupError::from)?
        .subscriber_builder()
        .create()
        .map_err(IpcSetupError::from)?;
    let mut server = Server {
        published: std::collections::VecDeque::from([Published {
            id: first_id,
            plan: running.clone(),
            changes: Vec::new(),
            retries: 0,
            switch_ns: 0,
            resets_clocks: false,
            lost: 0,
        }]),
        retry: None,
        retrying: 0,
        refused: 0,
        takeover_refusals: 0,
        refusals: std::collections::VecDeque::with_capacity(MAX_TAKEOVER_REFUSALS),
        executor: None,
        last_delay_replan: f64::NEG_INFINITY,
        last_lost_replan: f64::NEG_INFINITY,
        lost_replan_gap: LOST_REPLAN_GAP,
        lost_seen: (0, f64::NEG_INFINITY),
        running,
        schedule_id: first_id,
        start_ns,
        last_switch_ns: start_ns,
        // A first guess; every replan updates it (and a replan that would miss its switch
        // is retried with a longer lead, never published late).
        planning: std::collections::VecDeque::with_capacity(PLANNING_HISTORY),
        options,
    };
    on_published(Served {
        schedule_id: first_id,
        start_ns,
    });
    let lower_bound = plan.lower_bound;
    let began = Instant::now();
    // `wait` returns an error on SIGINT/SIGTERM: the loop ends and every port is released.
    while node.wait(Duration::from_millis(2)).is_ok() {
        while let Ok(Some(status)) = executor_status.receive() {
            if let Some(what) = server.follow_refusals(&status) {
                eprintln!("kinofleet-planner: {what}");
                server.publish_running_again(&publisher);
            }
            server.executor = Some(*status);
        }
        server.retry_refused(&publisher);
        // Connects subscribers that joined since the last round and hands them the history:
        // an executor started after the planner still gets the running schedule.
        if let Err(e) = publisher.update_connections() {
            eprintln!("kinofleet-planner: cannot update schedule connections: {e}");
        }
        while let Ok(Some(request)) = status_server.receive() {
            if let Err(e) = request.send_copy(server.status(lower_bound)) {
                eprintln!("kinofleet-planner: cannot answer a status request: {e}");
            }
        }
        // Every request waiting now forms one batch.
        let mut batch = Vec::new();
        while let Ok(Some(request)) = replan_server.receive() {
            batch.push(request);
        }
        if batch.is_empty() {
            if let Some(lost) = server.lost_replan_due() {
                server.replan_for_lost(lost, &publisher);
            } else if let Some(worst) = server.delay_replan_due() {
                server.replan_for_delay(worst, &publisher);
            }
            if exit_after.is_some_and(|d| began.elapsed() >= d) {
                break;
            }
            continue;
        }
        let received = Instant::now();
        let makespan = server.running.schedule.makespan;
        let mut valid = Vec::new();
        for request in batch {
            let id = request.payload().request_id;
            match parse_changes(request.payload()) {
                Ok(changes) => valid.push((request, id, changes)),
                Err(reason) => {
                    let answer = ReplanResponseMsg::refused(id, makespan, &reason);
                    on_replan(&answer);
                    let _ = request.send_copy(answer);
                }
            }
        }
        let merged = merge_changes(valid.iter().flat_map(|(_, _, changes)| changes));
        let together = if valid.len() > 1 {
            server.attempt(&merged, &publisher, received, None).ok()
        } else {
            None
        };
        for (request, id, changes) in valid {
            let answer = match together {
                Some(mut answer) => {
                    answer.request_id = id;
                    answer
                }
                None => match server.attempt(&changes, &publisher, received, None) {
                    Ok(mut answer) => {
                        answer.request_id = id;
                        answer.merged = 1;
                        answer
                    }
                    Err(reason) => {
                        ReplanResponseMsg::refused(id, server.running.schedule.makespan, &reason)
                    }
                },
            };
            on_replan(&answer);
            if let Err(e) = request.send_copy(answer) {
                eprintln!("kinofleet-planner: cannot answer a replan request: {e}");
            }
        }
        if exit_after.is_some_and(|d| began.elapsed() >= d) {
            break;
        }
    }
    Ok(())
}
