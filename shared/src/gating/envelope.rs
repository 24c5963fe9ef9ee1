//! The braking envelope: one tick of a commanded double integrator that never leaves the set
//! of states from which it can still stop before a limit point with its braking limit.
//!
//! Invariant: if `s + v^2 / (2 d_max) <= limit` holds before [`step`], it holds after, for
//! any target speed; speed stays in `[0, v_max]`, acceleration in `[-d_max, a_max]`, and
//! position and speed are continuous (exact integration of a constant acceleration).

use crate::dynamics::Limits;

/// A commanded motion state along a path.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// Arc length, m.
    pub s: f64,
    /// Speed, m/s.
    pub v: f64,
    /// Acceleration over the last step, m/s^2.
    pub a: f64,
}

/// Where `command` would come to rest braking with `d_max` from now on.
pub fn stopping_point(command: &Command, d_max: f64) -> f64 {
    command.s + command.v * command.v / (2.0 * d_max)
}

/// Where an endpoint extrapolating `command` for `tau` seconds with its own acceleration puts
/// it (the endpoint contract: the speed held within `[0, v_max]`): arc length and speed.
pub fn extrapolate(command: &Command, v_max: f64, tau: f64) -> (f64, f64) {
    let (v, a) = (command.v, command.a);
    let bound = if a < 0.0 { 0.0 } else { v_max.max(v) };
    let ramp = if a == 0.0 {
        0.0
    } else {
        ((bound - v) / a).clamp(0.0, tau)
    };
    let v_end = v + a * ramp;
    let s = command.s + v * ramp + 0.5 * a * ramp * ramp + v_end * (tau - ramp);
    (s, v_end.max(0.0))
}

/// Rounding allowed on "stops at or before the limit".
const STOP_ROUNDING: f64 = 1e-9;

/// The longest time, at most `horizon` (schedule seconds), an endpoint may extrapolate
/// `command` ([`extrapolate`]) and then brake with `d_max` and still stop at or before `limit`.
/// A setpoint is valid no longer than this, so the motion an endpoint may follow on its own
/// (extrapolating, then braking by its watchdog) never passes an unreleased stop line,
/// however late the next setpoint is. Exact up to `horizon / 2^40`; 0 for a command already
/// past what lets it stop at `limit`.
pub fn safe_extrapolation(command: &Command, limit: f64, limits: &Limits, horizon: f64) -> f64 {
    let stops_before = |tau: f64| {
        let (s, v) = extrapolate(command, limits.v_max, tau);
        s + v * v / (2.0 * limits.d_max) <= limit + STOP_ROUNDING
    };
    if stops_before(horizon) {
        return horizon;
    }
    if !stops_before(0.0) {
        return 0.0;
    }
    // The stopping point is nondecreasing in tau (the acceleration is at least -d_max), so
    // bisect between a safe and an unsafe time.
    let (mut safe, mut unsafe_) = (0.0, horizon);
    for _ in 0..40 {
        let mid = 0.5 * (safe + unsafe_);
        if stops_before(mid) {
            safe = mid;
        } else {
            unsafe_ = mid;
        }
    }
    safe
}

/// The largest speed at the end of a step of `dt` from `(s, v)` after which braking with
/// `d_max` still stops at or before `limit` (the step's acceleration constant).
fn envelope_speed(s: f64, v: f64, limit: f64, d_max: f64, dt: f64) -> f64 {
    // End speed x: s + (v + x) dt / 2 + x^2 / (2 d) <= limit, the positive root in x.
    let room = limit - s - v * dt / 2.0;
    let disc = dt * dt / 4.0 + 2.0 * room / d_max;
    if disc <= 0.0 {
        return 0.0;
    }
    (d_max * (disc.sqrt() - dt / 2.0)).max(0.0)
}

/// One step of `dt` seconds towards `target` speed within `limits`, never past what lets the
/// command stop at `limit`. Returns the new state, its acceleration over the step and whether
/// the envelope (not the target) set the speed.
pub fn step(from: &Command, target: f64, limit: f64, limits: &Limits, dt: f64) -> (Command, bool) {
    if !(dt > 0.0) {
        return (*from, false);
    }
    let (s, v) = (from.s, from.v);
    let envelope = envelope_speed(s, v, limit, limits.d_max, dt);
    let wanted = target.clamp(0.0, limits.v_max);
    let bound = wanted.min(envelope);
    let lowest = v - limits.d_max * dt;
    let end_v = bound.clamp(lowest.max(0.0), v + limits.a_max * dt);
    if lowest < 0.0 && end_v == 0.0 {
        // Comes to rest within the step: gently (stopping exactly at its end, covering
        // v dt / 2) where that stays before the limit, else with d_max (covering
        // v^2 / 2 d_max, which the envelope guarantees is before it).
        let gentle = s + v * dt / 2.0;
        let (s_end, a) = if gentle <= limit {
            (gentle, -v / dt)
        } else {
            (s + v * v / (2.0 * limits.d_max), -limits.d_max)
        };
        let next = Command {
            s: s_end,
            v: 0.0,
            a,
        };
        return (next, envelope < wanted);
    }
    let a = (end_v - v) / dt;
    let next = Command {
        s: s + (v + end_v) * dt / 2.0,
        v: end_v,
        a,
    };
    (next, envelope < wanted && end_v <= envelope + 1e-12)
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: Limits = Limits {
        v_max: 1.0,
        a_max: 1.0,
        d_max: 1.5,
    };

    fn rng(seed: &mut u64) -> f64 {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn the_envelope_is_invariant_and_the_limits_hold_for_a_million_random_steps() {
        let mut seed = 0x2545_F491_4F6C_DD1D_u64;
        for _ in 0..1_000_000 {
            let limit = 5.0 * rng(&mut seed);
            let s = limit * rng(&mut seed);
            let v_room = (2.0 * LIMITS.d_max * (limit - s)).sqrt().min(LIMITS.v_max);
            let from = Command {
                s,
                v: v_room * rng(&mut seed),
                a: 0.0,
            };
            let target = 1.5 * rng(&mut seed);
            let dt = 0.001 + 0.05 * rng(&mut seed);
            let (next, _) = step(&from, target, limit, &LIMITS, dt);
            assert!(
                stopping_point(&next, LIMITS.d_max) <= limit + 1e-9,
                "{from:?} -> {next:?} passes {limit}"
            );
            assert!(next.v >= 0.0 && next.v <= LIMITS.v_max + 1e-12);
            assert!(next.a >= -LIMITS.d_max - 1e-9 && next.a <= LIMITS.a_max + 1e-9);
            assert!(next.s >= from.s);
            // exact integration of the stated acceleration (a stop within the step rests
            // for its remainder)
            let moving = if next.v == 0.0 { from.v / -next.a } else { dt };
            let moved = from.v * moving + 0.5 * next.a * moving * moving;
            assert!(
                (next.s - from.s - moved).abs() <= 1e-9,
                "{from:?} -> {next:?}"
            );
        }
    }

    #[test]
    fn an_endpoint_extrapolating_for_the_safe_time_and_braking_never_passes_the_limit() {
        let mut seed = 0x9E37_79B9_7F4A_7C15_u64;
        let mut cut = 0;
        for _ in 0..200_000 {
            let limit = 5.0 * rng(&mut seed);
            let s = limit * rng(&mut seed);
            let v_room = (2.0 * LIMITS.d_max * (limit - s)).sqrt().min(LIMITS.v_max);
            let command = Command {
                s,
                v: v_room * rng(&mut seed),
                a: -LIMITS.d_max + (LIMITS.a_max + LIMITS.d_max) * rng(&mut seed),
            };
            let horizon = 0.4 * rng(&mut seed);
            let tau = safe_extrapolation(&command, limit, &LIMITS, horizon);
            assert!((0.0..=horizon).contains(&tau));
            let stop = |tau: f64| {
                let (s, v) = extrapolate(&command, LIMITS.v_max, tau);
                s + v * v / (2.0 * LIMITS.d_max)
            };
            assert!(
                stop(tau) <= limit + 1e-9,
                "{command:?} for {tau} s passes {limit}"
            );
            // Tight: a little longer would pass it.
            if tau < horizon {
                cut += 1;
                let longer = (tau + 1e-6).min(horizon);
                assert!(
                    stop(longer) > limit,
                    "{command:?}: {tau} of {horizon} s is not tight"
                );
            }
        }
        assert!(cut > 1000, "only {cut} cases were cut short");
    }

    #[test]
    fn a_command_braking_for_a_stop_line_comes_to_rest_on_or_before_it() {
        let mut c = Command {
            s: 0.0,
            v: 1.0,
            a: 0.0,
        };
        let mut held = false;
        for _ in 0..1000 {
            let (next, bound) = step(&c, 1.0, 2.0, &LIMITS, 0.01);
            held |= bound;
            c = next;
        }
        assert!(held, "the envelope must have set the speed");
        assert!(c.v == 0.0 && c.s <= 2.0 && c.s > 1.99, "{c:?}");
    }

    #[test]
    fn without_a_near_limit_the_command_reaches_its_target_at_a_max() {
        let (next, bound) = step(&Command::default(), 1.0, 100.0, &LIMITS, 0.1);
        assert!(!bound);
        assert!((next.v - 0.1).abs() < 1e-12 && (next.a - 1.0).abs() < 1e-12);
    }
}
