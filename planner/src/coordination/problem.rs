//! The coordination problem of `planner/METHOD.md` section 3 (`planner/METHOD.md`): one time variable per
//! segment boundary, per-segment traversal-time windows of a [`TimingModel`], and one ordering
//! decision per collision zone (robot-robot zones as disjunctions, zones with moving obstacles
//! against the obstacle's fixed occupancy window).
//!
//! Which side of a zone is already decided (start/goal rules, an obstacle that starts or ends
//! inside, a kept order) is written once, in [`PairZone::decided`] and
//! [`ObstacleZone::decided`]; the MILP, the precedence search and the zone count all use it.

use super::CoreClique;
use super::cliques::find_core_cliques;
use super::lp::SolveError;
use super::precedence;
use crate::index_hash::IndexMap;
use crate::parallel::{cores, map_on_threads};
use crate::segments::{ForcedOrder, SegmentRange, Segmentation};
use crate::timing::{
    Limits, MaxTime, ceiling_time, max_boundary_speeds, min_time, ready_to_stop_speeds,
    traversal_times,
};
use crate::zones::Other;
use kinofleet_shared::Fleet;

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

/// One robot's segment windows, with the shortest times to and from every boundary.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotTiming {
    /// Per segment, its window.
    segments: Vec<SegmentWindow>,
    /// `heads[k]`: shortest time from departure to boundary `k`.
    heads: Vec<f64>,
    /// `tails[k]`: shortest time from boundary `k` to arrival.
    tails: Vec<f64>,
}

impl RobotTiming {
    /// The timing of a robot with these segment windows.
    pub fn new(segments: Vec<SegmentWindow>) -> RobotTiming {
        let heads: Vec<f64> = std::iter::once(0.0)
            .chain(segments.iter().scan(0.0, |t, w| {
                *t += w.min;
                Some(*t)
            }))
            .collect();
        let mut tails = vec![0.0; segments.len() + 1];
        for (k, w) in segments.iter().enumerate().rev() {
            tails[k] = w.min + tails[k + 1];
        }
        RobotTiming {
            segments,
            heads,
            tails,
        }
    }

    /// Per segment, its window.
    pub fn segments(&self) -> &[SegmentWindow] {
        &self.segments
    }

    /// Shortest time from departure to boundary `k`.
    pub fn head(&self, k: usize) -> f64 {
        self.heads[k]
    }

    /// Shortest time from boundary `from` to boundary `to` (`from <= to`): the segments
    /// between them at their shortest.
    pub fn shortest_between(&self, from: usize, to: usize) -> f64 {
        self.heads[to] - self.heads[from]
    }

    /// Shortest time from boundary `k` to arrival.
    pub fn tail(&self, k: usize) -> f64 {
        self.tails[k]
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
    /// Start/goal rule (of the whole region).
    pub order: ForcedOrder,
    /// The pair zone whose decision this one shares: the first piece of its region (itself
    /// for a region of one box).
    pub lead: usize,
}

impl PairZone {
    /// Whether `a` passes first, when the order is already decided: by the zone's start/goal
    /// rule, else by `kept` (a kept order, `None` if the zone is free). `None`: a decision.
    ///
    /// The one rule the MILP, the precedence search and the zone count all use.
    pub fn decided(&self, kept: Option<bool>) -> Option<bool> {
        match self.order {
            ForcedOrder::RobotFirst => Some(true),
            ForcedOrder::OtherFirst => Some(false),
            ForcedOrder::Free | ForcedOrder::Contradictory => kept,
        }
    }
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
    /// Start/goal rule (the obstacle counts as the zone's other party; of the whole region).
    pub order: ForcedOrder,
    /// The obstacle zone whose decision this one shares (see [`PairZone::lead`]).
    pub lead: usize,
}

impl ObstacleZone {
    /// Whether the robot passes first, when the order is already decided: by the start/goal
    /// rule, by the obstacle's motion (it ends inside the zone: the robot must be through
    /// before; it starts inside: the robot must wait), else by `kept`. `None`: a decision.
    pub fn decided(&self, kept: Option<bool>) -> Option<bool> {
        if self.order == ForcedOrder::RobotFirst || self.leaves.is_infinite() {
            Some(true)
        } else if self.order == ForcedOrder::OtherFirst || self.enters <= 0.0 {
            Some(false)
        } else {
            kept
        }
    }
}

/// Who passes a zone first, for every zone.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Order {
    /// Per pair zone: whether robot `a` leaves before `b` enters.
    pub a_first: Vec<bool>,
    /// Per obstacle zone: whether the robot leaves before the obstacle enters.
    pub robot_first: Vec<bool>,
}

/// A crossing order for some zones, the others left open (`None`) for the solver.
///
/// When to use: replanning keeps the running schedule's order for pairs of unchanged robots
/// and lets the precedence search ([`search_free_zones`](super::precedence::search_free_zones))
/// choose only where a changed robot is involved; the MILP takes one too
/// ([`CoordinationProblem::solve_keeping`]). [`PartialOrder::open`] leaves every zone open:
/// the whole order problem.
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

    /// From one order per zone of the zone set (`keep[zone]`, as a [`WarmStart`] carries it):
    /// the order of each of `problem`'s pair and obstacle zones.
    ///
    /// [`WarmStart`]: crate::schedule::WarmStart
    pub fn from_zone_orders(problem: &CoordinationProblem, keep: &[Option<bool>]) -> PartialOrder {
        PartialOrder {
            a_first: problem.pairs.iter().map(|p| keep[p.zone]).collect(),
            robot_first: problem.obstacles.iter().map(|o| keep[o.zone]).collect(),
        }
    }

    /// The kept order of pair zone `z` (`None`: free).
    pub fn pair(&self, z: usize) -> Option<bool> {
        self.a_first[z]
    }

    /// The kept order of obstacle zone `z` (`None`: free).
    pub fn obstacle(&self, z: usize) -> Option<bool> {
        self.robot_first[z]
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

/// A coordination problem: segment windows, zones, and (for the setpoint model) the boundary
/// speeds the profiles must meet.
#[derive(Debug, Clone, PartialEq)]
pub struct CoordinationProblem {
    /// The timing model.
    pub model: TimingModel,
    /// Per robot, its segment windows.
    pub robots: Vec<RobotTiming>,
    /// Per robot, its boundary speeds (setpoint model only).
    pub speeds: Option<Vec<Vec<f64>>>,
    /// Per robot, how long it stands at its start before it leaves, s (included in its first
    /// window; empty: none does).
    pub departure: Vec<f64>,
    /// Robot-robot zones.
    pub pairs: Vec<PairZone>,
    /// Robot-obstacle zones.
    pub obstacles: Vec<ObstacleZone>,
    /// Core cliques found among the pair zones (at least three robots each).
    pub cliques: Vec<CoreClique>,
}

/// How the robots of a replan's remainder may start (empty: each at its largest speeds,
/// leaving at once).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RemainderStarts {
    /// Per robot, whether its setpoint windows come from [`ready_to_stop_speeds`].
    pub ready_to_stop: Vec<bool>,
    /// Per robot, how long it must stand at its start before it may leave, s: a robot still
    /// braking to its rest at the switch.
    pub departure: Vec<f64>,
}

/// Every robot's segment windows in `model`, and its largest boundary speeds; a robot that
/// cannot stop from its start speed within its path is an error.
fn robot_timings(
    fleet: &Fleet,
    segments: &Segmentation,
    model: TimingModel,
    starts: &RemainderStarts,
) -> Result<(Vec<RobotTiming>, Vec<Vec<f64>>), ProblemError> {
    let robots: Vec<usize> = (0..fleet.robots.len()).collect();
    map_on_threads(&robots, cores(), PARALLEL_ROBOTS, |&i| {
        robot_timing(fleet, segments, model, starts, i)
    })
    .into_iter()
    .collect::<Result<Vec<_>, _>>()
    .map(|timed| timed.into_iter().unzip())
}

/// Robots per thread task when timing a fleet's robots.
const PARALLEL_ROBOTS: usize = 64;

/// Robot `i`'s segment windows in `model` and its largest boundary speeds.
fn robot_timing(
    fleet: &Fleet,
    segments: &Segmentation,
    model: TimingModel,
    starts: &RemainderStarts,
    i: usize,
) -> Result<(RobotTiming, Vec<f64>), ProblemError> {
    let robot = &fleet.robots[i];
    let segs = &segments.robots[i];
    let l = &robot.dynamics.limits;
    let cuts = segs.cuts();
    let largest = max_boundary_speeds(cuts, l, robot.start_speed);
    if largest[0] < robot.start_speed - 1e-9 {
        return Err(ProblemError::CannotStop {
            robot: robot.body.id.clone(),
            speed: robot.start_speed,
            length: robot.body.path.length(),
        });
    }
    let v = if model == TimingModel::Setpoint && starts.ready_to_stop.get(i) == Some(&true) {
        ready_to_stop_speeds(cuts, l, robot.start_speed)
    } else {
        largest
    };
    let length = robot.body.path.length();
    let n = segs.count();
    // The ceiling models assume a start at rest; a moving start keeps only the always-valid
    // v_max bound.
    let moving = robot.start_speed > 0.0;
    let instantaneous = |len: f64| SegmentWindow {
        min: len / l.v_max,
        max: None,
    };
    let mut windows: Vec<SegmentWindow> = (0..n)
        .map(|k| {
            let len = segs.length(k);
            match model {
                // The passes make every segment feasible; fall back to the instantaneous
                // window only if rounding says otherwise.
                TimingModel::Setpoint => {
                    traversal_times(len, v[k], v[k + 1], l).map_or(instantaneous(len), |t| {
                        SegmentWindow {
                            min: t.min,
                            max: match t.max {
                                MaxTime::Finite(m) => Some(m),
                                MaxTime::Unbounded => None,
                            },
                        }
                    })
                }
                TimingModel::Instantaneous => instantaneous(len),
                TimingModel::Improved | TimingModel::Ceiling if moving => instantaneous(len),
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
    if let (Some(&delay), Some(first)) = (starts.departure.get(i), windows.first_mut()) {
        first.min += delay;
        first.max = first.max.map(|m| m + delay);
    }
    Ok((RobotTiming::new(windows), v))
}

/// The fleet's zones as ordering decisions: robot-robot zones and zones with moving obstacles
/// (with the obstacle's occupancy window), each knowing the first zone of its region. A zone
/// whose start/goal rules contradict each other is an error naming both parties.
fn zone_decisions(
    fleet: &Fleet,
    segments: &Segmentation,
) -> Result<(Vec<PairZone>, Vec<ObstacleZone>), ProblemError> {
    let id = |i: usize| fleet.robots[i].body.id.clone();
    let mut pairs = Vec::new();
    let mut obstacles = Vec::new();
    // The first pair (obstacle) zone of each region, by (robot, other, region).
    let mut leads: IndexMap<(usize, Other, u32), usize> = IndexMap::default();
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
        let next = match z.other {
            Other::Robot(_) => pairs.len(),
            Other::Obstacle(_) => obstacles.len(),
        };
        let lead = *leads.entry((z.robot, z.other, z.region)).or_insert(next);
        match (z.other, span.on_other) {
            (Other::Robot(b), Some(on_b)) => pairs.push(PairZone {
                zone,
                a: z.robot,
                on_a: span.on_robot,
                b,
                on_b,
                order: span.order,
                lead,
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
                    lead,
                });
            }
            (Other::Robot(_), None) => unreachable!("robot zones always have segment ranges"),
        }
    }
    Ok((pairs, obstacles))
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

impl CoordinationProblem {
    /// Builds the problem of `model` for a fleet's zones and segments.
    pub fn new(
        fleet: &Fleet,
        segments: &Segmentation,
        model: TimingModel,
    ) -> Result<CoordinationProblem, ProblemError> {
        Self::for_remainder(fleet, segments, model, &RemainderStarts::default())
    }

    /// [`CoordinationProblem::new`] for a replan's remainder, whose robots may start as
    /// `starts` says: the setpoint windows of every robot it names ready to stop from
    /// [`ready_to_stop_speeds`] (a robot moving at a replan's switch that must be able to
    /// wait; other models ignore it), and the first window of every robot with a departure
    /// delay that much later (it stands at its start until then, in every model).
    pub fn for_remainder(
        fleet: &Fleet,
        segments: &Segmentation,
        model: TimingModel,
        starts: &RemainderStarts,
    ) -> Result<CoordinationProblem, ProblemError> {
        let timings = robot_timings(fleet, segments, model, starts)?;
        let (pairs, obstacles) = zone_decisions(fleet, segments)?;
        let problem = CoordinationProblem::assemble(model, timings, starts, pairs, obstacles);
        Ok(problem.with_core_cliques())
    }

    /// This problem's zones, decisions and core cliques timed by `model` instead, every robot
    /// leaving at once (`fleet` and `segments` are those it was built from): what
    /// [`CoordinationProblem::new`] gives, without finding the zones' decisions and cliques
    /// again, which depend on the segments alone.
    ///
    /// When to use: the lower-bound problem beside the setpoint one; on a large fleet the
    /// cliques are most of a problem's construction.
    pub fn retimed(
        &self,
        fleet: &Fleet,
        segments: &Segmentation,
        model: TimingModel,
    ) -> Result<CoordinationProblem, ProblemError> {
        let starts = RemainderStarts::default();
        let timings = robot_timings(fleet, segments, model, &starts)?;
        let (pairs, obstacles) = (self.pairs.clone(), self.obstacles.clone());
        let mut problem = CoordinationProblem::assemble(model, timings, &starts, pairs, obstacles);
        problem.cliques = self.cliques.clone();
        problem.fill_changeovers();
        Ok(problem)
    }

    /// A problem of `model` from its robots' timings and boundary speeds and its zones, with
    /// no cliques yet.
    fn assemble(
        model: TimingModel,
        (robots, speeds): (Vec<RobotTiming>, Vec<Vec<f64>>),
        starts: &RemainderStarts,
        pairs: Vec<PairZone>,
        obstacles: Vec<ObstacleZone>,
    ) -> CoordinationProblem {
        CoordinationProblem {
            model,
            robots,
            departure: starts.departure.clone(),
            speeds: (model == TimingModel::Setpoint).then_some(speeds),
            cliques: Vec::new(),
            pairs,
            obstacles,
        }
    }

    /// This problem with the core cliques of its pair zones and their changeovers
    /// ([`CoordinationProblem::cliques`]), whatever it had: what [`CoordinationProblem::new`]
    /// does, for problems built field by field (tests, benchmarks).
    pub fn with_core_cliques(mut self) -> CoordinationProblem {
        self.cliques = find_core_cliques(&self.pairs, self.robots.len());
        self.fill_changeovers();
        self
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

    /// Number of decisions that need a binary (regions not fixed by a start/goal rule).
    pub fn free_zone_count(&self) -> usize {
        let pairs = (0..self.pairs.len())
            .filter(|&z| self.pairs[z].lead == z && self.pair_decided(z, None).is_none());
        let obstacles = (0..self.obstacles.len())
            .filter(|&z| self.obstacles[z].lead == z && self.obstacle_decided(z, None).is_none());
        pairs.count() + obstacles.count()
    }

    /// Whether robot `a` passes pair zone `z` first, when that is decided by its start/goal
    /// rule or by `kept` ([`PairZone::decided`]).
    ///
    /// The pieces of one region share their lead's kept order.
    pub fn pair_decided(&self, z: usize, kept: Option<&PartialOrder>) -> Option<bool> {
        let pz = &self.pairs[z];
        pz.decided(kept.and_then(|o| o.pair(pz.lead)))
    }

    /// Whether the robot passes obstacle zone `z` first, when that is decided
    /// ([`ObstacleZone::decided`]).
    pub fn obstacle_decided(&self, z: usize, kept: Option<&PartialOrder>) -> Option<bool> {
        let oz = &self.obstacles[z];
        oz.decided(kept.and_then(|o| o.obstacle(oz.lead)))
    }

    /// The pair zones that share pair zone `z`'s decision (its region's pieces, `z` among them).
    pub fn pair_pieces(&self, z: usize) -> impl Iterator<Item = usize> + '_ {
        let lead = self.pairs[z].lead;
        (lead..self.pairs.len()).filter(move |&y| self.pairs[y].lead == lead)
    }

    /// The obstacle zones that share obstacle zone `z`'s decision.
    pub fn obstacle_pieces(&self, z: usize) -> impl Iterator<Item = usize> + '_ {
        let lead = self.obstacles[z].lead;
        (lead..self.obstacles.len()).filter(move |&y| self.obstacles[y].lead == lead)
    }

    /// Re-times a fixed crossing order so every boundary is reached as early as possible with
    /// the makespan at most `cap`: the longest paths of the precedence graph
    /// ([`precedence::earliest_schedule`]), no solver needed.
    pub fn compact(&self, order: &Order, cap: f64) -> Result<Assignment, SolveError> {
        precedence::earliest_schedule(self, order)
            .filter(|a| a.makespan() <= cap * (1.0 + 1e-9) + 1e-9)
            .ok_or(SolveError::Infeasible)
    }
}

impl CoordinationProblem {
    /// A makespan every order admits when robots start at rest: every robot one after
    /// another, after the last moving obstacle has passed (a generous big-M horizon, for when
    /// no heuristic schedule is at hand).
    pub fn sequential_horizon(&self) -> f64 {
        let solo: f64 = self.robots.iter().map(|r| r.tail(0)).sum();
        let obstacles = self
            .obstacles
            .iter()
            .map(|o| {
                if o.leaves.is_finite() {
                    o.leaves
                } else {
                    o.enters
                }
            })
            .fold(0.0, f64::max);
        solo + obstacles + 1.0
    }
}
