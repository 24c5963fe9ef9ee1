//! One executor tick: plan take-over at exactly its stated time, and every robot's setpoint.

use crate::plan::ActivePlan;
use crate::stats::{LoopStats, Percentiles};
use kinofleet_shared::ipc::{ExecutorStatusMsg, MAX_ROBOTS, MESSAGE_VERSION, SetpointMsg};
use std::sync::Arc;

/// The executor's state between ticks. Holds at most a running and a pending plan.
#[derive(Debug, Default)]
pub struct Executor {
    current: Option<Arc<ActivePlan>>,
    pending: Option<Arc<ActivePlan>>,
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
    /// time (at once when nothing runs yet). Returns the plan it displaces from the pending
    /// slot, for the caller to retire off the loop.
    pub fn offer(&mut self, plan: Arc<ActivePlan>) -> Option<Arc<ActivePlan>> {
        if self.current.is_none() {
            return self.current.replace(plan);
        }
        self.pending.replace(plan)
    }

    /// Makes a pending plan current if its take-over time has come. The displaced plan is
    /// handed out by the next [`Executor::tick`].
    pub fn promote(&mut self, now_ns: u64) {
        if self
            .pending
            .as_ref()
            .is_some_and(|p| now_ns >= p.takes_over_ns)
        {
            self.displaced = std::mem::replace(&mut self.current, self.pending.take());
        }
    }

    /// Whether the running plan has finished at `now_ns` and nothing is pending.
    pub fn idle_after(&self, now_ns: u64) -> bool {
        self.pending.is_none() && self.current.as_ref().is_some_and(|p| p.finished(now_ns))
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
