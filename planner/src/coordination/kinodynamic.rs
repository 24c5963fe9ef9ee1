//! The kinodynamic lower bound: the crossing-order problem in the space domain, where a robot
//! that waits must also slow down and speed up again within its limits
//! (`planner/METHOD.md` section 3.1).
//!
//! The segment models bound a waiting robot's time by its speed ceiling alone: it may stop and
//! restart at full speed at once. Here every path is sampled (every [`DEFAULT_SAMPLE_STEP`]
//! metres and at every zone end); the variables are the time `t` and the squared speed `E` at
//! each sample. Between two samples:
//! - `-2 d ds <= E1 - E0 <= 2 a ds` (no motion changes speed faster), `E <= ceiling(s)^2`;
//! - `t1 - t0 >= T_min(E0, E1)`, the shortest traversal of the pair with those end speeds
//!   (accelerate, perhaps cruise, brake). `T_min` is convex in `(E0, E1)`
//!   (`t_min_is_convex_in_the_squared_end_speeds` checks it on random pairs), so its tangent
//!   planes lie below it: they are added as cuts where a solution breaks it (Kelley), and any
//!   set of them keeps the program a relaxation.
//!
//! Each zone's order is a binary (shared by the pieces of one region), with big-Ms from a
//! feasible schedule's makespan. Every real schedule satisfies every constraint, so the
//! program's optimum, and the best bound of any stopped solve, is a valid lower bound on the
//! makespan; the schedule it starts from is its first incumbent.
//!
//! [`improving_motion`] is the same program used the other way: one step of sequential linear
//! programming towards a faster motion of a fixed order, its speeds held near a real motion's
//! where the tangents are accurate, with the slowest traversal of each pair linearised too
//! (a local model, not a relaxation); [`free_speeds`](super::free_speeds) times its speeds
//! exactly.
//!
//! When to use: with the crossing order fixed ([`Orders::OfStart`], `plan --order-bound`) it
//! bounds what any motion keeping that order could achieve: how much free boundary speeds
//! could still win (measured: nothing to 0.26 % on the bundled scenarios). Over every order
//! ([`Orders::Every`]) it is a valid bound too, but a robot may still linger at speed between
//! samples (the convex hull of "slow down or stop" admits it), and on the bundled scenarios it
//! gives the segment bound again; `plan` does not run it.

use super::lp::{Program, SolveSettings, SolveStatus, Var, solve};
use crate::zones::{Other, Zone};
use kinofleet_shared::Fleet;
use kinofleet_shared::dynamics::Limits;
use kinofleet_shared::profile::Profile;
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Default spacing of the samples along each path, m (zone ends come on top).
pub const DEFAULT_SAMPLE_STEP: f64 = 0.5;

/// Default number of cutting-plane rounds.
pub const DEFAULT_ROUNDS: usize = 8;

/// Weight of each robot's arrival beside the makespan in [`improving_motion`]'s objective: the
/// robots off the critical path are drawn early too, so a step's speeds are not arbitrary
/// where the makespan does not care.
const ARRIVAL_WEIGHT: f64 = 1e-3;

/// The trust region of [`improving_motion`] at trust 0, as a share of `v_max^2`.
const SAME_SPEED_SHARE: f64 = 1e-6;

/// Samples closer than this are one sample, m.
const SAME_PLACE: f64 = 1e-6;

/// A pair crossed faster than `T_min` by at most this is accepted, s.
const CUT_TOLERANCE: f64 = 1e-5;

/// Tangent points below this squared speed are moved up to it (the gradient is infinite at
/// rest; the tangent is valid wherever it touches), m^2/s^2.
const SLOWEST_TANGENT: f64 = 1e-6;

/// Settings of the bound.
#[derive(Debug, Clone)]
pub struct KinodynamicConfig {
    /// Spacing of the regular samples, m.
    pub sample_step: f64,
    /// Largest number of cutting-plane rounds.
    pub rounds: usize,
    /// Solver settings of each round (its time limit is for all rounds together).
    pub solve: SolveSettings,
}

/// The bound and how it was found.
#[derive(Debug, Clone, PartialEq)]
pub struct KinodynamicBound {
    /// The proven lower bound on the makespan (the largest best bound of the rounds), s.
    pub bound: f64,
    /// How the last round's solve ended.
    pub status: SolveStatus,
    /// Whether the cuts converged (the last solution keeps `T_min` on every pair).
    pub converged: bool,
    /// Rounds solved.
    pub rounds: usize,
    /// Samples over all paths.
    pub samples: usize,
    /// Order binaries.
    pub binaries: usize,
    /// Wall time.
    pub elapsed: Duration,
}

/// Why no bound came out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinodynamicError {
    /// A robot's phases are not a valid profile.
    #[error("robot {robot:?}: {reason}")]
    BadProfile {
        /// Robot id.
        robot: String,
        /// What is wrong.
        reason: String,
    },
    /// The solver gave no solution and no bound.
    #[error("solver: {0}")]
    Solve(#[from] super::lp::SolveError),
}

/// Which crossing orders the bound ranges over.
#[derive(Debug, Clone, PartialEq)]
pub enum Orders {
    /// Every order: one binary per region (the bound on any schedule).
    Every,
    /// The starting schedule's: how much faster any motion keeping its order could be.
    OfStart,
}

/// One sample of a robot's motion in the program's solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Arc length, m.
    pub s: f64,
    /// When the robot passes it, s.
    pub t: f64,
    /// Its speed there, m/s.
    pub v: f64,
}

/// The lower bound on the makespan of any motion of `fleet` (whose zones are `zones`) with
/// the crossing orders `orders`, starting from the valid schedule `start` (one profile per
/// robot: the big-Ms' horizon, the first cuts and, when its order is allowed, the first
/// incumbent).
pub fn lower_bound(
    fleet: &Fleet,
    zones: &[Zone],
    start: &[Profile],
    orders: &Orders,
    config: &KinodynamicConfig,
) -> Result<KinodynamicBound, KinodynamicError> {
    let started = Instant::now();
    let horizon = start.iter().map(Profile::arrival_time).fold(0.0, f64::max);
    let samples = samples(fleet, zones, config.sample_step);
    let mut model = SpaceModel::new(fleet, &samples, horizon);
    let of_start = orders_of(fleet, zones, start);
    model.add_orders(fleet, zones, &of_start, *orders == Orders::OfStart);
    // The starting schedule is a feasible point: the first cuts and incumbent.
    let warm = model.warm_start(start, &of_start);
    model.tangents_at(&warm, true);
    let deadline = started + config.solve.time_limit;
    let mut best = 0.0_f64;
    let mut rounds = 0;
    let mut converged = false;
    let mut status = SolveStatus::Optimal;
    while rounds < config.rounds {
        let Some(solved) = solve_until(&model.program, &warm, deadline, &config.solve) else {
            break;
        };
        let solution = match solved {
            Ok(solution) => solution,
            // Out of time in a later round: the earlier rounds' bound stands.
            Err(super::lp::SolveError::NoSolutionInTime) if rounds > 0 => {
                status = SolveStatus::TimeLimit;
                break;
            }
            Err(e) => return Err(e.into()),
        };
        rounds += 1;
        status = solution.status;
        if let Some(b) = solution.best_bound {
            best = best.max(b);
        }
        converged = !model.tangents_at(&solution.values, false);
        if converged || status != SolveStatus::Optimal {
            break;
        }
    }
    Ok(KinodynamicBound {
        bound: best,
        status,
        converged,
        rounds,
        samples: samples.iter().map(Vec::len).sum(),
        binaries: model.program.binary_count(),
        elapsed: started.elapsed(),
    })
}

/// One step of sequential linear programming for the crossing order `given`, from `current`
/// (a valid motion keeping it): the program with every squared speed within `trust` x
/// `v_max^2` of `current`'s (where the tangents are close to `T_min`), solved by rounds from
/// `current`; the motion of its last solution. With `trust` 0 the speeds stay `current`'s
/// and only the times move.
pub fn improving_motion(
    fleet: &Fleet,
    zones: &[Zone],
    current: &[Profile],
    given: &[bool],
    trust: f64,
    config: &KinodynamicConfig,
) -> Result<Vec<Vec<Sample>>, KinodynamicError> {
    let started = Instant::now();
    let horizon = current
        .iter()
        .map(Profile::arrival_time)
        .fold(0.0, f64::max);
    let samples = samples(fleet, zones, config.sample_step);
    let mut model = SpaceModel::new(fleet, &samples, horizon);
    model.add_orders(fleet, zones, given, true);
    let warm = model.warm_start(current, given);
    model.tangents_at(&warm, true);
    for (row, l) in model.states.iter().zip(&model.limits) {
        // Some room even at trust 0: the motion sits on its limits up to rounding.
        let width = trust.max(SAME_SPEED_SHARE) * l.v_max * l.v_max;
        for (_, e) in row {
            model
                .program
                .restrict(*e, warm[e.0] - width, warm[e.0] + width);
        }
    }
    model.slowest_near(&warm);
    let arrivals: Vec<(Var, f64)> = model
        .states
        .iter()
        .map(|row| (row[row.len() - 1].0, ARRIVAL_WEIGHT))
        .chain([(model.makespan, 1.0)])
        .collect();
    model.program.minimise(arrivals);
    let deadline = started + config.solve.time_limit;
    let mut last = None;
    for _ in 0..config.rounds {
        let Some(solved) = solve_until(&model.program, &warm, deadline, &config.solve) else {
            break;
        };
        let solution = match solved {
            Ok(solution) => solution,
            Err(super::lp::SolveError::NoSolutionInTime) if last.is_some() => break,
            Err(e) => return Err(e.into()),
        };
        let converged = !model.tangents_at(&solution.values, false);
        last = Some(solution.values);
        if converged {
            break;
        }
    }
    Ok(last.map_or_else(Vec::new, |values| model.motion(&values)))
}

/// One solve of `program` from the feasible point `warm` within what is left until
/// `deadline` (`None`: nothing is left).
fn solve_until(
    program: &Program,
    warm: &[f64],
    deadline: Instant,
    solve_settings: &SolveSettings,
) -> Option<Result<super::lp::ProgramSolution, super::lp::SolveError>> {
    let left = deadline.saturating_duration_since(Instant::now());
    if left.is_zero() {
        return None;
    }
    let settings = SolveSettings {
        time_limit: left,
        ..solve_settings.clone()
    };
    Some(solve(program, Some(warm), &settings))
}

/// Per zone, whether the schedule `profiles` passes the zone's robot first: its crossing
/// order, as [`Orders::OfStart`] and [`improving_motion`] take it.
pub fn orders_of(fleet: &Fleet, zones: &[Zone], profiles: &[Profile]) -> Vec<bool> {
    zones
        .iter()
        .map(|z| passes_first(fleet, z, profiles))
        .collect()
}

/// Whether `start` passes zone `z`'s robot first.
fn passes_first(fleet: &Fleet, z: &Zone, start: &[Profile]) -> bool {
    let leaves = start[z.robot].time_leaving(z.on_robot.end);
    let other_enters = match z.other {
        Other::Robot(j) => start[j].time_reaching(z.on_other.start),
        Other::Obstacle(o) => fleet.moving_obstacles[o]
            .profile
            .time_reaching(z.on_other.start),
    };
    leaves <= other_enters + 1e-6
}

/// Each robot's samples: every `step` metres, both ends of every zone it takes part in, and
/// its path's ends.
fn samples(fleet: &Fleet, zones: &[Zone], step: f64) -> Vec<Vec<f64>> {
    fleet
        .robots
        .iter()
        .enumerate()
        .map(|(i, robot)| {
            let length = robot.body.path.length();
            let regular = (length / step).ceil().max(1.0) as usize;
            let mut at: Vec<f64> = (0..regular)
                .map(|k| k as f64 * length / regular as f64)
                .collect();
            for z in zones {
                if z.robot == i {
                    at.extend([z.on_robot.start, z.on_robot.end]);
                }
                if z.other == Other::Robot(i) {
                    at.extend([z.on_other.start, z.on_other.end]);
                }
            }
            at.push(length);
            at.iter_mut().for_each(|s| *s = s.clamp(0.0, length));
            at.sort_by(f64::total_cmp);
            at.dedup_by(|later, kept| *later - *kept < SAME_PLACE);
            if let Some(last) = at.last_mut() {
                *last = length;
            }
            at
        })
        .collect()
}

/// The shortest time to cross `ds` metres from squared speed `e0` to `e1` within `l`, and its
/// gradient in `(e0, e1)`: `(1/v_peak - 1/v0) / 2a` and `(1/v_peak - 1/v1) / 2d`, where
/// `v_peak` is the top of the accelerate-cruise-brake motion.
pub fn t_min(ds: f64, e0: f64, e1: f64, l: &Limits) -> (f64, f64, f64) {
    let (a, d, vm) = (l.a_max, l.d_max, l.v_max);
    let (v0, v1) = (e0.max(0.0).sqrt(), e1.max(0.0).sqrt());
    let peak_sq = (d * e0 + a * e1 + 2.0 * a * d * ds) / (a + d);
    let (peak, time) = if peak_sq <= vm * vm {
        let p = peak_sq.sqrt();
        (p, (p - v0) / a + (p - v1) / d)
    } else {
        let ramps = (vm * vm - e0) / (2.0 * a) + (vm * vm - e1) / (2.0 * d);
        (vm, (vm - v0) / a + (vm - v1) / d + (ds - ramps) / vm)
    };
    let slope = |v: f64, limit: f64| (1.0 / peak - 1.0 / v.max(1e-12)) / (2.0 * limit);
    (time, slope(v0, a), slope(v1, d))
}

/// The space-domain program.
struct SpaceModel {
    program: Program,
    /// Per robot, per sample: (time, squared speed).
    states: Vec<Vec<(Var, Var)>>,
    /// Per robot, per sample: arc length.
    at: Vec<Vec<f64>>,
    /// Per robot: its limits.
    limits: Vec<Limits>,
    /// The makespan variable.
    makespan: Var,
    /// Per zone: its order binary (1: the zone's robot first), if it has one.
    order_of: Vec<Option<Var>>,
    /// The horizon (a feasible makespan): every time lies below it.
    horizon: f64,
}

impl SpaceModel {
    /// Samples, speed limits (the single-robot ceiling), acceleration limits, start and goal;
    /// minimise the makespan. No orders and no traversal-time cuts yet.
    fn new(fleet: &Fleet, samples: &[Vec<f64>], horizon: f64) -> SpaceModel {
        let mut program = Program::default();
        let makespan = program.continuous(0.0, horizon);
        let mut states = Vec::with_capacity(fleet.robots.len());
        for (robot, at) in fleet.robots.iter().zip(samples) {
            let l = &robot.dynamics.limits;
            let length = robot.body.path.length();
            let e_start = robot.start_speed * robot.start_speed;
            let last = at.len() - 1;
            let row: Vec<(Var, Var)> = at
                .iter()
                .enumerate()
                .map(|(k, s)| {
                    let ceiling = (l.v_max * l.v_max)
                        .min(e_start + 2.0 * l.a_max * s)
                        .min(2.0 * l.d_max * (length - s));
                    let t = if k == 0 { 0.0 } else { horizon };
                    let e = match k {
                        0 => (e_start, e_start),
                        k if k == last => (0.0, 0.0),
                        _ => (0.0, ceiling.max(0.0)),
                    };
                    (program.continuous(0.0, t), program.continuous(e.0, e.1))
                })
                .collect();
            for k in 0..last {
                let ds = at[k + 1] - at[k];
                let ((t0, e0), (t1, e1)) = (row[k], row[k + 1]);
                program.between(
                    &[(e1, 1.0), (e0, -1.0)],
                    -2.0 * l.d_max * ds,
                    2.0 * l.a_max * ds,
                );
                program.at_least(&[(t1, 1.0), (t0, -1.0)], ds / l.v_max);
            }
            program.at_least(&[(makespan, 1.0), (row[last].0, -1.0)], 0.0);
            states.push(row);
        }
        program.minimise(vec![(makespan, 1.0)]);
        SpaceModel {
            program,
            states,
            at: samples.to_vec(),
            limits: fleet.robots.iter().map(|r| r.dynamics.limits).collect(),
            makespan,
            order_of: Vec::new(),
            horizon,
        }
    }

    /// Linearised at `values`, the slowest traversal of every pair that cannot stop: not a
    /// relaxation, a local model for [`improving_motion`].
    fn slowest_near(&mut self, values: &[f64]) {
        for i in 0..self.states.len() {
            let l = self.limits[i];
            for k in 0..self.states[i].len() - 1 {
                let ds = self.at[i][k + 1] - self.at[i][k];
                let ((t0, e0), (t1, e1)) = (self.states[i][k], self.states[i][k + 1]);
                let (x0, x1) = (values[e0.0].max(0.0), values[e1.0].max(0.0));
                let t_max = |x0: f64, x1: f64| {
                    crate::timing::max_time(ds, x0.sqrt(), x1.sqrt(), &l)
                        .map(|m| m.as_f64())
                        .unwrap_or(f64::INFINITY)
                };
                let here = t_max(x0, x1);
                let h = 1e-4 * l.v_max * l.v_max;
                let (p0, p1) = (t_max(x0 + h, x1), t_max(x0, x1 + h));
                if !(here.is_finite() && p0.is_finite() && p1.is_finite()) {
                    continue;
                }
                let (g0, g1) = ((p0 - here) / h, (p1 - here) / h);
                self.program.at_most(
                    &[(t1, 1.0), (t0, -1.0), (e0, -g0), (e1, -g1)],
                    here - g0 * x0 - g1 * x1 + CUT_TOLERANCE,
                );
            }
        }
    }

    /// Every robot's samples in the solution `values`.
    fn motion(&self, values: &[f64]) -> Vec<Vec<Sample>> {
        self.states
            .iter()
            .zip(&self.at)
            .map(|(row, at)| {
                row.iter()
                    .zip(at)
                    .map(|((t, e), &s)| Sample {
                        s,
                        t: values[t.0],
                        v: values[e.0].max(0.0).sqrt(),
                    })
                    .collect()
            })
            .collect()
    }

    /// The time variable of robot `i`'s sample at `s` (a sample by construction).
    fn time_at(&self, i: usize, s: f64) -> Var {
        let at = &self.at[i];
        let k = at
            .partition_point(|x| *x < s - SAME_PLACE)
            .min(at.len() - 1);
        self.states[i][k].0
    }

    /// Every zone's either-or order: one binary per region of a pair (or the order of
    /// `first_passes` when `fixed`).
    fn add_orders(&mut self, fleet: &Fleet, zones: &[Zone], first_passes: &[bool], fixed: bool) {
        let mut region_binary: HashMap<(usize, Other, u32), Var> = HashMap::new();
        self.order_of = vec![None; zones.len()];
        for (n, z) in zones.iter().enumerate() {
            let first = if fixed {
                None
            } else {
                let key = (z.robot, z.other, z.region);
                Some(
                    *region_binary
                        .entry(key)
                        .or_insert_with(|| self.program.binary()),
                )
            };
            self.order_of[n] = first;
            let robot_in = self.time_at(z.robot, z.on_robot.start);
            let robot_out = self.time_at(z.robot, z.on_robot.end);
            let h = self.horizon;
            match z.other {
                Other::Robot(j) => {
                    let other_in = self.time_at(j, z.on_other.start);
                    let other_out = self.time_at(j, z.on_other.end);
                    self.either_or(
                        first,
                        first_passes[n],
                        (&[(other_in, 1.0), (robot_out, -1.0)], 0.0),
                        (&[(robot_in, 1.0), (other_out, -1.0)], 0.0),
                        h,
                    );
                }
                Other::Obstacle(o) => {
                    let motion = &fleet.moving_obstacles[o].profile;
                    let enters = motion.time_reaching(z.on_other.start);
                    let leaves = motion.time_leaving(z.on_other.end).min(2.0 * h + 1.0);
                    // Robot first: t_out <= enters; robot second: t_in >= leaves.
                    self.either_or(
                        first,
                        first_passes[n],
                        (&[(robot_out, -1.0)], -enters.min(h)),
                        (&[(robot_in, 1.0)], leaves),
                        h + leaves,
                    );
                }
            }
        }
    }

    /// `when_first` (terms >= rhs) if the binary is 1, `when_second` if it is 0; without a
    /// binary, the side `first` names.
    fn either_or(
        &mut self,
        binary: Option<Var>,
        first: bool,
        when_first: (&[(Var, f64)], f64),
        when_second: (&[(Var, f64)], f64),
        big_m: f64,
    ) {
        match binary {
            None => {
                let (terms, rhs) = if first { when_first } else { when_second };
                self.program.at_least(terms, rhs);
            }
            Some(y) => {
                let mut a = when_first.0.to_vec();
                a.push((y, -big_m));
                self.program.at_least(&a, when_first.1 - big_m);
                let mut b = when_second.0.to_vec();
                b.push((y, big_m));
                self.program.at_least(&b, when_second.1);
            }
        }
    }

    /// The program's values for the schedule `start`: its times and squared speeds at every
    /// sample, its orders and makespan (feasible: every cut lies below the real motion).
    fn warm_start(&self, start: &[Profile], first_passes: &[bool]) -> Vec<f64> {
        let mut values = vec![0.0; self.program.var_count()];
        for (i, row) in self.states.iter().enumerate() {
            for (k, (t, e)) in row.iter().enumerate() {
                let s = self.at[i][k];
                let when = if k == 0 {
                    0.0
                } else {
                    start[i].time_reaching(s)
                };
                values[t.0] = when.min(self.horizon);
                values[e.0] = start[i].state_at(when).v.powi(2);
            }
        }
        for (binary, first) in self.order_of.iter().zip(first_passes) {
            if let Some(y) = binary {
                values[y.0] = if *first { 1.0 } else { 0.0 };
            }
        }
        values[self.makespan.0] = self.horizon;
        values
    }

    /// Adds the tangent of `T_min` at `values` to every pair (`everywhere`) or to every pair
    /// crossed faster than `T_min` there; whether any pair was crossed too fast.
    fn tangents_at(&mut self, values: &[f64], everywhere: bool) -> bool {
        let mut added = false;
        for i in 0..self.states.len() {
            let l = self.limits[i];
            for k in 0..self.states[i].len() - 1 {
                let ds = self.at[i][k + 1] - self.at[i][k];
                let ((t0, e0), (t1, e1)) = (self.states[i][k], self.states[i][k + 1]);
                // The start and goal speeds are fixed: their tangent is taken at the exact
                // value and needs no term. Elsewhere tangents touch at squared speeds of at
                // least SLOWEST_TANGENT: closer to rest, the pair is judged there (the cut that
                // could be added).
                let (fixed0, fixed1) = (k == 0, k + 2 == self.states[i].len());
                let touch = |x: f64, fixed: bool| {
                    if fixed {
                        x.max(0.0)
                    } else {
                        x.max(SLOWEST_TANGENT)
                    }
                };
                let x0 = touch(values[e0.0], fixed0);
                let x1 = touch(values[e1.0], fixed1);
                let (need, g0, g1) = t_min(ds, x0, x1, &l);
                let too_fast = values[t1.0] - values[t0.0] < need - CUT_TOLERANCE;
                added |= too_fast;
                if !too_fast && !everywhere {
                    continue;
                }
                let mut terms = vec![(t1, 1.0), (t0, -1.0)];
                let mut rhs = need;
                if !fixed0 {
                    terms.push((e0, -g0));
                    rhs -= g0 * x0;
                }
                if !fixed1 {
                    terms.push((e1, -g1));
                    rhs -= g1 * x1;
                }
                self.program.at_least(&terms, rhs);
            }
        }
        added
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ruckig-style: on random pairs and limits, `T_min` is midpoint-convex, never above the
    /// constant-acceleration time, and its tangents stay below it.
    #[test]
    fn t_min_is_convex_in_the_squared_end_speeds() {
        let mut rng = crate::test_support::Uniform(0x2545_f491_4f6c_dd1d_u64);
        let mut uniform = |lo: f64, hi: f64| rng.next(lo, hi);
        for _ in 0..200_000 {
            let l = Limits {
                v_max: uniform(0.3, 3.0),
                a_max: uniform(0.1, 2.0),
                d_max: uniform(0.1, 2.0),
            };
            let ds = uniform(0.01, 2.0);
            let mut pair = || loop {
                let (e0, e1) = (uniform(0.0, l.v_max.powi(2)), uniform(0.0, l.v_max.powi(2)));
                if e1 - e0 <= 2.0 * l.a_max * ds && e0 - e1 <= 2.0 * l.d_max * ds {
                    return (e0, e1);
                }
            };
            let (p, q) = (pair(), pair());
            let f = |e: (f64, f64)| t_min(ds, e.0, e.1, &l).0;
            let mid = f((0.5 * (p.0 + q.0), 0.5 * (p.1 + q.1)));
            assert!(
                mid <= 0.5 * (f(p) + f(q)) + 1e-9,
                "{l:?} ds {ds} {p:?} {q:?}"
            );
            let (fp, g0, g1) = t_min(ds, p.0.max(1e-6), p.1.max(1e-6), &l);
            let tangent = fp + g0 * (q.0 - p.0.max(1e-6)) + g1 * (q.1 - p.1.max(1e-6));
            assert!(tangent <= f(q) + 1e-7, "{l:?} ds {ds} {p:?} {q:?}");
            let constant_accel = 2.0 * ds / (p.0.sqrt() + p.1.sqrt()).max(1e-12);
            assert!(f(p) <= constant_accel + 1e-9);
        }
    }
}
