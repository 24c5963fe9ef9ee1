//! Planning end to end: every bundled scenario plans and passes the independent check, hand-made
//! cases reach their known optima, corrupted or shifted schedules are caught, and infeasible
//! scenarios are reported naming the robots.

mod common;

use common::{all_scenarios, scenario};
use kinofleet_planner::check::{DEFAULT_TIME_STEP, Violation, check};
use kinofleet_planner::coordination::lp::SolveStatus;
use kinofleet_planner::coordination::{CoordinationProblem, ProblemError, TimingModel};
use kinofleet_planner::schedule::{
    BoundModel, OrderModel, Plan, PlanConfig, PlanError, Progress, REFINED_SPLIT_FILL, Refine,
    Stage, needs_refinement, plan, plan_anytime, refine_zones, split_fill_in,
};
use kinofleet_planner::segments::Segmentation;
use kinofleet_planner::zones::Other;
use kinofleet_planner::zones::{ZoneConfig, compute_zones};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{Phase, ScheduleDoc};
use kinofleet_shared::profile::Profile;
use serde_json::json;
use std::time::Duration;

fn config() -> PlanConfig {
    let mut c = PlanConfig::default();
    // A bound on every MILP, should a change make a scenario slow to prove.
    c.solver.time_limit = Duration::from_secs(5);
    c
}

fn plan_ok(fleet: &Fleet, config: &PlanConfig) -> Plan {
    plan(fleet, config, &|_| {}).unwrap_or_else(|e| panic!("{}: {e}", fleet.name))
}

#[test]
fn every_bundled_scenario_plans_and_passes_check() {
    for (name, fleet) in all_scenarios() {
        let p = plan_ok(&fleet, &config());
        let doc = &p.schedule;
        // round trip through JSON, as another program would read it
        let text = serde_json::to_string(doc).expect("serialises");
        let back: ScheduleDoc = serde_json::from_str(&text).expect("parses");
        let report = check(&fleet, &back, DEFAULT_TIME_STEP);
        assert!(report.is_valid(), "{name}: {:?}", report.violations);
        let lb = back.lower_bound.expect("lower bound present");
        assert!(
            lb <= back.makespan + 1e-9,
            "{name}: lower bound {lb} above makespan {}",
            back.makespan
        );
        assert!(lb > 0.0, "{name}");
        assert_eq!(back.robots.len(), fleet.robots.len());
        assert_eq!(back.model, "setpoint");
        let stats = back.stats.as_ref().expect("stats");
        assert_eq!(stats["zones"], json!(p.zones.zones.len()), "{name}");
        // makespan is at least every robot's own fastest time along its path
        for (r, entry) in fleet.robots.iter().zip(&back.robots) {
            let l = r.dynamics.limits;
            let solo = kinofleet_planner::timing::min_time(r.body.path.length(), 0.0, 0.0, &l)
                .expect("feasible");
            let arrival = entry.phases.last().expect("phases").t;
            assert!(
                arrival >= solo - 1e-6,
                "{name}: {} arrives before its solo optimum",
                r.body.id
            );
        }
    }
}

/// A copy of `doc` with robot `id` held at its start for `delay` seconds.
fn delayed(doc: &ScheduleDoc, id: &str, delay: f64) -> ScheduleDoc {
    let mut out = doc.clone();
    let entry = out.robots.iter_mut().find(|r| r.id == id).expect("robot");
    let mut phases = vec![Phase {
        t: 0.0,
        s: 0.0,
        v: 0.0,
        a: 0.0,
    }];
    phases.extend(entry.phases.iter().map(|p| Phase {
        t: p.t + delay,
        ..*p
    }));
    entry.phases = phases;
    out.makespan = out
        .robots
        .iter()
        .map(|r| r.phases.last().map_or(0.0, |p| p.t))
        .fold(0.0, f64::max);
    out
}

#[test]
fn delayed_robot_is_caught_colliding_in_radial_scenarios() {
    for name in ["radial8", "radial12"] {
        let fleet = scenario(name);
        let p = plan_ok(&fleet, &config());
        let mut caught = 0;
        for robot in &fleet.robots {
            let id = &robot.body.id;
            let mut any = false;
            for delay in [0.5, 1.0, 2.0, 3.0, 4.0, 6.0] {
                let report = check(&fleet, &delayed(&p.schedule, id, delay), DEFAULT_TIME_STEP);
                for v in &report.violations {
                    match v {
                        Violation::Overlap { a, b, .. } => {
                            let me = format!("robot {id:?}");
                            assert!(a == &me || b == &me, "{name}: untouched robots blamed: {v}");
                            any = true;
                        }
                        other => panic!("{name}: a pure delay only breaks collisions, got {other}"),
                    }
                }
            }
            caught += usize::from(any);
        }
        // In a bottleneck every robot crosses others' paths closely; holding any of them back
        // by a few seconds must put it into someone's way.
        assert_eq!(
            caught,
            fleet.robots.len(),
            "{name}: only {caught} delayed robots were caught"
        );
    }
}

#[test]
fn corrupted_schedules_are_rejected_naming_the_fault() {
    let fleet = scenario("cross5");
    let p = plan_ok(&fleet, &config());
    let good = p.schedule.clone();
    assert!(check(&fleet, &good, DEFAULT_TIME_STEP).is_valid());
    type Edit = fn(&mut ScheduleDoc);
    let cases: Vec<(&str, Edit)> = vec![
        ("format", |d| d.format = "kinofleet-schedule/9".into()),
        ("scenario name", |d| d.scenario = "other".into()),
        ("missing robot", |d| {
            d.robots.pop();
        }),
        ("duplicate robot", |d| {
            let copy = d.robots[0].clone();
            d.robots.push(copy);
        }),
        ("length", |d| d.robots[1].length += 0.5),
        ("velocity jump", |d| d.robots[0].phases[1].v += 0.1),
        ("position jump", |d| d.robots[0].phases[1].s += 0.1),
        ("acceleration limit", |d| {
            d.robots[2].phases[0].a *= 1.5;
        }),
        ("no arrival", |d| {
            d.robots[3].phases.pop();
        }),
        ("makespan", |d| d.makespan += 1.0),
        ("lower bound", |d| d.lower_bound = Some(d.makespan + 1.0)),
    ];
    for (what, edit) in cases {
        let mut bad = good.clone();
        edit(&mut bad);
        let report = check(&fleet, &bad, DEFAULT_TIME_STEP);
        assert!(!report.is_valid(), "{what}: corrupted schedule accepted");
    }
    // All robots released at once at full speed: they must collide somewhere in cross5.
    let mut rushed = good.clone();
    for (entry, robot) in rushed.robots.iter_mut().zip(&fleet.robots) {
        entry.phases = Profile::fastest_alone(entry.length, &robot.dynamics.limits)
            .phases()
            .to_vec();
    }
    rushed.makespan = rushed
        .robots
        .iter()
        .map(|r| r.phases[r.phases.len() - 1].t)
        .fold(0.0, f64::max);
    let report = check(&fleet, &rushed, DEFAULT_TIME_STEP);
    assert!(
        report
            .violations
            .iter()
            .any(|v| matches!(v, Violation::Overlap { .. })),
        "{:?}",
        report.violations
    );
}

// ---- hand-made cases with known optima -------------------------------------------------

fn robot(id: &str, start: [f64; 3], length: f64) -> serde_json::Value {
    json!({
        "id": id,
        "footprint": [[-0.2, -0.3], [0.8, -0.3], [0.8, 0.3], [-0.2, 0.3]],
        "limits": {"v_max": 1.0, "a_max": 0.5},
        "path": {"start": start, "segments": [{"line": length}]}
    })
}

fn fleet_of(robots: Vec<serde_json::Value>, obstacles: Vec<serde_json::Value>) -> Fleet {
    let doc = json!({"format": "kinofleet-scenario/1", "name": "handmade", "robots": robots, "moving_obstacles": obstacles});
    Fleet::from_json(&doc.to_string()).unwrap_or_else(|e| panic!("{e}"))
}

/// With v_max = 1, a = d = 0.5 on a path of `length >= 2`: when a robot driving flat out
/// from rest to rest reaches arc length `s`.
fn reach_time(s: f64, length: f64) -> f64 {
    if s <= 1.0 {
        (4.0 * s).sqrt()
    } else if s <= length - 1.0 {
        s + 1.0
    } else {
        // braking over the last metre: s = (L - 1) + tau - tau^2 / 4
        length + 2.0 - 2.0 * (1.0 - (s - (length - 1.0))).sqrt()
    }
}

/// Time from arc length `s` at speed `u` (accelerating to 1 if below) to rest at `length`.
fn rest_time(s: f64, u: f64, length: f64) -> f64 {
    let ramp_up = (1.0 - u) / 0.5;
    let ramp_dist = (1.0 - u * u) / (2.0 * 0.5);
    ramp_up + (length - s - ramp_dist - 1.0) + 2.0
}

fn only_zone(p: &Plan) -> kinofleet_planner::zones::Zone {
    assert_eq!(p.zones.zones.len(), 1, "{:?}", p.zones.zones);
    p.zones.zones[0]
}

#[test]
fn right_angle_crossing_reaches_its_known_optimum() {
    let fleet = fleet_of(
        vec![
            robot("east", [-10.0, 0.0, 0.0], 20.0),
            robot("north", [0.0, -10.0, std::f64::consts::FRAC_PI_2], 20.0),
        ],
        vec![],
    );
    let p = plan_ok(&fleet, &config());
    let z = only_zone(&p);
    // One robot drives flat out; the other waits at its start just long enough to reach the
    // zone as the first leaves it, still at full speed.
    let first_east = reach_time(z.on_robot.end, 20.0) + rest_time(z.on_other.start, 1.0, 20.0);
    let first_north = reach_time(z.on_other.end, 20.0) + rest_time(z.on_robot.start, 1.0, 20.0);
    let expected = first_east.min(first_north);
    assert!(
        (p.schedule.makespan - expected).abs() < 1e-6,
        "makespan {} expected {expected}",
        p.schedule.makespan
    );
    assert_eq!(p.order.status, SolveStatus::Optimal);
    assert!(
        (p.lower_bound - expected).abs() < 1e-6,
        "bound {} expected {expected}",
        p.lower_bound
    );
    assert!(check(&fleet, &p.schedule, DEFAULT_TIME_STEP).is_valid());
}

/// Regression (lane4, issue 13): the box of a same-lane region covered the whole lane for both
/// robots, so the follower waited until its leader had left the lane (22 s instead of 12 s).
/// The region's staircase lets it drive right behind, a footprint plus a piece back.
#[test]
fn follower_on_the_same_line_drives_right_behind_its_leader() {
    // leader drives x = 0..10, follower x = -2..8 behind it, 1 m of floor between them.
    let fleet = fleet_of(
        vec![
            robot("leader", [0.0, 0.0, 0.0], 10.0),
            robot("follower", [-2.0, 0.0, 0.0], 10.0),
        ],
        vec![],
    );
    let p = plan_ok(&fleet, &config());
    let zones = &p.zones.zones;
    assert!(
        zones.len() > 10,
        "a staircase of pieces, not one box: {zones:?}"
    );
    assert!(zones.iter().all(|z| z.same_region(&zones[0])));
    // The staircase hugs the diagonal: far less area than the region's bounding box.
    let area: f64 = zones
        .iter()
        .map(|z| (z.on_robot.end - z.on_robot.start) * (z.on_other.end - z.on_other.start))
        .sum();
    assert!(area < 0.3 * 10.0 * 10.0, "pieces cover {area} m^2");
    // Both drive their fastest profile at once: the makespan of either alone.
    let alone = rest_time(0.0, 0.0, 10.0);
    assert!(
        (p.schedule.makespan - alone).abs() < 1e-6,
        "makespan {} expected {alone}",
        p.schedule.makespan
    );
    assert!((p.lower_bound - alone).abs() < 1e-6);
    assert!(check(&fleet, &p.schedule, DEFAULT_TIME_STEP).is_valid());
    // Every piece is a gate on the follower, released by the leader's progress.
    let gates = kinofleet_planner::gates::gates(&fleet, &p.zones, &p.schedule);
    assert_eq!(gates.len(), zones.len());
    assert!(gates.iter().all(|g| g.robot == 1));
    let mut stops: Vec<f64> = gates.iter().map(|g| g.stop_s).collect();
    stops.sort_by(f64::total_cmp);
    assert!(stops.windows(2).all(|w| w[1] - w[0] < 0.6), "{stops:?}");
}

#[test]
fn moving_obstacle_forces_a_wait() {
    let obstacle = json!({
        "id": "cart",
        "footprint": [[-0.2, -0.3], [0.8, -0.3], [0.8, 0.3], [-0.2, 0.3]],
        "path": {"start": [0.0, -10.0, std::f64::consts::FRAC_PI_2], "segments": [{"line": 20.0}]},
        "profile": [
            {"t": 0.0, "s": 0.0, "v": 0.0, "a": 0.5},
            {"t": 2.0, "s": 1.0, "v": 1.0, "a": 0.0},
            {"t": 20.0, "s": 19.0, "v": 1.0, "a": -0.5},
            {"t": 22.0, "s": 20.0, "v": 0.0, "a": 0.0}
        ]
    });
    let fleet = fleet_of(vec![robot("east", [-10.0, 0.0, 0.0], 20.0)], vec![obstacle]);
    let p = plan_ok(&fleet, &config());
    let z = only_zone(&p);
    assert!(matches!(z.other, Other::Obstacle(0)));
    // The robot cannot clear the crossing before the cart arrives, so it reaches the zone at
    // full speed the moment the cart has left it.
    let cart_leaves = reach_time(z.on_other.end, 20.0);
    let expected = cart_leaves + rest_time(z.on_robot.start, 1.0, 20.0);
    assert!(expected > 22.0 + 1.0, "the case must force a real wait");
    assert!(
        (p.schedule.makespan - expected).abs() < 1e-6,
        "makespan {} expected {expected}",
        p.schedule.makespan
    );
    let report = check(&fleet, &p.schedule, DEFAULT_TIME_STEP);
    assert!(report.is_valid(), "{:?}", report.violations);
    // Without the wait the robot hits the cart.
    let mut rushed = p.schedule.clone();
    rushed.robots[0].phases = Profile::fastest_alone(20.0, &fleet.robots[0].dynamics.limits)
        .phases()
        .to_vec();
    rushed.makespan = 22.0;
    assert!(
        check(&fleet, &rushed, DEFAULT_TIME_STEP)
            .violations
            .iter()
            .any(|v| matches!(v, Violation::Overlap { .. }))
    );
}

#[test]
fn robot_starting_inside_another_path_goes_first() {
    // "blocker" starts with its nose in east's lane; east starts close enough that it would
    // reach the blocker before the blocker has moved out of the way.
    let fleet = fleet_of(
        vec![
            robot("east", [-1.5, 0.0, 0.0], 20.0),
            robot("blocker", [0.0, -0.9, std::f64::consts::FRAC_PI_2], 10.0),
        ],
        vec![],
    );
    let p = plan_ok(&fleet, &config());
    let z = only_zone(&p);
    assert_eq!(z.on_other.start, 0.0, "blocker's start lies in the zone");
    assert!(
        p.order.assignment.order.a_first.iter().all(|first| !first),
        "the blocker must pass first"
    );
    // east reaches the zone at its largest boundary speed when the blocker has left it
    let blocker_leaves = reach_time(z.on_other.end, 10.0);
    let a0 = z.on_robot.start;
    let u = (2.0 * 0.5 * a0).sqrt().min(1.0);
    let expected = blocker_leaves + rest_time(a0, u, 20.0);
    assert!(expected > 22.0, "the case must delay east");
    assert!(
        (p.schedule.makespan - expected).abs() < 1e-6,
        "makespan {} expected {expected}",
        p.schedule.makespan
    );
    assert!(check(&fleet, &p.schedule, DEFAULT_TIME_STEP).is_valid());
}

#[test]
fn two_robots_starting_in_each_others_way_are_infeasible_naming_both() {
    // Each starts with its nose in the other's lane right at the other's start.
    let fleet = fleet_of(
        vec![
            robot("west", [1.2, 0.0, std::f64::consts::PI], 6.0),
            robot("east", [-1.2, 0.6, 0.0], 6.0),
        ],
        vec![],
    );
    match plan(&fleet, &config(), &|_| {}) {
        Err(PlanError::Infeasible(ProblemError::Contradictory { a, b, .. })) => {
            assert_eq!((a.as_str(), b.as_str()), ("west", "east"));
        }
        Err(PlanError::Infeasible(ProblemError::OrderCycle { cycle })) => {
            assert!(
                cycle.contains(&"west".to_string()) && cycle.contains(&"east".to_string()),
                "{cycle:?}"
            );
        }
        other => panic!(
            "expected an infeasible scenario, got {:?}",
            other.map(|p| p.schedule.makespan)
        ),
    }
}

#[test]
fn instantaneous_order_and_improved_bound_are_valid_alternatives() {
    for name in ["cross8", "radial8", "scc12"] {
        let fleet = scenario(name);
        let reference = plan_ok(&fleet, &config());
        let mut c = config();
        c.model = OrderModel::Instantaneous;
        c.bound = BoundModel::Improved;
        let alt = plan_ok(&fleet, &c);
        assert!(
            check(&fleet, &alt.schedule, DEFAULT_TIME_STEP).is_valid(),
            "{name}"
        );
        // the setpoint MILP is optimal among setpoint-timed schedules
        assert!(
            alt.schedule.makespan >= reference.schedule.makespan - 1e-6,
            "{name}"
        );
        // both bounds are valid; the ceiling bound is at least as tight
        assert!(
            alt.lower_bound <= reference.schedule.makespan + 1e-6,
            "{name}"
        );
        if reference
            .bound
            .as_ref()
            .is_some_and(|b| b.status == SolveStatus::Optimal)
            && alt
                .bound
                .as_ref()
                .is_some_and(|b| b.status == SolveStatus::Optimal)
        {
            assert!(
                alt.lower_bound <= reference.lower_bound + 1e-6,
                "{name}: improved {} > ceiling {}",
                alt.lower_bound,
                reference.lower_bound
            );
        }
    }
}

#[cfg(feature = "highs")]
#[test]
fn microlp_and_highs_agree_on_the_optimum() {
    use kinofleet_planner::coordination::lp::Backend;
    for name in [
        "cross5",
        "cross8",
        "cross10",
        "cross12",
        "radial8",
        "radial12",
        "scc12",
        "waypoints6",
        "poses4",
        "obstacles4",
    ] {
        let fleet = scenario(name);
        let micro = plan_ok(&fleet, &config());
        let mut c = config();
        c.solver.backend = Backend::Highs;
        let highs = plan_ok(&fleet, &c);
        if micro.order.status == SolveStatus::Optimal && highs.order.status == SolveStatus::Optimal
        {
            assert!(
                (micro.order.makespan - highs.order.makespan).abs() < 1e-4,
                "{name}: {} vs {}",
                micro.order.makespan,
                highs.order.makespan
            );
        }
    }
}

/// The clique cuts must never cut off a feasible schedule: schedules from many random release
/// orders (all feasible by construction) satisfy every constraint of the cut-augmented program,
/// for every timing model.
/// Up to `tries` schedules of `problem` released in random priority orders (those that keep
/// its forced precedences and admit a schedule): feasible points to check bounds and cuts on.
fn random_released_schedules(
    problem: &CoordinationProblem,
    rng: &mut common::Rng,
    tries: usize,
) -> Vec<kinofleet_planner::coordination::Assignment> {
    (0..tries)
        .filter_map(|_| common::random_release_once(problem, rng))
        .collect()
}

/// Zones with every climbing region cut into its staircase, crossings too (`plan
/// --split-fill` above every fill): the cliques' cores are then short strips of regions whose
/// other pieces keep the order apart ([`CoordinationProblem::sequence_bound`]).
fn every_staircase() -> ZoneConfig {
    ZoneConfig {
        split_fill: REFINED_SPLIT_FILL,
        ..ZoneConfig::default()
    }
}

/// Every bundled scenario's problem in each timing model, with its core cliques, under the
/// default zones and under [`every_staircase`].
fn problems_with_cliques() -> Vec<(String, CoordinationProblem)> {
    let mut problems = Vec::new();
    for (name, fleet) in all_scenarios() {
        for (cut, zone_config) in [
            ("boxes", ZoneConfig::default()),
            ("staircases", every_staircase()),
        ] {
            let zones = compute_zones(&fleet, &zone_config);
            let segments = Segmentation::new(&fleet, &zones);
            for model in [
                TimingModel::Setpoint,
                TimingModel::Ceiling,
                TimingModel::Improved,
            ] {
                let problem =
                    CoordinationProblem::new(&fleet, &segments, model).expect("feasible scenario");
                if !problem.cliques.is_empty() {
                    problems.push((format!("{name} ({}, {cut})", model.name()), problem));
                }
            }
        }
    }
    problems
}

#[test]
fn core_clique_cuts_never_cut_off_a_feasible_schedule() {
    let mut rng = common::Rng(0xc11c);
    let mut checked = 0;
    for (name, problem) in problems_with_cliques() {
        for schedule in random_released_schedules(&problem, &mut rng, 40) {
            let violation = problem.violation(&schedule);
            assert!(
                violation < 1e-6,
                "{name}: a feasible schedule violates the program by {violation}"
            );
            checked += 1;
        }
    }
    assert!(checked > 200, "only {checked} schedules checked");
}

/// The sequence bound of the core cliques is a lower bound: no feasible schedule of any
/// bundled scenario, in any timing model, ends before it.
#[test]
fn sequence_bound_lies_below_every_feasible_schedule() {
    let mut rng = common::Rng(0x5e9b);
    let (mut checked, mut above_structural) = (0, 0);
    for (name, problem) in problems_with_cliques() {
        let bound = problem.sequence_bound();
        above_structural += usize::from(bound > problem.structural_bound() + 1e-6);
        for schedule in random_released_schedules(&problem, &mut rng, 20) {
            let makespan = schedule.makespan();
            assert!(
                makespan >= bound - 1e-6,
                "{name}: a feasible schedule ends at {makespan}, before the bound {bound}"
            );
            checked += 1;
        }
    }
    assert!(checked > 100, "only {checked} schedules checked");
    assert!(
        above_structural > 0,
        "the sequence bound never beat the structural one"
    );
}

/// Regression: hub16 (16 robots through one centre) stayed at the structural bound 47.45 s
/// for 60 s of branch and bound; the sequence through its centre proves 50.05 s at once.
#[test]
fn hub16_is_proven_optimal_by_the_sequence_through_its_centre() {
    assert_proven_below("hub16", &plan_ok(&scenario("hub16"), &config()), 50.1);
}

/// `p` (of scenario `name`) is proven optimal (its makespan is its lower bound) and shorter
/// than `longest` seconds.
fn assert_proven_below(name: &str, p: &Plan, longest: f64) {
    assert!(
        (p.schedule.makespan - p.lower_bound).abs() < 1e-9,
        "{name}: makespan {} against lower bound {}",
        p.schedule.makespan,
        p.lower_bound
    );
    assert!(
        p.schedule.makespan < longest,
        "{name}: {}",
        p.schedule.makespan
    );
}

/// The progress a plan reports is what it found: the stages in order, schedules ever shorter
/// from the greedy's through the heuristic stage's to the order found, bounds never above the final makespan and the
/// last one the plan's bound.
#[test]
fn progress_reports_ever_shorter_schedules_and_valid_bounds() {
    for name in ["cross12", "hub12", "radial12"] {
        let fleet = scenario(name);
        let events = std::sync::Mutex::new(Vec::new());
        let p = plan(&fleet, &config(), &|e| events.lock().expect("lock").push(e))
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let events = events.into_inner().expect("lock");
        let (mut stages, mut schedules, mut bounds) = (Vec::new(), Vec::new(), Vec::new());
        for event in &events {
            match *event {
                Progress::Stage(s) => stages.push(s),
                Progress::Schedule(m) => schedules.push(m),
                Progress::Bound(b) => bounds.push(b),
            }
        }
        assert_eq!(
            stages,
            [
                Stage::Zones,
                Stage::Heuristic,
                Stage::Order,
                Stage::Profiles,
                Stage::Bound
            ],
            "{name}"
        );
        assert!(schedules.len() >= 2, "{name}: {schedules:?}");
        // The greedy's schedule first, then the release-order search's if shorter: the
        // heuristic stage's schedule.
        let heuristic = p.heuristic_makespan.expect("a heuristic ran");
        assert!(schedules[..2].contains(&heuristic), "{name}: {schedules:?}");
        assert!(
            schedules.windows(2).all(|w| w[1] < w[0]),
            "{name}: {schedules:?}"
        );
        let last = schedules[schedules.len() - 1];
        assert!(
            (last - p.order.makespan).abs() < 1e-6,
            "{name}: {last} vs {}",
            p.order.makespan
        );
        assert!(!bounds.is_empty(), "{name}");
        assert!(
            bounds.iter().all(|b| *b <= p.schedule.makespan + 1e-6),
            "{name}"
        );
        assert!(
            (bounds[bounds.len() - 1] - p.lower_bound).abs() < 1e-6,
            "{name}: {bounds:?} vs {}",
            p.lower_bound
        );
    }
}

/// Every provisional document an anytime plan hands out passed the independent check on its
/// own, says it is provisional and claims no bound: the heuristic's first, then the chosen
/// order's where that differs; the last is the final schedule's motion. Where the heuristic is
/// already optimal (warehouse24) its document is the only one and becomes the final.
#[test]
fn anytime_documents_are_checked_and_the_last_is_the_final_motion() {
    for (name, expected) in [("cross12", 2), ("warehouse24", 1), ("obstacles4", 2)] {
        let fleet = scenario(name);
        let documents = std::sync::Mutex::new(Vec::new());
        let p = plan_anytime(&fleet, &config(), &|_| {}, &|doc: &ScheduleDoc| {
            documents.lock().expect("lock").push(doc.clone());
        })
        .unwrap_or_else(|e| panic!("{name}: {e}"));
        let documents = documents.into_inner().expect("lock");
        assert_eq!(documents.len(), expected, "{name}");
        for doc in &documents {
            let report = check(&fleet, doc, DEFAULT_TIME_STEP);
            assert!(report.is_valid(), "{name}: {:?}", report.violations);
            assert_eq!(doc.lower_bound, None, "{name}");
            let stats = doc.stats.as_ref().expect("stats");
            assert_eq!(stats["provisional"], json!(true), "{name}");
        }
        let first = documents.first().expect("a document");
        let heuristic = p.heuristic_makespan.expect("a heuristic ran");
        assert!((first.makespan - heuristic).abs() < 1e-6, "{name}");
        let last = documents.last().expect("a document");
        assert_eq!(last.robots, p.schedule.robots, "{name}");
        assert!(p.schedule.lower_bound.is_some(), "{name}");
        assert_eq!(
            p.schedule.stats.as_ref().expect("stats").get("provisional"),
            None
        );
    }
}

/// The lower-bound problem is the setpoint problem retimed (its zones' decisions and cliques
/// kept): it must be exactly the problem built for the bound's model from scratch, on every
/// bundled scenario and every lower-bound model.
#[test]
fn retimed_problem_equals_the_one_built_for_its_model() {
    let mut cliques = 0;
    for (name, fleet) in all_scenarios() {
        let zones = compute_zones(&fleet, &ZoneConfig::default());
        let segments = Segmentation::new(&fleet, &zones);
        let setpoint = CoordinationProblem::new(&fleet, &segments, TimingModel::Setpoint)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        for model in [
            TimingModel::Ceiling,
            TimingModel::Improved,
            TimingModel::Instantaneous,
        ] {
            let built = CoordinationProblem::new(&fleet, &segments, model).expect("builds");
            let retimed = setpoint.retimed(&fleet, &segments, model).expect("retimes");
            assert!(retimed == built, "{name}, {}", model.name());
            cliques += built.cliques.len();
        }
    }
    // The comparison covers the cliques and their changeovers too.
    assert!(cliques > 0);
}

/// Regression (hub12 with every climbing region cut, `plan --split-fill 10`): a clique's
/// changeover came from the one piece holding both cores, a 0.5 m strip of a staircase, and the
/// structural bound fell from 41.15 s (boxes) to 27.25 s. Every piece of the region that the
/// first robot leaves after its core and the second enters before its own bounds it too
/// (35.35 s), and the sequence bound takes each pair's time in the order the sequence passes
/// them, not the shorter of both orders: hub12 is proven optimal at 40.15 s, below the 42.35 s
/// of its boxes. That the bounds stay below every feasible schedule is checked above.
#[test]
fn hub12_over_staircases_is_proven_by_every_piece_in_the_order_passed() {
    let fleet = scenario("hub12");
    let zones = compute_zones(&fleet, &every_staircase());
    let segments = Segmentation::new(&fleet, &zones);
    let problem =
        CoordinationProblem::new(&fleet, &segments, TimingModel::Setpoint).expect("feasible");
    let structural = problem.structural_bound();
    assert!(
        structural > 35.0,
        "hub12 over staircases: structural bound {structural}"
    );
    let config = PlanConfig {
        zones: every_staircase(),
        ..config()
    };
    assert_proven_below("hub12 over staircases", &plan_ok(&fleet, &config), 42.0);
}

/// Regression: the boxes kept over cross8's and cross10's crossings (default `--split-fill`)
/// left gaps no order search closes, 2.48 % (34.487 s against a 33.633 s bound) and 1.23 %.
/// Planned again over every climbing region's staircase, both are proven optimal at shorter
/// makespans, and the schedules pass the independent check, which knows no zones.
#[test]
fn crossings_left_open_by_their_boxes_are_proven_over_finer_zones() {
    for name in ["cross8", "cross10"] {
        let fleet = scenario(name);
        let mut p = plan_ok(&fleet, &config());
        let (first_makespan, first_gap) = (p.schedule.makespan, p.gap);
        assert!(first_gap > 0.01, "{name}: the boxes' gap is {first_gap}");
        assert!(needs_refinement(&p, &config(), Refine::Unproven), "{name}");
        assert!(!needs_refinement(&p, &config(), Refine::Never), "{name}");
        let mut stages = std::sync::Mutex::new(Vec::new());
        refine_zones(&fleet, &mut p, &config(), Refine::Unproven, &|event| {
            if let Progress::Stage(stage) = event {
                stages.lock().expect("not poisoned").push(stage);
            }
        });
        assert_eq!(
            stages.get_mut().expect("not poisoned")[0],
            Stage::Refinement
        );
        let refinement = p.refinement.clone().expect("refined");
        assert!(refinement.taken, "{name}: {refinement:?}");
        assert_eq!(refinement.failed, None, "{name}");
        assert_eq!(refinement.coarse.makespan, first_makespan, "{name}");
        assert_proven_below(name, &p, first_makespan - 0.2);
        assert_eq!(p.schedule.lower_bound, Some(p.lower_bound), "{name}");
        assert_eq!(
            p.zones.zones.len(),
            compute_zones(&fleet, &every_staircase()).zones.len(),
            "{name}: planned over every staircase"
        );
        let report = check(&fleet, &p.schedule, DEFAULT_TIME_STEP);
        assert!(report.is_valid(), "{name}: {:?}", report.violations);
        assert_eq!(split_fill_in(&p.schedule), Some(f64::INFINITY), "{name}");
        let stats = p.schedule.stats.as_ref().expect("stats");
        assert_eq!(stats["refinement"]["taken"], json!(true), "{name}");
    }
}

/// A plan proven optimal over its zones is not planned again, and one already over every
/// staircase has nothing finer to go to.
#[test]
fn proven_or_already_fine_plans_are_not_refined() {
    for name in ["cross5", "hub12"] {
        let fleet = scenario(name);
        let mut p = plan_ok(&fleet, &config());
        let before = serde_json::to_value(&p.schedule).expect("serialises");
        assert!(!needs_refinement(&p, &config(), Refine::Unproven), "{name}");
        refine_zones(&fleet, &mut p, &config(), Refine::Unproven, &|_| {});
        assert!(p.refinement.is_none(), "{name}");
        assert_eq!(
            serde_json::to_value(&p.schedule).expect("serialises"),
            before
        );
        assert_eq!(
            split_fill_in(&p.schedule),
            Some(ZoneConfig::default().split_fill)
        );
    }
    let fine = PlanConfig {
        zones: every_staircase(),
        ..config()
    };
    let mut p = plan_ok(&scenario("cross8"), &fine);
    p.gap = 0.5; // as if the bound had not been proven
    assert!(!needs_refinement(&p, &fine, Refine::Always));
    refine_zones(&scenario("cross8"), &mut p, &fine, Refine::Always, &|_| {});
    assert!(p.refinement.is_none());
}

/// What a schedule says of its zones is read back only when it is a usable fill.
#[test]
fn the_split_fill_a_schedule_names_is_read_back_only_when_usable() {
    let mut doc = plan_ok(&scenario("cross5"), &config()).schedule;
    for (said, read) in [
        (json!(0.5), Some(0.5)),
        (json!("every climbing region"), Some(f64::INFINITY)),
        (json!(-1.0), None),
        (json!("all of them"), None),
        (json!(null), None),
    ] {
        doc.stats = Some(json!({ "split_fill": said }));
        assert_eq!(split_fill_in(&doc), read, "{said}");
    }
    doc.stats = None;
    assert_eq!(split_fill_in(&doc), None);
}

/// `Refine::Always` plans a proven plan again: hub12 is proven at 42.35 s over its boxes, and
/// its staircases let the robots through the centre closer, proven at 40.15 s.
#[test]
fn always_refining_shortens_a_hub_already_proven_over_its_boxes() {
    let fleet = scenario("hub12");
    let mut p = plan_ok(&fleet, &config());
    let boxes = p.schedule.makespan;
    assert_proven_below("hub12 over boxes", &p, 42.4);
    refine_zones(&fleet, &mut p, &config(), Refine::Always, &|_| {});
    assert!(
        p.refinement.as_ref().is_some_and(|r| r.taken),
        "{:?}",
        p.refinement
    );
    assert_proven_below("hub12 refined", &p, boxes - 1.0);
    let report = check(&fleet, &p.schedule, DEFAULT_TIME_STEP);
    assert!(report.is_valid(), "{:?}", report.violations);
}
