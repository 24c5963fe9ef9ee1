//! The precedence-graph timing and order search against the solver they stand in for: the
//! earliest schedule of a fixed order equals the order LP's, the branch and bound with every
//! zone open reaches the MILP optimum, kept zones stay kept, and the local search never
//! worsens a schedule and is right when it claims optimality.

mod common;

use common::{Rng, all_scenarios, scenario};
use kinofleet_planner::coordination::heuristic::{
    Released, greedy_schedule, release_in_order, search_release_orders,
};
use kinofleet_planner::coordination::lp::{Backend, SolveSettings, SolveStatus};
use kinofleet_planner::coordination::precedence::{
    SearchObjective, earliest_schedule, improve_critical_path, search_free_zones,
    search_free_zones_reporting,
};
use kinofleet_planner::coordination::{
    Assignment, CoordinationProblem, CoordinationSolution, Order, PairZone, PartialOrder,
    RobotTiming, SegmentWindow, TimingModel,
};
use kinofleet_planner::segments::{ForcedOrder, SegmentRange, Segmentation};
use kinofleet_planner::zones::{ZoneConfig, compute_zones};
use kinofleet_shared::Fleet;
use std::time::{Duration, Instant};

fn setpoint_problem(fleet: &Fleet) -> CoordinationProblem {
    let zones = compute_zones(fleet, &ZoneConfig::default());
    let segments = Segmentation::new(fleet, &zones);
    CoordinationProblem::new(fleet, &segments, TimingModel::Setpoint).expect("feasible scenario")
}

fn settings() -> SolveSettings {
    SolveSettings {
        backend: Backend::default(),
        time_limit: Duration::from_secs(60),
        mip_gap: 0.0,
    }
}

/// A feasible schedule from a random release order respecting the start/goal rules.
fn random_release(problem: &CoordinationProblem, rng: &mut Rng) -> Option<Assignment> {
    (0..20).find_map(|_| common::random_release_once(problem, rng))
}

/// The MILP proves `makespan` optimal.
fn assert_milp_optimum(
    name: &str,
    makespan: f64,
    milp: Result<CoordinationSolution, kinofleet_planner::coordination::lp::SolveError>,
) {
    let milp = milp.unwrap_or_else(|e| panic!("{name}: the MILP fails: {e}"));
    assert_eq!(milp.status, SolveStatus::Optimal, "{name}");
    assert!(
        (makespan - milp.makespan).abs() < 1e-5,
        "{name}: search {makespan} vs MILP optimum {}",
        milp.makespan
    );
}

fn far_future() -> Instant {
    Instant::now() + Duration::from_secs(120)
}

#[test]
fn earliest_schedule_equals_the_order_lp_and_agrees_on_infeasible_orders() {
    let mut rng = Rng(0xea51);
    let (mut feasible, mut infeasible) = (0, 0);
    // The reference LP (microlp) does not solve warehouse100's order LP (37,000 boundary
    // times) within a minute; the fleets a schedule message can carry are compared.
    let fleets = all_scenarios()
        .into_iter()
        .filter(|(_, f)| f.robots.len() <= kinofleet_shared::ipc::MAX_ROBOTS);
    for (name, fleet) in fleets {
        let problem = setpoint_problem(&fleet);
        // Each order LP of warehouse60 takes microlp about ten seconds: one release order
        // there, four on the smaller fleets.
        let orders = if fleet.robots.len() > 24 { 1 } else { 4 };
        for _ in 0..orders {
            let Some(release) = random_release(&problem, &mut rng) else {
                continue;
            };
            // The release order itself, and the same with a few zones flipped (often a cycle).
            let mut flipped = release.order.clone();
            for _ in 0..3 {
                if !flipped.a_first.is_empty() {
                    let z = (rng.next_u64() % flipped.a_first.len() as u64) as usize;
                    flipped.a_first[z] = !flipped.a_first[z];
                }
            }
            for order in [release.order.clone(), flipped] {
                let cap = 1e4;
                let graph = earliest_schedule(&problem, &order);
                let lp = problem.compact_by_lp(&order, cap, &settings()).ok();
                match (graph, lp) {
                    (Some(g), Some(l)) => {
                        for (tg, tl) in g.times.iter().flatten().zip(l.times.iter().flatten()) {
                            assert!((tg - tl).abs() < 1e-5, "{name}: graph {tg} vs LP {tl}");
                        }
                        assert!(problem.violation(&g) < 1e-9, "{name}: infeasible timing");
                        feasible += 1;
                    }
                    (None, None) => infeasible += 1,
                    (g, l) => panic!(
                        "{name}: graph feasible {}, LP feasible {}",
                        g.is_some(),
                        l.is_some()
                    ),
                }
            }
        }
    }
    assert!(feasible >= 20, "only {feasible} feasible orders compared");
    assert!(
        infeasible >= 3,
        "only {infeasible} infeasible orders compared"
    );
}

#[test]
fn earliest_schedule_is_never_later_than_a_feasible_schedule_of_the_same_order() {
    let mut rng = Rng(0xea52);
    for (name, fleet) in all_scenarios() {
        let problem = setpoint_problem(&fleet);
        let Some(release) = random_release(&problem, &mut rng) else {
            continue;
        };
        let earliest = earliest_schedule(&problem, &release.order).expect("its own order");
        for (te, tr) in earliest
            .times
            .iter()
            .flatten()
            .zip(release.times.iter().flatten())
        {
            assert!(
                *te <= tr + 1e-9,
                "{name}: earliest {te} after a feasible {tr}"
            );
        }
    }
}

#[test]
fn search_with_every_zone_open_reaches_the_milp_optimum() {
    for name in ["cross5", "radial8", "waypoints6", "poses4", "obstacles4"] {
        let fleet = scenario(name);
        let problem = setpoint_problem(&fleet);
        let found = search_free_zones(&problem, &PartialOrder::open(&problem), far_future());
        assert!(found.complete, "{name}: the search ran out of time");
        let best = found.best.expect("a feasible scenario has a schedule");
        assert!(problem.violation(&best) < 1e-9, "{name}: infeasible result");
        assert_milp_optimum(
            name,
            best.makespan(),
            problem.solve(1e3, Some(&best), &settings()),
        );
    }
}

#[test]
fn kept_zones_stay_kept_and_the_search_matches_the_milp_keeping_them() {
    let mut rng = Rng(0x6ee9);
    for name in ["cross8", "radial8"] {
        let fleet = scenario(name);
        let problem = setpoint_problem(&fleet);
        let release = random_release(&problem, &mut rng).expect("a release order");
        // Keep about two thirds of the zones as the release order has them.
        let keep = PartialOrder {
            a_first: release
                .order
                .a_first
                .iter()
                .map(|&f| (!rng.next_u64().is_multiple_of(3)).then_some(f))
                .collect(),
            robot_first: release.order.robot_first.iter().map(|&f| Some(f)).collect(),
        };
        let found = search_free_zones(&problem, &keep, far_future());
        assert!(found.complete, "{name}");
        let best = found.best.expect("the release schedule keeps them");
        for (z, k) in keep.a_first.iter().enumerate() {
            if let Some(k) = k {
                assert_eq!(best.order.a_first[z], *k, "{name}: zone {z} not kept");
            }
        }
        assert!(best.makespan() <= release.makespan() + 1e-9, "{name}");
        let milp =
            problem.solve_keeping(release.makespan(), Some(&release), Some(&keep), &settings());
        assert_milp_optimum(name, best.makespan(), milp);
    }
}

#[test]
fn local_search_never_worsens_and_is_right_when_it_claims_optimality() {
    let mut rng = Rng(0x10ca1);
    let mut proven = 0;
    for name in ["cross5", "cross8", "radial8", "poses4"] {
        let fleet = scenario(name);
        let problem = setpoint_problem(&fleet);
        for _ in 0..3 {
            let Some(start) = random_release(&problem, &mut rng) else {
                continue;
            };
            let improved = improve_critical_path(&problem, start.clone(), far_future());
            let a = &improved.assignment;
            assert!(problem.violation(a) < 1e-9, "{name}: infeasible result");
            assert!(a.makespan() <= start.makespan() + 1e-9, "{name}: worse");
            if improved.proven_optimal {
                proven += 1;
                let milp = problem.solve(start.makespan(), Some(&start), &settings());
                assert_milp_optimum(name, a.makespan(), milp);
            }
        }
    }
    assert!(proven > 0, "no run proved optimality");
}

/// Two robots, one zone, robot 1 moving at its start so its first segment can only last 1 s.
fn crossing(first_segment_max: Option<f64>) -> CoordinationProblem {
    let window = |min: f64, max: Option<f64>| SegmentWindow { min, max };
    CoordinationProblem {
        model: TimingModel::Setpoint,
        robots: vec![
            RobotTiming::new(vec![
                window(1.0, None),
                window(3.0, None),
                window(1.0, None),
            ]),
            RobotTiming::new(vec![
                window(0.5, first_segment_max),
                window(2.0, None),
                window(1.0, None),
            ]),
        ],
        speeds: None,
        departure: Vec::new(),
        pairs: vec![PairZone {
            zone: 0,
            a: 0,
            on_a: SegmentRange { first: 1, last: 1 },
            b: 1,
            on_b: SegmentRange { first: 1, last: 1 },
            order: ForcedOrder::Free,
            lead: 0,
        }],
        obstacles: vec![],
        cliques: vec![],
    }
}

#[test]
fn a_moving_robot_cannot_wait_longer_than_its_first_segment_allows() {
    // Robot 0 holds the zone from 1 s to 4 s. Robot 1 reaching it after would wait 3.5 s in
    // its first segment: fine at rest, impossible when it can only stretch it to 1 s.
    let at_rest = crossing(None);
    let waiting = release_in_order(&at_rest, &[0, 1]).expect("robot 1 waits");
    assert!((waiting.times[1][1] - 4.0).abs() < 1e-9);
    let moving = crossing(Some(1.0));
    assert!(release_in_order(&moving, &[0, 1]).is_none());
    let only_first = Order {
        a_first: vec![true],
        robot_first: vec![],
    };
    assert!(earliest_schedule(&moving, &only_first).is_none());
    // Robot 1 first is the only schedule, and the search finds it and proves it unique.
    let found = search_free_zones(&moving, &PartialOrder::open(&moving), far_future());
    assert!(found.complete);
    let best = found.best.expect("robot 1 passes first");
    assert_eq!(best.order.a_first, vec![false]);
    // Robot 1 clears the zone at 2.5 s; robot 0 waits for it and arrives at 6.5 s.
    assert!((best.makespan() - 6.5).abs() < 1e-9, "{}", best.makespan());
}

/// A random small coordination problem: 2-5 robots of 2-6 segments (some with a longest
/// traversal, as for robots that start moving), 1-7 zones between random robot pairs (some
/// under a start/goal rule), sometimes a moving obstacle's window.
/// `count` robots of `segments.0 + (0..segments.1)` random segment windows each, a quarter of
/// the windows with a longest time.
fn random_robots(rng: &mut Rng, count: usize, segments: (usize, usize)) -> Vec<RobotTiming> {
    let pick = |rng: &mut Rng, n: usize| (rng.next_u64() % n as u64) as usize;
    (0..count)
        .map(|_| {
            RobotTiming::new(
                (0..segments.0 + pick(rng, segments.1))
                    .map(|_| {
                        let min = rng.uniform(0.2, 2.0);
                        let max = (pick(rng, 4) == 0).then(|| min + rng.uniform(0.0, 1.5));
                        SegmentWindow { min, max }
                    })
                    .collect(),
            )
        })
        .collect()
}

fn random_problem(rng: &mut Rng) -> CoordinationProblem {
    let pick = |rng: &mut Rng, n: usize| (rng.next_u64() % n as u64) as usize;
    let count = 2 + pick(rng, 4);
    let robots = random_robots(rng, count, (2, 5));
    let n = robots.len();
    let range = |rng: &mut Rng, r: &RobotTiming| {
        let first = pick(rng, r.segments().len());
        let last = first + pick(rng, (r.segments().len() - first).min(2));
        SegmentRange { first, last }
    };
    let mut pairs = Vec::new();
    for zone in 0..1 + pick(rng, 7) {
        let a = pick(rng, n - 1);
        let b = a + 1 + pick(rng, n - 1 - a);
        let mut order = match pick(rng, 8) {
            0 => ForcedOrder::RobotFirst,
            1 => ForcedOrder::OtherFirst,
            _ => ForcedOrder::Free,
        };
        // Sometimes another piece of an earlier region of the same pair: one decision for
        // both, and the region's start/goal rule.
        let mut lead = zone;
        if pick(rng, 3) == 0
            && let Some(earlier) = pairs.iter().find(|p: &&PairZone| (p.a, p.b) == (a, b))
        {
            lead = earlier.lead;
            order = earlier.order;
        }
        pairs.push(PairZone {
            zone,
            a,
            on_a: range(rng, &robots[a]),
            b,
            on_b: range(rng, &robots[b]),
            order,
            lead,
        });
    }
    let obstacles = if pick(rng, 3) == 0 {
        let robot = pick(rng, n);
        let enters = rng.uniform(0.5, 4.0);
        vec![kinofleet_planner::coordination::ObstacleZone {
            zone: pairs.len(),
            robot,
            obstacle: 0,
            on_robot: range(rng, &robots[robot]),
            enters,
            leaves: enters + rng.uniform(0.5, 3.0),
            order: ForcedOrder::Free,
            lead: 0,
        }]
    } else {
        Vec::new()
    };
    hand_made(robots, pairs, obstacles)
}

/// A setpoint-model problem of these windows and zones, robots leaving at time 0, no cliques.
fn hand_made(
    robots: Vec<RobotTiming>,
    pairs: Vec<PairZone>,
    obstacles: Vec<kinofleet_planner::coordination::ObstacleZone>,
) -> CoordinationProblem {
    CoordinationProblem {
        model: TimingModel::Setpoint,
        robots,
        speeds: None,
        departure: Vec::new(),
        pairs,
        obstacles,
        cliques: Vec::new(),
    }
}

/// How many random problems the randomized tests try (`KINOFLEET_RANDOM_CASES` to scale up;
/// failures print the case's seed).
fn random_cases() -> u64 {
    std::env::var("KINOFLEET_RANDOM_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300)
}

#[test]
fn random_problems_the_search_and_the_milp_agree_on_optimum_and_infeasibility() {
    let (mut feasible, mut infeasible) = (0, 0);
    for case in 0..random_cases() {
        let seed = 0x5eed_0000 + case;
        let problem = random_problem(&mut Rng(seed));
        let found = search_free_zones(&problem, &PartialOrder::open(&problem), far_future());
        assert!(found.complete, "seed {seed:#x}");
        match (found.best, problem.solve(1e3, None, &settings())) {
            (Some(best), Ok(milp)) => {
                assert!(
                    problem.violation(&best) < 1e-9,
                    "seed {seed:#x}: infeasible"
                );
                assert_eq!(milp.status, SolveStatus::Optimal, "seed {seed:#x}");
                assert!(
                    (best.makespan() - milp.makespan).abs() < 1e-6,
                    "seed {seed:#x}: search {} vs MILP {}",
                    best.makespan(),
                    milp.makespan
                );
                feasible += 1;
            }
            (None, Err(kinofleet_planner::coordination::lp::SolveError::Infeasible)) => {
                infeasible += 1
            }
            (best, milp) => panic!(
                "seed {seed:#x}: search found {:?}, MILP {:?}",
                best.map(|b| b.makespan()),
                milp.map(|m| m.makespan)
            ),
        }
    }
    let cases = random_cases();
    eprintln!("{cases} random problems: {feasible} feasible, {infeasible} infeasible");
    assert!(feasible * 4 >= cases, "only {feasible} feasible of {cases}");
    assert!(
        infeasible > 0 || cases < 50,
        "no infeasible case in {cases}"
    );
}

/// A random hub: every pair of robots shares a zone around each one's core segment, so all the
/// robots form one core clique (found as [`CoordinationProblem::new`] finds them).
fn random_hub(rng: &mut Rng) -> CoordinationProblem {
    let pick = |rng: &mut Rng, n: usize| (rng.next_u64() % n as u64) as usize;
    let count = 3 + pick(rng, 3);
    let robots = random_robots(rng, count, (3, 3));
    let cores: Vec<usize> = robots
        .iter()
        .map(|r| 1 + pick(rng, r.segments().len() - 2))
        .collect();
    let n = robots.len();
    let mut pairs = Vec::new();
    for a in 0..n {
        for b in a + 1..n {
            // Around both cores, sometimes a segment more on either side.
            let mut around = |r: usize| SegmentRange {
                first: cores[r] - pick(rng, 2),
                last: (cores[r] + pick(rng, 2)).min(robots[r].segments().len() - 1),
            };
            let (on_a, on_b) = (around(a), around(b));
            let zone = pairs.len();
            pairs.push(PairZone {
                zone,
                a,
                on_a,
                b,
                on_b,
                order: match pick(rng, 10) {
                    0 => ForcedOrder::RobotFirst,
                    _ => ForcedOrder::Free,
                },
                lead: zone,
            });
        }
    }
    hand_made(robots, pairs, Vec::new()).with_core_cliques()
}

/// The search prunes with the clique's one-machine bound (changeovers included); the MILP it
/// is checked against runs on the same problem without cliques, so a bound that cut off a
/// schedule would show as a longer makespan. The makespan-only search from the optimum finds
/// nothing shorter and is exhausted (it proves the optimum), and from above finds it.
#[test]
fn random_hubs_the_search_with_clique_bounds_reaches_the_optimum_of_the_milp_without_them() {
    let cases = random_cases();
    let mut with_clique = 0;
    for case in 0..cases {
        let seed = 0x4b0b_0000 + case;
        let problem = random_hub(&mut Rng(seed));
        with_clique += usize::from(!problem.cliques.is_empty());
        let found = search_free_zones(&problem, &PartialOrder::open(&problem), far_future());
        assert!(found.complete, "seed {seed:#x}");
        let plain = CoordinationProblem {
            cliques: Vec::new(),
            ..problem.clone()
        };
        let Some(best) = found.best else {
            assert!(
                plain.solve(1e3, None, &settings()).is_err(),
                "seed {seed:#x}"
            );
            continue;
        };
        assert!(
            problem.violation(&best) < 1e-9,
            "seed {seed:#x}: infeasible"
        );
        let optimum = best.makespan();
        assert_milp_optimum(
            &format!("seed {seed:#x}"),
            optimum,
            plain.solve(1e3, None, &settings()),
        );
        let open = PartialOrder::open(&problem);
        let from = |within: f64| {
            let objective = SearchObjective::Makespan;
            search_free_zones_reporting(
                &problem,
                &open,
                far_future(),
                Some(within),
                objective,
                &|_| {},
            )
        };
        let at_optimum = from(optimum);
        assert!(
            at_optimum.complete && at_optimum.best.is_none(),
            "seed {seed:#x}"
        );
        let above = from(optimum + 1.0).best.expect("the optimum is shorter");
        assert!((above.makespan() - optimum).abs() < 1e-9, "seed {seed:#x}");
    }
    assert!(
        with_clique * 10 >= cases as usize * 9,
        "{with_clique} of {cases} had a clique"
    );
}

#[test]
fn random_problems_earliest_schedules_equal_the_order_lp() {
    for case in 0..random_cases() {
        let seed = 0xea57_0000 + case;
        let mut rng = Rng(seed);
        let problem = random_problem(&mut rng);
        let order = Order {
            a_first: problem
                .pairs
                .iter()
                .map(|_| rng.next_u64().is_multiple_of(2))
                .collect(),
            robot_first: problem
                .obstacles
                .iter()
                .map(|_| rng.next_u64().is_multiple_of(2))
                .collect(),
        };
        match (
            earliest_schedule(&problem, &order),
            problem.compact_by_lp(&order, 1e3, &settings()),
        ) {
            (Some(g), Ok(l)) => {
                for (tg, tl) in g.times.iter().flatten().zip(l.times.iter().flatten()) {
                    assert!(
                        (tg - tl).abs() < 1e-6,
                        "seed {seed:#x}: graph {tg} vs LP {tl}"
                    );
                }
            }
            (None, Err(_)) => {}
            (g, l) => panic!(
                "seed {seed:#x}: graph feasible {}, LP feasible {}",
                g.is_some(),
                l.is_ok()
            ),
        }
    }
}

/// The release-order search's result is admissible, no longer than where it started, and the
/// release of its own order.
fn assert_release_search_sound(
    problem: &CoordinationProblem,
    start: &Released,
    found: &Released,
    case: &str,
) {
    assert!(
        problem.violation(&found.schedule) < 1e-9,
        "{case}: the searched schedule violates the program"
    );
    assert!(
        found.makespan() <= start.makespan() + 1e-9,
        "{case}: searched {} longer than its start {}",
        found.makespan(),
        start.makespan()
    );
    let again = release_in_order(problem, &found.order).expect("its own order releases");
    assert!(
        (again.makespan() - found.makespan()).abs() < 1e-9,
        "{case}: its order releases to {} not {}",
        again.makespan(),
        found.makespan()
    );
}

/// hub16: every robot crosses one hub, and robots of neighbouring headings (long zones) must
/// pass several places apart in the sequence. The greedy's best order, descended by insertion,
/// stops at 52.85 s, and the plan's 10 s order search from there ended at 50.45-50.75 s; the
/// beam's sequence takes 50.05 s, the best a simulated annealing of the sequence found in 160
/// runs.
#[test]
fn release_orders_through_the_hub_of_sixteen_space_neighbouring_headings_apart() {
    let problem = setpoint_problem(&scenario("hub16"));
    let start = greedy_schedule(&problem).expect("a hub at rest releases");
    let found = search_release_orders(&problem, start.clone(), far_future());
    assert_release_search_sound(&problem, &start, &found, "hub16");
    assert!(
        found.makespan() <= 50.05 + 1e-6,
        "hub16 released in {} s (was 50.05 s)",
        found.makespan()
    );
    assert!(
        start.makespan() > found.makespan() + 1.0,
        "the greedy already had it"
    );
}

#[test]
fn random_problems_the_release_order_search_is_admissible_and_never_longer() {
    let (mut tried, mut improved) = (0, 0);
    for case in 0..random_cases() {
        let seed = 0xbea3_0000 + case;
        let problem = random_problem(&mut Rng(seed));
        // Within the release's contract: it passes each zone on its own (real regions'
        // pieces overlap, so they are passed alike; random pieces of one region need not be)
        // and takes start/goal rules as release orders (real ones agree with where the
        // robots start and end; random ones may not).
        if problem
            .pairs
            .iter()
            .any(|p| p.lead != p.zone || p.order != ForcedOrder::Free)
        {
            continue;
        }
        let Some(start) = greedy_schedule(&problem) else {
            continue;
        };
        tried += 1;
        let found = search_release_orders(&problem, start.clone(), far_future());
        assert_release_search_sound(&problem, &start, &found, &format!("seed {seed:#x}"));
        improved += usize::from(found.makespan() < start.makespan() - 1e-9);
    }
    eprintln!("the release-order search shortened {improved} of {tried} greedy schedules");
    assert!(tried * 20 >= random_cases(), "only {tried} problems tried");
}

#[test]
fn on_every_bundled_scenario_the_release_order_search_is_admissible_and_never_longer() {
    for (name, fleet) in all_scenarios() {
        let problem = setpoint_problem(&fleet);
        let Some(start) = greedy_schedule(&problem) else {
            continue;
        };
        let found = search_release_orders(&problem, start.clone(), far_future());
        assert_release_search_sound(&problem, &start, &found, &name);
    }
}
