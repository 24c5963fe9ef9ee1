//! Validated piecewise-constant-acceleration profiles (the phase format of `shared/FORMATS.md`) and
//! their evaluation. Moving obstacles' motions and schedules' robot motions are profiles.

use crate::document::Phase;
use crate::dynamics::Limits;

/// Tolerance of `shared/FORMATS.md` for continuity, limits and arrival.
pub const PROFILE_TOLERANCE: f64 = 1e-6;

/// Position, speed and acceleration of a body along its path at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionState {
    /// Arc length, m.
    pub s: f64,
    /// Speed, m/s.
    pub v: f64,
    /// Acceleration, m/s^2.
    pub a: f64,
}

/// Why a phase list is not a valid profile. `phase` indexes the phase list.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProfileError {
    /// No phases at all.
    #[error("profile has no phases")]
    Empty,
    /// A phase holds a NaN or infinite number.
    #[error("phases[{phase}].{field} is not a finite number")]
    NonFinite {
        /// Phase index.
        phase: usize,
        /// `t`, `s`, `v` or `a`.
        field: &'static str,
    },
    /// The first phase is not `t = 0, s = 0, v = 0` (or the stated start speed).
    #[error("phases[0] must start at t = 0, s = 0, v = 0 (got t = {t}, s = {s}, v = {v})")]
    BadStart {
        /// Its t.
        t: f64,
        /// Its s.
        s: f64,
        /// Its v.
        v: f64,
    },
    /// Phase times do not strictly increase.
    #[error("phases[{phase}].t = {t} does not follow phases[{prev}].t = {prev_t}", prev = phase - 1)]
    TimeNotIncreasing {
        /// Phase index.
        phase: usize,
        /// Its t.
        t: f64,
        /// The previous phase's t.
        prev_t: f64,
    },
    /// A phase's s or v differs from the previous phase carried to its t.
    #[error("phases[{phase}].{field} = {got} but the previous phase reaches {expected} at t = {t}")]
    Discontinuous {
        /// Phase index.
        phase: usize,
        /// `s` or `v`.
        field: &'static str,
        /// The carried value.
        expected: f64,
        /// The stated value.
        got: f64,
        /// The phase's t.
        t: f64,
    },
    /// Speed leaves `[0, v_max]`.
    #[error("speed {v} at t = {t} (phases[{phase}]) leaves [0, {v_max}]")]
    SpeedOutOfRange {
        /// Phase index.
        phase: usize,
        /// Time of the violation.
        t: f64,
        /// Speed there.
        v: f64,
        /// The limit (infinite where no limit applies).
        v_max: f64,
    },
    /// Acceleration leaves `[-d_max, a_max]`.
    #[error("phases[{phase}].a = {a} at t = {t} leaves [-{d_max}, {a_max}]")]
    AccelerationOutOfRange {
        /// Phase index.
        phase: usize,
        /// Its t.
        t: f64,
        /// Its a.
        a: f64,
        /// Braking limit.
        d_max: f64,
        /// Acceleration limit.
        a_max: f64,
    },
    /// The last phase is not the arrival `s = length, v = 0, a = 0`.
    #[error(
        "last phase must be the arrival s = {length}, v = 0, a = 0 (got s = {s}, v = {v}, a = {a})"
    )]
    NotArrived {
        /// Path length.
        length: f64,
        /// Its s.
        s: f64,
        /// Its v.
        v: f64,
        /// Its a.
        a: f64,
    },
}

/// A validated profile: it starts at rest at s = 0, is continuous, stays within limits and
/// ends at rest at the path's end, where it holds forever.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    phases: Vec<Phase>,
}

impl Profile {
    /// Validates `phases` against the path `length` and, when given, the robot's `limits`
    /// (without limits, only `v >= 0` is required).
    pub fn new(
        phases: Vec<Phase>,
        length: f64,
        limits: Option<&Limits>,
    ) -> Result<Profile, ProfileError> {
        Profile::starting_at_speed(phases, length, limits, 0.0)
    }

    /// Like [`Profile::new`] for a motion that starts at speed `start_speed` (the remainder of
    /// a motion cut mid-way, when replanning).
    pub fn starting_at_speed(
        phases: Vec<Phase>,
        length: f64,
        limits: Option<&Limits>,
        start_speed: f64,
    ) -> Result<Profile, ProfileError> {
        let tol = PROFILE_TOLERANCE;
        let first = phases.first().ok_or(ProfileError::Empty)?;
        for (phase, p) in phases.iter().enumerate() {
            for (field, value) in [("t", p.t), ("s", p.s), ("v", p.v), ("a", p.a)] {
                if !value.is_finite() {
                    return Err(ProfileError::NonFinite { phase, field });
                }
            }
        }
        if first.t != 0.0 || first.s.abs() > tol || (first.v - start_speed).abs() > tol {
            return Err(ProfileError::BadStart {
                t: first.t,
                s: first.s,
                v: first.v,
            });
        }
        let v_max = limits.map_or(f64::INFINITY, |l| l.v_max);
        let speed_ok = |v: f64| v >= -tol && v <= v_max + tol;
        for (phase, p) in phases.iter().enumerate() {
            if let Some(l) = limits
                && (p.a > l.a_max + tol || p.a < -l.d_max - tol)
            {
                return Err(ProfileError::AccelerationOutOfRange {
                    phase,
                    t: p.t,
                    a: p.a,
                    d_max: l.d_max,
                    a_max: l.a_max,
                });
            }
            if !speed_ok(p.v) {
                return Err(ProfileError::SpeedOutOfRange {
                    phase,
                    t: p.t,
                    v: p.v,
                    v_max,
                });
            }
            if phase == 0 {
                continue;
            }
            let prev = &phases[phase - 1];
            if !(p.t > prev.t) {
                return Err(ProfileError::TimeNotIncreasing {
                    phase,
                    t: p.t,
                    prev_t: prev.t,
                });
            }
            let carried = carry(prev, p.t);
            // The speed is linear within a phase: checking both ends covers the phase.
            if !speed_ok(carried.v) {
                return Err(ProfileError::SpeedOutOfRange {
                    phase: phase - 1,
                    t: p.t,
                    v: carried.v,
                    v_max,
                });
            }
            for (field, expected, got) in [("s", carried.s, p.s), ("v", carried.v, p.v)] {
                if (expected - got).abs() > tol * (1.0 + expected.abs()) {
                    return Err(ProfileError::Discontinuous {
                        phase,
                        field,
                        expected,
                        got,
                        t: p.t,
                    });
                }
            }
        }
        let last = phases.last().ok_or(ProfileError::Empty)?;
        if (last.s - length).abs() > tol * (1.0 + length) || last.v.abs() > tol || last.a != 0.0 {
            return Err(ProfileError::NotArrived {
                length,
                s: last.s,
                v: last.v,
                a: last.a,
            });
        }
        Ok(Profile { phases })
    }

    /// The fastest motion of a robot alone on a path of `length`: full acceleration, cruise at
    /// `v_max` if there is room, full braking (a triangle on short paths).
    pub fn fastest_alone(length: f64, l: &Limits) -> Profile {
        let (a, d) = (l.a_max, l.d_max);
        let peak = (2.0 * a * d * length / (a + d)).sqrt().min(l.v_max);
        let (t_up, t_down) = (peak / a, peak / d);
        let (up, down) = (0.5 * peak * t_up, 0.5 * peak * t_down);
        let cruise = ((length - up - down) / peak).max(0.0);
        let mut phases = vec![Phase {
            t: 0.0,
            s: 0.0,
            v: 0.0,
            a,
        }];
        if cruise > 0.0 {
            phases.push(Phase {
                t: t_up,
                s: up,
                v: peak,
                a: 0.0,
            });
        }
        phases.push(Phase {
            t: t_up + cruise,
            s: length - down,
            v: peak,
            a: -d,
        });
        phases.push(Phase {
            t: t_up + cruise + t_down,
            s: length,
            v: 0.0,
            a: 0.0,
        });
        Profile { phases }
    }

    /// The phases.
    pub fn phases(&self) -> &[Phase] {
        &self.phases
    }

    /// Time of arrival (the last phase's start).
    pub fn arrival_time(&self) -> f64 {
        self.phases.last().map_or(0.0, |p| p.t)
    }

    /// State at time `t`; before 0 the body rests at s = 0, after arrival at the path's end.
    pub fn state_at(&self, t: f64) -> MotionState {
        let i = self.phases.partition_point(|p| p.t <= t).saturating_sub(1);
        let p = &self.phases[i];
        if t < p.t {
            return MotionState {
                s: p.s,
                v: 0.0,
                a: 0.0,
            };
        }
        let state = carry(p, t);
        if i + 1 == self.phases.len() {
            MotionState { a: 0.0, ..state }
        } else {
            state
        }
    }
}

impl Profile {
    /// When the body rests at time `t` (before its first phase, or in a phase of zero speed
    /// and acceleration that is not the last), the time that rest ends; `None` while it moves
    /// or once it has arrived.
    pub fn rest_until(&self, t: f64) -> Option<f64> {
        let next = self.phases.partition_point(|p| p.t <= t);
        let following = self.phases.get(next)?;
        match next.checked_sub(1).map(|i| &self.phases[i]) {
            None => Some(following.t),
            Some(p) if p.v == 0.0 && p.a == 0.0 => Some(following.t),
            Some(_) => None,
        }
    }

    /// Where the body first stands at or after time `t`: its position at `t` if it stands
    /// then, else where its speed next reaches zero (at the latest its path's end).
    ///
    /// When to use: the executor keeps a robot from passing where a pending plan has it
    /// standing, or braking to a stand, at that plan's switch.
    pub fn first_stand_from(&self, t: f64) -> f64 {
        let now = self.state_at(t);
        if now.v <= 0.0 {
            return now.s;
        }
        let next = self.phases.partition_point(|p| p.t <= t);
        self.phases[next..]
            .iter()
            .find(|p| p.v <= 0.0)
            .map_or(now.s, |p| p.s)
    }

    /// The clock at fleet time `to` of a body that follows this profile on its own clock,
    /// `tau` at fleet time `from`: the clock runs with the fleet's and, while it is behind
    /// (`tau < t`), skips ahead through every rest it meets, up to the fleet's time (a
    /// shortened wait changes no motion). This is the executor's catch-up rule for a robot
    /// locked onto its schedule, and what the planner predicts a late robot's clock with.
    pub fn late_clock(&self, tau: f64, from: f64, to: f64) -> f64 {
        let (mut tau, mut t) = (tau, from);
        loop {
            if tau < t
                && let Some(end) = self.rest_until(tau)
            {
                tau = tau.max(end.min(t));
            }
            let remaining = to - t;
            if remaining <= 0.0 {
                return tau;
            }
            // Run with the fleet up to the next rest (while still behind) or to `to`.
            let step = match self.next_rest_start(tau) {
                Some(start) if tau < t => (start - tau).min(remaining),
                _ => remaining,
            };
            tau += step;
            t += step;
        }
    }

    /// The first time after `t` at which a rest begins (`None`: no rest ahead).
    fn next_rest_start(&self, t: f64) -> Option<f64> {
        let last = self.phases.len().checked_sub(1)?;
        self.phases[..last]
            .iter()
            .find(|p| p.t > t && p.v == 0.0 && p.a == 0.0)
            .map(|p| p.t)
    }

    /// The first time the body reaches arc length `s` or beyond (0 if it starts there;
    /// infinite if it never does). Arc length never decreases along a valid profile.
    pub fn time_reaching(&self, s: f64) -> f64 {
        if self.phases[0].s >= s {
            return 0.0;
        }
        for (i, p) in self.phases.iter().enumerate() {
            let Some(next) = self.phases.get(i + 1) else {
                break;
            };
            if next.s >= s {
                return p.t + time_to_cover(p, s - p.s, next.t - p.t);
            }
        }
        f64::INFINITY
    }

    /// The first time the body is strictly beyond arc length `s` (infinite if it never is):
    /// the end of its stay in any interval ending at `s`.
    pub fn time_leaving(&self, s: f64) -> f64 {
        for (i, p) in self.phases.iter().enumerate() {
            let Some(next) = self.phases.get(i + 1) else {
                break;
            };
            if next.s > s {
                if p.s > s {
                    return p.t;
                }
                return p.t + time_to_cover(p, s - p.s, next.t - p.t);
            }
        }
        f64::INFINITY
    }
}

/// Time for phase `p` to cover `ds >= 0` metres, within its duration `dt`.
fn time_to_cover(p: &Phase, ds: f64, dt: f64) -> f64 {
    if ds <= 0.0 {
        return 0.0;
    }
    // s(tau) = v tau + a tau^2 / 2 = ds, smallest non-negative root
    let tau = if p.a.abs() < 1e-12 {
        if p.v > 0.0 { ds / p.v } else { dt }
    } else {
        let disc = (p.v * p.v + 2.0 * p.a * ds).max(0.0);
        // stable form of (-v + sqrt(disc)) / a
        2.0 * ds / (p.v + disc.sqrt())
    };
    tau.clamp(0.0, dt)
}

/// The state of phase `p` carried to time `t`.
pub fn carry(p: &Phase, t: f64) -> MotionState {
    let dt = t - p.t;
    MotionState {
        s: p.s + p.v * dt + 0.5 * p.a * dt * dt,
        v: p.v + p.a * dt,
        a: p.a,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn phase(t: f64, s: f64, v: f64, a: f64) -> Phase {
        Phase { t, s, v, a }
    }

    fn trapezoid() -> Vec<Phase> {
        vec![
            phase(0.0, 0.0, 0.0, 0.5),
            phase(2.0, 1.0, 1.0, 0.0),
            phase(20.0, 19.0, 1.0, -0.5),
            phase(22.0, 20.0, 0.0, 0.0),
        ]
    }

    const LIMITS: Limits = Limits {
        v_max: 1.0,
        a_max: 0.5,
        d_max: 0.5,
    };

    #[test]
    fn formats_md_example_is_valid_and_evaluates() {
        let p = Profile::new(trapezoid(), 20.0, Some(&LIMITS)).expect("valid");
        assert_eq!(p.arrival_time(), 22.0);
        let m = p.state_at(1.0);
        assert!((m.s - 0.25).abs() < 1e-12 && (m.v - 0.5).abs() < 1e-12);
        assert_eq!(
            p.state_at(100.0),
            MotionState {
                s: 20.0,
                v: 0.0,
                a: 0.0
            }
        );
    }

    /// Drives to s = 2, waits there from t = 4 to t = 7, drives on to s = 4.
    fn waiting() -> Profile {
        Profile::new(
            vec![
                phase(0.0, 0.0, 0.0, 0.5),
                phase(2.0, 1.0, 1.0, -0.5),
                phase(4.0, 2.0, 0.0, 0.0),
                phase(7.0, 2.0, 0.0, 0.5),
                phase(9.0, 3.0, 1.0, -0.5),
                phase(11.0, 4.0, 0.0, 0.0),
            ],
            4.0,
            Some(&LIMITS),
        )
        .expect("valid")
    }

    #[test]
    fn reaching_and_leaving_times_invert_the_profile() {
        let p = Profile::new(trapezoid(), 20.0, Some(&LIMITS)).expect("valid");
        assert_eq!(p.time_reaching(0.0), 0.0);
        assert!((p.time_reaching(0.25) - 1.0).abs() < 1e-12);
        assert!((p.time_reaching(10.0) - 11.0).abs() < 1e-12);
        assert!((p.time_leaving(10.0) - 11.0).abs() < 1e-12);
        assert!((p.time_reaching(20.0) - 22.0).abs() < 1e-9);
        assert_eq!(p.time_leaving(20.0), f64::INFINITY);
        let w = waiting();
        assert!((w.time_reaching(2.0) - 4.0).abs() < 1e-12);
        assert!((w.time_leaving(2.0) - 7.0).abs() < 1e-12);
    }

    #[test]
    fn a_late_clock_skips_the_rests_it_meets_and_never_passes_the_fleet() {
        let w = waiting();
        // 1 s late while driving: runs with the fleet until the rest at t = 4, skips 1 s of
        // it, on time from there.
        assert!((w.late_clock(1.0, 2.0, 3.0) - 2.0).abs() < 1e-12);
        assert!((w.late_clock(1.0, 2.0, 6.0) - 6.0).abs() < 1e-12);
        assert!((w.late_clock(1.0, 2.0, 10.0) - 10.0).abs() < 1e-12);
        // 5 s late: the 3 s rest takes 3 s off, 2 s remain.
        assert!((w.late_clock(0.0, 5.0, 12.0) - 10.0).abs() < 1e-12);
        // Inside the rest and late: jumps to its end at once.
        assert!((w.late_clock(4.5, 9.0, 9.0) - 7.0).abs() < 1e-12);
        // On time or early: runs with the fleet, through the rest.
        assert!((w.late_clock(4.0, 4.0, 6.0) - 6.0).abs() < 1e-12);
        assert!((w.late_clock(5.0, 4.0, 6.0) - 7.0).abs() < 1e-12);
    }

    #[test]
    fn fastest_alone_is_valid_for_long_and_short_paths() {
        let l = Limits {
            v_max: 1.0,
            a_max: 0.5,
            d_max: 0.25,
        };
        for length in [20.0, 3.0, 0.4] {
            let p = Profile::fastest_alone(length, &l);
            let checked = Profile::new(p.phases().to_vec(), length, Some(&l)).expect("valid");
            assert_eq!(checked, p);
        }
        assert_eq!(
            Profile::fastest_alone(20.0, &l).arrival_time(),
            20.0 + 1.0 + 2.0
        );
    }

    #[test]
    fn first_stand_is_where_the_body_stands_or_next_comes_to_rest() {
        let l = Limits {
            v_max: 1.0,
            a_max: 0.5,
            d_max: 0.25,
        };
        let leg = Profile::fastest_alone(5.0, &l);
        let (arrive, leave) = (leg.arrival_time(), leg.arrival_time() + 3.0);
        let mut phases = leg.phases().to_vec();
        phases.extend(leg.phases().iter().map(|p| Phase {
            t: p.t + leave,
            s: p.s + 5.0,
            ..*p
        }));
        let p = Profile::new(phases, 10.0, Some(&l)).expect("valid");
        assert_eq!(p.first_stand_from(-1.0), 0.0, "before the start");
        assert_eq!(p.first_stand_from(0.0), 0.0, "at the start, at rest");
        assert_eq!(p.first_stand_from(1.0), 5.0, "on the way to the stand");
        assert_eq!(p.first_stand_from(arrive + 1.0), 5.0, "standing");
        assert_eq!(
            p.first_stand_from(leave + 1.0),
            10.0,
            "on the way to the goal"
        );
        assert_eq!(p.first_stand_from(p.arrival_time() + 1.0), 10.0, "arrived");
    }

    #[test]
    fn speed_discontinuity_is_named() {
        let mut phases = trapezoid();
        phases[1].v = 0.9;
        let err = Profile::new(phases, 20.0, Some(&LIMITS)).expect_err("jump");
        assert!(
            matches!(
                err,
                ProfileError::Discontinuous {
                    phase: 1,
                    field: "v",
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn acceleration_above_limit_is_named() {
        let mut phases = trapezoid();
        phases[0].a = 0.6;
        let err = Profile::new(phases, 20.0, Some(&LIMITS)).expect_err("too hard");
        assert!(
            matches!(err, ProfileError::AccelerationOutOfRange { phase: 0, .. }),
            "{err}"
        );
    }

    #[test]
    fn missing_arrival_is_named() {
        let mut phases = trapezoid();
        phases.pop();
        let err = Profile::new(phases, 20.0, Some(&LIMITS)).expect_err("no arrival");
        assert!(matches!(err, ProfileError::NotArrived { .. }), "{err}");
    }
}
