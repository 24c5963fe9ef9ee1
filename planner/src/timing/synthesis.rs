//! Profiles that cross a segment in a prescribed time (`planner/METHOD.md` section 2).
//!
//! Like Ruckig, synthesis proposes closed-form candidates, re-integrates each and accepts the
//! first that passes [`check_profile`]. For durations in `[T_min, T_stop]` the candidates are
//! bang-off-bang profiles: full ramp to a cruise speed `v_c`, cruise, full ramp to `v1`; in each
//! of the four ramp-direction regimes `T(v_c)` is a quadratic in `v_c`. Beyond `T_stop`, the
//! fastest profile that comes to rest, the robot drives to a stop point as fast as it can,
//! waits, and accelerates to `v1` at the segment's end (waiting as late as possible, just
//! before the next segment). If no closed form passes (floating-point edge cases), a bisection
//! on the monotone `T(v_c)` gives the last candidate, which is checked the same way.

use super::bounds::{check_feasible, peak_speed, trough_speed_sq};
use super::{Limits, MaxTime, TIMING_TOLERANCE, TimingError, max_time, min_time};
use kinofleet_shared::document::Phase;

/// A profile across one segment: phases with `t` and `s` relative to the segment's entry.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentProfile {
    /// Piecewise-constant acceleration phases; the first starts at t = 0, s = 0.
    pub phases: Vec<Phase>,
    /// Total duration, s.
    pub duration: f64,
}

impl SegmentProfile {
    /// Appends these phases to a whole path's, the segment entered at time `t` and arc length
    /// `s`; a phase with the acceleration of the one before merges into it.
    pub fn append_to(self, phases: &mut Vec<Phase>, t: f64, s: f64) {
        for p in self.phases {
            if phases.last().is_some_and(|last| last.a == p.a) {
                continue;
            }
            phases.push(Phase {
                t: t + p.t,
                s: s + p.s,
                v: p.v,
                a: p.a,
            });
        }
    }
}

/// Why synthesis gave no profile.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SynthesisError {
    /// No motion crosses the segment with these boundary speeds.
    #[error("infeasible segment: {0}")]
    Infeasible(#[from] TimingError),
    /// The requested duration is shorter than the minimum.
    #[error("duration {duration} s is below the minimum {min} s")]
    TooShort {
        /// Requested.
        duration: f64,
        /// Minimum.
        min: f64,
    },
    /// The requested duration is longer than the maximum.
    #[error("duration {duration} s is above the maximum {max} s")]
    TooLong {
        /// Requested.
        duration: f64,
        /// Maximum.
        max: f64,
    },
    /// Every candidate failed re-integration (a bug: report it).
    #[error("no candidate profile passed its check: {0}")]
    Rejected(CheckError),
}

/// Why a profile fails re-integration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CheckError {
    /// No phases.
    #[error("profile has no phases")]
    Empty,
    /// Phase times are not increasing from 0 or exceed the duration.
    #[error("phase {phase} has start time {t} out of order (duration {duration})")]
    BadTime {
        /// Phase index.
        phase: usize,
        /// Its start time.
        t: f64,
        /// Profile duration.
        duration: f64,
    },
    /// A phase's stated state differs from the integrated one.
    #[error("phase {phase} states s = {s}, v = {v} but integration gives s = {s_int}, v = {v_int}")]
    Inconsistent {
        /// Phase index.
        phase: usize,
        /// Stated s.
        s: f64,
        /// Stated v.
        v: f64,
        /// Integrated s.
        s_int: f64,
        /// Integrated v.
        v_int: f64,
    },
    /// Acceleration out of `[-d_max, a_max]`.
    #[error("phase {phase} accelerates at {a} m/s^2, outside the limits")]
    Acceleration {
        /// Phase index.
        phase: usize,
        /// Its acceleration.
        a: f64,
    },
    /// Speed out of `[0, v_max]`.
    #[error("speed {v} m/s in phase {phase} is outside [0, v_max]")]
    Speed {
        /// Phase index.
        phase: usize,
        /// The speed.
        v: f64,
    },
    /// The end state misses the segment's end.
    #[error("profile ends at s = {s}, v = {v} instead of s = {length}, v = {v1}")]
    EndState {
        /// Reached s.
        s: f64,
        /// Reached v.
        v: f64,
        /// Segment length.
        length: f64,
        /// Required exit speed.
        v1: f64,
    },
}

/// Re-integrates `profile` and checks it against the segment and the limits.
pub fn check_profile(
    profile: &SegmentProfile,
    length: f64,
    v0: f64,
    v1: f64,
    l: &Limits,
) -> Result<(), CheckError> {
    let tol = TIMING_TOLERANCE;
    let phases = &profile.phases;
    if phases.is_empty() {
        return Err(CheckError::Empty);
    }
    let (mut s, mut v) = (0.0, v0);
    let v_tol = tol * (1.0 + l.v_max);
    for (phase, p) in phases.iter().enumerate() {
        let end_t = phases.get(phase + 1).map_or(profile.duration, |n| n.t);
        let prev_t = if phase == 0 { 0.0 } else { phases[phase - 1].t };
        if (phase == 0 && p.t != 0.0) || (phase > 0 && p.t <= prev_t) || end_t < p.t {
            return Err(CheckError::BadTime {
                phase,
                t: p.t,
                duration: profile.duration,
            });
        }
        if (p.s - s).abs() > tol * (1.0 + length) || (p.v - v).abs() > v_tol {
            return Err(CheckError::Inconsistent {
                phase,
                s: p.s,
                v: p.v,
                s_int: s,
                v_int: v,
            });
        }
        if p.a > l.a_max * (1.0 + tol) || p.a < -l.d_max * (1.0 + tol) {
            return Err(CheckError::Acceleration { phase, a: p.a });
        }
        let dt = end_t - p.t;
        s += v * dt + 0.5 * p.a * dt * dt;
        v += p.a * dt;
        for v in [p.v, v] {
            if v < -v_tol || v > l.v_max + v_tol {
                return Err(CheckError::Speed { phase, v });
            }
        }
    }
    if (s - length).abs() > tol * (1.0 + length) || (v - v1).abs() > v_tol {
        return Err(CheckError::EndState { s, v, length, v1 });
    }
    Ok(())
}

/// Builds phases from `(duration, acceleration)` steps starting at speed `v0`; steps shorter
/// than a nanosecond are dropped.
fn phases_from_steps(v0: f64, steps: &[(f64, f64)]) -> SegmentProfile {
    let (mut t, mut s, mut v) = (0.0, 0.0, v0);
    let mut phases = Vec::with_capacity(steps.len());
    for &(dt, a) in steps {
        if dt <= 1e-9 {
            continue;
        }
        phases.push(Phase { t, s, v, a });
        t += dt;
        s += v * dt + 0.5 * a * dt * dt;
        v = (v + a * dt).max(0.0);
    }
    if phases.is_empty() {
        phases.push(Phase {
            t: 0.0,
            s: 0.0,
            v: v0,
            a: 0.0,
        });
    }
    SegmentProfile {
        phases,
        duration: t,
    }
}

/// The ramp-cruise-ramp steps through cruise speed `vc`, or `None` if the ramps alone are
/// longer than the segment (beyond rounding) or a positive cruise is needed at `vc = 0`.
fn ramp_cruise_ramp(length: f64, v0: f64, v1: f64, vc: f64, l: &Limits) -> Option<[(f64, f64); 3]> {
    let ramp = |from: f64, to: f64| {
        if to >= from {
            (
                (to - from) / l.a_max,
                l.a_max,
                (to * to - from * from) / (2.0 * l.a_max),
            )
        } else {
            (
                (from - to) / l.d_max,
                -l.d_max,
                (from * from - to * to) / (2.0 * l.d_max),
            )
        }
    };
    let (t1, a1, d1) = ramp(v0, vc);
    let (t2, a2, d2) = ramp(vc, v1);
    let cruise = length - d1 - d2;
    if cruise < -TIMING_TOLERANCE * (1.0 + length) {
        return None;
    }
    let cruise = cruise.max(0.0);
    let tc = if cruise == 0.0 {
        0.0
    } else if vc > 0.0 {
        cruise / vc
    } else {
        return None;
    };
    Some([(t1, a1), (tc, 0.0), (t2, a2)])
}

fn steps_duration(steps: &[(f64, f64)]) -> f64 {
    steps.iter().map(|(dt, _)| dt).sum()
}

/// Cruise speeds `vc` whose bang-off-bang profile lasts `duration`: the roots of the quadratic
/// of each ramp-direction regime that are consistent with that regime.
fn cruise_speed_candidates(length: f64, v0: f64, v1: f64, duration: f64, l: &Limits) -> Vec<f64> {
    let mut out = Vec::with_capacity(4);
    let eps = TIMING_TOLERANCE * (1.0 + l.v_max);
    for up_first in [true, false] {
        for down_second in [true, false] {
            // beta = +-1/limit: time of a ramp is beta * (vc - v), distance beta * (vc^2 - v^2)/2
            let b1 = if up_first {
                1.0 / l.a_max
            } else {
                -1.0 / l.d_max
            };
            let b2 = if down_second {
                1.0 / l.d_max
            } else {
                -1.0 / l.a_max
            };
            let qa = 0.5 * (b1 + b2);
            let qb = -(b1 * v0 + b2 * v1 + duration);
            let qc = length + 0.5 * (b1 * v0 * v0 + b2 * v1 * v1);
            let roots: Vec<f64> = if qa.abs() < 1e-15 {
                if qb.abs() < 1e-300 {
                    vec![]
                } else {
                    vec![-qc / qb]
                }
            } else {
                let disc = qb * qb - 4.0 * qa * qc;
                if disc < -eps {
                    vec![]
                } else {
                    let q = -0.5 * (qb + qb.signum() * disc.max(0.0).sqrt());
                    let mut r = vec![q / qa];
                    if q != 0.0 {
                        r.push(qc / q);
                    }
                    r
                }
            };
            for vc in roots {
                let consistent = vc > 0.0
                    && vc <= l.v_max + eps
                    && (if up_first {
                        vc >= v0 - eps
                    } else {
                        vc <= v0 + eps
                    })
                    && (if down_second {
                        vc >= v1 - eps
                    } else {
                        vc <= v1 + eps
                    });
                if consistent {
                    out.push(vc.min(l.v_max));
                }
            }
        }
    }
    out
}

/// A profile crossing `length` metres from speed `v0` to `v1` in exactly `duration` seconds.
pub fn synthesize(
    length: f64,
    v0: f64,
    v1: f64,
    duration: f64,
    l: &Limits,
) -> Result<SegmentProfile, SynthesisError> {
    check_feasible(length, v0, v1, l)?;
    let (v0, v1) = (v0.clamp(0.0, l.v_max), v1.clamp(0.0, l.v_max));
    let t_min = min_time(length, v0, v1, l)?;
    let t_max = max_time(length, v0, v1, l)?;
    let t_tol = TIMING_TOLERANCE * (1.0 + t_min);
    if !(duration >= t_min - t_tol) {
        return Err(SynthesisError::TooShort {
            duration,
            min: t_min,
        });
    }
    if let MaxTime::Finite(max) = t_max
        && duration > max + t_tol
    {
        return Err(SynthesisError::TooLong { duration, max });
    }
    // `max` then `min`, not `clamp`: rounding can put t_max a hair below t_min (a robot that
    // cannot stop, with one traversal time), and clamp would panic.
    let duration = duration.max(t_min).min(t_max.as_f64().max(t_min));
    let accept = |steps: &[(f64, f64)]| {
        let profile = phases_from_steps(v0, steps);
        check_profile(&profile, length, v0, v1, l)?;
        if (profile.duration - duration).abs() > t_tol {
            return Err(CheckError::BadTime {
                phase: profile.phases.len(),
                t: profile.duration,
                duration,
            });
        }
        Ok(profile)
    };
    let mut last_error = CheckError::Empty;

    // Stop-and-wait beyond the fastest profile that comes to rest.
    if t_max == MaxTime::Unbounded {
        let tail = v1 * v1 / (2.0 * l.a_max);
        let lead = length - tail;
        let lead_steps = if lead > TIMING_TOLERANCE * (1.0 + length) {
            let vc = peak_speed(lead, v0, 0.0, l).min(l.v_max);
            ramp_cruise_ramp(lead, v0, 0.0, vc, l)
        } else {
            Some([(0.0, 0.0); 3])
        };
        if let Some(lead_steps) = lead_steps {
            let t_stop = steps_duration(&lead_steps) + v1 / l.a_max;
            if duration >= t_stop {
                let mut steps = lead_steps.to_vec();
                steps.push((duration - t_stop, 0.0));
                steps.push((v1 / l.a_max, l.a_max));
                match accept(&steps) {
                    Ok(p) => return Ok(p),
                    Err(e) => last_error = e,
                }
            }
        }
    }

    // Bang-off-bang: closed-form cruise speeds first.
    let v_peak = peak_speed(length, v0, v1, l).min(l.v_max);
    let mut candidates = cruise_speed_candidates(length, v0, v1, duration, l);
    if duration <= t_min + t_tol {
        candidates.insert(0, v_peak);
    }
    for vc in candidates {
        if let Some(steps) = ramp_cruise_ramp(length, v0, v1, vc, l) {
            match accept(&steps) {
                Ok(p) => return Ok(p),
                Err(e) => last_error = e,
            }
        }
    }

    // Fallback: bisection on the monotone T(vc) over [trough, peak].
    let trough = trough_speed_sq(length, v0, v1, l).max(0.0).sqrt();
    let (mut lo, mut hi) = (trough, v_peak);
    let time_at = |vc: f64| {
        ramp_cruise_ramp(length, v0, v1, vc, l).map_or(f64::INFINITY, |s| steps_duration(&s))
    };
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if time_at(mid) > duration {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    match ramp_cruise_ramp(length, v0, v1, hi, l) {
        Some(steps) => accept(&steps).map_err(SynthesisError::Rejected),
        None => Err(SynthesisError::Rejected(last_error)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const L: Limits = Limits {
        v_max: 1.0,
        a_max: 0.5,
        d_max: 0.5,
    };

    #[test]
    fn minimum_time_rest_to_rest_is_the_formats_md_trapezoid() {
        let p = synthesize(20.0, 0.0, 0.0, 22.0, &L).expect("feasible");
        let a: Vec<f64> = p.phases.iter().map(|p| p.a).collect();
        assert_eq!(a, vec![0.5, 0.0, -0.5]);
        assert!((p.phases[2].t - 20.0).abs() < 1e-9);
    }

    #[test]
    fn long_duration_waits_at_rest_before_the_exit_ramp() {
        let p = synthesize(10.0, 1.0, 1.0, 40.0, &L).expect("feasible");
        assert!((p.duration - 40.0).abs() < 1e-9);
        let wait = p.phases.iter().find(|ph| ph.v == 0.0 && ph.a == 0.0);
        assert!(wait.is_some(), "expected a wait phase: {:?}", p.phases);
        assert_eq!(p.phases.last().map(|ph| ph.a), Some(0.5));
    }

    #[test]
    fn duration_outside_bounds_is_refused() {
        assert!(matches!(
            synthesize(20.0, 0.0, 0.0, 21.0, &L),
            Err(SynthesisError::TooShort { .. })
        ));
        // short fast segment: cannot stop, so it cannot dawdle
        assert!(matches!(
            synthesize(0.2, 0.9, 0.8, 5.0, &L),
            Err(SynthesisError::TooLong { .. })
        ));
    }
}
