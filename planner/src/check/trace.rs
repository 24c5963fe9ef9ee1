//! Checking what robots actually did: `kinofleet-planner check-trace` verifies a recorded
//! trace (formats: [`TraceDoc`]) for collisions, arrival, position continuity and setpoint
//! speed continuity.
//!
//! Like the schedule check it shares nothing with zones, segments or timing: it places every
//! robot's real footprint at its recorded pose (linearly interpolated between samples, on the
//! same 1 ms grid) and tests every pair, and every robot against the moving obstacles.

use super::{Motion, Mover, Violation, push_moving_obstacles, sweep};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{TRACE_FORMAT, TraceDoc, TraceSample};
use kinofleet_shared::path::{Pose, wrap_angle};
use std::collections::HashMap;
use std::fmt;

/// Default distance from the goal within which a robot counts as arrived, m.
pub const DEFAULT_ARRIVAL_TOLERANCE: f64 = 0.02;
/// Position change between samples allowed beyond top speed times the interval, m: a
/// replanned path joins within 2 cm of the robot (the replanner's join tolerance).
pub const JUMP_SLACK: f64 = 0.025;
/// Slack on the setpoint speed change between samples, m/s (rounding of recorded values).
const SPEED_SLACK: f64 = 1e-6;

/// One way a trace fails.
#[derive(Debug, Clone, PartialEq)]
pub enum TraceViolation {
    /// Wrong `format`.
    Format(String),
    /// The trace names another scenario.
    ScenarioName(String),
    /// A scenario robot has no recording.
    MissingRobot(String),
    /// A recording names no scenario robot, or a robot twice.
    UnknownOrDuplicateRobot(String),
    /// A sample is not finite or goes back in time.
    BadSample {
        /// Robot id.
        id: String,
        /// Sample index.
        index: usize,
    },
    /// The robot's last sample is not at its goal, at rest.
    NotArrived {
        /// Robot id.
        id: String,
        /// Distance from the goal at the end, m.
        distance: f64,
        /// Speed at the end, m/s.
        speed: f64,
    },
    /// The setpoint speed jumped more than the robot's acceleration allows.
    SetpointJump {
        /// Robot id.
        id: String,
        /// Time of the later sample, s.
        t: f64,
        /// Speed change, m/s.
        dv: f64,
        /// Largest change its limits allow over the interval, m/s.
        allowed: f64,
    },
    /// The robot moved farther between two samples than its top speed allows (plus
    /// [`JUMP_SLACK`]): a teleport, for example a bad join of a replanned path.
    PositionJump {
        /// Robot id.
        id: String,
        /// Time of the later sample, s.
        t: f64,
        /// Distance between the samples, m.
        jump: f64,
        /// Largest distance allowed, m.
        allowed: f64,
    },
    /// Two footprints overlapped.
    Overlap(Violation),
}

impl fmt::Display for TraceViolation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TraceViolation::Format(found) => {
                write!(f, "`format` must be {TRACE_FORMAT:?}, got {found:?}")
            }
            TraceViolation::ScenarioName(found) => {
                write!(f, "trace is for scenario {found:?}")
            }
            TraceViolation::MissingRobot(id) => write!(f, "robot {id:?} has no recording"),
            TraceViolation::UnknownOrDuplicateRobot(id) => {
                write!(f, "recording {id:?} is unknown or repeated")
            }
            TraceViolation::BadSample { id, index } => write!(
                f,
                "robot {id:?}: samples[{index}] is not finite or goes back in time"
            ),
            TraceViolation::NotArrived {
                id,
                distance,
                speed,
            } => write!(
                f,
                "robot {id:?} ends {distance:.3} m from its goal at {speed:.3} m/s"
            ),
            TraceViolation::SetpointJump { id, t, dv, allowed } => write!(
                f,
                "robot {id:?}: setpoint speed changes by {dv:.4} m/s before t = {t:.3} s, more than its limits allow ({allowed:.4} m/s)"
            ),
            TraceViolation::PositionJump {
                id,
                t,
                jump,
                allowed,
            } => write!(
                f,
                "robot {id:?} jumps {jump:.4} m before t = {t:.3} s, more than its top speed allows ({allowed:.4} m)"
            ),
            TraceViolation::Overlap(v) => v.fmt(f),
        }
    }
}

/// What `check_trace` found.
#[derive(Debug, Clone)]
pub struct TraceReport {
    /// Every violation found.
    pub violations: Vec<TraceViolation>,
    /// Time steps of the overlap sweep.
    pub steps: usize,
    /// End of the swept interval, s.
    pub until: f64,
    /// Per recorded robot: the time from which it stays within the arrival tolerance of its
    /// goal (`None`: it never does).
    pub arrivals: Vec<(String, Option<f64>)>,
    /// Largest tracking error recorded, m, and whose.
    pub worst_error: (String, f64),
}

impl TraceReport {
    /// Whether the trace is collision-free, complete and continuous.
    pub fn is_valid(&self) -> bool {
        self.violations.is_empty()
    }

    /// The achieved makespan: the last arrival (`None` if a robot never arrived).
    pub fn makespan(&self) -> Option<f64> {
        self.arrivals
            .iter()
            .try_fold(0.0_f64, |m, (_, a)| a.map(|a| m.max(a)))
    }
}

/// The recorded pose at `t` (held before the first and after the last sample) and the
/// recorded arc length, for reports.
pub(super) fn interpolate(samples: &[TraceSample], t: f64) -> (Pose, f64) {
    let pose = |p: [f64; 3]| Pose::new(p[0], p[1], p[2]);
    let k = samples.partition_point(|s| s.t <= t);
    match (
        k.checked_sub(1).and_then(|i| samples.get(i)),
        samples.get(k),
    ) {
        (Some(a), Some(b)) if b.t > a.t => {
            let w = (t - a.t) / (b.t - a.t);
            let lerp = |x: f64, y: f64| x + w * (y - x);
            let heading = a.pose[2] + w * wrap_angle(b.pose[2] - a.pose[2]);
            (
                Pose::new(
                    lerp(a.pose[0], b.pose[0]),
                    lerp(a.pose[1], b.pose[1]),
                    heading,
                ),
                lerp(a.s, b.s),
            )
        }
        (Some(a), _) => (pose(a.pose), a.s),
        (None, Some(b)) => (pose(b.pose), b.s),
        (None, None) => (Pose::new(0.0, 0.0, 0.0), 0.0),
    }
}

fn samples_are_sane(samples: &[TraceSample]) -> Result<(), usize> {
    let mut last = f64::NEG_INFINITY;
    for (i, s) in samples.iter().enumerate() {
        let finite = [s.t, s.s, s.v, s.setpoint_t, s.setpoint_v, s.error]
            .iter()
            .chain(&s.pose)
            .all(|x| x.is_finite());
        if !finite || !(s.t > last) {
            return Err(i);
        }
        last = s.t;
    }
    if samples.is_empty() { Err(0) } else { Ok(()) }
}

/// Checks `trace` against `fleet`: real footprints never overlap (swept every `time_step`
/// seconds), every robot ends within `arrival_tolerance` of its goal at rest, and no robot's
/// setpoint speed jumps faster than its acceleration limits.
pub fn check_trace(
    fleet: &Fleet,
    trace: &TraceDoc,
    time_step: f64,
    arrival_tolerance: f64,
) -> TraceReport {
    let mut violations = Vec::new();
    if trace.format != TRACE_FORMAT {
        violations.push(TraceViolation::Format(trace.format.clone()));
    }
    if trace.scenario != fleet.name {
        violations.push(TraceViolation::ScenarioName(trace.scenario.clone()));
    }
    let mut recordings = HashMap::new();
    for r in &trace.robots {
        let known = fleet.robots.iter().any(|robot| robot.body.id == r.id);
        if !known || recordings.insert(r.id.as_str(), r).is_some() {
            violations.push(TraceViolation::UnknownOrDuplicateRobot(r.id.clone()));
        }
    }
    let mut movers = Vec::new();
    let mut arrivals = Vec::new();
    let mut worst_error = (String::new(), 0.0);
    for robot in &fleet.robots {
        let id = &robot.body.id;
        let Some(recording) = recordings.get(id.as_str()) else {
            violations.push(TraceViolation::MissingRobot(id.clone()));
            continue;
        };
        let samples = &recording.samples;
        if let Err(index) = samples_are_sane(samples) {
            violations.push(TraceViolation::BadSample {
                id: id.clone(),
                index,
            });
            continue;
        }
        let limits = &robot.dynamics.limits;
        let steepest = limits.a_max.max(limits.d_max);
        // Consecutive samples: setpoint speed within the acceleration limits (setpoints of
        // replanned schedules continue the same clock), position within the top speed.
        let (mut speed_jump, mut position_jump) = (None, None);
        for pair in samples.windows(2) {
            let dv = (pair[1].setpoint_v - pair[0].setpoint_v).abs();
            let allowed = steepest * (pair[1].setpoint_t - pair[0].setpoint_t).abs() + SPEED_SLACK;
            if speed_jump.is_none() && dv > allowed {
                speed_jump = Some(TraceViolation::SetpointJump {
                    id: id.clone(),
                    t: pair[1].setpoint_t,
                    dv,
                    allowed,
                });
            }
            let jump = (pair[1].pose[0] - pair[0].pose[0]).hypot(pair[1].pose[1] - pair[0].pose[1]);
            let allowed = limits.v_max * (pair[1].t - pair[0].t) * 1.01 + JUMP_SLACK;
            if position_jump.is_none() && jump > allowed {
                position_jump = Some(TraceViolation::PositionJump {
                    id: id.clone(),
                    t: pair[1].t,
                    jump,
                    allowed,
                });
            }
        }
        violations.extend(speed_jump.into_iter().chain(position_jump));
        let goal = recording.goal;
        let off_goal = |s: &TraceSample| (s.pose[0] - goal[0]).hypot(s.pose[1] - goal[1]);
        let last = samples[samples.len() - 1];
        if off_goal(&last) > arrival_tolerance || last.v.abs() > arrival_tolerance {
            violations.push(TraceViolation::NotArrived {
                id: id.clone(),
                distance: off_goal(&last),
                speed: last.v,
            });
            arrivals.push((id.clone(), None));
        } else {
            let first_settled = samples
                .iter()
                .rposition(|s| off_goal(s) > arrival_tolerance)
                .map_or(0, |i| i + 1);
            arrivals.push((id.clone(), Some(samples[first_settled].t)));
        }
        for s in samples {
            if s.error > worst_error.1 {
                worst_error = (id.clone(), s.error);
            }
        }
        movers.push(Mover {
            name: format!("robot {id:?}"),
            is_robot: true,
            footprint: &robot.body.footprint,
            motion: Motion::Recorded(samples),
        });
    }
    push_moving_obstacles(fleet, &mut movers);
    let (overlaps, steps, until) = sweep(&movers, time_step, 0.0);
    violations.extend(overlaps.into_iter().map(TraceViolation::Overlap));
    TraceReport {
        violations,
        steps,
        until,
        arrivals,
        worst_error,
    }
}
