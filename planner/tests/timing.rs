//! Property tests of segment timing (Ruckig-style: every synthesised profile is re-integrated
//! here by an independent integrator and checked against its end state and the limits).
//!
//! Scale up with `PROPTEST_CASES=1000000 cargo test --release -p kinofleet-planner --test
//! timing`; reproduce a run with `PROPTEST_RNG_SEED=<n>`. A failure prints the minimal failing
//! case and is persisted under `proptest-regressions/`.

use kinofleet_planner::timing::{
    Limits, MaxTime, SynthesisError, TimingError, ceiling_time, max_boundary_speeds, max_time,
    min_time, synthesize,
};
use proptest::prelude::*;

fn limits() -> impl Strategy<Value = Limits> {
    (0.2f64..3.0, 0.1f64..3.0, 0.1f64..3.0).prop_map(|(v_max, a_max, d_max)| Limits {
        v_max,
        a_max,
        d_max,
    })
}

/// A feasible segment: limits, boundary speeds and a length at least what they need.
fn segment() -> impl Strategy<Value = (Limits, f64, f64, f64)> {
    (
        limits(),
        0.0f64..=1.0,
        0.0f64..=1.0,
        0.0f64..8.0,
        prop::bool::weighted(0.2),
    )
        .prop_map(|(l, f0, f1, extra, rest)| {
            let (v0, v1) = if rest {
                (0.0, f1 * l.v_max)
            } else {
                (f0 * l.v_max, f1 * l.v_max)
            };
            let need = ((v1 * v1 - v0 * v0) / (2.0 * l.a_max))
                .max((v0 * v0 - v1 * v1) / (2.0 * l.d_max))
                .max(0.0);
            (l, v0, v1, need * 1.000_001 + extra + 1e-3)
        })
}

/// Independent re-integration: the end state, and the extreme speeds reached.
fn integrate(
    phases: &[kinofleet_shared::document::Phase],
    duration: f64,
    v0: f64,
) -> (f64, f64, f64, f64) {
    let (mut s, mut v) = (0.0, v0);
    let (mut v_lo, mut v_hi) = (v0, v0);
    for (i, p) in phases.iter().enumerate() {
        let end = phases.get(i + 1).map_or(duration, |n| n.t);
        let dt = end - p.t;
        assert!(dt >= 0.0, "phase {i} has negative duration");
        assert!(
            (p.s - s).abs() < 1e-7 && (p.v - v).abs() < 1e-7,
            "phase {i} is discontinuous"
        );
        s += v * dt + 0.5 * p.a * dt * dt;
        v += p.a * dt;
        v_lo = v_lo.min(v);
        v_hi = v_hi.max(v);
    }
    (s, v, v_lo, v_hi)
}

/// Time-optimal motion by brute force: at each 0.1 ms step accelerate (capped at v_max) if the
/// robot can still brake to `v1` before the end, else brake.
fn brute_force_min_time(length: f64, v0: f64, v1: f64, l: &Limits) -> f64 {
    let dt = 1e-4;
    let (mut s, mut v, mut t) = (0.0, v0, 0.0);
    while s < length {
        let up = (v + l.a_max * dt).min(l.v_max);
        let s_up = s + 0.5 * (v + up) * dt;
        let brake_dist = if up > v1 {
            (up * up - v1 * v1) / (2.0 * l.d_max)
        } else {
            0.0
        };
        let next = if s_up + brake_dist <= length {
            up
        } else {
            (v - l.d_max * dt).max(v1.min(v))
        };
        let next = if next <= 0.0 && s < length {
            v1.max(l.a_max * dt)
        } else {
            next
        };
        s += 0.5 * (v + next) * dt;
        v = next;
        t += dt;
    }
    t
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4000, ..ProptestConfig::default() })]

    #[test]
    fn any_duration_between_the_bounds_round_trips((l, v0, v1, length) in segment(), u in 0.0f64..=1.0, wait in 0.0f64..30.0) {
        let t_min = min_time(length, v0, v1, &l).expect("feasible by construction");
        let t_max = max_time(length, v0, v1, &l).expect("feasible by construction");
        let duration = match t_max {
            MaxTime::Finite(max) => t_min + u * (max - t_min),
            MaxTime::Unbounded => t_min + u * wait,
        };
        let profile = synthesize(length, v0, v1, duration, &l).expect("in range");
        prop_assert!((profile.duration - duration).abs() <= 1e-8 * (1.0 + duration));
        let (s, v, v_lo, v_hi) = integrate(&profile.phases, profile.duration, v0);
        prop_assert!((s - length).abs() <= 1e-8 * (1.0 + length), "ends at s = {s} of {length}");
        prop_assert!((v - v1).abs() <= 1e-8, "ends at v = {v}, wanted {v1}");
        prop_assert!(v_lo >= -1e-8 && v_hi <= l.v_max + 1e-8, "speed {v_lo}..{v_hi}");
        for p in &profile.phases {
            prop_assert!(p.a <= l.a_max + 1e-12 && p.a >= -l.d_max - 1e-12, "a = {}", p.a);
        }
        prop_assert_eq!(profile.phases[0].t, 0.0);
    }

    #[test]
    fn durations_outside_the_bounds_are_refused((l, v0, v1, length) in segment(), over in 1e-3f64..5.0) {
        let t_min = min_time(length, v0, v1, &l).expect("feasible");
        let short = synthesize(length, v0, v1, t_min - over, &l);
        prop_assert!(matches!(short, Err(SynthesisError::TooShort { .. })), "{:?}", short);
        if let MaxTime::Finite(max) = max_time(length, v0, v1, &l).expect("feasible") {
            let long = synthesize(length, v0, v1, max + over, &l);
            prop_assert!(matches!(long, Err(SynthesisError::TooLong { .. })), "{:?}", long);
        }
    }

    #[test]
    fn unreachable_boundary_speeds_are_infeasible(l in limits(), f0 in 0.0f64..=1.0, f1 in 0.0f64..=1.0, short in 0.01f64..0.99) {
        let (v0, v1) = (f0 * l.v_max, f1 * l.v_max);
        let need = ((v1 * v1 - v0 * v0) / (2.0 * l.a_max)).max((v0 * v0 - v1 * v1) / (2.0 * l.d_max));
        prop_assume!(need > 1e-6);
        let result = min_time(need * short, v0, v1, &l);
        prop_assert!(
            matches!(result, Err(TimingError::CannotAccelerate { .. } | TimingError::CannotBrake { .. })),
            "{:?}", result
        );
    }

    #[test]
    fn setpoint_boundary_speeds_are_feasible_and_the_ceiling_is_a_lower_bound(
        l in limits(),
        pieces in prop::collection::vec(0.01f64..4.0, 1..12),
    ) {
        let mut cuts = vec![0.0];
        for p in &pieces {
            cuts.push(cuts[cuts.len() - 1] + p);
        }
        let length = cuts[cuts.len() - 1];
        let speeds = max_boundary_speeds(&cuts, &l, 0.0);
        prop_assert_eq!(speeds[0], 0.0);
        prop_assert_eq!(speeds[speeds.len() - 1], 0.0);
        let mut total = 0.0;
        for k in 0..pieces.len() {
            let t = min_time(cuts[k + 1] - cuts[k], speeds[k], speeds[k + 1], &l)
                .expect("setpoint speeds are feasible");
            let ceiling = ceiling_time(cuts[k], cuts[k + 1], length, &l);
            prop_assert!(ceiling <= t + 1e-9, "segment {}: ceiling {} > min time {}", k, ceiling, t);
            total += t;
        }
        // Over the whole path both are the single-robot optimum.
        let whole = min_time(length, 0.0, 0.0, &l).expect("feasible");
        prop_assert!((ceiling_time(0.0, length, length, &l) - whole).abs() < 1e-9);
        prop_assert!(total >= whole - 1e-9);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn minimum_time_agrees_with_a_fine_step_simulation(l in limits(), f0 in 0.0f64..=1.0, f1 in 0.0f64..=1.0, extra in 0.05f64..3.0) {
        let (v0, v1) = (f0 * l.v_max, f1 * l.v_max);
        let need = ((v1 * v1 - v0 * v0) / (2.0 * l.a_max)).max((v0 * v0 - v1 * v1) / (2.0 * l.d_max)).max(0.0);
        let length = need + extra;
        let exact = min_time(length, v0, v1, &l).expect("feasible");
        let simulated = brute_force_min_time(length, v0, v1, &l);
        prop_assert!((exact - simulated).abs() < 2e-3 + 1e-3 * exact, "exact {} vs simulated {}", exact, simulated);
        // The simulation can never beat the optimum by more than its step.
        prop_assert!(simulated >= exact - 2e-4);
    }
}

/// Regression (found by hot replanning, which starts robots moving): accelerating from
/// 0.968 m/s to v_max over 6.3 cm, T_min and T_max are one time and rounding put T_max 2e-16 s
/// below T_min; synthesis panicked in `f64::clamp`. Values as the replanner produced them.
#[test]
fn synthesis_where_rounding_puts_t_max_below_t_min_does_not_panic() {
    let l = Limits {
        v_max: 1.0,
        a_max: 0.5,
        d_max: 0.5,
    };
    let (length, v0, v1, duration) = (
        6.305958237684273e-2,
        9.679568263218964e-1,
        1.0,
        6.408634735620766e-2,
    );
    let t_min = min_time(length, v0, v1, &l).expect("feasible");
    let Ok(MaxTime::Finite(t_max)) = max_time(length, v0, v1, &l) else {
        panic!("a robot at 0.97 m/s cannot stop in 6 cm");
    };
    assert!(
        t_max <= t_min,
        "the case needs t_max {t_max} <= t_min {t_min}"
    );
    let profile = synthesize(length, v0, v1, duration, &l).expect("synthesises");
    assert!((profile.duration - t_min).abs() < 1e-9);
}
