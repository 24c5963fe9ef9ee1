//! Load generators for a latency measurement, named in its report: CPU hogs, a busy-polling
//! endpoint thread (which also measures the setpoint latency to it), the planner replanning,
//! and `kinofleet-sim` processes as the robots' endpoints (each measuring the setpoint latency
//! it sees, as a vehicle driver would).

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
        let mut args: Vec<std::ffi::OsString> = vec!["bench-replan".into(), scenario.into()];
        args.extend(["--count".into(), "1000000".into()]);
        let child = spawn_sibling("kinofleet-planner", PLANNER_ENV, &args)?;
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

/// The executable named by the environment variable `env`, or `name` in this executable's
/// directory (for a test binary in `target/*/deps`, the profile directory above it).
fn sibling_executable(name: &str, env: &str) -> std::path::PathBuf {
    if let Some(path) = std::env::var_os(env) {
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
    dir.join(name)
}

/// Starts the sibling executable `name` (or `$env`) with `args`, its output discarded; `Err`
/// names the executable it could not start.
fn spawn_sibling(
    name: &str,
    env: &str,
    args: &[std::ffi::OsString],
) -> Result<std::process::Child, String> {
    let exe = sibling_executable(name, env);
    std::process::Command::new(&exe)
        .args(args)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .map_err(|e| {
            format!(
                "cannot start {} ({e}): build the workspace, or set {env}",
                exe.display()
            )
        })
}

/// Environment variable naming the simulated endpoint for [`SimEndpoints`] (default:
/// `kinofleet-sim` beside this executable).
pub const SIM_ENV: &str = "KINOFLEET_SIM";

/// Longest wait for the simulated endpoints to subscribe.
const SIM_READY_WITHIN: std::time::Duration = std::time::Duration::from_secs(20);

/// `kinofleet-sim` processes as the robots' endpoints, busy-polling (the robots split among
/// them in turn), each recording the setpoint latency it sees into its trace's end line.
/// They subscribe to setpoints only; the fleet stays open loop. Killed when dropped.
#[derive(Debug)]
pub struct SimEndpoints {
    sims: Vec<Sim>,
    dir: std::path::PathBuf,
    /// How the report names them.
    pub description: String,
}

#[derive(Debug)]
struct Sim {
    child: std::process::Child,
    robots: Vec<String>,
    trace: std::path::PathBuf,
}

/// The setpoint latency one simulated endpoint saw.
#[derive(Debug, Clone, PartialEq)]
pub struct SimLatency {
    /// The robots it drove.
    pub robots: Vec<String>,
    /// Its figures (`Err`: why there are none).
    pub latency: Result<kinofleet_shared::document::LatencyDoc, String>,
}

impl SimEndpoints {
    /// Starts `processes` simulated endpoints for `robots` of the scenario `scenario_json`
    /// under service prefix `prefix`, and waits until each has subscribed.
    pub fn start(
        scenario_json: &str,
        prefix: &str,
        robots: &[String],
        processes: usize,
    ) -> Result<SimEndpoints, String> {
        let dir = std::env::temp_dir().join(format!("kinofleet-{prefix}-sims"));
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let scenario = dir.join("scenario.json");
        std::fs::write(&scenario, scenario_json)
            .map_err(|e| format!("{}: {e}", scenario.display()))?;
        let processes = processes.clamp(1, robots.len().max(1));
        let mut out = SimEndpoints {
            sims: Vec::new(),
            description: format!(
                "{processes} kinofleet-sim process(es) busy-polling the setpoints of {} robots",
                robots.len()
            ),
            dir,
        };
        for k in 0..processes {
            let mine: Vec<String> = robots.iter().skip(k).step_by(processes).cloned().collect();
            let trace = out.dir.join(format!("sim{k}.trace"));
            let mut args: Vec<std::ffi::OsString> = vec![scenario.clone().into()];
            for a in [
                "--prefix",
                prefix,
                "--busy-poll",
                "--robots",
                &mine.join(","),
            ] {
                args.push(a.into());
            }
            args.extend(["--trace".into(), trace.clone().into()]);
            let child = spawn_sibling("kinofleet-sim", SIM_ENV, &args)?;
            out.sims.push(Sim {
                child,
                robots: mine,
                trace,
            });
        }
        out.wait_subscribed()?;
        Ok(out)
    }

    /// Waits until every endpoint has written its trace header (it subscribes first).
    fn wait_subscribed(&mut self) -> Result<(), String> {
        let deadline = std::time::Instant::now() + SIM_READY_WITHIN;
        for sim in &mut self.sims {
            while std::fs::metadata(&sim.trace).map_or(true, |m| m.len() == 0) {
                if let Ok(Some(status)) = sim.child.try_wait() {
                    return Err(format!("a kinofleet-sim exited at start ({status})"));
                }
                if std::time::Instant::now() > deadline {
                    return Err(format!(
                        "a kinofleet-sim did not subscribe within {SIM_READY_WITHIN:?}"
                    ));
                }
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
        }
        Ok(())
    }

    /// Stops every endpoint (SIGTERM: each ends its trace) and reads what it measured.
    pub fn finish(mut self) -> Vec<SimLatency> {
        for sim in &self.sims {
            let pid = nix::unistd::Pid::from_raw(sim.child.id() as i32);
            let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        }
        let mut out = Vec::new();
        for sim in &mut self.sims {
            let _ = sim.child.wait();
            let latency = std::fs::read_to_string(&sim.trace)
                .map_err(|e| e.to_string())
                .and_then(|text| {
                    kinofleet_shared::document::TraceDoc::parse(&text).map_err(|e| e.to_string())
                })
                .and_then(|doc| {
                    doc.setpoint_latency_ns
                        .ok_or_else(|| "it recorded no setpoint".to_string())
                });
            out.push(SimLatency {
                robots: sim.robots.clone(),
                latency,
            });
        }
        out
    }
}

impl Drop for SimEndpoints {
    fn drop(&mut self) {
        for sim in &mut self.sims {
            let _ = sim.child.kill();
            let _ = sim.child.wait();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The load, as the report names it.
pub fn describe(
    hogs: usize,
    endpoints: bool,
    replanning: Option<&Replanning>,
    sims: Option<&SimEndpoints>,
) -> String {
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
    if let Some(s) = sims {
        parts.push(s.description.clone());
    }
    if parts.is_empty() {
        "none started by the tool (what else runs on the machine is not controlled)".to_string()
    } else {
        parts.join(", ")
    }
}
