//! One executor tick: plan take-over at exactly its stated time, and every robot's setpoint.

use crate::plan::ActivePlan;
use crate::stats::{LoopStats, Percentiles};
use kinofleet_shared::ipc::{ExecutorStatusMsg, MAX_ROBOTS, MESSAGE_VERSION, SetpointMsg};
use std::sync::Arc;

/// Most plans waiting for their take-over time.
pub const PENDING_PLANS: usize = 4;

/// The executor's state between ticks: a running plan and up to [`PENDING_PLANS`] plans
/// waiting for their take-over times (replans in a row), in take-over order.
#[derive(Debug, Default)]
pub struct Executor {
    current: Option<Arc<ActivePlan>>,
    pending: heapless::Vec<Arc<ActivePlan>, PENDING_PLANS>,
    /// A plan displaced by a take-over, until the next tick hands it out.
    displaced: Option<Arc<ActivePlan>>,
    setpoints: heapless::Vec<SetpointMsg, MAX_ROBOTS>,
    tick: u64,
}

impl Executor {
    /// An executor with no plan.
    pub fn new() -> Executor {
        Executor::default()
    }

    /// Accepts a new plan. It becomes current at the first tick at or after its take-over
    /// time (at once when nothing runs yet). A plan supersedes pending plans that would take
    /// over at or after it (it was planned later and continues what runs before it). Returns
    /// the plans it displaces, for the caller to retire off the loop. Allocation-free.
    pub fn offer(
        &mut self,
        plan: Arc<ActivePlan>,
    ) -> heapless::Vec<Arc<ActivePlan>, PENDING_PLANS> {
        let mut displaced = heapless::Vec::new();
        if self.current.is_none() {
            self.current = Some(plan);
            return displaced;
        }
        while self
            .pending
            .last()
            .is_some_and(|p| p.takes_over_ns >= plan.takes_over_ns)
        {
            if let Some(old) = self.pending.pop() {
                let _ = displaced.push(old);
            }
        }
        if self.pending.is_full() {
            // Keep the latest plan: drop the oldest waiting one.
            let _ = displaced.push(self.pending.remove(0));
        }
        let _ = self.pending.push(plan);
        displaced
    }

    /// Makes the first pending plan current if its take-over time has come. The displaced
    /// plan is handed out by the next [`Executor::tick`].
    pub fn promote(&mut self, now_ns: u64) {
        if self.displaced.is_none()
            && self
                .pending
                .first()
                .is_some_and(|p| now_ns >= p.takes_over_ns)
        {
            let next = self.pending.remove(0);
            self.displaced = self.current.replace(next);
        }
    }

    /// Whether the running plan has finished at `now_ns` and nothing is pending.
    pub fn idle_after(&self, now_ns: u64) -> bool {
        self.pending.is_empty() && self.current.as_ref().is_some_and(|p| p.finished(now_ns))
    }

    /// A status: running schedule, each robot's progress along its path at `now_ns`, loop
    /// statistics. Allocation-free.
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
    /// time has come. Returns the setpoints and the plan retired by the swap (to be dropped off
    /// the loop). Allocation-free.
    pub fn tick(&mut self, now_ns: u64) -> (&[SetpointMsg], Option<Arc<ActivePlan>>) {
        self.promote(now_ns);
        let retired = self.displaced.take();
        self.tick += 1;
        self.setpoints.clear();
        if let Some(plan) = &self.current {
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
                });
            }
        }
        (&self.setpoints, retired)
    }
}
