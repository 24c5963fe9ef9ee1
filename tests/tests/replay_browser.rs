//! The replay page in a real browser (headless Chromium; these tests fail, naming the package,
//! when it is missing): what it draws at given instants is where the schedule or the trace
//! puts every body, it raises no script error, it takes a screenshot, and a 100-robot fleet
//! renders every frame (its draw time is printed, not asserted: `README.md`, "Replay").

use kinofleet_planner::replay::{ReplayConfig, ReplayDoc, from_schedule, from_trace};
use kinofleet_planner::schedule::{PlanConfig, plan};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{
    RobotTraceDoc, ScheduleDoc, SetpointRecord, TRACE_FORMAT, TraceDoc, TraceEnd, TraceSample,
    TraceWriter,
};
use kinofleet_shared::profile::Profile;
use kinofleet_tests::browser::Browser;
use kinofleet_tests::fleet_run::default_bin_dir;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Chromium is heavy on two cores: one page at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Drawn positions against the expected ones, m (the page interpolates 0.05 s samples).
const POSITION_TOLERANCE: f64 = 0.003;
/// Drawn headings against the expected ones, rad.
const HEADING_TOLERANCE: f64 = 0.01;

fn browser() -> Browser {
    Browser::find().unwrap_or_else(|e| panic!("{e}"))
}

fn scenario_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("scenarios/{name}.json"))
}

fn scenario(name: &str) -> Fleet {
    Fleet::load(scenario_path(name)).unwrap_or_else(|e| panic!("{e}"))
}

fn out_dir() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("replay");
    std::fs::create_dir_all(&dir).expect("target tmp dir");
    dir
}

fn write_page(doc: &ReplayDoc, name: &str) -> PathBuf {
    let path = out_dir().join(format!("{name}.html"));
    std::fs::write(&path, doc.html()).expect("page written");
    path
}

/// Probes `page` at `times` (robot `select` selected) and returns one state per instant,
/// asserting the page raised no script error.
fn probe(page: &Path, times: &[f64], select: &str) -> Vec<Value> {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let list: Vec<String> = times.iter().map(|t| format!("{t}")).collect();
    let result = browser()
        .probe(page, &format!("probe={}&select={select}", list.join(",")))
        .unwrap_or_else(|e| panic!("{}: {e}", page.display()));
    assert_eq!(result["errors"], serde_json::json!([]), "script errors");
    let states = result["probe"].as_array().expect("probe states").clone();
    assert_eq!(states.len(), times.len());
    states
}

fn number(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

fn assert_drawn_at(what: &str, drawn: &Value, expected: [f64; 3]) {
    let (x, y, th) = (number(drawn, "x"), number(drawn, "y"), number(drawn, "th"));
    let heading_off = (th - expected[2] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
        - std::f64::consts::PI;
    assert!(
        (x - expected[0]).hypot(y - expected[1]) <= POSITION_TOLERANCE
            && heading_off.abs() <= HEADING_TOLERANCE,
        "{what}: drawn at ({x}, {y}, {th}), expected {expected:?}"
    );
}

fn planned(fleet: &Fleet) -> ScheduleDoc {
    plan(fleet, &PlanConfig::default(), &|_| {})
        .expect("plans")
        .schedule
}

fn profile_of(fleet: &Fleet, doc: &ScheduleDoc, i: usize) -> Profile {
    let robot = &fleet.robots[i];
    let entry = doc.entry(&robot.body.id).expect("entry");
    Profile::new(entry.phases.clone(), robot.body.path.length(), None).expect("profile")
}

#[test]
fn a_schedule_replay_draws_every_robot_and_moving_obstacle_where_the_schedule_puts_it() {
    let fleet = scenario("obstacles4");
    let doc = planned(&fleet);
    let dir = out_dir();
    let schedule = dir.join("obstacles4-schedule.json");
    std::fs::write(&schedule, serde_json::to_string(&doc).expect("json")).expect("written");
    // Through the command a user runs.
    let page = dir.join("obstacles4.html");
    let out = std::process::Command::new(default_bin_dir().join("kinofleet-planner"))
        .arg("replay")
        .arg(scenario_path("obstacles4"))
        .arg(&schedule)
        .arg("-o")
        .arg(&page)
        .output()
        .expect("kinofleet-planner runs (cargo test --workspace builds it)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m = doc.makespan;
    let times = [0.0, 0.13 * m, 0.377 * m, 0.61 * m, 0.9 * m, m];
    let states = probe(&page, &times, &fleet.robots[1].body.id);
    for (state, &t) in states.iter().zip(&times) {
        assert!((number(state, "t") - t).abs() < 1e-9);
        assert_eq!(state["selected"], 1);
        let robots = state["robots"].as_array().expect("robots");
        assert_eq!(robots.len(), fleet.robots.len());
        for (i, (drawn, robot)) in robots.iter().zip(&fleet.robots).enumerate() {
            assert_eq!(drawn["id"], robot.body.id.as_str());
            let p = robot
                .body
                .pose_at(profile_of(&fleet, &doc, i).state_at(t).s);
            assert_drawn_at(
                &format!("{} at {t}", robot.body.id),
                drawn,
                [p.x, p.y, p.theta],
            );
        }
        let moving = state["moving"].as_array().expect("moving");
        assert_eq!(moving.len(), fleet.moving_obstacles.len());
        for (drawn, o) in moving.iter().zip(&fleet.moving_obstacles) {
            let p = o.body.pose_at(o.profile.state_at(t).s);
            assert_drawn_at(&format!("{} at {t}", o.body.id), drawn, [p.x, p.y, p.theta]);
        }
    }
}

/// A trace of `doc` in which every robot runs `lag` seconds behind its setpoints, with the
/// setpoint pose recorded (version 3), streamed as an endpoint writes it.
fn lagging_trace(fleet: &Fleet, doc: &ScheduleDoc, lag: f64) -> TraceDoc {
    const STEP: f64 = 0.01;
    let mut robots = Vec::new();
    for (i, robot) in fleet.robots.iter().enumerate() {
        let path = &robot.body.path;
        let profile = profile_of(fleet, doc, i);
        let samples = (0..=((doc.makespan + lag) / STEP).ceil() as usize)
            .map(|k| {
                let t = k as f64 * STEP;
                let (real, commanded) = (profile.state_at(t - lag), profile.state_at(t));
                let (p, q) = (path.pose_at(real.s), path.pose_at(commanded.s));
                TraceSample {
                    t,
                    pose: [p.x, p.y, p.theta],
                    s: real.s,
                    v: real.v,
                    setpoint_t: t,
                    setpoint_v: commanded.v,
                    error: (commanded.s - real.s).abs(),
                    setpoint: Some(SetpointRecord {
                        pose: [q.x, q.y, q.theta],
                        clock: t,
                        held: false,
                    }),
                }
            })
            .collect();
        let goal = path.pose_at(path.length());
        robots.push(RobotTraceDoc {
            id: robot.body.id.clone(),
            goal: [goal.x, goal.y, goal.theta],
            samples,
        });
    }
    let mut bytes = Vec::new();
    let mut w = TraceWriter::new(&mut bytes, &fleet.name, 1.0, STEP).expect("header");
    for r in &robots {
        w.goal(&r.id, r.goal).expect("goal");
        for s in &r.samples {
            w.sample(&r.id, *s).expect("sample");
        }
    }
    w.end(TraceEnd::default()).expect("end");
    let trace = TraceDoc::parse(&String::from_utf8(bytes).expect("utf8")).expect("reads back");
    assert_eq!(trace.format, TRACE_FORMAT);
    trace
}

#[test]
fn a_trace_replay_draws_the_real_and_the_setpoint_pose_of_every_robot() {
    let fleet = scenario("cross8");
    let doc = planned(&fleet);
    let lag = 0.4;
    let trace = lagging_trace(&fleet, &doc, lag);
    let replay = from_trace(&fleet, &trace, &ReplayConfig::default()).expect("replay");
    let page = write_page(&replay, "cross8-trace");
    let m = doc.makespan;
    let times = [0.2 * m, 0.45 * m, 0.8 * m];
    let states = probe(&page, &times, "r02");
    for (state, &t) in states.iter().zip(&times) {
        for (i, (drawn, robot)) in state["robots"]
            .as_array()
            .expect("robots")
            .iter()
            .zip(&fleet.robots)
            .enumerate()
        {
            let profile = profile_of(&fleet, &doc, i);
            let path = &robot.body.path;
            let real = path.pose_at(profile.state_at(t - lag).s);
            let set = path.pose_at(profile.state_at(t).s);
            let id = &robot.body.id;
            assert_drawn_at(&format!("{id} at {t}"), drawn, [real.x, real.y, real.theta]);
            assert_drawn_at(
                &format!("{id}'s setpoint at {t}"),
                &drawn["setpoint"],
                [set.x, set.y, set.theta],
            );
        }
    }
}

#[test]
fn the_page_opens_without_network_shows_no_script_error_and_takes_a_screenshot() {
    let fleet = scenario("cross12");
    let doc = planned(&fleet);
    let replay = from_schedule(&fleet, &doc, &ReplayConfig::default()).expect("replay");
    let html = replay.html();
    for outside in ["http://", "https://", "<link", " src=", "import("] {
        assert!(
            !html.contains(outside),
            "the page reaches outside: {outside}"
        );
    }
    let page = write_page(&replay, "cross12");
    let shot = out_dir().join("cross12.png");
    let _ = std::fs::remove_file(&shot);
    {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        browser()
            .screenshot(
                &page,
                &format!("t={}&select=r11", 0.37 * doc.makespan),
                &shot,
                (1400, 900),
            )
            .unwrap_or_else(|e| panic!("{e}"));
    }
    let png = std::fs::read(&shot).expect("a screenshot was written");
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"), "not a PNG");
    // A blank 1400 x 900 page compresses to a few kB; a drawn floor does not.
    assert!(png.len() > 40_000, "screenshot of {} bytes", png.len());
    println!("screenshot: {}", shot.display());
    // Waiting robots are reported by the page as the replay's data says.
    let t = replay.robots[0]
        .waits
        .first()
        .map_or(0.5 * doc.makespan, |w| 0.5 * (w.from + w.to));
    let state = &probe(&page, &[t], "r00")[0];
    for (robot, waiting) in replay
        .robots
        .iter()
        .zip(state["waiting"].as_array().expect("waiting"))
    {
        let expected = robot
            .waits
            .iter()
            .find(|w| w.from <= t && t <= w.to)
            .map(|w| w.by.clone().map_or(Value::Null, Value::from));
        assert_eq!(
            waiting,
            &expected.unwrap_or(Value::Null),
            "{} at {t}",
            robot.id
        );
    }
}

#[test]
fn a_hundred_robot_replay_draws_every_frame() {
    let doc = kinofleet_planner::synthetic::warehouse_fleet(100, 1);
    let fleet = Fleet::from_scenario(&doc).expect("synthetic fleet");
    let schedule = ScheduleDoc::uncoordinated(&fleet);
    let config = ReplayConfig {
        step: 0.1,
        ..ReplayConfig::default()
    };
    let replay = from_schedule(&fleet, &schedule, &config).expect("replay");
    let page = write_page(&replay, "warehouse100");
    let frames = 240;
    let result = {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        browser()
            .probe(&page, &format!("bench={frames}"))
            .unwrap_or_else(|e| panic!("{e}"))
    };
    assert_eq!(result["errors"], serde_json::json!([]), "script errors");
    let bench = &result["bench"];
    assert_eq!(bench["frames"], frames);
    assert_eq!(bench["robots"], 100);
    let q: Vec<f64> = ["p50_ms", "p90_ms", "p99_ms", "max_ms"]
        .iter()
        .map(|k| number(bench, k))
        .collect();
    assert!(q.windows(2).all(|w| w[0] <= w[1]), "percentiles {q:?}");
    println!("100 robots, draw time per frame: {bench}");
}

#[test]
fn clicking_a_robot_selects_it_and_play_runs_the_clock_through_the_animation_loop() {
    let fleet = scenario("cross5");
    let doc = planned(&fleet);
    let replay = from_schedule(&fleet, &doc, &ReplayConfig::default()).expect("replay");
    let page = write_page(&replay, "cross5");
    let t = 0.4 * doc.makespan;
    let clicks: Vec<String> = fleet
        .robots
        .iter()
        .map(|r| format!("{}@{t}", r.body.id))
        .collect();
    let result = {
        let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
        browser()
            .probe(
                &page,
                &format!("click={}&play=3&rate=2&frames=timer", clicks.join(",")),
            )
            .unwrap_or_else(|e| panic!("{e}"))
    };
    assert_eq!(result["errors"], serde_json::json!([]), "script errors");
    for (click, robot) in result["click"]
        .as_array()
        .expect("clicks")
        .iter()
        .zip(&fleet.robots)
    {
        let id = robot.body.id.as_str();
        assert_eq!(click["selected"], id, "clicked on {id}: {click}");
        assert_eq!(click["shown"], id, "the panel names the robot clicked");
    }
    let play = &result["play"];
    let (from, to) = (number(play, "from"), number(play, "to"));
    assert!(to >= from + 3.0 - 1e-9, "played from {from} to {to}");
    assert!(number(play, "frames") >= 2.0, "{play}");
    assert_eq!(
        (&play["playing"], &play["button"]),
        (&Value::Bool(false), &Value::from("Play")),
        "the button paused it"
    );
}
