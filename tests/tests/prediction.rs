//! A replan from the robots' real states predicts each robot's command at the switch from an
//! executor status (`kinofleet_planner::replan::measure`); the executor then takes the new
//! plan over only if every command is where the plan starts it, or trails it (a command off
//! its schedule may trail by `TAKEOVER_TRAIL`, never lead). Here the real executor runs
//! cross12 with r03 stalled for 5 s (robots slow for it, brake at its gates, then rejoin
//! their schedules), and every status is carried a lead ahead by the planner's prediction
//! and compared with the command the executor actually had then.

use kinofleet_executor::executor::{DEFAULT_SETPOINT_HORIZON_NS, Executor};
use kinofleet_executor::gating::{GatingConfig, Report};
use kinofleet_executor::stats::LoopStats;
use kinofleet_planner::replan::Measured;
use kinofleet_planner::replan::measure::measure_robots;
use kinofleet_shared::ipc::{ExecutorStatusMsg, TAKEOVER_TRAIL};
use kinofleet_tests::closed_loop::{START_NS, prepare_bundled};

/// Executor period, ns.
const PERIOD_NS: u64 = 10_000_000;
/// How far a command may lead its new plan at a take-over (the executor's tolerance), m.
const LEAD_ALLOWED: f64 = 0.025;

/// One tick's status and every robot's command then.
struct Tick {
    t: f64,
    status: ExecutorStatusMsg,
    commands: Vec<f64>,
}

/// cross12 through the real executor, r03's robot standing still from 8 s to 13 s (the others
/// track their setpoints exactly); every tick's status and commands.
fn stalled_run() -> (kinofleet_tests::closed_loop::Prepared, Vec<Tick>) {
    let prepared = prepare_bundled("cross12").unwrap_or_else(|e| panic!("{e}"));
    let plan = prepared.plan.clone();
    let stalled = plan.robots.iter().position(|r| r.id == "r03").expect("r03");
    let mut executor = Executor::with_config(DEFAULT_SETPOINT_HORIZON_NS, GatingConfig::default());
    executor.offer(plan.clone());
    let mut reports: Vec<Option<Report>> = vec![None; plan.robots.len()];
    let mut ticks = Vec::new();
    for k in 0..8000u64 {
        let now = START_NS + k * PERIOD_NS;
        let t = plan.schedule_time(now);
        let _ = executor.take_over(now);
        for (i, r) in reports.iter_mut().enumerate() {
            let (s, v) = r.map_or((0.0, 0.0), |r| (r.s, r.v));
            let stands = i == stalled && (8.0..13.0).contains(&t);
            *r = Some(Report::on_track(s, if stands { 0.0 } else { v }, now));
        }
        let setpoints = executor.tick(now, &reports).to_vec();
        for sp in &setpoints {
            let i = sp.robot as usize;
            if !(i == stalled && (8.0..13.0).contains(&t)) {
                reports[i] = Some(Report::on_track(sp.s, sp.v, now));
            }
        }
        ticks.push(Tick {
            t,
            status: executor.status(now, &LoopStats::default()),
            commands: executor.governors().iter().map(|g| g.command.s).collect(),
        });
        if executor
            .governors()
            .iter()
            .zip(plan.robots.iter())
            .all(|(g, r)| g.command.s >= r.path.length() - 1e-9)
        {
            break;
        }
    }
    (prepared, ticks)
}

/// Every robot the status shows free (neither held, held back nor lost) is predicted, a
/// lead ahead, at or ahead of where the executor's command then is, by at most what the
/// executor lets a command trail: a take-over at that switch would not be refused for it.
/// Robots off their schedules and rejoining them are among them (the run would test nothing
/// without them); those that nothing holds back until the switch are predicted where the
/// executor has them, within what a take-over allows.
#[test]
fn free_commands_are_predicted_where_the_executor_has_them_a_lead_later() {
    let (prepared, ticks) = stalled_run();
    let running = &prepared.running;
    let (mut rejoining, mut worst_lead, mut worst_rejoining_error) = (0usize, f64::MIN, 0.0_f64);
    for lead_ticks in [10usize, 80, 170] {
        for (k, tick) in ticks.iter().enumerate().step_by(5) {
            let Some(later) = ticks.get(k + lead_ticks) else {
                break;
            };
            let status = &tick.status;
            let measured = measure_robots(running, status, tick.t, later.t);
            for (i, m) in measured.iter().enumerate() {
                let bit = |mask: u64| mask >> i & 1 == 1;
                if bit(status.held_mask) || bit(status.held_back_mask) || bit(status.lost_mask) {
                    continue;
                }
                let predicted = Measured::state(m.as_ref(), running, i, later.t).s;
                let actual = later.commands[i];
                let lead = actual - predicted;
                worst_lead = worst_lead.max(lead);
                assert!(
                    lead <= LEAD_ALLOWED,
                    "robot {i} at {:.2} s, {lead_ticks} ticks ahead: predicted {predicted:.4} m, the executor had it at {actual:.4} m ({m:?})",
                    tick.t
                );
                // Held or held back on the way, it trails its prediction: a take-over allows
                // that up to TAKEOVER_TRAIL, and a stop line can cost more.
                let free_throughout = ticks[k..=k + lead_ticks].iter().all(|later| {
                    (later.status.held_mask | later.status.held_back_mask) >> i & 1 == 0
                });
                if bit(status.off_schedule_mask) && free_throughout {
                    rejoining += 1;
                    worst_rejoining_error = worst_rejoining_error.max(lead.abs());
                    assert!(
                        -lead <= TAKEOVER_TRAIL,
                        "robot {i} at {:.2} s, {lead_ticks} ticks ahead: predicted {predicted:.4} m, {:.4} m ahead of the executor's command",
                        tick.t,
                        -lead
                    );
                }
            }
        }
    }
    println!(
        "{rejoining} predictions of rejoining commands, worst error {worst_rejoining_error:.4} m; worst lead of a free command over its prediction {worst_lead:.4} m"
    );
    assert!(rejoining > 100, "only {rejoining} rejoining commands seen");
    assert!(
        worst_rejoining_error <= 0.05,
        "a rejoining command {worst_rejoining_error:.4} m from its prediction"
    );
}
