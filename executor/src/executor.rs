//! The executor's state between ticks ([`Executor`]) and one tick: plan take-over at exactly
//! its stated time, and every robot's setpoint.

use crate::gating::envelope::{Command, safe_extrapolation, stopping_point};
use crate::gating::{Cap, GateBook, GatingConfig, Governor, LEAD_GAIN, LOCK_TOLERANCE, Report};
use crate::plan::{ActivePlan, holds_schedule};
use crate::stats::{LoopStats, Percentiles};
use kinofleet_shared::gating::Release;
use kinofleet_shared::ipc::{
    EXECUTOR_PAUSED, ExecutorStatusMsg, MAX_ROBOTS, MESSAGE_VERSION, REFUSED_CANNOT_STOP,
    REFUSED_OFF_PATH, REFUSED_OFF_PLAN_POSITION, REFUSED_OFF_PLAN_SPEED, SETPOINT_HELD,
    SetpointMsg,
};
use std::sync::Arc;

/// Most plans waiting for their take-over time.
pub const PENDING_PLANS: usize = 4;

/// Most displaced plans the executor holds until the loop hands them off: every pending plan
/// and the running one, twice over (a full queue of offers in one tick, and a take-over).
pub const RETIRED_PLANS: usize = 2 * (PENDING_PLANS + 1);

/// The executor's state between ticks: a running plan and up to [`PENDING_PLANS`] plans
/// waiting for their take-over times (replans in a row), in take-over order; every robot's
/// command and schedule clock, and the gates of the running plan.
#[derive(Debug)]
pub struct Executor {
    current: Option<Arc<ActivePlan>>,
    pending: heapless::Vec<Arc<ActivePlan>, PENDING_PLANS>,
    /// Plans displaced by offers and take-overs, until [`Executor::retire`] hands them out.
    retired: heapless::Vec<Arc<ActivePlan>, RETIRED_PLANS>,
    /// Schedule id of the plan whose take-over was last reported (0: none yet).
    announced: u64,
    setpoints: heapless::Vec<SetpointMsg, MAX_ROBOTS>,
    tick: u64,
    /// How long after its tick an endpoint may extrapolate a setpoint, ns.
    horizon_ns: u64,
    /// Take-overs refused because the new plan jumped.
    refused_takeovers: u64,
    /// The last schedule refused (0: none).
    last_refused: u64,
    /// Why it was refused.
    last_refusal: Option<TakeoverRefusal>,
    /// Closed-loop settings.
    gating: GatingConfig,
    /// Per robot of the running plan, its command and clock.
    governors: heapless::Vec<Governor, MAX_ROBOTS>,
    /// Per robot of the running plan, its latest report.
    reports: [Option<Report>; MAX_ROBOTS],
    /// The running plan's gates.
    book: GateBook,
    /// Fleet schedule time of the last tick (`None`: no tick of this plan yet).
    last_t: Option<f64>,
    /// Whether an operator has paused the fleet.
    paused: bool,
    /// Per robot of the running plan, where the next pending plan first has it standing from
    /// its switch on (`INFINITY`: no pending plan, or the robot is not in it): see
    /// [`Executor::hold_for_pending`].
    pending_stands: [f64; MAX_ROBOTS],
}

/// Largest position difference between a robot's command and the new plan at the robot's
/// clock when the new plan takes over, m (a replanned path joins the running one within
/// 2 cm); the command then rejoins the new plan smoothly within its limits.
pub const TAKEOVER_POSITION_TOLERANCE: f64 = 0.025;
/// Largest speed difference there, m/s.
pub const TAKEOVER_SPEED_TOLERANCE: f64 = 0.05;

pub use kinofleet_shared::ipc::TAKEOVER_TRAIL;

/// Why a plan could not take over: the robot (index in the new plan) whose command could
/// not continue on it, the `REFUSED_*` code of `kinofleet_shared::ipc`, and by how much
/// (m, or m/s for a speed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TakeoverRefusal {
    /// Index of the robot in the refused plan.
    pub robot: usize,
    /// A `REFUSED_*` code.
    pub code: u32,
    /// How far off, m (m/s for [`REFUSED_OFF_PLAN_SPEED`]).
    pub by: f64,
}

/// The first robot whose command cannot continue on `next`, and why: the running commands
/// (`carried`, in `next`'s robot order and on its time base) cannot take it over. A robot whose command is locked onto its schedule takes the
/// new plan's state at once, so it must be within the take-over tolerances of it; a governed
/// one (braking, held, rejoining) never jumps, so its command must only be on the new path
/// (within the position tolerance) and at most [`TAKEOVER_TRAIL`] behind the new plan, never
/// ahead of it. Every command must be able to stop before each stop line of the new plan
/// whose gate is not released (`book`).
fn takeover_conflict(
    next: &ActivePlan,
    carried: &[Governor],
    old: &ActivePlan,
    book: &GateBook,
) -> Option<TakeoverRefusal> {
    next.robots
        .iter()
        .zip(carried)
        .enumerate()
        .filter(|(_, (_, g))| g.known)
        .find_map(|(i, (robot, g))| {
            let refuse = |code, by| Some(TakeoverRefusal { robot: i, code, by });
            let planned = robot.profile.state_at(g.tau);
            let off_path = match old.robots.iter().find(|r| r.id == robot.id) {
                Some(r) => {
                    let (pa, pb) = (r.path.pose_at(g.command.s), robot.path.pose_at(g.command.s));
                    (pa.x - pb.x).hypot(pa.y - pb.y)
                }
                None => f64::INFINITY,
            };
            let trail = planned.s - g.command.s;
            let (trail_ok, speed_off) = if g.locked {
                (
                    trail.abs() <= TAKEOVER_POSITION_TOLERANCE,
                    (g.command.v - planned.v).abs(),
                )
            } else {
                (
                    (-TAKEOVER_POSITION_TOLERANCE..=TAKEOVER_TRAIL).contains(&trail),
                    0.0,
                )
            };
            let overshoot =
                stopping_point(&g.command, robot.limits.d_max) - book.next_stop(next, i);
            if off_path > TAKEOVER_POSITION_TOLERANCE {
                refuse(REFUSED_OFF_PATH, off_path)
            } else if !trail_ok {
                refuse(REFUSED_OFF_PLAN_POSITION, trail)
            } else if speed_off > TAKEOVER_SPEED_TOLERANCE {
                refuse(REFUSED_OFF_PLAN_SPEED, speed_off)
            } else if overshoot > 1e-9 {
                refuse(REFUSED_CANNOT_STOP, overshoot)
            } else {
                None
            }
        })
}

/// Default validity of a setpoint beyond its tick, ns: an endpoint that hears nothing for
/// this long brakes to a stop (100 ms, several ticks at any rate a fleet runs at).
pub const DEFAULT_SETPOINT_HORIZON_NS: u64 = 100_000_000;

impl Default for Executor {
    fn default() -> Self {
        Executor::with_horizon(DEFAULT_SETPOINT_HORIZON_NS)
    }
}

impl Executor {
    /// An executor with no plan and the default setpoint horizon.
    pub fn new() -> Executor {
        Executor::default()
    }

    /// An executor with no plan whose setpoints are valid `horizon_ns` beyond their tick.
    pub fn with_horizon(horizon_ns: u64) -> Executor {
        Executor::with_config(horizon_ns, GatingConfig::default())
    }

    /// An executor with no plan, the given setpoint horizon and closed-loop settings.
    pub fn with_config(horizon_ns: u64, gating: GatingConfig) -> Executor {
        Executor {
            current: None,
            pending: heapless::Vec::new(),
            retired: heapless::Vec::new(),
            announced: 0,
            setpoints: heapless::Vec::new(),
            tick: 0,
            horizon_ns,
            refused_takeovers: 0,
            last_refused: 0,
            last_refusal: None,
            gating,
            governors: heapless::Vec::new(),
            reports: [None; MAX_ROBOTS],
            book: GateBook::default(),
            last_t: None,
            paused: false,
            pending_stands: [f64::INFINITY; MAX_ROBOTS],
        }
    }

    /// Accepts a new plan. It becomes current at the first tick at or after its take-over
    /// time (at the next tick when nothing runs yet). A plan supersedes pending plans that
    /// would take over at or after it (it was planned later and continues what runs before
    /// it); they are retired. A plan it already has (the same schedule id: the planner
    /// publishes the schedule it falls back to again, for late subscribers) changes nothing.
    /// Allocation-free.
    pub fn offer(&mut self, plan: Arc<ActivePlan>) {
        let id = plan.schedule_id;
        if holds_schedule(self.current.iter().chain(&self.pending), id) {
            self.retire_later(plan);
            return;
        }
        if self.current.is_none() {
            self.install(plan);
            return;
        }
        self.offer_pending(plan);
        self.note_pending_stands();
    }

    /// Queues `plan` behind the pending plans that take over before it.
    fn offer_pending(&mut self, plan: Arc<ActivePlan>) {
        while self
            .pending
            .last()
            .is_some_and(|p| p.takes_over_ns >= plan.takes_over_ns)
        {
            if let Some(old) = self.pending.pop() {
                self.retire_later(old);
            }
        }
        if self.pending.is_full() {
            // Keep the latest plan: drop the oldest waiting one.
            let oldest = self.pending.remove(0);
            self.retire_later(oldest);
        }
        let _ = self.pending.push(plan);
    }

    /// Keeps a displaced plan for [`Executor::retire`]. Should the buffer ever be full, the
    /// plan is freed here (the one place a tick could free memory; its capacity makes that
    /// unreachable with the loop handing plans off every tick).
    fn retire_later(&mut self, plan: Arc<ActivePlan>) {
        let _ = self.retired.push(plan);
    }

    /// Hands every displaced plan to `hand_off` (which frees them off the loop), oldest
    /// first; a plan it gives back (its queue is full) is kept for the next call.
    /// Allocation-free.
    pub fn retire(
        &mut self,
        mut hand_off: impl FnMut(Arc<ActivePlan>) -> Result<(), Arc<ActivePlan>>,
    ) {
        while !self.retired.is_empty() {
            let plan = self.retired.remove(0);
            if let Err(plan) = hand_off(plan) {
                let _ = self.retired.insert(0, plan);
                break;
            }
        }
    }

    /// Plans displaced and not yet handed off.
    pub fn retired_count(&self) -> usize {
        self.retired.len()
    }

    /// Makes `plan` current with fresh commands: every robot unknown until the next tick sets
    /// it from its report or the plan's start.
    fn install(&mut self, plan: Arc<ActivePlan>) {
        self.governors.clear();
        for _ in plan.robots.iter().take(MAX_ROBOTS) {
            let _ = self.governors.push(Governor::default());
        }
        self.reports = [None; MAX_ROBOTS];
        self.book.reset(&plan);
        self.last_t = None;
        if let Some(old) = self.current.replace(plan) {
            self.retire_later(old);
        }
        self.note_pending_stands();
    }

    /// Makes the first pending plan current if its take-over time has come and the running
    /// commands can continue on it: each robot's command within the take-over tolerances of
    /// the new plan at the robot's own clock, and able to stop before every stop line of the
    /// new plan that is not released yet. A plan that fails is refused (retired, counted,
    /// and named in the status), and the running plan goes on.
    fn promote(&mut self, now_ns: u64) {
        if self
            .pending
            .first()
            .is_none_or(|p| now_ns < p.takes_over_ns)
        {
            return;
        }
        let next = self.pending.remove(0);
        let Some(current) = self.current.clone() else {
            self.install(next);
            return;
        };
        self.switch_to(next, &current, now_ns);
        self.note_pending_stands();
    }

    /// Makes `next` current in place of `current` at `now_ns` if the running commands can
    /// continue on it ([`Executor::promote`]); refuses it otherwise.
    fn switch_to(&mut self, next: Arc<ActivePlan>, current: &ActivePlan, now_ns: u64) {
        // Carry every robot's command, clock and report over by id.
        let mut carried: heapless::Vec<Governor, MAX_ROBOTS> = heapless::Vec::new();
        let mut reports = [None; MAX_ROBOTS];
        for (i, robot) in next.robots.iter().take(MAX_ROBOTS).enumerate() {
            let old = current.robots.iter().position(|r| r.id == robot.id);
            let governor = old.and_then(|k| self.governors.get(k).copied());
            let _ = carried.push(governor.unwrap_or_default());
            reports[i] = old.and_then(|k| self.reports[k]);
        }
        // Clocks carry over on the new plan's time base (replans share the first start).
        let t = next.schedule_time(now_ns);
        let rebase = t - current.schedule_time(now_ns);
        // A schedule planned from the robots' delays starts every clock anew: at the fleet's
        // time of the tick that made the commands (this tick steps them on to `t`). Taking
        // `t` itself judged each command a period behind its new plan.
        let fleet_clock = self.last_t.map_or(t, |last| last + rebase);
        for g in carried.iter_mut() {
            g.tau = if next.resets_clocks {
                fleet_clock
            } else {
                g.tau + rebase
            };
        }
        let mut book = GateBook::default();
        book.reset(&next);
        let positions = self.positions_of(&next, &carried, &reports);
        book.release(&next, &positions[..next.robots.len().min(MAX_ROBOTS)], t);
        pass_behind(&mut book, &next, &carried);
        if let Some(refusal) = takeover_conflict(&next, &carried, current, &book) {
            self.refused_takeovers += 1;
            self.last_refused = next.schedule_id;
            self.last_refusal = Some(refusal);
            self.retire_later(next);
            return;
        }
        for (i, g) in carried.iter_mut().enumerate() {
            let planned = next.robots[i].profile.state_at(g.tau);
            g.locked = g.locked
                && (planned.s - g.command.s).abs() <= LOCK_TOLERANCE
                && (planned.v - g.command.v).abs() <= LOCK_TOLERANCE / 10.0;
        }
        self.governors = carried;
        self.reports = reports;
        self.book = book;
        self.last_t = self.last_t.map(|last| last + rebase);
        if let Some(old) = self.current.replace(next) {
            self.retire_later(old);
        }
    }

    /// Where each robot of `plan` is for releasing gates: its latest report, its command in
    /// open loop, and nowhere (no release) while unknown.
    fn positions_of(
        &self,
        plan: &ActivePlan,
        governors: &[Governor],
        reports: &[Option<Report>],
    ) -> [f64; MAX_ROBOTS] {
        let mut out = [f64::NEG_INFINITY; MAX_ROBOTS];
        for (i, slot) in out.iter_mut().enumerate().take(plan.robots.len()) {
            *slot = match (self.gating.open_loop, governors.get(i), reports[i]) {
                (true, Some(g), _) if g.known => g.command.s,
                (false, _, Some(r)) if r.s.is_finite() => r.s,
                _ => f64::NEG_INFINITY,
            };
        }
        out
    }

    /// Take-overs refused so far, and the last refused schedule id.
    pub fn refused_takeovers(&self) -> (u64, u64) {
        (self.refused_takeovers, self.last_refused)
    }

    /// Pauses (every command brakes within its limits and holds) or resumes the fleet.
    pub fn set_paused(&mut self, paused: bool) {
        self.paused = paused;
    }

    /// Whether every robot of the running plan is commanded at rest at its goal and nothing
    /// is pending.
    pub fn idle_after(&self, _now_ns: u64) -> bool {
        self.pending.is_empty()
            && self.current.as_ref().is_some_and(|plan| {
                plan.robots.iter().zip(&self.governors).all(|(r, g)| {
                    g.known && g.command.v == 0.0 && g.command.s >= r.path.length() - 1e-9
                })
            })
    }

    /// Each robot's command and clock, in plan order.
    pub fn governors(&self) -> &[Governor] {
        &self.governors
    }

    /// A status: running schedule, each robot's commanded progress along its path, delay,
    /// holds, held and lost robots, loop statistics (the loop adds its period, the sink its
    /// own counts). Allocation-free.
    pub fn status(&self, now_ns: u64, stats: &LoopStats) -> ExecutorStatusMsg {
        let four = |p: Percentiles| [p.p50, p.p99, p.p999, p.max];
        let mut status = ExecutorStatusMsg {
            version: MESSAGE_VERSION,
            robot_count: 0,
            schedule_id: 0,
            ticks: self.tick,
            stamp_ns: now_ns,
            progress: [0.0; MAX_ROBOTS],
            jitter_ns: four(stats.jitter()),
            compute_ns: four(stats.compute()),
            overruns: stats.overruns,
            skipped: stats.skipped,
            period_ns: 0,
            rejected_schedules: 0,
            unsent_setpoints: 0,
            refused_takeovers: self.refused_takeovers,
            last_refused_schedule: self.last_refused,
            last_refusal: self.last_refusal.map_or(0, |r| r.code),
            last_refusal_robot: self.last_refusal.map_or(0, |r| r.robot as u32),
            last_refusal_by: self.last_refusal.map_or(0.0, |r| r.by),
            flags: if self.paused { EXECUTOR_PAUSED } else { 0 },
            delay: [0.0; MAX_ROBOTS],
            holds: [0; MAX_ROBOTS],
            held_mask: 0,
            lost_mask: 0,
            rest_s: [0.0; MAX_ROBOTS],
            off_schedule_mask: 0,
            held_back_mask: 0,
        };
        if let Some(plan) = &self.current {
            let t = plan.schedule_time(now_ns);
            status.schedule_id = plan.schedule_id;
            status.robot_count = plan.robots.len().min(MAX_ROBOTS) as u32;
            for (i, (robot, g)) in plan.robots.iter().zip(&self.governors).enumerate() {
                status.progress[i] = (g.command.s / robot.path.length()) as f32;
                status.delay[i] = (t.max(0.0) - g.tau.max(0.0)).max(0.0) as f32;
                status.holds[i] = g.holds;
                status.held_mask |= u64::from(g.held) << i;
                status.lost_mask |= u64::from(g.lost || !g.known) << i;
                status.off_schedule_mask |= u64::from(!g.locked) << i;
                status.held_back_mask |= u64::from(!g.locked && g.held_back) << i;
                status.rest_s[i] = stopping_point(&g.command, robot.limits.d_max)
                    .min(self.book.next_stop(plan, i)) as f32;
            }
        }
        status
    }

    /// The running plan.
    pub fn current(&self) -> Option<&Arc<ActivePlan>> {
        self.current.as_ref()
    }

    /// Swaps in a pending plan whose take-over time has come; returns the plan that became
    /// current at this instant, if any (its first setpoints come from the next
    /// [`Executor::tick`]).
    pub fn take_over(&mut self, now_ns: u64) -> Option<&Arc<ActivePlan>> {
        self.promote(now_ns);
        let plan = self.current.as_ref()?;
        let new = plan.schedule_id != self.announced;
        self.announced = plan.schedule_id;
        new.then_some(plan)
    }

    /// Computes the setpoints for `now_ns` from the robots' `reports` (in the running plan's
    /// robot order; `None`: nothing new from that robot), after [`Executor::take_over`].
    /// Only robots whose command is known get a setpoint. Allocation-free.
    pub fn tick(&mut self, now_ns: u64, reports: &[Option<Report>]) -> &[SetpointMsg] {
        self.tick += 1;
        self.setpoints.clear();
        let Some(plan) = self.current.clone() else {
            return &self.setpoints;
        };
        let n = plan.robots.len().min(MAX_ROBOTS);
        for (slot, new) in self.reports.iter_mut().zip(reports).take(n) {
            if new.is_some() {
                *slot = *new;
            }
        }
        let t = plan.schedule_time(now_ns);
        let dt = self.last_t.map_or(0.0, |last| (t - last).max(0.0));
        self.last_t = Some(t);
        self.know_robots(&plan, now_ns, t, dt);
        let positions = self.positions_of(&plan, &self.governors, &self.reports);
        self.book.release(&plan, &positions[..n], t);
        for i in 0..n {
            self.govern(&plan, i, now_ns, t, dt);
        }
        &self.setpoints
    }

    /// Sets the command of every robot not yet known: from its report (an executor that
    /// starts while the fleet is mid-path continues from where the robots are), or from the
    /// plan's start while the plan has not started (or in open loop). The tick is `dt` long
    /// and ends at `now_ns`, schedule time `t`.
    fn know_robots(&mut self, plan: &ActivePlan, now_ns: u64, t: f64, dt: f64) {
        for (i, g) in self.governors.iter_mut().enumerate() {
            if g.known {
                continue;
            }
            *g = match self.reports[i] {
                Some(report) if !self.gating.open_loop => {
                    // A fresh report's motion holds at its stamp, and the first step runs
                    // from there; one measured after this tick's instant (read just after
                    // it) is taken over from at the next tick: the command cannot go back to
                    // `t`. Still ahead at the next tick, the robot's clock runs ahead of the
                    // executor's (every report of it would be put off): its report counts as
                    // measured at the tick, as the loop takes it once governed. A lost
                    // robot's last motion only brakes, from the tick before.
                    let at = if report.healthy(now_ns, &self.gating) {
                        plan.schedule_time(report.stamp_ns)
                    } else {
                        t - dt
                    };
                    if at > t && !g.deferred {
                        g.deferred = true;
                        continue;
                    }
                    Governor::from_report(&report, plan, i, at.min(t))
                }
                _ if t <= 0.0 || self.gating.open_loop => {
                    Governor::at_schedule(plan.robots[i].profile.state_at(t), t)
                }
                _ => continue,
            };
        }
        pass_behind(&mut self.book, plan, &self.governors);
    }

    /// Robot `i`'s command for fleet schedule time `t`, and its setpoint.
    fn govern(&mut self, plan: &ActivePlan, i: usize, now_ns: u64, t: f64, dt: f64) {
        let Some(mut g) = self.governors.get(i).copied().filter(|g| g.known) else {
            return;
        };
        let robot = &plan.robots[i];
        let report = self.reports[i];
        let healthy =
            self.gating.open_loop || report.is_some_and(|r| r.healthy(now_ns, &self.gating));
        self.book.decide_obstacles(plan, i, &g, t);
        let limit = self.book.next_stop(plan, i).min(self.hold_for_pending(
            i,
            &g.command,
            robot.limits.d_max,
        ));
        let speed = match report {
            _ if self.paused || !healthy => 0.0,
            Some(r) if !self.gating.open_loop => {
                let age = (t - plan.schedule_time(r.stamp_ns)).max(0.0);
                let lead = g.command.s - (r.s + r.v * age);
                (r.v + LEAD_GAIN * (self.gating.lead_limit - lead)).max(0.0)
            }
            _ => robot.limits.v_max,
        };
        let behind = self.delay_needed(plan, i, t) - (t - g.tau);
        let dt = g.step_length(t, dt);
        let bound = g.advance(
            plan,
            i,
            t,
            dt,
            Cap {
                limit,
                speed,
                behind,
            },
        );
        let held = bound && limit < robot.path.length();
        g.holds += u32::from(held && !g.held);
        g.held = held;
        g.lost = !healthy;
        self.governors[i] = g;
        let pose = robot.path.pose_at(g.command.s);
        // Valid for as long as the endpoint may extrapolate it and still brake before the
        // next unreleased stop line: the gate invariant holds even if no setpoint follows.
        let horizon = plan.clock.span(self.horizon_ns);
        let safe = safe_extrapolation(&g.command, limit, &robot.limits, horizon);
        let valid_ns = if horizon > 0.0 {
            (self.horizon_ns as f64 * (safe / horizon)) as u64
        } else {
            0
        };
        // Capacity equals MAX_ROBOTS, the most robots a plan can hold.
        let _ = self.setpoints.push(SetpointMsg {
            version: MESSAGE_VERSION,
            robot: i as u32,
            flags: if held { SETPOINT_HELD } else { 0 },
            schedule_id: plan.schedule_id,
            tick: self.tick,
            stamp_ns: now_ns,
            sent_ns: 0,
            t: g.tau,
            s: g.command.s,
            v: g.command.v,
            a: g.command.a,
            pose: [pose.x, pose.y, pose.theta],
            curvature: robot.path.curvature_at(g.command.s),
            valid_until_ns: now_ns.saturating_add(valid_ns.min(self.horizon_ns)),
            v_max: robot.limits.v_max,
            a_max: robot.limits.a_max,
            d_max: robot.limits.d_max,
        });
    }
}

/// How many of a robot's nearest closed gates its anticipated delay is taken from.
const DELAY_LOOKAHEAD_GATES: usize = 8;

impl Executor {
    /// The delay robot `i` needs at fleet time `t`: the largest delay of a robot ordered
    /// before it at a gate not yet released, beyond the schedule's slack there (delays so
    /// propagate along the order, and a robot slows early instead of braking at the line).
    fn delay_needed(&self, plan: &ActivePlan, i: usize, t: f64) -> f64 {
        // A robot crossing an obstacle's zone (or about to) must not slow down: the obstacle
        // does not wait.
        if self.crossing_before_obstacle(plan, i) {
            return 0.0;
        }
        // The nearest closed gates only: they are the ones a robot slows early for (and the
        // braking envelope guards every gate whatever this says).
        self.book
            .ahead(plan, i)
            .iter()
            .filter(|&&g| self.book.is_closed(g))
            .take(DELAY_LOOKAHEAD_GATES)
            .filter_map(|&g| match plan.gates[g].release {
                Release::Robot { robot, .. } => {
                    let first = self.governors.get(robot).filter(|f| f.known)?;
                    let slack = plan.gate_slack.get(g).copied().unwrap_or(0.0);
                    Some((t - first.tau).max(0.0) - slack)
                }
                Release::Obstacle { .. } => None,
            })
            .fold(0.0, f64::max)
    }
}

impl Executor {
    /// Notes, for each robot of the running plan, where the next pending plan has it
    /// standing at its switch or, braking then, coming to a stand after it (fleet schedule
    /// time of the switch on that plan's time base). Called whenever the running or the next
    /// pending plan changes, never per tick.
    fn note_pending_stands(&mut self) {
        self.pending_stands = [f64::INFINITY; MAX_ROBOTS];
        let (Some(current), Some(next)) = (&self.current, self.pending.first()) else {
            return;
        };
        let switch = next.schedule_time(next.takes_over_ns);
        for (stand, robot) in self.pending_stands.iter_mut().zip(&current.robots) {
            if let Some(new) = next.robots.iter().find(|r| r.id == robot.id) {
                *stand = new.profile.first_stand_from(switch);
            }
        }
    }

    /// The stop line the next pending plan sets robot `i` (command `command`, braking at
    /// `d_max`): where that plan has it first standing from its switch on, if the command
    /// can still stop there (within the take-over tolerance), else none (`INFINITY`).
    ///
    /// A replan made while a robot was held starts it standing (or braking to a stand) where
    /// it was held; released in the plan's lead (the robot it waited for passed), it drove
    /// on and stood ahead of the new plan at the switch, which was then refused
    /// (`replan_e2e`'s ten changes on cross12: r05's detour, 1.15 m ahead, in every run).
    /// Held there until the take-over, it costs the robot at most the lead; a plan
    /// superseded or refused frees it at its switch. It never binds a command that can go on
    /// to the new plan: a robot's stopping point (`s + v^2 / 2 d_max`) never moves back along
    /// any motion within its limits, and at the switch the new plan's is at or before its
    /// stand, so every command that can join it had its stopping point there before.
    fn hold_for_pending(&self, i: usize, command: &Command, d_max: f64) -> f64 {
        let stand = self.pending_stands[i];
        let rest = stopping_point(command, d_max);
        if rest <= stand + TAKEOVER_POSITION_TOLERANCE {
            stand.max(rest)
        } else {
            f64::INFINITY
        }
    }
}

impl Executor {
    /// Whether robot `i` has decided to cross a moving obstacle's zone before the obstacle
    /// and has not cleared it yet.
    fn crossing_before_obstacle(&self, plan: &ActivePlan, i: usize) -> bool {
        let Some(g) = self.governors.get(i) else {
            return false;
        };
        plan.robot_obstacle_gates[i].iter().any(|&k| {
            let gate = &plan.gates[k];
            self.book.is_crossing(k)
                && g.command.s < gate.clear_s
                && stopping_point(&g.command, plan.robots[i].limits.d_max) >= gate.stop_s
        })
    }
}

/// Releases every gate whose robot's command is already past the zone's end (a zone behind
/// a robot binds nothing).
fn pass_behind(book: &mut GateBook, plan: &ActivePlan, governors: &[Governor]) {
    for (i, gov) in governors.iter().enumerate().take(plan.robots.len()) {
        if gov.known {
            book.pass_behind(plan, i, gov.command.s);
        }
    }
}
