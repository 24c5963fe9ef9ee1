//! A fleet run through VDA 5050: `kinofleet-planner serve`, the master control
//! (`kinofleet-executor vda5050`, with its embedded MQTT broker unless one is given) and
//! simulated VDA 5050 vehicles (`kinofleet-vda-sim`), as separate processes. An observer
//! subscribed to every VDA 5050 topic records every message for the tests to validate and
//! for the figures (messages per second, order-update latency); the vehicles' trace is judged
//! by `check_trace`.
//!
//! When to use: `kinofleet-demo --vda5050` and the VDA 5050 end-to-end tests; build the
//! workspace first, as for [`crate::fleet_run`].

use crate::fleet_run::{
    FleetRunConfig, FleetRunError, Proc, ReplanRecord, Watch, planner_args, request_detours,
};
use crate::vda_vehicle::VEHICLES_REPORT;
use kinofleet_executor::vda5050::mqtt::{MqttEndpoint, MqttSettings};
use kinofleet_executor::vda5050::topics::{INTERFACE_NAME, MAJOR_VERSION, Topic};
use kinofleet_planner::check::trace::{TraceCheckConfig, TraceReport, check_trace};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{TraceDoc, TraceEnd, TraceWriter};
use kinofleet_shared::ipc::{ExecutorStatusMsg, PlannerStatusMsg, ServiceNames};
use kinofleet_shared::time::{ScheduleClock, monotonic_now_ns};
use std::time::{Duration, Instant};

/// Settings of a VDA 5050 fleet run.
#[derive(Debug, Clone)]
pub struct VdaRunConfig {
    /// Scenario, prefix, time scale, tracking margin, trace file, planner settings, timeout,
    /// binaries (the rest of it is for iceoryx2 runs).
    pub fleet: FleetRunConfig,
    /// The fleet's MQTT broker (`None`: the master control embeds one).
    pub broker: Option<String>,
    /// Vehicles stalled: robot, vehicle time after its first order, seconds.
    pub stall: Vec<(String, f64, f64)>,
    /// Connections dropped: robot, vehicle time after its first order, seconds offline.
    pub drop_connection: Vec<(String, f64, f64)>,
    /// Vehicles emergency-stopped (a fault they report): robot, vehicle time after its first
    /// order, seconds.
    pub e_stop: Vec<(String, f64, f64)>,
    /// Vehicles restarted (they stop, forget their order and come back): robot, vehicle
    /// time after its first order, seconds down.
    pub restart: Vec<(String, f64, f64)>,
    /// Periodic state messages per real second, per vehicle.
    pub state_hz: f64,
    /// The vehicles' `minOrderInterval`, s.
    pub min_order_interval: f64,
    /// Messages a foreign publisher sends during the run: schedule time, topic, payload.
    pub inject: Vec<(f64, String, Vec<u8>)>,
}

impl VdaRunConfig {
    /// A test run of bundled scenario `name` (see [`FleetRunConfig::for_test`]).
    pub fn for_test(name: &str, tag: &str) -> VdaRunConfig {
        VdaRunConfig::new(FleetRunConfig::for_test(name, tag))
    }

    /// `fleet`'s run through VDA 5050: the embedded broker, no faults, states at 20 Hz.
    pub fn new(fleet: FleetRunConfig) -> VdaRunConfig {
        VdaRunConfig {
            fleet,
            broker: None,
            stall: Vec::new(),
            drop_connection: Vec::new(),
            e_stop: Vec::new(),
            restart: Vec::new(),
            state_hz: 20.0,
            min_order_interval: 0.0,
            inject: Vec::new(),
        }
    }
}

/// How far after a vehicle's released base a requested detour may leave its path, m: room
/// for the base to grow once while the planner plans (it is frozen from the moment the new
/// schedule reaches the master control).
const DETOUR_AFTER_BASE: f64 = 1.0;

/// One message seen on the broker.
#[derive(Debug, Clone)]
pub struct Observed {
    /// CLOCK_MONOTONIC time the observer received it, ns.
    pub at_ns: u64,
    /// Its topic.
    pub topic: String,
    /// Its payload.
    pub payload: Vec<u8>,
}

/// What a VDA 5050 fleet run did.
#[derive(Debug)]
pub struct VdaRunSummary {
    /// The judge's verdict on the vehicles' trace.
    pub check: TraceReport,
    /// The trace (rebased on the schedule's start).
    pub trace: TraceDoc,
    /// The planner's status (makespan, bounds).
    pub planner: PlannerStatusMsg,
    /// Every VDA 5050 message seen on the broker, in arrival order.
    pub messages: Vec<Observed>,
    /// The master control's last status.
    pub last_status: Option<ExecutorStatusMsg>,
    /// The master control's closing line (its counters).
    pub bridge_report: String,
    /// The simulated vehicles' closing line: the orders they refused (`0 orders refused`,
    /// or how many and whose).
    pub vehicles_report: String,
    /// Real time from the schedule's start to the last message.
    pub wall: Duration,
    /// The path changes requested during the run ([`FleetRunConfig::replans`]).
    pub replans: Vec<ReplanRecord>,
}

impl VdaRunSummary {
    /// Messages per real second at the broker, over the run.
    pub fn messages_per_second(&self) -> f64 {
        match (self.messages.first(), self.messages.last()) {
            (Some(a), Some(b)) if b.at_ns > a.at_ns => {
                self.messages.len() as f64 / ((b.at_ns - a.at_ns) as f64 * 1e-9)
            }
            _ => 0.0,
        }
    }

    /// Per order update (`orderUpdateId` > 0): real time from its publication to the
    /// vehicle's first state holding it, ns, as the observer saw them.
    pub fn update_latencies_ns(&self) -> Vec<u64> {
        let mut out = Vec::new();
        for (k, m) in self.messages.iter().enumerate() {
            let Some((manufacturer, serial, Topic::Order)) = Topic::parse(&m.topic) else {
                continue;
            };
            let Some(update) = json_u64(&m.payload, "orderUpdateId").filter(|u| *u > 0) else {
                continue;
            };
            let acknowledged = self.messages[k + 1..].iter().find(|s| {
                Topic::parse(&s.topic) == Some((manufacturer, serial, Topic::State))
                    && json_u64(&s.payload, "orderUpdateId") == Some(update)
            });
            if let Some(s) = acknowledged {
                out.push(s.at_ns - m.at_ns);
            }
        }
        out
    }
}

fn json_u64(payload: &[u8], field: &str) -> Option<u64> {
    serde_json::from_slice::<serde_json::Value>(payload)
        .ok()?
        .get(field)?
        .as_u64()
}

/// The observer: a client subscribed to every VDA 5050 topic.
fn observer(broker: &str, prefix: &str) -> Result<MqttEndpoint, FleetRunError> {
    MqttEndpoint::connect(MqttSettings {
        broker: broker.to_string(),
        client_id: format!("kinofleet-observer-{prefix}"),
        will: None,
        subscriptions: vec![(format!("{INTERFACE_NAME}/{MAJOR_VERSION}/#"), 1)],
        announcements: Vec::new(),
    })
    .map_err(|e| FleetRunError::Process {
        name: "observer",
        reason: e.to_string(),
    })
}

fn bridge_args(config: &VdaRunConfig) -> Vec<String> {
    let f = &config.fleet;
    let mut args: Vec<String> = [
        "vda5050",
        "--prefix",
        &f.prefix,
        "--time-scale",
        &f.time_scale.to_string(),
        "--allowed-deviation",
        &f.tracking_margin.max(1e-3).to_string(),
        "--exit-when-done",
    ]
    .map(String::from)
    .to_vec();
    match &config.broker {
        Some(addr) => args.extend(["--mqtt".to_string(), addr.clone()]),
        None => args.extend(["--listen".to_string(), "127.0.0.1:0".to_string()]),
    }
    args
}

fn sim_args(config: &VdaRunConfig, broker: &str) -> Vec<String> {
    let f = &config.fleet;
    let mut args: Vec<String> = vec![
        f.scenario.display().to_string(),
        "--mqtt".into(),
        broker.to_string(),
        "--time-scale".into(),
        f.time_scale.to_string(),
        "--state-hz".into(),
        config.state_hz.to_string(),
        "--min-order-interval".into(),
        config.min_order_interval.to_string(),
        "--trace".into(),
        f.trace.display().to_string(),
        "--exit-when-arrived".into(),
        "--timeout".into(),
        f.timeout.as_secs_f64().to_string(),
    ];
    for (robot, t, d) in &config.stall {
        args.extend(["--stall".into(), format!("{robot}@{t}+{d}")]);
    }
    for (robot, t, d) in &config.e_stop {
        args.extend(["--e-stop".into(), format!("{robot}@{t}+{d}")]);
    }
    for (robot, t, d) in &config.restart {
        args.extend(["--restart".into(), format!("{robot}@{t}+{d}")]);
    }
    for (robot, t, d) in &config.drop_connection {
        args.extend(["--drop-connection".into(), format!("{robot}@{t}+{d}")]);
    }
    args
}

/// Waits for a `ready: ...` line from `process` and returns it.
fn ready_line(process: &mut Proc, until: Instant) -> Result<String, FleetRunError> {
    loop {
        if let Ok(line) = process.lines.recv_timeout(Duration::from_millis(20))
            && line.starts_with("ready:")
        {
            return Ok(line);
        }
        if let Some(status) = process.exited() {
            return Err(process.failure(format!("ended ({status}) before it was ready")));
        }
        if Instant::now() >= until {
            return Err(process.failure("was not ready in time".into()));
        }
    }
}

/// Runs the fleet of `config` through VDA 5050 to completion and judges the trace.
pub fn run_vda_fleet(config: &VdaRunConfig) -> Result<VdaRunSummary, FleetRunError> {
    let f = &config.fleet;
    let until = Instant::now() + f.timeout;
    let fleet = Fleet::load(&f.scenario).map_err(|e| FleetRunError::Scenario(e.to_string()))?;
    let names = ServiceNames::new(&f.prefix).map_err(|e| FleetRunError::Scenario(e.to_string()))?;
    let _ = std::fs::remove_file(&f.trace);
    let watch = Watch::open(&names)?;
    let mut bridge = Proc::start("kinofleet-executor", &f.bin_dir, &bridge_args(config))?;
    let ready = ready_line(&mut bridge, until)?;
    let broker = match &config.broker {
        Some(addr) => addr.clone(),
        None => ready
            .rsplit_once("MQTT broker ")
            .map(|(_, a)| a.trim().to_string())
            .ok_or_else(|| bridge.failure(format!("named no broker: {ready}")))?,
    };
    let observer = observer(&broker, &f.prefix)?;
    let mut sim = Proc::start("kinofleet-vda-sim", &f.bin_dir, &sim_args(config, &broker))?;
    ready_line(&mut sim, until)?;
    let mut planner = Proc::start("kinofleet-planner", &f.bin_dir, &planner_args(f))?;
    let planner_status = watch.planner_serving(&mut planner, until)?;
    let mut messages = Vec::new();
    let mut last_status: Option<ExecutorStatusMsg> = None;
    let clock = ScheduleClock::new(planner_status.start_ns, f.time_scale);
    let mut replans = f.replans.clone();
    replans.sort_by(|a, b| b.at.total_cmp(&a.at));
    let paths: std::collections::HashMap<String, kinofleet_shared::path::Path> = fleet
        .robots
        .iter()
        .map(|r| (r.body.id.clone(), r.body.path.clone()))
        .collect();
    let mut records = Vec::new();
    let mut last_print = Instant::now();
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut inject = config.inject.clone();
    inject.sort_by(|a, b| b.0.total_cmp(&a.0));
    let take = |messages: &mut Vec<Observed>| {
        while let Some(m) = observer.try_recv() {
            messages.push(Observed {
                at_ns: monotonic_now_ns(),
                topic: m.topic,
                payload: m.payload,
            });
        }
    };
    while sim.exited().is_none() || bridge.exited().is_none() {
        take(&mut messages);
        while let Ok(Some(status)) = watch.status.receive() {
            last_status = Some(*status);
        }
        if replans
            .last()
            .is_some_and(|r| clock.schedule_time(monotonic_now_ns()) >= r.at)
            && let Some(request) = replans.pop()
        {
            // A VDA 5050 vehicle's route can change only after its released base: detours
            // start from its base's end (`rest_s` in the master control's status).
            let positions: Vec<Option<(f64, f64)>> = fleet
                .robots
                .iter()
                .enumerate()
                .map(|(i, r)| {
                    last_status.map(|s| {
                        let at = f64::from(s.progress[i]) * r.body.path.length();
                        (at, f64::from(s.rest_s[i]) + DETOUR_AFTER_BASE)
                    })
                })
                .collect();
            records.push(request_detours(
                &fleet, &names, &request, &paths, &positions,
            ));
        }
        while inject
            .last()
            .is_some_and(|m| clock.schedule_time(monotonic_now_ns()) >= m.0)
            && let Some((_, topic, payload)) = inject.pop()
        {
            let sent = observer.publish(kinofleet_executor::vda5050::mqtt::Outgoing {
                topic,
                payload,
                qos: 0,
                retain: false,
            });
            sent.map_err(|e| FleetRunError::Process {
                name: "observer",
                reason: e.to_string(),
            })?;
        }
        if f.progress && last_print.elapsed() >= Duration::from_millis(if tty { 200 } else { 5000 })
        {
            last_print = Instant::now();
            let t = clock.schedule_time(monotonic_now_ns());
            let line = progress_line(
                t,
                planner_status.makespan,
                last_status.as_ref(),
                messages.len(),
            );
            if tty {
                eprint!("\r{line}   ");
            } else {
                eprintln!("{line}");
            }
        }
        if Instant::now() >= until {
            return Err(FleetRunError::Timeout(f.timeout));
        }
        if let Some(status) = sim.exited()
            && !status.success()
        {
            return Err(sim.failure(format!("ended ({status})")));
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    take(&mut messages);
    planner.terminate();
    let bridge_report = bridge
        .drain()
        .into_iter()
        .find(|l| l.starts_with("vda5050:"));
    let bridge_report = bridge_report.ok_or_else(|| bridge.failure("wrote no report".into()))?;
    let vehicles_report = sim
        .drain()
        .into_iter()
        .find_map(|l| l.strip_prefix(VEHICLES_REPORT).map(String::from))
        .ok_or_else(|| sim.failure("wrote no report of its vehicles".into()))?;
    let text = std::fs::read_to_string(&f.trace).map_err(|e| FleetRunError::Trace {
        path: f.trace.clone(),
        reason: e.to_string(),
    })?;
    let mut trace = TraceDoc::parse(&text).map_err(|e| FleetRunError::Trace {
        path: f.trace.clone(),
        reason: e.to_string(),
    })?;
    rebase(&mut trace, planner_status.start_ns, f.time_scale);
    trace.planned_makespan = Some(planner_status.makespan);
    // On schedule time, for `kinofleet-planner check-trace` and `replay`.
    write_trace(&f.trace, &trace).map_err(|e| FleetRunError::Trace {
        path: f.trace.clone(),
        reason: e.to_string(),
    })?;
    let check = check_trace(&fleet, &trace, &TraceCheckConfig::default());
    let wall = Duration::from_nanos(
        messages
            .last()
            .map_or(0, |m| m.at_ns.saturating_sub(planner_status.start_ns)),
    );
    Ok(VdaRunSummary {
        check,
        trace,
        planner: planner_status,
        messages,
        last_status,
        bridge_report,
        vehicles_report,
        wall,
        replans: records,
    })
}

/// Puts the vehicles' samples (stamped with CLOCK_MONOTONIC seconds times the time scale) on
/// the schedule's time, dropping those from before its start.
fn rebase(trace: &mut TraceDoc, start_ns: u64, time_scale: f64) {
    let origin = start_ns as f64 * 1e-9 * time_scale;
    for robot in &mut trace.robots {
        robot.samples.retain(|s| s.t >= origin);
        for s in &mut robot.samples {
            s.t -= origin;
            s.setpoint_t -= origin;
        }
    }
}

/// Writes `trace` as a streamed trace file.
fn write_trace(path: &std::path::Path, trace: &TraceDoc) -> std::io::Result<()> {
    let step = trace.record_step.unwrap_or(0.01);
    let mut w = TraceWriter::new(
        std::fs::File::create(path)?,
        &trace.scenario,
        trace.time_scale,
        step,
    )?;
    for robot in &trace.robots {
        w.goal(&robot.id, robot.goal)?;
        for sample in &robot.samples {
            w.sample(&robot.id, *sample)?;
        }
    }
    w.end(TraceEnd {
        planned_makespan: trace.planned_makespan,
        ..TraceEnd::default()
    })
}

/// The live line of a VDA 5050 run, from the master control's status.
fn progress_line(
    t: f64,
    planned: f64,
    status: Option<&ExecutorStatusMsg>,
    messages: usize,
) -> String {
    let (mut arrived, mut n, mut held, mut lost) = (0, 0, 0, 0);
    if let Some(s) = status {
        n = s.robot_count as usize;
        arrived = s.progress[..n.min(s.progress.len())]
            .iter()
            .filter(|p| **p >= 0.9999)
            .count();
        held = s.held_mask.count_ones();
        lost = s.lost_mask.count_ones();
    }
    format!(
        "t {t:6.1} s of {planned:.1} s | arrived {arrived:2}/{n} | held {held} | lost {lost} | {messages} MQTT messages"
    )
}
