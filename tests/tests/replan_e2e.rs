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

/// The executor's place in the take-over refusal tests: a real `kinofleet-planner serve`,
/// with the test publishing the executor's status (robots on time, and the refusal it
/// chooses) and reading every schedule published, as the executor would validate it.
struct StandInExecutor {
    c: FleetRunConfig,
    fleet: kinofleet_shared::Fleet,
    schedules: iceoryx2::port::subscriber::Subscriber<
        iceoryx2::prelude::ipc::Service,
        kinofleet_shared::ipc::ScheduleMsg,
        (),
    >,
    status: iceoryx2::port::publisher::Publisher<
        iceoryx2::prelude::ipc::Service,
        kinofleet_shared::ipc::ExecutorStatusMsg,
        (),
    >,
    planner: kinofleet_tests::fleet_run::Proc,
    watchdog: std::time::Instant,
    /// Every schedule id received, in order, repeats included (the planner publishes the
    /// schedule it falls back to once more).
    received: Vec<u64>,
    names: kinofleet_shared::ipc::ServiceNames,
    // Declared last: the ports above close before their node.
    node: iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
}

impl StandInExecutor {
    fn start(tag: &str) -> StandInExecutor {
        use kinofleet_shared::ipc::services::{executor_status_service, schedule_service};
        let mut c = config("cross5", vec![]);
        c.prefix = format!("{tag}-{}", std::process::id());
        let fleet = kinofleet_shared::Fleet::load(&c.scenario).expect("scenario");
        let names = kinofleet_shared::ipc::ServiceNames::new(&c.prefix).expect("prefix");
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
        let planner = kinofleet_tests::fleet_run::Proc::start(
            "kinofleet-planner",
            &c.bin_dir,
            &kinofleet_tests::fleet_run::planner_args(&c),
        )
        .expect("the planner starts");
        let watchdog = std::time::Instant::now() + c.timeout;
        StandInExecutor {
            c,
            fleet,
            schedules,
            status,
            planner,
            watchdog,
            received: Vec::new(),
            names,
            node,
        }
    }

    /// The executor's status: robots on time, running `running`, and the refusal of
    /// `refused` (0: none).
    fn report(&self, running: u64, refused: u64) -> kinofleet_shared::ipc::ExecutorStatusMsg {
        let mut slot = std::mem::MaybeUninit::<kinofleet_shared::ipc::ExecutorStatusMsg>::uninit();
        let status = kinofleet_shared::ipc::zeroed::zeroed_in_place(&mut slot);
        status.version = kinofleet_shared::ipc::MESSAGE_VERSION;
        status.robot_count = self.fleet.robots.len() as u32;
        status.schedule_id = running;
        status.ticks = 1;
        status.stamp_ns = kinofleet_shared::time::monotonic_now_ns();
        status.period_ns = 100_000_000;
        status.refused_takeovers = u64::from(refused != 0);
        status.last_refused_schedule = refused;
        status.last_refusal = kinofleet_shared::ipc::REFUSED_CANNOT_STOP;
        status.last_refusal_robot = 1;
        status.last_refusal_by = 0.25;
        *status
    }

    /// Reports `running` and `refused` once.
    fn send(&self, running: u64, refused: u64) {
        self.status
            .send_copy(self.report(running, refused))
            .expect("status");
    }

    /// Fails the test if the planner exited or the watchdog fired.
    fn still_waiting(&mut self) {
        let log = self.planner.stderr_so_far();
        assert!(self.planner.exited().is_none(), "the planner exited: {log}");
        assert!(std::time::Instant::now() < self.watchdog, "watchdog: {log}");
    }

    /// The next new schedule published (one received before is skipped, as the executor
    /// ignores it), reporting `running` and `refused` meanwhile.
    fn next_schedule(
        &mut self,
        running: u64,
        refused: u64,
    ) -> std::sync::Arc<kinofleet_executor::plan::ActivePlan> {
        loop {
            self.send(running, refused);
            while let Some(sample) = self.schedules.receive().expect("receive") {
                let plan =
                    kinofleet_executor::plan::ActivePlan::from_message(&sample, self.c.time_scale)
                        .expect("a valid schedule");
                let seen = self.received.contains(&plan.schedule_id);
                self.received.push(plan.schedule_id);
                if !seen {
                    return plan;
                }
            }
            self.still_waiting();
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Reports `running` and `refused` until the planner's log says `what`.
    fn until_logged(&mut self, running: u64, refused: u64, what: &str) {
        while !self.planner.stderr_so_far().contains(what) {
            self.send(running, refused);
            self.still_waiting();
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Robot r01's detour ahead of where it starts, written where the CLI can read it.
    fn detour_file(&self) -> std::path::PathBuf {
        let robot = &self.fleet.robots[1];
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
        let file = std::env::temp_dir().join(format!("{}-r01.json", self.c.prefix));
        std::fs::write(&file, serde_json::to_string(&spec).expect("json")).expect("temp file");
        file
    }

    /// `kinofleet-planner replan` for r01's detour, as an operator runs it (it waits for the
    /// take-over).
    fn request_detour(&self) -> std::process::Child {
        let file = self.detour_file();
        Command::new(self.c.bin_dir.join("kinofleet-planner"))
            .args(["replan", "--robot", "r01", "--path"])
            .arg(&file)
            .args(["--prefix", &self.c.prefix, "--timeout", "60"])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("replan runs")
    }
}

/// What `kinofleet-planner replan` printed and how it ended.
fn finished(child: std::process::Child) -> (Option<i32>, String) {
    let out = child.wait_with_output().expect("replan ends");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.code(), text)
}

/// The planner's side of a take-over refusal, with the test in the executor's place (a real
/// `kinofleet-planner serve`, typed services only): a schedule the executor refuses never
/// ran, so the planner falls back to the one before and plans the refused path change again,
/// from the executor's newest status; a change refused at every one of its take-overs is
/// given up after three retries, and the log says so. The operator's `replan`, answered
/// "accepted" before the first refusal, follows the change through the planner's status and
/// ends saying it was not executed (exit 1).
#[test]
fn a_change_refused_at_its_take_over_is_planned_again_until_it_is_given_up() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let before = iceoryx_resources();
    let mut executor = StandInExecutor::start("retry");
    let first = executor.next_schedule(0, 0);
    executor.send(first.schedule_id, 0);
    let operator = executor.request_detour();
    let changed = executor.next_schedule(first.schedule_id, 0);
    let detoured = changed.robots[1].path.length();
    assert!(
        (detoured - first.robots[1].path.length()).abs() > 1e-3,
        "r01's path changed"
    );
    // Refused at every take-over: planned again three times, from the schedule that kept
    // running, each time with r01's detour.
    let mut refused = changed.schedule_id;
    for retry in 1..=3 {
        let again = executor.next_schedule(first.schedule_id, refused);
        assert!(again.schedule_id > refused, "retry {retry}: a new schedule");
        assert!(
            (again.robots[1].path.length() - detoured).abs() < 1e-6,
            "retry {retry}: r01 keeps its detour"
        );
        refused = again.schedule_id;
    }
    // The fourth refusal gives the change up.
    executor.until_logged(first.schedule_id, refused, "is given up");
    let log = executor.planner.stderr_so_far();
    assert!(
        log.contains("the change of r01 was refused 4 times and is given up"),
        "{log}"
    );
    while let Some(sample) = executor.schedules.receive().expect("receive") {
        executor.received.push(sample.schedule_id);
    }
    assert!(
        executor.received.iter().all(|&id| id <= refused),
        "no fifth schedule: {:?}",
        executor.received
    );
    // After each refusal the schedule that runs is published again, so what a late
    // subscriber (a restarted endpoint or executor) receives is the one that runs.
    let repeats = executor
        .received
        .iter()
        .filter(|&&id| id == first.schedule_id)
        .count();
    assert!(repeats >= 2, "{:?}", executor.received);
    let late = kinofleet_shared::ipc::services::schedule_service(&executor.node, &executor.names)
        .expect("service")
        .subscriber_builder()
        .create()
        .expect("subscriber");
    let history = loop {
        // The planner hands its history to a new subscriber at its next round.
        if let Some(sample) = late.receive().expect("receive") {
            break sample.schedule_id;
        }
        executor.still_waiting();
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(
        history, first.schedule_id,
        "a late subscriber gets the running schedule"
    );
    drop(late);
    assert_eq!(
        log.matches("planned the refused change of r01 again")
            .count(),
        3,
        "{log}"
    );
    let (code, text) = finished(operator);
    assert!(text.contains("replan accepted"), "{text}");
    assert!(
        text.contains("not executed: the executor refused the change at 4 take-over(s)")
            && text.contains(&format!("last schedule {refused}")),
        "{text}"
    );
    assert_eq!(code, Some(1), "{text}");
    drop(executor);
    let leftovers: Vec<_> = iceoryx_resources().difference(&before).cloned().collect();
    assert!(leftovers.is_empty(), "left behind {leftovers:?}");
}

/// The common case of a refused take-over: the planner's retry takes over. The operator's
/// `replan` follows the change from the refused schedule to the retry and reports that the
/// retry runs it (exit 0), not the schedule it was first answered with.
#[test]
fn a_change_refused_once_at_its_take_over_is_reported_taken_over_by_its_retry() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let before = iceoryx_resources();
    let mut executor = StandInExecutor::start("retry-once");
    let first = executor.next_schedule(0, 0);
    executor.send(first.schedule_id, 0);
    let operator = executor.request_detour();
    let changed = executor.next_schedule(first.schedule_id, 0);
    let retry = executor.next_schedule(first.schedule_id, changed.schedule_id);
    assert!(retry.schedule_id > changed.schedule_id);
    // The retry takes over.
    let watchdog = std::time::Instant::now() + Duration::from_secs(60);
    let mut operator = operator;
    while operator.try_wait().expect("replan runs").is_none() {
        executor.send(retry.schedule_id, changed.schedule_id);
        executor.still_waiting();
        assert!(std::time::Instant::now() < watchdog, "replan never ended");
        std::thread::sleep(Duration::from_millis(20));
    }
    let (code, text) = finished(operator);
    assert!(
        text.contains(&format!(
            "replan accepted: schedule {}",
            changed.schedule_id
        )),
        "{text}"
    );
    assert!(
        text.contains(&format!(
            "took over: schedule {} runs the change, after the executor refused 1 earlier take-over(s)",
            retry.schedule_id
        )),
        "{text}"
    );
    assert_eq!(code, Some(0), "{text}");
    drop(executor);
    let leftovers: Vec<_> = iceoryx_resources().difference(&before).cloned().collect();
    assert!(leftovers.is_empty(), "left behind {leftovers:?}");
}
