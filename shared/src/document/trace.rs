use serde::{Deserialize, Serialize};

/// The `format` value of a version-1 trace.
pub const TRACE_FORMAT: &str = "kinofleet-trace/1";

/// What robots actually did: sampled poses and speeds of every robot, as recorded by their
/// endpoints (`kinofleet-sim`), for `kinofleet-planner check-trace` to verify.
///
/// Times are schedule seconds since the first schedule's start (the epoch stays the same
/// across replanned schedules), so a trace lines up with the scenario's moving obstacles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TraceDoc {
    /// Must be [`TRACE_FORMAT`].
    pub format: String,
    /// The scenario's name.
    pub scenario: String,
    /// Schedule seconds per real second during the recording.
    pub time_scale: f64,
    /// One entry per recorded robot.
    pub robots: Vec<RobotTraceDoc>,
    /// Setpoint latency, executor publish to endpoint receive, ns (real time).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub setpoint_latency_ns: Option<LatencyDoc>,
    /// Every schedule the endpoints received setpoints from, with the CLOCK_MONOTONIC time
    /// the executor published its first one: when the schedule really took over.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub takeovers: Vec<TakeoverDoc>,
}

/// When a schedule took over: its first setpoint's publication.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TakeoverDoc {
    /// The schedule id.
    pub schedule_id: u64,
    /// CLOCK_MONOTONIC time the executor published its first setpoint, ns.
    pub first_setpoint_ns: u64,
}

/// Percentiles of a latency, ns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LatencyDoc {
    /// Samples.
    pub count: u64,
    /// Median.
    pub p50: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Largest.
    pub max: u64,
}

/// One robot's recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotTraceDoc {
    /// The robot's id.
    pub id: String,
    /// End pose `[x, y, heading]` of the last path it was given (replanning may change it).
    pub goal: [f64; 3],
    /// Samples in increasing time.
    pub samples: Vec<TraceSample>,
}

/// One sample, written as the array `[t, x, y, heading, s, v, setpoint_t, setpoint_v, error]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "[f64; 9]", into = "[f64; 9]")]
pub struct TraceSample {
    /// Schedule time, s.
    pub t: f64,
    /// Measured pose `[x, y, heading]`.
    pub pose: [f64; 3],
    /// Arc length along the path of the schedule being tracked, m.
    pub s: f64,
    /// Measured speed, m/s.
    pub v: f64,
    /// Schedule time of the last setpoint received by `t`, s.
    pub setpoint_t: f64,
    /// Speed of that setpoint, m/s.
    pub setpoint_v: f64,
    /// Tracking error (largest footprint vertex displacement from the setpoint pose), m.
    pub error: f64,
}

impl From<[f64; 9]> for TraceSample {
    fn from(a: [f64; 9]) -> TraceSample {
        TraceSample {
            t: a[0],
            pose: [a[1], a[2], a[3]],
            s: a[4],
            v: a[5],
            setpoint_t: a[6],
            setpoint_v: a[7],
            error: a[8],
        }
    }
}

impl From<TraceSample> for [f64; 9] {
    fn from(s: TraceSample) -> [f64; 9] {
        [
            s.t,
            s.pose[0],
            s.pose[1],
            s.pose[2],
            s.s,
            s.v,
            s.setpoint_t,
            s.setpoint_v,
            s.error,
        ]
    }
}
