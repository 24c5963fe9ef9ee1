//! Solver strategies over a [`CoordinationProblem`]: which exact method runs first, and how
//! the MILP takes over when the search is not exhausted.

use super::lp::{SolveError, SolveSettings, SolveStatus};
use super::precedence::{SearchObjective, search_free_zones_reporting};
use super::{Assignment, CoordinationProblem, CoordinationSolution, PartialOrder};
use std::time::Instant;

/// Solves an order problem to optimality as fast as this machine can: the precedence-graph
/// branch and bound over every zone for half the time limit (it solves the same program as
/// the MILP, exactly, without a solver; an exhausted search proves its optimum, or that there
/// is none); if it is not exhausted by then, the MILP for the rest of the time, started from
/// the best schedule found so far (or `start`) with its makespan as the horizon. Same contract
/// as [`CoordinationProblem::solve`]; the search minimises `objective` (the MILP the makespan
/// alone); `on_schedule` is told the makespan of every better schedule the search finds, and
/// of the MILP's when it beats them.
pub fn solve_exactly(
    problem: &CoordinationProblem,
    horizon: f64,
    start: Option<&Assignment>,
    settings: &SolveSettings,
    objective: SearchObjective,
    on_schedule: &(dyn Fn(f64) + Sync),
) -> Result<CoordinationSolution, SolveError> {
    let started = Instant::now();
    let found = search_free_zones_reporting(
        problem,
        &PartialOrder::open(problem),
        started + settings.time_limit / 2,
        start.map(Assignment::makespan),
        objective,
        on_schedule,
    );
    let binaries = problem.free_zone_count();
    let incumbent = match (found.best, start) {
        (Some(best), _) if found.complete => {
            let makespan = best.makespan();
            return Ok(CoordinationSolution {
                makespan,
                assignment: best,
                status: SolveStatus::Optimal,
                best_bound: Some(makespan),
                elapsed: started.elapsed(),
                binaries,
            });
        }
        // Nothing within the start's makespan but the start itself (a rounding edge).
        (None, Some(s)) if found.complete => {
            return Ok(CoordinationSolution {
                makespan: s.makespan(),
                assignment: s.clone(),
                status: SolveStatus::Optimal,
                best_bound: Some(s.makespan()),
                elapsed: started.elapsed(),
                binaries,
            });
        }
        (None, None) if found.complete => return Err(SolveError::Infeasible),
        (Some(best), Some(s)) if s.makespan() < best.makespan() => Some(s.clone()),
        (Some(best), _) => Some(best),
        (None, s) => s.cloned(),
    };
    let settings = settings.remaining_after(started);
    let horizon = incumbent.as_ref().map_or(horizon, Assignment::makespan);
    let kept = |a: Assignment, best_bound: Option<f64>| CoordinationSolution {
        makespan: a.makespan(),
        assignment: a,
        status: SolveStatus::TimeLimit,
        best_bound,
        elapsed: started.elapsed(),
        binaries,
    };
    match (
        problem.solve(horizon, incumbent.as_ref(), &settings),
        incumbent,
    ) {
        // The MILP may end worse than the search's schedule (a start it did not use).
        (Ok(milp), Some(a)) if milp.makespan > a.makespan() + 1e-9 => Ok(kept(a, milp.best_bound)),
        (Ok(milp), incumbent) => {
            if incumbent.is_none_or(|a| milp.makespan < a.makespan() - 1e-9) {
                on_schedule(milp.makespan);
            }
            Ok(CoordinationSolution {
                elapsed: started.elapsed(),
                ..milp
            })
        }
        (Err(SolveError::NoSolutionInTime), Some(a)) => Ok(kept(a, None)),
        (Err(e), _) => Err(e),
    }
}
