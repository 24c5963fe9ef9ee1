//! Core cliques: robots whose pairwise zones share one core interval on each robot pass their
//! cores one at a time, like jobs on one machine. They give a structural lower bound without a
//! solve and valid machine cuts for the MILP.

use super::{CoordinationProblem, PairZone};
use crate::segments::SegmentRange;
use std::collections::HashMap;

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

impl CoordinationProblem {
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
    pub(super) fn machine_bound(&self, clique: &CoreClique) -> f64 {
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
    pub(super) fn core_time(&self, r: usize, range: SegmentRange) -> f64 {
        self.robots[r].segments[range.first..=range.last]
            .iter()
            .map(|w| w.min)
            .sum()
    }
}

/// A pair zone as (zone index, range on the lower robot, range on the higher robot).
type PairZoneRanges = (usize, SegmentRange, SegmentRange);

/// Greedy detection of core cliques: from every pair zone, add robots while every new pair has
/// a zone whose intervals overlap the current cores (which then shrink to the overlap).
/// Cliques of at least three robots are kept, each robot set once.
pub(super) fn find_core_cliques(pairs: &[PairZone], robots: usize) -> Vec<CoreClique> {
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
