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
use kinofleet_shared::ipc::services::{schedule_service, setpoint_service, state_service};
use kinofleet_shared::ipc::{
    MESSAGE_VERSION, STATE_ARRIVED, ScheduleMsg, ServiceNames, SetpointMsg, StateMsg,
    decode_schedule,
};
use kinofleet_shared::path::Path;
use std::collections::{BTreeMap, HashMap};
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
    Ipc(String),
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
    samples: Vec<TraceSample>,
    arrived: bool,
}

/// Setpoint extrapolated to `now_ns` with its own acceleration.
fn reference(sp: &SetpointMsg, now_ns: u64, time_scale: f64, length: f64) -> Reference {
    let dt = (now_ns as f64 - sp.stamp_ns as f64) * 1e-9 * time_scale;
    let dt = dt.max(0.0);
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
    let ipc = |e: &dyn std::fmt::Display| SimError::Ipc(e.to_string());
    for id in &config.robots {
        if !fleet.robots.iter().any(|r| &r.body.id == id) {
            return Err(SimError::UnknownRobot(id.clone()));
        }
    }
    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| ipc(&e))?;
    let schedules = schedule_service(&node, &config.names)
        .map_err(|e| ipc(&e))?
        .subscriber_builder()
        .create()
        .map_err(|e| ipc(&e))?;
    let mut robots = Vec::new();
    for robot in &fleet.robots {
        let id = &robot.body.id;
        if !config.robots.is_empty() && !config.robots.contains(id) {
            continue;
        }
        let subscriber = setpoint_service(&node, &config.names, id)
            .map_err(|e| ipc(&e))?
            .subscriber_builder()
            .create()
            .map_err(|e| ipc(&e))?;
        let publisher = state_service(&node, &config.names, id)
            .map_err(|e| ipc(&e))?
            .publisher_builder()
            .create()
            .map_err(|e| ipc(&e))?;
        robots.push(SimRobot {
            id: id.clone(),
            footprint: &robot.body.footprint,
            subscriber,
            publisher,
            vehicle: Vehicle::at_rest(0.0, config.model.seed ^ robots.len() as u64),
            path: None,
            last: None,
            samples: Vec::new(),
            arrived: false,
        });
    }
    let clock = MonotonicClock;
    let began = clock.now_ns();
    let mut known: BTreeMap<u64, HashMap<String, Path>> = BTreeMap::new();
    let mut epoch_ns: Option<u64> = None;
    let mut latency = latency_histogram();
    // Per schedule id, the earliest publication of a setpoint from it.
    let mut takeovers: BTreeMap<u64, u64> = BTreeMap::new();
    let (mut received, mut rejected) = (0u64, 0u64);
    let (mut timed_out, mut interrupted) = (false, false);
    let mut last_step = clock.now_ns();
    let mut next_step = last_step + config.step_ns;
    let mut last_record = f64::NEG_INFINITY;
    loop {
        // New schedules: keep the paths of the last few (setpoints name their schedule).
        while let Ok(Some(sample)) = schedules.receive() {
            let msg: &ScheduleMsg = &sample;
            match decode_schedule(msg) {
                Ok(decoded) => {
                    epoch_ns.get_or_insert(decoded.start_ns);
                    let paths = decoded.robots.into_iter().map(|r| (r.id, r.path)).collect();
                    known.insert(decoded.schedule_id, paths);
                    while known.len() > 8 {
                        known.pop_first();
                    }
                }
                Err(e) => eprintln!("kinofleet-sim: ignored a malformed schedule: {e}"),
            }
        }
        let now = clock.now_ns();
        for robot in &mut robots {
            while let Ok(Some(sample)) = robot.subscriber.receive() {
                let sp = *sample;
                latency.saturating_record(now.saturating_sub(sp.sent_ns).max(1));
                received += 1;
                let Some(path) = (setpoint_is_sane(&sp))
                    .then(|| known.get(&sp.schedule_id).and_then(|m| m.get(&robot.id)))
                    .flatten()
                else {
                    rejected += 1;
                    continue;
                };
                let first = takeovers.entry(sp.schedule_id).or_insert(sp.sent_ns);
                *first = (*first).min(sp.sent_ns);
                if robot
                    .path
                    .as_ref()
                    .is_none_or(|(id, _)| *id != sp.schedule_id)
                {
                    // A new schedule: keep the along-track lag, on the new path.
                    let lag = match (&robot.last, &robot.path) {
                        (Some(old), Some((_, p))) => {
                            reference(old, now, config.time_scale, p.length()).s - robot.vehicle.s
                        }
                        _ => 0.0,
                    };
                    let new = reference(&sp, now, config.time_scale, path.length()).s;
                    robot.vehicle.s = (new - lag).clamp(0.0, path.length());
                    robot.path = Some((sp.schedule_id, path.clone()));
                }
                robot.last = Some(sp);
            }
        }
        if now >= next_step {
            let dt = (now - last_step) as f64 * 1e-9 * config.time_scale;
            last_step = now;
            next_step = (next_step + config.step_ns).max(now + config.step_ns / 2);
            let t = epoch_ns.map_or(0.0, |e| (now as f64 - e as f64) * 1e-9 * config.time_scale);
            let record = t - last_record >= config.record_step;
            if record {
                last_record = t;
            }
            for robot in &mut robots {
                let (Some(sp), Some((schedule_id, path))) = (&robot.last, &robot.path) else {
                    continue;
                };
                let length = path.length();
                let r = reference(sp, now, config.time_scale, length);
                robot.vehicle.step(&config.model, r, dt, length);
                let pose = path.pose_at(robot.vehicle.s);
                let error = tracking_error(robot.footprint, path, robot.vehicle.s, r.s);
                let goal = path.pose_at(length);
                // Replanned schedules join phases and paths in floating point: the last
                // setpoint may sit a rounding error short of the path's end.
                robot.arrived = r.s >= length - ARRIVED_SLACK
                    && r.v <= ARRIVED_SLACK
                    && (pose.x - goal.x).hypot(pose.y - goal.y) <= config.arrival_tolerance
                    && robot.vehicle.v <= config.arrival_tolerance;
                let state = StateMsg {
                    version: MESSAGE_VERSION,
                    flags: if robot.arrived { STATE_ARRIVED } else { 0 },
                    stamp_ns: now,
                    schedule_id: *schedule_id,
                    s: robot.vehicle.s,
                    v: robot.vehicle.v,
                    pose: [pose.x, pose.y, pose.theta],
                    tracking_error: error,
                };
                let _ = robot.publisher.send_copy(state);
                if record && epoch_ns.is_some() {
                    robot.samples.push(TraceSample {
                        t,
                        pose: [pose.x, pose.y, pose.theta],
                        s: robot.vehicle.s,
                        v: robot.vehicle.v,
                        setpoint_t: sp.t,
                        setpoint_v: sp.v,
                        error,
                    });
                }
            }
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
