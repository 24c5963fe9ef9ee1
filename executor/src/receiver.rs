//! The receiver thread: subscribes to the schedule service, validates every schedule into an
//! [`ActivePlan`] off the loop, hands plans to the loop through a lock-free queue and frees
//! the plans the loop retires.
//!
//! When to use: beside [`run`](crate::run::run) in the executor process (`kinofleet-executor
//! run`); tests drive it over a real iceoryx2 service.

use crate::plan::ActivePlan;
use kinofleet_shared::ipc::services::schedule_service;
use kinofleet_shared::ipc::{IpcSetupError, ServiceNames};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

/// Flags and counters shared by the receiver thread and the loop.
#[derive(Debug, Default)]
pub struct ReceiverShared {
    /// The receiver is subscribed: schedules published from now on reach it.
    pub ready: AtomicBool,
    /// The loop has ended: the receiver may stop.
    pub stop: AtomicBool,
    /// A termination signal arrived: the loop stops.
    pub terminate: AtomicBool,
    /// Schedules rejected as malformed (never executed).
    pub rejected: AtomicU64,
    /// Valid schedules dropped because the hand-over queue was full.
    pub dropped: AtomicU64,
}

/// How often the receiver looks for schedules and retired plans.
const POLL: Duration = Duration::from_millis(1);

/// Receives schedules on `names`' schedule service until `shared.stop` is set or a
/// termination signal arrives (then it sets `shared.terminate`). Valid schedules go to
/// `handover_in` as plans on the executor's clock scaled by `time_scale`; malformed ones are
/// logged and counted in `shared.rejected`, never executed. Before a plan is handed over,
/// `prepare` readies what the loop needs for it (the ports of its robots), so the loop does
/// no slow work when the plan arrives. Plans arriving on `retired` are freed here, off the
/// loop.
pub fn receive(
    names: &ServiceNames,
    time_scale: f64,
    mut handover_in: heapless::spsc::Producer<'_, Arc<ActivePlan>>,
    mut retired: heapless::spsc::Consumer<'_, Arc<ActivePlan>>,
    shared: &ReceiverShared,
    mut prepare: impl FnMut(&ActivePlan),
) -> Result<(), IpcSetupError> {
    let node = kinofleet_shared::ipc::open_node()?;
    let subscriber = schedule_service(&node, names)?
        .subscriber_builder()
        .create()?;
    shared.ready.store(true, Ordering::Release);
    while !shared.stop.load(Ordering::Acquire) {
        while let Ok(Some(sample)) = subscriber.receive() {
            match ActivePlan::from_message(&sample, time_scale) {
                Ok(plan) => {
                    prepare(&plan);
                    eprintln!(
                        "kinofleet-executor: schedule {} valid ({} robots), handed to the loop (which ignores a schedule it already has)",
                        plan.schedule_id,
                        plan.robots.len()
                    );
                    if handover_in.enqueue(plan).is_err() {
                        shared.dropped.fetch_add(1, Ordering::Relaxed);
                        eprintln!("kinofleet-executor: hand-over queue full, schedule dropped");
                    }
                }
                Err(e) => {
                    shared.rejected.fetch_add(1, Ordering::Relaxed);
                    eprintln!("kinofleet-executor: rejected a schedule: {e}");
                }
            }
        }
        while let Some(old) = retired.dequeue() {
            drop(old);
        }
        // iceoryx2 catches SIGINT/SIGTERM; its wait reports them, and the loop then stops.
        if node.wait(POLL).is_err() {
            shared.terminate.store(true, Ordering::Release);
            break;
        }
    }
    Ok(())
}
