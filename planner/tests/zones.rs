//! Collision zones: exactness of the quadtree, conservativeness against an independent overlap
//! test, and stability under a finer sampling step.

mod common;

use common::{Rng, all_scenarios, scenario};
use kinofleet_planner::zones::regions::{Region, connected_regions};
use kinofleet_planner::zones::sampling::{SampledBody, aabbs_intersect};
use kinofleet_planner::zones::straight::TOUCH_TOLERANCE;
use kinofleet_planner::zones::{Other, Zone, ZoneConfig, compute_zones, pair_region_cells};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::PathPrimitive;
use kinofleet_shared::fleet::Body;
use kinofleet_shared::geometry::Footprint;
use kinofleet_shared::path::{Path, Pose};
use std::collections::BTreeSet;

fn other_body(fleet: &Fleet, other: Other) -> &Body {
    match other {
        Other::Robot(j) => &fleet.robots[j].body,
        Other::Obstacle(k) => &fleet.moving_obstacles[k].body,
    }
}

/// The colliding cells of `a` and `b` as [`pair_region_cells`] finds them (the quadtree and
/// the exact straight runs), against testing every cell pair: the same cells, except that
/// the exact side may add pairs that touch within rounding (separating-axis value at most
/// ten times [`TOUCH_TOLERANCE`], which keeps that side conservative). Returns how many cells collide.
fn assert_cells_equal_brute_force(a: &SampledBody<'_>, b: &SampledBody<'_>, label: &str) -> usize {
    let (regions, _) = pair_region_cells(a, b);
    let fast: BTreeSet<(usize, usize)> = regions
        .iter()
        .flat_map(|r| &r.rects)
        .flat_map(|r| (r.a.0..=r.a.1).flat_map(move |k| (r.b.0..=r.b.1).map(move |l| (k, l))))
        .collect();
    // The boxes are `cells_may_collide`'s first test, kept here: placing each cell on a
    // straight piece for every pair would take most of the test.
    let boxes =
        |body: &SampledBody<'_>| -> Vec<_> { (0..body.len()).map(|k| body.cell_aabb(k)).collect() };
    let (boxes_a, boxes_b) = (boxes(a), boxes(b));
    let slow: BTreeSet<(usize, usize)> = (0..a.len())
        .flat_map(|k| (0..b.len()).map(move |l| (k, l)))
        .filter(|&(k, l)| aabbs_intersect(&boxes_a[k], &boxes_b[l]) && a.cells_may_collide(k, b, l))
        .collect();
    if let Some((k, l)) = slow.difference(&fast).next() {
        panic!("{label}: cells ({k}, {l}) collide but were not found");
    }
    for &(k, l) in fast.difference(&slow) {
        let apart = a.hull(k).sat_separation(&b.hull(l)) - a.sag(k) - b.sag(l);
        assert!(
            apart <= 10.0 * TOUCH_TOLERANCE,
            "{label}: cells ({k}, {l}) are {apart} m apart but were found"
        );
    }
    // The regions are those of the brute-force cells.
    let slow_rects = slow
        .iter()
        .map(|&(k, l)| Region {
            a: (k, k),
            b: (l, l),
        })
        .collect();
    if fast.len() == slow.len() {
        let bounds: Vec<Region> = regions.iter().map(|r| r.bounds).collect();
        assert_eq!(bounds, connected_regions(slow_rects), "{label}");
    }
    slow.len()
}

#[test]
fn pair_cells_equal_brute_force_on_every_cell() {
    for (name, pairs_of_first) in [
        ("cross5", 6),
        ("scc12", 6),
        ("poses4", 6),
        ("obstacles4", 6),
        ("lane4", 4),
        ("warehouse24", 2),
    ] {
        let fleet = scenario(name);
        let bodies: Vec<SampledBody> = fleet
            .bodies()
            .map(|(_, b)| SampledBody::new(b, 0.05))
            .collect();
        for i in 0..bodies.len().min(pairs_of_first) {
            for j in i + 1..bodies.len() {
                assert_cells_equal_brute_force(&bodies[i], &bodies[j], &format!("{name} {i} {j}"));
            }
        }
    }
}

/// How many random cases the randomized tests try (`KINOFLEET_RANDOM_CASES` to scale up;
/// failures print the case's seed).
fn random_cases() -> u64 {
    std::env::var("KINOFLEET_RANDOM_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300)
}

/// A random convex footprint: 3 to 7 points on an ellipse around a random offset, in
/// counter-clockwise order.
fn random_footprint(rng: &mut Rng) -> Footprint {
    let n = 3 + (rng.next_u64() % 5) as usize;
    let (rx, ry) = (rng.uniform(0.1, 0.8), rng.uniform(0.1, 0.8));
    let (cx, cy) = (rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3));
    let mut angles: Vec<f64> = (0..n)
        .map(|i| (i as f64 + rng.uniform(0.1, 0.9)) * std::f64::consts::TAU / n as f64)
        .collect();
    angles.sort_by(f64::total_cmp);
    let vertices: Vec<[f64; 2]> = angles
        .iter()
        .map(|t| [cx + rx * t.cos(), cy + ry * t.sin()])
        .collect();
    Footprint::new(&vertices).expect("points on an ellipse in angle order are convex")
}

/// A random path near the origin: lines, with arcs or corners between them (a pose
/// polyline, whose straight pieces may translate sideways at a fixed heading), or one line
/// at `heading` from `start` (parallel, head-on and crossing lanes of the other path).
fn random_path(rng: &mut Rng, start: Pose) -> Path {
    match rng.next_u64() % 3 {
        0 => Path::from_primitives(start, &[PathPrimitive::Line(rng.uniform(0.5, 4.0))]),
        1 => {
            let mut pieces = vec![PathPrimitive::Line(rng.uniform(0.3, 2.0))];
            for _ in 0..rng.next_u64() % 3 {
                pieces.push(PathPrimitive::Arc {
                    radius: rng.uniform(0.3, 2.0),
                    angle: rng.uniform(-2.0, 2.0),
                });
                pieces.push(PathPrimitive::Line(rng.uniform(0.2, 2.0)));
            }
            Path::from_primitives(start, &pieces)
        }
        _ => {
            let mut poses = vec![[start.x, start.y, start.theta]];
            for _ in 0..1 + rng.next_u64() % 3 {
                let [x, y, theta] = poses[poses.len() - 1];
                let turn = if rng.next_u64().is_multiple_of(2) {
                    0.0
                } else {
                    rng.uniform(-1.0, 1.0)
                };
                let dir = theta + rng.uniform(-1.5, 1.5);
                let d = rng.uniform(0.3, 2.0);
                poses.push([x + d * dir.cos(), y + d * dir.sin(), theta + turn]);
            }
            Path::from_poses(&poses)
        }
    }
    .expect("random path")
}

/// Random pairs of paths made of straight pieces (and arcs and corners between them), the
/// second placed parallel, head-on, across or nearly parallel to the first as often as at
/// random, with random footprints and sample steps: the cells found equal brute force.
#[test]
fn random_straight_runs_find_the_cells_brute_force_finds() {
    let mut colliding_cases = 0;
    for case in 0..random_cases() {
        let seed = 0x2001_0000 + case;
        let mut rng = Rng(seed);
        let first = Pose::new(0.0, 0.0, rng.uniform(-3.2, 3.2));
        let theta = first.theta
            + match rng.next_u64() % 5 {
                0 => 0.0,
                1 => std::f64::consts::PI,
                2 => std::f64::consts::FRAC_PI_2,
                3 => 1e-7,
                _ => rng.uniform(-3.2, 3.2),
            };
        let lateral = if rng.next_u64().is_multiple_of(3) {
            0.0
        } else {
            rng.uniform(-1.5, 1.5)
        };
        let along = rng.uniform(-2.0, 2.0);
        let second = Pose::new(
            along * first.theta.cos() - lateral * first.theta.sin(),
            along * first.theta.sin() + lateral * first.theta.cos(),
            theta,
        );
        let bodies = [first, second].map(|start| Body {
            id: format!("r{case}"),
            footprint: random_footprint(&mut rng),
            path: random_path(&mut rng, start),
        });
        let steps = [rng.uniform(0.05, 0.3), rng.uniform(0.05, 0.3)];
        let a = SampledBody::new(&bodies[0], steps[0]);
        let b = SampledBody::new(&bodies[1], steps[1]);
        if assert_cells_equal_brute_force(&a, &b, &format!("seed {seed:#x}")) > 0 {
            colliding_cases += 1;
        }
    }
    // The cases are not all clear of each other (nor all in contact).
    assert!(colliding_cases > random_cases() / 4, "{colliding_cases}");
}

fn inside_some_zone(zones: &[&Zone], si: f64, sj: f64) -> bool {
    zones
        .iter()
        .any(|z| z.on_robot.contains(si) && z.on_other.contains(sj))
}

/// Checks random real-valued configurations (far finer than the 5 cm sampling), biased
/// towards the zone edges where a miss would show: any overlap must lie in a zone.
#[test]
fn configurations_outside_every_zone_never_overlap() {
    let seed = 0x5eed_2026;
    let mut rng = Rng(seed);
    let mut near_edge_checks = 0;
    for (name, fleet) in all_scenarios() {
        let zones = compute_zones(&fleet, &ZoneConfig::default());
        for (i, robot) in fleet.robots.iter().enumerate() {
            let a = &robot.body;
            let others = (i + 1..fleet.robots.len())
                .map(Other::Robot)
                .chain((0..fleet.moving_obstacles.len()).map(Other::Obstacle));
            for other in others {
                let b = other_body(&fleet, other);
                let pair: Vec<&Zone> = zones
                    .zones
                    .iter()
                    .filter(|z| z.robot == i && z.other == other)
                    .collect();
                let (la, lb) = (a.path.length(), b.path.length());
                for n in 0..600 {
                    let (si, sj) = match (n % 3, pair.get(n % pair.len().max(1))) {
                        // just outside a zone edge on one side, anywhere across it on the other
                        (0, Some(z)) => {
                            near_edge_checks += 1;
                            let off = rng.uniform(1e-6, 0.03);
                            let sj = rng.uniform(z.on_other.start, z.on_other.end);
                            let si = if rng.next_u64().is_multiple_of(2) {
                                z.on_robot.start - off
                            } else {
                                z.on_robot.end + off
                            };
                            (si, sj)
                        }
                        (1, Some(z)) => {
                            near_edge_checks += 1;
                            let off = rng.uniform(1e-6, 0.03);
                            let si = rng.uniform(z.on_robot.start, z.on_robot.end);
                            let sj = if rng.next_u64().is_multiple_of(2) {
                                z.on_other.start - off
                            } else {
                                z.on_other.end + off
                            };
                            (si, sj)
                        }
                        _ => (rng.uniform(0.0, la), rng.uniform(0.0, lb)),
                    };
                    let (si, sj) = (si.clamp(0.0, la), sj.clamp(0.0, lb));
                    if inside_some_zone(&pair, si, sj) {
                        continue;
                    }
                    assert!(
                        !Footprint::overlaps(
                            &a.footprint,
                            &a.placement_at(si),
                            &b.footprint,
                            &b.placement_at(sj)
                        ),
                        "{name}: {} at s = {si} and {} at s = {sj} overlap outside every zone (seed {seed:#x})",
                        a.id,
                        b.id
                    );
                }
            }
        }
    }
    assert!(
        near_edge_checks > 10_000,
        "too few edge checks: {near_edge_checks}"
    );
}

/// Sweeps a dense 5 mm grid around every zone of two crossing scenarios.
#[test]
fn dense_grid_around_zones_finds_no_overlap_outside() {
    for name in ["cross8", "scc12"] {
        let fleet = scenario(name);
        let zones = compute_zones(&fleet, &ZoneConfig::default());
        for z in &zones.zones {
            let a = &fleet.robots[z.robot].body;
            let b = other_body(&fleet, z.other);
            let pair: Vec<&Zone> = zones
                .zones
                .iter()
                .filter(|o| o.robot == z.robot && o.other == z.other)
                .collect();
            let grid = |iv: &kinofleet_planner::zones::Interval, len: f64| {
                let (lo, hi) = ((iv.start - 0.3).max(0.0), (iv.end + 0.3).min(len));
                let n = ((hi - lo) / 0.005).ceil() as usize;
                (0..=n).map(move |k| lo + (hi - lo) * k as f64 / n as f64)
            };
            for si in grid(&z.on_robot, a.path.length()) {
                let pa = a.placement_at(si);
                for sj in grid(&z.on_other, b.path.length()) {
                    if !inside_some_zone(&pair, si, sj) {
                        assert!(
                            !Footprint::overlaps(
                                &a.footprint,
                                &pa,
                                &b.footprint,
                                &b.placement_at(sj)
                            ),
                            "{name}: {} s = {si}, {} s = {sj}",
                            a.id,
                            b.id
                        );
                    }
                }
            }
        }
    }
}

/// How steeply the staircase `set` climbs at its piece `z`: the largest change of a piece end
/// between `z` and a neighbouring piece per metre between their starts, on the axis the
/// staircase is cut along (the one where consecutive pieces start at different places).
fn local_slope(z: &Zone, set: &[Zone]) -> f64 {
    set.iter()
        .filter(|y| *y != z)
        .map(|y| {
            let d_robot = (y.on_robot.start - z.on_robot.start).abs();
            let d_other = (y.on_other.start - z.on_other.start).abs();
            let d_ends = (y.on_robot.end - z.on_robot.end)
                .abs()
                .max((y.on_other.end - z.on_other.end).abs())
                .max(d_robot.min(d_other));
            let along = d_robot.max(d_other);
            (along, d_ends / along.max(1e-9))
        })
        .filter(|(along, _)| *along < 1.5 * kinofleet_planner::zones::pieces::PIECE_LENGTH)
        .map(|(_, slope)| slope)
        .fold(1.0, f64::max)
}

/// Whether every corner of `z` lies within `delta` (in both arc lengths) of a zone of `set`.
fn within_of_union(z: &Zone, set: &[Zone], delta: f64) -> bool {
    let corners = [
        (z.on_robot.start, z.on_other.start),
        (z.on_robot.start, z.on_other.end),
        (z.on_robot.end, z.on_other.start),
        (z.on_robot.end, z.on_other.end),
    ];
    corners.iter().all(|&(x, y)| {
        set.iter().any(|p| {
            p.on_robot.start - delta <= x
                && x <= p.on_robot.end + delta
                && p.on_other.start - delta <= y
                && y <= p.on_other.end + delta
        })
    })
}

/// The same zones at steps h and h/2, every interval end moving by at most about one step, and
/// converging: every end of the h/2 zones is about as close to the h/4 zones as the h ends are.
#[test]
fn zones_are_stable_under_a_halved_step() {
    let mut moves: Vec<f64> = Vec::new();
    for (name, fleet) in all_scenarios() {
        let [coarse, fine, finest] = [0.05, 0.025, 0.0125].map(|step| {
            compute_zones(
                &fleet,
                &ZoneConfig {
                    step,
                    ..ZoneConfig::default()
                },
            )
        });
        assert_eq!(
            coarse.zones.len(),
            fine.zones.len(),
            "{name}: zone count changes with the step"
        );
        assert_eq!(
            fine.zones.len(),
            finest.zones.len(),
            "{name}: zone count changes with the step"
        );
        let piece_of_staircase =
            |z: &Zone| coarse.zones.iter().filter(|y| y.same_region(z)).count() > 1;
        for ((c, f), g) in coarse.zones.iter().zip(&fine.zones).zip(&finest.zones) {
            assert_eq!((c.robot, c.other), (f.robot, f.other), "{name}");
            let step = coarse.robot_steps[c.robot];
            if piece_of_staircase(c) {
                // A staircase is stable as the set it covers: every corner of either lies
                // within a step of the other, plus what its steps rise over the half cell a
                // cut can move along (the band's slope there, from the neighbouring pieces).
                let region = |set: &[Zone], z: &Zone| -> Vec<Zone> {
                    set.iter().filter(|y| y.same_region(z)).copied().collect()
                };
                let (cs, fs) = (region(&coarse.zones, c), region(&fine.zones, f));
                let slope = local_slope(c, &cs);
                let delta = (1.1 + 0.5 * slope) * step;
                assert!(
                    within_of_union(f, &cs, delta) && within_of_union(c, &fs, delta),
                    "{name}: staircase piece {c:?} -> {f:?} moves more than {delta} m"
                );
                continue;
            }
            let ends = |z: &Zone| {
                [
                    z.on_robot.start,
                    z.on_robot.end,
                    z.on_other.start,
                    z.on_other.end,
                ]
            };
            for ((x, y), z) in ends(c).into_iter().zip(ends(f)).zip(ends(g)) {
                moves.push((x - y).abs() / step);
                assert!(
                    (x - y).abs() <= 1.1 * step,
                    "{name}: zone end moves {x} -> {y}"
                );
                assert!(
                    (y - z).abs() <= (x - z).abs() + 0.5 * step,
                    "{name}: {} zone end does not converge: {x} -> {y} -> {z}",
                    fleet.robots[c.robot].body.id
                );
            }
        }
    }
    moves.sort_by(f64::total_cmp);
    let pct = |p: f64| moves[((moves.len() - 1) as f64 * p) as usize];
    println!(
        "zone-end move under a halved step, in coarse steps: median {:.2}, p90 {:.2}, p99 {:.2}, max {:.2} ({} ends)",
        pct(0.5),
        pct(0.9),
        pct(0.99),
        pct(1.0),
        moves.len()
    );
    assert!(
        pct(0.9) <= 1.0,
        "most zone ends must move by at most one step"
    );
}

#[test]
fn moving_obstacles_get_zones() {
    let fleet = scenario("obstacles4");
    assert!(!fleet.moving_obstacles.is_empty());
    let zones = compute_zones(&fleet, &ZoneConfig::default());
    assert!(
        zones
            .zones
            .iter()
            .any(|z| matches!(z.other, Other::Obstacle(_)))
    );
}

#[test]
fn parallel_lanes_far_apart_have_no_zone_and_a_head_on_pair_has_one() {
    let lane = |y: f64, theta: f64, x: f64, length: f64| {
        serde_json::json!({
            "id": format!("r{y}{x}"),
            "footprint": [[-0.2, -0.3], [0.8, -0.3], [0.8, 0.3], [-0.2, 0.3]],
            "limits": {"v_max": 1.0, "a_max": 0.5},
            "path": {"start": [x, y, theta], "segments": [{"line": length}]}
        })
    };
    let doc = |robots: Vec<serde_json::Value>| {
        serde_json::json!({"format": "kinofleet-scenario/1", "name": "lanes", "robots": robots})
            .to_string()
    };
    let apart = Fleet::from_json(&doc(vec![
        lane(0.0, 0.0, 0.0, 10.0),
        lane(1.0, 0.0, 0.0, 10.0),
    ]))
    .expect("valid");
    assert!(
        compute_zones(&apart, &ZoneConfig::default())
            .zones
            .is_empty()
    );
    // r0 drives x = 0..10, r1 drives x = 20..2 head-on through r0's goal.
    let head_on = Fleet::from_json(&doc(vec![
        lane(0.0, 0.0, 0.0, 10.0),
        lane(0.0, std::f64::consts::PI, 20.0, 18.0),
    ]))
    .expect("valid");
    let zones = compute_zones(&head_on, &ZoneConfig::default()).zones;
    assert_eq!(zones.len(), 1, "{zones:?}");
    let z = zones[0];
    // r1 parks with its footprint over x = 1.2..2.2, so r0 (front at s + 0.8) can first touch
    // it at s = 0.4; the inflated zone starts a little before that.
    assert!(z.on_robot.start <= 0.4 && z.on_robot.start > 0.3, "{z:?}");
    assert_eq!(z.on_robot.end, 10.0);
    assert_eq!(z.on_other.end, 18.0);
    // r1 can first touch r0 (parked at x = 10, front at 10.8) when its front (x = 20 - s - 0.8)
    // reaches 10.8, that is s = 8.4; the zone must start at or before that.
    assert!(z.on_other.start <= 8.4 && z.on_other.start > 8.0, "{z:?}");
}

/// A pair's regions, each as its pieces, in the order of their first piece's start on the
/// robot's path.
fn regions_by_pair(zones: &[Zone]) -> std::collections::BTreeMap<(usize, Other), Vec<Vec<Zone>>> {
    let mut pairs: std::collections::BTreeMap<(usize, Other), Vec<Vec<Zone>>> =
        std::collections::BTreeMap::new();
    for z in zones {
        let regions = pairs.entry((z.robot, z.other)).or_default();
        match regions.iter_mut().find(|r| r[0].same_region(z)) {
            Some(region) => region.push(*z),
            None => regions.push(vec![*z]),
        }
    }
    for regions in pairs.values_mut() {
        regions.sort_by(|a, b| {
            let start = |r: &[Zone]| r.iter().map(|z| z.on_robot.start).fold(f64::MAX, f64::min);
            start(a).total_cmp(&start(b))
        });
    }
    pairs
}

/// The zones `plan --refine` plans on (every climbing region cut, crossings too) keep their
/// regions under a halved step: the same pairs, the same regions per pair, and each region's
/// bounds (the box it would have) within a step. How a region is cut may change: a region whose
/// low end climbs while its top end stays within a cell of flat is a box at one step and a
/// staircase at the other (cross12 r09/r10: one box at 0.05 m, 13 pieces at 0.025 m, apart by
/// 0.19 m at one corner), and piece counts change by a sliver strip where a region starts just
/// below a multiple of the piece length (hub12 r00/r03: 5 pieces at 0.05 m, 6 at 0.025 m).
#[test]
fn refined_zones_keep_their_regions_under_a_halved_step() {
    for ((name, fleet), steps) in all_scenarios().into_iter().flat_map(|scenario| {
        [
            (scenario.clone(), [0.05, 0.025]),
            (scenario, [0.025, 0.0125]),
        ]
    }) {
        let [coarse, fine] = steps.map(|step| {
            compute_zones(
                &fleet,
                &ZoneConfig {
                    step,
                    split_fill: kinofleet_planner::schedule::REFINED_SPLIT_FILL,
                },
            )
        });
        let (cs, fs) = (regions_by_pair(&coarse.zones), regions_by_pair(&fine.zones));
        assert_eq!(
            cs.keys().collect::<Vec<_>>(),
            fs.keys().collect::<Vec<_>>(),
            "{name}: pairs with zones at {steps:?} m"
        );
        for (pair, c_regions) in &cs {
            let f_regions = &fs[pair];
            assert_eq!(
                c_regions.len(),
                f_regions.len(),
                "{name} {pair:?}: regions at {steps:?} m"
            );
            let step = coarse.robot_steps[pair.0];
            for (c, f) in c_regions.iter().zip(f_regions) {
                for (x, y) in region_bounds(c).into_iter().zip(region_bounds(f)) {
                    assert!(
                        (x - y).abs() <= 1.1 * step,
                        "{name} {pair:?}: a region's bound moves {x} -> {y} at {steps:?} m"
                    );
                }
            }
        }
    }
}

/// The bounds of a region's pieces: its start and end on the robot's path, then on the
/// other's.
fn region_bounds(pieces: &[Zone]) -> [f64; 4] {
    let fold = |f: fn(&Zone) -> f64, min: bool| {
        pieces.iter().map(f).fold(
            if min { f64::MAX } else { f64::MIN },
            if min { f64::min } else { f64::max },
        )
    };
    [
        fold(|z| z.on_robot.start, true),
        fold(|z| z.on_robot.end, false),
        fold(|z| z.on_other.start, true),
        fold(|z| z.on_other.end, false),
    ]
}
