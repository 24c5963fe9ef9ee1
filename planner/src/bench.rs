//! `kinofleet-planner bench`: the planning pipeline on many scenarios, repeated, reported as a
//! table of medians (and maxima) per stage. Benchmarks, not tests: nothing here asserts a time.

use crate::schedule::{PlanConfig, plan};
use kinofleet_shared::Fleet;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Duration;

/// Median and largest of some durations.
fn median_max(mut xs: Vec<Duration>) -> (Duration, Duration) {
    xs.sort();
    (xs[xs.len() / 2], xs[xs.len() - 1])
}

/// A short description of this machine: CPU model and core count.
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".to_string());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{cpu}, {cores} cores visible")
}

/// Plans every scenario `repeat` times and returns a Markdown table.
pub fn run(scenarios: &[PathBuf], repeat: usize, config: &PlanConfig) -> Result<String, String> {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "backend {}, time limit {:.0} s per MILP, {} repeats (median / max), {}\n",
        config.solver.backend.name(),
        config.solver.time_limit.as_secs_f64(),
        repeat,
        machine()
    );
    let _ = writeln!(
        out,
        "| scenario | robots | zones | binaries | zones ms | lower-bound MILP s | setpoint MILP s | makespan s | lower bound s | gap % | setpoint status |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|");
    for path in scenarios {
        let fleet = Fleet::load(path).map_err(|e| e.to_string())?;
        let mut zones = Vec::new();
        let mut bound = Vec::new();
        let mut order = Vec::new();
        let mut last = None;
        for _ in 0..repeat.max(1) {
            let p =
                plan(&fleet, config, &|_| {}).map_err(|e| format!("{}: {e}", path.display()))?;
            zones.push(p.times.zones);
            bound.push(p.times.bound);
            order.push(p.times.order);
            last = Some(p);
        }
        let Some(p) = last else { continue };
        let ((zm, zx), (bm, bx), (om, ox)) =
            (median_max(zones), median_max(bound), median_max(order));
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {:.1} / {:.1} | {:.3} / {:.3} | {:.3} / {:.3} | {:.3} | {:.3} | {:.2} | {} |",
            fleet.name,
            fleet.robots.len(),
            p.zones.zones.len(),
            p.binaries,
            zm.as_secs_f64() * 1e3,
            zx.as_secs_f64() * 1e3,
            bm.as_secs_f64(),
            bx.as_secs_f64(),
            om.as_secs_f64(),
            ox.as_secs_f64(),
            p.schedule.makespan,
            p.lower_bound,
            100.0 * p.gap,
            p.order.status.name()
        );
    }
    Ok(out)
}
