//! `kinofleet-planner bench`: the planning pipeline on many scenarios, repeated, reported as a
//! table of medians (and maxima) per stage. Benchmarks, not tests: nothing here asserts a time.

use crate::schedule::{Plan, PlanConfig, Progress, Refine, plan, refine_zones};
use kinofleet_shared::Fleet;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Median and largest of some durations.
fn median_max(mut xs: Vec<Duration>) -> (Duration, Duration) {
    xs.sort();
    (xs[xs.len() / 2], xs[xs.len() - 1])
}

/// Median and largest, in seconds, as table text; `-` without any.
fn median_max_text(xs: Vec<Duration>) -> String {
    if xs.is_empty() {
        return "-".to_string();
    }
    let (m, x) = median_max(xs);
    format!("{:.3} / {:.3}", m.as_secs_f64(), x.as_secs_f64())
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

/// When a plan's valid schedules came: the first (and its makespan), and the first within 1 %
/// of the plan's final lower bound (`None` if none was).
#[derive(Debug, Clone, Copy)]
struct Anytime {
    first: Option<(Duration, f64)>,
    within_1_percent: Option<Duration>,
}

/// Plans `fleet` once (then over finer zones when `refine` asks: [`refine_zones`]), timing every schedule the planner reports from the start of the call.
/// A refined plan that is not taken leaves its schedules out: they need not clear the first
/// zones.
fn plan_timed(
    fleet: &Fleet,
    config: &PlanConfig,
    refine: Refine,
) -> Result<(Plan, Duration, Anytime), String> {
    let started = Instant::now();
    let schedules = std::sync::Mutex::new(Vec::new());
    let record = |event| {
        if let Progress::Schedule(makespan) = event {
            let mut found = schedules
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            found.push((started.elapsed(), makespan));
        }
    };
    let mut p = plan(fleet, config, &record).map_err(|e| format!("{}: {e}", fleet.name))?;
    let first_zones = schedules
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .len();
    refine_zones(fleet, &mut p, config, refine, &record);
    let wall = started.elapsed();
    let mut schedules = schedules
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if !p.refinement.as_ref().is_some_and(|r| r.taken) {
        schedules.truncate(first_zones);
    }
    let good = p.lower_bound * 1.01 + 1e-9;
    let anytime = Anytime {
        first: schedules.first().copied(),
        within_1_percent: schedules.iter().find(|(_, m)| *m <= good).map(|(t, _)| *t),
    };
    Ok((p, wall, anytime))
}

/// Plans every scenario `repeat` times (each refined over finer zones when `refine` asks:
/// [`refine_zones`]) and returns a Markdown table.
pub fn run(
    scenarios: &[PathBuf],
    repeat: usize,
    config: &PlanConfig,
    refine: Refine,
) -> Result<String, String> {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "backend {}, time limit {:.0} s per MILP, {} repeats (median / max), {}, refine {:?}. First schedule and within 1 %: wall time from the start of planning to the first valid schedule and to the first within 1 % of the final lower bound (-: none was); zones, times and figures are the final plan's, plan wall includes both plans where one was refined.\n",
        config.solver.backend.name(),
        config.solver.time_limit.as_secs_f64(),
        repeat,
        machine(),
        refine
    );
    let _ = writeln!(
        out,
        "| scenario | robots | zones | binaries | zones ms | first schedule s | within 1 % s | lower-bound solve s | setpoint solve s | plan wall s | makespan s | first makespan s | lower bound s | gap % | setpoint status | finer zones |"
    );
    let _ = writeln!(
        out,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for path in scenarios {
        let fleet = Fleet::load(path).map_err(|e| e.to_string())?;
        let mut zones = Vec::new();
        let mut bound = Vec::new();
        let mut order = Vec::new();
        let mut first = Vec::new();
        let mut good = Vec::new();
        let mut wall = Vec::new();
        let mut last = None;
        let mut first_makespan = None;
        for _ in 0..repeat.max(1) {
            let (p, elapsed, anytime) = plan_timed(&fleet, config, refine)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            wall.push(elapsed);
            first.extend(anytime.first.map(|(t, _)| t));
            first_makespan = anytime.first.map(|(_, m)| m);
            good.extend(anytime.within_1_percent);
            zones.push(p.times.zones);
            bound.push(p.times.bound);
            order.push(p.times.order);
            last = Some(p);
        }
        let Some(p) = last else { continue };
        let ((zm, zx), (bm, bx), (om, ox)) =
            (median_max(zones), median_max(bound), median_max(order));
        let (first, good, (wm, wx)) = (
            median_max_text(first),
            median_max_text(good),
            median_max(wall),
        );
        let first_makespan = first_makespan.map_or_else(|| "-".to_string(), |m| format!("{m:.3}"));
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {:.1} / {:.1} | {first} | {good} | {:.3} / {:.3} | {:.3} / {:.3} | {:.3} / {:.3} | {:.3} | {first_makespan} | {:.3} | {:.2} | {} | {} |",
            fleet.name,
            fleet.robots.len(),
            p.zones.zones.len(),
            p.order.binaries,
            zm.as_secs_f64() * 1e3,
            zx.as_secs_f64() * 1e3,
            bm.as_secs_f64(),
            bx.as_secs_f64(),
            om.as_secs_f64(),
            ox.as_secs_f64(),
            wm.as_secs_f64(),
            wx.as_secs_f64(),
            p.schedule.makespan,
            p.lower_bound,
            100.0 * p.gap,
            p.order.status.name(),
            refinement_text(&p)
        );
    }
    Ok(out)
}

/// The table's "finer zones" cell: `-` when the plan was not refined, else whether the
/// refined plan was taken, with the first zones' count, makespan and gap.
fn refinement_text(p: &Plan) -> String {
    let Some(r) = &p.refinement else {
        return "-".to_string();
    };
    let first = format!(
        "first {} zones: {:.3} s, gap {:.2} %",
        r.coarse.zones,
        r.coarse.makespan,
        100.0 * r.coarse.gap()
    );
    match (&r.failed, r.taken) {
        (Some(why), _) => format!("failed ({why}); {first}"),
        (None, true) => format!("taken; {first}"),
        (None, false) => format!("not shorter; {first}"),
    }
}

/// Request `k` of `count` in the replanning benchmark: its switch time (spread over `horizon`
/// from 2 s on) and its path changes, sideways detours of one robot (every third request
/// three) from where each is just before the switch; empty if none has a straight stretch
/// ahead to detour along.
pub fn replan_request(
    running: &crate::replan::RunningPlan,
    k: usize,
    count: usize,
    horizon: f64,
) -> (f64, Vec<crate::replan::PathChange>) {
    use crate::replan::PathChange;
    use crate::synthetic::{DetourShape, detour_path};
    let n = running.fleet.robots.len();
    let t_s = 2.0 + horizon * k as f64 / count as f64;
    let picks: Vec<usize> = if k % 3 == 2 {
        vec![k % n, (k + 4) % n, (k + 8) % n]
    } else {
        vec![(k * 5) % n]
    };
    let changes = picks
        .iter()
        .filter_map(|&i| {
            let robot = &running.fleet.robots[i];
            let s = running.state_at(i, t_s - 0.1).s;
            let angle = if k.is_multiple_of(2) { 0.3 } else { -0.3 };
            let shape = DetourShape::for_robot(robot, angle);
            (0..60)
                .find_map(|j| detour_path(&robot.body.path, s, 2.5 + 0.5 * j as f64, &shape))
                .map(|path| PathChange {
                    robot: robot.body.id.clone(),
                    path,
                })
        })
        .collect();
    (t_s, changes)
}

/// The replanning benchmark: for each scenario, `count` path changes (sideways detours of one
/// or three robots from where they are, at spread-out switch times, each joined to the
/// previous result), timed in process. Prints per-stage medians and percentiles of accepted
/// replans, how many the model refused (each with its request, robots and reason), and the
/// final makespan against a from-scratch plan of the same final paths, and how many replans
/// needed robots planned ready to stop.
pub fn run_replan(
    scenarios: &[PathBuf],
    count: usize,
    budget: crate::replan::OrderBudget,
    config: &PlanConfig,
) -> Result<String, String> {
    use crate::replan::{RunningPlan, replan};
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{count} changes per scenario (1 robot, every third change 3), order search budget {:.0} ms, local search up to {:.0} ms, tracking margin {} m\n",
        budget.search.as_secs_f64() * 1e3,
        budget.improve.as_secs_f64() * 1e3,
        config.tracking_margin
    );
    let _ = writeln!(
        out,
        "| scenario | accepted | refused | total p50 | p90 | max | zones p50 | order p50 | order max | check p50 | running order kept | won back by local search | ready to stop | makespan replanned | from scratch |"
    );
    let _ = writeln!(
        out,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for path in scenarios {
        let fleet = Fleet::load(path).map_err(|e| e.to_string())?;
        let plan = crate::schedule::plan(&fleet, config, &|_| {}).map_err(|e| e.to_string())?;
        let mut running = RunningPlan::new(fleet.clone(), &plan, config.clone());
        let (mut totals, mut zones, mut orders, mut checks) = (vec![], vec![], vec![], vec![]);
        let mut refused = 0;
        let (mut kept, mut won_back, mut proven, mut ready) = (0, 0.0, 0, 0);
        let mut refusals = Vec::new();
        let horizon = plan.schedule.makespan * 0.6;
        for k in 0..count {
            let (t_s, changes) = replan_request(&running, k, count, horizon);
            if changes.is_empty() {
                continue;
            }
            let started = Instant::now();
            match replan(&running, &changes, t_s, budget) {
                Ok(done) => {
                    totals.push(started.elapsed().as_secs_f64() * 1e3);
                    zones.push(done.times.zones.as_secs_f64() * 1e3);
                    orders.push(done.times.order.as_secs_f64() * 1e3);
                    checks.push(done.times.check.as_secs_f64() * 1e3);
                    ready += usize::from(!done.ready_to_stop.is_empty());
                    if let Some(search) = done.order_search {
                        kept += usize::from(search.kept_running_order);
                        won_back += search.first_makespan - search.improved_makespan;
                        proven += usize::from(search.proven_optimal);
                    }
                    running = done.running;
                }
                Err(e) => {
                    refused += 1;
                    let robots: Vec<&str> = changes.iter().map(|c| c.robot.as_str()).collect();
                    refusals.push(format!(
                        "request {k} at t = {t_s:.3} s ({}): {e}",
                        robots.join(", ")
                    ));
                }
            }
        }
        let mut scratch_fleet = running.fleet.clone();
        for r in &mut scratch_fleet.robots {
            r.start_speed = 0.0;
        }
        let scratch = crate::schedule::plan(&scratch_fleet, config, &|_| {})
            .map(|p| format!("{:.3} s", p.schedule.makespan))
            .unwrap_or_else(|e| format!("failed: {e}"));
        let q = |v: &mut Vec<f64>, p: f64| {
            v.sort_by(f64::total_cmp);
            v.get(((v.len() as f64 - 1.0) * p).round() as usize)
                .copied()
                .unwrap_or(f64::NAN)
        };
        let accepted = totals.len();
        let name = path
            .file_stem()
            .map_or(String::new(), |s| s.to_string_lossy().into_owned());
        let _ = writeln!(
            out,
            "| {name} | {accepted} | {refused} | {:.1} ms | {:.1} ms | {:.1} ms | {:.1} ms | {:.2} ms | {:.2} ms | {:.1} ms | {kept} of {accepted} | {won_back:.3} s in all; {proven} of {accepted} proven optimal | {ready} of {accepted} | {:.3} s | {scratch} |",
            q(&mut totals, 0.5),
            q(&mut totals, 0.9),
            q(&mut totals, 1.0),
            q(&mut zones, 0.5),
            q(&mut orders, 0.5),
            q(&mut orders, 1.0),
            q(&mut checks, 0.5),
            running.schedule.makespan,
        );
        for refusal in refusals {
            let _ = writeln!(out, "|  | refused {refusal} |");
        }
    }
    Ok(out)
}
