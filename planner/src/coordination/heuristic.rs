//! A fast feasible schedule: robots are released one at a time in a priority order, each
//! driving its segments at minimum time after the shortest departure delay that keeps it out
//! of every zone while the robots released before it (and the moving obstacles) are inside.
//!
//! Its makespan is the horizon of every big-M, and it is the MIP start. Several priority orders
//! are tried (all respecting the start/goal rules); the best wins.

use super::{Assignment, CoordinationProblem, Order};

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
    for w in &r.segments {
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
    let n = problem.robots.len();
    let mut times: Vec<Option<Vec<f64>>> = vec![None; n];
    for &j in priority {
        let rj = &problem.robots[j];
        let occupancy = |first: usize, last: usize| Occupancy {
            enter: (first > 0).then(|| rj.head(first)),
            leave: (last + 1 < rj.boundaries() - 1).then(|| rj.head(last + 1)),
        };
        let mut intervals = Vec::new();
        for pz in zones.pairs[j].iter().map(|&z| &problem.pairs[z]) {
            let (me, my_range, other, other_range) = if pz.a == j {
                (pz.a, pz.on_a, pz.b, pz.on_b)
            } else if pz.b == j {
                (pz.b, pz.on_b, pz.a, pz.on_a)
            } else {
                continue;
            };
            debug_assert_eq!(me, j);
            let Some(t_other) = &times[other] else {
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
            .segments
            .first()
            .and_then(|w| w.max.map(|max| max - w.min));
        if !tau.is_finite() || linger.is_some_and(|l| tau > l + 1e-9) {
            return None;
        }
        times[j] = Some(times_for(problem, j, tau));
    }
    let times: Vec<Vec<f64>> = times.into_iter().collect::<Option<_>>()?;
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
    Some(Assignment {
        times,
        order: Order {
            a_first,
            robot_first,
        },
    })
}

/// Orders `0..n` by `key` (smaller first) subject to the forced precedences.
fn topological(
    n: usize,
    precedences: &[(usize, usize)],
    key: &dyn Fn(usize) -> f64,
) -> Option<Vec<usize>> {
    let mut indegree = vec![0usize; n];
    for &(_, v) in precedences {
        indegree[v] += 1;
    }
    let mut order = Vec::with_capacity(n);
    let mut ready: Vec<usize> = (0..n).filter(|&v| indegree[v] == 0).collect();
    while !ready.is_empty() {
        ready.sort_by(|a, b| key(*b).total_cmp(&key(*a)));
        let u = ready.pop()?;
        order.push(u);
        for &(x, v) in precedences {
            if x == u {
                indegree[v] -= 1;
                if indegree[v] == 0 {
                    ready.push(v);
                }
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
/// shorter): large aisle grids often reach it with the first order tried.
pub fn greedy_schedule(problem: &CoordinationProblem) -> Option<Assignment> {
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
    let mut best: Option<(Vec<usize>, Assignment)> = None;
    for k in &keys {
        let Some(order) = topological(n, &precedences, &|i| k[i]) else {
            continue;
        };
        let Some(a) = release_indexed(problem, &zones, &order) else {
            continue;
        };
        if best
            .as_ref()
            .is_none_or(|(_, b)| a.makespan() < b.makespan())
        {
            best = Some((order, a));
        }
        if best.as_ref().is_some_and(|(_, b)| b.makespan() <= target) {
            break;
        }
    }
    let best = best?;
    if best.1.makespan() <= target {
        return Some(best.1);
    }
    Some(improve_by_insertion(
        problem,
        &zones,
        &precedences,
        target,
        best,
    ))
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
/// the makespan (first improvement, a bounded number of evaluations), until `target`.
fn improve_by_insertion(
    problem: &CoordinationProblem,
    zones: &ZonesByRobot,
    precedences: &[(usize, usize)],
    target: f64,
    (mut order, mut best): (Vec<usize>, Assignment),
) -> Assignment {
    const MAX_EVALUATIONS: usize = 4000;
    let n = order.len();
    let mut evaluations = 0;
    let mut improved = true;
    while improved && evaluations < MAX_EVALUATIONS && best.makespan() > target {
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
                if evaluations >= MAX_EVALUATIONS {
                    break 'search;
                }
            }
        }
    }
    best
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
