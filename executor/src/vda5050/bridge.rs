//! `kinofleet-executor vda5050`: the master control as a process. It takes schedules from the
//! planner over iceoryx2 (the same service as `kinofleet-executor run`), talks VDA 5050 to
//! the vehicles over MQTT (an embedded broker unless one is given), takes pause and resume
//! from `kinofleet-executor pause|resume`, and publishes the fleet's status on the executor
//! status service.
//!
//! When to use: in place of `kinofleet-executor run` for a fleet whose vehicles speak VDA
//! 5050 instead of kinofleet's setpoint protocol.

use super::master::{MasterConfig, MasterControl, MasterCounters, MasterEvent, Offered};
use super::mqtt::{
    BrokerStartError, EmbeddedBroker, Incoming, MqttConnectError, MqttEndpoint, MqttSettings,
    Outgoing,
};
use crate::plan::ActivePlan;
use crate::sink::{CommandServer, take_command};
use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use kinofleet_shared::ipc::services::{
    executor_command_service, executor_status_service, schedule_service,
};
use kinofleet_shared::ipc::{
    EXECUTOR_FINAL, EXECUTOR_PAUSED, ExecutorStatusMsg, IpcSetupError, MAX_ROBOTS, MESSAGE_VERSION,
    ScheduleMsg, ServiceNames,
};
use kinofleet_shared::time::monotonic_now_ns;
use std::collections::HashMap;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// How often the bridge looks at its inputs.
const POLL: Duration = Duration::from_millis(2);
/// How often it publishes its status, ns.
const STATUS_EVERY_NS: u64 = 100_000_000;

/// Where the bridge's MQTT broker is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BrokerChoice {
    /// Start one in this process, listening here (`HOST:PORT`).
    Embedded(String),
    /// Use the fleet's broker at `HOST:PORT`.
    External(String),
}

/// Settings of the bridge process.
#[derive(Debug, Clone)]
pub struct BridgeSettings {
    /// iceoryx2 service prefix (the planner's).
    pub prefix: String,
    /// The broker.
    pub broker: BrokerChoice,
    /// The master control's settings.
    pub master: MasterConfig,
    /// Schedule seconds per real second (the planner's).
    pub time_scale: f64,
    /// Exit once every vehicle stands at its goal.
    pub exit_when_done: bool,
}

/// Why the bridge could not run.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The service prefix is unusable.
    #[error("{0}")]
    Prefix(String),
    /// The embedded broker did not start.
    #[error(transparent)]
    Broker(#[from] BrokerStartError),
    /// The MQTT broker refused or is unreachable.
    #[error(transparent)]
    Mqtt(#[from] MqttConnectError),
    /// An iceoryx2 service could not be opened.
    #[error(transparent)]
    Ipc(#[from] IpcSetupError),
}

/// What a finished bridge run did.
#[derive(Debug, Clone, Default)]
pub struct BridgeReport {
    /// The master control's counters (of the last schedule).
    pub counters: super::master::MasterCounters,
    /// Messages published.
    pub published: u64,
    /// Messages received.
    pub received: u64,
    /// Whether every vehicle arrived.
    pub finished: bool,
}

fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// Runs the bridge until interrupted (or, with `exit_when_done`, until every vehicle has
/// arrived). Prints `ready: ...` with the broker's address on stdout once it listens and
/// subscribes.
pub fn run_bridge(settings: &BridgeSettings) -> Result<BridgeReport, BridgeError> {
    let names =
        ServiceNames::new(&settings.prefix).map_err(|e| BridgeError::Prefix(e.to_string()))?;
    let (address, _broker) = match &settings.broker {
        BrokerChoice::Embedded(listen) => {
            let broker = EmbeddedBroker::start(listen)?;
            (broker.addr.to_string(), Some(broker))
        }
        BrokerChoice::External(addr) => (addr.clone(), None),
    };
    let mqtt = MqttEndpoint::connect(MqttSettings {
        broker: address.clone(),
        client_id: format!("kinofleet-master-{}", settings.prefix),
        will: None,
        subscriptions: settings.master.subscriptions(),
        announcements: Vec::new(),
    })?;
    let node = kinofleet_shared::ipc::open_node()?;
    let ports = BridgePorts::open(&node, &names)?;
    println!("ready: prefix {}, MQTT broker {address}", settings.prefix);
    let mut state = BridgeLoop::default();
    loop {
        state.take_schedules(&ports, settings);
        let now = monotonic_now_ns();
        let out = state.exchange(&ports, &mqtt, now);
        for message in out {
            state.report.published += 1;
            if let Err(e) = mqtt.publish(message) {
                eprintln!("kinofleet-executor vda5050: {e}");
            }
        }
        if state.publish_status(&ports, settings, now) {
            break;
        }
        // iceoryx2 catches SIGINT/SIGTERM; its wait reports them.
        if node.wait(POLL).is_err() {
            break;
        }
    }
    if let Some(m) = &state.master {
        state.report.counters = m.counters;
    }
    mqtt.disconnect();
    Ok(state.report)
}

/// The bridge's iceoryx2 ports: schedules in, pause and resume commands in, status out.
struct BridgePorts {
    schedules: Subscriber<ipc::Service, ScheduleMsg, ()>,
    commands: Option<CommandServer>,
    status: Publisher<ipc::Service, ExecutorStatusMsg, ()>,
}

impl BridgePorts {
    fn open(node: &Node<ipc::Service>, names: &ServiceNames) -> Result<BridgePorts, IpcSetupError> {
        Ok(BridgePorts {
            schedules: schedule_service(node, names)?
                .subscriber_builder()
                .create()?,
            // Another process may serve the commands (an executor beside): then none here.
            commands: executor_command_service(node, names)?
                .server_builder()
                .create()
                .ok(),
            status: executor_status_service(node, names)?
                .publisher_builder()
                .create()?,
        })
    }
}

/// What the bridge's loop carries from one pass to the next.
struct BridgeLoop {
    report: BridgeReport,
    master: Option<MasterControl>,
    paused: bool,
    /// Before the schedule arrives: the newest message per topic (a vehicle's `connection`
    /// and `factsheet`, its state), handed to the master control when it starts.
    early: HashMap<String, Incoming>,
    last_status: u64,
    holds: [u32; MAX_ROBOTS],
    was_held: [bool; MAX_ROBOTS],
}

impl Default for BridgeLoop {
    fn default() -> BridgeLoop {
        BridgeLoop {
            report: BridgeReport::default(),
            master: None,
            paused: false,
            early: HashMap::new(),
            last_status: 0,
            holds: [0; MAX_ROBOTS],
            was_held: [false; MAX_ROBOTS],
        }
    }
}

impl BridgeLoop {
    /// Takes every schedule received: the first starts the master control, later ones are
    /// offered to it for their take-over.
    fn take_schedules(&mut self, ports: &BridgePorts, settings: &BridgeSettings) {
        while let Ok(Some(sample)) = ports.schedules.receive() {
            let plan = ActivePlan::from_message(&sample, settings.time_scale);
            match (plan, self.master.as_mut()) {
                (Ok(plan), None) => {
                    eprintln!(
                        "kinofleet-executor vda5050: schedule {} accepted ({} vehicles)",
                        plan.schedule_id,
                        plan.robots.len()
                    );
                    let mut m = MasterControl::new(plan, settings.master.clone());
                    let now = monotonic_now_ns();
                    for message in self.early.drain().map(|(_, m)| m) {
                        log_event(m.on_message(&message, now));
                    }
                    self.master = Some(m);
                }
                (Ok(plan), Some(master)) => {
                    let id = plan.schedule_id;
                    match master.offer(plan) {
                        Offered::Pending => eprintln!(
                            "kinofleet-executor vda5050: schedule {id} accepted, to take over at its switch"
                        ),
                        Offered::AlreadyHad => eprintln!(
                            "kinofleet-executor vda5050: schedule {id} received again: it is already running or pending"
                        ),
                    }
                }
                (Err(e), _) => eprintln!("kinofleet-executor vda5050: rejected a schedule: {e}"),
            }
        }
    }

    /// Takes a pause or resume command and every MQTT message received, and returns what
    /// is due out.
    fn exchange(&mut self, ports: &BridgePorts, mqtt: &MqttEndpoint, now: u64) -> Vec<Outgoing> {
        let mut out: Vec<Outgoing> = Vec::new();
        if let Some(server) = &ports.commands
            && let Some(wanted) = take_command(server, &mut self.paused)
            && let Some(m) = self.master.as_mut()
        {
            out.extend(m.set_paused(wanted, unix_ms()));
        }
        while let Some(message) = mqtt.try_recv() {
            self.report.received += 1;
            let Some(m) = self.master.as_mut() else {
                self.early.insert(message.topic.clone(), message);
                continue;
            };
            log_event(m.on_message(&message, now));
        }
        if let Some(m) = self.master.as_mut() {
            let before = m.counters;
            out.extend(m.poll(now, unix_ms()));
            log_takeover(m, before);
            for notice in m.take_notices() {
                eprintln!("kinofleet-executor vda5050: {notice}");
            }
        }
        out
    }

    /// Publishes the fleet's status when one is due; `true` once, with `exit_when_done`,
    /// every vehicle has arrived (the final status is sent).
    fn publish_status(&mut self, ports: &BridgePorts, settings: &BridgeSettings, now: u64) -> bool {
        let Some(m) = &self.master else {
            return false;
        };
        if now.saturating_sub(self.last_status) < STATUS_EVERY_NS {
            return false;
        }
        self.last_status = now;
        let msg = status_message(m, now, self.paused, &mut self.holds, &mut self.was_held);
        let _ = ports.status.send_copy(msg);
        if settings.exit_when_done && m.finished(now) {
            let _ = ports.status.send_copy(ExecutorStatusMsg {
                flags: msg.flags | EXECUTOR_FINAL,
                ..msg
            });
            self.report.finished = true;
            return true;
        }
        false
    }
}

/// Logs a replanned schedule's take-over or refusal in the last poll.
fn log_takeover(master: &MasterControl, before: MasterCounters) {
    let after = master.counters;
    if after.takeovers > before.takeovers {
        eprintln!(
            "kinofleet-executor vda5050: schedule {} took over",
            master.plan().schedule_id
        );
    }
    if after.refused_takeovers > before.refused_takeovers
        && let Some((id, why)) = &master.last_refusal
    {
        eprintln!("kinofleet-executor vda5050: schedule {id} refused at its take-over: {why}");
    }
}

/// Logs what a message did when it is worth an operator's attention.
fn log_event(event: MasterEvent) {
    match event {
        MasterEvent::Rejected { robot, reason } => {
            eprintln!("kinofleet-executor vda5050: {robot}: state ignored: {reason}");
        }
        MasterEvent::Connection { robot, state } => {
            eprintln!("kinofleet-executor vda5050: {robot}: connection {state:?}");
        }
        MasterEvent::Factsheet { robot, status } => {
            eprintln!("kinofleet-executor vda5050: {robot}: factsheet {status:?}");
        }
        MasterEvent::Foreign { topic } => {
            eprintln!("kinofleet-executor vda5050: ignored a message on {topic}");
        }
        MasterEvent::State { .. } | MasterEvent::Idle { .. } => {}
    }
}

/// The fleet's status in the executor's status message (progress, holds, lost vehicles).
fn status_message(
    master: &MasterControl,
    now: u64,
    paused: bool,
    holds: &mut [u32; MAX_ROBOTS],
    was_held: &mut [bool; MAX_ROBOTS],
) -> ExecutorStatusMsg {
    let vehicles = master.vehicles(now);
    let mut msg = ExecutorStatusMsg {
        version: MESSAGE_VERSION,
        robot_count: vehicles.len().min(MAX_ROBOTS) as u32,
        schedule_id: master.plan().schedule_id,
        ticks: 0,
        stamp_ns: now,
        progress: [0.0; MAX_ROBOTS],
        jitter_ns: [0; 4],
        compute_ns: [0; 4],
        overruns: 0,
        skipped: 0,
        period_ns: STATUS_EVERY_NS,
        rejected_schedules: 0,
        unsent_setpoints: 0,
        refused_takeovers: master.counters.refused_takeovers,
        last_refused_schedule: master.last_refusal.as_ref().map_or(0, |r| r.0),
        last_refusal: 0,
        last_refusal_robot: 0,
        last_refusal_by: 0.0,
        flags: if paused { EXECUTOR_PAUSED } else { 0 },
        delay: [0.0; MAX_ROBOTS],
        holds: [0; MAX_ROBOTS],
        held_mask: 0,
        lost_mask: 0,
        rest_s: [0.0; MAX_ROBOTS],
        // A vehicle drives its released base on its own: no schedule clock to be off.
        off_schedule_mask: 0,
        held_back_mask: 0,
    };
    if let Some((robot, code, by)) = master.last_refusal.as_ref().and_then(|r| r.1.status_code()) {
        msg.last_refusal = code;
        msg.last_refusal_by = by;
        let index = master.plan().robots.iter().position(|r| r.id == robot);
        msg.last_refusal_robot = index.unwrap_or(0) as u32;
    }
    for (i, v) in vehicles.iter().enumerate().take(MAX_ROBOTS) {
        msg.progress[i] = (v.s / v.length.max(1e-9)) as f32;
        // Where it comes to rest if nothing more is released: what a replan must route from.
        msg.rest_s[i] = v.base_end.max(v.s) as f32;
        if v.held && !was_held[i] {
            holds[i] += 1;
        }
        was_held[i] = v.held;
        msg.holds[i] = holds[i];
        msg.held_mask |= u64::from(v.held) << i;
        msg.lost_mask |= u64::from(v.lost) << i;
    }
    msg
}
