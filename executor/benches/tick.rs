//! Executor compute per tick (criterion, release): every robot's setpoint for one instant, for
//! 12, 64 (the message capacity) robots on SCC paths (clothoids are the costly pieces), open
//! loop and closed loop (robot states in, about 60 gates per 12 robots, as scc12's zones; and
//! 64 robots each following the previous one through a staircase of 60 gates, 3780 in all,
//! as the lanes of warehouse60 give).
//!
//! Run: `cargo bench -p kinofleet-executor --bench tick`.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use kinofleet_executor::executor::{DEFAULT_SETPOINT_HORIZON_NS, Executor};
use kinofleet_executor::gating::{GatingConfig, Report};
use kinofleet_executor::plan::ActivePlan;
use kinofleet_shared::Fleet;
use kinofleet_shared::document::ScheduleDoc;
use kinofleet_shared::gating::{Gate, Release};
use kinofleet_shared::ipc::zeroed::zeroed_in_place;
use kinofleet_shared::ipc::{ScheduleMsg, encode_schedule};
use std::hint::black_box;

/// scc12's robots, copied onto a grid of floors 60 m apart until there are `n`.
fn fleet_of(n: usize) -> Fleet {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenarios/scc12.json");
    let mut doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).expect("scc12")).expect("json");
    let base = doc["robots"].as_array().expect("robots").clone();
    let robots: Vec<serde_json::Value> = (0..n)
        .map(|i| {
            let mut r = base[i % base.len()].clone();
            let copy = (i / base.len()) as f64;
            r["id"] = serde_json::json!(format!("c{i:02}"));
            let start = r["path"]["start"].as_array_mut().expect("start");
            start[0] = serde_json::json!(start[0].as_f64().expect("x") + 60.0 * copy);
            r
        })
        .collect();
    doc["robots"] = serde_json::Value::Array(robots);
    Fleet::from_json(&doc.to_string()).expect("valid fleet")
}

fn plan_for(fleet: &Fleet) -> std::sync::Arc<ActivePlan> {
    let doc = ScheduleDoc::uncoordinated(fleet);
    let mut slot = Box::<ScheduleMsg>::new_uninit();
    let msg = zeroed_in_place(&mut slot);
    encode_schedule(msg, fleet, &doc, 1, 0, 0).expect("fits");
    ActivePlan::from_message(msg, 1.0).expect("valid")
}

/// `plan` with gates between the robots of each 12-robot copy: every robot waits on each
/// earlier robot of its copy, at a third of its path, until that one is a fifth along its own.
fn gated(plan: &ActivePlan) -> std::sync::Arc<ActivePlan> {
    let mut plan = plan.clone();
    let n = plan.robots.len();
    for j in 0..n {
        for i in (j - j % 12)..j {
            let gate = Gate {
                robot: j,
                stop_s: plan.robots[j].path.length() / 3.0,
                clear_s: plan.robots[j].path.length() / 2.0,
                release: Release::Robot {
                    robot: i,
                    past_s: plan.robots[i].path.length() / 5.0,
                },
            };
            plan.gate_slack.push(0.0);
            plan.gates.push(gate);
        }
    }
    plan.index_gates();
    std::sync::Arc::new(plan)
}

/// `plan` with a staircase of `per_robot` gates on every robot but the first, as lanes cut
/// into pieces give (warehouse60: 3731 gates for 60 robots): robot `j` follows robot `j - 1`,
/// its k-th stop line at k / per_robot of its path, released when the leader is a piece
/// further along.
fn followers(plan: &ActivePlan, per_robot: usize) -> std::sync::Arc<ActivePlan> {
    let mut plan = plan.clone();
    for j in 1..plan.robots.len() {
        let (mine, leader) = (
            plan.robots[j].path.length(),
            plan.robots[j - 1].path.length(),
        );
        for k in 0..per_robot {
            let at = |len: f64, k: usize| len * k as f64 / per_robot as f64;
            let gate = Gate {
                robot: j,
                stop_s: at(mine, k),
                clear_s: at(mine, k + 1),
                release: Release::Robot {
                    robot: j - 1,
                    past_s: at(leader, k + 1),
                },
            };
            plan.gate_slack.push(0.0);
            plan.gates.push(gate);
        }
    }
    plan.index_gates();
    std::sync::Arc::new(plan)
}

/// Closed loop: each tick gets the robots' states (here: where the last tick commanded them).
fn tick_gated(c: &mut Criterion) {
    let mut group = c.benchmark_group("executor_tick_gated");
    let cases = [
        ("12", 12, None),
        ("64", 64, None),
        ("64_staircases_3780_gates", 64, Some(60)),
    ];
    for (name, n, staircase) in cases {
        let fleet = fleet_of(n);
        let plan = match staircase {
            None => gated(&plan_for(&fleet)),
            Some(per_robot) => followers(&plan_for(&fleet), per_robot),
        };
        let mut now = 0u64;
        let mut executor =
            Executor::with_config(DEFAULT_SETPOINT_HORIZON_NS, GatingConfig::default());
        executor.offer(plan.clone());
        let mut reports = vec![None; n];
        group.bench_with_input(BenchmarkId::from_parameter(name), &n, |b, _| {
            b.iter(|| {
                if now > 40_000_000_000 {
                    // Start over: a fresh executor on the same plan.
                    now = 0;
                    executor =
                        Executor::with_config(DEFAULT_SETPOINT_HORIZON_NS, GatingConfig::default());
                    executor.offer(plan.clone());
                }
                let _ = executor.take_over(now);
                let setpoints = executor.tick(black_box(now), &reports);
                for sp in setpoints {
                    reports[sp.robot as usize] = Some(Report::on_track(sp.s, sp.v, now));
                }
                now += 10_000_000;
                black_box(setpoints.len())
            })
        });
    }
    group.finish();
}

fn tick(c: &mut Criterion) {
    let mut group = c.benchmark_group("executor_tick");
    for n in [12, 64] {
        let fleet = fleet_of(n);
        let mut executor = Executor::with_config(
            DEFAULT_SETPOINT_HORIZON_NS,
            GatingConfig {
                open_loop: true,
                ..GatingConfig::default()
            },
        );
        executor.offer(plan_for(&fleet));
        // Sweep through the whole motion so every piece kind (lines, clothoids, arcs) is hit.
        let mut now = 0u64;
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                now = (now + 7_919_000) % 30_000_000_000;
                let _ = executor.take_over(now);
                black_box(executor.tick(black_box(now), &[]).len())
            })
        });
    }
    group.finish();
}

criterion_group!(benches, tick, tick_gated);
criterion_main!(benches);
