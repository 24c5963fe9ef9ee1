//! Closed-loop execution in simulated time: gating on the robots' real progress keeps the
//! fleet apart whatever the robots do, and it cannot deadlock. Every run is judged by the
//! independent checks of `kinofleet_tests::closed_loop` (overlap sweep of the real
//! footprints, setpoint limits and stop lines, arrival).
//!
//! `KINOFLEET_FAULT_RUNS` sets the number of randomized fault runs (default 1000).

use kinofleet_tests::closed_loop::{
    FAULT_SCENARIOS, FIRST_SERIES_SCENARIOS, Fault, Outcome, Prepared, RunConfig, prepare_bundled,
    randomized_run, run,
};
use std::sync::OnceLock;

fn prepared() -> &'static [Prepared] {
    static PLANS: OnceLock<Vec<Prepared>> = OnceLock::new();
    PLANS.get_or_init(|| {
        FAULT_SCENARIOS
            .iter()
            .map(|name| prepare_bundled(name).unwrap_or_else(|e| panic!("{e}")))
            .collect()
    })
}

/// The plans of [`FIRST_SERIES_SCENARIOS`], in their order (the regression runs' series).
fn first_series() -> Vec<Prepared> {
    FIRST_SERIES_SCENARIOS
        .iter()
        .map(|name| scenario(name).clone())
        .collect()
}

fn scenario(name: &str) -> &'static Prepared {
    let i = FAULT_SCENARIOS
        .iter()
        .position(|s| *s == name)
        .expect("listed");
    &prepared()[i]
}

fn robot(p: &Prepared, id: &str) -> usize {
    p.plan
        .robots
        .iter()
        .position(|r| r.id == id)
        .expect("robot")
}

fn assert_clean(what: &str, outcome: &Outcome) {
    assert!(
        outcome.clean(),
        "{what}: contacts {:?}, breaches {:?}, stranded {:?}",
        outcome.contacts,
        &outcome.breaches[..outcome.breaches.len().min(5)],
        outcome.stranded
    );
}

#[test]
fn an_undisturbed_run_arrives_clean_and_close_to_the_plan() {
    for name in ["cross12", "radial12", "scc12", "obstacles4"] {
        let p = scenario(name);
        let outcome = run(p, &RunConfig::default());
        assert_clean(name, &outcome);
        let makespan = outcome.makespan().expect("all arrive");
        println!(
            "{name}: planned {:.3} s, achieved {makespan:.3} s, worst overshoot {:.4} m",
            p.makespan, outcome.worst_overshoot
        );
        // Gating costs a little even on time: a robot ordered after another brakes for its
        // stop line until the other is *measured* out of the zone.
        assert!(
            makespan <= p.makespan * 1.08,
            "{name}: {makespan} vs {}",
            p.makespan
        );
    }
}

/// r03 stopped for 5 s halfway along its path; returns the run and when the stall starts.
fn r03_stalled_mid_path(p: &Prepared) -> (RunConfig, f64) {
    let r03 = robot(p, "r03");
    let track = &p.plan.robots[r03];
    let mid = track.profile.time_reaching(track.path.length() / 2.0);
    let config = RunConfig {
        faults: vec![Fault::Stall {
            robot: r03,
            at: mid,
            seconds: 5.0,
        }],
        ..RunConfig::default()
    };
    (config, mid)
}

/// The fault of the issue: cross12 with r03 stopped for 5 s mid-crossing. Gated, the others
/// wait for it where the order says so, and everybody arrives.
#[test]
fn a_robot_stalled_mid_crossing_holds_the_others_and_nobody_touches() {
    let p = scenario("cross12");
    let (config, mid) = r03_stalled_mid_path(p);
    let outcome = run(p, &config);
    assert_clean("cross12 stall", &outcome);
    let makespan = outcome.makespan().expect("all arrive");
    println!(
        "cross12, r03 stalled 5 s at {mid:.2} s: makespan {makespan:.3} s (planned {:.3})",
        p.makespan
    );
    assert!(outcome.holds.iter().sum::<u32>() > 0, "somebody was held");
}

/// Regression of the open-loop executor: without gates the same stall ends in a collision,
/// and the judge sees it.
#[test]
fn without_gates_the_same_stall_collides_and_the_judge_reports_it() {
    let p = scenario("cross12");
    let mut plan = (*p.plan).clone();
    plan.gates.clear();
    plan.gate_slack.clear();
    plan.index_gates();
    let ungated = Prepared {
        plan: std::sync::Arc::new(plan),
        ..p.clone()
    };
    let (config, _) = r03_stalled_mid_path(p);
    let outcome = run(&ungated, &config);
    assert!(
        !outcome.contacts.is_empty(),
        "the stall must cause a contact without gates"
    );
}

#[test]
fn a_robot_that_stops_reporting_holds_only_the_robots_ordered_after_it() {
    let p = scenario("radial12");
    let config = RunConfig {
        faults: vec![Fault::Drop {
            robot: 0,
            at: p.makespan / 3.0,
        }],
        ..RunConfig::default()
    };
    let outcome = run(p, &config);
    assert_clean("radial12 drop", &outcome);
    let arrived = outcome.arrivals.iter().filter(|a| a.is_some()).count();
    println!(
        "radial12, robot 0 dropped at {:.2} s: {arrived} of 12 arrived",
        p.makespan / 3.0
    );
    assert!(outcome.arrivals[0].is_none());
}

#[test]
fn a_paused_fleet_brakes_holds_and_resumes_on_the_same_schedule() {
    let p = scenario("cross12");
    let config = RunConfig {
        faults: vec![Fault::Pause {
            at: p.makespan / 2.0,
            seconds: 5.0,
        }],
        ..RunConfig::default()
    };
    let outcome = run(p, &config);
    assert_clean("cross12 pause", &outcome);
    let makespan = outcome.makespan().expect("all arrive");
    println!(
        "cross12 paused 5 s: makespan {makespan:.3} s (planned {:.3})",
        p.makespan
    );
    assert!(
        makespan >= p.makespan + 4.0,
        "the pause held the fleet: {makespan}"
    );
}

#[test]
fn randomized_faults_never_collide_nor_deadlock() {
    let runs: u64 = std::env::var("KINOFLEET_FAULT_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1000);
    let seed0: u64 = std::env::var("KINOFLEET_FAULT_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0x9E37_79B9);
    let plans = prepared();
    let mut unavoidable = 0;
    for k in 0..runs {
        let (p, faults, outcome) = randomized_run(plans, seed0, k);
        assert!(
            outcome.clean(),
            "run {k} (KINOFLEET_FAULT_SEED={seed0}, {}) with {faults:?}: {}",
            p.fleet.name,
            outcome.findings()
        );
        unavoidable += outcome.unavoidable.len();
    }
    println!(
        "{runs} randomized fault runs clean; {unavoidable} contacts with moving obstacles after a fault hit a robot inside the obstacle's zone (unavoidable: obstacles do not wait)"
    );
}

/// Replays randomized run `run` of `seed` on the first series, checks it is the run on
/// `scenario` the regression pins and that it ends clean; returns its outcome.
fn replay_clean(seed: u64, run: u64, scenario: &str) -> Outcome {
    let series = first_series();
    let (p, faults, outcome) = randomized_run(&series, seed, run);
    assert_eq!(p.fleet.name, scenario, "the run the regression pins");
    assert!(
        outcome.clean(),
        "{} {faults:?}: {}",
        p.fleet.name,
        outcome.findings()
    );
    outcome
}

/// Regression (randomized run 103 of seed 2000000): after a stall, a simulated vehicle
/// catching up with its command while the command braked for a stop line overshot it by
/// 8 cm and touched a moving obstacle the gate had let pass. The vehicle now merges into a
/// slower reference instead of overshooting it.
#[test]
fn a_vehicle_catching_up_after_a_stall_stays_behind_its_stop_line() {
    replay_clean(2_000_000, 103, "obstacles4");
}

/// Regression (randomized run 17656 of seed 1000000): r01 had decided to cross a moving
/// obstacle's zone first, then stalled 6.6 s just before the zone; the decision stayed, and
/// after the stall it drove into the zone while the obstacle was in it. A decision to cross
/// first is now taken back while the command can still stop before the line.
#[test]
fn a_robot_stalled_before_an_obstacle_zone_yields_after_the_stall() {
    replay_clean(1_000_000, 17_656, "obstacles4");
}

/// Regression of the judge (randomized run 75569 of seed 5000000, obstacles4): r01 had
/// committed to cross a moving obstacle's zone first (its command could no longer stop
/// before the line) when it stalled 4.6 s; braking at its limit it stopped 4.5 cm inside the
/// zone, and the obstacle, which does not wait, touched it. The judge excused such contacts
/// only once the command had passed the line, and reported this unavoidable one as a
/// collision; it now excuses them from the commitment on. The contact itself must still be
/// found (it is real), and excused.
#[test]
fn a_robot_committed_to_an_obstacle_zone_that_stalls_short_of_it_is_excused_not_missed() {
    let outcome = replay_clean(5_000_000, 75_569, "obstacles4");
    assert!(
        outcome
            .unavoidable
            .iter()
            .any(|c| c.a == "r01" && c.b == "obstacle0"),
        "the contact is real and must be seen: {:?}",
        outcome.unavoidable
    );
}
