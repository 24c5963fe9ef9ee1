//! The executor's iceoryx2 link: per robot a setpoint publisher and a state subscriber, the
//! status publisher and the operator command server.

use crate::gating::Report;
use crate::plan::ActivePlan;
use crate::run::RobotLink;
use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use kinofleet_shared::ipc::services::{
    executor_command_service, executor_status_service, setpoint_service, state_service,
};
use kinofleet_shared::ipc::{
    COMMAND_PAUSE, COMMAND_RESUME, EXECUTOR_PAUSED, ExecutorCommandMsg, ExecutorStatusMsg,
    MESSAGE_VERSION, ServiceNames, SetpointMsg, StateMsg,
};
use kinofleet_shared::time::monotonic_now_ns;
use std::sync::atomic::{AtomicU64, Ordering};

type SetpointPublisher = Publisher<ipc::Service, SetpointMsg, ()>;
type StatusPublisher = Publisher<ipc::Service, ExecutorStatusMsg, ()>;
type StateSubscriber = Subscriber<ipc::Service, StateMsg, ()>;
type CommandServer = Server<ipc::Service, ExecutorCommandMsg, (), u64, ()>;

/// Publishes each robot's setpoints on `kinofleet/<prefix>/robot/<id>/setpoint`.
pub struct IceoryxSink<'n> {
    node: &'n Node<ipc::Service>,
    names: ServiceNames,
    /// Publishers in the running plan's robot order.
    publishers: Vec<(String, Option<SetpointPublisher>)>,
    /// State subscribers in the running plan's robot order.
    subscribers: Vec<(String, Option<StateSubscriber>)>,
    /// The operator command server (`None` if it could not be created).
    commands: Option<CommandServer>,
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
    /// count of rejected schedules).
    pub fn new(
        node: &'n Node<ipc::Service>,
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
            node,
            names,
            publishers: Vec::new(),
            subscribers: Vec::new(),
            commands,
            paused: false,
            rejected_states: 0,
            status,
            send_failures: 0,
            rejected,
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

/// Reuses the port of `id` from `old`, or makes one (logging a failure as `what`).
fn port_for<P>(
    old: &mut Vec<(String, Option<P>)>,
    id: &str,
    what: &str,
    make: impl FnOnce() -> Option<P>,
) -> (String, Option<P>) {
    let reused = old
        .iter()
        .position(|(known, _)| known == id)
        .map(|i| old.swap_remove(i).1);
    let port = reused.flatten().or_else(|| {
        let p = make();
        if p.is_none() {
            eprintln!("kinofleet-executor: cannot create the {what} of robot {id:?}");
        }
        p
    });
    (id.to_string(), port)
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
            match self.publishers.get(sp.robot as usize) {
                Some((_, Some(p))) if p.send_copy(stamped).is_ok() => {}
                _ => self.send_failures += 1,
            }
        }
    }

    fn states(&mut self, into: &mut [Option<Report>]) {
        for (slot, (_, subscriber)) in into.iter_mut().zip(&self.subscribers) {
            if let Some(s) = subscriber {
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
        let server = self.commands.as_ref()?;
        let mut taken = None;
        while let Ok(Some(request)) = server.receive() {
            let wanted = match (request.version, request.command) {
                (MESSAGE_VERSION, COMMAND_PAUSE) => Some(true),
                (MESSAGE_VERSION, COMMAND_RESUME) => Some(false),
                _ => None,
            };
            if let Some(paused) = wanted {
                self.paused = paused;
                taken = Some(paused);
            }
            // Answers with the resulting flags (a malformed command changes nothing).
            let flags = if self.paused { EXECUTOR_PAUSED } else { 0 };
            let _ = request.send_copy(flags);
        }
        taken
    }

    fn plan_changed(&mut self, plan: &ActivePlan) {
        let mut old = std::mem::take(&mut self.publishers);
        let mut old_subscribers = std::mem::take(&mut self.subscribers);
        for robot in &plan.robots {
            let publisher = port_for(&mut old, &robot.id, "setpoint publisher", || {
                self.publisher(&robot.id)
            });
            self.publishers.push(publisher);
            let subscriber = port_for(&mut old_subscribers, &robot.id, "state subscriber", || {
                self.subscriber(&robot.id)
            });
            self.subscribers.push(subscriber);
        }
    }
}
