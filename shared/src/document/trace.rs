//! Recorded traces: what robots actually did, for `kinofleet-planner check-trace`.
//!
//! A trace is streamed to disk as it is recorded ([`TraceWriter`], format
//! [`TRACE_FORMAT`], JSON Lines), so an endpoint that is killed leaves a readable trace up to
//! its death; [`TraceDoc::parse`] reads it back (and the single-document
//! [`TRACE_FORMAT_V1`] of earlier versions):
//!
//! ```text
//! {"format":"kinofleet-trace/3","scenario":"cross12","time_scale":4.0,"record_step":0.005}
//! {"robot":"r00","goal":[x,y,heading]}          a robot's goal, whenever it is (re)given one
//! {"robot":"r00","sample":[t,x,y,heading,s,v,setpoint_t,setpoint_v,error,sx,sy,sheading,clock,held]}
//! ...
//! {"end":{"planned_makespan":39.3,"setpoint_latency_ns":{...},"takeovers":[...]}}
//! ```
//!
//! A trace without its `end` line (the recorder died) reads with `complete: false`; a torn
//! last line (killed mid-write) is dropped and counted. Version 3 adds to every sample the setpoint
//! pose `[sx, sy, sheading]`, the robot's own schedule clock `clock` (it stands still while the
//! robot lags or is held) and `held` (1 when a gate held the robot, 0 otherwise); version-2
//! samples (9 values) still read, without them.

use serde::{Deserialize, Serialize};
use std::io::Write;

/// The `format` value of a streamed trace written now (version 3: samples carry the setpoint
/// pose).
pub const TRACE_FORMAT: &str = "kinofleet-trace/3";
/// The `format` value of a streamed version-2 trace (samples without the setpoint pose; still
/// read).
pub const TRACE_FORMAT_V2: &str = "kinofleet-trace/2";
/// The `format` value of a single-document version-1 trace (still read).
pub const TRACE_FORMAT_V1: &str = "kinofleet-trace/1";

/// What robots actually did: sampled poses and speeds of every robot, as recorded by their
/// endpoints (`kinofleet-sim`), for `kinofleet-planner check-trace` to verify.
///
/// Times are schedule seconds since the first schedule's start (the epoch stays the same
/// across replanned schedules), so a trace lines up with the scenario's moving obstacles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TraceDoc {
    /// [`TRACE_FORMAT`], or [`TRACE_FORMAT_V2`] / [`TRACE_FORMAT_V1`] of earlier versions.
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
    /// Schedule seconds between recorded samples (the recorder's step).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record_step: Option<f64>,
    /// Makespan of the last schedule the endpoints received, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planned_makespan: Option<f64>,
    /// Setpoints lost before the endpoints received them (streamed traces).
    #[serde(default, skip_serializing_if = "is_zero_u64")]
    pub lost_setpoints: u64,
    /// Times an endpoint's watchdog braked its robot (streamed traces).
    #[serde(default, skip_serializing_if = "is_zero_u64")]
    pub watchdog_stops: u64,
    /// Whether the recording ended cleanly (its `end` line was written).
    #[serde(default = "complete_by_default")]
    pub complete: bool,
    /// Torn lines dropped while reading (a recorder killed mid-write leaves one).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub torn_lines: usize,
}

fn complete_by_default() -> bool {
    true
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

fn is_zero_u64(n: &u64) -> bool {
    *n == 0
}

/// The header line of a streamed trace.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TraceHeader {
    format: String,
    scenario: String,
    time_scale: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    record_step: Option<f64>,
}

/// What a streamed trace's `end` line holds.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TraceEnd {
    /// Makespan of the last schedule the endpoints received, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planned_makespan: Option<f64>,
    /// Setpoint latency, executor publish to endpoint receive, ns.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub setpoint_latency_ns: Option<LatencyDoc>,
    /// When each schedule took over.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub takeovers: Vec<TakeoverDoc>,
    /// Setpoints lost before the endpoints received them (gaps in the executor's ticks).
    #[serde(default)]
    pub lost_setpoints: u64,
    /// Times an endpoint's watchdog braked its robot because its last setpoint expired.
    #[serde(default)]
    pub watchdog_stops: u64,
}

/// One body line of a streamed trace.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
enum TraceLine {
    Goal { robot: String, goal: [f64; 3] },
    Sample { robot: String, sample: TraceSample },
    End { end: TraceEnd },
}

/// Why a trace file cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum TraceReadError {
    /// The file is empty.
    #[error("the trace is empty")]
    Empty,
    /// The first line is neither a streamed header nor a version-1 document.
    #[error("not a kinofleet trace: {0}")]
    NotATrace(String),
    /// A line other than the last is malformed.
    #[error("line {line}: {reason}")]
    BadLine {
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        reason: String,
    },
}

impl TraceDoc {
    /// This trace with `other`'s recordings added: endpoints of one fleet that recorded
    /// separately (one process per robot group, or a restarted endpoint continuing a killed
    /// one's robot). A robot's samples are joined in time order; the result is complete only
    /// if `other` is, and counts are summed. `other`'s end figures (latency, take-overs)
    /// are kept only where this trace has none.
    pub fn merged_with(mut self, other: TraceDoc) -> TraceDoc {
        for robot in other.robots {
            match self.robots.iter_mut().find(|r| r.id == robot.id) {
                Some(mine) => {
                    mine.samples.extend(robot.samples);
                    mine.samples.sort_by(|a, b| a.t.total_cmp(&b.t));
                    mine.goal = robot.goal;
                }
                None => self.robots.push(robot),
            }
        }
        self.complete &= other.complete;
        self.torn_lines += other.torn_lines;
        self.lost_setpoints += other.lost_setpoints;
        self.watchdog_stops += other.watchdog_stops;
        self.setpoint_latency_ns = self.setpoint_latency_ns.or(other.setpoint_latency_ns);
        self.planned_makespan = self.planned_makespan.or(other.planned_makespan);
        self
    }

    /// Reads a trace: the streamed format line by line (a torn last line is dropped and
    /// counted; a missing `end` line leaves `complete` false), or a version-1 document.
    pub fn parse(text: &str) -> Result<TraceDoc, TraceReadError> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let Some((_, first)) = lines.next() else {
            return Err(TraceReadError::Empty);
        };
        let header: TraceHeader = match serde_json::from_str(first) {
            Ok(h) => h,
            // Not a header line: a version-1 document (one JSON value, possibly multi-line).
            Err(_) => {
                return serde_json::from_str(text)
                    .map_err(|e| TraceReadError::NotATrace(e.to_string()));
            }
        };
        let mut doc = TraceDoc {
            format: header.format,
            scenario: header.scenario,
            time_scale: header.time_scale,
            robots: Vec::new(),
            setpoint_latency_ns: None,
            takeovers: Vec::new(),
            record_step: header.record_step,
            planned_makespan: None,
            lost_setpoints: 0,
            watchdog_stops: 0,
            complete: false,
            torn_lines: 0,
        };
        let body: Vec<(usize, &str)> = lines.collect();
        for (k, (index, line)) in body.iter().enumerate() {
            let parsed = match serde_json::from_str::<TraceLine>(line) {
                Ok(p) => p,
                Err(_) if k + 1 == body.len() => {
                    doc.torn_lines += 1;
                    break;
                }
                Err(e) => {
                    return Err(TraceReadError::BadLine {
                        line: index + 1,
                        reason: e.to_string(),
                    });
                }
            };
            match parsed {
                TraceLine::Goal { robot, goal } => doc.robot_mut(&robot).goal = goal,
                TraceLine::Sample { robot, sample } => doc.robot_mut(&robot).samples.push(sample),
                TraceLine::End { end } => {
                    doc.planned_makespan = end.planned_makespan;
                    doc.setpoint_latency_ns = end.setpoint_latency_ns;
                    doc.takeovers = end.takeovers;
                    doc.lost_setpoints = end.lost_setpoints;
                    doc.watchdog_stops = end.watchdog_stops;
                    doc.complete = true;
                }
            }
        }
        Ok(doc)
    }

    fn robot_mut(&mut self, id: &str) -> &mut RobotTraceDoc {
        let i = match self.robots.iter().position(|r| r.id == id) {
            Some(i) => i,
            None => {
                self.robots.push(RobotTraceDoc {
                    id: id.to_string(),
                    goal: [0.0; 3],
                    samples: Vec::new(),
                });
                self.robots.len() - 1
            }
        };
        &mut self.robots[i]
    }
}

/// Streams a trace to a writer as it is recorded (see the module docs for the format).
///
/// When to use: in an endpoint, one writer for all the robots it drives; call
/// [`TraceWriter::flush`] after each step so a killed process loses at most that step.
pub struct TraceWriter<W: Write> {
    out: std::io::BufWriter<W>,
}

impl<W: Write> TraceWriter<W> {
    /// Starts a trace of `scenario` recorded at `time_scale` every `record_step` seconds.
    pub fn new(
        out: W,
        scenario: &str,
        time_scale: f64,
        record_step: f64,
    ) -> std::io::Result<TraceWriter<W>> {
        let mut writer = TraceWriter {
            out: std::io::BufWriter::new(out),
        };
        writer.line(&TraceHeader {
            format: TRACE_FORMAT.to_string(),
            scenario: scenario.to_string(),
            time_scale,
            record_step: Some(record_step),
        })?;
        writer.flush()?;
        Ok(writer)
    }

    fn line<T: Serialize>(&mut self, value: &T) -> std::io::Result<()> {
        serde_json::to_writer(&mut self.out, value)?;
        self.out.write_all(b"\n")
    }

    /// Records that `robot` now drives towards `goal`.
    pub fn goal(&mut self, robot: &str, goal: [f64; 3]) -> std::io::Result<()> {
        self.line(&TraceLine::Goal {
            robot: robot.to_string(),
            goal,
        })
    }

    /// Records one sample of `robot`.
    pub fn sample(&mut self, robot: &str, sample: TraceSample) -> std::io::Result<()> {
        self.line(&TraceLine::Sample {
            robot: robot.to_string(),
            sample,
        })
    }

    /// Writes buffered lines through to the file.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    /// Ends the trace cleanly with its summary.
    pub fn end(mut self, end: TraceEnd) -> std::io::Result<()> {
        self.line(&TraceLine::End { end })?;
        self.flush()
    }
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

/// One sample, written as the array
/// `[t, x, y, heading, s, v, setpoint_t, setpoint_v, error, sx, sy, sheading, clock, held]`
/// (the last five only in version 3; version-2 traces have 9 values).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<f64>", into = "Vec<f64>")]
pub struct TraceSample {
    /// Schedule time, s.
    pub t: f64,
    /// Measured pose `[x, y, heading]`.
    pub pose: [f64; 3],
    /// Arc length along the path of the schedule being tracked, m.
    pub s: f64,
    /// Measured speed, m/s.
    pub v: f64,
    /// Schedule time (on the fleet's clock) of the executor tick of the last setpoint
    /// received by `t`, s.
    pub setpoint_t: f64,
    /// Speed of that setpoint, m/s.
    pub setpoint_v: f64,
    /// Tracking error (largest footprint vertex displacement from the setpoint pose), m.
    pub error: f64,
    /// What version 3 adds: the setpoint pose, the robot's clock and the hold flag.
    pub setpoint: Option<SetpointRecord>,
}

/// What a version-3 sample records of the setpoint it tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointRecord {
    /// The pose `[x, y, heading]` the robot was commanded to be at, at `t` (its setpoint
    /// extrapolated to `t`).
    pub pose: [f64; 3],
    /// The robot's own schedule time of that setpoint, s: it runs with the fleet's clock
    /// while the robot is on time, and slows or stops while it lags or is held.
    pub clock: f64,
    /// Whether the setpoint said an unreleased gate held the robot (`SETPOINT_HELD`).
    pub held: bool,
}

impl TryFrom<Vec<f64>> for TraceSample {
    type Error = String;

    fn try_from(a: Vec<f64>) -> Result<TraceSample, String> {
        let setpoint = match a.len() {
            9 => None,
            14 => Some(SetpointRecord {
                pose: [a[9], a[10], a[11]],
                clock: a[12],
                held: a[13] != 0.0,
            }),
            n => return Err(format!("a sample has 9 or 14 values, this one {n}")),
        };
        Ok(TraceSample {
            t: a[0],
            pose: [a[1], a[2], a[3]],
            s: a[4],
            v: a[5],
            setpoint_t: a[6],
            setpoint_v: a[7],
            error: a[8],
            setpoint,
        })
    }
}

impl From<TraceSample> for Vec<f64> {
    fn from(s: TraceSample) -> Vec<f64> {
        let mut a = vec![
            s.t,
            s.pose[0],
            s.pose[1],
            s.pose[2],
            s.s,
            s.v,
            s.setpoint_t,
            s.setpoint_v,
            s.error,
        ];
        if let Some(r) = s.setpoint {
            a.extend(r.pose);
            a.extend([r.clock, if r.held { 1.0 } else { 0.0 }]);
        }
        a
    }
}
