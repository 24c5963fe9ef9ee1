//! Hot replanning end to end: planner, executor and simulated robots as real processes;
//! path changes requested over iceoryx2 while the fleet moves.
//!
//! Asserted for every run: accepted changes take over in the executor, never before their
//! switch time (the robots' first setpoint from them), or the executor refuses them at their
//! take-over and says so in its status (a robot is not where the planner predicted it, say a
//! gate released it meanwhile: the running schedule continues); none vanishes silently.
//! Every robot still arrives, the recorded trajectories never overlap
//! and setpoint speeds stay continuous across every switch (`check_trace`), and nothing is
//! left in /dev/shm. Refused requests leave the running schedule to complete unharmed.

use kinofleet_shared::ipc::iceoryx_resources;
use kinofleet_shared::ipc::replan::REPLAN_ACCEPTED;
use kinofleet_tests::fleet_run::{FleetRunConfig, FleetRunSummary, ScheduledReplan, run_fleet};
use std::process::Command;
use std::time::Duration;

static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn config(name: &str, replans: Vec<ScheduledReplan>) -> FleetRunConfig {
    let mut c = FleetRunConfig::for_test(name, "replan");
    c.time_scale = 2.0;
    c.replans = replans;
    // Test builds are unoptimised (zones and the check run about ten times slower): a long
    // lead keeps retries out of the tests (release builds take over within 100 ms; see the
    // README's figures).
    c.min_lead = Some(Duration::from_millis(800));
    c
}

fn detour(at: f64, robots: &[(&str, f64)]) -> ScheduledReplan {
    ScheduledReplan {
        at,
        robots: robots.iter().map(|(r, a)| (r.to_string(), *a)).collect(),
    }
}

fn run(config: &FleetRunConfig) -> FleetRunSummary {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let before = iceoryx_resources();
    let summary = run_fleet(config).unwrap_or_else(|e| panic!("fleet run failed: {e}"));
    assert!(summary.check.is_valid(), "{:#?}", summary.check.violations);
    assert!(summary.check.arrivals.iter().all(|(_, a)| a.is_some()));
    // Every accepted schedule takes over in the executor (switches are at least 20 ms
    // apart, so each runs for at least one tick) and never before its switch time: the
    // robots' first setpoint from it was published at or after the switch. Or the executor
    // refused it at its take-over and reported that in its status. How well the planner
    // predicts the robots is `prediction.rs`'s to judge, in simulated time; here the
    // processes share two cores with their lead, and a gate can release a robot meanwhile.
    for r in &summary.replans {
        if let Ok(answer) = &r.answer
            && answer.outcome == REPLAN_ACCEPTED
        {
            assert!(answer.switch_ns > r.sent_ns && answer.switch_ns >= r.answered_ns);
            let id = answer.schedule_id;
            let Some(takeover) = summary.trace.takeovers.iter().find(|t| t.schedule_id == id)
            else {
                let refusal = summary
                    .statuses
                    .iter()
                    .find(|s| s.last_refused_schedule == id)
                    .unwrap_or_else(|| {
                        panic!(
                            "schedule {id} was accepted but neither did a robot get a setpoint from it nor did the executor report refusing it: {:?}",
                            summary.trace.takeovers
                        )
                    });
                eprintln!(
                    "schedule {id} was refused at its take-over: robot {}, reason {}, by {:.3}",
                    refusal.last_refusal_robot, refusal.last_refusal, refusal.last_refusal_by
                );
                continue;
            };
            assert!(
                takeover.first_setpoint_ns >= answer.switch_ns,
                "schedule {id} took over {} ns before its switch",
                answer.switch_ns - takeover.first_setpoint_ns
            );
        }
    }
    let _ = std::fs::remove_file(&config.trace);
    let leftovers: Vec<_> = iceoryx_resources().difference(&before).cloned().collect();
    assert!(leftovers.is_empty(), "left behind {leftovers:?}");
    summary
}

fn accepted(summary: &FleetRunSummary) -> usize {
    for r in &summary.replans {
        match &r.answer {
            Ok(a) => eprintln!(
                "t = {}: {}",
                r.requested_at,
                kinofleet_planner::replan::describe_answer(a)
            ),
            Err(e) => eprintln!("t = {}: no answer: {e}", r.requested_at),
        }
    }
    summary
        .replans
        .iter()
        .filter(|r| matches!(&r.answer, Ok(a) if a.outcome == REPLAN_ACCEPTED))
        .count()
}

#[test]
fn one_robot_rerouted_mid_run_in_cross12() {
    let summary = run(&config("cross12", vec![detour(5.5, &[("r03", 0.3)])]));
    assert_eq!(accepted(&summary), 1);
    let first = summary.executed_schedules[0];
    assert_eq!(summary.executed_schedules, vec![first, first + 1]);
}

#[test]
fn three_robots_rerouted_at_once_mid_run_in_cross12() {
    let c = config(
        "cross12",
        vec![detour(6.0, &[("r02", 0.3), ("r06", -0.3), ("r10", 0.3)])],
    );
    let summary = run(&c);
    assert_eq!(accepted(&summary), 1);
}

#[test]
fn one_robot_and_then_three_robots_rerouted_mid_run_in_radial12() {
    let c = config(
        "radial12",
        vec![
            detour(6.0, &[("r03", 0.3)]),
            detour(7.0, &[("r00", 0.3), ("r04", 0.3), ("r08", 0.3)]),
        ],
    );
    let summary = run(&c);
    assert_eq!(accepted(&summary), 2);
}

#[test]
fn ten_changes_in_a_row_leave_a_consistent_fleet() {
    // Some are requested 0.1 s apart: the second arrives while the first is being planned
    // or before it has taken over.
    let robots = [
        "r00", "r02", "r04", "r06", "r08", "r10", "r01", "r03", "r05", "r07",
    ];
    let times = [3.0, 3.1, 5.0, 5.1, 7.0, 9.0, 9.1, 11.0, 13.0, 15.0];
    let replans = robots
        .iter()
        .zip(times)
        .enumerate()
        .map(|(k, (r, t))| detour(t, &[(r, if k % 2 == 0 { 0.3 } else { -0.3 })]))
        .collect();
    let summary = run(&config("cross12", replans));
    assert_eq!(summary.replans.len(), 10);
    // Each is answered; the model may refuse a detour it cannot fit, never silently.
    for r in &summary.replans {
        assert!(r.answer.is_ok(), "{:?}", r.answer);
    }
    assert!(accepted(&summary) >= 5);
}

#[test]
fn an_infeasible_request_is_refused_and_the_old_schedule_completes() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let c = config("cross5", Vec::new());
    // Run the fleet on a thread and send, through the CLI as an operator would, a path
    // that does not start where the robot is.
    let prefix = c.prefix.clone();
    let fleet = std::thread::spawn(move || run_fleet(&c));
    std::thread::sleep(Duration::from_secs(4));
    let path = std::env::temp_dir().join(format!("kinofleet-bad-path-{}.json", std::process::id()));
    std::fs::write(
        &path,
        r#"{"start": [50.0, 50.0, 0.0], "segments": [{"line": 5.0}]}"#,
    )
    .expect("temp file");
    let planner = kinofleet_tests::fleet_run::default_bin_dir().join("kinofleet-planner");
    let out = Command::new(planner)
        .args(["replan", "--robot"])
        .arg("r02")
        .arg("--path")
        .arg(&path)
        .args(["--prefix", &prefix])
        .output()
        .expect("replan runs");
    let _ = std::fs::remove_file(&path);
    let text = String::from_utf8_lossy(&out.stdout);
    let summary = fleet
        .join()
        .expect("no panic")
        .expect("the fleet run completes");
    assert_eq!(
        out.status.code(),
        Some(1),
        "{text} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("replan refused") && text.contains("r02"),
        "{text}"
    );
    assert!(summary.check.is_valid(), "{:#?}", summary.check.violations);
    assert_eq!(
        summary.executed_schedules.len(),
        1,
        "only the original schedule ran: {:?}",
        summary.executed_schedules
    );
}

/// The planner's side of a take-over refusal, with the test in the executor's place (a real
/// `kinofleet-planner serve`, typed services only): a schedule the executor refuses never
/// ran, so the planner falls back to the one before and plans the refused path change again,
/// from the executor's newest status; a change refused at every one of its take-overs is
/// given up after three retries, and the log says so.
#[test]
fn a_change_refused_at_its_take_over_is_planned_again_until_it_is_given_up() {
    use kinofleet_executor::plan::ActivePlan;
    use kinofleet_shared::ipc::replan::DecodedChange;
    use kinofleet_shared::ipc::services::{executor_status_service, schedule_service};
    use kinofleet_shared::ipc::{ExecutorStatusMsg, MAX_ROBOTS, MESSAGE_VERSION, ServiceNames};
    use kinofleet_shared::time::monotonic_now_ns;
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let before = iceoryx_resources();
    let mut c = config("cross5", vec![]);
    c.prefix = format!("retry-{}", std::process::id());
    let fleet = kinofleet_shared::Fleet::load(&c.scenario).expect("scenario");
    let names = ServiceNames::new(&c.prefix).expect("prefix");
    let node = kinofleet_shared::ipc::open_node().expect("node");
    let schedules = schedule_service(&node, &names)
        .expect("service")
        .subscriber_builder()
        .create()
        .expect("subscriber");
    let status = executor_status_service(&node, &names)
        .expect("service")
        .publisher_builder()
        .create()
        .expect("publisher");
    let mut planner = kinofleet_tests::fleet_run::Proc::start(
        "kinofleet-planner",
        &c.bin_dir,
        &kinofleet_tests::fleet_run::planner_args(&c),
    )
    .expect("the planner starts");
    let watchdog = std::time::Instant::now() + c.timeout;
    // The executor's status: robots on time, and the refusal of `refused` (0: none).
    let report = |running: u64, refused: u64| ExecutorStatusMsg {
        version: MESSAGE_VERSION,
        robot_count: fleet.robots.len() as u32,
        schedule_id: running,
        ticks: 1,
        stamp_ns: monotonic_now_ns(),
        progress: [0.0; MAX_ROBOTS],
        jitter_ns: [0; 4],
        compute_ns: [0; 4],
        overruns: 0,
        skipped: 0,
        period_ns: 100_000_000,
        rejected_schedules: 0,
        unsent_setpoints: 0,
        refused_takeovers: u64::from(refused != 0),
        last_refused_schedule: refused,
        last_refusal: kinofleet_shared::ipc::REFUSED_CANNOT_STOP,
        last_refusal_robot: 1,
        last_refusal_by: 0.25,
        flags: 0,
        delay: [0.0; MAX_ROBOTS],
        holds: [0; MAX_ROBOTS],
        held_mask: 0,
        lost_mask: 0,
        rest_s: [0.0; MAX_ROBOTS],
        off_schedule_mask: 0,
        held_back_mask: 0,
    };
    // The planner runs and the watchdog has not fired.
    let still_waiting = |planner: &mut kinofleet_tests::fleet_run::Proc| {
        let log = planner.stderr_so_far();
        assert!(planner.exited().is_none(), "the planner exited: {log}");
        assert!(std::time::Instant::now() < watchdog, "watchdog: {log}");
    };
    // The next schedule published, as the executor would validate it.
    let next_schedule =
        |running: u64, refused: u64, planner: &mut kinofleet_tests::fleet_run::Proc| loop {
            status.send_copy(report(running, refused)).expect("status");
            if let Some(sample) = schedules.receive().expect("receive") {
                return ActivePlan::from_message(&sample, c.time_scale).expect("a valid schedule");
            }
            still_waiting(planner);
            std::thread::sleep(Duration::from_millis(20));
        };
    let first = next_schedule(0, 0, &mut planner);
    // Robot r01 detours ahead of where it starts.
    let robot = &fleet.robots[1];
    let spec = (0..40)
        .find_map(|k| {
            kinofleet_planner::synthetic::detour_path(
                &robot.body.path,
                0.0,
                4.0 + 0.5 * k as f64,
                &kinofleet_planner::synthetic::DetourShape::for_robot(robot, 0.4),
            )
        })
        .expect("a straight stretch");
    let change = DecodedChange {
        robot: robot.body.id.clone(),
        path_json: serde_json::to_string(&spec).expect("json"),
    };
    status
        .send_copy(report(first.schedule_id, 0))
        .expect("status");
    let answer =
        kinofleet_planner::replan::request_replan(&names, &[change], Duration::from_secs(30))
            .expect("the planner answers");
    assert_eq!(answer.outcome, REPLAN_ACCEPTED, "{answer:?}");
    let changed = next_schedule(first.schedule_id, 0, &mut planner);
    assert_eq!(changed.schedule_id, answer.schedule_id);
    let detoured = changed.robots[1].path.length();
    assert!(
        (detoured - first.robots[1].path.length()).abs() > 1e-3,
        "r01's path changed"
    );
    // Refused at every take-over: planned again three times, from the schedule that kept
    // running, each time with r01's detour.
    let mut refused = changed.schedule_id;
    for retry in 1..=3 {
        let again = next_schedule(first.schedule_id, refused, &mut planner);
        assert!(again.schedule_id > refused, "retry {retry}: a new schedule");
        assert!(
            (again.robots[1].path.length() - detoured).abs() < 1e-6,
            "retry {retry}: r01 keeps its detour"
        );
        refused = again.schedule_id;
    }
    // The fourth refusal gives the change up.
    while !planner.stderr_so_far().contains("is given up") {
        status
            .send_copy(report(first.schedule_id, refused))
            .expect("status");
        still_waiting(&mut planner);
        std::thread::sleep(Duration::from_millis(20));
    }
    let log = planner.stderr_so_far();
    assert!(
        log.contains("the change of r01 was refused 4 times and is given up"),
        "{log}"
    );
    assert!(
        schedules.receive().expect("receive").is_none(),
        "no fifth schedule"
    );
    assert_eq!(
        log.matches("planned the refused change of r01 again")
            .count(),
        3,
        "{log}"
    );
    drop((planner, schedules, status, node));
    let leftovers: Vec<_> = iceoryx_resources().difference(&before).cloned().collect();
    assert!(leftovers.is_empty(), "left behind {leftovers:?}");
}
