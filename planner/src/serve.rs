//! `kinofleet-planner serve`: plans, publishes the schedule over iceoryx2, and stays up
//! answering status requests until interrupted (SIGINT/SIGTERM end it cleanly).

use crate::schedule::Plan;
use iceoryx2::port::update_connections::UpdateConnections as _;
use iceoryx2::prelude::*;
use kinofleet_shared::Fleet;
use kinofleet_shared::ipc::services::{PlannerStatusMsg, planner_status_service, schedule_service};
use kinofleet_shared::ipc::zeroed::publish_in_place;
use kinofleet_shared::ipc::{ServiceNames, encode_schedule, monotonic_now_ns};
use std::time::{Duration, Instant};

/// Why serving failed.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// iceoryx2 could not set up a node, service or port.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// The schedule does not fit a message.
    #[error("cannot publish the schedule: {0}")]
    Publish(String),
}

/// What `serve` published.
#[derive(Debug, Clone, Copy)]
pub struct Served {
    /// The schedule id.
    pub schedule_id: u64,
    /// Its start on CLOCK_MONOTONIC, ns.
    pub start_ns: u64,
}

/// Publishes `plan` starting `start_delay` from now and answers status requests until a
/// termination signal or `exit_after`. `on_published` is told once the schedule is out.
pub fn serve(
    fleet: &Fleet,
    plan: &Plan,
    names: &ServiceNames,
    start_delay: Duration,
    exit_after: Option<Duration>,
    on_published: impl FnOnce(Served),
) -> Result<(), ServeError> {
    // iceoryx2 warns that it runs with its default configuration; keep that out of the
    // operator's log unless asked for (IOX2_LOG_LEVEL=Warn).
    set_log_level_from_env_or(LogLevel::Error);
    let ipc = |e: &dyn std::fmt::Display| ServeError::Ipc(e.to_string());
    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| ipc(&e))?;
    let publisher = schedule_service(&node, names)
        .map_err(|e| ipc(&e))?
        .publisher_builder()
        .create()
        .map_err(|e| ipc(&e))?;
    let server = planner_status_service(&node, names)
        .map_err(|e| ipc(&e))?
        .server_builder()
        .create()
        .map_err(|e| ipc(&e))?;
    let schedule_id = 1;
    let start_ns = monotonic_now_ns() + start_delay.as_nanos() as u64;
    publish_in_place(&publisher, |msg| {
        encode_schedule(msg, fleet, &plan.schedule, schedule_id, start_ns, 0)
    })
    .map_err(|e| ServeError::Publish(e.to_string()))?;
    let status = PlannerStatusMsg::new(
        schedule_id,
        fleet.robots.len(),
        start_ns,
        plan.schedule.makespan,
        plan.lower_bound,
    );
    on_published(Served {
        schedule_id,
        start_ns,
    });
    let began = Instant::now();
    // `wait` returns an error on SIGINT/SIGTERM: the loop ends and every port is released.
    while node.wait(Duration::from_millis(20)).is_ok() {
        // Connects subscribers that joined since the last round and hands them the history:
        // an executor started after the planner still gets the running schedule.
        if let Err(e) = publisher.update_connections() {
            eprintln!("kinofleet-planner: cannot update schedule connections: {e}");
        }
        while let Ok(Some(request)) = server.receive() {
            if let Err(e) = request.send_copy(status) {
                eprintln!("kinofleet-planner: cannot answer a status request: {e}");
            }
        }
        if exit_after.is_some_and(|d| began.elapsed() >= d) {
            break;
        }
    }
    Ok(())
}
