//! The rejoining law: how a command that has left its schedule (slowed, braked or held back)
//! follows it again through its own schedule clock.
//!
//! The clock `tau` runs slower the farther the command trails the schedule's state at it
//! (to a halt at [`WARP_DISTANCE`]), and the command is pulled onto that state with
//! [`REJOIN_GAIN`], within its limits and the braking envelope ([`envelope::step`]).
//!
//! When to use: the executor's governor steps it every tick while a command is not locked
//! onto its schedule; the planner steps it ahead from an executor status to predict where
//! such a command will be when a new schedule takes over. One law, so the two agree.

use super::envelope::{self, Command};
use crate::dynamics::Limits;
use crate::profile::{MotionState, Profile};

/// Trailing distance at which a rejoining command's schedule clock stops, m: the clock's rate
/// is `1 - gap / WARP_DISTANCE`.
pub const WARP_DISTANCE: f64 = 0.3;
/// Gain pulling a rejoining command onto its schedule, 1/s.
pub const REJOIN_GAIN: f64 = 2.0;

/// What bounds a rejoining command over one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RejoinBounds {
    /// The point it must be able to stop at (its next unreleased stop line), m.
    pub limit: f64,
    /// Its largest speed (the lead limit, a pause), m/s.
    pub speed: f64,
    /// The fastest its clock may run, at most 1 (anticipation of late robots ahead slows it).
    pub rate: f64,
}

impl RejoinBounds {
    /// Nothing but the path's end and the robot's own limits: a command free to rejoin.
    pub fn free(path_length: f64, limits: &Limits) -> RejoinBounds {
        RejoinBounds {
            limit: path_length,
            speed: limits.v_max,
            rate: 1.0,
        }
    }
}

/// One step of the rejoining law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rejoined {
    /// The command after the step.
    pub command: Command,
    /// Its schedule clock after the step, s.
    pub tau: f64,
    /// The schedule's state at `tau`.
    pub reference: MotionState,
    /// The braking envelope (the stop line), not the law, set the speed.
    pub bound: bool,
    /// The speed bound held the command below what the law asked for.
    pub capped: bool,
}

/// One step of `dt` schedule seconds of a command `from` rejoining `profile` through its
/// clock `tau`, ending at fleet schedule time `t` (the clock never runs past it). Exact
/// integration of one constant acceleration; allocation-free.
pub fn rejoin_step(
    from: &Command,
    tau: f64,
    profile: &Profile,
    limits: &Limits,
    bounds: RejoinBounds,
    t: f64,
    dt: f64,
) -> Rejoined {
    let gap = profile.state_at(tau).s - from.s;
    let rate = (1.0 - gap / WARP_DISTANCE).min(bounds.rate).clamp(0.0, 1.0);
    let tau = (tau + rate * dt).min(t.max(tau));
    let reference = profile.state_at(tau);
    let wanted = (reference.v * rate + REJOIN_GAIN * (reference.s - from.s)).min(limits.v_max);
    let (command, bound) = envelope::step(from, wanted.min(bounds.speed), bounds.limit, limits, dt);
    Rejoined {
        command,
        tau,
        reference,
        bound,
        capped: wanted > bounds.speed,
    }
}
