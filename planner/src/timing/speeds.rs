//! Boundary speeds of a cut path and the single-robot speed ceiling.

use super::Limits;

/// The largest feasible speed at every cut of a path (`planner/METHOD.md`'s setpoint model):
/// `start_speed` at the start (0 for a robot at rest), 0 at the goal, otherwise
/// `min(v_max, forward pass, backward pass)`. If the robot cannot stop from `start_speed`
/// within its path, the backward pass lowers the first speed below `start_speed`: callers
/// check that.
pub fn max_boundary_speeds(cuts: &[f64], l: &Limits, start_speed: f64) -> Vec<f64> {
    let n = cuts.len();
    let mut v = vec![l.v_max; n];
    if n == 0 {
        return v;
    }
    v[0] = start_speed;
    v[n - 1] = 0.0;
    for k in 1..n {
        let reach = (v[k - 1] * v[k - 1] + 2.0 * l.a_max * (cuts[k] - cuts[k - 1])).sqrt();
        v[k] = v[k].min(reach);
    }
    for k in (0..n - 1).rev() {
        let reach = (v[k + 1] * v[k + 1] + 2.0 * l.d_max * (cuts[k + 1] - cuts[k])).sqrt();
        v[k] = v[k].min(reach);
    }
    v
}

/// [`max_boundary_speeds`] lowered so that a robot starting at `start_speed` can stop before
/// the first cut `c` past its braking distance `b`, and wait there: it brakes as hard as it may
/// from the start (the braking curve `v^2 = v0^2 - 2 d s` at every cut before `c`), stops at
/// `b` if it must wait, and passes `c` at no more than `sqrt(STOP_MARGIN * 2 a (c - b))` (what it
/// can reach again from rest at `b`); the forward pass after `c` again. The segment ending at
/// `c` then has no upper time limit.
///
/// When to use: for a robot moving at a replan's switch that the largest speeds leave no way
/// to be late enough for a zone ahead (every segment it drives before the zone too short to
/// stop and start again in). It costs that robot time, so it is a fallback, not the default.
pub fn ready_to_stop_speeds(cuts: &[f64], l: &Limits, start_speed: f64) -> Vec<f64> {
    let mut v = max_boundary_speeds(cuts, l, start_speed);
    let braking = start_speed * start_speed / (2.0 * l.d_max);
    let Some(k) = cuts
        .iter()
        .position(|&c| c >= braking - 1e-9)
        .filter(|&k| k > 0)
    else {
        return v;
    };
    for j in 1..k {
        let curve = (start_speed * start_speed - 2.0 * l.d_max * cuts[j])
            .max(0.0)
            .sqrt();
        v[j] = v[j].min(curve);
    }
    let restart = (STOP_MARGIN * 2.0 * l.a_max * (cuts[k] - braking))
        .max(0.0)
        .sqrt();
    v[k] = v[k].min(restart);
    for j in k + 1..cuts.len() {
        let reach = (v[j - 1] * v[j - 1] + 2.0 * l.a_max * (cuts[j] - cuts[j - 1])).sqrt();
        v[j] = v[j].min(reach);
    }
    v
}

/// The share of the room past its braking distance a robot ready to stop counts on for
/// starting again: a little slack, so the stop fits whatever the rounding.
const STOP_MARGIN: f64 = 0.99;

/// Traversal time of `[s0, s1]` at the single-robot speed ceiling
/// `vbar(s) = min(v_max, sqrt(2 a s), sqrt(2 d (L - s)))`: a valid lower bound on the time any
/// schedule spends there (`planner/METHOD.md`, the tighter lower-bound model). Integrated in closed form.
pub fn ceiling_time(s0: f64, s1: f64, length: f64, l: &Limits) -> f64 {
    let (a, d, vm) = (l.a_max, l.d_max, l.v_max);
    let (s0, s1) = (s0.clamp(0.0, length), s1.clamp(0.0, length));
    // Breakpoints where the active branch of the minimum changes.
    let mut points = vec![
        s0,
        s1,
        vm * vm / (2.0 * a),
        length - vm * vm / (2.0 * d),
        d * length / (a + d),
    ];
    points.retain(|p| *p >= s0 && *p <= s1);
    points.sort_by(f64::total_cmp);
    let accel = |s: f64| (2.0 * a * s).sqrt();
    let brake = |s: f64| (2.0 * d * (length - s)).sqrt();
    points
        .windows(2)
        .map(|w| {
            let (x0, x1) = (w[0], w[1]);
            if x1 <= x0 {
                return 0.0;
            }
            let mid = 0.5 * (x0 + x1);
            let (va, vb) = (accel(mid), brake(mid));
            if vm <= va && vm <= vb {
                (x1 - x0) / vm
            } else if va <= vb {
                // integral of ds / sqrt(2 a s)
                (2.0 / a).sqrt() * (x1.sqrt() - x0.sqrt())
            } else {
                // integral of ds / sqrt(2 d (L - s))
                (2.0 / d).sqrt() * ((length - x0).sqrt() - (length - x1).sqrt())
            }
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::timing::min_time;

    #[test]
    fn ceiling_over_whole_path_equals_rest_to_rest_minimum_time() {
        for (length, l) in [
            (
                20.0,
                Limits {
                    v_max: 1.0,
                    a_max: 0.5,
                    d_max: 0.5,
                },
            ),
            (
                0.7,
                Limits {
                    v_max: 1.0,
                    a_max: 0.5,
                    d_max: 0.5,
                },
            ),
            (
                13.0,
                Limits {
                    v_max: 1.5,
                    a_max: 0.5,
                    d_max: 0.75,
                },
            ),
        ] {
            let whole = ceiling_time(0.0, length, length, &l);
            let direct = min_time(length, 0.0, 0.0, &l).expect("feasible");
            assert!((whole - direct).abs() < 1e-9, "{whole} vs {direct}");
            // additive over a split
            let split = ceiling_time(0.0, 3.3, length, &l) + ceiling_time(3.3, length, length, &l);
            assert!((split - whole).abs() < 1e-9);
        }
    }

    /// A robot at full speed on a path cut every 0.4 m (shorter than it needs to stop and
    /// start again) can wait in no segment at the largest speeds; ready to stop, it can in the
    /// segment ending at the first cut past its braking distance, and every segment stays
    /// feasible.
    #[test]
    fn a_robot_ready_to_stop_can_wait_before_the_first_cut_past_its_braking_distance() {
        use crate::timing::{MaxTime, traversal_times};
        let l = Limits {
            v_max: 1.0,
            a_max: 0.5,
            d_max: 0.5,
        };
        let cuts: Vec<f64> = (0..=25).map(|k| 0.4 * k as f64).collect();
        let fast = max_boundary_speeds(&cuts, &l, 1.0);
        let ready = ready_to_stop_speeds(&cuts, &l, 1.0);
        let unbounded = |v: &[f64]| -> Vec<usize> {
            (0..cuts.len() - 1)
                .filter(|&k| {
                    let t = traversal_times(cuts[k + 1] - cuts[k], v[k], v[k + 1], &l)
                        .expect("feasible segment");
                    t.max == MaxTime::Unbounded
                })
                .collect()
        };
        // Only the last segment (ending at rest at the goal) lets the fast robot wait.
        assert_eq!(unbounded(&fast), vec![cuts.len() - 2]);
        // Braking distance 1 m, the next cut at 1.2 m: braking hard from the start (at 0.4 m
        // and 0.8 m on the braking curve), it can stop at 1 m and still pass 1.2 m at
        // sqrt(0.99 * 2 * 0.5 * 0.2) m/s; it can wait in [0.8, 1.2] m.
        assert!((ready[1] - 0.6_f64.sqrt()).abs() < 1e-12);
        assert!((ready[2] - 0.2_f64.sqrt()).abs() < 1e-12);
        assert!((ready[3] - (0.99_f64 * 0.2).sqrt()).abs() < 1e-12);
        assert_eq!(unbounded(&ready)[0], 2);
        assert_eq!(ready[0], 1.0);
        assert_eq!(ready[10], 1.0);
        for (r, f) in ready.iter().zip(&fast) {
            assert!(r <= f);
        }
    }

    #[test]
    fn boundary_speeds_respect_both_passes() {
        let l = Limits {
            v_max: 1.0,
            a_max: 0.5,
            d_max: 0.25,
        };
        let v = max_boundary_speeds(&[0.0, 0.25, 5.0, 9.5, 10.0], &l, 0.0);
        assert_eq!(v[0], 0.0);
        assert!((v[1] - 0.5).abs() < 1e-12); // sqrt(2 * 0.5 * 0.25)
        assert_eq!(v[2], 1.0);
        assert!((v[3] - 0.5).abs() < 1e-12); // sqrt(2 * 0.25 * 0.5)
        assert_eq!(v[4], 0.0);
    }
}
