//! A small solver-neutral mixed-integer program and its backends. This is the only module that
//! touches good_lp, so a good_lp upgrade or another backend stays local to this file.
//!
//! Backends: `microlp` (pure Rust, the default build) and `highs` (cargo feature `highs`).

use good_lp::solvers::{
    Solution as _, SolutionStatus, SolverModel, WithInitialSolution, WithMipGap, WithTimeLimit,
};
use good_lp::{Expression, ProblemVariables, Variable, variable};
use std::time::{Duration, Instant};

/// A variable of a [`Program`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Var(pub usize);

#[derive(Debug, Clone)]
struct VarDef {
    lo: f64,
    hi: f64,
    binary: bool,
}

/// One linear constraint `lo <= sum(coef * var) <= hi`.
#[derive(Debug, Clone)]
struct Row {
    terms: Vec<(Var, f64)>,
    lo: f64,
    hi: f64,
}

/// A minimisation problem over continuous and binary variables.
#[derive(Debug, Clone, Default)]
pub struct Program {
    vars: Vec<VarDef>,
    rows: Vec<Row>,
    objective: Vec<(Var, f64)>,
}

impl Program {
    /// A continuous variable in `[lo, hi]`.
    pub fn continuous(&mut self, lo: f64, hi: f64) -> Var {
        self.vars.push(VarDef {
            lo,
            hi,
            binary: false,
        });
        Var(self.vars.len() - 1)
    }

    /// Narrows variable `v`'s bounds to their intersection with `[lo, hi]`.
    pub fn restrict(&mut self, v: Var, lo: f64, hi: f64) {
        let def = &mut self.vars[v.0];
        def.lo = def.lo.max(lo);
        def.hi = def.hi.min(hi).max(def.lo);
    }

    /// A binary variable.
    pub fn binary(&mut self) -> Var {
        self.vars.push(VarDef {
            lo: 0.0,
            hi: 1.0,
            binary: true,
        });
        Var(self.vars.len() - 1)
    }

    /// Adds `sum(terms) >= lo`.
    pub fn at_least(&mut self, terms: &[(Var, f64)], lo: f64) {
        self.rows.push(Row {
            terms: terms.to_vec(),
            lo,
            hi: f64::INFINITY,
        });
    }

    /// Adds `sum(terms) <= hi`.
    pub fn at_most(&mut self, terms: &[(Var, f64)], hi: f64) {
        self.rows.push(Row {
            terms: terms.to_vec(),
            lo: f64::NEG_INFINITY,
            hi,
        });
    }

    /// Adds `lo <= sum(terms) <= hi` (an equality when `lo == hi`).
    pub fn between(&mut self, terms: &[(Var, f64)], lo: f64, hi: f64) {
        self.rows.push(Row {
            terms: terms.to_vec(),
            lo,
            hi,
        });
    }

    /// Sets the objective `minimise sum(terms)`.
    pub fn minimise(&mut self, terms: Vec<(Var, f64)>) {
        self.objective = terms;
    }

    /// Number of variables.
    pub fn var_count(&self) -> usize {
        self.vars.len()
    }

    /// Number of binary variables.
    pub fn binary_count(&self) -> usize {
        self.vars.iter().filter(|v| v.binary).count()
    }

    /// Number of constraints.
    pub fn row_count(&self) -> usize {
        self.rows.len()
    }

    /// Largest violation of any bound or constraint by `values` (0 when feasible).
    pub fn violation(&self, values: &[f64]) -> f64 {
        let mut worst: f64 = 0.0;
        for (v, def) in values.iter().zip(&self.vars) {
            worst = worst.max(def.lo - v).max(v - def.hi);
            if def.binary {
                worst = worst.max((v - v.round()).abs());
            }
        }
        for row in &self.rows {
            let sum: f64 = row.terms.iter().map(|(var, c)| c * values[var.0]).sum();
            worst = worst.max(row.lo - sum).max(sum - row.hi);
        }
        worst
    }

    /// Objective value of `values`.
    pub fn objective_value(&self, values: &[f64]) -> f64 {
        self.objective
            .iter()
            .map(|(var, c)| c * values[var.0])
            .sum()
    }
}

/// Which solver runs the program.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// microlp, pure Rust (always available).
    #[default]
    Microlp,
    /// HiGHS (cargo feature `highs`).
    #[cfg(feature = "highs")]
    Highs,
}

impl Backend {
    /// Name as shown to users.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Microlp => "microlp",
            #[cfg(feature = "highs")]
            Backend::Highs => "highs",
        }
    }

    /// Every backend of this build.
    pub fn all() -> &'static [Backend] {
        &[
            Backend::Microlp,
            #[cfg(feature = "highs")]
            Backend::Highs,
        ]
    }
}

/// Settings of one solve.
#[derive(Debug, Clone)]
pub struct SolveSettings {
    /// Solver backend.
    pub backend: Backend,
    /// Wall-clock limit; on expiry the best solution found is returned.
    pub time_limit: Duration,
    /// Relative MIP gap at which the search may stop.
    pub mip_gap: f64,
}

impl SolveSettings {
    /// These settings with the time spent since `started` taken off the limit: for a solve
    /// that shares one time limit with the work before it.
    pub fn remaining_after(&self, started: std::time::Instant) -> SolveSettings {
        SolveSettings {
            time_limit: self.time_limit.saturating_sub(started.elapsed()),
            ..self.clone()
        }
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolveStatus {
    /// Proven optimal.
    Optimal,
    /// Stopped within the requested MIP gap.
    GapLimit,
    /// Stopped by the time limit with a feasible solution; not proven optimal.
    TimeLimit,
}

impl SolveStatus {
    /// Name as shown in reports.
    pub fn name(self) -> &'static str {
        match self {
            SolveStatus::Optimal => "optimal",
            SolveStatus::GapLimit => "gap_limit",
            SolveStatus::TimeLimit => "time_limit",
        }
    }
}

/// A solution of a [`Program`].
#[derive(Debug, Clone)]
pub struct ProgramSolution {
    /// Value of every variable, by index.
    pub values: Vec<f64>,
    /// How the solve ended.
    pub status: SolveStatus,
    /// Objective value of `values`.
    pub objective: f64,
    /// Best proven bound on the optimum (`None` if the backend does not report one).
    pub best_bound: Option<f64>,
    /// Wall time of the solve.
    pub elapsed: Duration,
}

/// Why a solve gave no solution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// The program has no feasible point.
    #[error("the program is infeasible")]
    Infeasible,
    /// The time limit expired before any feasible solution was found.
    #[error("no feasible solution within the time limit")]
    NoSolutionInTime,
    /// The solver failed.
    #[error("solver error: {0}")]
    Solver(String),
}

fn resolution_error(e: good_lp::ResolutionError) -> SolveError {
    match e {
        good_lp::ResolutionError::Infeasible => SolveError::Infeasible,
        good_lp::ResolutionError::Other(msg)
            if msg.contains("Time limit") || msg.contains("NoSolutionFound") =>
        {
            SolveError::NoSolutionInTime
        }
        other => SolveError::Solver(other.to_string()),
    }
}

/// The good_lp form of a program.
fn to_good_lp(
    p: &Program,
    start: Option<&[f64]>,
) -> (
    ProblemVariables,
    Vec<Variable>,
    Expression,
    Vec<good_lp::Constraint>,
) {
    let mut pv = ProblemVariables::new();
    let vars: Vec<Variable> = p
        .vars
        .iter()
        .enumerate()
        .map(|(i, def)| {
            let mut d = if def.binary {
                variable().binary()
            } else {
                variable().min(def.lo).max(def.hi)
            };
            if let Some(s) = start {
                d = d.initial(s[i]);
            }
            pv.add(d)
        })
        .collect();
    let expr =
        |terms: &[(Var, f64)]| -> Expression { terms.iter().map(|(v, c)| *c * vars[v.0]).sum() };
    let objective = expr(&p.objective);
    let mut constraints = Vec::with_capacity(p.rows.len());
    for row in &p.rows {
        let e = expr(&row.terms);
        if row.lo == row.hi {
            constraints.push(e.eq(row.lo));
            continue;
        }
        if row.lo.is_finite() {
            constraints.push(e.clone().geq(row.lo));
        }
        if row.hi.is_finite() {
            constraints.push(e.leq(row.hi));
        }
    }
    (pv, vars, objective, constraints)
}

fn status_of(s: SolutionStatus) -> SolveStatus {
    match s {
        SolutionStatus::Optimal => SolveStatus::Optimal,
        SolutionStatus::GapLimit => SolveStatus::GapLimit,
        SolutionStatus::TimeLimit => SolveStatus::TimeLimit,
    }
}

/// Applies the time limit, MIP gap and starting point, adds the constraints and solves.
fn configure_and_solve<M>(
    model: M,
    vars: &[Variable],
    start: Option<&[f64]>,
    constraints: Vec<good_lp::Constraint>,
    settings: &SolveSettings,
) -> Result<(Vec<f64>, SolveStatus, M::Solution), SolveError>
where
    M: SolverModel<Error = good_lp::ResolutionError>
        + WithTimeLimit
        + WithMipGap
        + WithInitialSolution,
{
    let mut model = model
        .with_time_limit(settings.time_limit.as_secs_f64())
        .with_mip_gap(settings.mip_gap as f32)
        .map_err(|e| SolveError::Solver(e.to_string()))?;
    if let Some(s) = start {
        model = model.with_initial_solution(vars.iter().zip(s).map(|(v, x)| (*v, *x)));
    }
    for c in constraints {
        model.add_constraint(c);
    }
    let solution = model.solve().map_err(resolution_error)?;
    let values = vars.iter().map(|v| solution.value(*v)).collect();
    Ok((values, status_of(solution.status()), solution))
}

/// Solves `program`, optionally from a feasible starting point.
pub fn solve(
    program: &Program,
    start: Option<&[f64]>,
    settings: &SolveSettings,
) -> Result<ProgramSolution, SolveError> {
    let started = Instant::now();
    let (pv, vars, objective, constraints) = to_good_lp(program, start);
    let (values, status, best_bound) = match settings.backend {
        Backend::Microlp => {
            let model = pv.minimise(objective).using(good_lp::microlp);
            let (values, status, solution) =
                configure_and_solve(model, &vars, start, constraints, settings)?;
            (values, status, solution.into_inner().stats().best_bound)
        }
        #[cfg(feature = "highs")]
        Backend::Highs => {
            let model = pv.minimise(objective).using(good_lp::highs).set_threads(1);
            let (values, status, _) =
                configure_and_solve(model, &vars, start, constraints, settings)?;
            // good_lp does not expose HiGHS's dual bound; an optimal solve proves its own value.
            let bound = (status == SolveStatus::Optimal).then(|| program.objective_value(&values));
            (values, status, bound)
        }
    };
    let objective = program.objective_value(&values);
    Ok(ProgramSolution {
        values,
        status,
        objective,
        best_bound,
        elapsed: started.elapsed(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> SolveSettings {
        SolveSettings {
            backend: Backend::Microlp,
            time_limit: Duration::from_secs(10),
            mip_gap: 0.0,
        }
    }

    #[test]
    fn disjunction_picks_the_cheaper_side() {
        // minimise c with c >= x + 3, c >= y + 1, and either x >= y + 1 or y >= x + 3
        let mut p = Program::default();
        let (x, y, c) = (
            p.continuous(0.0, 100.0),
            p.continuous(0.0, 100.0),
            p.continuous(0.0, 100.0),
        );
        let d = p.binary();
        p.at_least(&[(c, 1.0), (x, -1.0)], 3.0);
        p.at_least(&[(c, 1.0), (y, -1.0)], 1.0);
        // x - y >= 1 - M (1 - d);  y - x >= 3 - M d
        p.at_least(&[(x, 1.0), (y, -1.0), (d, -50.0)], 1.0 - 50.0);
        p.at_least(&[(y, 1.0), (x, -1.0), (d, 50.0)], 3.0);
        p.minimise(vec![(c, 1.0)]);
        let s = solve(&p, None, &settings()).expect("feasible");
        assert_eq!(s.status, SolveStatus::Optimal);
        // d = 1: x >= y + 1, c >= x + 3 >= 4 (y = 0, x = 1); d = 0: y >= x + 3, c >= y + 1 >= 4
        assert!((s.objective - 4.0).abs() < 1e-6, "{}", s.objective);
        assert!(p.violation(&s.values) < 1e-6);
        assert!(s.best_bound.is_some_and(|b| (b - 4.0).abs() < 1e-6));
    }

    #[test]
    fn infeasible_program_is_reported() {
        let mut p = Program::default();
        let x = p.continuous(0.0, 1.0);
        p.at_least(&[(x, 1.0)], 2.0);
        p.minimise(vec![(x, 1.0)]);
        assert_eq!(
            solve(&p, None, &settings()).err(),
            Some(SolveError::Infeasible)
        );
    }
}
