//! Faults injected into the live fleet, through the real processes, each judged by
//! `check_trace` (whose every rule is listed in its module docs).
//!
//! Executor killed mid-run: the endpoints lose their setpoints. Each must extrapolate its last
//! setpoint at most to its validity horizon, never above `v_max`, then brake to a stop with its
//! own braking limit and hold (the endpoint contract). The trace shows no jump and no limit
//! broken, and every robot stops within the distance that contract allows.

use kinofleet_planner::check::Violation;
use kinofleet_planner::check::trace::TraceViolation;
use kinofleet_shared::Fleet;
use kinofleet_shared::ipc::iceoryx_resources;
use kinofleet_tests::fleet_run::{FleetRunConfig, run_fleet};
use std::time::Duration;

/// Real time an endpoint may extrapolate a setpoint (the executor's default horizon).
const HORIZON_S: f64 = kinofleet_executor::executor::DEFAULT_SETPOINT_HORIZON_NS as f64 * 1e-9;

/// The processes of one test share two cores; runs must not overlap.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn endpoints_brake_to_a_stop_within_their_braking_distance_when_the_executor_is_killed() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let before = iceoryx_resources();
    let mut c = FleetRunConfig::for_test("cross12", "faults-kill-executor");
    // Mid-crossing, while robots accelerate and cruise (the t = 12.5 s).
    c.kill_executor_at = Some(12.5);
    let fleet = Fleet::load(&c.scenario).expect("scenario");
    let summary = run_fleet(&c).unwrap_or_else(|e| panic!("fleet run failed: {e}"));
    let killed_at = summary.executor_killed_at.expect("the executor was killed");
    // Nothing but the consequences of stopping early, after the kill: robots short of their
    // goals, perhaps touching. No jump, no limit broken, no gap, and no robot ahead of the
    // braking its contract demands once its last setpoint expired.
    let unexpected: Vec<&TraceViolation> = summary
        .check
        .violations
        .iter()
        .filter(|v| match v {
            TraceViolation::NotArrived { .. } => false,
            TraceViolation::Overlap(Violation::Overlap { from, .. }) => *from < killed_at,
            _ => true,
        })
        .collect();
    assert!(unexpected.is_empty(), "{unexpected:#?}");
    let overlaps: Vec<String> = summary
        .check
        .violations
        .iter()
        .filter(|v| matches!(v, TraceViolation::Overlap(_)))
        .map(ToString::to_string)
        .collect();
    eprintln!("overlaps while blind (closing them is progress gating): {overlaps:#?}");
    assert!(summary.trace.watchdog_stops > 0, "the watchdogs fired");
    let horizon = HORIZON_S * c.time_scale;
    for robot in &fleet.robots {
        let recording = summary
            .trace
            .robots
            .iter()
            .find(|r| r.id == robot.body.id)
            .expect("every robot recorded");
        let l = robot.dynamics.limits;
        let at_kill = recording
            .samples
            .iter()
            .rev()
            .find(|s| s.t <= killed_at)
            .expect("recorded before the kill");
        let last = recording.samples.last().expect("samples");
        assert!(
            last.v < 1e-3,
            "{}: still moving at {} m/s",
            recording.id,
            last.v
        );
        // Extrapolation up to the horizon (at most accelerating to v_max), then braking.
        let v_top = (at_kill.v + l.a_max * horizon).min(l.v_max);
        let allowed = v_top * horizon + v_top * v_top / (2.0 * l.d_max) + c.tracking_margin;
        let travelled = last.s - at_kill.s;
        eprintln!(
            "{}: {:.3} m/s at the kill, stopped after {travelled:.3} m (envelope {allowed:.3} m)",
            recording.id, at_kill.v
        );
        assert!(
            travelled <= allowed,
            "{}: travelled {travelled:.3} m after the kill at {:.3} m/s; its braking envelope allows {allowed:.3} m",
            recording.id,
            at_kill.v
        );
    }
    let _ = std::fs::remove_file(&c.trace);
    let leftovers: Vec<_> = iceoryx_resources().difference(&before).cloned().collect();
    // The killed executor's files are reclaimed when the next process opens its node; what a
    // SIGKILLed process leaves is iceoryx2's dead-node state until then.
    eprintln!(
        "left behind by the killed executor: {} files",
        leftovers.len()
    );
}

/// Regression (fault injection on main): a planner SIGKILLed and restarted with the same
/// prefix published a fresh plan from the start poses, with schedule id 1 again; every robot's
/// setpoint jumped back. Now the new planner sees the running executor and refuses, saying
/// why; the fleet drives on to its goals untouched.
#[test]
fn a_planner_restarted_while_the_fleet_moves_refuses_to_publish_from_the_start_poses() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut c = FleetRunConfig::for_test("cross5", "faults-restart-planner");
    c.restart_planner_at = Some(6.0);
    let summary = run_fleet(&c).unwrap_or_else(|e| panic!("fleet run failed: {e}"));
    let (status, stderr) = summary
        .planner_restart
        .as_ref()
        .expect("the restarted planner ended by itself");
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("refusing to publish a plan from the start poses"),
        "{stderr}"
    );
    assert!(summary.check.is_valid(), "{:#?}", summary.check.violations);
    assert_eq!(
        summary.executed_schedules.len(),
        1,
        "only the first planner's schedule ran: {:?}",
        summary.executed_schedules
    );
    let _ = std::fs::remove_file(&c.trace);
}

/// Regression (fault injection on main): any process of the same user could open a second
/// publisher on a robot's setpoint service and move that robot (the endpoint accepted 4454
/// foreign setpoints). While the fleet runs, a foreign process is refused on every service
/// the fleet's processes own, and the run stays valid.
#[test]
fn a_foreign_publisher_is_refused_on_every_owned_service_of_a_running_fleet() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    use kinofleet_shared::ipc::ServiceNames;
    use kinofleet_shared::ipc::services::{
        executor_status_service, schedule_service, setpoint_service, state_service,
    };
    let c = FleetRunConfig::for_test("cross5", "faults-foreign");
    let names = ServiceNames::new(&c.prefix).expect("prefix");
    let fleet = Fleet::load(&c.scenario).expect("scenario");
    let run = std::thread::spawn({
        let c = c.clone();
        move || run_fleet(&c)
    });
    let node = kinofleet_shared::ipc::open_node().expect("node");
    let status = executor_status_service(&node, &names)
        .expect("service")
        .subscriber_builder()
        .create()
        .expect("subscriber");
    // Wait until the executor drives a schedule (a watchdog bounds the wait).
    let began = std::time::Instant::now();
    while status
        .receive()
        .expect("receive")
        .is_none_or(|s| s.schedule_id == 0)
    {
        assert!(began.elapsed() < c.timeout, "watchdog: no schedule ran");
        std::thread::sleep(Duration::from_millis(10));
    }
    let robot = &fleet.robots[0].body.id;
    let refused = [
        setpoint_service(&node, &names, robot)
            .expect("service")
            .publisher_builder()
            .create()
            .is_err(),
        state_service(&node, &names, robot)
            .expect("service")
            .publisher_builder()
            .create()
            .is_err(),
        schedule_service(&node, &names)
            .expect("service")
            .publisher_builder()
            .create()
            .is_err(),
        executor_status_service(&node, &names)
            .expect("service")
            .publisher_builder()
            .create()
            .is_err(),
    ];
    assert_eq!(refused, [true; 4], "setpoint, state, schedule, status");
    drop((status, node));
    let summary = run
        .join()
        .expect("the run thread")
        .unwrap_or_else(|e| panic!("fleet run failed: {e}"));
    assert!(summary.check.is_valid(), "{:#?}", summary.check.violations);
    let _ = std::fs::remove_file(&c.trace);
}
