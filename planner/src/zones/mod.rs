//! Collision zones (`planner/METHOD.md` section 1): for every pair of robots, and every robot with every
//! moving obstacle, the boxes in (s_i, s_j) that contain all colliding configurations.
//!
//! Pipeline: [`sampling`] places each body's inflated footprint at a uniform arc-length step
//! and groups the cells into straight runs and the rest; whole-path boxes, then the runs'
//! boxes prune pairs; two straight runs are solved exactly ([`straight`]), a quadtree with
//! parry's convex distance at its leaves decides the other blocks; [`regions`] groups
//! colliding sample pairs into connected regions, each bounded into one [`Zone`] or cut into a
//! staircase of them ([`pieces`]).
//!
//! When to use: [`compute_zones`] on a validated [`Fleet`]; [`crate::segments`] then cuts paths
//! at the zone ends.

pub mod pieces;
pub mod regions;
pub mod sampling;
pub mod straight;

use crate::parallel::map_on_threads;
use kinofleet_shared::Fleet;
use kinofleet_shared::geometry::sat_separation;
use regions::{CellRect, Region, RegionCells, connected_region_cells};
use sampling::{PlacedSamples, RangeMotion, SampledBody, aabbs_intersect, uniform_step};
use std::time::{Duration, Instant};

/// Default sampling step along each path, metres.
pub const DEFAULT_STEP: f64 = 0.05;

/// Settings of the zone computation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZoneConfig {
    /// Largest arc-length step between samples, metres.
    pub step: f64,
    /// A region is cut into a staircase of pieces only when their area is at most this
    /// fraction of its bounding box ([`pieces::staircase`]); 0 keeps every region one box.
    pub split_fill: f64,
}

impl Default for ZoneConfig {
    fn default() -> Self {
        ZoneConfig {
            step: DEFAULT_STEP,
            split_fill: pieces::SPLIT_FILL,
        }
    }
}

/// The second party of a zone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Other {
    /// Another robot, by index in [`Fleet::robots`] (always greater than the zone's robot).
    Robot(usize),
    /// A moving obstacle, by index in [`Fleet::moving_obstacles`].
    Obstacle(usize),
}

/// A closed arc-length interval `[start, end]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    /// Start, m.
    pub start: f64,
    /// End, m.
    pub end: f64,
}

impl Interval {
    /// Whether `s` lies in the interval.
    pub fn contains(&self, s: f64) -> bool {
        self.start <= s && s <= self.end
    }
}

/// A collision zone: while the robot is inside `on_robot`, the other may not be inside
/// `on_other` (and the other way round). One box of a region's [`pieces::staircase`]: the
/// zones of one pair with the same `region` are passed in one order (one decision).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Zone {
    /// Robot index.
    pub robot: usize,
    /// The other robot or obstacle.
    pub other: Other,
    /// Interval on the robot's path.
    pub on_robot: Interval,
    /// Interval on the other's path.
    pub on_other: Interval,
    /// Which connected collision region of the pair (robot, other) this zone is a piece of.
    pub region: u32,
}

impl Zone {
    /// Whether `other` is a piece of the same region (decided together).
    pub fn same_region(&self, other: &Zone) -> bool {
        (self.robot, self.other, self.region) == (other.robot, other.other, other.region)
    }
}

/// All zones of a fleet, with what it took to find them.
#[derive(Debug, Clone)]
pub struct ZoneSet {
    /// Zones, ordered by robot, then other, then position.
    pub zones: Vec<Zone>,
    /// Sample step used per robot (each at most the configured step).
    pub robot_steps: Vec<f64>,
    /// Sample step actually used per moving obstacle.
    pub obstacle_steps: Vec<f64>,
    /// Tests run: blocks of two runs, and quadtree nodes and single cells.
    pub narrow_tests: u64,
    /// Wall time of the computation.
    pub elapsed: Duration,
}

/// Computes every collision zone of `fleet`.
pub fn compute_zones(fleet: &Fleet, config: &ZoneConfig) -> ZoneSet {
    compute_zones_reusing(fleet, config, &|_, _| None, &[]).0
}

/// Like [`compute_zones`], but a pair whose zones `reuse(robot, other)` supplies is not
/// computed again, and robot `i` is sampled every `robot_steps[i]` metres from its start
/// where given ([`SampledBody::on_grid`]). Returns the zones and how many of them were
/// reused.
///
/// When to use: replanning, where pairs of unchanged robots keep their zones (cut to what
/// lies ahead) and only pairs involving a changed robot need the geometry.
pub fn compute_zones_reusing(
    fleet: &Fleet,
    config: &ZoneConfig,
    reuse: &dyn Fn(usize, Other) -> Option<Vec<Zone>>,
    robot_steps: &[f64],
) -> (ZoneSet, usize) {
    let started = Instant::now();
    let n = fleet.robots.len();
    let m = fleet.moving_obstacles.len();
    let mut reused: Vec<Zone> = Vec::new();
    let mut todo: Vec<(usize, Other)> = Vec::new();
    for i in 0..n {
        let others = (i + 1..n)
            .map(Other::Robot)
            .chain((0..m).map(Other::Obstacle));
        for other in others {
            match reuse(i, other) {
                Some(zones) => reused.extend(zones),
                None => todo.push((i, other)),
            }
        }
    }
    // Sample only the bodies of pairs that need computing.
    let mut robot_needed = vec![false; n];
    let mut obstacle_needed = vec![false; m];
    for (i, other) in &todo {
        robot_needed[*i] = true;
        match other {
            Other::Robot(j) => robot_needed[*j] = true,
            Other::Obstacle(k) => obstacle_needed[*k] = true,
        }
    }
    let threads = crate::parallel::cores();
    let robot_jobs: Vec<usize> = (0..n).collect();
    let robots: Vec<Option<SampledBody>> =
        map_on_threads(&robot_jobs, threads, PARALLEL_BODIES, |&i| {
            robot_needed[i].then(|| {
                let body = &fleet.robots[i].body;
                match robot_steps.get(i) {
                    Some(&step) => SampledBody::on_grid(body, step),
                    None => SampledBody::new(body, config.step),
                }
            })
        });
    let obstacles: Vec<Option<SampledBody>> = fleet
        .moving_obstacles
        .iter()
        .zip(&obstacle_needed)
        .map(|(o, needed)| needed.then(|| SampledBody::new(&o.body, config.step)))
        .collect();
    let reused_count = reused.len();
    let mut zones = reused;
    let (computed, narrow_tests) = zones_of_pairs(&todo, &robots, &obstacles, config, threads);
    zones.extend(computed);
    // A stable order (robot, other, position) whatever was reused.
    zones.sort_by(|x, y| {
        (x.robot, x.other)
            .cmp(&(y.robot, y.other))
            .then(x.on_robot.start.total_cmp(&y.on_robot.start))
            .then(x.on_other.start.total_cmp(&y.on_other.start))
    });
    // A body not sampled here (all its pairs reused) has the step it would have been sampled
    // at, so a later replan of it keeps its grid.
    let robot_step = |i: usize| {
        robots[i].as_ref().map(|b| b.step).unwrap_or_else(|| {
            robot_steps
                .get(i)
                .copied()
                .unwrap_or_else(|| uniform_step(fleet.robots[i].body.path.length(), config.step))
        })
    };
    let obstacle_step = |k: usize| {
        obstacles[k].as_ref().map_or_else(
            || uniform_step(fleet.moving_obstacles[k].body.path.length(), config.step),
            |b| b.step,
        )
    };
    (
        ZoneSet {
            zones,
            robot_steps: (0..robots.len()).map(robot_step).collect(),
            obstacle_steps: (0..obstacles.len()).map(obstacle_step).collect(),
            narrow_tests,
            elapsed: started.elapsed(),
        },
        reused_count,
    )
}

/// Fewest bodies worth sampling on a second core (a body of a bundled scenario takes well
/// under a millisecond, of a 1000-robot warehouse tens of milliseconds).
const PARALLEL_BODIES: usize = 16;

/// Fewest pairs worth a second core: below, starting threads costs more than it saves (a
/// replan's changed robot has a dozen pairs).
const PARALLEL_PAIRS: usize = 64;

/// The zones of every pair in `todo` (with the sampled bodies), in `todo`'s order, and the
/// quadtree nodes tested. Many pairs run on `threads` threads (the cores the machine has),
/// each taking the next pair when it is done with one (pairs differ in cost by orders of
/// magnitude).
fn zones_of_pairs(
    todo: &[(usize, Other)],
    robots: &[Option<SampledBody<'_>>],
    obstacles: &[Option<SampledBody<'_>>],
    config: &ZoneConfig,
    threads: usize,
) -> (Vec<Zone>, u64) {
    let pair = |&(i, other): &(usize, Other)| {
        let b = match other {
            Other::Robot(j) => robots[j].as_ref(),
            Other::Obstacle(k) => obstacles[k].as_ref(),
        };
        match (robots[i].as_ref(), b) {
            (Some(a), Some(b)) => zones_of_pair(i, other, a, b, config),
            _ => (Vec::new(), 0),
        }
    };
    let results = map_on_threads(todo, threads, PARALLEL_PAIRS, pair);
    let tests = results.iter().map(|(_, t)| t).sum();
    (results.into_iter().flat_map(|(z, _)| z).collect(), tests)
}

/// The zones of robot `i` with `other` (sampled as `a` and `b`), and the quadtree nodes
/// tested: each connected region of colliding cells split into rectangles.
fn zones_of_pair(
    i: usize,
    other: Other,
    a: &SampledBody<'_>,
    b: &SampledBody<'_>,
    config: &ZoneConfig,
) -> (Vec<Zone>, u64) {
    let (regions, tests) = pair_region_cells(a, b);
    let mut zones = Vec::new();
    for (region, cells) in regions.iter().enumerate() {
        let pieces = pieces::staircase(cells, a.step, b.step, config.split_fill);
        zones.extend(pieces.into_iter().map(|r| {
            let (sa, ea) = a.cell_span(r.a.0, r.a.1);
            let (sb, eb) = b.cell_span(r.b.0, r.b.1);
            Zone {
                robot: i,
                other,
                on_robot: Interval { start: sa, end: ea },
                on_other: Interval { start: sb, end: eb },
                region: region as u32,
            }
        }));
    }
    (zones, tests)
}

/// What one configuration-space quadtree node test proved.
enum NodeVerdict {
    /// No cell of the rectangle collides.
    Clear,
    /// Every cell of the rectangle collides.
    Contact,
    /// Undecided: split (or, for a single cell, ask parry).
    Unknown,
}

/// Tests the rectangle of samples `k0..=k1` of `a` against `l0..=l1` of `b`.
///
/// Cell test: `dist(H_k, H_l) <= sag_k + sag_l` (see [`sampling`]). Every hull point of the
/// range lies within `cell_reach` of the centre footprint, so the rectangle is clear when the
/// centre footprints are farther apart than both reaches plus the largest margins. Each sample
/// footprint lies within its sagitta of its own hull, so the rectangle is in contact when the
/// centre footprints penetrate by more than both sample reaches. Bounding circles and
/// inscribed disks decide many nodes before the separating-axis test.
fn node_verdict(
    a: &SampledBody<'_>,
    ra: &RangeMotion,
    b: &SampledBody<'_>,
    rb: &RangeMotion,
    scratch: &mut [PlacedSamples; 2],
) -> NodeVerdict {
    let (fa, fb) = (&a.body.footprint, &b.body.footprint);
    let clear_margin = ra.cell_reach + rb.cell_reach + a.max_sag + b.max_sag;
    let contact_margin = -(ra.sample_reach + rb.sample_reach);
    let (ca, cb) = (a.centre(ra.centre), b.centre(rb.centre));
    let (dx, dy) = (ca[0] - cb[0], ca[1] - cb[1]);
    let centre_distance = (dx * dx + dy * dy).sqrt();
    if centre_distance - fa.outer_radius() - fb.outer_radius() > clear_margin {
        return NodeVerdict::Clear;
    }
    if centre_distance - fa.inner_radius() - fb.inner_radius() <= contact_margin {
        return NodeVerdict::Contact;
    }
    let [scratch_a, scratch_b] = scratch;
    let sep = sat_separation(
        &a.faces_at(ra.centre, scratch_a),
        &b.faces_at(rb.centre, scratch_b),
    );
    if sep > clear_margin {
        NodeVerdict::Clear
    } else if sep <= contact_margin {
        NodeVerdict::Contact
    } else {
        NodeVerdict::Unknown
    }
}

/// Connected colliding regions of two sampled bodies with their colliding rectangles, and the
/// tests it ran.
///
/// The cells of each body come in runs ([`SampledBody::runs`]); each pair of runs whose boxes
/// meet is one block of configuration space. A block of two straight runs is solved exactly
/// ([`straight`]). Any other block goes to a quadtree: a node is a rectangle of cells (a
/// sample range on each body); `node_verdict` proves the whole rectangle clear or the whole
/// rectangle in contact, or the node is split on both sides, and an undecided single cell
/// gets parry's exact distance. Every proof is exact, so the result equals testing every
/// cell (`pair_cells_equal_brute_force_on_every_cell` checks it).
pub fn pair_region_cells(a: &SampledBody<'_>, b: &SampledBody<'_>) -> (Vec<RegionCells>, u64) {
    let (colliding, tests) = colliding_cells(a, b);
    (connected_region_cells(colliding), tests)
}

/// Every colliding cell of two sampled bodies as disjoint rectangles, and the tests it ran
/// (see [`pair_region_cells`]): the runs of cells are paired, pairs of straight runs are solved
/// exactly ([`straight`]), and the quadtree takes the others.
fn colliding_cells(a: &SampledBody<'_>, b: &SampledBody<'_>) -> (Vec<CellRect>, u64) {
    let mut colliding = Vec::new();
    let mut tests = 0;
    if !aabbs_intersect(&a.aabb, &b.aabb) {
        return (colliding, tests);
    }
    for ra in &a.runs {
        for rb in &b.runs {
            if !aabbs_intersect(&ra.aabb, &rb.aabb) {
                continue;
            }
            tests += 1;
            let block = Region {
                a: (ra.first, ra.last),
                b: (rb.first, rb.last),
            };
            match (&ra.straight, &rb.straight) {
                (Some(la), Some(lb)) => {
                    straight::colliding_rows(a, ra, la, b, rb, lb, &mut colliding);
                }
                _ => tests += quadtree_cells(a, b, block, &mut colliding),
            }
        }
    }
    (colliding, tests)
}

/// Appends the colliding cells of the rectangle `root` to `colliding` by a quadtree (see
/// [`pair_region_cells`]); returns the nodes it tested.
fn quadtree_cells(
    a: &SampledBody<'_>,
    b: &SampledBody<'_>,
    root: Region,
    colliding: &mut Vec<CellRect>,
) -> u64 {
    let mut tests = 0;
    let mut stack = vec![root];
    let mut scratch = [PlacedSamples::default(), PlacedSamples::default()];
    while let Some(node) = stack.pop() {
        let ((k0, k1), (l0, l1)) = (node.a, node.b);
        tests += 1;
        let (ra, rb) = (a.range_motion(k0, k1), b.range_motion(l0, l1));
        match node_verdict(a, &ra, b, &rb, &mut scratch) {
            NodeVerdict::Clear => {}
            NodeVerdict::Contact => colliding.push(node),
            NodeVerdict::Unknown if k0 == k1 && l0 == l1 => {
                if a.cells_may_collide(k0, b, l0) {
                    colliding.push(node);
                }
            }
            NodeVerdict::Unknown => {
                let halves = |(first, last): (usize, usize)| {
                    let mid = (first + last) / 2;
                    if first == last {
                        [Some((first, last)), None]
                    } else {
                        [Some((first, mid)), Some((mid + 1, last))]
                    }
                };
                for ha in halves(node.a).into_iter().flatten() {
                    for hb in halves(node.b).into_iter().flatten() {
                        stack.push(Region { a: ha, b: hb });
                    }
                }
            }
        }
    }
    tests
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pairs shared out between threads give exactly the zones, in the order, and the
    /// node count of one thread doing them all (warehouse24: 276 pairs of L-routes).
    #[test]
    fn zones_computed_on_several_threads_are_those_of_one() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/scenarios/warehouse24.json");
        let fleet = Fleet::load(path).expect("bundled scenario");
        let config = ZoneConfig::default();
        let robots: Vec<Option<SampledBody>> = fleet
            .robots
            .iter()
            .map(|r| Some(SampledBody::new(&r.body, config.step)))
            .collect();
        let n = robots.len();
        let todo: Vec<(usize, Other)> = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, Other::Robot(j))))
            .collect();
        assert!(todo.len() >= PARALLEL_PAIRS);
        let (one, one_tests) = zones_of_pairs(&todo, &robots, &[], &config, 1);
        assert!(!one.is_empty());
        for threads in [2, 3, 8] {
            let (many, many_tests) = zones_of_pairs(&todo, &robots, &[], &config, threads);
            assert_eq!(many, one, "{threads} threads");
            assert_eq!(many_tests, one_tests, "{threads} threads");
        }
    }
}
