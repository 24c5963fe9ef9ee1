//! Core cliques: robots whose pairwise zones share one core interval on each robot pass their
//! cores one at a time, like jobs on one machine. They give a structural lower bound without a
//! solve and valid machine cuts for the MILP.

use super::{CoordinationProblem, PairZone};
use crate::index_hash::{IndexMap, IndexSet};
use crate::parallel::{cores, map_on_threads};
use crate::segments::SegmentRange;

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
    /// For members `x, y`: the shortest time between one leaving its core and the other
    /// reaching its own, whoever goes first (the smaller of `passing[x][y]` and
    /// `passing[y][x]`); 0 where unknown. Filled by [`CoordinationProblem::new`] from the
    /// segment windows.
    pub changeover: Vec<Vec<f64>>,
    /// For members `x, y`: the shortest time from `x` leaving its core to `y` reaching its own
    /// when `x` passes their region first ([`CoordinationProblem::passing_gap`]), which it does
    /// exactly when it passes its core first; 0 where unknown.
    pub passing: Vec<Vec<f64>>,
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

    /// The best [`sequence_bound`] of every core clique of at most [`MAX_SEQUENCE_JOBS`]
    /// robots, from the robots' shortest times to their cores (`-inf` without one): a lower
    /// bound on this model's optimum, often far above [`CoordinationProblem::structural_bound`]
    /// on a hub.
    ///
    /// When to use: beside the structural bound where up to a second is affordable (a full
    /// plan, not a replan): it costs `2^n n^3` steps for a clique of `n` robots, about 0.15 s
    /// at 16 and 1.2 s at 18 (this 2-core VM, release).
    pub fn sequence_bound(&self) -> f64 {
        self.cliques
            .iter()
            .filter(|c| c.members.len() <= MAX_SEQUENCE_JOBS)
            .map(|c| {
                sequence_bound(
                    &self.jobs(c, |r, boundary| self.robots[r].head(boundary)),
                    &c.passing,
                )
            })
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The one-machine bound of a clique from the robots' shortest times to their cores
    /// ([`CoordinationProblem::machine_bound_with_heads`] at the earliest departures).
    pub(super) fn machine_bound(&self, clique: &CoreClique) -> f64 {
        self.machine_bound_with_heads(clique, |r, boundary| self.robots[r].head(boundary), None)
    }

    /// Every clique's passing and changeover times ([`CoreClique::passing`],
    /// [`CoreClique::changeover`]).
    pub(super) fn fill_changeovers(&mut self) {
        let mut regions = RegionPieces::default();
        for (z, pz) in self.pairs.iter().enumerate() {
            regions.entry(pz.lead).or_default().push(z);
        }
        let passing: Vec<Vec<Vec<f64>>> = self
            .cliques
            .iter()
            .map(|c| self.passing_gaps(c, &regions))
            .collect();
        for (clique, passing) in self.cliques.iter_mut().zip(passing) {
            let n = passing.len();
            clique.changeover = (0..n)
                .map(|x| (0..n).map(|y| passing[x][y].min(passing[y][x])).collect())
                .collect();
            clique.passing = passing;
        }
    }

    /// A clique's passing times: [`CoordinationProblem::passing_gap`] of every two members
    /// over the pieces of the region whose zone holds both cores (0 for a member and itself or
    /// without such a zone).
    fn passing_gaps(&self, clique: &CoreClique, regions: &RegionPieces) -> Vec<Vec<f64>> {
        let n = clique.members.len();
        let gap = |x: usize, y: usize| {
            let Some(z) = clique.zone_of[x.min(y)][x.max(y)].filter(|_| x != y) else {
                return 0.0;
            };
            let pieces = regions
                .get(&self.pairs[z].lead)
                .map_or(&[][..], Vec::as_slice);
            self.passing_gap(clique.members[x], clique.members[y], pieces)
        };
        (0..n)
            .map(|x| (0..n).map(|y| gap(x, y)).collect())
            .collect()
    }

    /// The shortest time from `first` (robot, core) leaving its core to `second` reaching its
    /// own when `first` passes the region of `pieces` (pair zones) first. Every piece of it
    /// that `first` leaves after its core and `second` enters before its core bounds it:
    /// `first` leaves the piece no earlier than its core exit plus the shortest time from there
    /// to the piece's exit, `second` enters it no earlier than that, and reaches its core no
    /// earlier than the shortest time after. The largest over those pieces is taken.
    ///
    /// Regression (hub12 with `--split-fill 10`): only the piece holding both cores was used,
    /// a short strip of a staircase, and hub12's structural bound fell from 41.15 s (boxes) to
    /// 27.25 s; with every piece, 35.35 s.
    fn passing_gap(
        &self,
        (first, first_core): (usize, SegmentRange),
        (second, second_core): (usize, SegmentRange),
        pieces: &[usize],
    ) -> f64 {
        let time = |r: usize, segments: std::ops::Range<usize>| {
            self.robots[r].shortest_between(segments.start, segments.end)
        };
        pieces
            .iter()
            .filter_map(|&p| {
                let pz = &self.pairs[p];
                let on = |r: usize| if pz.a == r { pz.on_a } else { pz.on_b };
                let (on_first, on_second) = (on(first), on(second));
                (on_first.last >= first_core.last && on_second.first <= second_core.first).then(
                    || {
                        time(first, first_core.last + 1..on_first.last + 1)
                            + time(second, on_second.first..second_core.first)
                    },
                )
            })
            .fold(0.0, f64::max)
    }

    /// The one-machine bound of a clique whose member `r` reaches its core (boundary
    /// `range.first`) no earlier than `head(r, range.first)`: the core passages are jobs on one
    /// machine with heads, processing times (the core times) and tails (the shortest time from
    /// core exit to arrival), and the clique's changeovers: [`one_machine_bound`], or with a
    /// `cutoff`, [`one_machine_bound_above`] (exact only when above it).
    ///
    /// When to use: with the earliest departures it is the structural bound; with a search
    /// node's earliest schedule as heads and its incumbent's makespan as `cutoff` it tells
    /// whether any completion of the node can beat the incumbent.
    pub(crate) fn machine_bound_with_heads(
        &self,
        clique: &CoreClique,
        head: impl Fn(usize, usize) -> f64,
        cutoff: Option<f64>,
    ) -> f64 {
        machine_sweep(&self.jobs(clique, head), &clique.changeover, cutoff)
    }

    /// A clique's members as jobs on one machine: `head(robot, core's first segment)`, core
    /// time, and the shortest time from the core's exit to the arrival.
    fn jobs(&self, clique: &CoreClique, head: impl Fn(usize, usize) -> f64) -> Vec<Job> {
        clique
            .members
            .iter()
            .map(|&(r, range)| Job {
                head: head(r, range.first),
                processing: self.core_time(r, range),
                tail: self.robots[r].tail(range.last + 1),
            })
            .collect()
    }

    /// Shortest time robot `r` needs for the segments of `range`.
    pub(super) fn core_time(&self, r: usize, range: SegmentRange) -> f64 {
        self.robots[r].shortest_between(range.first, range.last + 1)
    }
}

/// A job on one machine: it cannot start before `head`, occupies the machine for
/// `processing`, and the schedule ends at least `tail` after it leaves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Job {
    /// Earliest start, s.
    pub head: f64,
    /// Time on the machine, s.
    pub processing: f64,
    /// Shortest time from leaving the machine to the end, s.
    pub tail: f64,
}

/// A lower bound on the end of any schedule that runs `jobs` one at a time on one machine,
/// with at least `changeover[x][y]` (symmetric) between jobs `x` and `y` whenever both run, in
/// either order and whatever runs between them:
/// `max over job sets S (min head + sum of processing + MST of S + min tail)`. Without
/// changeovers it is the preemptive optimum (Carlier); with them, the sequence of `S` is a
/// path through `S`, never lighter than a minimum spanning tree of `S`. The largest sets are
/// those of a head and a tail threshold; all of them are tried. `-inf` without jobs.
///
/// When to use: bounding robots that pass one shared core one after another; the spanning
/// tree counts only for sets of at most [`MAX_TREE_JOBS`] jobs.
pub fn one_machine_bound(jobs: &[Job], changeover: &[Vec<f64>]) -> f64 {
    machine_sweep(jobs, changeover, None)
}

/// [`one_machine_bound`] where only whether it exceeds `cutoff` matters: a lower bound on every
/// schedule's end that exceeds `cutoff` exactly when [`one_machine_bound`] does (then it may be
/// below it: the sweep stops at the first set above `cutoff`).
///
/// When to use: pruning a branch and bound node against its incumbent. Sets that cannot beat
/// `cutoff` or the best set so far even with the tree of the previous set plus the new job's
/// cheapest changeover (the spanning tree grows by at most that) get no spanning tree, so most
/// sets cost one pass over their members.
pub fn one_machine_bound_above(jobs: &[Job], changeover: &[Vec<f64>], cutoff: f64) -> f64 {
    machine_sweep(jobs, changeover, Some(cutoff))
}

/// The sweep of [`one_machine_bound`] (`cutoff` `None`) and [`one_machine_bound_above`].
fn machine_sweep(jobs: &[Job], changeover: &[Vec<f64>], cutoff: Option<f64>) -> f64 {
    let cutoff_or = |bound: f64| cutoff.map_or(bound, |c| bound.max(c));
    // Latest head first: a sweep adds the jobs of ever lower head thresholds.
    let mut by_head: Vec<usize> = (0..jobs.len()).collect();
    by_head.sort_by(|&x, &y| jobs[y].head.total_cmp(&jobs[x].head));
    let mut bound = f64::NEG_INFINITY;
    let mut members = Vec::with_capacity(jobs.len());
    for (t, threshold) in jobs.iter().map(|j| j.tail).enumerate() {
        // Equal thresholds give equal sets.
        if jobs[..t].iter().any(|j| j.tail == threshold) {
            continue;
        }
        members.clear();
        let (mut work, mut tree_at_most) = (0.0, 0.0);
        for &k in by_head.iter().filter(|&&k| jobs[k].tail >= threshold) {
            work += jobs[k].processing;
            if !changeover.is_empty() {
                if let Some(cheapest) = members.iter().map(|&m| changeover[k][m]).reduce(f64::min) {
                    tree_at_most += cheapest;
                }
                members.push(k);
            }
            let fixed = jobs[k].head + work + threshold;
            if fixed + tree_at_most <= cutoff_or(bound) {
                continue;
            }
            let tree = spanning_tree_weight(&members, changeover);
            tree_at_most = tree;
            bound = bound.max(fixed + tree);
            if cutoff.is_some_and(|c| bound > c) {
                return bound;
            }
        }
    }
    bound
}

/// Cliques of at most this many jobs also get [`sequence_bound`] (its cost grows with
/// `2^n n^3`: about 220 million steps at 16 jobs, 1.5 billion and 100 MB at 18).
pub const MAX_SEQUENCE_JOBS: usize = 18;

/// A lower bound on the end of every sequence of `jobs` on one machine, keeping the
/// changeover between each job and the two before it (a job starts no earlier than its head
/// and than the end of each of the two plus their changeover: `changeover[x][y]` when `x` runs
/// before `y`, not necessarily `changeover[y][x]`), with the last job's tail:
/// Held and Karp's dynamic program over (jobs done, last two jobs), where the end of the job
/// before those two is bounded by the best sequence of the others ending with it. `-inf`
/// without jobs or with more than [`MAX_SEQUENCE_JOBS`].
///
/// When to use: a hub, where robots cross one centre and what orders them is how long
/// neighbours in the sequence must keep apart, which [`one_machine_bound`]'s spanning tree
/// undercounts (a robot crossing near its neighbour's line needs a long changeover even with
/// another robot between them).
pub fn sequence_bound(jobs: &[Job], changeover: &[Vec<f64>]) -> f64 {
    let n = jobs.len();
    if n == 0 || n > MAX_SEQUENCE_JOBS {
        return f64::NEG_INFINITY;
    }
    let gap: Vec<f64> = (0..n * n)
        .map(|k| {
            changeover
                .get(k / n)
                .and_then(|row| row.get(k % n))
                .copied()
                .unwrap_or(0.0)
        })
        .collect();
    let layers = Layers::new(n);
    // best[mask * n + j]: a lower bound on the end of a sequence of `mask` ending with `j`.
    let mut best = vec![f64::INFINITY; (1 << n) * n];
    for (j, job) in jobs.iter().enumerate() {
        best[(1 << j) * n + j] = job.head + job.processing;
    }
    // ends[rank(mask) * k * k + p * k + l] for the subsets of one size k: a lower bound on
    // the end of a sequence of `mask` ending with its `p`-th then its `l`-th job (by position
    // among its set bits, so a layer holds k^2 entries a subset, not n^2).
    let mut ends: Vec<f64> = Vec::new();
    for size in 2..=n {
        let mut next = vec![f64::INFINITY; layers.count(size) * size * size];
        let below = size - 1;
        for &mask in layers.masks(size) {
            let row = layers.rank(mask) * size * size;
            for (last_at, last) in bits(mask).enumerate() {
                let rest = mask & !(1 << last);
                let rest_row = layers.rank(rest) * below * below;
                for (prev_in_rest, prev) in bits(rest).enumerate() {
                    let before = rest & !(1 << prev);
                    let after_prev = gap[prev * n + last];
                    // The best over what came before `prev`: `prev`'s end (after that job)
                    // and that job's own end (after the others) both hold `last` back.
                    let held = if size == 2 {
                        best[rest * n + prev] + after_prev
                    } else {
                        bits(before)
                            .enumerate()
                            .map(|(at, pp)| {
                                let pp_in_rest = at + usize::from(pp > prev);
                                let prev_end =
                                    ends[rest_row + pp_in_rest * below + prev_in_rest] + after_prev;
                                let pp_end = best[before * n + pp] + gap[pp * n + last];
                                prev_end.max(pp_end)
                            })
                            .fold(f64::INFINITY, f64::min)
                    };
                    let end = jobs[last].head.max(held) + jobs[last].processing;
                    let prev_at = prev_in_rest + usize::from(prev > last);
                    next[row + prev_at * size + last_at] = end;
                    let slot = &mut best[mask * n + last];
                    *slot = slot.min(end);
                }
            }
        }
        ends = next;
    }
    let full = (1 << n) - 1;
    (0..n)
        .map(|j| best[full * n + j] + jobs[j].tail)
        .fold(f64::INFINITY, f64::min)
}

/// The set bits of `mask`, lowest first.
fn bits(mut mask: usize) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (mask != 0).then(|| {
            let bit = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            bit
        })
    })
}

/// The subsets of `n` jobs by size, each with its rank among those of its size.
struct Layers {
    /// Subsets of each size, in increasing order.
    by_size: Vec<Vec<usize>>,
    /// Each subset's rank within its size.
    rank: Vec<usize>,
}

impl Layers {
    /// Every subset of `n` jobs.
    fn new(n: usize) -> Layers {
        let mut by_size: Vec<Vec<usize>> = vec![Vec::new(); n + 1];
        let rank = (0..1usize << n)
            .map(|mask| {
                let size = mask.count_ones() as usize;
                by_size[size].push(mask);
                by_size[size].len() - 1
            })
            .collect();
        Layers { by_size, rank }
    }

    /// The subsets of `size` jobs.
    fn masks(&self, size: usize) -> &[usize] {
        &self.by_size[size]
    }

    /// How many subsets have `size` jobs.
    fn count(&self, size: usize) -> usize {
        self.by_size[size].len()
    }

    /// `mask`'s rank among the subsets of its size.
    fn rank(&self, mask: usize) -> usize {
        self.rank[mask]
    }
}

/// Sets larger than this get no spanning-tree term (its cost grows with the cube of the set).
pub const MAX_TREE_JOBS: usize = 24;

/// The weight of a minimum spanning tree of `members` under `weight` (Prim); 0 for sets
/// larger than [`MAX_TREE_JOBS`] or without weights.
fn spanning_tree_weight(members: &[usize], weight: &[Vec<f64>]) -> f64 {
    if members.len() < 2 || members.len() > MAX_TREE_JOBS || weight.is_empty() {
        return 0.0;
    }
    let mut nearest: Vec<f64> = members.iter().map(|&m| weight[members[0]][m]).collect();
    let mut in_tree = vec![false; members.len()];
    in_tree[0] = true;
    let mut total = 0.0;
    for _ in 1..members.len() {
        let Some((next, cost)) = nearest
            .iter()
            .enumerate()
            .filter(|(k, _)| !in_tree[*k])
            .min_by(|x, y| x.1.total_cmp(y.1))
            .map(|(k, c)| (k, *c))
        else {
            break;
        };
        in_tree[next] = true;
        total += cost;
        for (k, &m) in members.iter().enumerate() {
            nearest[k] = nearest[k].min(weight[members[next]][m]);
        }
    }
    total
}

/// The pair zones on one robot's path, for finding the robots whose zones overlap a range of
/// its segments.
struct ZonesOnRobot {
    /// (segments on this robot, the other robot), by first segment.
    entries: Vec<(SegmentRange, usize)>,
    /// The most segments any entry spans, less one.
    longest: usize,
}

impl ZonesOnRobot {
    /// The zones on each of `robots` robots.
    fn of(pairs: &[PairZone], robots: usize) -> Vec<ZonesOnRobot> {
        let mut entries: Vec<Vec<(SegmentRange, usize)>> = vec![Vec::new(); robots];
        for pz in pairs {
            entries[pz.a].push((pz.on_a, pz.b));
            entries[pz.b].push((pz.on_b, pz.a));
        }
        entries
            .into_iter()
            .map(|mut entries| {
                entries.sort_by_key(|(range, other)| (range.first, *other));
                let longest = entries
                    .iter()
                    .map(|(r, _)| r.last - r.first)
                    .max()
                    .unwrap_or(0);
                ZonesOnRobot { entries, longest }
            })
            .collect()
    }

    /// The other robots of the zones overlapping `range`, ascending, each once. Only entries
    /// starting at most `longest` segments before `range` can reach it.
    fn others_overlapping(&self, range: SegmentRange) -> Vec<usize> {
        let from = self
            .entries
            .partition_point(|(r, _)| r.first + self.longest < range.first);
        let mut others: Vec<usize> = self.entries[from..]
            .iter()
            .take_while(|(r, _)| r.first <= range.last)
            .filter(|(r, _)| r.last >= range.first)
            .map(|&(_, other)| other)
            .collect();
        others.sort_unstable();
        others.dedup();
        others
    }
}

/// The pair zones of each region (its pieces, ascending), by the region's lead zone.
type RegionPieces = IndexMap<usize, Vec<usize>>;

/// A pair zone as (zone index, range on the lower robot, range on the higher robot).
type PairZoneRanges = (usize, SegmentRange, SegmentRange);

/// The zones of each robot pair `(lower, higher)`.
type ZonesByPair = IndexMap<(usize, usize), Vec<PairZoneRanges>>;

/// Pair zones with the clique a seed zone grows into, before duplicates are dropped.
const PARALLEL_SEEDS: usize = 4096;

/// Greedy detection of core cliques: from every pair zone, add robots while every new pair has
/// a zone whose intervals overlap the current cores (which then shrink to the overlap).
/// Cliques of at least three robots are kept, each robot set once (the first seed's, in zone
/// order). Seeds grow on every core; the result does not depend on how many.
pub(super) fn find_core_cliques(pairs: &[PairZone], robots: usize) -> Vec<CoreClique> {
    let mut by_pair = ZonesByPair::default();
    for (z, pz) in pairs.iter().enumerate() {
        by_pair
            .entry((pz.a, pz.b))
            .or_default()
            .push((z, pz.on_a, pz.on_b));
    }
    let on_robot = ZonesOnRobot::of(pairs, robots);
    let grown = map_on_threads(pairs, cores(), PARALLEL_SEEDS, |seed| {
        grow_clique(seed, &by_pair, &on_robot)
    });
    let mut seen = IndexSet::default();
    let unique: Vec<Vec<(usize, SegmentRange)>> = grown
        .into_iter()
        .flatten()
        .filter(|members| seen.insert(members.iter().map(|(r, _)| *r).collect::<Vec<_>>()))
        .collect();
    map_on_threads(&unique, cores(), PARALLEL_SEEDS, |members| {
        complete_clique(members, &by_pair)
    })
    .into_iter()
    .flatten()
    .collect()
}

/// The members (robot and core, by robot) `seed` grows into, if at least three.
fn grow_clique(
    seed: &PairZone,
    by_pair: &ZonesByPair,
    on_robot: &[ZonesOnRobot],
) -> Option<Vec<(usize, SegmentRange)>> {
    let intersect = |x: SegmentRange, y: SegmentRange| {
        let first = x.first.max(y.first);
        let last = x.last.min(y.last);
        (first <= last).then_some(SegmentRange { first, last })
    };
    let mut members = vec![(seed.a, seed.on_a), (seed.b, seed.on_b)];
    // A robot joins only with zones overlapping both seed cores (the cores only shrink), so no
    // other robot needs looking at.
    let near_b = on_robot[seed.b].others_overlapping(seed.on_b);
    let candidates: Vec<usize> = on_robot[seed.a]
        .others_overlapping(seed.on_a)
        .into_iter()
        .filter(|k| near_b.binary_search(k).is_ok())
        .collect();
    for k in candidates {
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
        return None;
    }
    members.sort_by_key(|(r, _)| *r);
    Some(members)
}

/// The clique of `members` (by robot) with the zone of each member pair whose box holds both
/// (final) cores; `None` if a pair has no such zone.
fn complete_clique(members: &[(usize, SegmentRange)], by_pair: &ZonesByPair) -> Option<CoreClique> {
    let holds = |outer: SegmentRange, inner: SegmentRange| {
        outer.first <= inner.first && inner.last <= outer.last
    };
    let n = members.len();
    let mut zone_of = vec![vec![None; n]; n];
    for x in 0..n {
        for y in x + 1..n {
            let ((rx, cx), (ry, cy)) = (members[x], members[y]);
            zone_of[x][y] = Some(by_pair.get(&(rx, ry)).and_then(|zs| {
                zs.iter()
                    .find(|&&(_, on_x, on_y)| holds(on_x, cx) && holds(on_y, cy))
                    .map(|&(z, _, _)| z)
            })?);
        }
    }
    Some(CoreClique {
        members: members.to_vec(),
        zone_of,
        changeover: Vec::new(),
        passing: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` random jobs and changeovers of up to `longest_changeover` between them, the same
    /// both ways unless `directed`.
    fn random_jobs(
        rng: &mut crate::test_support::Uniform,
        n: usize,
        longest_changeover: f64,
        directed: bool,
    ) -> (Vec<Job>, Vec<Vec<f64>>) {
        let jobs: Vec<Job> = (0..n)
            .map(|_| Job {
                head: rng.next(0.0, 10.0),
                processing: rng.next(0.1, 4.0),
                tail: rng.next(0.0, 10.0),
            })
            .collect();
        let drawn: Vec<f64> = (0..n * n)
            .map(|_| rng.next(0.0, longest_changeover))
            .collect();
        let changeover = (0..n)
            .map(|x| {
                (0..n)
                    .map(|y| match (x == y, directed) {
                        (true, _) => 0.0,
                        (false, true) => drawn[x * n + y],
                        (false, false) => drawn[x.min(y) * n + x.max(y)],
                    })
                    .collect()
            })
            .collect();
        (jobs, changeover)
    }

    /// The end of the best sequence, by trying every order; a job starts no earlier than
    /// every earlier job's end plus their changeover.
    fn best_sequence(jobs: &[Job], changeover: &[Vec<f64>]) -> f64 {
        fn go(jobs: &[Job], c: &[Vec<f64>], done: &mut Vec<(usize, f64)>, end: f64) -> f64 {
            if done.len() == jobs.len() {
                return end;
            }
            let mut best = f64::INFINITY;
            for k in 0..jobs.len() {
                if done.iter().all(|(d, _)| *d != k) {
                    let start = done
                        .iter()
                        .map(|&(d, finish)| finish + c[d][k])
                        .fold(jobs[k].head, f64::max);
                    let finish = start + jobs[k].processing;
                    done.push((k, finish));
                    best = best.min(go(jobs, c, done, end.max(finish + jobs[k].tail)));
                    done.pop();
                }
            }
            best
        }
        go(jobs, changeover, &mut Vec::new(), f64::NEG_INFINITY)
    }

    /// Random instances of up to six jobs, with and without changeovers: the bound never
    /// exceeds the best sequence, is at least the bound of all jobs together and of every job
    /// alone, and is reached when the jobs are all alike.
    #[test]
    fn the_one_machine_bound_lies_below_every_sequence() {
        let mut rng = crate::test_support::Uniform(0x9e37_79b9_7f4a_7c15_u64);
        for case in 0..20_000 {
            let longest_changeover = if case % 2 == 1 { 1.0 } else { 0.0 };
            let (jobs, changeover) = random_jobs(&mut rng, 1 + case % 6, longest_changeover, false);
            let bound = one_machine_bound(&jobs, &changeover);
            let best = best_sequence(&jobs, &changeover);
            assert!(bound <= best + 1e-9, "{jobs:?}: bound {bound} above {best}");
            let min_head = jobs.iter().map(|j| j.head).fold(f64::INFINITY, f64::min);
            let min_tail = jobs.iter().map(|j| j.tail).fold(f64::INFINITY, f64::min);
            let total: f64 = jobs.iter().map(|j| j.processing).sum();
            assert!(bound >= min_head + total + min_tail - 1e-9, "{jobs:?}");
            for j in &jobs {
                assert!(bound >= j.head + j.processing + j.tail - 1e-9, "{jobs:?}");
            }
        }
        let alike = vec![
            Job {
                head: 1.0,
                processing: 2.0,
                tail: 3.0,
            };
            5
        ];
        let apart = vec![vec![0.5; 5]; 5];
        let none = vec![vec![0.0; 5]; 5];
        // Alike jobs in a row: 1 + 5 * 2 + 3, plus 4 changeovers of 0.5 when they count.
        assert!((one_machine_bound(&alike, &none) - 14.0).abs() < 1e-12);
        assert!((one_machine_bound(&alike, &apart) - 16.0).abs() < 1e-12);
        assert!((best_sequence(&alike, &apart) - 16.0).abs() < 1e-12);
    }

    /// Random instances of up to six jobs, with and without changeovers (in a quarter of them
    /// different each way, as a clique's passing times are): the sequence bound never exceeds
    /// the best sequence (every earlier job's changeover counted) and never falls below the
    /// best sequence that counts only each job's predecessor.
    #[test]
    fn the_sequence_bound_lies_below_every_sequence() {
        let mut rng = crate::test_support::Uniform(0x2545_f491_4f6c_dd1d_u64);
        for case in 0..20_000 {
            let longest_changeover = if case % 2 == 1 { 3.0 } else { 0.0 };
            let directed = case % 4 == 3;
            let (jobs, changeover) =
                random_jobs(&mut rng, 1 + case % 6, longest_changeover, directed);
            let bound = sequence_bound(&jobs, &changeover);
            let best = best_sequence(&jobs, &changeover);
            assert!(
                bound <= best + 1e-9,
                "{jobs:?} {changeover:?}: {bound} above {best}"
            );
            let min_tail = jobs.iter().map(|j| j.tail).fold(f64::INFINITY, f64::min);
            let without_tails: Vec<Job> = jobs.iter().map(|&j| Job { tail: 0.0, ..j }).collect();
            let neighbours_only = best_chain(&without_tails, &changeover) + min_tail;
            assert!(
                bound >= neighbours_only - 1e-9,
                "{jobs:?}: {bound} below {neighbours_only}"
            );
        }
    }

    /// With one tail for all, three jobs are a sequence's whole history: the bound is the best
    /// sequence. Pins the changeover two jobs back (a hub's neighbours, one robot apart).
    #[test]
    fn the_sequence_bound_is_exact_for_three_jobs_with_one_tail() {
        let mut rng = crate::test_support::Uniform(0x6a09_e667_f3bc_c908_u64);
        for case in 0..20_000 {
            let (mut jobs, changeover) = random_jobs(&mut rng, 1 + case % 3, 3.0, case % 2 == 1);
            let tail = rng.next(0.0, 10.0);
            for j in &mut jobs {
                j.tail = tail;
            }
            let bound = sequence_bound(&jobs, &changeover);
            let best = best_sequence(&jobs, &changeover);
            assert!(
                (bound - best).abs() < 1e-9,
                "{jobs:?} {changeover:?}: {bound} for {best}"
            );
        }
        // Two alike jobs that must keep 5 s apart, and one between them with no changeover:
        // the middle one does not make up for it (the last starts at 1 + 5 and ends at 7).
        let alike = vec![
            Job {
                head: 0.0,
                processing: 1.0,
                tail: 0.0,
            };
            3
        ];
        let mut apart = vec![vec![0.0; 3]; 3];
        apart[0][2] = 5.0;
        apart[2][0] = 5.0;
        assert!((sequence_bound(&alike, &apart) - 7.0).abs() < 1e-12);
    }

    /// The end of the best sequence when each job keeps its changeover to its predecessor
    /// only, by trying every order.
    fn best_chain(jobs: &[Job], changeover: &[Vec<f64>]) -> f64 {
        fn go(
            jobs: &[Job],
            c: &[Vec<f64>],
            done: &mut Vec<usize>,
            last: Option<(usize, f64)>,
        ) -> f64 {
            if done.len() == jobs.len() {
                return last.map_or(f64::NEG_INFINITY, |(k, end)| end + jobs[k].tail);
            }
            let mut best = f64::INFINITY;
            for k in 0..jobs.len() {
                if !done.contains(&k) {
                    let start =
                        last.map_or(jobs[k].head, |(p, end)| jobs[k].head.max(end + c[p][k]));
                    done.push(k);
                    best = best.min(go(jobs, c, done, Some((k, start + jobs[k].processing))));
                    done.pop();
                }
            }
            best
        }
        go(jobs, changeover, &mut Vec::new(), None)
    }

    /// The bound as its definition reads: every set of a head and a tail threshold, each with
    /// its spanning tree.
    fn bound_of_every_set(jobs: &[Job], changeover: &[Vec<f64>]) -> f64 {
        let mut bound = f64::NEG_INFINITY;
        for h in jobs.iter().map(|j| j.head) {
            for q in jobs.iter().map(|j| j.tail) {
                let set: Vec<usize> = (0..jobs.len())
                    .filter(|&k| jobs[k].head >= h && jobs[k].tail >= q)
                    .collect();
                if set.is_empty() {
                    continue;
                }
                let head = set
                    .iter()
                    .map(|&k| jobs[k].head)
                    .fold(f64::INFINITY, f64::min);
                let tail = set
                    .iter()
                    .map(|&k| jobs[k].tail)
                    .fold(f64::INFINITY, f64::min);
                let work: f64 = set.iter().map(|&k| jobs[k].processing).sum();
                bound = bound.max(head + work + spanning_tree_weight(&set, changeover) + tail);
            }
        }
        bound
    }

    /// Random instances of up to twelve jobs with changeovers: the sweep that skips sets
    /// whose tree cannot matter gives the bound of every set, and with a cutoff it exceeds the
    /// cutoff exactly when the bound does, never exceeding the bound.
    #[test]
    fn skipping_spanning_trees_keeps_the_one_machine_bound_and_its_cutoff_answer() {
        let mut rng = crate::test_support::Uniform(0x2545_f491_4f6c_dd1d_u64);
        let mut above = 0;
        for case in 0..20_000 {
            let (jobs, changeover) = random_jobs(&mut rng, 1 + case % 12, 3.0, false);
            let reference = bound_of_every_set(&jobs, &changeover);
            let bound = one_machine_bound(&jobs, &changeover);
            assert!(
                (bound - reference).abs() <= 1e-9,
                "{jobs:?}: {bound} vs {reference}"
            );
            let cutoff = reference + rng.next(-2.0, 2.0);
            let answer = one_machine_bound_above(&jobs, &changeover, cutoff);
            assert_eq!(
                answer > cutoff,
                reference > cutoff,
                "{jobs:?}, cutoff {cutoff}"
            );
            assert!(
                answer <= reference + 1e-9,
                "{jobs:?}: {answer} above {reference}"
            );
            above += usize::from(reference > cutoff);
        }
        // Both answers were asked for often.
        assert!(
            (5_000..15_000).contains(&above),
            "{above} of 20000 above the cutoff"
        );
    }
}
