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
    LatencyDoc, RobotTraceDoc, TRACE_FORMAT, TakeoverDoc, TraceDoc, TraceSample,
};
use kinofleet_shared::geometry::Footprint;
use kinofleet_shared::ipc::IpcSetupError;
use kinofleet_shared::ipc::services::{schedule_service, setpoint_service, state_service};
use kinofleet_shared::ipc::{
    MESSAGE_VERSION, STATE_ARRIVED, ScheduleMsg, ServiceNames, SetpointMsg, StateMsg,
    decode_schedule,
};
use kinofleet_shared::path::{Path, Pose};
use kinofleet_shared::time::ScheduleClock;
use std::collections::{BTreeMap, HashMap, VecDeque};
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
    subscriber: Subscriber<ipc::Service, SetpointMsg, ()>,
    publisher: Publisher<ipc::Service, StateMsg, ()>,
    vehicle: Vehicle,
    /// Path and id of the schedule whose setpoints the robot tracks.
    path: Option<(u64, Path)>,
    last: Option<SetpointMsg>,
    /// Received setpoints the simulation has not reached yet (stamped after the instant
    /// simulated so far), oldest first: after a late wake-up they are applied at their own
    /// stamps while the elapsed time is integrated.
    inbox: VecDeque<SetpointMsg>,
    samples: Vec<TraceSample>,
    arrived: bool,
}

/// What the robot does at one simulated instant, as published and recorded.
#[derive(Debug, Clone, Copy)]
struct Observed {
    pose: Pose,
    error: f64,
    setpoint_t: f64,
    setpoint_v: f64,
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
    fn advance(&mut self, config: &SimConfig, at_ns: u64, dt: f64) -> Option<Observed> {
        let (Some(sp), Some((schedule_id, path))) = (&self.last, &self.path) else {
            return None;
        };
        let length = path.length();
        let r = reference(sp, at_ns, config.time_scale, length);
        self.vehicle.step(&config.model, r, dt, length);
        let pose = path.pose_at(self.vehicle.s);
        let goal = path.pose_at(length);
        // Replanned schedules join phases and paths in floating point: the last setpoint may
        // sit a rounding error short of the path's end.
        self.arrived = r.s >= length - ARRIVED_SLACK
            && r.v <= ARRIVED_SLACK
            && (pose.x - goal.x).hypot(pose.y - goal.y) <= config.arrival_tolerance
            && self.vehicle.v <= config.arrival_tolerance;
        Some(Observed {
            pose,
            error: tracking_error(self.footprint, path, self.vehicle.s, r.s),
            setpoint_t: sp.t,
            setpoint_v: sp.v,
            schedule_id: *schedule_id,
        })
    }

    fn record(&mut self, t: f64, seen: &Observed) {
        self.samples.push(TraceSample {
            t,
            pose: [seen.pose.x, seen.pose.y, seen.pose.theta],
            s: self.vehicle.s,
            v: self.vehicle.v,
            setpoint_t: seen.setpoint_t,
            setpoint_v: seen.setpoint_v,
            error: seen.error,
        });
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
        };
        let _ = self.publisher.send_copy(state);
    }
}

/// Paths of the last few schedules (setpoints name their schedule), and the first schedule's
/// clock, whose time the trace is recorded in.
#[derive(Default)]
struct KnownPaths {
    paths: BTreeMap<u64, HashMap<String, Path>>,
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

    /// Takes every new schedule from `subscriber`; malformed ones are logged and ignored.
    fn receive(&mut self, subscriber: &Subscriber<ipc::Service, ScheduleMsg, ()>) {
        while let Ok(Some(sample)) = subscriber.receive() {
            match decode_schedule(&sample) {
                Ok(decoded) => {
                    let scale = self.time_scale;
                    self.epoch
                        .get_or_insert(ScheduleClock::new(decoded.start_ns, scale));
                    let paths = decoded.robots.into_iter().map(|r| (r.id, r.path)).collect();
                    self.paths.insert(decoded.schedule_id, paths);
                    while self.paths.len() > KNOWN_SCHEDULES {
                        self.paths.pop_first();
                    }
                }
                Err(e) => eprintln!("kinofleet-sim: ignored a malformed schedule: {e}"),
            }
        }
    }

    fn path(&self, schedule_id: u64, robot: &str) -> Option<&Path> {
        self.paths.get(&schedule_id).and_then(|m| m.get(robot))
    }
}

/// Setpoint extrapolated to `now_ns` with its own acceleration.
fn reference(sp: &SetpointMsg, now_ns: u64, time_scale: f64, length: f64) -> Reference {
    let dt = ScheduleClock::new(sp.stamp_ns, time_scale)
        .schedule_time(now_ns)
        .max(0.0);
    let v = (sp.v + sp.a * dt).max(0.0);
    // While braking the extrapolation stops where the speed reaches zero.
    let dt_moving = if sp.a < 0.0 { dt.min(sp.v / -sp.a) } else { dt };
    let s = sp.s + sp.v * dt_moving + 0.5 * sp.a * dt_moving * dt_moving;
    Reference {
        s: s.min(length),
        v: if s >= length { 0.0 } else { v },
    }
}

fn setpoint_is_sane(sp: &SetpointMsg) -> bool {
    sp.version == MESSAGE_VERSION
        && [sp.t, sp.s, sp.v, sp.a, sp.curvature]
            .iter()
            .chain(&sp.pose)
            .all(|x| x.is_finite())
        && sp.s >= 0.0
        && sp.v >= 0.0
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
    for id in &config.robots {
        if !fleet.robots.iter().any(|r| &r.body.id == id) {
            return Err(SimError::UnknownRobot(id.clone()));
        }
    }
    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .map_err(IpcSetupError::from)?;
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
            subscriber,
            publisher,
            vehicle: Vehicle::at_rest(0.0, config.model.seed ^ robots.len() as u64),
            path: None,
            last: None,
            inbox: VecDeque::new(),
            samples: Vec::new(),
            arrived: false,
        });
    }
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
        known.receive(&schedules);
        let now = clock.now_ns();
        for robot in &mut robots {
            while let Ok(Some(sample)) = robot.subscriber.receive() {
                let sp = *sample;
                latency.saturating_record(now.saturating_sub(sp.sent_ns).max(1));
                received += 1;
                if !setpoint_is_sane(&sp) || known.path(sp.schedule_id, &robot.id).is_none() {
                    rejected += 1;
                    continue;
                }
                let first = takeovers.entry(sp.schedule_id).or_insert(sp.sent_ns);
                *first = (*first).min(sp.sent_ns);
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
                            robot.apply(sp, path, at, config.time_scale);
                        }
                    }
                    *seen = robot.advance(config, at, dt);
                    if let (true, Some(t), Some(observed)) = (record, t, &*seen) {
                        robot.record(t, observed);
                    }
                }
            }
            for (robot, seen) in robots.iter().zip(&seen) {
                if let Some(observed) = seen {
                    robot.publish(now, observed);
                }
            }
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
    let trace = TraceDoc {
        format: TRACE_FORMAT.to_string(),
        scenario: fleet.name.clone(),
        time_scale: config.time_scale,
        robots: robots
            .iter()
            .map(|r| {
                let goal = r.path.as_ref().map_or([0.0; 3], |(_, p)| {
                    let g = p.pose_at(p.length());
                    [g.x, g.y, g.theta]
                });
                RobotTraceDoc {
                    id: r.id.clone(),
                    goal,
                    samples: r.samples.clone(),
                }
            })
            .collect(),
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
    Ok(SimOutcome {
        trace,
        not_arrived: robots
            .iter()
            .filter(|r| !r.arrived)
            .map(|r| r.id.clone())
            .collect(),
        received,
        rejected,
        timed_out,
        interrupted,
    })
}
