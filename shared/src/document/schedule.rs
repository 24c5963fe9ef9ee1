use serde::{Deserialize, Serialize};

/// The `format` value of a version-1 schedule.
pub const SCHEDULE_FORMAT: &str = "kinofleet-schedule/1";

/// A schedule document: one phase list per robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleDoc {
    /// Must be [`SCHEDULE_FORMAT`].
    pub format: String,
    /// The scenario's name.
    pub scenario: String,
    /// The model the profiles come from, for example `setpoint`.
    pub model: String,
    /// Largest arrival time, s.
    pub makespan: f64,
    /// Proven lower bound on the optimal makespan, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower_bound: Option<f64>,
    /// One entry per scenario robot.
    pub robots: Vec<RobotScheduleDoc>,
    /// Free-form solver figures.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stats: Option<serde_json::Value>,
}

impl ScheduleDoc {
    /// The entry of robot `id`, if the schedule drives it.
    pub fn entry(&self, id: &str) -> Option<&RobotScheduleDoc> {
        self.robots.iter().find(|e| e.id == id)
    }
}

/// One robot's motion in a schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotScheduleDoc {
    /// The robot's id.
    pub id: String,
    /// Its path length, m.
    pub length: f64,
    /// Piecewise-constant acceleration phases.
    pub phases: Vec<Phase>,
}

/// One phase of piecewise-constant acceleration, holding from `t` to the next phase's `t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Phase {
    /// Start time, s.
    pub t: f64,
    /// Arc length at `t`, m.
    pub s: f64,
    /// Speed at `t`, m/s.
    pub v: f64,
    /// Acceleration during the phase, m/s^2.
    pub a: f64,
}
