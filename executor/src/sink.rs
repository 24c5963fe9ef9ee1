//! Setpoints to iceoryx2: one publish-subscribe service per robot.

use crate::plan::ActivePlan;
use crate::run::SetpointSink;
use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use kinofleet_shared::ipc::services::{executor_status_service, setpoint_service};
use kinofleet_shared::ipc::{ExecutorStatusMsg, ServiceNames, SetpointMsg};
use kinofleet_shared::time::monotonic_now_ns;
use std::sync::atomic::{AtomicU64, Ordering};

type SetpointPublisher = Publisher<ipc::Service, SetpointMsg, ()>;
type StatusPublisher = Publisher<ipc::Service, ExecutorStatusMsg, ()>;

/// Publishes each robot's setpoints on `kinofleet/<prefix>/robot/<id>/setpoint`.
pub struct IceoryxSink<'n> {
    node: &'n Node<ipc::Service>,
    names: ServiceNames,
    /// Publishers in the running plan's robot order.
    publishers: Vec<(String, Option<SetpointPublisher>)>,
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
        IceoryxSink {
            node,
            names,
            publishers: Vec::new(),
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
}

impl SetpointSink for IceoryxSink<'_> {
    fn deliver(&mut self, setpoints: &[SetpointMsg]) {
        // Robots without a publisher (none prepared, or creation failed) count as unsent.
        self.send_failures += setpoints.len().saturating_sub(self.publishers.len()) as u64;
        for (sp, (_, publisher)) in setpoints.iter().zip(&self.publishers) {
            let stamped = SetpointMsg {
                sent_ns: monotonic_now_ns(),
                ..*sp
            };
            match publisher {
                Some(p) if p.send_copy(stamped).is_ok() => {}
                _ => self.send_failures += 1,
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

    fn plan_changed(&mut self, plan: &ActivePlan) {
        let mut old = std::mem::take(&mut self.publishers);
        for robot in &plan.robots {
            let reused = old
                .iter()
                .position(|(id, _)| *id == robot.id)
                .map(|i| old.swap_remove(i).1);
            let publisher = reused.flatten().or_else(|| {
                let p = self.publisher(&robot.id);
                if p.is_none() {
                    eprintln!(
                        "kinofleet-executor: cannot create the setpoint publisher of robot {:?}",
                        robot.id
                    );
                }
                p
            });
            self.publishers.push((robot.id.clone(), publisher));
        }
    }
}
