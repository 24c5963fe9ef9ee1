//! The coordination MILPs of method.md section 3: one time variable per segment boundary, one
//! binary per collision zone, minimise the makespan.
//!
//! - [`CoordinationProblem::new`] builds the problem for a [`TimingModel`] from the zones and
//!   segments: per-segment traversal-time windows, robot-robot zones as disjunctions, and zones
//!   with moving obstacles as disjunctions against the obstacle's fixed occupancy window.
//! - [`heuristic`] finds a feasible schedule fast (robots released one by one in a priority
//!   order); its makespan is the horizon from which every big-M is derived, and it is the MIP
//!   start.
//! - [`CoordinationProblem::solve`] runs the MILP ([`CoordinationProblem::solve_keeping`] with
//!   some zones' order fixed); [`CoordinationProblem::compact`] re-times a fixed crossing order
//!   so every robot moves as early as it can within a makespan.
//! - [`precedence`] times a fixed order without a solver (longest paths in the precedence
//!   graph; `compact` uses it) and searches orders by branch and bound and local search
//!   (replanning's order search).
//! - [`lp`] is the solver-neutral program and its good_lp backends.

pub mod heuristic;
pub mod lp;
pub mod precedence;

use crate::segments::{ForcedOrder, SegmentRange, Segmentation};
use crate::timing::{
    Limits, MaxTime, ceiling_time, max_boundary_speeds, min_time, traversal_times,
};
use crate::zones::Other;
use kinofleet_shared::Fleet;
use lp::{Program, ProgramSolution, SolveError, SolveSettings, SolveStatus, Var};
use std::collections::HashMap;
use std::time::Duration;

/// Traversal-time model of the segments.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimingModel {
    /// Boundary speeds fixed at their largest feasible values; bounds from the double
    /// integrator. Its optimum is realisable with continuous velocity (the upper bound).
    Setpoint,
    /// Infinite acceleration: `S / v_max`, no upper limit.
    Instantaneous,
    /// The paper's improved instantaneous model: `S / v_max` plus `v_max / 2a` on the first and
    /// `v_max / 2d` on the last segment. On a first or last segment shorter than the
    /// acceleration distance the added term would overstate the true minimum, so there it is
    /// capped at the exact rest-to-rest (or rest-to-cruise) time; the bound stays valid.
    Improved,
    /// The single-robot speed ceiling `min(v_max, sqrt(2 a s), sqrt(2 d (L - s)))` integrated
    /// over each segment: a valid lower bound at least as tight as [`TimingModel::Improved`].
    Ceiling,
}

impl TimingModel {
    /// Name as shown to users.
    pub fn name(self) -> &'static str {
        match self {
            TimingModel::Setpoint => "setpoint",
            TimingModel::Instantaneous => "instantaneous",
            TimingModel::Improved => "improved",
            TimingModel::Ceiling => "ceiling",
        }
    }
}

/// Traversal-time window of one segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentWindow {
    /// Shortest traversal time, s.
    pub min: f64,
    /// Longest traversal time, s (`None`: unbounded, the robot can wait inside).
    pub max: Option<f64>,
}

/// One robot's segment windows.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotTiming {
    /// Per segment, its window.
    pub segments: Vec<SegmentWindow>,
}

impl RobotTiming {
    /// Shortest time from departure to boundary `k`.
    pub fn head(&self, k: usize) -> f64 {
        self.segments[..k].iter().map(|w| w.min).sum()
    }

    /// Shortest time from boundary `k` to arrival.
    pub fn tail(&self, k: usize) -> f64 {
        self.segments[k..].iter().map(|w| w.min).sum()
    }

    /// Number of boundaries (segments + 1).
    pub fn boundaries(&self) -> usize {
        self.segments.len() + 1
    }
}

/// A zone between robots `a` and `b` (a < b).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairZone {
    /// Index in the zone set.
    pub zone: usize,
    /// First robot.
    pub a: usize,
    /// Its segments inside the zone.
    pub on_a: SegmentRange,
    /// Second robot.
    pub b: usize,
    /// Its segments inside the zone.
    pub on_b: SegmentRange,
    /// Start/goal rule.
    pub order: ForcedOrder,
}

/// A zone between a robot and a moving obstacle, whose occupancy window is fixed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleZone {
    /// Index in the zone set.
    pub zone: usize,
    /// The robot.
    pub robot: usize,
    /// The obstacle (index in the fleet's moving obstacles).
    pub obstacle: usize,
    /// Robot segments inside the zone.
    pub on_robot: SegmentRange,
    /// When the obstacle enters its interval of the zone, s (0 if it starts inside).
    pub enters: f64,
    /// When it leaves it, s (infinite if it ends inside).
    pub leaves: f64,
    /// Start/goal rule (the obstacle counts as the zone's other party).
    pub order: ForcedOrder,
}

/// Who passes a zone first, for every zone.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Order {
    /// Per pair zone: whether robot `a` leaves before `b` enters.
    pub a_first: Vec<bool>,
    /// Per obstacle zone: whether the robot leaves before the obstacle enters.
    pub robot_first: Vec<bool>,
}

/// A crossing order for some zones, the others left to the MILP (`None`).
///
/// When to use: replanning keeps the running schedule's order for pairs of unchanged robots
/// and lets the MILP choose only where a changed robot is involved
/// ([`CoordinationProblem::solve_keeping`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PartialOrder {
    /// Per pair zone: whether robot `a` leaves before `b` enters, or free.
    pub a_first: Vec<Option<bool>>,
    /// Per obstacle zone: whether the robot leaves before the obstacle enters, or free.
    pub robot_first: Vec<Option<bool>>,
}

impl PartialOrder {
    /// Every zone fixed as in `order`.
    pub fn all(order: &Order) -> PartialOrder {
        PartialOrder {
            a_first: order.a_first.iter().copied().map(Some).collect(),
            robot_first: order.robot_first.iter().copied().map(Some).collect(),
        }
    }

    /// Every zone of `problem` left free (the whole order problem).
    pub fn open(problem: &CoordinationProblem) -> PartialOrder {
        PartialOrder {
            a_first: vec![None; problem.pairs.len()],
            robot_first: vec![None; problem.obstacles.len()],
        }
    }

    /// Number of zones left free.
    pub fn free_count(&self) -> usize {
        self.a_first
            .iter()
            .chain(&self.robot_first)
            .filter(|o| o.is_none())
            .count()
    }
}

/// Boundary times of every robot, with the crossing order they realise.
#[derive(Debug, Clone, PartialEq)]
pub struct Assignment {
    /// `times[i][k]`: when robot `i` reaches boundary `k` (0 = departure, last = arrival).
    pub times: Vec<Vec<f64>>,
    /// Crossing order.
    pub order: Order,
}

impl Assignment {
    /// Largest arrival time.
    pub fn makespan(&self) -> f64 {
        self.times
            .iter()
            .map(|t| t[t.len() - 1])
            .fold(0.0, f64::max)
    }
}

/// Why a coordination problem cannot be built or has no solution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProblemError {
    /// A zone holds one robot's start and the other's start (or both goals, or one's start and
    /// its own goal): the start/goal rules contradict each other.
    #[error("robots {a:?} and {b:?} cannot pass each other: a collision zone holds {reason}")]
    Contradictory {
        /// First body.
        a: String,
        /// Second body.
        b: String,
        /// Which rest poses the zone holds.
        reason: &'static str,
    },
    /// A robot moving at its start speed cannot stop before the end of its path.
    #[error("robot {robot:?} moving at {speed:.3} m/s cannot stop within its {length:.3} m path")]
    CannotStop {
        /// Robot id.
        robot: String,
        /// Its start speed, m/s.
        speed: f64,
        /// Its path length, m.
        length: f64,
    },
    /// The start/goal rules order robots in a cycle.
    #[error("the start/goal rules order robots in a cycle: {}", cycle.join(" -> "))]
    OrderCycle {
        /// Robot ids along the cycle.
        cycle: Vec<String>,
    },
}

/// Robots whose pairwise zones all contain one core interval on each robot. Their core
/// passages exclude each other in time, like jobs on one machine: if `i` leaves the zone with
/// `j` before `j` enters it, `i` has left its core before `j` reaches its core. This gives
/// valid cuts the big-M relaxation lacks (see [`CoordinationProblem::solve`]).
#[derive(Debug, Clone, PartialEq)]
pub struct CoreClique {
    /// Members: robot and the segments of its core.
    pub members: Vec<(usize, SegmentRange)>,
    /// For members `x < y` (positions in `members`): the pair zone whose box holds both cores.
    pub zone_of: Vec<Vec<Option<usize>>>,
}

/// A coordination problem: segment windows, zones, and (for the setpoint model) the boundary
/// speeds the profiles must meet.
#[derive(Debug, Clone)]
pub struct CoordinationProblem {
    /// The timing model.
    pub model: TimingModel,
    /// Per robot, its segment windows.
    pub robots: Vec<RobotTiming>,
    /// Per robot, its boundary speeds (setpoint model only).
    pub speeds: Option<Vec<Vec<f64>>>,
    /// Robot-robot zones.
    pub pairs: Vec<PairZone>,
    /// Robot-obstacle zones.
    pub obstacles: Vec<ObstacleZone>,
    /// Core cliques found among the pair zones (at least three robots each).
    pub cliques: Vec<CoreClique>,
}

/// Segment time of the paper's improved model, kept valid on short first/last segments.
fn improved_time(length: f64, first: bool, last: bool, l: &Limits) -> f64 {
    let v = l.v_max;
    let paper = length / v
        + if first { v / (2.0 * l.a_max) } else { 0.0 }
        + if last { v / (2.0 * l.d_max) } else { 0.0 };
    let need = if first { v * v / (2.0 * l.a_max) } else { 0.0 }
        + if last { v * v / (2.0 * l.d_max) } else { 0.0 };
    if length >= need {
        return paper;
    }
    // Shorter than the ramps: the exact fastest motion with the same end conditions (ends at
    // rest where the segment is first/last, otherwise free up to v_max) is a lower bound.
    let v0 = 0.0;
    let v1_free = if last {
        0.0
    } else {
        (2.0 * l.a_max * length).sqrt().min(v)
    };
    match (first, last) {
        (true, true) => min_time(length, 0.0, 0.0, l).unwrap_or(paper),
        (true, false) => min_time(length, v0, v1_free, l).unwrap_or(paper),
        (false, true) => {
            min_time(length, (2.0 * l.d_max * length).sqrt().min(v), 0.0, l).unwrap_or(paper)
        }
        (false, false) => paper,
    }
}

/// How the problem's objective is set.
#[derive(Debug, Clone, Copy)]
enum Objective {
    /// Minimise the makespan.
    Makespan,
    /// Minimise the sum of all boundary times with the makespan capped.
    EarliestWithin(f64),
}

/// Where the program's variables are.
struct Layout {
    times: Vec<Vec<Var>>,
    makespan: Var,
    pair_binaries: Vec<Option<Var>>,
    obstacle_binaries: Vec<Option<Var>>,
}

/// The result of a coordination solve.
#[derive(Debug, Clone)]
pub struct CoordinationSolution {
    /// The schedule's boundary times and order.
    pub assignment: Assignment,
    /// Its makespan.
    pub makespan: f64,
    /// How the solve ended.
    pub status: SolveStatus,
    /// Best proven lower bound on this model's optimum.
    pub best_bound: Option<f64>,
    /// Wall time.
    pub elapsed: Duration,
    /// Binary variables of the program.
    pub binaries: usize,
}

impl CoordinationProblem {
    /// Builds the problem of `model` for a fleet's zones and segments.
    pub fn new(
        fleet: &Fleet,
        segments: &Segmentation,
        model: TimingModel,
    ) -> Result<CoordinationProblem, ProblemError> {
        let mut speeds = Vec::new();
        for (robot, segs) in fleet.robots.iter().zip(&segments.robots) {
            let v = max_boundary_speeds(segs.cuts(), &robot.dynamics.limits, robot.start_speed);
            if v[0] < robot.start_speed - 1e-9 {
                return Err(ProblemError::CannotStop {
                    robot: robot.body.id.clone(),
                    speed: robot.start_speed,
                    length: robot.body.path.length(),
                });
            }
        }
        let robots = fleet
            .robots
            .iter()
            .zip(&segments.robots)
            .map(|(robot, segs)| {
                let l = &robot.dynamics.limits;
                let cuts = segs.cuts();
                let length = robot.body.path.length();
                let n = segs.count();
                let v = max_boundary_speeds(cuts, l, robot.start_speed);
                // The ceiling models assume a start at rest; a moving start keeps only the
                // always-valid v_max bound.
                let moving = robot.start_speed > 0.0;
                let windows = (0..n)
                    .map(|k| {
                        let len = segs.length(k);
                        match model {
                            TimingModel::Setpoint => {
                                // The passes make every segment feasible; fall back to the
                                // instantaneous window only if rounding says otherwise.
                                traversal_times(len, v[k], v[k + 1], l).map_or(
                                    SegmentWindow {
                                        min: len / l.v_max,
                                        max: None,
                                    },
                                    |t| SegmentWindow {
                                        min: t.min,
                                        max: match t.max {
                                            MaxTime::Finite(m) => Some(m),
                                            MaxTime::Unbounded => None,
                                        },
                                    },
                                )
                            }
                            TimingModel::Instantaneous => SegmentWindow {
                                min: len / l.v_max,
                                max: None,
                            },
                            TimingModel::Improved | TimingModel::Ceiling if moving => {
                                SegmentWindow {
                                    min: len / l.v_max,
                                    max: None,
                                }
                            }
                            TimingModel::Improved => SegmentWindow {
                                min: improved_time(len, k == 0, k + 1 == n, l),
                                max: None,
                            },
                            TimingModel::Ceiling => SegmentWindow {
                                min: ceiling_time(cuts[k], cuts[k + 1], length, l),
                                max: None,
                            },
                        }
                    })
                    .collect();
                speeds.push(v);
                RobotTiming { segments: windows }
            })
            .collect();
        let id = |i: usize| fleet.robots[i].body.id.clone();
        let mut pairs = Vec::new();
        let mut obstacles = Vec::new();
        for (zone, span) in segments.spans.iter().enumerate() {
            let z = &span.zone;
            if span.order == ForcedOrder::Contradictory {
                let other = match z.other {
                    Other::Robot(j) => id(j),
                    Other::Obstacle(k) => fleet.moving_obstacles[k].body.id.clone(),
                };
                return Err(ProblemError::Contradictory {
                    a: id(z.robot),
                    b: other,
                    reason: "rest poses of both (a start or goal each) that each force the other to wait",
                });
            }
            match (z.other, span.on_other) {
                (Other::Robot(b), Some(on_b)) => pairs.push(PairZone {
                    zone,
                    a: z.robot,
                    on_a: span.on_robot,
                    b,
                    on_b,
                    order: span.order,
                }),
                (Other::Obstacle(k), _) => {
                    let profile = &fleet.moving_obstacles[k].profile;
                    let length = fleet.moving_obstacles[k].body.path.length();
                    let enters = if z.on_other.start <= 0.0 {
                        0.0
                    } else {
                        profile.time_reaching(z.on_other.start)
                    };
                    let leaves = if z.on_other.end >= length {
                        f64::INFINITY
                    } else {
                        profile.time_leaving(z.on_other.end)
                    };
                    obstacles.push(ObstacleZone {
                        zone,
                        robot: z.robot,
                        obstacle: k,
                        on_robot: span.on_robot,
                        enters,
                        leaves,
                        order: span.order,
                    });
                }
                (Other::Robot(_), None) => unreachable!("robot zones always have segment ranges"),
            }
        }
        let problem = CoordinationProblem {
            model,
            robots,
            speeds: (model == TimingModel::Setpoint).then_some(speeds),
            cliques: find_core_cliques(&pairs, fleet.robots.len()),
            pairs,
            obstacles,
        };
        Ok(problem)
    }

    /// Why an infeasible problem is infeasible, when its start/goal rules explain it: a cycle
    /// of forced precedences. (A cycle alone does not prove infeasibility: zones are places,
    /// and robots may pass different places in either order. So it is only a diagnosis of a
    /// MILP already found infeasible.)
    pub fn forced_cycle_error(&self, fleet: &Fleet) -> Option<ProblemError> {
        self.forced_cycle().map(|cycle| ProblemError::OrderCycle {
            cycle: cycle
                .into_iter()
                .map(|i| fleet.robots[i].body.id.clone())
                .collect(),
        })
    }

    /// Whether robot `j` passes zone `z` (a pair zone holding `i` and `j`) after `i`, as
    /// `constant + coefficient * d` in the zone's binary `d` (`None` when the order is fixed).
    fn after(
        &self,
        z: usize,
        i: usize,
        binary: Option<Var>,
        order: Option<&PartialOrder>,
    ) -> (f64, f64, Option<Var>) {
        let pz = &self.pairs[z];
        let a_first = match (pz.order, order) {
            (ForcedOrder::RobotFirst, _) => Some(true),
            (ForcedOrder::OtherFirst, _) => Some(false),
            (_, Some(o)) => o.a_first[z],
            _ => None,
        };
        let i_is_a = pz.a == i;
        match (a_first, binary) {
            (Some(first), _) => (f64::from(u8::from(first == i_is_a)), 0.0, None),
            (None, Some(d)) if i_is_a => (0.0, 1.0, Some(d)),
            (None, Some(d)) => (1.0, -1.0, Some(d)),
            (None, None) => unreachable!("a free zone always has a binary"),
        }
    }

    /// Forced precedences between robots: `(before, after)`.
    pub fn forced_precedences(&self) -> Vec<(usize, usize)> {
        self.pairs
            .iter()
            .filter_map(|p| match p.order {
                ForcedOrder::RobotFirst => Some((p.a, p.b)),
                ForcedOrder::OtherFirst => Some((p.b, p.a)),
                _ => None,
            })
            .collect()
    }

    /// A cycle of forced precedences, if any (robot indices, first repeated at the end).
    fn forced_cycle(&self) -> Option<Vec<usize>> {
        let n = self.robots.len();
        let mut next = vec![Vec::new(); n];
        for (u, v) in self.forced_precedences() {
            next[u].push(v);
        }
        // iterative DFS with colours: 0 new, 1 on stack, 2 done
        let mut colour = vec![0u8; n];
        let mut parent = vec![usize::MAX; n];
        for root in 0..n {
            if colour[root] != 0 {
                continue;
            }
            let mut stack = vec![(root, 0usize)];
            colour[root] = 1;
            while let Some((u, i)) = stack.pop() {
                if i < next[u].len() {
                    stack.push((u, i + 1));
                    let v = next[u][i];
                    if colour[v] == 1 {
                        let mut cycle = vec![v];
                        let mut w = u;
                        while w != v {
                            cycle.push(w);
                            w = parent[w];
                        }
                        cycle.push(v);
                        cycle.reverse();
                        return Some(cycle);
                    }
                    if colour[v] == 0 {
                        colour[v] = 1;
                        parent[v] = u;
                        stack.push((v, 0));
                    }
                } else {
                    colour[u] = 2;
                }
            }
        }
        None
    }

    /// A lower bound on this model's optimum that needs no solve: the slowest robot alone, and
    /// the one-machine bound of every core clique.
    pub fn structural_bound(&self) -> f64 {
        let solo = self.robots.iter().map(|r| r.tail(0)).fold(0.0, f64::max);
        self.cliques
            .iter()
            .map(|c| self.machine_bound(c))
            .fold(solo, f64::max)
    }

    /// Earliest core entry + all core times + shortest core-exit-to-arrival time of a clique.
    fn machine_bound(&self, clique: &CoreClique) -> f64 {
        let release = clique
            .members
            .iter()
            .map(|&(r, range)| self.robots[r].head(range.first))
            .fold(f64::INFINITY, f64::min);
        let tail = clique
            .members
            .iter()
            .map(|&(r, range)| self.robots[r].tail(range.last + 1))
            .fold(f64::INFINITY, f64::min);
        let total: f64 = clique
            .members
            .iter()
            .map(|&(r, range)| self.core_time(r, range))
            .sum();
        release + total + tail
    }

    /// Shortest time robot `r` needs for the segments of `range`.
    fn core_time(&self, r: usize, range: SegmentRange) -> f64 {
        self.robots[r].segments[range.first..=range.last]
            .iter()
            .map(|w| w.min)
            .sum()
    }

    /// Number of zones that need a binary (not fixed by a start/goal rule).
    pub fn free_zone_count(&self) -> usize {
        self.pairs
            .iter()
            .filter(|p| p.order == ForcedOrder::Free)
            .count()
            + self
                .obstacles
                .iter()
                .filter(|o| o.order == ForcedOrder::Free && o.enters > 0.0 && o.leaves.is_finite())
                .count()
    }

    /// The program: boundary times, makespan, one binary per zone neither forced nor fixed by
    /// `order`, every big-M derived from `horizon` (the makespan of a feasible schedule).
    fn program(
        &self,
        horizon: f64,
        order: Option<&PartialOrder>,
        objective: Objective,
    ) -> (Program, Layout) {
        let mut p = Program::default();
        let cap = match objective {
            Objective::Makespan => horizon,
            Objective::EarliestWithin(c) => c,
        };
        let times: Vec<Vec<Var>> = self
            .robots
            .iter()
            .map(|r| {
                (0..r.boundaries())
                    .map(|k| {
                        if k == 0 {
                            p.continuous(0.0, 0.0)
                        } else {
                            p.continuous(0.0, cap)
                        }
                    })
                    .collect()
            })
            .collect();
        let makespan = p.continuous(0.0, cap);
        for (r, t) in self.robots.iter().zip(&times) {
            for (k, w) in r.segments.iter().enumerate() {
                p.at_least(&[(t[k + 1], 1.0), (t[k], -1.0)], w.min);
                if let Some(max) = w.max {
                    p.at_most(&[(t[k + 1], 1.0), (t[k], -1.0)], max);
                }
            }
            p.at_least(&[(makespan, 1.0), (t[t.len() - 1], -1.0)], 0.0);
        }
        // A little slack on every big-M keeps rounding in the horizon from cutting off the
        // heuristic schedule itself.
        let slack = 1e-6 * (1.0 + horizon);
        let mut pair_binaries = Vec::with_capacity(self.pairs.len());
        for (z, pz) in self.pairs.iter().enumerate() {
            let (ta, tb) = (&times[pz.a], &times[pz.b]);
            let (ra, rb) = (&self.robots[pz.a], &self.robots[pz.b]);
            let (a_in, a_out) = (ta[pz.on_a.first], ta[pz.on_a.last + 1]);
            let (b_in, b_out) = (tb[pz.on_b.first], tb[pz.on_b.last + 1]);
            // a first: b_in >= a_out - M1 (1 - d);  b first: a_in >= b_out - M2 d
            let m1 =
                (horizon - ra.tail(pz.on_a.last + 1) - rb.head(pz.on_b.first)).max(0.0) + slack;
            let m2 =
                (horizon - rb.tail(pz.on_b.last + 1) - ra.head(pz.on_a.first)).max(0.0) + slack;
            let fixed = match (pz.order, order) {
                (ForcedOrder::RobotFirst, _) => Some(true),
                (ForcedOrder::OtherFirst, _) => Some(false),
                (_, Some(o)) => o.a_first[z],
                _ => None,
            };
            match fixed {
                Some(true) => p.at_least(&[(b_in, 1.0), (a_out, -1.0)], 0.0),
                Some(false) => p.at_least(&[(a_in, 1.0), (b_out, -1.0)], 0.0),
                None => {
                    let d = p.binary();
                    p.at_least(&[(b_in, 1.0), (a_out, -1.0), (d, -m1)], -m1);
                    p.at_least(&[(a_in, 1.0), (b_out, -1.0), (d, m2)], 0.0);
                    pair_binaries.push(Some(d));
                    continue;
                }
            }
            pair_binaries.push(None);
        }
        self.add_clique_cuts(&mut p, &times, makespan, &pair_binaries, order);
        let mut obstacle_binaries = Vec::with_capacity(self.obstacles.len());
        for (z, oz) in self.obstacles.iter().enumerate() {
            let t = &times[oz.robot];
            let r = &self.robots[oz.robot];
            let (r_in, r_out) = (t[oz.on_robot.first], t[oz.on_robot.last + 1]);
            let robot_first_forced = oz.order == ForcedOrder::RobotFirst || oz.leaves.is_infinite();
            let obstacle_first_forced = oz.order == ForcedOrder::OtherFirst || oz.enters <= 0.0;
            let fixed = match (robot_first_forced, obstacle_first_forced, order) {
                (true, _, _) => Some(true),
                (_, true, _) => Some(false),
                (_, _, Some(o)) => o.robot_first[z],
                _ => None,
            };
            // robot first: r_out <= enters;  obstacle first: r_in >= leaves
            match fixed {
                Some(true) => p.at_most(&[(r_out, 1.0)], oz.enters),
                Some(false) => p.at_least(&[(r_in, 1.0)], oz.leaves.min(f64::MAX)),
                None => {
                    let d = p.binary();
                    let m1 = (horizon - r.tail(oz.on_robot.last + 1) - oz.enters).max(0.0) + slack;
                    let m2 = (oz.leaves - r.head(oz.on_robot.first)).max(0.0) + slack;
                    p.at_most(&[(r_out, 1.0), (d, m1)], oz.enters + m1);
                    p.at_least(&[(r_in, 1.0), (d, m2)], oz.leaves);
                    obstacle_binaries.push(Some(d));
                    continue;
                }
            }
            obstacle_binaries.push(None);
        }
        match objective {
            Objective::Makespan => p.minimise(vec![(makespan, 1.0)]),
            Objective::EarliestWithin(_) => {
                p.minimise(times.iter().flatten().map(|v| (*v, 1.0)).collect())
            }
        }
        (
            p,
            Layout {
                times,
                makespan,
                pair_binaries,
                obstacle_binaries,
            },
        )
    }

    /// Machine cuts of every core clique.
    ///
    /// For the whole clique, the makespan is at least the sum of the earliest core entry, all
    /// core times and the shortest time from a core exit to an arrival. For each member `i`,
    /// every member passing after `i` passes its core after `i` has left its own, one at a
    /// time, so the makespan is at least the sum of `i`'s core entry, `i`'s core time, the core
    /// times of those after it and the shortest core-exit-to-arrival time. Transitivity cuts on
    /// the order binaries are valid too but were measured to slow microlp down on hub12, so they
    /// are not added.
    fn add_clique_cuts(
        &self,
        p: &mut Program,
        times: &[Vec<Var>],
        makespan: Var,
        binaries: &[Option<Var>],
        order: Option<&PartialOrder>,
    ) {
        for clique in &self.cliques {
            let core_time = |(r, range): (usize, SegmentRange)| self.core_time(r, range);
            let tail_min = clique
                .members
                .iter()
                .map(|&(r, range)| self.robots[r].tail(range.last + 1))
                .fold(f64::INFINITY, f64::min);
            let zone = |x: usize, y: usize| {
                if x < y {
                    clique.zone_of[x][y]
                } else {
                    clique.zone_of[y][x]
                }
            };
            // One machine: nobody reaches its core before the earliest release, all cores are
            // passed one at a time, and the last one still has to reach its goal.
            p.at_least(&[(makespan, 1.0)], self.machine_bound(clique));
            for (x, &(i, range)) in clique.members.iter().enumerate() {
                let mut terms = vec![(makespan, 1.0), (times[i][range.first], -1.0)];
                let mut rhs = core_time((i, range)) + tail_min;
                for (y, &(j, range_j)) in clique.members.iter().enumerate() {
                    let Some(z) = zone(x, y).filter(|_| x != y) else {
                        continue;
                    };
                    let (constant, coefficient, var) = self.after(z, i, binaries[z], order);
                    let pj = core_time((j, range_j));
                    rhs += constant * pj;
                    if let Some(d) = var {
                        terms.push((d, -coefficient * pj));
                    }
                }
                p.at_least(&terms, rhs);
            }
        }
    }

    /// The program's values of an assignment (a MIP start).
    fn start_values(&self, layout: &Layout, program: &Program, a: &Assignment) -> Vec<f64> {
        let mut values = vec![0.0; program.var_count()];
        for (vars, times) in layout.times.iter().zip(&a.times) {
            for (v, t) in vars.iter().zip(times) {
                values[v.0] = *t;
            }
        }
        values[layout.makespan.0] = a.makespan();
        for (b, first) in layout.pair_binaries.iter().zip(&a.order.a_first) {
            if let Some(v) = b {
                values[v.0] = f64::from(u8::from(*first));
            }
        }
        for (b, first) in layout.obstacle_binaries.iter().zip(&a.order.robot_first) {
            if let Some(v) = b {
                values[v.0] = f64::from(u8::from(*first));
            }
        }
        values
    }

    fn read(&self, layout: &Layout, solution: &ProgramSolution) -> Assignment {
        let v = &solution.values;
        let times: Vec<Vec<f64>> = layout
            .times
            .iter()
            .map(|ts| ts.iter().map(|t| v[t.0]).collect())
            .collect();
        let a_first = self
            .pairs
            .iter()
            .zip(&layout.pair_binaries)
            .map(|(pz, b)| match b {
                Some(var) => v[var.0] > 0.5,
                None => times[pz.a][pz.on_a.last + 1] <= times[pz.b][pz.on_b.first] + 1e-6,
            })
            .collect();
        let robot_first = self
            .obstacles
            .iter()
            .zip(&layout.obstacle_binaries)
            .map(|(oz, b)| match b {
                Some(var) => v[var.0] > 0.5,
                None => times[oz.robot][oz.on_robot.last + 1] <= oz.enters + 1e-6,
            })
            .collect();
        Assignment {
            times,
            order: Order {
                a_first,
                robot_first,
            },
        }
    }

    /// Solves the makespan MILP. `horizon` must be the makespan of a feasible schedule (for
    /// example `start`'s); every big-M is derived from it.
    pub fn solve(
        &self,
        horizon: f64,
        start: Option<&Assignment>,
        settings: &SolveSettings,
    ) -> Result<CoordinationSolution, SolveError> {
        self.solve_keeping(horizon, start, None, settings)
    }

    /// Like [`solve`](Self::solve), with the zones `keep` fixes held in that order: only the
    /// free zones get a binary. `horizon` must bound the makespan of some schedule keeping
    /// that order. A start that breaks the kept order is ignored.
    pub fn solve_keeping(
        &self,
        horizon: f64,
        start: Option<&Assignment>,
        keep: Option<&PartialOrder>,
        settings: &SolveSettings,
    ) -> Result<CoordinationSolution, SolveError> {
        let (program, layout) = self.program(horizon, keep, Objective::Makespan);
        let start_values = start.map(|a| self.start_values(&layout, &program, a));
        let start_values = start_values.filter(|s| program.violation(s) < 1e-6);
        let solution = lp::solve(&program, start_values.as_deref(), settings)?;
        let assignment = self.read(&layout, &solution);
        Ok(CoordinationSolution {
            makespan: solution.values[layout.makespan.0],
            assignment,
            status: solution.status,
            best_bound: solution.best_bound,
            elapsed: solution.elapsed,
            binaries: program.binary_count(),
        })
    }

    /// Re-times a fixed crossing order so every boundary is reached as early as possible with
    /// the makespan at most `cap`: the longest paths of the precedence graph
    /// ([`precedence::earliest_schedule`]), no solver needed.
    pub fn compact(&self, order: &Order, cap: f64) -> Result<Assignment, SolveError> {
        precedence::earliest_schedule(self, order)
            .filter(|a| a.makespan() <= cap * (1.0 + 1e-9) + 1e-9)
            .ok_or(SolveError::Infeasible)
    }

    /// [`compact`](Self::compact) by the order LP (every boundary time minimised in sum with
    /// the makespan capped). The reference the precedence-graph timing is tested against.
    pub fn compact_by_lp(
        &self,
        order: &Order,
        cap: f64,
        settings: &SolveSettings,
    ) -> Result<Assignment, SolveError> {
        let (program, layout) = self.program(
            cap,
            Some(&PartialOrder::all(order)),
            Objective::EarliestWithin(cap * (1.0 + 1e-9) + 1e-9),
        );
        let solution = lp::solve(&program, None, settings)?;
        Ok(self.read(&layout, &solution))
    }

    /// Largest violation of this problem's constraints by `assignment` (0 when feasible).
    pub fn violation(&self, assignment: &Assignment) -> f64 {
        let horizon = assignment.makespan();
        let (program, layout) = self.program(
            horizon + 1.0,
            Some(&PartialOrder::all(&assignment.order)),
            Objective::Makespan,
        );
        program.violation(&self.start_values(&layout, &program, assignment))
    }
}

/// A pair zone as (zone index, range on the lower robot, range on the higher robot).
type PairZoneRanges = (usize, SegmentRange, SegmentRange);

/// Greedy detection of core cliques: from every pair zone, add robots while every new pair has
/// a zone whose intervals overlap the current cores (which then shrink to the overlap).
/// Cliques of at least three robots are kept, each robot set once.
fn find_core_cliques(pairs: &[PairZone], robots: usize) -> Vec<CoreClique> {
    let intersect = |x: SegmentRange, y: SegmentRange| {
        let first = x.first.max(y.first);
        let last = x.last.min(y.last);
        (first <= last).then_some(SegmentRange { first, last })
    };
    // zones of each robot pair: (zone index, range on the lower robot, range on the higher)
    let mut by_pair: HashMap<(usize, usize), Vec<PairZoneRanges>> = HashMap::new();
    for (z, pz) in pairs.iter().enumerate() {
        by_pair
            .entry((pz.a, pz.b))
            .or_default()
            .push((z, pz.on_a, pz.on_b));
    }
    let mut seen = std::collections::HashSet::new();
    let mut cliques = Vec::new();
    for seed in pairs {
        let mut members = vec![(seed.a, seed.on_a), (seed.b, seed.on_b)];
        for k in 0..robots {
            if members.iter().any(|(r, _)| *r == k) {
                continue;
            }
            // every member must share a zone with k overlapping both current cores
            let mut shrunk = members.clone();
            let mut core_k: Option<SegmentRange> = None;
            let mut ok = true;
            for (r, core_r) in shrunk.iter_mut() {
                let key = ((*r).min(k), (*r).max(k));
                let found = by_pair.get(&key).and_then(|zs| {
                    zs.iter().find_map(|&(_, lo, hi)| {
                        let (on_r, on_k) = if *r < k { (lo, hi) } else { (hi, lo) };
                        let new_r = intersect(*core_r, on_r)?;
                        let new_k = match core_k {
                            Some(c) => intersect(c, on_k)?,
                            None => on_k,
                        };
                        Some((new_r, new_k))
                    })
                });
                match found {
                    Some((new_r, new_k)) => {
                        *core_r = new_r;
                        core_k = Some(new_k);
                    }
                    None => {
                        ok = false;
                        break;
                    }
                }
            }
            if let (true, Some(c)) = (ok, core_k) {
                shrunk.push((k, c));
                members = shrunk;
            }
        }
        if members.len() < 3 {
            continue;
        }
        members.sort_by_key(|(r, _)| *r);
        let key: Vec<usize> = members.iter().map(|(r, _)| *r).collect();
        if !seen.insert(key) {
            continue;
        }
        // the zone of each member pair whose box holds both (final) cores
        let n = members.len();
        let mut zone_of = vec![vec![None; n]; n];
        let mut complete = true;
        for x in 0..n {
            for y in x + 1..n {
                let ((rx, cx), (ry, cy)) = (members[x], members[y]);
                let holds = |outer: SegmentRange, inner: SegmentRange| {
                    outer.first <= inner.first && inner.last <= outer.last
                };
                zone_of[x][y] = by_pair.get(&(rx, ry)).and_then(|zs| {
                    zs.iter()
                        .find(|&&(_, on_x, on_y)| holds(on_x, cx) && holds(on_y, cy))
                        .map(|&(z, _, _)| z)
                });
                complete &= zone_of[x][y].is_some();
            }
        }
        if complete {
            cliques.push(CoreClique { members, zone_of });
        }
    }
    cliques
}
