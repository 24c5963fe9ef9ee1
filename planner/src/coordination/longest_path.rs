//! Earliest times under difference constraints `t[to] >= t[from] + weight`, with node 0 the
//! origin at time 0: longest paths from the origin, by a work list (Bellman-Ford-Moore).
//!
//! When to use: any schedule of fixed decisions timed at its earliest, say a crossing
//! order's events ([`super::precedence`]) or the samples of a free-speed motion
//! ([`super::free_speeds`]). Only the nodes whose times changed are looked at again, so
//! adding constraints to a solved system costs what they move.

use std::collections::VecDeque;

/// Times closer than this are equal, s.
pub(crate) const TIME_TOLERANCE: f64 = 1e-9;

/// The memory of one propagation, kept between calls: which nodes are queued, how often each
/// was improved.
#[derive(Debug, Default)]
pub(crate) struct WorkList {
    queued: Vec<bool>,
    visits: Vec<usize>,
    queue: VecDeque<usize>,
}

impl WorkList {
    /// Raises `times` (one per node) to the earliest that keep every constraint, where
    /// `leaving(u)` lists the constraints out of node `u` as `(to, weight)`, starting from
    /// the nodes `seeds` (every node whose out-constraints `times` may not keep yet).
    /// `false` if there is no such schedule: a positive cycle (a node improved more often
    /// than there are nodes), the origin pushed off time 0, or a time above `cap`.
    pub(crate) fn propagate<I>(
        &mut self,
        leaving: impl Fn(usize) -> I,
        seeds: impl IntoIterator<Item = usize>,
        times: &mut [f64],
        cap: f64,
    ) -> bool
    where
        I: Iterator<Item = (usize, f64)>,
    {
        let nodes = times.len();
        self.queued.clear();
        self.queued.resize(nodes, false);
        self.visits.clear();
        self.visits.resize(nodes, 0);
        self.queue.clear();
        for u in seeds {
            if !self.queued[u] {
                self.queued[u] = true;
                self.queue.push_back(u);
            }
        }
        while let Some(u) = self.queue.pop_front() {
            self.queued[u] = false;
            self.visits[u] += 1;
            if self.visits[u] > nodes {
                return false;
            }
            for (to, weight) in leaving(u) {
                let t = times[u] + weight;
                if t > times[to] + TIME_TOLERANCE {
                    if t > cap || (to == 0 && t > TIME_TOLERANCE) {
                        return false;
                    }
                    times[to] = t;
                    if !self.queued[to] {
                        self.queued[to] = true;
                        self.queue.push_back(to);
                    }
                }
            }
        }
        times.first().is_none_or(|&t0| t0 <= TIME_TOLERANCE)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The edges of a small graph as `leaving`.
    fn graph(
        edges: &[(usize, usize, f64)],
    ) -> impl Fn(usize) -> std::vec::IntoIter<(usize, f64)> + '_ {
        move |u| {
            edges
                .iter()
                .filter(|e| e.0 == u)
                .map(|e| (e.1, e.2))
                .collect::<Vec<_>>()
                .into_iter()
        }
    }

    #[test]
    fn the_longest_chain_sets_each_time() {
        let edges = [
            (0, 1, 1.0),
            (1, 2, 2.0),
            (0, 2, 0.5),
            (2, 3, 1.0),
            (1, 3, 5.0),
        ];
        let mut times = vec![0.0; 4];
        assert!(WorkList::default().propagate(graph(&edges), 0..4, &mut times, f64::INFINITY));
        assert_eq!(times, vec![0.0, 1.0, 3.0, 6.0]);
    }

    #[test]
    fn a_positive_cycle_has_no_schedule() {
        let edges = [(0, 1, 1.0), (1, 2, 1.0), (2, 1, 0.0)];
        let mut times = vec![0.0; 3];
        assert!(!WorkList::default().propagate(graph(&edges), 0..3, &mut times, f64::INFINITY));
        let looping = [(0, 1, 1.0), (1, 2, 1.0), (2, 1, -0.5)];
        let mut times = vec![0.0; 3];
        assert!(!WorkList::default().propagate(graph(&looping), 0..3, &mut times, f64::INFINITY));
    }

    #[test]
    fn a_deadline_before_the_earliest_time_pushes_the_origin_off_zero() {
        // t[1] >= 2 and t[1] <= 1 (0 >= t[1] - 1).
        let edges = [(0, 1, 2.0), (1, 0, -1.0)];
        let mut times = vec![0.0; 2];
        assert!(!WorkList::default().propagate(graph(&edges), 0..2, &mut times, f64::INFINITY));
    }

    #[test]
    fn a_time_above_the_cap_fails_and_one_below_it_does_not() {
        let edges = [(0, 1, 2.0)];
        let mut times = vec![0.0; 2];
        assert!(!WorkList::default().propagate(graph(&edges), 0..2, &mut times, 1.5));
        let mut times = vec![0.0; 2];
        assert!(WorkList::default().propagate(graph(&edges), 0..2, &mut times, 2.5));
    }

    #[test]
    fn seeds_of_a_solved_system_move_only_what_the_new_constraint_moves() {
        let mut edges = vec![(0, 1, 1.0), (1, 2, 1.0), (0, 3, 1.0)];
        let mut times = vec![0.0; 4];
        let mut work = WorkList::default();
        assert!(work.propagate(graph(&edges), 0..4, &mut times, f64::INFINITY));
        edges.push((3, 2, 4.0));
        assert!(work.propagate(graph(&edges), [3], &mut times, f64::INFINITY));
        assert_eq!(times, vec![0.0, 1.0, 5.0, 1.0]);
    }
}
