//! The executor's state between ticks ([`Executor`]) and one tick: plan take-over at exactly
//! its stated time, and every robot's setpoint.

use crate::plan::ActivePlan;
use crate::stats::{LoopStats, Percentiles};
use kinofleet_shared::ipc::{ExecutorStatusMsg, MAX_ROBOTS, MESSAGE_VERSION, SetpointMsg};
use std::sync::Arc;

/// Most plans waiting for their take-over time.
pub const PENDING_PLANS: usize = 4;

/// Most displaced plans the executor holds until the loop hands them off: every pending plan
/// and the running one, twice over (a full queue of offers in one tick, and a take-over).
pub const RETIRED_PLANS: usize = 2 * (PENDING_PLANS + 1);

/// What one tick did.
#[derive(Debug)]
pub struct TickOutcome<'e> {
    /// Every robot's setpoint, in plan robot order.
    pub setpoints: &'e [SetpointMsg],
    /// The plan that became current at this tick (its first setpoints are these), if any.
    pub took_over: Option<&'e Arc<ActivePlan>>,
}

/// The executor's state between ticks: a running plan and up to [`PENDING_PLANS`] plans
/// waiting for their take-over times (replans in a row), in take-over order.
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
}

/// Largest position difference between the running and the new plan at a take-over, m (a
/// replanned path joins the running one within 2 cm).
pub const TAKEOVER_POSITION_TOLERANCE: f64 = 0.025;
/// Largest speed difference there, m/s.
pub const TAKEOVER_SPEED_TOLERANCE: f64 = 0.01;

/// Whether every robot of `next` that `current` drives too is commanded at `at_ns` where,
/// and as fast as, `current` commands it (within the take-over tolerances). Allocation-free.
fn continuous(current: &ActivePlan, next: &ActivePlan, at_ns: u64) -> bool {
    let (t_now, t_next) = (current.schedule_time(at_ns), next.schedule_time(at_ns));
    next.robots.iter().all(|robot| {
        let Some(running) = current.robots.iter().find(|r| r.id == robot.id) else {
            return true;
        };
        let (a, b) = (
            running.profile.state_at(t_now),
            robot.profile.state_at(t_next),
        );
        let (pa, pb) = (running.path.pose_at(a.s), robot.path.pose_at(b.s));
        (pa.x - pb.x).hypot(pa.y - pb.y) <= TAKEOVER_POSITION_TOLERANCE
            && (a.v - b.v).abs() <= TAKEOVER_SPEED_TOLERANCE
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
        }
    }

    /// Accepts a new plan. It becomes current at the first tick at or after its take-over
    /// time (at the next tick when nothing runs yet). A plan supersedes pending plans that
    /// would take over at or after it (it was planned later and continues what runs before
    /// it); they are retired. Allocation-free.
    pub fn offer(&mut self, plan: Arc<ActivePlan>) {
        if self.current.is_none() {
            self.current = Some(plan);
            return;
        }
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

    /// Makes the first pending plan current if its take-over time has come and it is
    /// continuous with the running plan at its stated switch instant (a replan continues the
    /// running motion exactly there; the tick that takes over comes up to a period later, and
    /// from the switch on the new plan's own limits govern); a discontinuous one is refused
    /// (retired, counted, and named in the status), and the running plan goes on.
    fn promote(&mut self, now_ns: u64) {
        if self
            .pending
            .first()
            .is_none_or(|p| now_ns < p.takes_over_ns)
        {
            return;
        }
        let next = self.pending.remove(0);
        if let Some(current) = &self.current
            && !continuous(current, &next, next.takes_over_ns)
        {
            self.refused_takeovers += 1;
            self.last_refused = next.schedule_id;
            self.retire_later(next);
            return;
        }
        if let Some(old) = self.current.replace(next) {
            self.retire_later(old);
        }
    }

    /// Take-overs refused as discontinuous so far, and the last refused schedule id.
    pub fn refused_takeovers(&self) -> (u64, u64) {
        (self.refused_takeovers, self.last_refused)
    }

    /// Whether the running plan has finished at `now_ns` and nothing is pending.
    pub fn idle_after(&self, now_ns: u64) -> bool {
        self.pending.is_empty() && self.current.as_ref().is_some_and(|p| p.finished(now_ns))
    }

    /// A status: running schedule, each robot's progress along its path at `now_ns`, loop
    /// statistics (the loop adds its period, the sink its own counts). Allocation-free.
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
            flags: 0,
        };
        if let Some(plan) = &self.current {
            let t = plan.schedule_time(now_ns);
            status.schedule_id = plan.schedule_id;
            status.robot_count = plan.robots.len().min(MAX_ROBOTS) as u32;
            for (slot, robot) in status.progress.iter_mut().zip(&plan.robots) {
                *slot = (robot.profile.state_at(t).s / robot.path.length()) as f32;
            }
        }
        status
    }

    /// The running plan.
    pub fn current(&self) -> Option<&Arc<ActivePlan>> {
        self.current.as_ref()
    }

    /// Computes the setpoints for `now_ns`, first swapping in a pending plan whose take-over
    /// time has come (the plan it displaces waits for [`Executor::retire`]). Allocation-free.
    pub fn tick(&mut self, now_ns: u64) -> TickOutcome<'_> {
        self.promote(now_ns);
        self.tick += 1;
        self.setpoints.clear();
        let mut took_over = false;
        if let Some(plan) = &self.current {
            took_over = plan.schedule_id != self.announced;
            self.announced = plan.schedule_id;
            let t = plan.schedule_time(now_ns);
            for robot in plan.robots.iter().take(MAX_ROBOTS) {
                let state = robot.profile.state_at(t);
                let pose = robot.path.pose_at(state.s);
                // Capacity equals MAX_ROBOTS, the most robots a plan can hold.
                let _ = self.setpoints.push(SetpointMsg {
                    version: MESSAGE_VERSION,
                    reserved: 0,
                    schedule_id: plan.schedule_id,
                    tick: self.tick,
                    stamp_ns: now_ns,
                    sent_ns: 0,
                    t,
                    s: state.s,
                    v: state.v,
                    a: state.a,
                    pose: [pose.x, pose.y, pose.theta],
                    curvature: robot.path.curvature_at(state.s),
                    valid_until_ns: now_ns.saturating_add(self.horizon_ns),
                    v_max: robot.limits.v_max,
                    a_max: robot.limits.a_max,
                    d_max: robot.limits.d_max,
                });
            }
        }
        TickOutcome {
            setpoints: &self.setpoints,
            took_over: self.current.as_ref().filter(|_| took_over),
        }
    }
}
