//! A coordination problem with its crossing order fixed is a system of difference constraints
//! (`t_v >= t_u + w`): segment windows, "a leaves before b enters", obstacle windows. Its
//! earliest schedule, every boundary as early as it can be, is the longest path from the
//! origin (time 0) in the precedence graph, found without a solver; it minimises every
//! boundary time at once, so also the makespan. A positive cycle means the order admits no
//! schedule.
//!
//! When to use: [`earliest_schedule`] times a fixed order (what the order LP of
//! [`CoordinationProblem::compact`](super::CoordinationProblem::compact) does, in
//! microseconds); [`search_free_zones`] finds the best order when only a few zones are open,
//! as in replanning, where the running order is kept for unchanged robots: a depth-first
//! branch and bound on the zones the current earliest schedule violates, each node bounded by
//! its earliest makespan (the classic disjunctive-graph search of job-shop scheduling); with
//! every zone open it solves the whole order problem, and an exhausted search without a
//! schedule proves there is none. [`improve_critical_path`] improves a schedule by re-deciding
//! the orders on its critical path, within a deadline.

use super::longest_path::{TIME_TOLERANCE, WorkList};
use super::{Assignment, CoordinationProblem, Order, PartialOrder};
use std::time::Instant;

/// `t[to] >= t[from] + weight`.
#[derive(Debug, Clone, Copy)]
struct Edge {
    from: usize,
    to: usize,
    weight: f64,
}

/// Who passes one zone first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ZoneRef {
    /// Pair zone `z`; `true`: robot `a` first.
    Pair(usize, bool),
    /// Obstacle zone `z`; `true`: the robot first.
    Obstacle(usize, bool),
}

/// The precedence graph: node 0 is the origin (time 0), then one node per segment boundary.
struct Graph<'a> {
    problem: &'a CoordinationProblem,
    first_node: Vec<usize>,
    nodes: usize,
    base: Vec<Edge>,
    /// The zone decisions among `base`, with their edges.
    decided: Vec<(ZoneRef, Edge)>,
    /// `base` sorted by tail node (stable); the edges leaving node `u` are
    /// `out[out_start[u]..out_start[u + 1]]`.
    out: Vec<Edge>,
    /// Where each node's edges start in `out`, and their end (`nodes + 1` entries).
    out_start: Vec<usize>,
    /// [`Graph::propagate`]'s buffers, kept between calls (a search propagates once per node).
    scratch: std::cell::RefCell<WorkList>,
}

/// `sorted` (edges sorted by their tail node) with `added` merged in, still sorted; of edges
/// with the same tail, those of `sorted` come first, then those of `added` in their order.
fn with_edges(sorted: &[Edge], added: &[Edge]) -> Vec<Edge> {
    let mut added = added.to_vec();
    added.sort_by_key(|e| e.from);
    let mut merged = Vec::with_capacity(sorted.len() + added.len());
    let (mut i, mut j) = (0, 0);
    while i < sorted.len() || j < added.len() {
        if j == added.len() || (i < sorted.len() && sorted[i].from <= added[j].from) {
            merged.push(sorted[i]);
            i += 1;
        } else {
            merged.push(added[j]);
            j += 1;
        }
    }
    merged
}

impl<'a> Graph<'a> {
    /// Windows, departures at time 0, and the zones `fixed` decides (forced rules always).
    fn new(problem: &'a CoordinationProblem, fixed: &PartialOrder) -> Graph<'a> {
        let mut first_node = Vec::with_capacity(problem.robots.len());
        let mut nodes = 1;
        for r in &problem.robots {
            first_node.push(nodes);
            nodes += r.boundaries();
        }
        let mut graph = Graph {
            problem,
            first_node,
            nodes,
            base: Vec::new(),
            decided: Vec::new(),
            out: Vec::new(),
            out_start: Vec::new(),
            scratch: Default::default(),
        };
        for (i, r) in problem.robots.iter().enumerate() {
            let start = graph.node(i, 0);
            // Departure at time 0: t_i0 >= 0 and 0 >= t_i0.
            graph.base.push(Edge {
                from: 0,
                to: start,
                weight: 0.0,
            });
            graph.base.push(Edge {
                from: start,
                to: 0,
                weight: 0.0,
            });
            for (k, w) in r.segments().iter().enumerate() {
                let (u, v) = (graph.node(i, k), graph.node(i, k + 1));
                graph.base.push(Edge {
                    from: u,
                    to: v,
                    weight: w.min,
                });
                if let Some(max) = w.max {
                    graph.base.push(Edge {
                        from: v,
                        to: u,
                        weight: -max,
                    });
                }
            }
        }
        let decided: Vec<ZoneRef> = (0..problem.pairs.len())
            .filter_map(|z| {
                problem
                    .pair_decided(z, Some(fixed))
                    .map(|f| ZoneRef::Pair(z, f))
            })
            .chain((0..problem.obstacles.len()).filter_map(|z| {
                problem
                    .obstacle_decided(z, Some(fixed))
                    .map(|f| ZoneRef::Obstacle(z, f))
            }))
            .collect();
        for d in decided {
            let e = graph.edge(d);
            graph.base.push(e);
            graph.decided.push((d, e));
        }
        // Adjacency by tail node; the stable sort keeps each node's edges in their order.
        graph.out = graph.base.clone();
        graph.out.sort_by_key(|e| e.from);
        graph.out_start = (0..=graph.nodes)
            .map(|u| graph.out.partition_point(|e| e.from < u))
            .collect();
        graph
    }

    /// The zone decisions on a longest path to the latest arrival of `times` (this graph's
    /// earliest schedule): the orders that hold the makespan up.
    fn critical_zones(&self, times: &[f64]) -> Vec<ZoneRef> {
        let last = |i: usize| self.node(i, self.problem.robots[i].boundaries() - 1);
        let Some(mut node) = (0..self.problem.robots.len())
            .map(last)
            .max_by(|a, b| times[*a].total_cmp(&times[*b]))
        else {
            return Vec::new();
        };
        let tight = |e: &Edge, node: usize| {
            e.to == node && (times[e.from] + e.weight - times[node]).abs() <= 1e3 * TIME_TOLERANCE
        };
        let mut visited = vec![false; self.nodes];
        let mut zones = Vec::new();
        while node != 0 && !visited[node] {
            visited[node] = true;
            if let Some((zone, e)) = self.decided.iter().find(|(_, e)| tight(e, node)) {
                zones.push(*zone);
                node = e.from;
            } else if let Some(e) = self.base.iter().find(|e| tight(e, node) && e.from != 0) {
                node = e.from;
            } else {
                break;
            }
        }
        zones
    }

    fn node(&self, robot: usize, boundary: usize) -> usize {
        self.first_node[robot] + boundary
    }

    /// The constraint of one decision.
    fn edge(&self, d: ZoneRef) -> Edge {
        match d {
            ZoneRef::Pair(z, a_first) => {
                let pz = &self.problem.pairs[z];
                let (first, first_range, second, second_range) = if a_first {
                    (pz.a, pz.on_a, pz.b, pz.on_b)
                } else {
                    (pz.b, pz.on_b, pz.a, pz.on_a)
                };
                Edge {
                    from: self.node(first, first_range.last + 1),
                    to: self.node(second, second_range.first),
                    weight: 0.0,
                }
            }
            ZoneRef::Obstacle(z, robot_first) => {
                let oz = &self.problem.obstacles[z];
                if robot_first {
                    // r_out <= enters, i.e. 0 >= r_out - enters.
                    Edge {
                        from: self.node(oz.robot, oz.on_robot.last + 1),
                        to: 0,
                        weight: -oz.enters,
                    }
                } else {
                    Edge {
                        from: 0,
                        to: self.node(oz.robot, oz.on_robot.first),
                        weight: oz.leaves,
                    }
                }
            }
        }
    }

    /// The earliest schedule of the graph alone (longest paths from the origin), `None` if
    /// there is none (a positive cycle, or the origin pushed off time 0).
    fn earliest(&self) -> Option<Vec<f64>> {
        let mut times = vec![0.0; self.nodes];
        let every_node: Vec<usize> = (0..self.nodes).collect();
        self.propagate(&[], &every_node, &mut times, f64::INFINITY)
            .then_some(times)
    }

    /// The earliest schedule with the edges `extra` (sorted by their tail node,
    /// [`with_edges`]) added, from `times` that already keep every edge but those leaving
    /// `seeds` (a parent's times: its child only adds constraints). `false` if there is no
    /// schedule, or none with every time below `cap`.
    ///
    /// A work list (Bellman-Ford-Moore): only the nodes whose times changed are looked at
    /// again, so a child of a search node costs what its new decisions move.
    fn propagate(&self, extra: &[Edge], seeds: &[usize], times: &mut [f64], cap: f64) -> bool {
        let leaving = move |u: usize| {
            let first = extra.partition_point(|e| e.from < u);
            let leaving_extra = extra[first..].iter().take_while(move |e| e.from == u);
            self.out[self.out_start[u]..self.out_start[u + 1]]
                .iter()
                .chain(leaving_extra)
                .map(|e| (e.to, e.weight))
        };
        self.scratch
            .borrow_mut()
            .propagate(leaving, seeds.iter().copied(), times, cap)
    }

    /// Whether a core clique's one-machine bound with the earliest entries of `times` (this
    /// graph's earliest schedule, or any node's) exceeds `cutoff`: then no schedule keeping the
    /// node's decisions ends by `cutoff`.
    fn machine_bound_exceeds(&self, times: &[f64], cutoff: f64) -> bool {
        self.problem.cliques.iter().any(|c| {
            self.problem.machine_bound_with_heads(
                c,
                |r, boundary| times[self.node(r, boundary)],
                Some(cutoff),
            ) > cutoff
        })
    }

    /// The search's objective: the makespan, then the sum of arrival times (so robots off the
    /// critical path are not delayed for nothing). Both only grow as constraints are added, so
    /// a node's value bounds every schedule below it.
    fn objective(&self, times: &[f64]) -> (f64, f64) {
        objective_of_arrivals(
            (0..self.problem.robots.len())
                .map(|i| times[self.node(i, self.problem.robots[i].boundaries() - 1)]),
        )
    }

    /// The constraints of one decision on every piece of its region (what a branch adds).
    fn region_edges(&self, d: ZoneRef) -> impl Iterator<Item = Edge> + '_ {
        let pieces: Vec<ZoneRef> = match d {
            ZoneRef::Pair(z, first) => self
                .problem
                .pair_pieces(z)
                .map(|y| ZoneRef::Pair(y, first))
                .collect(),
            ZoneRef::Obstacle(z, first) => self
                .problem
                .obstacle_pieces(z)
                .map(|y| ZoneRef::Obstacle(y, first))
                .collect(),
        };
        pieces.into_iter().map(|piece| self.edge(piece))
    }

    /// Entry and exit times of both parties of a pair zone.
    fn pair_windows(&self, z: usize, times: &[f64]) -> ((f64, f64), (f64, f64)) {
        let pz = &self.problem.pairs[z];
        (
            (
                times[self.node(pz.a, pz.on_a.first)],
                times[self.node(pz.a, pz.on_a.last + 1)],
            ),
            (
                times[self.node(pz.b, pz.on_b.first)],
                times[self.node(pz.b, pz.on_b.last + 1)],
            ),
        )
    }

    /// The earliest open zone both parties occupy at once in `times`, as the decision to try
    /// first (whoever enters first passes first) and its alternative.
    fn first_conflict(
        &self,
        open_pairs: &[usize],
        open_obstacles: &[usize],
        times: &[f64],
    ) -> Option<(ZoneRef, ZoneRef)> {
        let mut best: Option<(f64, ZoneRef, ZoneRef)> = None;
        let mut consider = |at: f64, try_first: ZoneRef, other: ZoneRef| {
            if best.is_none_or(|(t, _, _)| at < t) {
                best = Some((at, try_first, other));
            }
        };
        let a_passes_first = |z: usize| {
            let ((_, a_out), (b_in, _)) = self.pair_windows(z, times);
            a_out <= b_in + TIME_TOLERANCE
        };
        for &z in open_pairs {
            let ((a_in, a_out), (b_in, b_out)) = self.pair_windows(z, times);
            if a_out > b_in + TIME_TOLERANCE && b_out > a_in + TIME_TOLERANCE {
                let a_first = a_in <= b_in;
                consider(
                    a_in.min(b_in),
                    ZoneRef::Pair(z, a_first),
                    ZoneRef::Pair(z, !a_first),
                );
            } else if a_passes_first(z) != a_passes_first(self.problem.pairs[z].lead) {
                // Clear of both, but on the other side than its region's lead: one decision
                // per region, so this is a conflict too.
                let a_first = a_passes_first(self.problem.pairs[z].lead);
                consider(
                    a_in.min(b_in),
                    ZoneRef::Pair(z, a_first),
                    ZoneRef::Pair(z, !a_first),
                );
            }
        }
        for &z in open_obstacles {
            let oz = &self.problem.obstacles[z];
            let (r_in, r_out) = (
                times[self.node(oz.robot, oz.on_robot.first)],
                times[self.node(oz.robot, oz.on_robot.last + 1)],
            );
            let robot_passes_first = |y: usize| {
                let o = &self.problem.obstacles[y];
                times[self.node(o.robot, o.on_robot.last + 1)] <= o.enters + TIME_TOLERANCE
            };
            let clear = !(r_out > oz.enters + TIME_TOLERANCE && oz.leaves > r_in + TIME_TOLERANCE);
            if !clear || robot_passes_first(z) != robot_passes_first(oz.lead) {
                let robot_first = if clear {
                    robot_passes_first(oz.lead)
                } else {
                    r_in <= oz.enters
                };
                consider(
                    r_in.min(oz.enters),
                    ZoneRef::Obstacle(z, robot_first),
                    ZoneRef::Obstacle(z, !robot_first),
                );
            }
        }
        best.map(|(_, a, b)| (a, b))
    }

    /// The assignment of a conflict-free `times`: fixed zones as fixed, open ones as timed.
    fn assignment(&self, fixed: &PartialOrder, times: &[f64]) -> Assignment {
        let p = self.problem;
        // An open region is passed the way its lead piece is: conflict-free times pass every
        // piece of a region on the same side (its pieces overlap, `zones::pieces`).
        let a_first = (0..p.pairs.len())
            .map(|z| {
                self.problem
                    .pair_decided(z, Some(fixed))
                    .unwrap_or_else(|| {
                        let ((_, a_out), (b_in, _)) = self.pair_windows(p.pairs[z].lead, times);
                        a_out <= b_in + TIME_TOLERANCE
                    })
            })
            .collect();
        let robot_first = (0..p.obstacles.len())
            .map(|z| {
                self.problem
                    .obstacle_decided(z, Some(fixed))
                    .unwrap_or_else(|| {
                        let oz = &p.obstacles[p.obstacles[z].lead];
                        times[self.node(oz.robot, oz.on_robot.last + 1)]
                            <= oz.enters + TIME_TOLERANCE
                    })
            })
            .collect();
        Assignment {
            times: (0..p.robots.len())
                .map(|i| {
                    (0..p.robots[i].boundaries())
                        .map(|k| times[self.node(i, k)])
                        .collect()
                })
                .collect(),
            order: Order {
                a_first,
                robot_first,
            },
        }
    }
}

/// The earliest schedule of a fixed crossing order (forced start/goal rules applied whatever
/// `order` says), or `None` if the order admits no schedule.
pub fn earliest_schedule(problem: &CoordinationProblem, order: &Order) -> Option<Assignment> {
    let fixed = PartialOrder::all(order);
    let graph = Graph::new(problem, &fixed);
    graph
        .earliest()
        .map(|times| graph.assignment(&fixed, &times))
}

/// What a search minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchObjective {
    /// The makespan, then the sum of arrival times (so robots off the critical path are not
    /// delayed for nothing): for schedules that will be driven.
    MakespanThenArrivals,
    /// The makespan alone: for proving a lower bound, where a schedule as long as the best
    /// one found proves nothing more, so every node that cannot be shorter is pruned.
    Makespan,
}

impl SearchObjective {
    /// Whether objective value `a` (makespan, sum of arrival times) is better than `b`.
    fn improves(self, a: (f64, f64), b: (f64, f64)) -> bool {
        const SUM_TOLERANCE: f64 = 1e-6;
        let shorter = a.0 < b.0 - TIME_TOLERANCE;
        match self {
            SearchObjective::MakespanThenArrivals => {
                shorter || (a.0 <= b.0 + TIME_TOLERANCE && a.1 < b.1 - SUM_TOLERANCE)
            }
            SearchObjective::Makespan => shorter,
        }
    }

    /// The latest time a node's schedule may reach and still improve on makespan `best`.
    fn cutoff(self, best: f64) -> f64 {
        match self {
            SearchObjective::MakespanThenArrivals => best + TIME_TOLERANCE,
            SearchObjective::Makespan => best - TIME_TOLERANCE,
        }
    }
}

/// The result of [`search_free_zones`].
#[derive(Debug, Clone)]
pub struct FreeZoneSearch {
    /// The best schedule found (its earliest timing), `None` if none.
    pub best: Option<Assignment>,
    /// Whether the search was exhausted: the schedule is optimal among those keeping the
    /// fixed zones, and if there is none, none exists.
    pub complete: bool,
    /// Search nodes visited.
    pub nodes: usize,
}

/// The shortest-makespan schedule (then the smallest sum of arrival times) that keeps every
/// zone `keep` fixes, choosing the free ones by depth-first branch and bound until `deadline`
/// (then the best found so far). With every zone free it solves the whole order problem.
pub fn search_free_zones(
    problem: &CoordinationProblem,
    keep: &PartialOrder,
    deadline: Instant,
) -> FreeZoneSearch {
    let objective = SearchObjective::MakespanThenArrivals;
    search(problem, keep, deadline, None, objective, &|_| {})
}

/// [`search_free_zones`] minimising `objective`, among schedules no longer than `within` (a
/// known schedule's makespan: everything longer is pruned, and the result is the same as
/// without it if such a schedule exists; with [`SearchObjective::Makespan`], among schedules
/// shorter than it, so an exhausted search without a schedule proves `within` optimal),
/// telling `on_better` the makespan of every schedule shorter than the ones before and than
/// `within` (a progress display, the time to a good schedule).
pub fn search_free_zones_reporting(
    problem: &CoordinationProblem,
    keep: &PartialOrder,
    deadline: Instant,
    within: Option<f64>,
    objective: SearchObjective,
    on_better: &(dyn Fn(f64) + Sync),
) -> FreeZoneSearch {
    let beat = within.map(|makespan| (makespan, f64::INFINITY));
    search(problem, keep, deadline, beat, objective, on_better)
}

/// A node of [`search`]: the decisions it adds to the kept order and their earliest schedule.
struct Node {
    /// The constraints of its decisions, sorted by tail node ([`with_edges`]).
    decisions: Vec<Edge>,
    /// Its earliest schedule, per graph node.
    times: Vec<f64>,
}

impl Node {
    /// The child that also takes `decision`, `None` if it has no schedule with every time
    /// below `cap`.
    fn child(&self, graph: &Graph, decision: ZoneRef, cap: f64) -> Option<Node> {
        let added: Vec<Edge> = graph.region_edges(decision).collect();
        let decisions = with_edges(&self.decisions, &added);
        let seeds: Vec<usize> = added.iter().map(|e| e.from).collect();
        let mut times = self.times.clone();
        if !graph.propagate(&decisions, &seeds, &mut times, cap) {
            return None;
        }
        Some(Node { decisions, times })
    }
}

/// [`search_free_zones`], finding only schedules better than `beat` when given.
fn search(
    problem: &CoordinationProblem,
    keep: &PartialOrder,
    deadline: Instant,
    beat: Option<(f64, f64)>,
    objective: SearchObjective,
    on_better: &(dyn Fn(f64) + Sync),
) -> FreeZoneSearch {
    let graph = Graph::new(problem, keep);
    let open_pairs: Vec<usize> = (0..problem.pairs.len())
        .filter(|&z| problem.pair_decided(z, Some(keep)).is_none())
        .collect();
    let open_obstacles: Vec<usize> = (0..problem.obstacles.len())
        .filter(|&z| problem.obstacle_decided(z, Some(keep)).is_none())
        .collect();
    let Some(root) = graph.earliest() else {
        return FreeZoneSearch {
            best: None,
            complete: true,
            nodes: 1,
        };
    };
    let mut best: Option<((f64, f64), Vec<f64>)> = None;
    let mut stack = vec![Node {
        decisions: Vec::new(),
        times: root,
    }];
    let (mut nodes, mut complete) = (0usize, true);
    while let Some(node) = stack.pop() {
        nodes += 1;
        if nodes.is_multiple_of(64) && Instant::now() >= deadline {
            complete = false;
            break;
        }
        let value = graph.objective(&node.times);
        let to_beat = best.as_ref().map(|(b, _)| *b).or(beat);
        if to_beat.is_some_and(|b| {
            !objective.improves(value, b)
                || graph.machine_bound_exceeds(&node.times, objective.cutoff(b.0))
        }) {
            continue;
        }
        let Some((try_first, alternative)) =
            graph.first_conflict(&open_pairs, &open_obstacles, &node.times)
        else {
            if to_beat.is_none_or(|b| value.0 < b.0 - TIME_TOLERANCE) {
                on_better(value.0);
            }
            best = Some((value, node.times));
            continue;
        };
        // A child is worth keeping only if it can beat the best schedule so far.
        let cap = to_beat.map_or(f64::INFINITY, |(m, _)| objective.cutoff(m));
        // Pushed last, explored first.
        for decision in [alternative, try_first] {
            if let Some(child) = node.child(&graph, decision, cap) {
                stack.push(child);
            }
        }
    }
    FreeZoneSearch {
        best: best.map(|(_, times)| graph.assignment(keep, &times)),
        complete,
        nodes,
    }
}

/// The search objective of a schedule (see `Graph::objective`).
fn objective_of(a: &Assignment) -> (f64, f64) {
    objective_of_arrivals(a.times.iter().map(|t| t[t.len() - 1]))
}

/// The makespan and the sum of the arrival times.
fn objective_of_arrivals(arrivals: impl Iterator<Item = f64>) -> (f64, f64) {
    arrivals.fold((0.0, 0.0), |(m, sum), t| (f64::max(m, t), sum + t))
}

/// The result of [`improve_critical_path`].
#[derive(Debug, Clone)]
pub struct Improved {
    /// The best schedule found.
    pub assignment: Assignment,
    /// Steps that improved it.
    pub steps: usize,
    /// Whether the search ended by exhausting the neighbourhood of every body the critical
    /// path can reach: the makespan is then optimal for the whole problem.
    pub proven_optimal: bool,
}

/// Improves a feasible schedule by local search until no step helps or `deadline`. The bodies
/// on a longest path to the latest arrival are the neighbourhood: every zone among them is
/// opened (all other orders kept) and re-decided by branch and bound, bounded by the current
/// schedule. If that finds nothing better, the neighbourhood grows by every robot sharing a
/// zone with it, up to all the robots the critical path can reach; a better schedule is taken
/// and the search restarts from its own longest path.
///
/// When to use: after a kept-order replan, to win back makespan the running order costs.
pub fn improve_critical_path(
    problem: &CoordinationProblem,
    start: Assignment,
    deadline: Instant,
) -> Improved {
    let n = problem.robots.len();
    let mut best = start;
    let mut steps = 0;
    let mut proven_optimal = false;
    'restart: while Instant::now() < deadline {
        let order = PartialOrder::all(&best.order);
        let graph = Graph::new(problem, &order);
        let Some(times) = graph.earliest() else {
            break;
        };
        let mut members = vec![false; n];
        for zone in graph.critical_zones(&times) {
            match zone {
                ZoneRef::Pair(z, _) => {
                    members[problem.pairs[z].a] = true;
                    members[problem.pairs[z].b] = true;
                }
                ZoneRef::Obstacle(z, _) => members[problem.obstacles[z].robot] = true,
            }
        }
        if !members.contains(&true) {
            // The latest robot drives alone at its fastest: nothing to win.
            proven_optimal = true;
            break;
        }
        loop {
            let mut open = order.clone();
            for (y, p) in problem.pairs.iter().enumerate() {
                if members[p.a] && members[p.b] {
                    open.a_first[y] = None;
                }
            }
            for (y, o) in problem.obstacles.iter().enumerate() {
                if members[o.robot] {
                    open.robot_first[y] = None;
                }
            }
            let current = objective_of(&best);
            let objective = SearchObjective::MakespanThenArrivals;
            let outcome = search(problem, &open, deadline, Some(current), objective, &|_| {});
            if let Some(assignment) = outcome.best {
                best = assignment;
                steps += 1;
                continue 'restart;
            }
            if !outcome.complete {
                break 'restart;
            }
            // Nothing better among these bodies: take in their neighbours.
            let mut grown = members.clone();
            for p in &problem.pairs {
                if members[p.a] || members[p.b] {
                    grown[p.a] = true;
                    grown[p.b] = true;
                }
            }
            if grown == members {
                proven_optimal = true;
                break 'restart;
            }
            members = grown;
        }
    }
    Improved {
        assignment: best,
        steps,
        proven_optimal,
    }
}
