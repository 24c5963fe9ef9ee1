//! Closed-loop execution through the real processes: robots that stall, stop reporting, a
//! fleet paused by its operator and an executor restarted mid-run. Every trace is judged by
//! `check_trace`; the executor's statuses say who was held and who was lost.

use kinofleet_planner::check::trace::TraceViolation;
use kinofleet_planner::replay::{ReplayConfig, WaitKind, from_trace};
use kinofleet_shared::ipc::{EXECUTOR_PAUSED, iceoryx_resources};
use kinofleet_tests::fleet_run::{
    EndpointKill, FleetRunConfig, FleetRunSummary, SETTLED_FOR, run_fleet,
};

/// The processes of one test share two cores; runs must not overlap.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A finished run: its summary, and its trace file, removed when the test passes (kept for
/// `check-trace` when it fails).
struct Run {
    summary: FleetRunSummary,
    trace: std::path::PathBuf,
}

impl std::ops::Deref for Run {
    type Target = FleetRunSummary;
    fn deref(&self) -> &FleetRunSummary {
        &self.summary
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("trace kept: {}", self.trace.display());
        } else {
            let _ = std::fs::remove_file(&self.trace);
        }
    }
}

/// Runs `config`, asserts nothing is left in /dev/shm, and returns the summary.
fn run(config: &FleetRunConfig) -> Run {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let before = iceoryx_resources();
    let summary = run_fleet(config).unwrap_or_else(|e| panic!("fleet run failed: {e}"));
    if config.restart_executor_at.is_none() {
        let leftovers: Vec<_> = iceoryx_resources().difference(&before).cloned().collect();
        assert!(leftovers.is_empty(), "left behind {leftovers:?}");
    }
    Run {
        summary,
        trace: config.trace.clone(),
    }
}

fn assert_valid_and_arrived(what: &str, summary: &FleetRunSummary) {
    assert!(
        summary.check.is_valid(),
        "{what}: {:#?}",
        summary.check.violations
    );
    assert!(
        summary.check.arrivals.iter().all(|(_, a)| a.is_some()),
        "{what}: {:?}",
        summary.check.arrivals
    );
}

/// Robots that arrived.
fn arrived(summary: &FleetRunSummary) -> usize {
    summary
        .check
        .arrivals
        .iter()
        .filter(|(_, a)| a.is_some())
        .count()
}

/// The executor's last status that names its schedule.
fn last_status(summary: &FleetRunSummary) -> kinofleet_shared::ipc::ExecutorStatusMsg {
    summary
        .statuses
        .iter()
        .rev()
        .find(|s| s.robot_count > 0)
        .copied()
        .expect("the executor published statuses")
}

/// Total holds over the run (from the last status that names the schedule).
fn holds(summary: &FleetRunSummary) -> u32 {
    summary
        .statuses
        .iter()
        .rev()
        .find(|s| s.robot_count > 0)
        .map_or(0, |s| s.holds[..s.robot_count as usize].iter().sum())
}

/// The fault: in cross12, r03 stops for 5 s mid-crossing (at 18 s of its plan). The
/// robots ordered after it wait at their stop lines; nobody touches, everybody arrives.
#[test]
fn cross12_with_r03_stalled_five_seconds_mid_crossing_stays_apart_and_arrives() {
    let mut c = FleetRunConfig::for_test("cross12", "closed-stall");
    c.sim_faults = vec!["--stall".into(), "r03:18:5".into()];
    let summary = run(&c);
    assert_valid_and_arrived("cross12 stall", &summary);
    let achieved = summary.check.makespan().unwrap_or(f64::INFINITY);
    eprintln!(
        "cross12, r03 stalled 5 s: planned {:.2} s, achieved {achieved:.2} s, {} holds",
        summary.planner.makespan,
        holds(&summary)
    );
    assert!(holds(&summary) > 0, "the stall held somebody");
    // The replay of the run tells the operator the same story: r03 stopped on its own, and
    // a gate held somebody for r03.
    let fleet = kinofleet_shared::Fleet::load(&c.scenario).expect("scenario");
    let config = ReplayConfig {
        tracking_margin: c.tracking_margin,
        ..ReplayConfig::default()
    };
    let replay = from_trace(&fleet, &summary.summary.trace, &config).expect("replay of the trace");
    let r03 = replay.robots.iter().find(|r| r.id == "r03").expect("r03");
    let stall = r03
        .waits
        .iter()
        // Stopped at 18 s, braking to rest by about 20 s, standing until 23 s.
        .find(|w| w.from <= 21.0 && w.to >= 22.5)
        .unwrap_or_else(|| panic!("the stall is a wait of r03: {:?}", r03.waits));
    assert_eq!(
        (stall.kind, &stall.by),
        (WaitKind::Stopped, &None),
        "a stall is nobody's hold: {stall:?}"
    );
    assert!(
        replay
            .robots
            .iter()
            .flat_map(|r| &r.waits)
            .any(|w| w.kind == WaitKind::Held && w.by.as_deref() == Some("r03")),
        "nobody is shown held for r03"
    );
}

/// radial12 with r00 no longer reporting from 10 s on: its command brakes and holds; the
/// planner replans with r00 standing until the others are through, so only the robots whose
/// way its footprint blocks wait for good; every other robot arrives, and nobody touches
/// (without the lost replan 4 of 12 arrived; with it, 6-7).
#[test]
fn radial12_with_a_robot_that_stops_reporting_holds_only_the_robots_ordered_after_it() {
    let mut c = FleetRunConfig::for_test("radial12", "closed-drop");
    c.sim_faults = vec!["--drop".into(), "r00:10".into()];
    c.stop_when_settled = Some(SETTLED_FOR);
    let summary = run(&c);
    let last = last_status(&summary);
    let bit = |id: &str, mask: u64| in_mask(&summary, mask, id);
    assert!(bit("r00", last.lost_mask), "r00 is lost");
    for v in &summary.check.violations {
        match v {
            TraceViolation::NotArrived { id, .. } => assert!(
                bit(id, last.held_mask) || bit(id, last.lost_mask),
                "{id} did not arrive though nothing holds it: {v}"
            ),
            other => panic!("radial12 drop: {other}"),
        }
    }
    let arrived = arrived(&summary);
    eprintln!("radial12, r00 dropped at 10 s: {arrived} of 12 arrived");
    assert!(arrived > 0);
}

#[test]
fn a_paused_fleet_brakes_holds_and_resumes_without_a_jump() {
    let mut c = FleetRunConfig::for_test("cross12", "closed-pause");
    c.pause = Some((10.0, 4.0));
    let summary = run(&c);
    assert_valid_and_arrived("cross12 pause", &summary);
    assert_eq!(
        summary.operator_answers.len(),
        2,
        "{:?}",
        summary.operator_answers
    );
    assert!(
        summary.operator_answers[0].contains("paused"),
        "{:?}",
        summary.operator_answers
    );
    assert!(
        summary.operator_answers[1].contains("running"),
        "{:?}",
        summary.operator_answers
    );
    assert!(
        summary
            .statuses
            .iter()
            .any(|s| s.flags & EXECUTOR_PAUSED != 0)
    );
    let achieved = summary.check.makespan().unwrap_or(0.0);
    eprintln!(
        "cross12 paused 4 s at 10 s: planned {:.2} s, achieved {achieved:.2} s",
        summary.planner.makespan
    );
    assert!(
        achieved >= summary.planner.makespan + 3.0,
        "the pause held the fleet"
    );
}

/// An executor SIGKILLed at 12.5 s and started again at once resumes from the motion the
/// robots report they follow: no setpoint jumps (check_trace judges continuity), everybody
/// arrives. The endpoints extrapolate for 400 ms meanwhile (a debug build's executor takes
/// 100-150 ms to start); a restart slower than the horizon leaves them braking blind, as the
/// endpoint contract says, and the new executor continues from where they then are.
#[test]
fn a_restarted_executor_resumes_from_the_robots_states_without_a_jump() {
    let mut c = FleetRunConfig::for_test("cross12", "closed-restart");
    c.restart_executor_at = Some(12.5);
    c.setpoint_horizon_ms = Some(400.0);
    let summary = run(&c);
    assert!(summary.executor_restarted_at.is_some());
    assert_valid_and_arrived("cross12 executor restart", &summary);
}

/// The robots' bits of a status mask by id.
fn in_mask(summary: &FleetRunSummary, mask: u64, id: &str) -> bool {
    summary
        .robot_ids
        .iter()
        .position(|r| r == id)
        .is_some_and(|i| mask >> i & 1 == 1)
}

/// Issue 11's fault: r05's endpoint SIGKILLed mid-run (nobody noticed on main). The executor
/// sees its state go stale: r05 is lost, its command brakes and holds; the planner replans
/// with r05 standing until the others are through (when that schedule takes over), so the
/// robots ordered after it wait at their stop lines only where its footprint blocks them;
/// all others arrive, nobody touches. What check_trace
/// must report is exactly the dead recorder: r05's recording ends early and the trace has a
/// recorder that did not end it.
#[test]
fn an_endpoint_killed_mid_run_is_lost_and_only_the_robots_ordered_after_it_wait() {
    let mut c = FleetRunConfig::for_test("cross12", "closed-endpoint-kill");
    c.kill_endpoint = Some(EndpointKill {
        robot: "r05".into(),
        at: 12.0,
        restart_after: None,
    });
    c.stop_when_settled = Some(SETTLED_FOR);
    let summary = run(&c);
    assert!(summary.endpoint_killed_at.is_some());
    let last = last_status(&summary);
    assert!(in_mask(&summary, last.lost_mask, "r05"), "r05 is lost");
    for v in &summary.check.violations {
        match v {
            TraceViolation::Incomplete { .. } => {}
            TraceViolation::Uncovered { id, .. } | TraceViolation::NotArrived { id, .. }
                if id == "r05" => {}
            TraceViolation::NotArrived { id, .. } => assert!(
                in_mask(&summary, last.held_mask, id),
                "{id} did not arrive though nothing holds it: {v}"
            ),
            other => panic!("endpoint killed: {other}"),
        }
    }
    let arrived = arrived(&summary);
    eprintln!("cross12, r05's endpoint killed at 12 s: {arrived} of 12 arrived");
}

/// The same endpoint started again 2 s later continues from where its robot stopped (not
/// from the path's start, nor from the current setpoint): the robot drives on and everybody
/// arrives. check_trace reports only the recording gap of the dead endpoint.
#[test]
fn a_restarted_endpoint_continues_from_where_its_robot_stopped() {
    assert_restart_arrives(None);
}

/// With delay replans off, the running schedule, gated on the robots' real progress, and the
/// lost robot's replans bring the fleet home after an endpoint restart. (A restart run that
/// hung with 7 robots held was not a deadlock of the schedule: a take-over refused just
/// before the restart left the refused schedule as the service's history, so the new
/// endpoint rejected every setpoint; `replan_e2e.rs` pins the republished history.)
#[test]
fn a_restarted_endpoint_needs_no_delay_replan_to_bring_the_fleet_home() {
    assert_restart_arrives(Some(0.0));
}

/// cross12 with r05's endpoint killed at 12 s and started 2 s later (planner
/// `--replan-delay` as given): only the dead endpoint's recording gap is reported, and
/// everybody arrives.
fn assert_restart_arrives(replan_delay: Option<f64>) {
    let tag = if replan_delay.is_some() {
        "closed-endpoint-restart-alone"
    } else {
        "closed-endpoint-restart"
    };
    let mut c = FleetRunConfig::for_test("cross12", tag);
    c.kill_endpoint = Some(EndpointKill {
        robot: "r05".into(),
        at: 12.0,
        restart_after: Some(2.0),
    });
    c.replan_delay = replan_delay;
    let summary = run(&c);
    assert!(summary.endpoint_restarted_at.is_some());
    for v in &summary.check.violations {
        match v {
            // The dead endpoint neither ended its recording nor recorded while dead.
            TraceViolation::Incomplete { .. } => {}
            TraceViolation::Gap { id, .. } if id == "r05" => {}
            other => panic!("endpoint restarted: {other}"),
        }
    }
    assert!(
        summary.check.arrivals.iter().all(|(_, a)| a.is_some()),
        "{:?}",
        summary.check.arrivals
    );
}
