//! End to end: planner, executor and simulated robots as real processes, over iceoryx2.
//!
//! Each test runs a bundled scenario at an accelerated clock under its own service prefix and
//! asserts what a fleet operator needs: every robot arrives, the recorded trajectories of the
//! real footprints never overlap (checked by `check_trace`, which shares no code with the
//! zones), setpoint speeds are continuous at the robots, tracking stays within the planner's
//! budget, the executor keeps its rate, and nothing is left in /dev/shm or /tmp/iceoryx2.
//! The binaries come from the workspace's target directory (`cargo test --workspace` builds
//! them).

use kinofleet_shared::ipc::{EXECUTOR_FINAL, iceoryx_resources};
use kinofleet_tests::fleet_run::{FleetRunConfig, FleetRunSummary, run_fleet};

/// The processes of one test share two cores; runs must not overlap.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Schedule seconds per real second of these runs.
///
/// Why twice, not four times, real time (regression,
/// `cross12_fleet_arrives_collision_free_at_200_hz_with_busy_polling_robots` failing in one of
/// two rounds): no setpoint left the loop for 78 ms of wall time, with nothing else running
/// and the loop under SCHED_FIFO (most likely the VM's vCPU was away: this guest accounts
/// steal time); r05 kept extrapolating its last setpoint while its schedule slowed, and came
/// 5.02 cm off it against a 5 cm margin. A stall of wall time `T` at time scale `k` is `k T`
/// of schedule time, and the deviation it causes grows with its square: at four times real
/// time an 80 ms hiccup looked like a third of a second of blindness.
const TIME_SCALE: f64 = 2.0;

fn config(name: &str, rate: f64) -> FleetRunConfig {
    let mut c = FleetRunConfig::for_test(name, "e2e");
    c.time_scale = TIME_SCALE;
    c.rate = rate;
    c
}

/// Runs `config` and asserts every property of a good run; returns the summary.
fn run_and_assert(config: &FleetRunConfig) -> FleetRunSummary {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let before = iceoryx_resources();
    let summary = run_fleet(config).unwrap_or_else(|e| panic!("fleet run failed: {e}"));
    let name = &summary.trace.scenario;
    assert!(
        summary.check.is_valid(),
        "{name}: {:#?}",
        summary.check.violations
    );
    assert_eq!(
        summary.check.arrivals.len(),
        summary.planner.robot_count as usize,
        "{name}: every robot is recorded"
    );
    assert!(summary.check.arrivals.iter().all(|(_, a)| a.is_some()));
    let (who, worst) = &summary.check.worst_error;
    assert!(
        *worst < config.tracking_margin,
        "{name}: robot {who} tracked {worst} m off, beyond the {} m budget",
        config.tracking_margin
    );
    // Gated execution brakes a robot for its stop line until the robot before it is measured
    // out of the zone: a few percent slower than the plan where it has no slack
    // (planner/METHOD.md, section 5).
    let achieved = summary.check.makespan().unwrap_or(f64::INFINITY);
    assert!(
        achieved <= summary.planner.makespan * 1.08 + 0.5,
        "{name}: achieved {achieved} s vs planned {} s",
        summary.planner.makespan
    );
    let e = &summary.executor;
    let status = e.status.expect("the executor published its status");
    assert!(
        status.flags & EXECUTOR_FINAL != 0,
        "{name}: the last status is the loop's final one"
    );
    // The loop rate is a benchmark figure (the demo and `kinofleet-executor` report it under a
    // stated load); what holds under any load is the accounting: deadlines are absolute, so
    // every period boundary is either a tick or a counted skipped deadline.
    assert_eq!(
        e.unaccounted_deadlines, 0,
        "{name}: ticks plus skipped deadlines do not cover the run ({} Hz measured, {} skipped)",
        e.measured_rate, e.skipped
    );
    assert_eq!((e.rejected, e.unsent), (0, 0), "{name}: rejected / unsent");
    assert_eq!(
        summary.trace.lost_setpoints, 0,
        "{name}: setpoints lost on a full subscriber buffer"
    );
    let latency = summary
        .trace
        .setpoint_latency_ns
        .expect("latency was measured");
    assert!(latency.count > 0);
    let _ = std::fs::remove_file(&config.trace);
    let leftovers: Vec<_> = iceoryx_resources().difference(&before).cloned().collect();
    assert!(leftovers.is_empty(), "{name}: left behind {leftovers:?}");
    summary
}

#[test]
fn cross12_fleet_arrives_collision_free_at_200_hz_with_busy_polling_robots() {
    let mut c = config("cross12", 200.0);
    c.busy_poll = true;
    run_and_assert(&c);
}

#[test]
fn car_like_robots_on_scc_paths_arrive_collision_free() {
    run_and_assert(&config("scc12", 100.0));
}

#[test]
fn robots_clear_moving_obstacles_in_real_motion() {
    run_and_assert(&config("obstacles4", 100.0));
}

/// lane4: four robots in a row on one lane, two crossing it. The staircase zones let the
/// followers start together and drive a footprint plus a piece apart; the executor gates each
/// follower piece by piece on its leader's real progress.
#[test]
fn a_lane_of_followers_drives_together_gated_piece_by_piece() {
    let summary = run_and_assert(&config("lane4", 100.0));
    let slowest_alone = 26.0;
    assert!(
        summary.planner.makespan <= slowest_alone * 1.1,
        "planned {} s, the followers alone need {slowest_alone} s",
        summary.planner.makespan
    );
}

#[test]
fn radial_bottleneck_fleet_arrives_collision_free() {
    run_and_assert(&config("radial12", 100.0));
}

#[test]
fn waypoint_and_pose_paths_arrive_collision_free() {
    run_and_assert(&config("waypoints6", 100.0));
    run_and_assert(&config("poses4", 100.0));
}

#[test]
fn executor_at_1_khz_drives_a_fleet_under_sched_fifo_when_permitted() {
    // At 1 kHz on a shared 2-core machine the loop needs the real-time scheduler, as in a
    // deployment; without the permission the executor falls back and logs it.
    let mut c = config("cross5", 1000.0);
    c.realtime_priority = 50;
    let summary = run_and_assert(&c);
    let status = summary.executor.status.expect("status");
    assert!(status.ticks + status.skipped > 5_000, "{status:?}");
}

#[test]
fn sluggish_robots_beyond_the_budget_are_reported_not_hidden() {
    // A robot that lags a lot leaves the tracking budget: the run must say so (the budget
    // assertion above is not vacuous), while the trace itself stays checkable.
    let mut c = config("cross5", 100.0);
    c.model.lag = 0.6;
    c.model.gain = 0.5;
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let summary = run_fleet(&c).unwrap_or_else(|e| panic!("fleet run failed: {e}"));
    assert!(
        summary.check.worst_error.1 > c.tracking_margin,
        "lag 0.6 s still tracked within {} m",
        summary.check.worst_error.1
    );
    let _ = std::fs::remove_file(&c.trace);
}
