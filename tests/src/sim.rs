//! Simulated robot endpoints over iceoryx2: each robot subscribes to its setpoints, tracks
//! them with a [`VehicleModel`] and publishes its [`StateMsg`]; the run is recorded as a
//! [`TraceDoc`] for `kinofleet-planner check-trace`.
//!
//! Paths come from the schedule service (history 1), so a robot follows whatever path the
//! running schedule gives it, including replanned ones; footprints come from the scenario.

use crate::vehicle::{Reference, Vehicle, VehicleModel, tracking_error};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use kinofleet_executor::clock::{Clock, MonotonicClock};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{
    LatencyDoc, RobotTraceDoc, SetpointRecord, TRACE_FORMAT, TakeoverDoc, TraceDoc, TraceEnd,
    TraceSample, TraceWriter,
};
use kinofleet_shared::dynamics::Limits;
use kinofleet_shared::geometry::Footprint;
use kinofleet_shared::ipc::IpcSetupError;
use kinofleet_shared::ipc::services::{schedule_service, setpoint_service, state_service};
use kinofleet_shared::ipc::{
    MESSAGE_VERSION, SETPOINT_HELD, STATE_ARRIVED, ScheduleMsg, ServiceNames, SetpointMsg,
    StateMsg, decode_schedule,
};
use kinofleet_shared::path::{Path, Pose};
use kinofleet_shared::time::ScheduleClock;
use std::collections::{BTreeMap, BTreeSet, HashMap, VecDeque};
use std::time::Duration;

/// Settings of a simulation run.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// Service names of the fleet.
    pub names: ServiceNames,
    /// Robots to simulate (ids of the scenario; empty: all).
    pub robots: Vec<String>,
    /// Schedule seconds per real second (the executor's `--time-scale`).
    pub time_scale: f64,
    /// Tracking behaviour.
    pub model: VehicleModel,
    /// Integration (and state publishing) period, real ns.
    pub step_ns: u64,
    /// Schedule time between recorded samples, s.
    pub record_step: f64,
    /// Spin between steps instead of sleeping: setpoints are received the moment they are
    /// published, so the recorded latency is the transport's. Costs one core.
    pub busy_poll: bool,
    /// End once every robot has reached its goal.
    pub exit_when_arrived: bool,
    /// Give up after this long (real time).
    pub timeout: Option<Duration>,
    /// Distance from the goal, at rest, that counts as arrived, m.
    pub arrival_tolerance: f64,
    /// Where the trace is streamed as it is recorded (`None`: kept in memory only).
    pub trace: Option<std::path::PathBuf>,
    /// Faults to inject.
    pub faults: Vec<SimFault>,
    /// A restarted endpoint: where each of its robots was when the endpoint before it died
    /// (id, arc length, speed), from that endpoint's streamed trace ([`resume_points`]).
    pub resume: Vec<(String, f64, f64)>,
}

/// Where each robot of a dead endpoint's `trace` is now: its last recorded arc length, plus
/// the distance it needed to brake to a stop from its last recorded speed with `d_max` (a
/// vehicle whose driver dies stops on its own), at rest.
pub fn resume_points(trace: &TraceDoc, fleet: &Fleet) -> Vec<(String, f64, f64)> {
    trace
        .robots
        .iter()
        .filter_map(|r| {
            let last = r.samples.last()?;
            let d_max = fleet
                .robots
                .iter()
                .find(|f| f.body.id == r.id)?
                .dynamics
                .limits
                .d_max;
            Some((r.id.clone(), last.s + last.v * last.v / (2.0 * d_max), 0.0))
        })
        .collect()
}

/// A fault a simulated robot suffers (schedule times on the first schedule's clock).
#[derive(Debug, Clone, PartialEq)]
pub enum SimFault {
    /// `--stall ID:AT:SECONDS`: the robot brakes with its braking limit at `at` and stands
    /// for `seconds`, not following its setpoints.
    Stall {
        /// Robot id.
        robot: String,
        /// Start, schedule s.
        at: f64,
        /// Duration, s.
        seconds: f64,
    },
    /// `--slow ID:FACTOR`: the robot cannot exceed `factor` times its `v_max`.
    Slow {
        /// Robot id.
        robot: String,
        /// Fraction of `v_max`, in (0, 1].
        factor: f64,
    },
    /// `--drop ID:AT`: the robot stops publishing its state at `at` (it keeps driving).
    Drop {
        /// Robot id.
        robot: String,
        /// Schedule s.
        at: f64,
    },
}

impl SimFault {
    /// The robot it hits.
    pub fn robot(&self) -> &str {
        match self {
            SimFault::Stall { robot, .. }
            | SimFault::Slow { robot, .. }
            | SimFault::Drop { robot, .. } => robot,
        }
    }

    /// Parses the value of `--stall`, `--slow` or `--drop` (`flag` names which).
    pub fn parse(flag: &str, value: &str) -> Result<SimFault, String> {
        let parts: Vec<&str> = value.split(':').collect();
        let number = |i: usize, what: &str| -> Result<f64, String> {
            parts
                .get(i)
                .and_then(|p| p.parse::<f64>().ok())
                .filter(|x| x.is_finite() && *x >= 0.0)
                .ok_or_else(|| format!("--{flag} {value}: {what} must be a non-negative number"))
        };
        let robot = parts
            .first()
            .filter(|id| !id.is_empty())
            .ok_or_else(|| format!("--{flag} {value}: missing robot id"))?
            .to_string();
        let expected = if flag == "stall" { 3 } else { 2 };
        if parts.len() != expected {
            return Err(format!(
                "--{flag} {value}: expected {}",
                match flag {
                    "stall" => "ID:AT:SECONDS",
                    "slow" => "ID:FACTOR",
                    _ => "ID:AT",
                }
            ));
        }
        match flag {
            "stall" => Ok(SimFault::Stall {
                robot,
                at: number(1, "AT")?,
                seconds: number(2, "SECONDS")?,
            }),
            "slow" => {
                let factor = number(1, "FACTOR")?;
                if !(factor > 0.0 && factor <= 1.0) {
                    return Err(format!("--slow {value}: FACTOR must be in (0, 1]"));
                }
                Ok(SimFault::Slow { robot, factor })
            }
            _ => Ok(SimFault::Drop {
                robot,
                at: number(1, "AT")?,
            }),
        }
    }
}

/// One robot's faults, resolved.
#[derive(Debug, Clone, Default)]
struct RobotFaults {
    /// Stall windows `[from, to)`, schedule s.
    stalls: Vec<(f64, f64)>,
    /// Fraction of `v_max` it can reach.
    slow: Option<f64>,
    /// When it stops publishing its state, schedule s.
    drop_at: Option<f64>,
}

impl RobotFaults {
    fn of(robot: &str, faults: &[SimFault]) -> RobotFaults {
        let mut out = RobotFaults::default();
        for f in faults.iter().filter(|f| f.robot() == robot) {
            match *f {
                SimFault::Stall { at, seconds, .. } => out.stalls.push((at, at + seconds)),
                SimFault::Slow { factor, .. } => {
                    out.slow = Some(out.slow.map_or(factor, |s: f64| s.min(factor)));
                }
                SimFault::Drop { at, .. } => {
                    out.drop_at = Some(out.drop_at.map_or(at, |d: f64| d.min(at)));
                }
            }
        }
        out
    }

    fn stalled(&self, t: Option<f64>) -> bool {
        t.is_some_and(|t| self.stalls.iter().any(|(a, b)| t >= *a && t < *b))
    }

    fn dropped(&self, t: Option<f64>) -> bool {
        matches!((t, self.drop_at), (Some(t), Some(at)) if t >= at)
    }
}

/// Why a simulation run failed.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A robot id is not in the scenario.
    #[error("robot {0:?} is not in the scenario")]
    UnknownRobot(String),
    /// iceoryx2 could not set up a node, service or port.
    #[error("iceoryx2: {0}")]
    Ipc(#[from] IpcSetupError),
    /// The trace file could not be written.
    #[error("cannot write the trace {path}: {error}")]
    Trace {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        error: std::io::Error,
    },
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct SimOutcome {
    /// The recording.
    pub trace: TraceDoc,
    /// Robots that had not arrived when the run ended.
    pub not_arrived: Vec<String>,
    /// Setpoints received.
    pub received: u64,
    /// Setpoints lost on the way (the subscriber's buffer overflowed), from gaps in the
    /// executor's tick count.
    pub lost: u64,
    /// Times a robot's watchdog braked it because its last setpoint expired.
    pub watchdog_stops: u64,
    /// Setpoints rejected (wrong version, not finite, unknown schedule).
    pub rejected: u64,
    /// Whether the run ended by timeout.
    pub timed_out: bool,
    /// Whether the run ended by a termination signal.
    pub interrupted: bool,
}

struct SimRobot<'f> {
    id: String,
    footprint: &'f Footprint,
    /// Its path in the scenario (where it stands before any schedule names its path).
    scenario_path: &'f Path,
    subscriber: Subscriber<ipc::Service, SetpointMsg, ()>,
    publisher: Publisher<ipc::Service, StateMsg, ()>,
    vehicle: Vehicle,
    /// The vehicle's own limits (from the scenario).
    limits: Limits,
    /// Path and id of the schedule whose setpoints the robot tracks.
    path: Option<(u64, Path)>,
    last: Option<SetpointMsg>,
    /// Received setpoints the simulation has not reached yet (stamped after the instant
    /// simulated so far), oldest first: after a late wake-up they are applied at their own
    /// stamps while the elapsed time is integrated.
    inbox: VecDeque<SetpointMsg>,
    samples: Vec<TraceSample>,
    arrived: bool,
    /// The watchdog is braking the vehicle: its last setpoint expired.
    blind: bool,
    /// Times the watchdog fired.
    watchdog_stops: u64,
    /// Setpoints lost before they were received (gaps in the executor's tick count).
    lost: u64,
    /// Its injected faults.
    faults: RobotFaults,
}

/// What the robot does at one simulated instant, as published and recorded.
#[derive(Debug, Clone, Copy)]
struct Observed {
    pose: Pose,
    /// Where its (extrapolated) setpoint puts it.
    setpoint_pose: Pose,
    error: f64,
    /// The motion the vehicle follows: its reference, or itself while braking on its own.
    following: Reference,
    setpoint_t: f64,
    setpoint_v: f64,
    /// The robot's own schedule clock of its setpoint, s.
    clock: f64,
    /// Whether its setpoint says a gate holds it.
    held: bool,
    schedule_id: u64,
}

impl SimRobot<'_> {
    /// Takes `sp` as the setpoint to track from `at_ns` on. A setpoint of a new schedule
    /// moves the robot onto the new path, keeping its along-track lag.
    fn apply(&mut self, sp: SetpointMsg, path: &Path, at_ns: u64, time_scale: f64) {
        if self
            .path
            .as_ref()
            .is_none_or(|(id, _)| *id != sp.schedule_id)
        {
            let lag = match (&self.last, &self.path) {
                (Some(old), Some((_, p))) => {
                    reference(old, at_ns, time_scale, p.length()).s - self.vehicle.s
                }
                _ => 0.0,
            };
            let new = reference(&sp, at_ns, time_scale, path.length()).s;
            self.vehicle.s = (new - lag).clamp(0.0, path.length());
            self.path = Some((sp.schedule_id, path.clone()));
        }
        self.last = Some(sp);
    }

    /// Integrates `dt` schedule seconds ending at `at_ns`, tracking the last setpoint
    /// extrapolated to that instant; returns what the robot then shows (`None` before its
    /// first setpoint).
    fn advance(
        &mut self,
        config: &SimConfig,
        at_ns: u64,
        dt: f64,
        t: Option<f64>,
    ) -> Option<Observed> {
        let (Some(sp), Some((schedule_id, path))) = (&self.last, &self.path) else {
            return None;
        };
        let length = path.length();
        let r = reference(sp, at_ns, config.time_scale, length);
        let blind = is_blind(sp, at_ns);
        if blind && !self.blind {
            self.watchdog_stops += 1;
        }
        self.blind = blind;
        // Blind: brake to a stop with the robot's braking limit, and hold. Tracking, the drive
        // has some acceleration headroom to correct its lag (never speed headroom).
        // A stalled vehicle (an injected fault) brakes the same way and ignores its setpoints.
        let stopping = blind || self.faults.stalled(t);
        let limits = Limits {
            v_max: self.limits.v_max * self.faults.slow.unwrap_or(1.0),
            ..self.limits
        };
        let (target, drive) = if stopping {
            let stop = Reference {
                s: self.vehicle.s,
                v: 0.0,
            };
            (stop, limits)
        } else {
            (r, with_accel_headroom(&limits))
        };
        // A stopping vehicle that has come to rest holds on its brake: the disturbance (a
        // slope, a push) does not make it creep.
        if !(stopping && self.vehicle.v == 0.0) {
            self.vehicle.step(&config.model, &drive, target, dt, length);
        }
        let pose = path.pose_at(self.vehicle.s);
        let goal = path.pose_at(length);
        // Replanned schedules join phases and paths in floating point: the last setpoint may
        // sit a rounding error short of the path's end.
        self.arrived = r.s >= length - ARRIVED_SLACK
            && r.v <= ARRIVED_SLACK
            && (pose.x - goal.x).hypot(pose.y - goal.y) <= config.arrival_tolerance
            && self.vehicle.v <= config.arrival_tolerance;
        let following = if stopping {
            Reference {
                s: self.vehicle.s,
                v: self.vehicle.v,
            }
        } else {
            r
        };
        Some(Observed {
            pose,
            following,
            error: tracking_error(self.footprint, path, self.vehicle.s, r.s),
            setpoint_pose: path.pose_at(r.s.min(length)),
            // The fleet's time of the setpoint's tick (its `t` is the robot's own, warped,
            // clock, which stands still while the robot is held).
            setpoint_t: t.map_or(sp.t, |t| {
                t - (at_ns as f64 - sp.stamp_ns as f64) * config.time_scale * 1e-9
            }),
            setpoint_v: sp.v,
            clock: sp.t,
            held: sp.flags & SETPOINT_HELD != 0,
            schedule_id: *schedule_id,
        })
    }

    /// Records a sample at schedule time `t` and returns it (for the streamed trace).
    fn record(&mut self, t: f64, seen: &Observed) -> TraceSample {
        let sample = TraceSample {
            t,
            pose: [seen.pose.x, seen.pose.y, seen.pose.theta],
            s: self.vehicle.s,
            v: self.vehicle.v,
            setpoint_t: seen.setpoint_t,
            setpoint_v: seen.setpoint_v,
            error: seen.error,
            setpoint: Some(SetpointRecord {
                pose: [
                    seen.setpoint_pose.x,
                    seen.setpoint_pose.y,
                    seen.setpoint_pose.theta,
                ],
                clock: seen.clock,
                held: seen.held,
            }),
        };
        self.samples.push(sample);
        sample
    }

    /// The end pose of the path it tracks.
    fn goal(&self) -> [f64; 3] {
        self.path.as_ref().map_or([0.0; 3], |(_, p)| {
            let g = p.pose_at(p.length());
            [g.x, g.y, g.theta]
        })
    }

    /// What a robot that has no setpoint yet shows: at rest where it stands.
    fn standing(&self) -> Observed {
        let path = self.path.as_ref().map_or(self.scenario_path, |(_, p)| p);
        Observed {
            pose: path.pose_at(self.vehicle.s),
            setpoint_pose: path.pose_at(self.vehicle.s),
            following: Reference {
                s: self.vehicle.s,
                v: 0.0,
            },
            error: 0.0,
            setpoint_t: 0.0,
            setpoint_v: 0.0,
            clock: 0.0,
            held: false,
            schedule_id: 0,
        }
    }

    fn publish(&self, now_ns: u64, seen: &Observed) {
        let state = StateMsg {
            version: MESSAGE_VERSION,
            flags: if self.arrived { STATE_ARRIVED } else { 0 },
            stamp_ns: now_ns,
            schedule_id: seen.schedule_id,
            s: self.vehicle.s,
            v: self.vehicle.v,
            pose: [seen.pose.x, seen.pose.y, seen.pose.theta],
            tracking_error: seen.error,
            following_s: seen.following.s,
            following_v: seen.following.v,
        };
        let _ = self.publisher.send_copy(state);
    }
}

/// Paths of the last few schedules (setpoints name their schedule), and the first schedule's
/// clock, whose time the trace is recorded in.
#[derive(Default)]
struct KnownPaths {
    paths: BTreeMap<u64, HashMap<String, Path>>,
    /// Per schedule, its makespan (the latest arrival of its robots), s.
    makespans: BTreeMap<u64, f64>,
    epoch: Option<ScheduleClock>,
    time_scale: f64,
}

/// Schedules whose paths an endpoint keeps.
const KNOWN_SCHEDULES: usize = 8;

impl KnownPaths {
    fn new(time_scale: f64) -> KnownPaths {
        KnownPaths {
            time_scale,
            ..KnownPaths::default()
        }
    }

    /// Takes every new schedule from `subscriber`; malformed ones are logged and ignored. The
    /// schedules `in_use` (that robots track) are kept, whatever came after them.
    fn receive(
        &mut self,
        subscriber: &Subscriber<ipc::Service, ScheduleMsg, ()>,
        in_use: &BTreeSet<u64>,
    ) {
        while let Ok(Some(sample)) = subscriber.receive() {
            match decode_schedule(&sample) {
                Ok(decoded) => {
                    let scale = self.time_scale;
                    self.epoch
                        .get_or_insert(ScheduleClock::new(decoded.start_ns, scale));
                    let makespan = decoded
                        .robots
                        .iter()
                        .map(|r| r.profile.arrival_time())
                        .fold(0.0, f64::max);
                    self.makespans.insert(decoded.schedule_id, makespan);
                    let paths = decoded.robots.into_iter().map(|r| (r.id, r.path)).collect();
                    self.paths.insert(decoded.schedule_id, paths);
                    self.forget_old(in_use);
                }
                Err(e) => eprintln!("kinofleet-sim: ignored a malformed schedule: {e}"),
            }
        }
    }

    /// Forgets the oldest schedules beyond [`KNOWN_SCHEDULES`] that no robot tracks.
    ///
    /// Regression: the oldest were forgotten whatever ran. An executor keeps running its
    /// schedule while newer ones are published and refused at their take-overs; after eight
    /// such, the endpoint no longer knew the running schedule, rejected its setpoints, and
    /// every vehicle braked blind until a newer schedule took over, then jumped on to its
    /// setpoints (`check-trace` flagged it in a replan demo with many refused take-overs).
    fn forget_old(&mut self, in_use: &BTreeSet<u64>) {
        while self.paths.len() > KNOWN_SCHEDULES {
            let Some(&oldest) = self.paths.keys().find(|id| !in_use.contains(id)) else {
                break;
            };
            self.paths.remove(&oldest);
            self.makespans.remove(&oldest);
        }
    }

    /// Makespan of the newest schedule received.
    fn latest_makespan(&self) -> Option<f64> {
        self.makespans.last_key_value().map(|(_, m)| *m)
    }

    fn path(&self, schedule_id: u64, robot: &str) -> Option<&Path> {
        self.paths.get(&schedule_id).and_then(|m| m.get(robot))
    }
}

/// The motion the endpoint contract has a vehicle follow at `now_ns` from its last setpoint
/// `sp`: the setpoint extrapolated with its own acceleration, the speed held within
/// `[0, v_max]`, up to `valid_until_ns`; from there braking to a stop with `d_max` (the
/// watchdog). The tracking error is measured against it: a vehicle whose setpoints stop cannot
/// stop on the spot, and must not run ahead of that braking.
///
/// Regression (CI, `three_robots_rerouted_at_once_mid_run_in_cross12`): the reference used to
/// stand still at the horizon, so a 165 ms executor stall, which the watchdogs answered by
/// braking as they must, was judged a 5.2 cm tracking error of every moving robot.
pub fn reference(sp: &SetpointMsg, now_ns: u64, time_scale: f64, length: f64) -> Reference {
    let horizon = sp.valid_until_ns.max(sp.stamp_ns);
    let at = extrapolated(sp, now_ns.min(horizon), time_scale, length);
    if now_ns <= horizon || at.v <= 0.0 {
        return at;
    }
    let dt = ScheduleClock::new(horizon, time_scale)
        .schedule_time(now_ns)
        .max(0.0);
    let v = (at.v - sp.d_max * dt).max(0.0);
    let s = (at.s + (at.v * at.v - v * v) / (2.0 * sp.d_max)).min(length);
    Reference {
        s,
        v: if s >= length { 0.0 } else { v },
    }
}

/// The setpoint extrapolated to `until_ns` (at most its horizon) with its own acceleration,
/// the speed held within `[0, v_max]`.
fn extrapolated(sp: &SetpointMsg, until: u64, time_scale: f64, length: f64) -> Reference {
    let dt = ScheduleClock::new(sp.stamp_ns, time_scale)
        .schedule_time(until)
        .max(0.0);
    // The speed changes at `a` until it reaches 0 (braking) or v_max (accelerating), then
    // holds.
    let bound = if sp.a < 0.0 { 0.0 } else { sp.v_max.max(sp.v) };
    let ramp = if sp.a == 0.0 {
        0.0
    } else {
        ((bound - sp.v) / sp.a).clamp(0.0, dt)
    };
    let v_end = sp.v + sp.a * ramp;
    let s = sp.s + sp.v * ramp + 0.5 * sp.a * ramp * ramp + v_end * (dt - ramp);
    Reference {
        s: s.min(length),
        v: if s >= length { 0.0 } else { v_end.max(0.0) },
    }
}

/// How much harder than the plan's limits a simulated drive may accelerate and brake while it
/// corrects its tracking lag (real drives have such headroom; without it a vehicle that lags
/// during a ramp at the plan's `a_max` could never catch up). Its speed stays within `v_max`.
pub const VEHICLE_ACCEL_HEADROOM: f64 = 1.25;

/// The plan's limits with the simulated drive's acceleration headroom.
pub fn with_accel_headroom(limits: &Limits) -> Limits {
    Limits {
        v_max: limits.v_max,
        a_max: limits.a_max * VEHICLE_ACCEL_HEADROOM,
        d_max: limits.d_max * VEHICLE_ACCEL_HEADROOM,
    }
}

/// Whether the endpoint has outlived its last setpoint at `now_ns` (the watchdog fires).
fn is_blind(sp: &SetpointMsg, now_ns: u64) -> bool {
    now_ns > sp.valid_until_ns
}

fn setpoint_is_sane(sp: &SetpointMsg) -> bool {
    sp.version == MESSAGE_VERSION
        && [sp.t, sp.s, sp.v, sp.a, sp.curvature]
            .iter()
            .chain(&sp.pose)
            .all(|x| x.is_finite())
        && sp.s >= 0.0
        && sp.v >= 0.0
        && [sp.v_max, sp.a_max, sp.d_max]
            .iter()
            .all(|x| x.is_finite() && *x > 0.0)
}

/// Slack on "the setpoint is at the goal and at rest", m and m/s.
const ARRIVED_SLACK: f64 = 1e-6;

/// Latency histogram, 1 ns to 10 s.
fn latency_histogram() -> hdrhistogram::Histogram<u64> {
    hdrhistogram::Histogram::new_with_bounds(1, 10_000_000_000, 3)
        .unwrap_or_else(|_| unreachable!("valid bounds"))
}

/// Runs the simulated robots of `fleet` until they arrive (with `exit_when_arrived`), the
/// timeout passes, or a termination signal comes. Everything recorded is returned, also when
/// the run is cut short.
pub fn run_sim(fleet: &Fleet, config: &SimConfig) -> Result<SimOutcome, SimError> {
    set_log_level_from_env_or(LogLevel::Error);
    for id in config
        .robots
        .iter()
        .map(String::as_str)
        .chain(config.faults.iter().map(SimFault::robot))
    {
        if !fleet.robots.iter().any(|r| r.body.id == id) {
            return Err(SimError::UnknownRobot(id.to_string()));
        }
    }
    let node = kinofleet_shared::ipc::open_node()?;
    let schedules = schedule_service(&node, &config.names)
        .map_err(IpcSetupError::from)?
        .subscriber_builder()
        .create()
        .map_err(IpcSetupError::from)?;
    let mut robots = Vec::new();
    for robot in &fleet.robots {
        let id = &robot.body.id;
        if !config.robots.is_empty() && !config.robots.contains(id) {
            continue;
        }
        let subscriber = setpoint_service(&node, &config.names, id)
            .map_err(IpcSetupError::from)?
            .subscriber_builder()
            .create()
            .map_err(IpcSetupError::from)?;
        let publisher = state_service(&node, &config.names, id)
            .map_err(IpcSetupError::from)?
            .publisher_builder()
            .create()
            .map_err(IpcSetupError::from)?;
        robots.push(SimRobot {
            id: id.clone(),
            footprint: &robot.body.footprint,
            scenario_path: &robot.body.path,
            subscriber,
            publisher,
            vehicle: Vehicle::at_rest(
                config
                    .resume
                    .iter()
                    .find(|(r, _, _)| r == id)
                    .map_or(0.0, |(_, s, _)| s.clamp(0.0, robot.body.path.length())),
                config.model.seed ^ robots.len() as u64,
            ),
            limits: robot.dynamics.limits,
            path: None,
            last: None,
            inbox: VecDeque::new(),
            samples: Vec::new(),
            arrived: false,
            blind: false,
            watchdog_stops: 0,
            lost: 0,
            faults: RobotFaults::of(id, &config.faults),
        });
    }
    let mut writer = match &config.trace {
        Some(path) => Some(
            std::fs::File::create(path)
                .and_then(|f| {
                    TraceWriter::new(f, &fleet.name, config.time_scale, config.record_step)
                })
                .map_err(|error| SimError::Trace {
                    path: path.clone(),
                    error,
                })?,
        ),
        None => None,
    };
    // Streaming is best effort once running: a full disk is reported once, the run goes on.
    let mut trace_failed = false;
    let mut stream =
        |writer: &mut Option<TraceWriter<std::fs::File>>,
         write: &dyn Fn(&mut TraceWriter<std::fs::File>) -> std::io::Result<()>| {
            if let Some(w) = writer
                && let Err(e) = write(w)
                && !trace_failed
            {
                trace_failed = true;
                eprintln!("kinofleet-sim: cannot write the trace: {e}");
            }
        };
    let clock = MonotonicClock;
    let began = clock.now_ns();
    let mut known = KnownPaths::new(config.time_scale);
    let mut latency = latency_histogram();
    // Per schedule id, the earliest publication of a setpoint from it.
    let mut takeovers: BTreeMap<u64, u64> = BTreeMap::new();
    let (mut received, mut rejected) = (0u64, 0u64);
    let (mut timed_out, mut interrupted) = (false, false);
    let mut last_step = clock.now_ns();
    let mut next_step = last_step + config.step_ns;
    let mut last_record = f64::NEG_INFINITY;
    loop {
        let in_use: BTreeSet<u64> = robots
            .iter()
            .filter_map(|r| r.path.as_ref().map(|(id, _)| *id))
            .collect();
        known.receive(&schedules, &in_use);
        let now = clock.now_ns();
        for robot in &mut robots {
            while let Ok(Some(sample)) = robot.subscriber.receive() {
                let sp = *sample;
                // Stamped on receipt: `now` was read before this setpoint may have been sent
                // (regression: a busy-polling endpoint reported a median latency of 0 us).
                let received_ns = clock.now_ns();
                latency.saturating_record(received_ns.saturating_sub(sp.sent_ns).max(1));
                received += 1;
                if !setpoint_is_sane(&sp) || known.path(sp.schedule_id, &robot.id).is_none() {
                    rejected += 1;
                    continue;
                }
                let first = takeovers.entry(sp.schedule_id).or_insert(sp.sent_ns);
                *first = (*first).min(sp.sent_ns);
                if let Some(last) = robot.inbox.back().or(robot.last.as_ref())
                    && sp.tick > last.tick
                {
                    // A restarted executor counts from 1 again: only forward gaps are losses.
                    robot.lost += sp.tick - last.tick - 1;
                }
                robot.inbox.push_back(sp);
            }
        }
        if now >= next_step {
            // A late wake-up (the process was descheduled) integrates the elapsed time in
            // steps of at most `step_ns`, each tracking the setpoints that had arrived by
            // then: the vehicles move on as real ones would have, they never teleport.
            let substeps = (now - last_step).div_ceil(config.step_ns).max(1);
            let mut seen = vec![None; robots.len()];
            for k in 1..=substeps {
                let at = last_step + (now - last_step) * k / substeps;
                let dt = config.time_scale * (now - last_step) as f64 * 1e-9 / substeps as f64;
                let t = known.epoch.map(|c| c.schedule_time(at));
                let record = t.is_some_and(|t| t - last_record >= config.record_step);
                if record && let Some(t) = t {
                    last_record = t;
                }
                for (robot, seen) in robots.iter_mut().zip(&mut seen) {
                    while let Some(sp) = robot.inbox.front().copied()
                        && (sp.stamp_ns <= at || k == substeps)
                    {
                        robot.inbox.pop_front();
                        if let Some(path) = known.path(sp.schedule_id, &robot.id) {
                            let before = robot.goal();
                            robot.apply(sp, path, at, config.time_scale);
                            let goal = robot.goal();
                            if goal != before || robot.samples.is_empty() {
                                stream(&mut writer, &|w| w.goal(&robot.id, goal));
                            }
                        }
                    }
                    *seen = robot.advance(config, at, dt, t);
                    if let (true, Some(t), Some(observed)) = (record, t, &*seen) {
                        let sample = robot.record(t, observed);
                        stream(&mut writer, &|w| w.sample(&robot.id, sample));
                    }
                }
            }
            let t_now = known.epoch.map(|c| c.schedule_time(now));
            for (robot, seen) in robots.iter().zip(&seen) {
                if robot.faults.dropped(t_now) {
                    continue;
                }
                match seen {
                    Some(observed) => robot.publish(now, observed),
                    // Before its first setpoint it still reports where it stands, so an
                    // executor started late knows it.
                    None => robot.publish(now, &robot.standing()),
                }
            }
            stream(&mut writer, &|w| w.flush());
            last_step = now;
            next_step = (next_step + config.step_ns).max(now + config.step_ns / 2);
            if config.exit_when_arrived && robots.iter().all(|r| r.arrived) {
                break;
            }
            if config
                .timeout
                .is_some_and(|d| now - began >= d.as_nanos() as u64)
            {
                timed_out = true;
                break;
            }
            // iceoryx2 catches SIGINT/SIGTERM and reports them here.
            if node.wait(Duration::ZERO).is_err() {
                interrupted = true;
                break;
            }
        } else if config.busy_poll {
            std::hint::spin_loop();
        } else {
            clock.sleep_until(next_step);
        }
    }
    let percentile = |q: f64| latency.value_at_quantile(q);
    let end = TraceEnd {
        planned_makespan: known.latest_makespan(),
        lost_setpoints: robots.iter().map(|r| r.lost).sum(),
        watchdog_stops: robots.iter().map(|r| r.watchdog_stops).sum(),
        setpoint_latency_ns: (!latency.is_empty()).then(|| LatencyDoc {
            count: latency.len(),
            p50: percentile(0.5),
            p99: percentile(0.99),
            p999: percentile(0.999),
            max: latency.max(),
        }),
        takeovers: takeovers
            .into_iter()
            .map(|(schedule_id, first_setpoint_ns)| TakeoverDoc {
                schedule_id,
                first_setpoint_ns,
            })
            .collect(),
    };
    if let Some(w) = writer.take()
        && let Err(e) = w.end(end.clone())
    {
        eprintln!("kinofleet-sim: cannot end the trace: {e}");
    }
    let trace = TraceDoc {
        format: TRACE_FORMAT.to_string(),
        scenario: fleet.name.clone(),
        time_scale: config.time_scale,
        robots: robots
            .iter()
            .map(|r| RobotTraceDoc {
                id: r.id.clone(),
                goal: r.goal(),
                samples: r.samples.clone(),
            })
            .collect(),
        setpoint_latency_ns: end.setpoint_latency_ns,
        takeovers: end.takeovers,
        record_step: Some(config.record_step),
        planned_makespan: end.planned_makespan,
        lost_setpoints: end.lost_setpoints,
        watchdog_stops: end.watchdog_stops,
        complete: true,
        torn_lines: 0,
    };
    Ok(SimOutcome {
        trace,
        not_arrived: robots
            .iter()
            .filter(|r| !r.arrived)
            .map(|r| r.id.clone())
            .collect(),
        received,
        lost: robots.iter().map(|r| r.lost).sum(),
        watchdog_stops: robots.iter().map(|r| r.watchdog_stops).sum(),
        rejected,
        timed_out,
        interrupted,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setpoint(v: f64, a: f64, valid_for_ns: u64) -> SetpointMsg {
        SetpointMsg {
            version: MESSAGE_VERSION,
            robot: 0,
            flags: 0,
            schedule_id: 1,
            tick: 1,
            stamp_ns: 1_000_000_000,
            sent_ns: 1_000_000_000,
            t: 0.0,
            s: 1.0,
            v,
            a,
            pose: [0.0; 3],
            curvature: 0.0,
            valid_until_ns: 1_000_000_000 + valid_for_ns,
            v_max: 1.0,
            a_max: 0.5,
            d_max: 0.5,
        }
    }

    #[test]
    fn the_schedule_robots_track_is_kept_however_many_newer_ones_arrive() {
        let mut known = KnownPaths::new(1.0);
        let in_use = BTreeSet::from([3]);
        for id in 1..=20 {
            known.paths.insert(id, HashMap::new());
            known.makespans.insert(id, 1.0);
            known.forget_old(&in_use);
        }
        let kept: Vec<u64> = known.paths.keys().copied().collect();
        assert_eq!(kept, [3, 14, 15, 16, 17, 18, 19, 20]);
        assert_eq!(known.latest_makespan(), Some(1.0));
        assert_eq!(known.makespans.len(), KNOWN_SCHEDULES);
    }

    #[test]
    fn extrapolation_never_exceeds_v_max() {
        // 0.9 m/s accelerating at 0.5 m/s^2: v_max after 0.2 s, then cruise.
        let sp = setpoint(0.9, 0.5, 10_000_000_000);
        let r = reference(&sp, 1_000_000_000 + 2_000_000_000, 1.0, 100.0);
        assert!((r.v - 1.0).abs() < 1e-12, "{r:?}");
        let expected = 1.0 + 0.9 * 0.2 + 0.5 * 0.5 * 0.04 + 1.0 * 1.8;
        assert!((r.s - expected).abs() < 1e-9, "{} vs {expected}", r.s);
    }

    #[test]
    fn past_the_validity_horizon_the_reference_brakes_with_d_max_and_the_endpoint_goes_blind() {
        let sp = setpoint(1.0, 0.0, 100_000_000);
        let at_horizon = reference(&sp, 1_100_000_000, 1.0, 100.0);
        assert!((at_horizon.s - 1.1).abs() < 1e-12 && at_horizon.v == 1.0);
        // 1 s later: braked at 0.5 m/s^2 to 0.5 m/s over 0.75 m.
        let braking = reference(&sp, 2_100_000_000, 1.0, 100.0);
        assert!((braking.v - 0.5).abs() < 1e-12, "{braking:?}");
        assert!((braking.s - 1.85).abs() < 1e-12, "{braking:?}");
        // At rest 1 m (v^2 / 2 d_max) past the horizon, and there for good.
        let later = reference(&sp, 9_000_000_000, 1.0, 100.0);
        assert_eq!(later.v, 0.0);
        assert!((later.s - 2.1).abs() < 1e-12, "{later:?}");
        // Twice real time: the same braking in half the wall time.
        let fast = reference(&sp, 1_600_000_000, 2.0, 100.0);
        assert!((fast.v - 0.5).abs() < 1e-12, "{fast:?}");
        assert!(!is_blind(&sp, 1_100_000_000) && is_blind(&sp, 1_100_000_001));
    }

    #[test]
    fn braking_extrapolation_stops_at_rest() {
        let sp = setpoint(0.5, -0.5, 10_000_000_000);
        let r = reference(&sp, 1_000_000_000 + 5_000_000_000, 1.0, 100.0);
        assert_eq!(r.v, 0.0);
        assert!((r.s - (1.0 + 0.25)).abs() < 1e-12, "{}", r.s);
    }
}
