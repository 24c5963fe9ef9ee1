//! The executor's iceoryx2 link: per robot a setpoint publisher and a state subscriber, the
//! status publisher and the operator command server.
//!
//! A robot's ports take about 3 ms to create (two services opened, a data segment made), a
//! 12-robot fleet's 40 ms: far longer than a tick. So the receiver thread makes them
//! ([`PortPreparer`]) before it hands the plan naming them to the loop, and the loop only
//! moves them in; the ports are of the thread-safe variant ([`LoopService`]) so they may
//! cross threads.

use crate::gating::Report;
use crate::plan::ActivePlan;
use crate::run::RobotLink;
use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::Service;
use kinofleet_shared::ipc::services::{
    executor_command_service, executor_status_service, setpoint_service, state_service,
};
use kinofleet_shared::ipc::{
    COMMAND_PAUSE, COMMAND_RESUME, EXECUTOR_PAUSED, ExecutorCommandMsg, ExecutorStatusMsg,
    MESSAGE_VERSION, ServiceNames, SetpointMsg, StateMsg,
};
use kinofleet_shared::time::monotonic_now_ns;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;

/// The iceoryx2 variant of the loop's ports: `ipc` with thread-safe ports (same shared
/// memory, so it talks to every `ipc` process), so another thread can make them.
pub type LoopService = ipc_threadsafe::Service;

type SetpointPublisher = Publisher<LoopService, SetpointMsg, ()>;
type StatusPublisher = Publisher<LoopService, ExecutorStatusMsg, ()>;
type StateSubscriber = Subscriber<LoopService, StateMsg, ()>;
/// The operator command server (pause, resume).
pub type CommandServer<S = ipc::Service> = Server<S, ExecutorCommandMsg, (), u64, ()>;

/// Publishes each robot's setpoints on `kinofleet/<prefix>/robot/<id>/setpoint`.
pub struct IceoryxSink<'n> {
    maker: PortMaker<'n>,
    /// Ports made off the loop ([`PortPreparer`]), moved into `ports` when a plan arrives.
    prepared: Option<mpsc::Receiver<RobotPorts>>,
    /// Every robot's ports, created when a plan naming it arrived, kept from then on.
    ports: Vec<RobotPorts>,
    /// For each robot of the running plan, in its order, its entry in `ports`.
    running: Vec<usize>,
    /// The operator command server (`None` if it could not be created).
    commands: Option<CommandServer<LoopService>>,
    /// Whether the last command paused the fleet (answered in the response).
    paused: bool,
    /// Robot states rejected (wrong version, not finite), never used.
    pub rejected_states: u64,
    /// The status publisher (`None` if it could not be created).
    status: Option<StatusPublisher>,
    /// Setpoints that could not be sent (counted, never blocking).
    pub send_failures: u64,
    /// Schedules the receiver rejected, reported in every status.
    rejected: &'n AtomicU64,
}

impl<'n> IceoryxSink<'n> {
    /// A sink publishing through `node`; its statuses report `rejected` (the receiver's
    /// count of rejected schedules). It makes a robot's ports itself when a plan naming it
    /// arrives, unless [`IceoryxSink::with_prepared`] gives it ports made elsewhere.
    pub fn new(
        node: &'n Node<LoopService>,
        names: ServiceNames,
        rejected: &'n AtomicU64,
    ) -> IceoryxSink<'n> {
        let status = executor_status_service(node, &names)
            .ok()
            .and_then(|s| s.publisher_builder().create().ok());
        if status.is_none() {
            eprintln!(
                "kinofleet-executor: cannot create the status publisher; running without status"
            );
        }
        let commands = executor_command_service(node, &names)
            .ok()
            .and_then(|s| s.server_builder().create().ok());
        if commands.is_none() {
            eprintln!(
                "kinofleet-executor: cannot create the command server; pause and resume are unavailable"
            );
        }
        IceoryxSink {
            maker: PortMaker { node, names },
            prepared: None,
            ports: Vec::new(),
            running: Vec::new(),
            commands,
            paused: false,
            rejected_states: 0,
            status,
            send_failures: 0,
            rejected,
        }
    }

    /// Takes robots' ports from `prepared` (the other end of a [`PortPreparer`]) when a plan
    /// arrives, and makes only those still missing.
    pub fn with_prepared(self, prepared: mpsc::Receiver<RobotPorts>) -> IceoryxSink<'n> {
        IceoryxSink {
            prepared: Some(prepared),
            ..self
        }
    }

    /// The entry of robot `id` in `ports`, created (and a failure logged) if new.
    fn ports_of(&mut self, id: &str) -> usize {
        if let Some(k) = self.ports.iter().position(|p| p.id == id) {
            return k;
        }
        self.ports.push(self.maker.make(id));
        self.ports.len() - 1
    }

    /// Robot `i` of the running plan's ports.
    fn running_ports(&self, i: usize) -> Option<&RobotPorts> {
        self.running.get(i).map(|&k| &self.ports[k])
    }
}

/// One robot's ports (either `None` when its creation failed, logged once).
pub struct RobotPorts {
    id: String,
    setpoints: Option<SetpointPublisher>,
    states: Option<StateSubscriber>,
}

/// Makes robots' ports on a node.
struct PortMaker<'n> {
    node: &'n Node<LoopService>,
    names: ServiceNames,
}

impl PortMaker<'_> {
    /// Robot `id`'s ports; a port that cannot be created is logged and left out.
    fn make(&self, id: &str) -> RobotPorts {
        let setpoints = self.publisher(id);
        let states = self.subscriber(id);
        for (missing, what) in [
            (setpoints.is_none(), "setpoint publisher"),
            (states.is_none(), "state subscriber"),
        ] {
            if missing {
                eprintln!("kinofleet-executor: cannot create the {what} of robot {id:?}");
            }
        }
        RobotPorts {
            id: id.to_string(),
            setpoints,
            states,
        }
    }

    fn publisher(&self, robot: &str) -> Option<SetpointPublisher> {
        setpoint_service(self.node, &self.names, robot)
            .ok()?
            .publisher_builder()
            .create()
            .ok()
    }

    /// A robot's state subscriber. It buffers one sample: the loop wants only the newest
    /// state, and endpoints publish far more often than the loop ticks (each tick would
    /// otherwise drain a dozen samples per robot).
    fn subscriber(&self, robot: &str) -> Option<StateSubscriber> {
        state_service(self.node, &self.names, robot)
            .ok()?
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .ok()
    }
}

/// Makes the ports of a plan's new robots off the loop (in the receiver thread, before the
/// plan is handed over) and sends them to the sink ([`IceoryxSink::with_prepared`]).
///
/// When to use: wherever plans reach the loop from another thread; without it the loop
/// makes them on the tick the plan arrives (fine for a warm-up, an overrun otherwise).
pub struct PortPreparer<'n> {
    maker: PortMaker<'n>,
    /// Robots whose ports were made (each once: the sink keeps them).
    made: Vec<String>,
    to_sink: mpsc::Sender<RobotPorts>,
}

impl<'n> PortPreparer<'n> {
    /// A preparer making ports on `node`, and the sink's end of what it makes.
    pub fn new(
        node: &'n Node<LoopService>,
        names: ServiceNames,
    ) -> (PortPreparer<'n>, mpsc::Receiver<RobotPorts>) {
        let (to_sink, prepared) = mpsc::channel();
        let preparer = PortPreparer {
            maker: PortMaker { node, names },
            made: Vec::new(),
            to_sink,
        };
        (preparer, prepared)
    }

    /// Makes the ports of `plan`'s robots that have none yet and sends them to the sink.
    pub fn prepare(&mut self, plan: &ActivePlan) {
        for robot in &plan.robots {
            if self.made.contains(&robot.id) {
                continue;
            }
            // A sink that is gone (the loop ended) needs no ports.
            let _ = self.to_sink.send(self.maker.make(&robot.id));
            self.made.push(robot.id.clone());
        }
    }
}

/// The newest sane state waiting on `subscriber`; malformed ones are counted in `rejected`.
fn newest_state(subscriber: &StateSubscriber, rejected: &mut u64) -> Option<Report> {
    let mut newest = None;
    while let Ok(Some(sample)) = subscriber.receive() {
        let sane = sample.version == MESSAGE_VERSION
            && sample.s.is_finite()
            && sample.v.is_finite()
            && sample.following_s.is_finite()
            && sample.following_v.is_finite()
            && sample.s >= 0.0
            && sample.v >= 0.0;
        if sane {
            newest = Some(Report::from_state(&sample));
        } else {
            *rejected += 1;
        }
    }
    newest
}

impl RobotLink for IceoryxSink<'_> {
    fn deliver(&mut self, setpoints: &[SetpointMsg]) {
        for sp in setpoints {
            let stamped = SetpointMsg {
                sent_ns: monotonic_now_ns(),
                ..*sp
            };
            // A robot without a publisher (creation failed) counts as unsent.
            let publisher = self
                .running_ports(sp.robot as usize)
                .and_then(|p| p.setpoints.as_ref());
            match publisher {
                Some(p) if p.send_copy(stamped).is_ok() => {}
                _ => self.send_failures += 1,
            }
        }
    }

    fn states(&mut self, into: &mut [Option<Report>]) {
        for (slot, &k) in into.iter_mut().zip(&self.running) {
            if let Some(s) = &self.ports[k].states {
                *slot = newest_state(s, &mut self.rejected_states);
            }
        }
    }

    fn status(&mut self, status: &ExecutorStatusMsg) {
        if let Some(p) = &self.status {
            let _ = p.send_copy(ExecutorStatusMsg {
                rejected_schedules: self.rejected.load(Ordering::Relaxed),
                unsent_setpoints: self.send_failures,
                ..*status
            });
        }
    }

    fn command(&mut self) -> Option<bool> {
        take_command(self.commands.as_ref()?, &mut self.paused)
    }

    fn plan_offered(&mut self, plan: &ActivePlan) {
        // The preparer sent a plan's ports before the plan itself: they are all here.
        if let Some(prepared) = &self.prepared {
            self.ports.extend(prepared.try_iter());
        }
        for robot in &plan.robots {
            self.ports_of(&robot.id);
        }
    }

    fn plan_changed(&mut self, plan: &ActivePlan) {
        // Every robot's ports exist since the plan arrived (`plan_offered`); a plan that
        // became current without being offered first still gets them, here.
        self.running.clear();
        for robot in &plan.robots {
            let k = self.ports_of(&robot.id);
            self.running.push(k);
        }
    }
}

/// Answers every operator command waiting on `server` and returns the last pause
/// (`Some(true)`) or resume (`Some(false)`) among them; `paused` follows. Each request is
/// answered with the resulting flags; a malformed one changes nothing. Never blocks.
pub fn take_command<S: Service>(server: &CommandServer<S>, paused: &mut bool) -> Option<bool> {
    let mut taken = None;
    while let Ok(Some(request)) = server.receive() {
        let wanted = match (request.version, request.command) {
            (MESSAGE_VERSION, COMMAND_PAUSE) => Some(true),
            (MESSAGE_VERSION, COMMAND_RESUME) => Some(false),
            _ => None,
        };
        if let Some(p) = wanted {
            *paused = p;
            taken = Some(p);
        }
        let flags = if *paused { EXECUTOR_PAUSED } else { 0 };
        let _ = request.send_copy(flags);
    }
    taken
}
