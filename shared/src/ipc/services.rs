//! Opening the fleet's services with one quality-of-service setting each, so that whichever
//! process creates a service first, the others open it compatibly.

use super::ServiceNames;
use super::error::{ServiceError, ServiceOpenCause};
use super::messages::{ExecutorStatusMsg, MESSAGE_VERSION, ScheduleMsg, SetpointMsg, StateMsg};
use super::replan::{ReplanRequestMsg, ReplanResponseMsg};
use iceoryx2::node::Node;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{publish_subscribe, request_response};

/// The answer to a planner status request.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("kinofleet::PlannerStatusV2")]
#[repr(C)]
pub struct PlannerStatusMsg {
    /// [`MESSAGE_VERSION`].
    pub version: u32,
    /// Robots in the published schedule.
    pub robot_count: u32,
    /// Id of the published schedule (0: none yet).
    pub schedule_id: u64,
    /// Its start time on CLOCK_MONOTONIC, ns.
    pub start_ns: u64,
    /// Its makespan, s.
    pub makespan: f64,
    /// Its proven lower bound, s.
    pub lower_bound: f64,
}

impl PlannerStatusMsg {
    /// A status for a published schedule.
    pub fn new(
        schedule_id: u64,
        robot_count: usize,
        start_ns: u64,
        makespan: f64,
        lower_bound: f64,
    ) -> PlannerStatusMsg {
        PlannerStatusMsg {
            version: MESSAGE_VERSION,
            robot_count: robot_count as u32,
            schedule_id,
            start_ns,
            makespan,
            lower_bound,
        }
    }
}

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
pub fn schedule_service(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<publish_subscribe::PortFactory<ipc::Service, ScheduleMsg, ()>, ServiceError> {
    let service = names.schedule();
    node.service_builder(&name(&service)?)
        .publish_subscribe::<ScheduleMsg>()
        .history_size(1)
        .subscriber_max_buffer_size(2)
        .open_or_create()
        .map_err(opening(&service))
}

/// One robot's setpoint service (latest values matter; a small buffer).
pub fn setpoint_service(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
    robot: &str,
) -> Result<publish_subscribe::PortFactory<ipc::Service, SetpointMsg, ()>, ServiceError> {
    let service = names.setpoints(robot);
    node.service_builder(&name(&service)?)
        .publish_subscribe::<SetpointMsg>()
        .subscriber_max_buffer_size(16)
        .open_or_create()
        .map_err(opening(&service))
}

/// One robot's state service (the endpoint publishes; the latest state is kept).
pub fn state_service(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
    robot: &str,
) -> Result<publish_subscribe::PortFactory<ipc::Service, StateMsg, ()>, ServiceError> {
    let service = names.state(robot);
    node.service_builder(&name(&service)?)
        .publish_subscribe::<StateMsg>()
        .history_size(1)
        .subscriber_max_buffer_size(16)
        .open_or_create()
        .map_err(opening(&service))
}

/// The planner's path change requests (request: [`ReplanRequestMsg`]; response:
/// [`ReplanResponseMsg`]). Several operators may ask at once; requests that arrive while the
/// planner is busy wait in the service, none is dropped.
pub fn replan_service(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<
    request_response::PortFactory<ipc::Service, ReplanRequestMsg, (), ReplanResponseMsg, ()>,
    ServiceError,
> {
    let service = names.replan();
    node.service_builder(&name(&service)?)
        .request_response::<ReplanRequestMsg, ReplanResponseMsg>()
        .max_clients(16)
        .max_active_requests_per_client(4)
        .max_loaned_requests(2)
        .open_or_create()
        .map_err(opening(&service))
}

/// The planner's status query (request: any number; response: [`PlannerStatusMsg`]).
pub fn planner_status_service(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<request_response::PortFactory<ipc::Service, u64, (), PlannerStatusMsg, ()>, ServiceError>
{
    let service = names.planner_status();
    node.service_builder(&name(&service)?)
        .request_response::<u64, PlannerStatusMsg>()
        .open_or_create()
        .map_err(opening(&service))
}

/// The executor's status service (the latest status is kept for late subscribers).
pub fn executor_status_service(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<publish_subscribe::PortFactory<ipc::Service, ExecutorStatusMsg, ()>, ServiceError> {
    let service = names.status();
    node.service_builder(&name(&service)?)
        .publish_subscribe::<ExecutorStatusMsg>()
        .history_size(1)
        .subscriber_max_buffer_size(4)
        .open_or_create()
        .map_err(opening(&service))
}
