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
                let past = old_entry.map_or(Vec::new(), |e| {
                    let m = measured.get(i).and_then(Option::as_ref);
                    past_phases(&e.phases, m, &robot.dynamics.limits, t_s)
                });
                let ahead = planned.robots[r].phases.iter().map(|p| Phase {
                    t: p.t + t_s,
                    s: p.s + remainder.robot_cut[r],
                    v: p.v,
                    a: p.a,
                });
                past.into_iter().chain(ahead).collect()
            }
            None => old_entry.map_or(Vec::new(), |e| e.phases.clone()),
        };
        phases.dedup_by(|b, a| a.a == b.a && b.t > a.t && a.t < t_s && b.t >= t_s);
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

/// A robot's motion before the switch as it really went: its phases before `t_s`, shifted
/// later by its lag (a rest at the start in front), or, for a robot standing at `s` (moving
/// at `v` there), the fastest motion from its start to rest at `s` (to `v` at `s`) ending at
/// `t_s`. Either ends at the state the remainder starts from.
fn past_phases(
    phases: &[Phase],
    measured: Option<&Measured>,
    limits: &Limits,
    t_s: f64,
) -> Vec<Phase> {
    let (shifted, lag): (Vec<Phase>, f64) = match measured {
        None => return phases.iter().filter(|p| p.t < t_s).cloned().collect(),
        Some(Measured::Behind { lag }) => (phases.to_vec(), lag.max(0.0)),
        Some(Measured::Standing { s }) => {
            let approach = Profile::fastest_alone(*s, limits);
            let lag = (t_s - approach.arrival_time()).max(0.0);
            (approach.phases().to_vec(), lag)
        }
        Some(Measured::Moving { s, v }) => {
            // `serve` never measures a speed the robot could not reach from rest by `s`.
            let approach = min_time(*s, 0.0, *v, limits)
                .ok()
                .and_then(|t| synthesize(*s, 0.0, *v, t, limits).ok());
            approach.map_or((Vec::new(), t_s), |p| {
                (p.phases, (t_s - p.duration).max(0.0))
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
            .filter(|p| p.t < t_s),
    );
    out
}
