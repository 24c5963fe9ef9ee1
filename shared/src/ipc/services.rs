//! Opening the fleet's services with one quality-of-service setting each, so that whichever
//! process creates a service first, the others open it compatibly.
//!
//! Every service admits exactly one publisher (or server): its owner. The planner owns the
//! schedule and its request-response services, the executor the setpoint and status
//! services, each endpoint its robot's state. A second process that tries to publish on one
//! (a stray test, a second executor) is refused by iceoryx2 and cannot move a robot.

use super::ServiceNames;
use super::error::{ServiceError, ServiceOpenCause};
use super::messages::{
    ExecutorCommandMsg, ExecutorStatusMsg, PlannerStatusMsg, ScheduleMsg, SetpointMsg, StateMsg,
};
use super::replan::{ReplanRequestMsg, ReplanResponseMsg};
use iceoryx2::node::Node;
use iceoryx2::prelude::*;
use iceoryx2::service::Service;
use iceoryx2::service::port_factory::{publish_subscribe, request_response};

/// Setpoints a robot's endpoint may fall behind before the oldest is lost: a quarter of a
/// second at 1 kHz. An endpoint counts losses from gaps in [`SetpointMsg::tick`].
pub const SETPOINT_BUFFER: usize = 256;

fn name(service: &str) -> Result<ServiceName, ServiceError> {
    service.try_into().map_err(|e| ServiceError {
        service: service.to_string(),
        cause: ServiceOpenCause::Name(e),
    })
}

/// Attaches the service's name to iceoryx2's reason.
fn opening<E: Into<ServiceOpenCause>>(service: &str) -> impl FnOnce(E) -> ServiceError + '_ {
    move |e| ServiceError {
        service: service.to_string(),
        cause: e.into(),
    }
}

/// The schedule service. It keeps the last schedule (history 1), so an executor that starts
/// after the planner still receives the running schedule.
pub fn schedule_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<publish_subscribe::PortFactory<S, ScheduleMsg, ()>, ServiceError> {
    let service = names.schedule();
    node.service_builder(&name(&service)?)
        .publish_subscribe::<ScheduleMsg>()
        .max_publishers(1)
        .history_size(1)
        .subscriber_max_buffer_size(2)
        .open_or_create()
        .map_err(opening(&service))
}

/// One robot's setpoint service (latest values matter; a small buffer).
pub fn setpoint_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
    robot: &str,
) -> Result<publish_subscribe::PortFactory<S, SetpointMsg, ()>, ServiceError> {
    let service = names.setpoints(robot);
    node.service_builder(&name(&service)?)
        .publish_subscribe::<SetpointMsg>()
        .max_publishers(1)
        .subscriber_max_buffer_size(SETPOINT_BUFFER)
        .open_or_create()
        .map_err(opening(&service))
}

/// One robot's state service (the endpoint publishes; the latest state is kept).
pub fn state_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
    robot: &str,
) -> Result<publish_subscribe::PortFactory<S, StateMsg, ()>, ServiceError> {
    let service = names.state(robot);
    node.service_builder(&name(&service)?)
        .publish_subscribe::<StateMsg>()
        .max_publishers(1)
        .history_size(1)
        .subscriber_max_buffer_size(16)
        .open_or_create()
        .map_err(opening(&service))
}

/// The planner's path change requests (request: [`ReplanRequestMsg`]; response:
/// [`ReplanResponseMsg`]). Several operators may ask at once; requests that arrive while the
/// planner is busy wait in the service, none is dropped.
pub fn replan_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<
    request_response::PortFactory<S, ReplanRequestMsg, (), ReplanResponseMsg, ()>,
    ServiceError,
> {
    let service = names.replan();
    node.service_builder(&name(&service)?)
        .request_response::<ReplanRequestMsg, ReplanResponseMsg>()
        .max_servers(1)
        .max_clients(16)
        .max_active_requests_per_client(4)
        .max_loaned_requests(2)
        .open_or_create()
        .map_err(opening(&service))
}

/// The planner's status query (request: any number; response: [`PlannerStatusMsg`]).
pub fn planner_status_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<request_response::PortFactory<S, u64, (), PlannerStatusMsg, ()>, ServiceError> {
    let service = names.planner_status();
    node.service_builder(&name(&service)?)
        .request_response::<u64, PlannerStatusMsg>()
        .max_servers(1)
        .open_or_create()
        .map_err(opening(&service))
}

/// The executor's status service (the latest status is kept for late subscribers).
pub fn executor_status_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<publish_subscribe::PortFactory<S, ExecutorStatusMsg, ()>, ServiceError> {
    let service = names.status();
    node.service_builder(&name(&service)?)
        .publish_subscribe::<ExecutorStatusMsg>()
        .max_publishers(1)
        .history_size(1)
        .subscriber_max_buffer_size(4)
        .open_or_create()
        .map_err(opening(&service))
}

/// The executor's operator commands (request: [`ExecutorCommandMsg`]; response: the
/// executor's status flags after the command). The executor is its one server.
pub fn executor_command_service<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<request_response::PortFactory<S, ExecutorCommandMsg, (), u64, ()>, ServiceError> {
    let service = names.executor_command();
    node.service_builder(&name(&service)?)
        .request_response::<ExecutorCommandMsg, u64>()
        .max_servers(1)
        .max_clients(8)
        .open_or_create()
        .map_err(opening(&service))
}
