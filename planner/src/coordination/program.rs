//! The coordination MILP: the [`CoordinationProblem`] as a mixed-integer program with one
//! binary per undecided zone, every big-M derived from a feasible horizon, machine cuts of the
//! core cliques; solved through the solver-neutral [`lp`] layer.

use super::lp::{self, Program, ProgramSolution, SolveError, SolveSettings, SolveStatus, Var};
use super::{Assignment, CoordinationProblem, Order, PartialOrder};
use crate::segments::SegmentRange;
use std::time::Duration;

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
        let a_first = self.pair_decided(z, order);
        let i_is_a = pz.a == i;
        match (a_first, binary) {
            (Some(first), _) => (f64::from(u8::from(first == i_is_a)), 0.0, None),
            (None, Some(d)) if i_is_a => (0.0, 1.0, Some(d)),
            (None, Some(d)) => (1.0, -1.0, Some(d)),
            (None, None) => unreachable!("a free zone always has a binary"),
        }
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
            for (k, w) in r.segments().iter().enumerate() {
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
            match self.pair_decided(z, order) {
                Some(true) => p.at_least(&[(b_in, 1.0), (a_out, -1.0)], 0.0),
                Some(false) => p.at_least(&[(a_in, 1.0), (b_out, -1.0)], 0.0),
                None => {
                    // The pieces of one region share their lead's binary.
                    let d = match pair_binaries.get(pz.lead).copied().flatten() {
                        Some(d) if pz.lead < z => d,
                        _ => p.binary(),
                    };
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
            // robot first: r_out <= enters;  obstacle first: r_in >= leaves
            match self.obstacle_decided(z, order) {
                Some(true) => p.at_most(&[(r_out, 1.0)], oz.enters),
                Some(false) => p.at_least(&[(r_in, 1.0)], oz.leaves.min(f64::MAX)),
                None => {
                    let d = match obstacle_binaries.get(oz.lead).copied().flatten() {
                        Some(d) if oz.lead < z => d,
                        _ => p.binary(),
                    };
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
