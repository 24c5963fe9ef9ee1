//! Plans the loop executes, prepared off the loop path.

use kinofleet_shared::dynamics::Limits;
use kinofleet_shared::gating::{Gate, Release};
use kinofleet_shared::ipc::{DecodeError, DecodedSchedule, ScheduleMsg, decode_schedule};
use kinofleet_shared::path::Path;
use kinofleet_shared::profile::Profile;
use kinofleet_shared::time::ScheduleClock;
use std::sync::Arc;

/// One robot's motion and path, ready for allocation-free evaluation.
#[derive(Debug, Clone)]
pub struct RobotTrack {
    /// Robot id.
    pub id: String,
    /// Its validated motion.
    pub profile: Profile,
    /// Its path.
    pub path: Path,
    /// Its limits (sent with every setpoint for the endpoint's watchdog).
    pub limits: Limits,
}

/// A validated schedule the loop can run.
#[derive(Debug, Clone)]
pub struct ActivePlan {
    /// Schedule id.
    pub schedule_id: u64,
    /// Schedule time of monotonic instants (its start and the executor's time scale).
    pub clock: ScheduleClock,
    /// Monotonic time (ns) from which it replaces the running plan.
    pub takes_over_ns: u64,
    /// The robots.
    pub robots: Vec<RobotTrack>,
    /// The crossing order as gates on the robots' real progress.
    pub gates: Vec<Gate>,
    /// Per robot, the indices of the gates that hold it, by stop line (nearest first).
    pub robot_gates: Vec<Vec<usize>>,
    /// Per robot, the indices of the robot gates it releases, by release point (first
    /// first): the loop releases them with a cursor, in the order its progress reaches them.
    pub released_by: Vec<Vec<usize>>,
    /// The obstacle gates, by the time their obstacle has left (first first).
    pub obstacle_gates: Vec<usize>,
    /// Per robot, the indices of its obstacle gates, by stop line.
    pub robot_obstacle_gates: Vec<Vec<usize>>,
    /// Per gate, the schedule's slack there: how long after the first robot leaves the zone
    /// the held robot reaches its stop line, s (0 for obstacle gates). A held robot need
    /// only take on the first robot's delay beyond it.
    pub gate_slack: Vec<f64>,
    /// Whether every robot's clock restarts at the fleet's when it takes over (it was planned
    /// from the robots' measured delays).
    pub resets_clocks: bool,
}

/// Whether one of `plans` is schedule `id`. Both consumers of schedules (the loop and the
/// VDA 5050 master control) ignore a schedule they already hold: the schedule service
/// publishes the one that runs again after a refused take-over, and a late subscriber
/// receives it from the history.
pub fn holds_schedule<'p>(plans: impl IntoIterator<Item = &'p Arc<ActivePlan>>, id: u64) -> bool {
    plans.into_iter().any(|p| p.schedule_id == id)
}

impl ActivePlan {
    /// From a decoded schedule, run `time_scale` times faster than real time. A switch time
    /// of 0 means "from the start".
    pub fn new(schedule: DecodedSchedule, time_scale: f64) -> ActivePlan {
        let gate_slack = schedule
            .gates
            .iter()
            .map(|g| match g.release {
                Release::Robot { robot, past_s } => {
                    let arrives = schedule.robots[g.robot].profile.time_reaching(g.stop_s);
                    let leaves = schedule.robots[robot].profile.time_leaving(past_s);
                    (arrives - leaves).max(0.0)
                }
                Release::Obstacle { .. } => 0.0,
            })
            .collect();
        let mut plan = ActivePlan {
            gate_slack,
            resets_clocks: schedule.resets_clocks,
            gates: schedule.gates,
            robot_gates: Vec::new(),
            released_by: Vec::new(),
            obstacle_gates: Vec::new(),
            robot_obstacle_gates: Vec::new(),
            schedule_id: schedule.schedule_id,
            clock: ScheduleClock::new(schedule.start_ns, time_scale),
            takes_over_ns: if schedule.switch_ns == 0 {
                schedule.start_ns
            } else {
                schedule.switch_ns
            },
            robots: schedule
                .robots
                .into_iter()
                .map(|r| RobotTrack {
                    id: r.id,
                    profile: r.profile,
                    path: r.path,
                    limits: r.limits,
                })
                .collect(),
        };
        plan.index_gates();
        plan
    }

    /// Builds the gate indices ([`ActivePlan::robot_gates`], [`ActivePlan::released_by`],
    /// [`ActivePlan::obstacle_gates`]) from [`ActivePlan::gates`]. Allocates: off the loop.
    ///
    /// When to use: after changing `gates` (tests, benchmarks); [`ActivePlan::new`] calls it.
    pub fn index_gates(&mut self) {
        let n = self.robots.len();
        let gates = &self.gates;
        let by = |key: fn(&Gate) -> f64| {
            move |x: &usize, y: &usize| key(&gates[*x]).total_cmp(&key(&gates[*y]))
        };
        self.robot_gates = vec![Vec::new(); n];
        self.released_by = vec![Vec::new(); n];
        self.obstacle_gates = Vec::new();
        for (g, gate) in gates.iter().enumerate() {
            if let Some(list) = self.robot_gates.get_mut(gate.robot) {
                list.push(g);
            }
            match gate.release {
                Release::Robot { robot, .. } => {
                    if let Some(list) = self.released_by.get_mut(robot) {
                        list.push(g);
                    }
                }
                Release::Obstacle { .. } => self.obstacle_gates.push(g),
            }
        }
        for list in &mut self.robot_gates {
            list.sort_by(by(|g| g.stop_s));
        }
        self.robot_obstacle_gates = self
            .robot_gates
            .iter()
            .map(|list| {
                list.iter()
                    .copied()
                    .filter(|&g| matches!(gates[g].release, Release::Obstacle { .. }))
                    .collect()
            })
            .collect();
        let past = |g: &Gate| match g.release {
            Release::Robot { past_s, .. } => past_s,
            Release::Obstacle { leaves, .. } => leaves,
        };
        for list in &mut self.released_by {
            list.sort_by(by(past));
        }
        self.obstacle_gates.sort_by(by(past));
    }

    /// Validates a received message into a shareable plan (allocates: call off the loop).
    pub fn from_message(
        msg: &ScheduleMsg,
        time_scale: f64,
    ) -> Result<Arc<ActivePlan>, DecodeError> {
        decode_schedule(msg).map(|d| Arc::new(ActivePlan::new(d, time_scale)))
    }

    /// Schedule time (s) at monotonic time `now_ns` (negative before the start).
    pub fn schedule_time(&self, now_ns: u64) -> f64 {
        self.clock.schedule_time(now_ns)
    }

    /// Whether every robot has arrived at `now_ns`.
    pub fn finished(&self, now_ns: u64) -> bool {
        let t = self.schedule_time(now_ns);
        self.robots.iter().all(|r| t >= r.profile.arrival_time())
    }
}
