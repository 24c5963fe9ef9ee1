//! Load generators for a latency measurement, named in its report: CPU hogs and a
//! busy-polling endpoint (which also measures the setpoint latency to it).

use super::report::Quantiles;
use crate::stats::nanosecond_histogram;
use kinofleet_shared::ipc::ServiceNames;
use kinofleet_shared::ipc::services::setpoint_service;
use kinofleet_shared::time::monotonic_now_ns;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::{Scope, ScopedJoinHandle};

/// `n` threads spinning under the normal scheduler until `stop`.
pub fn spawn_hogs<'scope, 'env>(
    scope: &'scope Scope<'scope, 'env>,
    n: usize,
    stop: &'env AtomicBool,
) -> Vec<ScopedJoinHandle<'scope, ()>> {
    (0..n)
        .map(|_| {
            scope.spawn(move || {
                let mut x = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            })
        })
        .collect()
}

/// A thread that subscribes to every robot's setpoints and polls them without sleeping until
/// `stop`, recording each setpoint's latency (received minus `sent_ns`). It sets `ready` once
/// it polls (or has failed). `Err` names what could not be set up.
pub fn spawn_endpoint<'scope, 'env>(
    scope: &'scope Scope<'scope, 'env>,
    endpoint: Endpoint<'env>,
) -> ScopedJoinHandle<'scope, Option<Result<Quantiles, String>>> {
    scope.spawn(move || {
        let polled = poll_setpoints(&endpoint);
        endpoint.ready.store(true, Ordering::Release);
        Some(polled)
    })
}

/// What the endpoint thread subscribes to, and its flags.
#[derive(Debug, Clone, Copy)]
pub struct Endpoint<'a> {
    /// The fleet's services.
    pub names: &'a ServiceNames,
    /// The robots to subscribe to.
    pub robots: &'a [String],
    /// Set once it polls.
    pub ready: &'a AtomicBool,
    /// Stops it.
    pub stop: &'a AtomicBool,
}

fn poll_setpoints(endpoint: &Endpoint<'_>) -> Result<Quantiles, String> {
    let &Endpoint {
        names,
        robots,
        ready,
        stop,
    } = endpoint;
    let node = kinofleet_shared::ipc::open_node().map_err(|e| e.to_string())?;
    let subscribers = robots
        .iter()
        .map(|id| {
            setpoint_service(&node, names, id)
                .map_err(|e| e.to_string())?
                .subscriber_builder()
                .create()
                .map_err(|e| format!("setpoint subscriber of {id}: {e}"))
        })
        .collect::<Result<Vec<_>, String>>()?;
    let mut latency = nanosecond_histogram();
    ready.store(true, Ordering::Release);
    while !stop.load(Ordering::Relaxed) {
        for subscriber in &subscribers {
            while let Ok(Some(sample)) = subscriber.receive() {
                let now = monotonic_now_ns();
                latency.saturating_record(now.saturating_sub(sample.sent_ns).max(1));
            }
        }
    }
    Ok(Quantiles::of(&latency))
}

/// The load, as the report names it.
pub fn describe(hogs: usize, endpoints: bool) -> String {
    let mut parts = Vec::new();
    if hogs > 0 {
        parts.push(format!("{hogs} CPU hog(s) (busy loops, normal scheduler)"));
    }
    if endpoints {
        parts.push("a busy-polling endpoint subscribed to every robot".to_string());
    }
    if parts.is_empty() {
        "none started by the tool (what else runs on the machine is not controlled)".to_string()
    } else {
        parts.join(", ")
    }
}
