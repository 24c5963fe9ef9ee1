//! Load generators for a latency measurement, named in its report: CPU hogs, a busy-polling
//! endpoint (which also measures the setpoint latency to it) and the planner replanning.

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

/// Environment variable naming the planner executable for [`Replanning`] (default:
/// `kinofleet-planner` beside this executable, as cargo builds the workspace).
pub const PLANNER_ENV: &str = "KINOFLEET_PLANNER";

/// The planner replanning beside the loop, as on a fleet computer whose routes change:
/// `kinofleet-planner bench-replan SCENARIO` (detour after detour, each joined to the running
/// schedule) as a child process under the normal scheduler, killed when dropped.
#[derive(Debug)]
pub struct Replanning {
    child: std::process::Child,
    /// How the report names it.
    pub description: String,
}

impl Replanning {
    /// Starts replanning `scenario`; `Err` names the planner it could not start.
    pub fn start(scenario: &std::path::Path) -> Result<Replanning, String> {
        let planner = planner_executable();
        let child = std::process::Command::new(&planner)
            .arg("bench-replan")
            .arg(scenario)
            .args(["--count", "1000000"])
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .map_err(|e| {
                format!(
                    "cannot start the planner {} ({e}): build the workspace, or set {PLANNER_ENV}",
                    planner.display()
                )
            })?;
        let description = format!(
            "the planner replanning {} (kinofleet-planner bench-replan, pid {}, normal scheduler)",
            scenario.display(),
            child.id()
        );
        Ok(Replanning { child, description })
    }

    /// Whether it is still replanning (it stops only when killed, or on bad input).
    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }
}

impl Drop for Replanning {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// [`PLANNER_ENV`], or `kinofleet-planner` in this executable's directory (for a test binary
/// in `target/*/deps`, the profile directory above it).
fn planner_executable() -> std::path::PathBuf {
    if let Some(path) = std::env::var_os(PLANNER_ENV) {
        return path.into();
    }
    let exe = std::env::current_exe().unwrap_or_default();
    let mut dir = exe
        .parent()
        .map(std::path::Path::to_path_buf)
        .unwrap_or_default();
    if dir.file_name().is_some_and(|n| n == "deps") {
        dir.pop();
    }
    dir.join("kinofleet-planner")
}

/// The load, as the report names it.
pub fn describe(hogs: usize, endpoints: bool, replanning: Option<&Replanning>) -> String {
    let mut parts = Vec::new();
    if hogs > 0 {
        parts.push(format!("{hogs} CPU hog(s) (busy loops, normal scheduler)"));
    }
    if endpoints {
        parts.push("a busy-polling endpoint subscribed to every robot".to_string());
    }
    if let Some(r) = replanning {
        parts.push(r.description.clone());
    }
    if parts.is_empty() {
        "none started by the tool (what else runs on the machine is not controlled)".to_string()
    } else {
        parts.join(", ")
    }
}
