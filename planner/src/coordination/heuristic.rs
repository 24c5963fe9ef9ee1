//! A fast feasible schedule: robots are released one at a time in a priority order, each
//! driving its segments at minimum time after the shortest departure delay that keeps it out
//! of every zone while the robots released before it (and the moving obstacles) are inside.
//!
//! Its makespan is the horizon of every big-M, and it is the MIP start. Several priority orders
//! are tried (all respecting the start/goal rules); the best wins ([`greedy_schedule`]), and
//! a search over release orders improves it while time remains
//! ([`search_release_orders`]: a beam search, then an insertion descent).

use super::{Assignment, CoordinationProblem, Order};
use std::time::Instant;

/// A release order and the schedule [`release_in_order`] makes of it.
#[derive(Debug, Clone)]
pub struct Released {
    /// Robots in the order they are released.
    pub order: Vec<usize>,
    /// Their schedule.
    pub schedule: Assignment,
}

impl Released {
    /// The schedule's makespan, s.
    pub fn makespan(&self) -> f64 {
        self.schedule.makespan()
    }
}

/// When a robot is inside a zone, relative to its departure delay `tau`: from `tau + enter`
/// (or from time 0 when it starts inside) to `tau + leave` (or forever when it ends inside).
#[derive(Debug, Clone, Copy)]
struct Occupancy {
    enter: Option<f64>,
    leave: Option<f64>,
}

/// The open intervals of departure delays that put a robot with `occ` inside the zone while
/// the fixed window `[from, until]` is occupied.
fn forbidden(occ: Occupancy, from: f64, until: f64) -> Option<(f64, f64)> {
    let lo = match occ.leave {
        Some(leave) => from - leave,
        None => f64::NEG_INFINITY,
    };
    let hi = match occ.enter {
        Some(enter) => until - enter,
        None => f64::INFINITY,
    };
    (lo < hi).then_some((lo, hi))
}

/// The smallest delay `>= 0` outside every open interval (infinite if none).
fn earliest_allowed(mut intervals: Vec<(f64, f64)>) -> f64 {
    intervals.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut tau: f64 = 0.0;
    loop {
        let mut moved = false;
        for &(lo, hi) in &intervals {
            if lo < tau && tau < hi {
                tau = hi;
                moved = true;
            }
        }
        if !moved || tau.is_infinite() {
            return tau;
        }
    }
}

/// Boundary times of robot `i` departing after delay `tau` (spent waiting in its first
/// segment) and then driving every segment at its minimum time.
fn times_for(problem: &CoordinationProblem, i: usize, tau: f64) -> Vec<f64> {
    let r = &problem.robots[i];
    let mut t = Vec::with_capacity(r.boundaries());
    t.push(0.0);
    let mut now = tau;
    for w in r.segments() {
        now += w.min;
        t.push(now);
    }
    t
}

/// Schedules robots in `priority` order; `None` if some robot finds no admissible delay.
/// `priority` must list every robot once and respect the forced precedences.
pub fn release_in_order(problem: &CoordinationProblem, priority: &[usize]) -> Option<Assignment> {
    release_indexed(problem, &ZonesByRobot::new(problem), priority)
}

/// Each robot's pair and obstacle zones (indices into the problem's lists).
struct ZonesByRobot {
    pairs: Vec<Vec<usize>>,
    obstacles: Vec<Vec<usize>>,
}

impl ZonesByRobot {
    fn new(problem: &CoordinationProblem) -> ZonesByRobot {
        let n = problem.robots.len();
        let mut by = ZonesByRobot {
            pairs: vec![Vec::new(); n],
            obstacles: vec![Vec::new(); n],
        };
        for (z, pz) in problem.pairs.iter().enumerate() {
            by.pairs[pz.a].push(z);
            by.pairs[pz.b].push(z);
        }
        for (z, oz) in problem.obstacles.iter().enumerate() {
            by.obstacles[oz.robot].push(z);
        }
        by
    }
}

/// [`release_in_order`] with the zones of each robot at hand: each robot looks only at its
/// own zones, so a release costs the zones, not robots times zones.
fn release_indexed(
    problem: &CoordinationProblem,
    zones: &ZonesByRobot,
    priority: &[usize],
) -> Option<Assignment> {
    let mut times: Vec<Option<Vec<f64>>> = vec![None; problem.robots.len()];
    for &j in priority {
        times[j] = Some(release_one(problem, zones, &times, j)?);
    }
    let times: Vec<Vec<f64>> = times.into_iter().collect::<Option<_>>()?;
    Some(assignment_of(problem, times))
}

/// The boundary times of robot `j` released after the robots `released` has times for: the
/// shortest departure delay that keeps it out of every zone while they (and the moving
/// obstacles) are inside; `None` if there is none.
fn release_one(
    problem: &CoordinationProblem,
    zones: &ZonesByRobot,
    released: &[Option<Vec<f64>>],
    j: usize,
) -> Option<Vec<f64>> {
    let rj = &problem.robots[j];
    let occupancy = |first: usize, last: usize| Occupancy {
        enter: (first > 0).then(|| rj.head(first)),
        leave: (last + 1 < rj.boundaries() - 1).then(|| rj.head(last + 1)),
    };
    let mut intervals = Vec::new();
    for pz in zones.pairs[j].iter().map(|&z| &problem.pairs[z]) {
        let (my_range, other, other_range) = if pz.a == j {
            (pz.on_a, pz.b, pz.on_b)
        } else {
            (pz.on_b, pz.a, pz.on_a)
        };
        let Some(t_other) = &released[other] else {
            continue;
        };
        let ro = &problem.robots[other];
        let from = if other_range.first == 0 {
            f64::NEG_INFINITY
        } else {
            t_other[other_range.first]
        };
        let until = if other_range.last + 1 == ro.boundaries() - 1 {
            f64::INFINITY
        } else {
            t_other[other_range.last + 1]
        };
        intervals.extend(forbidden(
            occupancy(my_range.first, my_range.last),
            from,
            until,
        ));
    }
    for oz in zones.obstacles[j].iter().map(|&z| &problem.obstacles[z]) {
        let from = if oz.enters <= 0.0 {
            f64::NEG_INFINITY
        } else {
            oz.enters
        };
        intervals.extend(forbidden(
            occupancy(oz.on_robot.first, oz.on_robot.last),
            from,
            oz.leaves,
        ));
    }
    let tau = earliest_allowed(intervals);
    // A robot that starts moving can only linger in its first segment as long as that
    // segment's longest traversal allows.
    let linger = rj
        .segments()
        .first()
        .and_then(|w| w.max.map(|max| max - w.min));
    if !tau.is_finite() || linger.is_some_and(|l| tau > l + 1e-9) {
        return None;
    }
    Some(times_for(problem, j, tau))
}

/// The assignment of released robots' times: each zone passed first by whoever leaves it
/// before the other enters.
fn assignment_of(problem: &CoordinationProblem, times: Vec<Vec<f64>>) -> Assignment {
    let a_first = problem
        .pairs
        .iter()
        .map(|pz| times[pz.a][pz.on_a.last + 1] <= times[pz.b][pz.on_b.first] + 1e-9)
        .collect();
    let robot_first = problem
        .obstacles
        .iter()
        .map(|oz| times[oz.robot][oz.on_robot.last + 1] <= oz.enters + 1e-9)
        .collect();
    Assignment {
        times,
        order: Order {
            a_first,
            robot_first,
        },
    }
}

/// Orders `0..n` by `key` (smaller first) subject to the forced precedences.
fn topological(
    n: usize,
    precedences: &[(usize, usize)],
    key: &dyn Fn(usize) -> f64,
) -> Option<Vec<usize>> {
    let mut indegree = vec![0usize; n];
    let mut after: Vec<Vec<usize>> = vec![Vec::new(); n];
    for &(u, v) in precedences {
        indegree[v] += 1;
        after[u].push(v);
    }
    let mut order = Vec::with_capacity(n);
    let mut ready: Vec<usize> = (0..n).filter(|&v| indegree[v] == 0).collect();
    while !ready.is_empty() {
        ready.sort_by(|a, b| key(*b).total_cmp(&key(*a)));
        let u = ready.pop()?;
        order.push(u);
        for &v in &after[u] {
            indegree[v] -= 1;
            if indegree[v] == 0 {
                ready.push(v);
            }
        }
    }
    (order.len() == n).then_some(order)
}

/// The best schedule over several priority orders, or `None` if none is admissible. A robot
/// starting at rest can wait before it departs for as long as it needs; one that starts moving
/// (replanning) only as long as its first segment's longest traversal allows, so for moving
/// fleets this often finds nothing and replanning starts from the running order instead.
///
/// Stops as soon as a schedule is as short as the problem's structural bound (nothing can be
/// shorter): large aisle grids often reach it with the first order tried. It costs a few
/// releases of the fleet, so it is the first schedule; [`search_release_orders`] improves it.
pub fn greedy_schedule(problem: &CoordinationProblem) -> Option<Released> {
    let n = problem.robots.len();
    let zones = ZonesByRobot::new(problem);
    let target = problem.structural_bound() + 1e-9;
    let precedences = problem.forced_precedences();
    let solo: Vec<f64> = problem.robots.iter().map(|r| r.tail(0)).collect();
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut random_keys = || {
        (0..n)
            .map(|_| {
                state = state
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                (state >> 11) as f64
            })
            .collect::<Vec<f64>>()
    };
    let mut keys: Vec<Vec<f64>> = vec![
        (0..n).map(|i| i as f64).collect(),
        solo.iter().map(|t| -t).collect(),
        solo.clone(),
    ];
    for _ in 0..5 {
        keys.push(random_keys());
    }
    let mut best: Option<Released> = None;
    for k in &keys {
        let Some(order) = topological(n, &precedences, &|i| k[i]) else {
            continue;
        };
        let Some(schedule) = release_indexed(problem, &zones, &order) else {
            continue;
        };
        if best
            .as_ref()
            .is_none_or(|b| schedule.makespan() < b.makespan())
        {
            best = Some(Released { order, schedule });
        }
        if best.as_ref().is_some_and(|b| b.makespan() <= target) {
            break;
        }
    }
    best
}

/// Single-robot releases [`search_release_orders`] may spend: its beam keeps this many over
/// `n^2` partial release orders at each length (`n` robots), within [`BEAM_WIDTHS`].
const BEAM_RELEASES: usize = 1 << 17;

/// The fewest and the most partial release orders the beam keeps at each length.
const BEAM_WIDTHS: (usize, usize) = (8, 512);

/// One partial release order of the beam: its robots' times so far.
#[derive(Clone)]
struct Prefix {
    /// The robots released, in order.
    order: Vec<usize>,
    /// Per robot, its boundary times once released.
    times: Vec<Option<Vec<f64>>>,
    /// Latest arrival and sum of arrivals of the released robots.
    key: (f64, f64),
    /// XOR of the released robots' marks: equal sets, equal marks.
    set_mark: u64,
}

/// Improves a release order: an insertion descent from `start` (moving one robot to another
/// place while that shortens the makespan, at most a few thousand releases), then, until
/// `deadline`, a beam search over release orders and a descent from its best. The beam grows
/// release orders one robot at a time; of all one-robot extensions of the kept prefixes,
/// those with the earliest latest arrival (then the smallest sum of arrivals) are kept, at
/// most one per set of robots and last three released, as many as [`BEAM_RELEASES`] allows.
/// Returns the shorter result; stops as soon as a schedule is as short as the structural
/// bound.
///
/// When to use: after [`greedy_schedule`], before the order search. A descent ends in the
/// first local optimum; through a bottleneck every robot crosses (a hub) the release orders
/// have many, and the robots that must pass far apart (those whose zones are long) are
/// spaced only by looking several releases ahead. Neither start is always the better one
/// (crossing50: the greedy's descends to a shorter schedule than the beam's), so both are
/// descended.
pub fn search_release_orders(
    problem: &CoordinationProblem,
    start: Released,
    deadline: Instant,
) -> Released {
    let zones = ZonesByRobot::new(problem);
    let target = problem.structural_bound() + 1e-9;
    let precedences = problem.forced_precedences();
    let descended = improve_by_insertion(problem, &zones, &precedences, (target, None), start);
    if descended.makespan() <= target {
        return descended;
    }
    let Some(found) = beam_search(problem, &zones, &precedences, deadline) else {
        return descended;
    };
    let found = improve_by_insertion(
        problem,
        &zones,
        &precedences,
        (target, Some(deadline)),
        found,
    );
    if found.makespan() < descended.makespan() - 1e-9 {
        found
    } else {
        descended
    }
}

/// [`search_release_orders`]'s beam: the best complete release order respecting the forced
/// `precedences`, `None` if none was admissible or the deadline came first.
fn beam_search(
    problem: &CoordinationProblem,
    zones: &ZonesByRobot,
    precedences: &[(usize, usize)],
    deadline: Instant,
) -> Option<Released> {
    let n = problem.robots.len();
    let width = (BEAM_RELEASES / (n * n).max(1)).clamp(BEAM_WIDTHS.0, BEAM_WIDTHS.1);
    let mut before = vec![Vec::new(); n];
    for &(u, v) in precedences {
        before[v].push(u);
    }
    let mut random = 0x2545_F491_4F6C_DD1Du64;
    let marks: Vec<u64> = (0..n)
        .map(|_| {
            random ^= random << 13;
            random ^= random >> 7;
            random ^= random << 17;
            random
        })
        .collect();
    let mut beam = vec![Prefix {
        order: Vec::new(),
        times: vec![None; n],
        key: (0.0, 0.0),
        set_mark: 0,
    }];
    for _ in 0..n {
        if Instant::now() >= deadline {
            return None;
        }
        let extensions = extensions_of(problem, zones, &beam, &before);
        beam = best_extensions(&beam, extensions, &marks, width);
    }
    let best = beam.into_iter().next()?;
    let times: Vec<Vec<f64>> = best.times.into_iter().collect::<Option<_>>()?;
    Some(Released {
        order: best.order,
        schedule: assignment_of(problem, times),
    })
}

/// A prefix of the beam with one more robot released.
struct Extension {
    /// The extended prefix's latest arrival and sum of arrivals.
    key: (f64, f64),
    /// Its prefix, by position in the beam.
    parent: usize,
    /// The robot released next.
    robot: usize,
    /// Its boundary times.
    times: Vec<f64>,
}

/// Every admissible one-robot extension of the beam's prefixes, earliest key first. A robot
/// under a start/goal rule is released only after the robots it must follow (`before`).
fn extensions_of(
    problem: &CoordinationProblem,
    zones: &ZonesByRobot,
    beam: &[Prefix],
    before: &[Vec<usize>],
) -> Vec<Extension> {
    let mut extensions = Vec::new();
    for (parent, prefix) in beam.iter().enumerate() {
        for (robot, leaders) in before.iter().enumerate() {
            if prefix.times[robot].is_some() || leaders.iter().any(|&u| prefix.times[u].is_none()) {
                continue;
            }
            let Some(times) = release_one(problem, zones, &prefix.times, robot) else {
                continue;
            };
            let arrival = times.last().copied().unwrap_or(0.0);
            extensions.push(Extension {
                key: (prefix.key.0.max(arrival), prefix.key.1 + arrival),
                parent,
                robot,
                times,
            });
        }
    }
    extensions.sort_by(|x, y| {
        x.key
            .0
            .total_cmp(&y.key.0)
            .then(x.key.1.total_cmp(&y.key.1))
    });
    extensions
}

/// The next beam: the first `width` of `extensions` (sorted), at most one per set of robots
/// and last three released (`marks`: one random mark per robot, XORed over a set).
fn best_extensions(
    beam: &[Prefix],
    extensions: Vec<Extension>,
    marks: &[u64],
    width: usize,
) -> Vec<Prefix> {
    let mut seen = std::collections::HashSet::new();
    let mut next = Vec::with_capacity(width);
    for e in extensions {
        let parent = &beam[e.parent];
        let set_mark = parent.set_mark ^ marks[e.robot];
        let recent: Vec<usize> = parent.order.iter().rev().take(2).copied().collect();
        if !seen.insert((set_mark, e.robot, recent)) {
            continue;
        }
        let mut prefix = parent.clone();
        prefix.order.push(e.robot);
        prefix.times[e.robot] = Some(e.times);
        prefix.key = e.key;
        prefix.set_mark = set_mark;
        next.push(prefix);
        if next.len() == width {
            break;
        }
    }
    next
}

/// Whether `order` lists every forced `(before, after)` pair in that order.
fn respects(order: &[usize], precedences: &[(usize, usize)]) -> bool {
    let mut position = vec![0; order.len()];
    for (p, &r) in order.iter().enumerate() {
        position[r] = p;
    }
    precedences.iter().all(|&(u, v)| position[u] < position[v])
}

/// Local search: move one robot to another place in the release order while that shortens
/// the makespan (first improvement, a bounded number of evaluations), until `target` or the
/// deadline, if any.
fn improve_by_insertion(
    problem: &CoordinationProblem,
    zones: &ZonesByRobot,
    precedences: &[(usize, usize)],
    (target, deadline): (f64, Option<Instant>),
    Released {
        mut order,
        schedule: mut best,
    }: Released,
) -> Released {
    const MAX_EVALUATIONS: usize = 4000;
    let n = order.len();
    let mut evaluations = 0;
    let mut improved = true;
    let in_time = || deadline.is_none_or(|d| Instant::now() < d);
    while improved && evaluations < MAX_EVALUATIONS && best.makespan() > target && in_time() {
        improved = false;
        'search: for from in 0..n {
            for to in 0..n {
                if from == to {
                    continue;
                }
                let mut candidate = order.clone();
                let robot = candidate.remove(from);
                candidate.insert(to, robot);
                if !respects(&candidate, precedences) {
                    continue;
                }
                evaluations += 1;
                if let Some(a) = release_indexed(problem, zones, &candidate)
                    && a.makespan() < best.makespan() - 1e-9
                {
                    order = candidate;
                    best = a;
                    improved = true;
                    break 'search;
                }
                if evaluations >= MAX_EVALUATIONS || !in_time() {
                    break 'search;
                }
            }
        }
    }
    Released {
        order,
        schedule: best,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn earliest_allowed_skips_overlapping_open_intervals() {
        assert_eq!(earliest_allowed(vec![]), 0.0);
        assert_eq!(
            earliest_allowed(vec![(-1.0, 2.0), (1.5, 4.0), (6.0, 7.0)]),
            4.0
        );
        // touching is allowed: an interval starting exactly at tau does not block it
        assert_eq!(earliest_allowed(vec![(0.0, 3.0)]), 0.0);
        assert_eq!(earliest_allowed(vec![(-5.0, f64::INFINITY)]), f64::INFINITY);
    }
}
