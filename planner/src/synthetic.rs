//! Synthetic scenarios for benchmarks and scaling tests.
//!
//! When to use: measuring how the planner scales past the bundled scenarios. The fleets are
//! deterministic for a given seed.

use kinofleet_shared::document::{
    LimitsSpec, PathPrimitive, PathSpec, RobotSpec, SCENARIO_FORMAT, ScenarioDoc,
};
use std::f64::consts::{PI, TAU};

/// `n` robots crossing a disc: robot `i` starts on the rim at angle `2 pi i / n` and drives a
/// straight chord to a rim point roughly opposite, offset at random so chords cross at many
/// angles instead of all through the centre. Starts and goals interleave on the rim, so no two
/// rest poses overlap. The disc grows with `n` to keep rim spacing at 1.5 m or more.
pub fn crossing_fleet(n: usize, seed: u64) -> ScenarioDoc {
    let radius = (1.5 * 2.0 * n as f64 / TAU).max(12.0);
    let mut rng = Lcg(seed);
    let mut next = move || rng.next();
    // Goal slots sit half-way between start slots. Start from "straight across" and swap the
    // goals of random robots less than a quarter turn apart: still one goal per robot, each
    // within a quarter turn of the opposite side.
    let half = n / 2;
    let mut goal_slot: Vec<usize> = (0..n).map(|i| (i + half) % n).collect();
    let reach = (n / 4).max(1);
    for _ in 0..n {
        let i = ((next() * n as f64) as usize).min(n - 1);
        let k = (i + 1 + ((next() * reach as f64) as usize).min(reach - 1)) % n;
        goal_slot.swap(i, k);
    }
    let robots = (0..n)
        .map(|i| {
            let from = TAU * i as f64 / n as f64;
            let to = TAU * (goal_slot[i] as f64 + 0.5) / n as f64;
            let (x0, y0) = (radius * from.cos(), radius * from.sin());
            let (x1, y1) = (radius * to.cos(), radius * to.sin());
            let heading = (y1 - y0).atan2(x1 - x0);
            let length = (x1 - x0).hypot(y1 - y0);
            agv(
                format!("s{i:03}"),
                PathSpec {
                    start: Some([x0, y0, heading]),
                    segments: Some(vec![PathPrimitive::Line(length.max(PI))]),
                    ..PathSpec::default()
                },
            )
        })
        .collect();
    fleet_doc(format!("crossing{n}"), robots)
}

/// Radius of [`hub_fleet`]'s disc, m.
pub const HUB_RADIUS: f64 = 10.0;

/// `n` robots through one hub, the pattern of the bundled hub12 and hub16: robot `i` starts on
/// the rim of a disc of [`HUB_RADIUS`] at angle `pi i / n` and drives the diameter through the
/// centre to the opposite rim point, so headings are `180 / n` degrees apart and every pair
/// crosses at the centre. Coordinates are rounded to 1e-6 as in the bundled files.
///
/// When to use: the family of the hardest bundled scenarios for the order search and the
/// bound (one shared centre, long zones between neighbouring headings); it has no random
/// choice, so it takes no seed.
pub fn hub_fleet(n: usize) -> ScenarioDoc {
    let rounded = |x: f64| (x * 1e6).round() / 1e6;
    let robots = (0..n)
        .map(|i| {
            let angle = PI * i as f64 / n as f64;
            agv(
                format!("h{i:02}"),
                PathSpec {
                    start: Some([
                        rounded(HUB_RADIUS * angle.cos()),
                        rounded(HUB_RADIUS * angle.sin()),
                        rounded(angle + PI),
                    ]),
                    segments: Some(vec![PathPrimitive::Line(2.0 * HUB_RADIUS)]),
                    ..PathSpec::default()
                },
            )
        })
        .collect();
    fleet_doc(format!("hub{n}"), robots)
}

/// The synthetic fleets' robot: the bundled scenarios' 1.0 x 0.6 m footprint (the reference
/// point 0.2 m from its back), 1 m/s, 0.5 m/s^2.
fn agv(id: String, path: PathSpec) -> RobotSpec {
    RobotSpec {
        id,
        footprint: vec![[-0.2, -0.3], [0.8, -0.3], [0.8, 0.3], [-0.2, 0.3]],
        limits: Some(LimitsSpec {
            v_max: 1.0,
            a_max: 0.5,
            d_max: None,
        }),
        car: None,
        path,
    }
}

/// Aisle spacing of [`warehouse_fleet`]'s grid, m.
pub const AISLE_SPACING: f64 = 2.5;

/// `n` AGVs on an aisle grid, the pattern of the bundled warehouse24 and warehouse60: aisles
/// every [`AISLE_SPACING`] both ways; each robot starts on the bottom or the left edge at the
/// end of an aisle, drives it to a crossing aisle, turns (an SCC turn: curvature at most 0.6,
/// its rate at most 0.3) and leaves on the right or the top edge. Every start and every goal
/// is a different aisle end, so no two rest poses collide. The grid grows with `n` so there is
/// an aisle end per robot on each side.
///
/// When to use: scaling the planner past the bundled warehouses (`kinofleet-planner
/// synthetic warehouse`); deterministic for a seed.
pub fn warehouse_fleet(n: usize, seed: u64) -> ScenarioDoc {
    // Aisles at k * spacing for |k| <= half; 2 half + 1 aisles per direction, two edges.
    let half = n.div_ceil(4).max(2) as i64;
    let edge = half as f64 * AISLE_SPACING + 4.0;
    let mut rng = Lcg(seed);
    let aisles: Vec<f64> = (-half..=half).map(|k| k as f64 * AISLE_SPACING).collect();
    let shuffled = |rng: &mut Lcg| {
        let mut v = aisles.clone();
        for i in (1..v.len()).rev() {
            v.swap(i, rng.below(i + 1));
        }
        v
    };
    // Robots from the bottom take vertical aisles and leave on the right along horizontal
    // ones; robots from the left the other way round.
    let (from_bottom, to_right) = (shuffled(&mut rng), shuffled(&mut rng));
    let (from_left, to_top) = (shuffled(&mut rng), shuffled(&mut rng));
    let robots = (0..n)
        .map(|i| {
            let k = i / 2;
            let waypoints = if i % 2 == 0 {
                let (x, y) = (from_bottom[k], to_right[k]);
                vec![[x, -edge], [x, y], [edge, y]]
            } else {
                let (y, x) = (from_left[k], to_top[k]);
                vec![[-edge, y], [x, y], [x, edge]]
            };
            agv(
                format!("agv{i:03}"),
                PathSpec {
                    waypoints: Some(waypoints),
                    kappa_max: Some(0.6),
                    sigma_max: Some(0.3),
                    ..PathSpec::default()
                },
            )
        })
        .collect();
    fleet_doc(format!("warehouse{n}"), robots)
}

/// A small deterministic generator (64-bit LCG, top bits).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn below(&mut self, n: usize) -> usize {
        ((self.next() * n as f64) as usize).min(n - 1)
    }
}

/// The shape of a sideways detour: turn out by `angle`, back to parallel, `straight` metres
/// alongside, turn in and back onto the path (the mirror image). Turns peak at curvature
/// `1 / radius`; with `clothoid > 0` each turn is an SCC turn (a clothoid of that length up to
/// the peak, an arc, a clothoid back to zero; shorter clothoids and no arc when the turn is
/// small), so the detour is curvature-continuous for car-like robots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetourShape {
    /// Heading change of each turn, rad (sign: side).
    pub angle: f64,
    /// Radius at the turns' peak curvature, m.
    pub radius: f64,
    /// Length alongside, m.
    pub straight: f64,
    /// Clothoid length of each SCC turn, m (0: plain arcs).
    pub clothoid: f64,
}

impl DetourShape {
    /// The demos' detour for `robot`: 1 m radius arcs and 1 m alongside for a differential
    /// drive; for a car-like robot SCC turns whose peak curvature stays within its limit.
    pub fn for_robot(robot: &kinofleet_shared::fleet::Robot, angle: f64) -> DetourShape {
        match robot.dynamics.max_curvature {
            None => DetourShape {
                angle,
                radius: 1.0,
                straight: 1.0,
                clothoid: 0.0,
            },
            Some(kappa_max) => {
                let radius = (1.25 / kappa_max).max(1.0);
                DetourShape {
                    angle,
                    radius,
                    straight: 1.0,
                    clothoid: radius,
                }
            }
        }
    }

    /// One turn by `theta`.
    fn turn(&self, theta: f64) -> Vec<PathPrimitive> {
        if self.clothoid <= 0.0 {
            return vec![PathPrimitive::Arc {
                radius: self.radius,
                angle: theta,
            }];
        }
        let kappa = theta.signum() / self.radius;
        // Each clothoid turns by kappa * length / 2.
        let clothoid = self.clothoid.min(theta.abs() * self.radius);
        let arc = theta - kappa * clothoid;
        let mut turn = vec![PathPrimitive::Clothoid {
            length: clothoid,
            k0: 0.0,
            k1: kappa,
        }];
        if arc.abs() > 1e-12 {
            turn.push(PathPrimitive::Arc {
                radius: self.radius,
                angle: arc,
            });
        }
        turn.push(PathPrimitive::Clothoid {
            length: clothoid,
            k0: kappa,
            k1: 0.0,
        });
        turn
    }

    /// The detour's pieces, out and back.
    fn primitives(&self) -> Vec<PathPrimitive> {
        let mut out = self.turn(self.angle);
        out.extend(self.turn(-self.angle));
        if self.straight > 0.0 {
            out.push(PathPrimitive::Line(self.straight));
        }
        out.extend(self.turn(-self.angle));
        out.extend(self.turn(self.angle));
        out
    }
}

/// A re-route for replanning demos and tests: `path` from arc length `s_from` (so it passes
/// through wherever the robot is at the switch), after `ahead` metres the sideways detour
/// `shape`, then the rest of `path` to its goal. With `shape.angle = 0` it is just the rest
/// of `path`. `None` for pose paths (no primitive form), when nothing of the path lies ahead,
/// or when the path is not straight where the detour goes.
pub fn detour_path(
    path: &kinofleet_shared::path::Path,
    s_from: f64,
    ahead: f64,
    shape: &DetourShape,
) -> Option<PathSpec> {
    use kinofleet_shared::path::{Path, PieceSpec, Pose};
    let primitives = |pieces: Vec<PieceSpec>| -> Option<Vec<PathPrimitive>> {
        pieces
            .into_iter()
            .map(|piece| match piece {
                PieceSpec::Line { length, .. } => Some(PathPrimitive::Line(length)),
                PieceSpec::Arc { kappa, length, .. } if kappa != 0.0 => Some(PathPrimitive::Arc {
                    radius: 1.0 / kappa.abs(),
                    angle: kappa * length,
                }),
                PieceSpec::Arc { length, .. } => Some(PathPrimitive::Line(length)),
                PieceSpec::Clothoid { k0, k1, length, .. } => {
                    Some(PathPrimitive::Clothoid { length, k0, k1 })
                }
                PieceSpec::PoseLerp { .. } => None,
            })
            .collect()
    };
    let tail = Path::from_pieces(&path.split_at(s_from).1).ok()?;
    let start = tail.pose_at(0.0);
    if shape.angle == 0.0 {
        return Some(primitive_path(start, primitives(tail.to_pieces())?));
    }
    // How far along the old path the detour reaches (it ends back on the line, parallel).
    let detour = shape.primitives();
    let alone = Path::from_spec(&primitive_path(Pose::new(0.0, 0.0, 0.0), detour.clone())).ok()?;
    let span = alone.pose_at(alone.length()).x;
    if !(ahead + span < tail.length()) || tail.max_abs_curvature(ahead, ahead + span) > 0.0 {
        return None;
    }
    let (lead, _) = tail.split_at(ahead);
    let (_, rest) = tail.split_at(ahead + span);
    let mut segments = primitives(lead)?;
    segments.extend(detour);
    segments.extend(primitives(rest)?);
    Some(primitive_path(start, segments))
}

fn primitive_path(start: kinofleet_shared::path::Pose, segments: Vec<PathPrimitive>) -> PathSpec {
    PathSpec {
        start: Some([start.x, start.y, start.theta]),
        segments: Some(segments),
        poses: None,
        waypoints: None,
        kappa_max: None,
        sigma_max: None,
    }
}

/// A scenario of `robots` alone (no obstacles), named `name`.
fn fleet_doc(name: String, robots: Vec<RobotSpec>) -> ScenarioDoc {
    ScenarioDoc {
        format: SCENARIO_FORMAT.to_string(),
        name,
        robots,
        moving_obstacles: Vec::new(),
        static_obstacles: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kinofleet_shared::Fleet;

    #[test]
    fn warehouse_fleets_are_valid_l_routes_between_distinct_aisle_ends() {
        for n in [1, 7, 24, 100, 250] {
            let doc = warehouse_fleet(n, 3);
            assert_eq!(doc.robots.len(), n);
            let fleet = Fleet::from_scenario(&doc).unwrap_or_else(|e| panic!("{n}: {e}"));
            let ends = |at_end: bool| -> Vec<(i64, i64)> {
                fleet
                    .robots
                    .iter()
                    .map(|r| {
                        let p = &r.body.path;
                        let pose = p.pose_at(if at_end { p.length() } else { 0.0 });
                        (
                            (pose.x * 100.0).round() as i64,
                            (pose.y * 100.0).round() as i64,
                        )
                    })
                    .collect()
            };
            for at_end in [false, true] {
                let mut e = ends(at_end);
                e.sort_unstable();
                e.dedup();
                assert_eq!(e.len(), n, "{n} robots: shared rest poses");
            }
        }
    }

    /// The bundled warehouse100 is this generator's output (`kinofleet-planner synthetic
    /// warehouse --robots 100 --seed 1`), so anyone can make larger ones the same way.
    #[test]
    fn the_bundled_warehouse100_is_the_generators() {
        assert_eq!(bundled("warehouse100"), warehouse_fleet(100, 1));
    }

    /// The bundled scenario `name` (`tests/scenarios/<name>.json`) as a document.
    fn bundled(name: &str) -> ScenarioDoc {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(format!("../tests/scenarios/{name}.json"));
        serde_json::from_str(&std::fs::read_to_string(path).expect("bundled")).expect("json")
    }

    /// The bundled hub12 and hub16 are this generator's output (`kinofleet-planner synthetic
    /// hub --robots 16`), so the larger hubs the README measures are the same family.
    #[test]
    fn the_bundled_hubs_are_the_generators() {
        for n in [12, 16] {
            assert_eq!(bundled(&format!("hub{n}")), hub_fleet(n), "hub{n}");
        }
    }

    #[test]
    fn detours_rejoin_the_path_and_scc_detours_are_curvature_continuous() {
        for name in ["cross12", "scc12"] {
            let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenarios");
            let fleet = Fleet::load(dir.join(format!("{name}.json"))).expect("bundled");
            let mut made = 0;
            for robot in &fleet.robots {
                let shape = DetourShape::for_robot(robot, 0.3);
                let Some(spec) = (0..40)
                    .find_map(|k| detour_path(&robot.body.path, 1.0, 2.0 + 0.5 * k as f64, &shape))
                else {
                    continue;
                };
                let detour = kinofleet_shared::path::Path::from_spec(&spec).expect("valid path");
                // It ends where the robot's path ends, with the same heading.
                let (end, goal) = (
                    detour.pose_at(detour.length()),
                    robot.body.path.pose_at(robot.body.path.length()),
                );
                assert!(
                    (end.x - goal.x).hypot(end.y - goal.y) < 1e-6,
                    "{name} {}",
                    robot.body.id
                );
                assert!(kinofleet_shared::path::wrap_angle(end.theta - goal.theta).abs() < 1e-6);
                // Longer than the rest of the old path: it does leave it.
                assert!(detour.length() > robot.body.path.length() - 1.0 + 1e-3);
                if let Some(bound) = robot.dynamics.max_curvature {
                    let mut s = 0.0;
                    let mut last = detour.curvature_at(0.0);
                    while s < detour.length() {
                        let k = detour.curvature_at(s);
                        assert!(
                            k.abs() <= bound + 1e-9,
                            "{name}: curvature {k} above {bound}"
                        );
                        assert!((k - last).abs() < 0.02, "{name}: curvature jumps at {s}");
                        last = k;
                        s += 0.005;
                    }
                }
                made += 1;
            }
            assert!(made >= 6, "{name}: only {made} detours");
        }
    }

    #[test]
    fn synthetic_fleets_are_valid_scenarios() {
        for n in [2, 12, 50, 100] {
            let doc = crossing_fleet(n, 7);
            let fleet = Fleet::from_scenario(&doc).unwrap_or_else(|e| panic!("n = {n}: {e}"));
            assert_eq!(fleet.robots.len(), n);
        }
    }
}
