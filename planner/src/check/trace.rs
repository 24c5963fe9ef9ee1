//! Checking what robots actually did: `kinofleet-planner check-trace` verifies a recorded
//! trace (formats: [`TraceDoc`]) and is the judge of every end-to-end run, so it has no blind
//! spot it does not report:
//!
//! - collisions: every robot's real footprint at its recorded pose (linearly interpolated
//!   between samples, on a 1 ms grid) against every other robot and every moving obstacle;
//! - coverage: a gap in a robot's samples longer than [`MAX_GAP_STEPS`] recording steps, a
//!   recording that starts late or ends early against the others, and a trace whose recorder
//!   died (no end line) are each reported with the uncovered span, never interpolated over;
//! - continuity: setpoint time never runs backwards, setpoint speed changes within the
//!   acceleration limits, positions move no farther than the top speed allows;
//! - limits: measured speed within `v_max` and measured acceleration within the limits, with
//!   the stated tolerances [`SPEED_TOLERANCE`], [`ACCEL_TOLERANCE`] and [`ACCEL_ALLOWANCE`];
//! - tracking: the recorded tracking error within the margin the plan used (when given);
//! - arrival: every robot ends within the arrival tolerance of its goal, at rest; the
//!   achieved makespan is reported against the planned one.
//!
//! Like the schedule check it shares nothing with zones, segments or timing.

use super::{Motion, Mover, Violation, push_moving_obstacles, sweep};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{
    TRACE_FORMAT, TRACE_FORMAT_V1, TRACE_FORMAT_V2, TraceDoc, TraceSample,
};
use kinofleet_shared::dynamics::Limits;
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
/// Longest gap between two samples of a robot, in recording steps, before it is reported.
pub const MAX_GAP_STEPS: f64 = 4.0;
/// Measured speed allowed above `v_max`, as a fraction of it (a real drive's speed control
/// overshoots a little; the simulated vehicles never exceed `v_max`).
pub const SPEED_TOLERANCE: f64 = 0.02;
/// Measured acceleration allowed beyond the limits, as a fraction of them: a drive corrects
/// its tracking lag with some headroom over the plan's limits (the simulated vehicles use
/// 25 %).
pub const ACCEL_TOLERANCE: f64 = 0.5;
/// Measured acceleration allowed beyond that, m/s^2: the simulated disturbance (or a real
/// vehicle's slope and wheel slip) comes on top of the drive's limited acceleration.
pub const ACCEL_ALLOWANCE: f64 = 0.3;
/// Slack on "setpoint time never runs backwards", s (rounding of recorded values).
const CLOCK_SLACK: f64 = 1e-9;

/// What to check a trace against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceCheckConfig {
    /// Time step of the overlap sweep, s.
    pub time_step: f64,
    /// Distance from the goal within which a robot counts as arrived, m.
    pub arrival_tolerance: f64,
    /// The tracking margin the plan used, m (`None`: tracking error not judged).
    pub tracking_margin: Option<f64>,
}

impl Default for TraceCheckConfig {
    fn default() -> Self {
        TraceCheckConfig {
            time_step: super::DEFAULT_TIME_STEP,
            arrival_tolerance: DEFAULT_ARRIVAL_TOLERANCE,
            tracking_margin: None,
        }
    }
}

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
    /// The robot's samples have a gap: its motion in between is unknown.
    Gap {
        /// Robot id.
        id: String,
        /// Last sample before the gap, s.
        from: f64,
        /// First sample after it, s.
        to: f64,
    },
    /// The robot's recording covers less than the others': it starts late or ends early.
    Uncovered {
        /// Robot id.
        id: String,
        /// Start of the span without samples, s.
        from: f64,
        /// Its end, s.
        to: f64,
    },
    /// The recorder did not end the trace (it died): what came after is unknown.
    Incomplete {
        /// Torn lines dropped while reading.
        torn_lines: usize,
    },
    /// The setpoint clock ran backwards between two samples.
    SetpointClockBackwards {
        /// Robot id.
        id: String,
        /// Time of the later sample, s.
        t: f64,
        /// Setpoint time before, s.
        before: f64,
        /// Setpoint time after, s.
        after: f64,
    },
    /// The measured speed exceeded `v_max` (beyond [`SPEED_TOLERANCE`]).
    Overspeed {
        /// Robot id.
        id: String,
        /// Time of the sample, s.
        t: f64,
        /// Measured speed, m/s.
        v: f64,
        /// Its `v_max`, m/s.
        v_max: f64,
    },
    /// The measured acceleration exceeded the limits (beyond [`ACCEL_TOLERANCE`] and
    /// [`ACCEL_ALLOWANCE`]).
    Overaccel {
        /// Robot id.
        id: String,
        /// Time of the later sample, s.
        t: f64,
        /// Measured acceleration, m/s^2 (negative: braking).
        a: f64,
        /// The limit it broke, m/s^2.
        limit: f64,
    },
    /// The tracking error exceeded the margin the plan used: the plan's guarantee is void.
    BeyondMargin {
        /// Robot id.
        id: String,
        /// Time of the sample, s.
        t: f64,
        /// Tracking error, m.
        error: f64,
        /// The margin, m.
        margin: f64,
    },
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
            TraceViolation::Gap { id, from, to } => write!(
                f,
                "robot {id:?} has no samples from t = {from:.3} s to {to:.3} s: its motion there is unknown"
            ),
            TraceViolation::Uncovered { id, from, to } => write!(
                f,
                "robot {id:?} is not recorded from t = {from:.3} s to {to:.3} s while others are"
            ),
            TraceViolation::Incomplete { torn_lines } => write!(
                f,
                "the trace was not ended by its recorder ({torn_lines} torn line(s)): the recording stops early"
            ),
            TraceViolation::SetpointClockBackwards {
                id,
                t,
                before,
                after,
            } => write!(
                f,
                "robot {id:?}: setpoint time runs backwards from {before:.4} s to {after:.4} s before t = {t:.3} s"
            ),
            TraceViolation::Overspeed { id, t, v, v_max } => write!(
                f,
                "robot {id:?} drives {v:.4} m/s at t = {t:.3} s, above its v_max {v_max} m/s"
            ),
            TraceViolation::Overaccel { id, t, a, limit } => write!(
                f,
                "robot {id:?} accelerates at {a:.3} m/s^2 before t = {t:.3} s, beyond its limit {limit} m/s^2"
            ),
            TraceViolation::BeyondMargin {
                id,
                t,
                error,
                margin,
            } => write!(
                f,
                "robot {id:?} tracks {error:.4} m off its setpoint at t = {t:.3} s, beyond the {margin} m margin the plan used"
            ),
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
    /// The planned makespan the recorder saw (the last schedule's), s.
    pub planned_makespan: Option<f64>,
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

/// Checks `trace` against `fleet` (see the module docs for every rule).
pub fn check_trace(fleet: &Fleet, trace: &TraceDoc, config: &TraceCheckConfig) -> TraceReport {
    let mut violations = check_document(fleet, trace);
    let recordings = recordings_by_id(fleet, trace, &mut violations);
    violations.extend(check_coverage(trace));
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
        let max_gap = MAX_GAP_STEPS * recording_step(trace, samples);
        violations.extend(check_continuity(id, samples, limits, max_gap));
        violations.extend(check_limits(id, samples, limits));
        if let Some(margin) = config.tracking_margin {
            violations.extend(check_tracking(id, samples, margin));
        }
        let (arrival, not_arrived) =
            check_arrival(id, samples, recording.goal, config.arrival_tolerance);
        violations.extend(not_arrived);
        arrivals.push((id.clone(), arrival));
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
    let (overlaps, steps, until) = sweep(&movers, config.time_step, 0.0);
    violations.extend(overlaps.into_iter().map(TraceViolation::Overlap));
    TraceReport {
        violations,
        steps,
        until,
        arrivals,
        worst_error,
        planned_makespan: trace.planned_makespan,
    }
}

/// Format, scenario name, and whether the recorder ended the trace.
fn check_document(fleet: &Fleet, trace: &TraceDoc) -> Vec<TraceViolation> {
    let mut violations = Vec::new();
    if ![TRACE_FORMAT, TRACE_FORMAT_V2, TRACE_FORMAT_V1].contains(&trace.format.as_str()) {
        violations.push(TraceViolation::Format(trace.format.clone()));
    }
    if trace.scenario != fleet.name {
        violations.push(TraceViolation::ScenarioName(trace.scenario.clone()));
    }
    if !trace.complete {
        violations.push(TraceViolation::Incomplete {
            torn_lines: trace.torn_lines,
        });
    }
    violations
}

/// Each scenario robot's recording; unknown and repeated recordings are reported.
fn recordings_by_id<'t>(
    fleet: &Fleet,
    trace: &'t TraceDoc,
    violations: &mut Vec<TraceViolation>,
) -> HashMap<&'t str, &'t kinofleet_shared::document::RobotTraceDoc> {
    let mut recordings = HashMap::new();
    for r in &trace.robots {
        let known = fleet.robots.iter().any(|robot| robot.body.id == r.id);
        if !known || recordings.insert(r.id.as_str(), r).is_some() {
            violations.push(TraceViolation::UnknownOrDuplicateRobot(r.id.clone()));
        }
    }
    recordings
}

/// The recording step: the trace's own, else the median sample interval.
fn recording_step(trace: &TraceDoc, samples: &[TraceSample]) -> f64 {
    if let Some(step) = trace.record_step.filter(|s| *s > 0.0) {
        return step;
    }
    let mut intervals: Vec<f64> = samples.windows(2).map(|w| w[1].t - w[0].t).collect();
    intervals.sort_by(f64::total_cmp);
    intervals
        .get(intervals.len() / 2)
        .copied()
        .unwrap_or(f64::INFINITY)
}

/// Robots recorded over less than the whole recording: a late start or an early end beyond
/// [`MAX_GAP_STEPS`] recording steps, against the earliest start and latest end of any robot.
fn check_coverage(trace: &TraceDoc) -> Vec<TraceViolation> {
    let spans: Vec<(&str, f64, f64, f64)> = trace
        .robots
        .iter()
        .filter_map(|r| {
            let (first, last) = (r.samples.first()?, r.samples.last()?);
            let slack = MAX_GAP_STEPS * recording_step(trace, &r.samples);
            Some((r.id.as_str(), first.t, last.t, slack))
        })
        .collect();
    let start = spans.iter().map(|s| s.1).fold(f64::INFINITY, f64::min);
    let end = spans.iter().map(|s| s.2).fold(f64::NEG_INFINITY, f64::max);
    let mut violations = Vec::new();
    for &(id, first, last, slack) in &spans {
        if first > start + slack {
            violations.push(TraceViolation::Uncovered {
                id: id.to_string(),
                from: start,
                to: first,
            });
        }
        if last < end - slack {
            violations.push(TraceViolation::Uncovered {
                id: id.to_string(),
                from: last,
                to: end,
            });
        }
    }
    violations
}

/// Consecutive samples: no gap longer than `max_gap`, setpoint time never backwards,
/// setpoint speed within the acceleration limits (setpoints of replanned schedules continue
/// the same clock), position within the top speed. The first violation of each kind.
fn check_continuity(
    id: &str,
    samples: &[TraceSample],
    limits: &Limits,
    max_gap: f64,
) -> Vec<TraceViolation> {
    let steepest = limits.a_max.max(limits.d_max);
    let (mut gap, mut clock, mut speed_jump, mut position_jump) = (None, None, None, None);
    for pair in samples.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        if gap.is_none() && b.t - a.t > max_gap {
            gap = Some(TraceViolation::Gap {
                id: id.to_string(),
                from: a.t,
                to: b.t,
            });
        }
        if clock.is_none() && b.setpoint_t < a.setpoint_t - CLOCK_SLACK {
            clock = Some(TraceViolation::SetpointClockBackwards {
                id: id.to_string(),
                t: b.t,
                before: a.setpoint_t,
                after: b.setpoint_t,
            });
        }
        let dv = (b.setpoint_v - a.setpoint_v).abs();
        let allowed = steepest * (b.setpoint_t - a.setpoint_t).abs() + SPEED_SLACK;
        if speed_jump.is_none() && dv > allowed {
            speed_jump = Some(TraceViolation::SetpointJump {
                id: id.to_string(),
                t: b.setpoint_t,
                dv,
                allowed,
            });
        }
        let jump = (b.pose[0] - a.pose[0]).hypot(b.pose[1] - a.pose[1]);
        let allowed = limits.v_max * (b.t - a.t) * 1.01 + JUMP_SLACK;
        if position_jump.is_none() && jump > allowed {
            position_jump = Some(TraceViolation::PositionJump {
                id: id.to_string(),
                t: b.t,
                jump,
                allowed,
            });
        }
    }
    [gap, clock, speed_jump, position_jump]
        .into_iter()
        .flatten()
        .collect()
}

/// Measured speed within `v_max` and measured acceleration within the limits, with the
/// stated tolerances. The first violation of each kind.
fn check_limits(id: &str, samples: &[TraceSample], limits: &Limits) -> Vec<TraceViolation> {
    let v_limit = limits.v_max * (1.0 + SPEED_TOLERANCE);
    let overspeed = samples
        .iter()
        .find(|s| s.v > v_limit)
        .map(|s| TraceViolation::Overspeed {
            id: id.to_string(),
            t: s.t,
            v: s.v,
            v_max: limits.v_max,
        });
    let overaccel = samples.windows(2).find_map(|w| {
        let dt = w[1].t - w[0].t;
        let a = (w[1].v - w[0].v) / dt;
        let limit = if a >= 0.0 { limits.a_max } else { limits.d_max };
        let allowed = limit * (1.0 + ACCEL_TOLERANCE) + ACCEL_ALLOWANCE;
        (dt > 0.0 && a.abs() > allowed).then(|| TraceViolation::Overaccel {
            id: id.to_string(),
            t: w[1].t,
            a,
            limit,
        })
    });
    overspeed.into_iter().chain(overaccel).collect()
}

/// The first sample whose tracking error exceeds `margin`.
fn check_tracking(id: &str, samples: &[TraceSample], margin: f64) -> Option<TraceViolation> {
    samples
        .iter()
        .find(|s| s.error > margin)
        .map(|s| TraceViolation::BeyondMargin {
            id: id.to_string(),
            t: s.t,
            error: s.error,
            margin,
        })
}

/// When the robot settled within `tolerance` of `goal` for good (`None`: it did not end
/// there at rest, which is reported).
fn check_arrival(
    id: &str,
    samples: &[TraceSample],
    goal: [f64; 3],
    tolerance: f64,
) -> (Option<f64>, Option<TraceViolation>) {
    let off_goal = |s: &TraceSample| (s.pose[0] - goal[0]).hypot(s.pose[1] - goal[1]);
    let last = samples[samples.len() - 1];
    if off_goal(&last) > tolerance || last.v.abs() > tolerance {
        let violation = TraceViolation::NotArrived {
            id: id.to_string(),
            distance: off_goal(&last),
            speed: last.v,
        };
        return (None, Some(violation));
    }
    let first_settled = samples
        .iter()
        .rposition(|s| off_goal(s) > tolerance)
        .map_or(0, |i| i + 1);
    (Some(samples[first_settled].t), None)
}
