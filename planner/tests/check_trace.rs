//! `check_trace`: what robots really did, checked for collisions, arrival and continuity.
//!
//! Traces here are made from planned schedules with known distortions, so each test knows
//! whether the trace must pass: a delayed robot must be caught colliding, and robots that stay
//! within the tracking budget of a schedule planned with that budget must never collide.

mod common;

use common::Rng;
use kinofleet_planner::check::trace::{TraceViolation, check_trace};
use kinofleet_planner::schedule::{PlanConfig, plan};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{RobotTraceDoc, ScheduleDoc, TRACE_FORMAT, TraceDoc, TraceSample};
use kinofleet_shared::profile::Profile;

const STEP: f64 = 0.005;

fn planned(fleet: &Fleet, margin: f64) -> ScheduleDoc {
    let config = PlanConfig {
        tracking_margin: margin,
        ..PlanConfig::default()
    };
    plan(fleet, &config, &|_| {}).expect("plans").schedule
}

/// A trace of `doc` in which robot `i` is at arc length `offset(i, t, s_plan)` at time `t`.
fn trace_with(
    fleet: &Fleet,
    doc: &ScheduleDoc,
    offset: &dyn Fn(usize, f64, f64) -> f64,
) -> TraceDoc {
    let until = doc.makespan + 2.0;
    let robots = fleet
        .robots
        .iter()
        .enumerate()
        .map(|(i, robot)| {
            let entry = doc
                .robots
                .iter()
                .find(|e| e.id == robot.body.id)
                .expect("entry");
            let path = &robot.body.path;
            let profile = Profile::new(entry.phases.clone(), path.length(), None).expect("profile");
            let samples = (0..=(until / STEP) as usize)
                .map(|k| {
                    let t = k as f64 * STEP;
                    let planned = profile.state_at(t);
                    let s = offset(i, t, planned.s).clamp(0.0, path.length());
                    let pose = path.pose_at(s);
                    TraceSample {
                        t,
                        pose: [pose.x, pose.y, pose.theta],
                        s,
                        v: planned.v,
                        setpoint_t: t,
                        setpoint_v: planned.v,
                        error: (s - planned.s).abs(),
                    }
                })
                .collect();
            let goal = path.pose_at(path.length());
            RobotTraceDoc {
                id: robot.body.id.clone(),
                goal: [goal.x, goal.y, goal.theta],
                samples,
            }
        })
        .collect();
    TraceDoc {
        format: TRACE_FORMAT.to_string(),
        scenario: fleet.name.clone(),
        time_scale: 1.0,
        robots,
        setpoint_latency_ns: None,
        takeovers: Vec::new(),
    }
}

fn overlaps(report: &kinofleet_planner::check::trace::TraceReport) -> usize {
    report
        .violations
        .iter()
        .filter(|v| matches!(v, TraceViolation::Overlap(_)))
        .count()
}

#[test]
fn a_trace_that_follows_its_schedule_exactly_is_valid_and_arrives_on_time() {
    let fleet = common::scenario("cross5");
    let doc = planned(&fleet, 0.0);
    // Within 1 mm of the goal a robot braking at 0.5 m/s^2 is 63 ms from stopping.
    let report = check_trace(&fleet, &trace_with(&fleet, &doc, &|_, _, s| s), 1e-3, 1e-3);
    assert!(report.is_valid(), "{:?}", report.violations);
    let achieved = report.makespan().expect("all arrived");
    assert!(
        achieved <= doc.makespan && doc.makespan - achieved < 0.1,
        "{achieved} vs {}",
        doc.makespan
    );
}

#[test]
fn a_robot_running_late_into_a_zone_is_caught_colliding() {
    // Delaying robots one at a time by 1.5 s: each robot that crosses after another one
    // arrives late at the crossing and must be reported (named) as overlapping.
    let fleet = common::scenario("cross5");
    let doc = planned(&fleet, 0.0);
    let mut caught = 0;
    for late in 0..fleet.robots.len() {
        let doc_ref = &doc;
        let fleet_ref = &fleet;
        let trace = trace_with(&fleet, &doc, &move |i, t, s| {
            if i != late {
                return s;
            }
            let entry = &doc_ref.robots[i];
            let p = Profile::new(
                entry.phases.clone(),
                fleet_ref.robots[i].body.path.length(),
                None,
            )
            .expect("profile");
            p.state_at(t - 1.5).s
        });
        let report = check_trace(&fleet, &trace, 1e-3, 0.02);
        if overlaps(&report) > 0 {
            caught += 1;
            let id = &fleet.robots[late].body.id;
            assert!(
                report
                    .violations
                    .iter()
                    .any(|v| v.to_string().contains(id.as_str())),
                "the late robot {id} is named: {:?}",
                report.violations
            );
        }
    }
    assert!(caught >= 2, "only {caught} of 5 late robots collided");
}

#[test]
fn robots_within_the_tracking_budget_never_collide() {
    // Schedules planned with a margin keep real footprints apart for any tracking error
    // whose footprint displacement stays within the margin: random smooth lags and leads.
    let margin = 0.05;
    for name in ["cross8", "scc12"] {
        let fleet = common::scenario(name);
        let doc = planned(&fleet, margin);
        let mut rng = Rng(17);
        for case in 0..6 {
            let waves: Vec<(f64, f64, f64)> = fleet
                .robots
                .iter()
                .map(|r| {
                    // Arc-length error bound giving at most `margin` vertex displacement.
                    let kappa = r.body.path.max_abs_curvature(0.0, r.body.path.length());
                    let bound = 0.98 * margin / (1.0 + kappa * r.body.footprint.radius());
                    (
                        bound,
                        0.2 + 2.0 * rng.uniform(0.0, 1.0),
                        std::f64::consts::TAU * rng.uniform(0.0, 1.0),
                    )
                })
                .collect();
            let trace = trace_with(&fleet, &doc, &|i, t, s| {
                let (a, w, phase) = waves[i];
                s + a * (w * t + phase).sin()
            });
            let report = check_trace(&fleet, &trace, 1e-3, 0.2);
            assert_eq!(
                overlaps(&report),
                0,
                "{name} case {case}: {:?}",
                report.violations
            );
        }
    }
}

#[test]
fn setpoint_jumps_unfinished_runs_and_unknown_robots_are_reported() {
    let fleet = common::scenario("cross5");
    let doc = planned(&fleet, 0.0);
    let mut trace = trace_with(&fleet, &doc, &|_, _, s| s);
    trace.robots[1].samples[400].setpoint_v += 0.3;
    let n = trace.robots[2].samples.len();
    trace.robots[2].samples.truncate(n / 2);
    trace.robots[3].id = "ghost".into();
    let report = check_trace(&fleet, &trace, 1e-3, 0.02);
    let text: Vec<String> = report.violations.iter().map(ToString::to_string).collect();
    let id = |i: usize| fleet.robots[i].body.id.clone();
    assert!(
        report
            .violations
            .contains(&TraceViolation::UnknownOrDuplicateRobot("ghost".into()))
    );
    assert!(
        report
            .violations
            .contains(&TraceViolation::MissingRobot(id(3)))
    );
    assert!(
        report
            .violations
            .iter()
            .any(|v| matches!(v, TraceViolation::SetpointJump { id: who, .. } if *who == id(1))),
        "{text:?}"
    );
    assert!(
        report
            .violations
            .iter()
            .any(|v| matches!(v, TraceViolation::NotArrived { id: who, .. } if *who == id(2))),
        "{text:?}"
    );
    assert_eq!(report.makespan(), None);
}

#[test]
fn a_robot_that_teleports_is_reported() {
    let fleet = common::scenario("cross5");
    let doc = planned(&fleet, 0.0);
    let mut trace = trace_with(&fleet, &doc, &|_, _, s| s);
    trace.robots[2].samples[300].pose[0] += 0.2;
    let report = check_trace(&fleet, &trace, 1e-3, 0.02);
    let id = fleet.robots[2].body.id.clone();
    assert!(
        report
            .violations
            .iter()
            .any(|v| matches!(v, TraceViolation::PositionJump { id: who, .. } if *who == id)),
        "{:?}",
        report.violations
    );
}

#[test]
fn samples_going_back_in_time_are_rejected_with_their_index() {
    let fleet = common::scenario("poses4");
    let doc = planned(&fleet, 0.0);
    let mut trace = trace_with(&fleet, &doc, &|_, _, s| s);
    trace.robots[0].samples[10].t = 0.0;
    trace.robots[1].samples[5].pose[0] = f64::NAN;
    let report = check_trace(&fleet, &trace, 1e-3, 0.02);
    assert!(report.violations.contains(&TraceViolation::BadSample {
        id: fleet.robots[0].body.id.clone(),
        index: 10
    }));
    assert!(report.violations.contains(&TraceViolation::BadSample {
        id: fleet.robots[1].body.id.clone(),
        index: 5
    }));
}
