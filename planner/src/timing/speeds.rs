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
