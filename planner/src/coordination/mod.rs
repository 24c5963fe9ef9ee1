//! Choosing who passes each collision zone first, and when every robot reaches every segment
//! boundary: the coordination problem of `planner/METHOD.md` section 3 and its solvers.
//!
//! - [`problem`]: the problem ([`CoordinationProblem`]) for a [`TimingModel`], its zones
//!   ([`PairZone`], [`ObstacleZone`]) and the one rule of which side of a zone is already
//!   decided; orders and assignments.
//! - [`precedence`]: the primary solver. With every zone's order fixed the problem is a system
//!   of difference constraints, timed by longest paths in the precedence graph; on top of it a
//!   branch and bound over the open zones and a critical-path local search.
//! - [`program`]: the same problem as a MILP (one binary per undecided zone, big-Ms from a
//!   feasible horizon, machine cuts), the fallback when the search is not exhausted.
//! - [`cliques`]: core cliques, their structural lower bound and machine cuts.
//! - [`kinodynamic`]: the lower bound in the space domain, where a waiting robot must also slow
//!   down and speed up within its limits.
//! - [`free_speeds`]: a schedule for a fixed order whose boundary speeds are free, from the
//!   kinodynamic program's motion.
//! - [`heuristic`]: a feasible schedule fast (robots released one by one in priority orders):
//!   the MILP's horizon and start.
//! - [`strategy`]: which method runs first and for how long ([`strategy::solve_exactly`]).
//! - [`lp`]: the solver-neutral program and its good_lp backends (the only good_lp user).

pub mod cliques;
pub mod free_speeds;
pub mod heuristic;
pub mod kinodynamic;
pub mod longest_path;
pub mod lp;
pub mod precedence;
pub mod problem;
pub mod program;
pub mod strategy;

pub use cliques::{CoreClique, Job, one_machine_bound};
pub use problem::{
    Assignment, CoordinationProblem, ObstacleZone, Order, PairZone, PartialOrder, ProblemError,
    RemainderStarts, RobotTiming, SegmentWindow, TimingModel,
};
pub use program::CoordinationSolution;
