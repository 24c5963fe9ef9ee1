//! Gates: the crossing order of a schedule as conditions on the robots' real progress.
//!
//! Every collision zone of a schedule is crossed in one order. A [`Gate`] states it for the
//! robot that crosses later: it must not be commanded past `stop_s` on its own path until the
//! gate is released, by the earlier robot's *measured* arc length reaching `past_s`
//! ([`Release::Robot`]) or, for a moving obstacle (which does not wait), by the obstacle's
//! known timing ([`Release::Obstacle`]). Holding robots only at gates cannot deadlock: the
//! order comes from a feasible schedule and is acyclic (`planner/METHOD.md`, section 5).
//!
//! When to use: the planner derives gates from its zones and schedule
//! (`kinofleet_planner::gates`); the executor enforces them every tick
//! (`kinofleet_executor::gating`). They travel inside the schedule message.
//!
//! - [`envelope`]: one tick of a commanded double integrator that can always stop before
//!   its next unreleased stop line.
//! - [`rejoin`]: how a command that has left its schedule follows it again (the executor
//!   runs it every tick; the planner runs it ahead to predict where the command will be).

pub mod envelope;
pub mod rejoin;

/// Most gates one schedule carries.
pub const MAX_GATES: usize = 4096;

/// What releases a gate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Release {
    /// Robot `robot` (index in the schedule) crosses the zone first: released once its
    /// measured arc length has reached `past_s` (it has left the zone).
    Robot {
        /// The earlier robot.
        robot: usize,
        /// The zone's end on its path, m.
        past_s: f64,
    },
    /// A moving obstacle occupies the zone from schedule time `enters` to `leaves`. The robot
    /// may cross before it only if it will have cleared the zone (`Gate::clear_s`) by
    /// `enters`; otherwise it waits until `leaves`.
    Obstacle {
        /// Schedule time the obstacle enters the zone, s.
        enters: f64,
        /// Schedule time it has left, s.
        leaves: f64,
    },
}

/// One crossing condition of a schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gate {
    /// The robot held (index in the schedule).
    pub robot: usize,
    /// The stop line on its path: it is never commanded past it before release, m.
    pub stop_s: f64,
    /// The zone's end on its own path, m.
    pub clear_s: f64,
    /// What releases it.
    pub release: Release,
}

/// Why a gate is invalid for its schedule. `gate` indexes the gate list.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GateError {
    /// A robot index is not in the schedule (or a robot gates itself).
    #[error("gates[{gate}].{field} = {index} is not another robot of the schedule")]
    BadRobot {
        /// Gate index.
        gate: usize,
        /// `robot` or `other`.
        field: &'static str,
        /// The index given.
        index: usize,
    },
    /// An arc length or time is not finite, or lies outside its path or order.
    #[error("gates[{gate}].{field} = {value} is out of range")]
    OutOfRange {
        /// Gate index.
        gate: usize,
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
}

impl Gate {
    /// Checks the gate against the path lengths of its schedule (`lengths[i]`: robot `i`).
    pub fn validate(&self, gate: usize, lengths: &[f64]) -> Result<(), GateError> {
        let Some(&length) = lengths.get(self.robot) else {
            return Err(GateError::BadRobot {
                gate,
                field: "robot",
                index: self.robot,
            });
        };
        let range = |field: &'static str, value: f64, lo: f64, hi: f64| {
            if value.is_finite() && lo <= value && value <= hi {
                Ok(())
            } else {
                Err(GateError::OutOfRange { gate, field, value })
            }
        };
        range("stop_s", self.stop_s, 0.0, length)?;
        range("clear_s", self.clear_s, self.stop_s, length)?;
        match self.release {
            Release::Robot { robot, past_s } => {
                let other = lengths.get(robot).filter(|_| robot != self.robot);
                let Some(&other_length) = other else {
                    return Err(GateError::BadRobot {
                        gate,
                        field: "other",
                        index: robot,
                    });
                };
                range("past_s", past_s, 0.0, other_length)
            }
            Release::Obstacle { enters, leaves } => {
                range("enters", enters, f64::NEG_INFINITY, f64::MAX)?;
                range("leaves", leaves, enters, f64::MAX)
            }
        }
    }
}
