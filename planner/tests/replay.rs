//! The replay page's data: waits are explained by the motion itself, inputs that do not fit
//! their scenario are named, and the page carries everything inline. (What the page draws is
//! checked in a real browser: `tests/tests/replay_browser.rs`.)

mod common;

use kinofleet_planner::replay::{ReplayConfig, ReplayError, WaitKind, from_schedule, from_trace};
use kinofleet_planner::schedule::{PlanConfig, plan};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{RobotTraceDoc, ScheduleDoc, TRACE_FORMAT, TraceDoc, TraceSample};
use kinofleet_shared::profile::Profile;

fn planned(fleet: &Fleet) -> ScheduleDoc {
    plan(fleet, &PlanConfig::default(), &|_| {})
        .expect("plans")
        .schedule
}

fn profile(fleet: &Fleet, doc: &ScheduleDoc, i: usize) -> Profile {
    let robot = &fleet.robots[i];
    let entry = doc.entry(&robot.body.id).expect("entry");
    Profile::new(entry.phases.clone(), robot.body.path.length(), None).expect("profile")
}

#[test]
fn every_wait_of_a_planned_schedule_is_held_by_a_robot_leaving_its_zone_during_it() {
    for name in ["cross12", "radial8", "lane4"] {
        let fleet = common::scenario(name);
        let doc = planned(&fleet);
        let replay = from_schedule(&fleet, &doc, &ReplayConfig::default()).expect("replay");
        let mut waits = 0;
        for (i, robot) in replay.robots.iter().enumerate() {
            let mine = profile(&fleet, &doc, i);
            for w in &robot.waits {
                waits += 1;
                assert_eq!(w.kind, WaitKind::Planned, "a schedule only plans its waits");
                // Independently of the replay's samples: the schedule really stands still.
                let mid = mine.state_at(0.5 * (w.from + w.to));
                assert!(
                    mid.v < 1e-6,
                    "{name} {}: moving in its wait {w:?}",
                    robot.id
                );
                let (Some(z), Some(by)) = (w.zone, &w.by) else {
                    panic!("{name} {}: a planned wait with no holder: {w:?}", robot.id);
                };
                let zone = &robot.zones[z];
                assert_eq!(&zone.other, by);
                assert!(
                    zone.s[0] >= w.s - 1e-3,
                    "{name} {}: zone behind it",
                    robot.id
                );
                let j = fleet
                    .robots
                    .iter()
                    .position(|r| &r.body.id == by)
                    .expect("held by a robot");
                let leaves = profile(&fleet, &doc, j).time_leaving(zone.other_s[1]);
                let enters = mine.time_reaching(zone.s[0]);
                assert!(
                    w.from - replay.step <= leaves && leaves <= enters + replay.step,
                    "{name} {}: {by} leaves at {leaves}, wait {w:?}, enters at {enters}",
                    robot.id
                );
            }
        }
        assert!(waits > 0, "{name}: the plan has waits to explain");
    }
}

#[test]
fn a_replay_is_sampled_at_its_step_and_ends_with_the_makespan() {
    let fleet = common::scenario("obstacles4");
    let doc = planned(&fleet);
    let config = ReplayConfig {
        step: 0.1,
        ..ReplayConfig::default()
    };
    let replay = from_schedule(&fleet, &doc, &config).expect("replay");
    let n = (doc.makespan / 0.1).ceil() as usize + 1;
    assert_eq!((replay.start, replay.end), (0.0, doc.makespan.max(0.1)));
    assert!(!replay.moving.is_empty(), "obstacles4 has moving obstacles");
    for track in replay
        .robots
        .iter()
        .map(|r| &r.track)
        .chain(replay.moving.iter().map(|m| &m.track))
    {
        assert_eq!(track.x.len(), n);
        assert_eq!(
            [track.y.len(), track.th.len(), track.s.len(), track.v.len()],
            [n; 4]
        );
    }
    // The moving obstacle really moves.
    let m = &replay.moving[0].track;
    assert!((m.x[0] - m.x[n - 1]).hypot(m.y[0] - m.y[n - 1]) > 0.5);
    let html = replay.html();
    assert!(html.contains("\"format\":\"kinofleet-replay/1\""));
    for outside in ["http://", "https://", "<link", " src="] {
        assert!(
            !html.contains(outside),
            "the page reaches outside: {outside}"
        );
    }
}

#[test]
fn inputs_that_do_not_fit_their_scenario_are_named() {
    let fleet = common::scenario("poses4");
    let mut doc = planned(&fleet);
    let config = ReplayConfig::default();
    let mut other = doc.clone();
    other.scenario = "cross12".into();
    assert_eq!(
        from_schedule(&fleet, &other, &config).expect_err("refused"),
        ReplayError::ScenarioName {
            what: "schedule",
            expected: fleet.name.clone(),
            found: "cross12".into()
        }
    );
    let gone = doc.robots.remove(1).id;
    assert_eq!(
        from_schedule(&fleet, &doc, &config).expect_err("refused"),
        ReplayError::MissingRobot(gone)
    );
    let bad_step = ReplayConfig {
        step: 0.0,
        ..config
    };
    assert_eq!(
        from_schedule(&fleet, &planned(&fleet), &bad_step).expect_err("refused"),
        ReplayError::Step(0.0)
    );
    let sample = TraceSample {
        t: 0.0,
        pose: [0.0; 3],
        s: 0.0,
        v: 0.0,
        setpoint_t: 0.0,
        setpoint_v: 0.0,
        error: 0.0,
        setpoint: None,
    };
    let trace = TraceDoc {
        format: TRACE_FORMAT.into(),
        scenario: fleet.name.clone(),
        time_scale: 1.0,
        robots: vec![RobotTraceDoc {
            id: "ghost".into(),
            goal: [0.0; 3],
            samples: vec![sample],
        }],
        setpoint_latency_ns: None,
        takeovers: Vec::new(),
        record_step: None,
        planned_makespan: None,
        lost_setpoints: 0,
        watchdog_stops: 0,
        complete: true,
        torn_lines: 0,
    };
    assert_eq!(
        from_trace(&fleet, &trace, &config).expect_err("refused"),
        ReplayError::UnknownRobot("ghost".into())
    );
    let empty = TraceDoc {
        robots: Vec::new(),
        ..trace
    };
    assert_eq!(
        from_trace(&fleet, &empty, &config).expect_err("refused"),
        ReplayError::EmptyTrace
    );
}

#[test]
fn a_scenario_name_with_markup_cannot_break_out_of_the_pages_script() {
    let mut fleet = common::scenario("poses4");
    let mut doc = planned(&fleet);
    let name = "a</script><!--<script>alert(1)</script>";
    fleet.name = name.into();
    doc.scenario = name.into();
    let html = from_schedule(&fleet, &doc, &ReplayConfig::default())
        .expect("replay")
        .html();
    assert_eq!(html.matches("</script>").count(), 1, "only the page's own");
    assert!(!html.contains("<!--"));
    assert!(
        html.contains("a\\u003c/script>"),
        "the name is still there, escaped"
    );
}
