//! Stages 5 and 6 of a replan: the running schedule's past up to the switch joined with the
//! remainder's motion, so position and velocity are continuous, then the independent check of
//! the joined schedule from the switch on.

use super::remainder::Remainder;
use super::{Measured, ReplanError, RunningPlan};
use crate::check::{DEFAULT_TIME_STEP, check_from};
use crate::timing::{min_time, synthesize};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{Phase, RobotScheduleDoc, SCHEDULE_FORMAT, ScheduleDoc};
use kinofleet_shared::dynamics::Limits;
use kinofleet_shared::profile::Profile;

/// The full schedule: each remainder robot's past phases before `t_s`, then its remainder
/// phases shifted to `t_s` and its cut arc length; robots that had arrived keep theirs.
pub(super) fn join_schedule(
    running: &RunningPlan,
    remainder: &Remainder,
    planned: &ScheduleDoc,
    t_s: f64,
    measured: &[Option<Measured>],
) -> ScheduleDoc {
    let fleet = &running.fleet;
    let mut robots_doc = Vec::new();
    for (i, robot) in fleet.robots.iter().enumerate() {
        let id = &robot.body.id;
        let old_entry = running.schedule.robots.iter().find(|r| r.id == *id);
        let mut phases: Vec<Phase> = match remainder.robot(i) {
            Some(r) => {
                let m = measured.get(i).and_then(Option::as_ref);
                let (past, ready) = old_entry.map_or((Vec::new(), t_s), |e| {
                    past_phases(&e.phases, m, &robot.dynamics.limits, t_s)
                });
                let ahead =
                    delayed_remainder(&planned.robots[r].phases, t_s, ready).map(|p| Phase {
                        s: p.s + remainder.robot_cut[r],
                        ..p
                    });
                past.into_iter().chain(ahead).collect()
            }
            None => old_entry.map_or(Vec::new(), |e| e.phases.clone()),
        };
        phases.dedup_by(|b, a| a.a == b.a && b.t > a.t && a.t < t_s && b.t >= t_s);
        let phases = without_instant_phases(phases);
        robots_doc.push(RobotScheduleDoc {
            id: id.clone(),
            length: remainder.joined_fleet.robots[i].body.path.length(),
            phases,
        });
    }
    let makespan = robots_doc
        .iter()
        .filter_map(|r| r.phases.last().map(|p| p.t))
        .fold(0.0, f64::max);
    ScheduleDoc {
        format: SCHEDULE_FORMAT.to_string(),
        scenario: fleet.name.clone(),
        model: running.schedule.model.clone(),
        makespan,
        lower_bound: None,
        robots: robots_doc,
        stats: None,
    }
}

/// Checks `schedule` from `t_s` on against the joined fleet grown by the tracking margin
/// (`padded_full`), at [`check_step`]; a failure is a bug and refuses the replan.
pub(super) fn check_joined(
    padded_full: &Fleet,
    joined_fleet: &Fleet,
    margin: f64,
    schedule: &ScheduleDoc,
    t_s: f64,
) -> Result<(), ReplanError> {
    let report = check_from(padded_full, schedule, check_step(joined_fleet, margin), t_s);
    if report.is_valid() {
        Ok(())
    } else {
        Err(ReplanError::Check(report.first_violations(3)))
    }
}

/// Time step of the check of a joined schedule. The check places footprints grown by the
/// tracking margin; between two samples no footprint point moves more than `v_max (1 +
/// kappa_max r)` times the step, so a step of a quarter of the margin over the fastest
/// relative speed keeps the unpadded footprints at least 3/4 of the margin apart wherever the
/// padded ones are clear at the samples. Without a margin, the schedule check's 1 ms.
fn check_step(fleet: &Fleet, margin: f64) -> f64 {
    if margin <= 0.0 {
        return DEFAULT_TIME_STEP;
    }
    let fastest_point = fleet
        .robots
        .iter()
        .map(|r| {
            let path = &r.body.path;
            r.dynamics.limits.v_max
                * (1.0 + path.max_abs_curvature(0.0, path.length()) * r.body.footprint.radius())
        })
        .chain(fleet.moving_obstacles.iter().map(|o| {
            let path = &o.body.path;
            let top = o.profile.phases().iter().map(|p| p.v).fold(0.0, f64::max);
            top * (1.0 + path.max_abs_curvature(0.0, path.length()) * o.body.footprint.radius())
        }))
        .fold(1e-9, f64::max);
    // Relative motion of two bodies: twice the fastest point.
    (margin / (4.0 * 2.0 * fastest_point)).clamp(DEFAULT_TIME_STEP / 2.0, 5.0 * DEFAULT_TIME_STEP)
}

/// `phases` with every phase that lasts no time dropped (the next one starts where it does).
///
/// Regression (`kinofleet-demo radial12` with 18 replans, "internal error: … phases[3].t =
/// 10.181541592995213 does not follow phases[2].t = 10.181541592995213"): a past shifted by a
/// robot's lag can round two phases a few ulps apart onto one instant.
fn without_instant_phases(phases: Vec<Phase>) -> Vec<Phase> {
    let mut out: Vec<Phase> = Vec::with_capacity(phases.len());
    for p in phases {
        if out.last().is_some_and(|last| p.t <= last.t) {
            out.pop();
        }
        out.push(p);
    }
    out
}

/// A remainder's phases on the joined schedule's clock: from `t_s` on, or, for a robot whose
/// past reaches its start (at rest) only at `ready` (after `t_s`: still braking at the
/// switch), resting there from `ready` and leaving no earlier than then (later than its
/// remainder planned by what that takes; the joined schedule's check judges the delay).
fn delayed_remainder(phases: &[Phase], t_s: f64, ready: f64) -> impl Iterator<Item = Phase> {
    let departure = phases
        .iter()
        .find(|p| p.v != 0.0 || p.a != 0.0)
        .map_or(0.0, |p| p.t);
    let delay = (ready - t_s - departure).max(0.0);
    let rest_until = if ready > t_s {
        departure
    } else {
        f64::NEG_INFINITY
    };
    let rest = (ready > t_s && t_s + delay + departure > ready).then_some(Phase {
        t: ready,
        s: 0.0,
        v: 0.0,
        a: 0.0,
    });
    rest.into_iter().chain(
        phases
            .iter()
            .filter(move |p| p.t >= rest_until)
            .map(move |p| Phase {
                t: p.t + t_s + delay,
                ..*p
            }),
    )
}

/// A robot's motion before the switch as it really went, and when it reaches the state the
/// remainder starts from (`t_s`, or later for a robot still braking at the switch): its
/// phases before `t_s`, shifted later by its lag (a rest at the start in front), or, for a
/// robot at rest at `s` (moving at `v` there), the fastest motion from its start to rest at
/// `s` (to `v` at `s`) ending at `t_s` or when it comes to rest there.
fn past_phases(
    phases: &[Phase],
    measured: Option<&Measured>,
    limits: &Limits,
    t_s: f64,
) -> (Vec<Phase>, f64) {
    let (shifted, lag, ready): (Vec<Phase>, f64, f64) = match measured {
        None => {
            let past = phases.iter().filter(|p| p.t < t_s).cloned().collect();
            return (past, t_s);
        }
        Some(Measured::Behind { lag }) => (phases.to_vec(), lag.max(0.0), t_s),
        Some(Measured::Standing { s }) => resting_at(*s, t_s, limits),
        Some(&(Measured::Stopping { s, until } | Measured::Lost { s, until })) => {
            resting_at(s, until.max(t_s), limits)
        }
        Some(Measured::Moving { s, v }) => {
            // `serve` never measures a speed the robot could not reach from rest by `s`.
            let approach = min_time(*s, 0.0, *v, limits)
                .ok()
                .and_then(|t| synthesize(*s, 0.0, *v, t, limits).ok());
            approach.map_or((Vec::new(), t_s, t_s), |p| {
                (p.phases, (t_s - p.duration).max(0.0), t_s)
            })
        }
    };
    let rest = Phase {
        t: 0.0,
        s: 0.0,
        v: 0.0,
        a: 0.0,
    };
    let mut out: Vec<Phase> = Vec::new();
    if lag > 0.0 {
        out.push(rest);
    }
    out.extend(
        shifted
            .into_iter()
            .map(|p| Phase { t: p.t + lag, ..p })
            .filter(|p| p.t < ready),
    );
    (out, ready)
}

/// The fastest motion from the start to rest at `s`, arriving at `at` (later if it cannot
/// be there sooner): its phases, the lag they start with, and when it arrives.
fn resting_at(s: f64, at: f64, limits: &Limits) -> (Vec<Phase>, f64, f64) {
    let approach = Profile::fastest_alone(s, limits);
    let arrival = approach.arrival_time();
    let lag = (at - arrival).max(0.0);
    (approach.phases().to_vec(), lag, arrival + lag)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn phase(t: f64, s: f64, v: f64, a: f64) -> Phase {
        Phase { t, s, v, a }
    }

    /// Two phases an ulp apart in the running schedule land on one instant once shifted by a
    /// lag; the joined past must still have strictly increasing times and the same motion.
    #[test]
    fn a_past_shifted_by_its_lag_never_has_two_phases_at_one_instant() {
        let limits = Limits {
            v_max: 1.0,
            a_max: 0.5,
            d_max: 0.5,
        };
        let (t1, lag) = (1.5_f64, 1.0);
        let t2 = f64::from_bits(t1.to_bits() + 1);
        assert_eq!(
            t1 + lag,
            t2 + lag,
            "the shift must round the two phases together"
        );
        let running = vec![
            phase(0.0, 0.0, 0.0, 0.5),
            phase(t1, 0.5625, 0.75, 0.0),
            phase(t2, 0.5625, 0.75, -0.25),
            phase(4.5, 1.6875, 0.0, 0.0),
        ];
        let (past, ready) = past_phases(&running, Some(&Measured::Behind { lag }), &limits, 9.0);
        assert_eq!(ready, 9.0);
        let joined = without_instant_phases(past);
        assert!(
            joined.windows(2).all(|w| w[1].t > w[0].t),
            "times not increasing: {joined:?}"
        );
        let braking = joined
            .iter()
            .find(|p| p.t == t1 + lag)
            .expect("a phase at 2.5 s");
        assert_eq!(
            braking.a, -0.25,
            "the motion after the instant is kept: {joined:?}"
        );
        assert_eq!(joined.last().map(|p| p.t), Some(4.5 + lag));
    }
}
