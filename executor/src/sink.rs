//! Setpoints to iceoryx2: one publish-subscribe service per robot.

use crate::plan::ActivePlan;
use crate::run::SetpointSink;
use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use kinofleet_shared::ipc::services::setpoint_service;
use kinofleet_shared::ipc::{ServiceNames, SetpointMsg};

type SetpointPublisher = Publisher<ipc::Service, SetpointMsg, ()>;

/// Publishes each robot's setpoints on `kinofleet/<prefix>/robot/<id>/setpoint`.
pub struct IceoryxSink<'n> {
    node: &'n Node<ipc::Service>,
    names: ServiceNames,
    /// Publishers in the running plan's robot order.
    publishers: Vec<(String, Option<SetpointPublisher>)>,
    /// Setpoints that could not be sent (counted, never blocking).
    pub send_failures: u64,
}

impl<'n> IceoryxSink<'n> {
    /// A sink publishing through `node`.
    pub fn new(node: &'n Node<ipc::Service>, names: ServiceNames) -> IceoryxSink<'n> {
        IceoryxSink {
            node,
            names,
            publishers: Vec::new(),
            send_failures: 0,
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
            match publisher {
                Some(p) if p.send_copy(*sp).is_ok() => {}
                _ => self.send_failures += 1,
            }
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
