//! Minimum and maximum traversal times of one segment (`planner/METHOD.md` section 2).

use super::{Limits, TIMING_TOLERANCE};

/// The longest traversal time of a segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MaxTime {
    /// The robot cannot slow down enough to take longer than this, s.
    Finite(f64),
    /// The robot can stop inside the segment and wait as long as it likes.
    Unbounded,
}

impl MaxTime {
    /// The bound as a number, infinite when unbounded.
    pub fn as_f64(&self) -> f64 {
        match self {
            MaxTime::Finite(t) => *t,
            MaxTime::Unbounded => f64::INFINITY,
        }
    }
}

/// Both traversal-time bounds of a segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraversalTimes {
    /// Shortest traversal time, s.
    pub min: f64,
    /// Longest traversal time.
    pub max: MaxTime,
}

/// Why no motion crosses a segment with the given boundary speeds.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum TimingError {
    /// The segment has no positive, finite length.
    #[error("segment length {length} m must be finite and > 0")]
    NonPositiveLength {
        /// Its length.
        length: f64,
    },
    /// A boundary speed lies outside `[0, v_max]`.
    #[error("boundary speed {v} m/s lies outside [0, {v_max}]")]
    SpeedOutOfRange {
        /// The speed.
        v: f64,
        /// The limit.
        v_max: f64,
    },
    /// `v1` cannot be reached from `v0` within the segment at full acceleration.
    #[error("cannot accelerate from {v0} to {v1} m/s within {length} m")]
    CannotAccelerate {
        /// Entry speed.
        v0: f64,
        /// Exit speed.
        v1: f64,
        /// Segment length.
        length: f64,
    },
    /// `v1` cannot be reached from `v0` within the segment at full braking.
    #[error("cannot brake from {v0} to {v1} m/s within {length} m")]
    CannotBrake {
        /// Entry speed.
        v0: f64,
        /// Exit speed.
        v1: f64,
        /// Segment length.
        length: f64,
    },
}

/// Checks a segment's boundary conditions: `|v1^2 - v0^2|` within what the limits allow.
pub(crate) fn check_feasible(length: f64, v0: f64, v1: f64, l: &Limits) -> Result<(), TimingError> {
    if !(length.is_finite() && length > 0.0) {
        return Err(TimingError::NonPositiveLength { length });
    }
    let v_tol = TIMING_TOLERANCE * (1.0 + l.v_max);
    for v in [v0, v1] {
        if !(v >= -v_tol && v <= l.v_max + v_tol) {
            return Err(TimingError::SpeedOutOfRange { v, v_max: l.v_max });
        }
    }
    let slack = TIMING_TOLERANCE * (1.0 + l.v_max * l.v_max);
    if v1 * v1 - v0 * v0 > 2.0 * l.a_max * length + slack {
        return Err(TimingError::CannotAccelerate { v0, v1, length });
    }
    if v0 * v0 - v1 * v1 > 2.0 * l.d_max * length + slack {
        return Err(TimingError::CannotBrake { v0, v1, length });
    }
    Ok(())
}

/// Peak speed of accelerate-then-brake over `length` ignoring `v_max`.
pub(crate) fn peak_speed(length: f64, v0: f64, v1: f64, l: &Limits) -> f64 {
    let (a, d) = (l.a_max, l.d_max);
    ((2.0 * a * d * length + d * v0 * v0 + a * v1 * v1) / (a + d))
        .max(0.0)
        .sqrt()
}

/// Squared trough speed of brake-then-accelerate over `length` (negative: can stop).
pub(crate) fn trough_speed_sq(length: f64, v0: f64, v1: f64, l: &Limits) -> f64 {
    let (a, d) = (l.a_max, l.d_max);
    (a * v0 * v0 + d * v1 * v1 - 2.0 * a * d * length) / (a + d)
}

/// Shortest time to cross `length` metres entering at `v0` and leaving at `v1`.
pub fn min_time(length: f64, v0: f64, v1: f64, l: &Limits) -> Result<f64, TimingError> {
    check_feasible(length, v0, v1, l)?;
    let (v0, v1) = (v0.clamp(0.0, l.v_max), v1.clamp(0.0, l.v_max));
    let (a, d, vm) = (l.a_max, l.d_max, l.v_max);
    let vp = peak_speed(length, v0, v1, l);
    Ok(if vp <= vm {
        (vp - v0).max(0.0) / a + (vp - v1).max(0.0) / d
    } else {
        let ramps = (vm * vm - v0 * v0) / (2.0 * a) + (vm * vm - v1 * v1) / (2.0 * d);
        (vm - v0) / a + (vm - v1) / d + (length - ramps) / vm
    })
}

/// Longest time to cross `length` metres entering at `v0` and leaving at `v1` without
/// reversing; unbounded when the robot can come to rest inside the segment.
pub fn max_time(length: f64, v0: f64, v1: f64, l: &Limits) -> Result<MaxTime, TimingError> {
    check_feasible(length, v0, v1, l)?;
    let (v0, v1) = (v0.clamp(0.0, l.v_max), v1.clamp(0.0, l.v_max));
    let trough_sq = trough_speed_sq(length, v0, v1, l);
    // A trough of (nearly) zero speed means the robot can just come to rest: boundary speeds
    // from the forward/backward passes sit exactly there, and rounding must not make their
    // segment look impossible to wait in.
    if trough_sq <= TIMING_TOLERANCE * (1.0 + l.v_max * l.v_max) {
        return Ok(MaxTime::Unbounded);
    }
    let trough = trough_sq.sqrt();
    Ok(MaxTime::Finite(
        (v0 - trough).max(0.0) / l.d_max + (v1 - trough).max(0.0) / l.a_max,
    ))
}

/// Both bounds at once.
pub fn traversal_times(
    length: f64,
    v0: f64,
    v1: f64,
    l: &Limits,
) -> Result<TraversalTimes, TimingError> {
    Ok(TraversalTimes {
        min: min_time(length, v0, v1, l)?,
        max: max_time(length, v0, v1, l)?,
    })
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
    fn formats_md_trapezoid_takes_22_seconds() {
        assert!((min_time(20.0, 0.0, 0.0, &L).expect("ok") - 22.0).abs() < 1e-12);
        assert_eq!(max_time(20.0, 0.0, 0.0, &L), Ok(MaxTime::Unbounded));
    }

    #[test]
    fn symmetric_case_matches_method_md_formulas() {
        // `planner/METHOD.md`, short segment: peak sqrt((2aS + v0^2 + v1^2)/2).
        let (s, v0, v1, a) = (0.5, 0.3, 0.6, 0.5);
        let vp = ((2.0 * a * s + v0 * v0 + v1 * v1) / 2.0f64).sqrt();
        let expected = (vp - v0) / a + (vp - v1) / a;
        assert!((min_time(s, v0, v1, &L).expect("ok") - expected).abs() < 1e-12);
        // trough sqrt((v0^2 + v1^2 - 2aS)/2) for a short fast segment
        let (s, v0, v1) = (0.2, 0.9, 0.8);
        let vt = ((v0 * v0 + v1 * v1 - 2.0 * a * s) / 2.0f64).sqrt();
        let expected = (v0 - vt) / a + (v1 - vt) / a;
        assert_eq!(max_time(s, v0, v1, &L), Ok(MaxTime::Finite(expected)));
    }

    #[test]
    fn segment_ending_at_the_forward_pass_speed_can_hold_a_wait() {
        // v1 = sqrt(2 a S) exactly: the robot can stop at the start and still make v1.
        for s in [0.05, 0.3, 0.999, 1.7] {
            let v1 = (2.0 * L.a_max * s).sqrt().min(L.v_max);
            assert_eq!(max_time(s, 0.0, v1, &L), Ok(MaxTime::Unbounded), "S = {s}");
        }
    }

    #[test]
    fn unreachable_end_speed_is_reported() {
        assert!(matches!(
            min_time(0.1, 0.0, 1.0, &L),
            Err(TimingError::CannotAccelerate { .. })
        ));
        assert!(matches!(
            max_time(0.1, 1.0, 0.0, &L),
            Err(TimingError::CannotBrake { .. })
        ));
        assert!(matches!(
            min_time(0.0, 0.0, 0.0, &L),
            Err(TimingError::NonPositiveLength { .. })
        ));
        assert!(matches!(
            min_time(1.0, 1.5, 0.0, &L),
            Err(TimingError::SpeedOutOfRange { .. })
        ));
    }
}
