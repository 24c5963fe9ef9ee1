//! `kinofleet-vda-sim`: simulated VDA 5050 vehicles over MQTT. Each vehicle has its own MQTT
//! connection (last will `CONNECTIONBROKEN`), takes orders and instant actions, drives its
//! released base with its own limits, publishes `state` on every event and at a fixed rate,
//! and the run is recorded as a trace for `kinofleet-planner check-trace`.
#![forbid(unsafe_code)]

use clap::Parser;
use kinofleet_executor::vda5050::messages::{
    Connection, ConnectionState, FACTSHEET_REQUEST, Header, InstantActions, Order,
    PROTOCOL_VERSION, iso8601,
};
use kinofleet_executor::vda5050::mqtt::{MqttEndpoint, MqttSettings, Outgoing};
use kinofleet_executor::vda5050::topics::Topic;
use kinofleet_shared::Fleet;
use kinofleet_shared::cli::{non_negative, positive};
use kinofleet_shared::document::{TraceEnd, TraceWriter};
use kinofleet_shared::time::monotonic_now_ns;
use kinofleet_tests::vda_vehicle::{VEHICLES_REPORT, VdaVehicle};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Simulated VDA 5050 vehicles.
#[derive(Parser)]
#[command(name = "kinofleet-vda-sim", version, about)]
struct Cli {
    /// Scenario file (the vehicles' ids, limits and start poses).
    scenario: PathBuf,
    /// The MQTT broker, HOST:PORT.
    #[arg(long, default_value = "127.0.0.1:1883")]
    mqtt: String,
    /// Vehicles to simulate, comma-separated robot ids (default: every robot).
    #[arg(long, value_delimiter = ',')]
    robots: Vec<String>,
    /// The vehicles' manufacturer.
    #[arg(long, default_value = "kinofleet")]
    manufacturer: String,
    /// Vehicle seconds per real second (the planner's --time-scale).
    #[arg(long, default_value_t = 1.0, value_parser = positive)]
    time_scale: f64,
    /// Simulation step, real milliseconds.
    #[arg(long, default_value_t = 2.0, value_parser = positive)]
    step_ms: f64,
    /// Periodic state messages per real second (states also go out on every event).
    #[arg(long, default_value_t = 20.0, value_parser = positive)]
    state_hz: f64,
    /// The factsheet's minOrderInterval, s.
    #[arg(long, default_value_t = 0.0, value_parser = non_negative)]
    min_order_interval: f64,
    /// Multiply a vehicle's limits by F (ROBOT=F; its factsheet says so): a slower vehicle.
    #[arg(long, value_parser = robot_value)]
    slow: Vec<(String, f64)>,
    /// Stall a vehicle: ROBOT@T+D stands still for D s from T s after its first order
    /// (vehicle time), braking first.
    #[arg(long, value_parser = robot_window)]
    stall: Vec<(String, f64, f64)>,
    /// An emergency stop: ROBOT@T+D brakes and reports `eStop` AUTOACK (a fault the master
    /// control sees) for D s from T s after its first order (vehicle time).
    #[arg(long, value_parser = robot_window)]
    e_stop: Vec<(String, f64, f64)>,
    /// Restart a vehicle: at ROBOT@T+D, T s after its first order, it brakes to a stop, drops
    /// its connection (the broker sends its last will) and comes back D s later with no order
    /// and its header ids counting from 1 again, where it stopped.
    #[arg(long, value_parser = robot_window)]
    restart: Vec<(String, f64, f64)>,
    /// Drop a vehicle's MQTT connection (no DISCONNECT: the broker sends its last will) at
    /// ROBOT@T+D, T s after its first order, reconnecting D s later; it drives on meanwhile.
    #[arg(long, value_parser = robot_window)]
    drop_connection: Vec<(String, f64, f64)>,
    /// Stream the trace here (kinofleet-trace/3; sample times are CLOCK_MONOTONIC seconds
    /// times --time-scale: rebase them on the schedule's start).
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Vehicle seconds between recorded samples.
    #[arg(long, default_value_t = 0.01, value_parser = positive)]
    record_step: f64,
    /// Exit once every vehicle stands at the end of an order released to its goal.
    #[arg(long)]
    exit_when_arrived: bool,
    /// Give up after this many real seconds.
    #[arg(long, value_parser = positive)]
    timeout: Option<f64>,
}

fn robot_value(text: &str) -> Result<(String, f64), String> {
    let (robot, f) = text.split_once('=').ok_or("expected ROBOT=F")?;
    let f: f64 = f.parse().map_err(|_| format!("{f:?} is not a number"))?;
    if !(f > 0.0 && f.is_finite()) {
        return Err(format!("{f} must be > 0"));
    }
    Ok((robot.to_string(), f))
}

fn robot_window(text: &str) -> Result<(String, f64, f64), String> {
    let (robot, rest) = text.split_once('@').ok_or("expected ROBOT@T+D")?;
    let (t, d) = rest.split_once('+').ok_or("expected ROBOT@T+D")?;
    let num = |s: &str| {
        s.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite() && *x >= 0.0)
            .ok_or_else(|| format!("{s:?} is not a time >= 0"))
    };
    Ok((robot.to_string(), num(t)?, num(d)?))
}

fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// One simulated vehicle and its connection.
struct Sim {
    vehicle: VdaVehicle,
    link: Option<MqttEndpoint>,
    settings: MqttSettings,
    /// Vehicle time since its first order (`None`: no order yet), s.
    elapsed: Option<f64>,
    stall: Option<(f64, f64)>,
    e_stop: Option<(f64, f64)>,
    /// A restart due, and once it brakes for it, the restart's downtime, s.
    restart: Option<(f64, f64)>,
    restarting: Option<f64>,
    drop: Option<(f64, f64)>,
    /// Vehicle time the connection came back (or is due to), s.
    reconnect_at: Option<f64>,
    last_state: Instant,
    last_node: (String, bool),
    min_order_interval: f64,
}

fn connection_message(vehicle: &VdaVehicle, state: ConnectionState) -> Outgoing {
    let message = Connection {
        header: Header {
            header_id: 1,
            timestamp: iso8601(unix_ms()),
            version: PROTOCOL_VERSION.to_string(),
            manufacturer: vehicle.manufacturer.clone(),
            serial_number: vehicle.serial.clone(),
        },
        connection_state: state,
    };
    Outgoing {
        topic: Topic::Connection.of(&vehicle.manufacturer, &vehicle.serial),
        payload: serde_json::to_vec(&message).unwrap_or_default(),
        qos: Topic::Connection.qos(),
        retain: true,
    }
}

fn message(vehicle: &VdaVehicle, topic: Topic, value: &serde_json::Value) -> Outgoing {
    Outgoing {
        topic: topic.of(&vehicle.manufacturer, &vehicle.serial),
        payload: serde_json::to_vec(value).unwrap_or_default(),
        qos: topic.qos(),
        retain: topic.retained(),
    }
}

impl Sim {
    fn new(cli: &Cli, vehicle: VdaVehicle) -> Sim {
        let window = |list: &[(String, f64, f64)]| {
            list.iter()
                .find(|(r, _, _)| *r == vehicle.serial)
                .map(|(_, t, d)| (*t, *d))
        };
        let settings = MqttSettings {
            broker: cli.mqtt.clone(),
            client_id: format!("{}-{}", vehicle.manufacturer, vehicle.serial),
            will: Some(connection_message(
                &vehicle,
                ConnectionState::Connectionbroken,
            )),
            subscriptions: [Topic::Order, Topic::InstantActions]
                .into_iter()
                .map(|t| (t.of(&vehicle.manufacturer, &vehicle.serial), t.qos()))
                .collect(),
            announcements: vec![
                connection_message(&vehicle, ConnectionState::Online),
                message(
                    &vehicle,
                    Topic::Factsheet,
                    &vehicle.factsheet(cli.min_order_interval, unix_ms()),
                ),
            ],
        };
        Sim {
            stall: window(&cli.stall),
            e_stop: window(&cli.e_stop),
            restart: window(&cli.restart),
            restarting: None,
            drop: window(&cli.drop_connection),
            reconnect_at: None,
            vehicle,
            link: None,
            settings,
            elapsed: None,
            last_state: Instant::now(),
            last_node: (String::new(), false),
            min_order_interval: cli.min_order_interval,
        }
    }

    fn publish(&self, out: Outgoing) {
        if let Some(link) = &self.link
            && let Err(e) = link.publish(out)
        {
            eprintln!("kinofleet-vda-sim {}: {e}", self.vehicle.serial);
        }
    }

    fn publish_state(&mut self) {
        let state = self.vehicle.state(unix_ms());
        self.publish(message(&self.vehicle, Topic::State, &state));
        self.last_state = Instant::now();
    }

    /// Takes every message waiting on the vehicle's connection.
    fn receive(&mut self) {
        let mut changed = false;
        while let Some(m) = self.link.as_ref().and_then(MqttEndpoint::try_recv) {
            match Topic::parse(&m.topic).map(|t| t.2) {
                Some(Topic::Order) => match serde_json::from_slice::<Order>(&m.payload) {
                    Ok(order) => match self.vehicle.on_order(&order) {
                        Ok(()) => {
                            self.elapsed.get_or_insert(0.0);
                            changed = true;
                        }
                        Err(e) => eprintln!("kinofleet-vda-sim {}: {e}", self.vehicle.serial),
                    },
                    Err(e) => eprintln!(
                        "kinofleet-vda-sim {}: malformed order: {e}",
                        self.vehicle.serial
                    ),
                },
                Some(Topic::InstantActions) => {
                    match serde_json::from_slice::<InstantActions>(&m.payload) {
                        Ok(actions) => {
                            self.vehicle.on_instant_actions(&actions);
                            if actions
                                .actions
                                .iter()
                                .any(|a| a.action_type == FACTSHEET_REQUEST)
                            {
                                let sheet =
                                    self.vehicle.factsheet(self.min_order_interval, unix_ms());
                                self.publish(message(&self.vehicle, Topic::Factsheet, &sheet));
                            }
                            changed = true;
                        }
                        Err(e) => eprintln!(
                            "kinofleet-vda-sim {}: malformed instant actions: {e}",
                            self.vehicle.serial
                        ),
                    }
                }
                _ => {}
            }
        }
        if changed {
            self.publish_state();
        }
    }

    /// Applies the stall and the connection drop due at the vehicle's time.
    fn faults(&mut self) {
        let Some(t) = self.elapsed else { return };
        if let Some((at, seconds)) = self.stall
            && t >= at
        {
            self.vehicle.stall(seconds);
            self.stall = None;
        }
        if let Some((at, seconds)) = self.e_stop
            && t >= at
        {
            self.vehicle.emergency_stop(seconds);
            self.e_stop = None;
        }
        if let Some((at, seconds)) = self.restart
            && t >= at
        {
            // It brakes first (held as by a stall), then goes down.
            self.vehicle.stall(f64::INFINITY);
            self.restarting = Some(seconds);
            self.restart = None;
        }
        if let Some(seconds) = self.restarting
            && self.vehicle.standing()
        {
            if let Some(link) = self.link.take() {
                link.drop_connection();
            }
            eprintln!("kinofleet-vda-sim {}: restarting", self.vehicle.serial);
            self.vehicle.restart();
            self.reconnect_at = Some(t + seconds);
            self.restarting = None;
        }
        if let Some((at, seconds)) = self.drop
            && t >= at
        {
            if let Some(link) = self.link.take() {
                link.drop_connection();
            }
            eprintln!(
                "kinofleet-vda-sim {}: connection dropped",
                self.vehicle.serial
            );
            self.reconnect_at = Some(at + seconds);
            self.drop = None;
        }
        if let Some(at) = self.reconnect_at
            && t >= at
        {
            self.reconnect_at = None;
            self.connect();
        }
    }

    fn connect(&mut self) {
        match MqttEndpoint::connect(self.settings.clone()) {
            Ok(link) => self.link = Some(link),
            Err(e) => eprintln!("kinofleet-vda-sim {}: {e}", self.vehicle.serial),
        }
    }

    /// One step of `dt` vehicle seconds; a state goes out on an event or when one is due.
    fn step(&mut self, dt: f64, state_every: Duration) {
        self.vehicle.step(dt);
        if let Some(t) = self.elapsed.as_mut() {
            *t += dt;
        }
        let node = (self.vehicle.state_node(), self.vehicle.v > 0.0);
        if node != self.last_node || self.last_state.elapsed() >= state_every {
            self.last_node = node;
            self.publish_state();
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: &Cli) -> Result<(), String> {
    let fleet = Fleet::load(&cli.scenario).map_err(|e| e.to_string())?;
    let mut sims = Vec::new();
    for robot in &fleet.robots {
        let id = &robot.body.id;
        if !cli.robots.is_empty() && !cli.robots.contains(id) {
            continue;
        }
        let factor = cli.slow.iter().find(|(r, _)| r == id).map_or(1.0, |s| s.1);
        let mut limits = robot.dynamics.limits;
        limits.v_max *= factor;
        limits.a_max *= factor;
        limits.d_max *= factor;
        let start = robot.body.path.pose_at(0.0);
        let vehicle = VdaVehicle::new(
            &cli.manufacturer,
            id,
            limits,
            [start.x, start.y, start.theta],
        );
        sims.push(Sim::new(cli, vehicle));
    }
    if let Some(unknown) = cli
        .robots
        .iter()
        .find(|r| !fleet.robots.iter().any(|b| &b.body.id == *r))
    {
        return Err(format!(
            "robot {unknown} is not in {}",
            cli.scenario.display()
        ));
    }
    let mut trace = match &cli.trace {
        Some(path) => {
            let file =
                std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
            let mut w = TraceWriter::new(file, &fleet.name, cli.time_scale, cli.record_step)
                .map_err(|e| e.to_string())?;
            for robot in &fleet.robots {
                if sims.iter().any(|s| s.vehicle.serial == robot.body.id) {
                    let end = robot.body.path.pose_at(robot.body.path.length());
                    w.goal(&robot.body.id, [end.x, end.y, end.theta])
                        .map_err(|e| e.to_string())?;
                }
            }
            Some(w)
        }
        None => None,
    };
    for sim in &mut sims {
        sim.connect();
        if sim.link.is_none() {
            return Err(format!(
                "{}: no MQTT broker at {}",
                sim.vehicle.serial, cli.mqtt
            ));
        }
        sim.publish_state();
    }
    println!("ready: {} vehicles on {}", sims.len(), cli.mqtt);
    let started = Instant::now();
    let step = Duration::from_secs_f64(cli.step_ms / 1e3);
    let state_every = Duration::from_secs_f64(1.0 / cli.state_hz);
    let mut last = monotonic_now_ns();
    let mut next_record = 0.0f64;
    let mut arrived_since: Option<Instant> = None;
    loop {
        std::thread::sleep(step);
        let now = monotonic_now_ns();
        let dt = (now - last) as f64 * 1e-9 * cli.time_scale;
        let t_last = last as f64 * 1e-9 * cli.time_scale;
        last = now;
        for sim in &mut sims {
            sim.receive();
            sim.faults();
        }
        // The vehicles move on whatever the host does: a late wake-up (a burst of orders to
        // parse) is integrated in steps no longer than the recording step, each recorded.
        let parts = (dt / cli.record_step).ceil().max(1.0);
        for k in 1..=parts as u64 {
            for sim in &mut sims {
                sim.step(dt / parts, state_every);
            }
            let t = t_last + dt * k as f64 / parts;
            if let Some(w) = trace.as_mut()
                && t >= next_record
            {
                next_record = t + cli.record_step * 0.999;
                record(w, &sims, t)?;
            }
        }
        if cli.exit_when_arrived && sims.iter().all(|s| s.vehicle.arrived()) {
            // Report the arrival for a while so the master control sees it, then leave.
            let since = *arrived_since.get_or_insert_with(Instant::now);
            if since.elapsed() > Duration::from_millis(500) {
                break;
            }
        }
        if cli
            .timeout
            .is_some_and(|s| started.elapsed().as_secs_f64() > s)
        {
            return Err(format!(
                "timeout: not every vehicle arrived within {:?}",
                cli.timeout
            ));
        }
    }
    println!("{}", vehicles_report(&sims));
    for sim in sims {
        let offline = connection_message(&sim.vehicle, ConnectionState::Offline);
        sim.publish(offline);
        if let Some(link) = sim.link {
            link.disconnect();
        }
    }
    if let Some(w) = trace {
        w.end(TraceEnd::default()).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// The last line on stdout: how many orders the vehicles refused, and whose (a refusal
/// followed at once by an order taken leaves no trace in any state message).
fn vehicles_report(sims: &[Sim]) -> String {
    let refusing: Vec<&Sim> = sims.iter().filter(|s| s.vehicle.refused > 0).collect();
    let total: u64 = refusing.iter().map(|s| s.vehicle.refused).sum();
    let whose: Vec<String> = refusing
        .iter()
        .map(|s| format!("{} {}", s.vehicle.serial, s.vehicle.refused))
        .collect();
    match total {
        0 => format!("{VEHICLES_REPORT}0 orders refused"),
        _ => format!(
            "{VEHICLES_REPORT}{total} orders refused ({})",
            whose.join(", ")
        ),
    }
}

/// One sample of every vehicle at `t`, flushed through.
fn record(w: &mut TraceWriter<std::fs::File>, sims: &[Sim], t: f64) -> Result<(), String> {
    for sim in sims {
        let v = &sim.vehicle;
        let sample = v.trace_sample(t);
        w.sample(&v.serial, sample).map_err(|e| e.to_string())?;
    }
    w.flush().map_err(|e| e.to_string())
}
