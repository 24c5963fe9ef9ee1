//! `check_trace`: what robots really did, checked for collisions, arrival and continuity.
//!
//! Traces here are made from planned schedules with known distortions, so each test knows
//! whether the trace must pass: a delayed robot must be caught colliding, and robots that stay
//! within the tracking budget of a schedule planned with that budget must never collide.

mod common;

use common::Rng;
use kinofleet_planner::check::trace::{
    SPEED_TOLERANCE, TraceCheckConfig, TraceViolation, check_trace,
};
use kinofleet_planner::schedule::{PlanConfig, plan};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{
    RobotTraceDoc, ScheduleDoc, SetpointRecord, TRACE_FORMAT, TraceDoc, TraceSample,
};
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
                        setpoint: None,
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
        record_step: Some(STEP),
        planned_makespan: Some(doc.makespan),
        lost_setpoints: 0,
        watchdog_stops: 0,
        complete: true,
        torn_lines: 0,
    }
}

/// The judge's settings: a 1 ms sweep, `arrival` m to the goal, no tracking margin (these
/// traces record the along-track offset as their error).
fn judge(arrival: f64) -> TraceCheckConfig {
    TraceCheckConfig {
        time_step: 1e-3,
        arrival_tolerance: arrival,
        tracking_margin: None,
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
    let report = check_trace(
        &fleet,
        &trace_with(&fleet, &doc, &|_, _, s| s),
        &judge(1e-3),
    );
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
        let report = check_trace(&fleet, &trace, &judge(0.02));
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
            let report = check_trace(&fleet, &trace, &judge(0.2));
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
    let report = check_trace(&fleet, &trace, &judge(0.02));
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
    let report = check_trace(&fleet, &trace, &judge(0.02));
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
    let report = check_trace(&fleet, &trace, &judge(0.02));
    assert!(report.violations.contains(&TraceViolation::BadSample {
        id: fleet.robots[0].body.id.clone(),
        index: 10
    }));
    assert!(report.violations.contains(&TraceViolation::BadSample {
        id: fleet.robots[1].body.id.clone(),
        index: 5
    }));
}

/// Every blind spot the judge closes, each made to break on purpose in a trace that is
/// otherwise exact: the judge must name the robot and the span.
#[test]
fn gaps_late_starts_early_ends_and_dead_recorders_are_reported_not_interpolated() {
    let fleet = common::scenario("cross5");
    let doc = planned(&fleet, 0.0);
    let clean = trace_with(&fleet, &doc, &|_, _, s| s);
    let id = |i: usize| fleet.robots[i].body.id.clone();
    let mut trace = clean.clone();
    // robot 0: 0.5 s without samples in the middle
    trace.robots[0].samples.drain(1000..1100);
    // robot 1: recording starts 1 s late
    trace.robots[1].samples.drain(..200);
    // robot 2: recording ends 2 s early (keeps its last sample away from the goal)
    let n = trace.robots[2].samples.len();
    trace.robots[2].samples.truncate(n - 400);
    trace.complete = false;
    let report = check_trace(&fleet, &trace, &judge(0.02));
    let has = |f: &dyn Fn(&TraceViolation) -> bool| report.violations.iter().any(f);
    assert!(
        has(&|v| matches!(v, TraceViolation::Gap { id: who, from, to }
            if *who == id(0) && (*from - 4.995).abs() < 1e-9 && (*to - 5.5).abs() < 1e-9)),
        "{:?}",
        report.violations
    );
    assert!(has(
        &|v| matches!(v, TraceViolation::Uncovered { id: who, from, to }
            if *who == id(1) && *from == 0.0 && (*to - 1.0).abs() < 1e-9)
    ));
    assert!(has(
        &|v| matches!(v, TraceViolation::Uncovered { id: who, to, .. }
            if *who == id(2) && *to > 2.0)
    ));
    assert!(has(&|v| matches!(v, TraceViolation::Incomplete { .. })));
    // The clean trace has none of these.
    let report = check_trace(&fleet, &clean, &judge(0.02));
    assert!(report.is_valid(), "{:?}", report.violations);
}

#[test]
fn a_setpoint_clock_running_backwards_is_reported() {
    let fleet = common::scenario("cross5");
    let doc = planned(&fleet, 0.0);
    let mut trace = trace_with(&fleet, &doc, &|_, _, s| s);
    trace.robots[3].samples[500].setpoint_t -= 0.5;
    let report = check_trace(&fleet, &trace, &judge(0.02));
    let id = fleet.robots[3].body.id.clone();
    assert!(
        report.violations.iter().any(
            |v| matches!(v, TraceViolation::SetpointClockBackwards { id: who, .. } if *who == id)
        ),
        "{:?}",
        report.violations
    );
}

#[test]
fn measured_speed_and_acceleration_beyond_the_limits_are_reported() {
    let fleet = common::scenario("cross5");
    let doc = planned(&fleet, 0.0);
    let limits = fleet.robots[0].dynamics.limits;
    let mut trace = trace_with(&fleet, &doc, &|_, _, s| s);
    // 10 % above v_max for a moment (beyond the 2 % tolerance), reached within one sample.
    trace.robots[0].samples[600].v = 1.1 * limits.v_max;
    let report = check_trace(&fleet, &trace, &judge(0.02));
    let id = fleet.robots[0].body.id.clone();
    assert!(report.violations.iter().any(
        |v| matches!(v, TraceViolation::Overspeed { id: who, v, .. } if *who == id && *v > limits.v_max)
    ));
    assert!(
        report
            .violations
            .iter()
            .any(|v| matches!(v, TraceViolation::Overaccel { id: who, .. } if *who == id)),
        "{:?}",
        report.violations
    );
    // Within the stated tolerances nothing is reported.
    let mut trace = trace_with(&fleet, &doc, &|_, _, s| s);
    let k = trace.robots[0]
        .samples
        .iter()
        .position(|s| s.v >= limits.v_max - 1e-9)
        .expect("robot 0 cruises");
    trace.robots[0].samples[k].v *= 1.0 + 0.5 * SPEED_TOLERANCE;
    let report = check_trace(&fleet, &trace, &judge(0.02));
    assert!(
        !report
            .violations
            .iter()
            .any(|v| matches!(v, TraceViolation::Overspeed { .. })),
        "{:?}",
        report.violations
    );
}

#[test]
fn tracking_beyond_the_plans_margin_is_reported_with_the_margin() {
    let fleet = common::scenario("cross5");
    let doc = planned(&fleet, 0.05);
    // robot 4 runs 6 cm behind its setpoint from t = 3 s on
    let trace = trace_with(&fleet, &doc, &|i, t, s| {
        if i == 4 && t > 3.0 { s - 0.06 } else { s }
    });
    let config = TraceCheckConfig {
        tracking_margin: Some(0.05),
        ..judge(0.1)
    };
    let report = check_trace(&fleet, &trace, &config);
    let id = fleet.robots[4].body.id.clone();
    assert!(
        report.violations.iter().any(|v| matches!(v,
            TraceViolation::BeyondMargin { id: who, error, margin, .. }
                if *who == id && *error > 0.05 && *margin == 0.05)),
        "{:?}",
        report.violations
    );
    assert_eq!(report.planned_makespan, Some(doc.makespan));
}

#[test]
fn a_streamed_trace_reads_back_and_a_torn_last_line_marks_it_incomplete() {
    use kinofleet_shared::document::{TraceEnd, TraceWriter};
    let fleet = common::scenario("poses4");
    let doc = planned(&fleet, 0.0);
    let trace = trace_with(&fleet, &doc, &|_, _, s| s);
    let mut bytes = Vec::new();
    {
        let mut w = TraceWriter::new(&mut bytes, &trace.scenario, 1.0, STEP).expect("header");
        for r in &trace.robots {
            w.goal(&r.id, r.goal).expect("goal");
        }
        for k in 0..trace.robots[0].samples.len() {
            for r in &trace.robots {
                if let Some(s) = r.samples.get(k) {
                    w.sample(&r.id, *s).expect("sample");
                }
            }
        }
        w.end(TraceEnd {
            planned_makespan: Some(doc.makespan),
            ..TraceEnd::default()
        })
        .expect("end");
    }
    let text = String::from_utf8(bytes).expect("utf8");
    let back = TraceDoc::parse(&text).expect("reads");
    assert!(back.complete && back.torn_lines == 0);
    assert_eq!(back.robots.len(), trace.robots.len());
    for (b, t) in back.robots.iter().zip(&trace.robots) {
        assert_eq!(
            (&b.id, b.goal, b.samples.len()),
            (&t.id, t.goal, t.samples.len())
        );
        if let Some(k) = (0..b.samples.len()).find(|&k| b.samples[k] != t.samples[k]) {
            panic!(
                "{}: sample {k}: {:?} vs {:?}",
                b.id, b.samples[k], t.samples[k]
            );
        }
    }
    assert!(check_trace(&fleet, &back, &judge(0.02)).is_valid());
    // Killed mid-write: no end line, half a sample line.
    let cut = text[..text.len() / 2].to_string();
    let torn = TraceDoc::parse(&cut).expect("reads what is there");
    assert!(!torn.complete && torn.torn_lines <= 1);
    let report = check_trace(&fleet, &torn, &judge(0.02));
    assert!(
        report
            .violations
            .iter()
            .any(|v| matches!(v, TraceViolation::Incomplete { .. }))
    );
}

#[test]
fn version_2_samples_read_without_a_setpoint_pose_and_a_wrong_length_names_its_line() {
    let header = r#"{"format":"kinofleet-trace/2","scenario":"poses4","time_scale":1.0}"#;
    let v2 = format!(
        "{header}\n{{\"robot\":\"r0\",\"sample\":[0,1,2,0,0,0,0,0,0]}}\n{{\"end\":{{}}}}\n"
    );
    let doc = TraceDoc::parse(&v2).expect("a version-2 trace reads");
    assert_eq!(doc.robots[0].samples[0].setpoint, None);
    let v3 = v2
        .replace("kinofleet-trace/2", TRACE_FORMAT)
        .replace("0,0,0,0,0]", "0,0,0,0,0,1.5,2.5,0.25,7.5,1]");
    let doc = TraceDoc::parse(&v3).expect("a version-3 trace reads");
    assert_eq!(
        doc.robots[0].samples[0].setpoint,
        Some(SetpointRecord {
            pose: [1.5, 2.5, 0.25],
            clock: 7.5,
            held: true
        })
    );
    let bad = v2.replace("0,0,0,0,0]", "0,0,0,0,0,1]");
    let err = TraceDoc::parse(&bad).expect_err("10 values are neither version");
    assert!(err.to_string().starts_with("line 2:"), "{err}");
}
