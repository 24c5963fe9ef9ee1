//! The command line as a user runs it: files written, exit codes, messages.

use std::path::PathBuf;
use std::process::{Command, Output};

fn planner(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kinofleet-planner"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn scenario(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../tests/scenarios/{name}.json"))
        .display()
        .to_string()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("kinofleet-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[test]
fn plan_writes_a_schedule_and_picture_that_check_accepts() {
    let schedule = scratch("radial8.schedule.json");
    let svg = scratch("radial8.svg");
    let out = planner(&[
        "plan",
        &scenario("radial8"),
        "-o",
        schedule.to_str().expect("utf8"),
        "--svg",
        svg.to_str().expect("utf8"),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    for part in [
        "8 robots",
        "makespan",
        "lower bound",
        "gap",
        "proven optimal",
    ] {
        assert!(stdout.contains(part), "summary lacks {part:?}:\n{stdout}");
    }
    let picture = std::fs::read_to_string(&svg).expect("svg written");
    assert!(
        picture.starts_with("<svg")
            && picture.contains("coordination diagram")
            && picture.trim_end().ends_with("</svg>")
    );
    let ok = planner(&[
        "check",
        &scenario("radial8"),
        schedule.to_str().expect("utf8"),
    ]);
    assert_eq!(ok.status.code(), Some(0), "{}", text(&ok.stdout));
    assert!(text(&ok.stdout).starts_with("valid"));

    // the same schedule against another scenario is invalid: exit 1 with reasons
    let wrong = planner(&[
        "check",
        &scenario("radial12"),
        schedule.to_str().expect("utf8"),
    ]);
    assert_eq!(wrong.status.code(), Some(1));
    assert!(text(&wrong.stdout).contains("invalid"));
}

#[test]
fn check_reports_unusable_input_with_exit_2() {
    let missing = planner(&["check", &scenario("cross5"), "/nonexistent/schedule.json"]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(text(&missing.stderr).contains("cannot read /nonexistent/schedule.json"));
    let garbage = scratch("garbage.json");
    std::fs::write(&garbage, "{\"format\": 3}").expect("write");
    let bad = planner(&[
        "check",
        &scenario("cross5"),
        garbage.to_str().expect("utf8"),
    ]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(text(&bad.stderr).contains("not a kinofleet schedule document"));
}

#[test]
fn bad_scenarios_exit_2_naming_the_culprit() {
    let doc = scratch("bad.json");
    let mut value: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scenario("cross5")).expect("read"))
            .expect("json");
    value["robots"][2]["limits"]["a_max"] = serde_json::json!(-1.0);
    std::fs::write(&doc, value.to_string()).expect("write");
    for command in ["zones", "plan"] {
        let out = planner(&[command, doc.to_str().expect("utf8")]);
        assert_eq!(out.status.code(), Some(2), "{command}");
        let err = text(&out.stderr);
        assert!(
            err.contains("robot \"r02\"") && err.contains("limits.a_max"),
            "{command}: {err}"
        );
    }
    let bad_option = planner(&["plan", &scenario("cross5"), "--time-limit", "0"]);
    assert_eq!(bad_option.status.code(), Some(2));
    assert!(text(&bad_option.stderr).contains("--time-limit"));
}

#[test]
fn zones_prints_pairs_and_segments() {
    let out = planner(&["zones", &scenario("obstacles4"), "--json"]);
    assert!(out.status.success());
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json report");
    let zones = report["zones"].as_array().expect("zones");
    assert!(
        zones
            .iter()
            .any(|z| z["other_is_obstacle"] == serde_json::json!(true))
    );
    assert_eq!(report["segments"].as_object().expect("segments").len(), 4);
}

#[test]
fn replay_writes_a_page_and_names_what_it_cannot_use() {
    let schedule = scratch("poses4.schedule.json");
    let page = scratch("poses4.html");
    let path = |p: &PathBuf| p.to_str().expect("utf8").to_string();
    let replay = |scene: &str, input: &PathBuf| {
        planner(&["replay", &scenario(scene), &path(input), "-o", &path(&page)])
    };
    let out = planner(&["plan", &scenario("poses4"), "-o", &path(&schedule)]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let out = replay("poses4", &schedule);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let html = std::fs::read_to_string(&page).expect("page written");
    assert!(html.starts_with("<!DOCTYPE html>") && html.contains("kinofleet-replay/1"));
    // A schedule of another scenario: exit 2, both names given.
    let out = replay("cross5", &schedule);
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(
        err.contains("\"poses4\"") && err.contains("\"cross5\""),
        "{err}"
    );
    // Neither a schedule nor a trace: exit 2, saying so.
    let junk = scratch("junk.json");
    std::fs::write(&junk, "{\"hello\": 1}\n").expect("written");
    let out = replay("poses4", &junk);
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(err.contains("neither a kinofleet schedule"), "{err}");
}

/// `plan -o` writes the heuristic's checked schedule before it proves the bound, whole (by
/// rename): a planner stopped during a long order search still leaves a schedule that `check`
/// accepts, marked provisional. A synthetic crossing of 30 robots searches its order for the
/// whole time limit (hub16 did until the sequence bound proved it at once).
#[test]
fn plan_stopped_during_the_search_leaves_a_checked_schedule() {
    let fleet = scratch("crossing30.json");
    let fleet = fleet.to_str().expect("utf8");
    let made = planner(&["synthetic", "crossing", "--robots", "30", "-o", fleet]);
    assert_eq!(made.status.code(), Some(0), "{}", text(&made.stderr));
    let schedule = scratch("crossing30.schedule.json");
    let _ = std::fs::remove_file(&schedule);
    let mut child = Command::new(env!("CARGO_BIN_EXE_kinofleet-planner"))
        .args(["plan", fleet, "--time-limit", "300", "-o"])
        .arg(&schedule)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("the binary runs");
    // Watchdog, not a timing assertion: the file is awaited for as long as a slow machine needs.
    let watchdog = std::time::Instant::now() + std::time::Duration::from_secs(240);
    while !schedule.exists() {
        assert!(std::time::Instant::now() < watchdog, "no schedule written");
        assert_eq!(
            child.try_wait().expect("status"),
            None,
            "planner ended early"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert_eq!(
        child.try_wait().expect("status"),
        None,
        "the planner should still be searching"
    );
    child.kill().expect("kill");
    let _ = child.wait();
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&schedule).expect("read")).expect("json");
    assert_eq!(doc["stats"]["provisional"], serde_json::json!(true));
    assert!(
        doc.get("lower_bound")
            .is_none_or(serde_json::Value::is_null)
    );
    let ok = planner(&["check", fleet, schedule.to_str().expect("utf8")]);
    assert_eq!(ok.status.code(), Some(0), "{}", text(&ok.stdout));
    let leftovers: Vec<_> = std::fs::read_dir(schedule.parent().expect("dir"))
        .expect("dir")
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().contains(".partial"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

/// `plan` refines by default: cross8's boxes leave a 2.48 % gap, its staircases none, and
/// the file says which zones it was planned on; `--refine never` keeps the first zones' plan.
#[test]
fn plan_refines_an_unproven_crossing_unless_told_not_to() {
    let read = |path: &PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json")
    };
    let refined = scratch("cross8.refined.json");
    let out = planner(&[
        "plan",
        &scenario("cross8"),
        "-o",
        refined.to_str().expect("utf8"),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("finer zones  taken"), "{stdout}");
    assert!(stdout.contains("gap               0.00 %"), "{stdout}");
    let doc = read(&refined);
    assert_eq!(doc["lower_bound"], doc["makespan"]);
    assert_eq!(
        doc["stats"]["split_fill"],
        serde_json::json!("every climbing region")
    );
    let ok = planner(&[
        "check",
        &scenario("cross8"),
        refined.to_str().expect("utf8"),
    ]);
    assert_eq!(ok.status.code(), Some(0), "{}", text(&ok.stdout));

    let first = scratch("cross8.first.json");
    let out = planner(&[
        "plan",
        &scenario("cross8"),
        "--refine",
        "never",
        "-o",
        first.to_str().expect("utf8"),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(!stdout.contains("finer zones"), "{stdout}");
    let doc = read(&first);
    assert!(doc["stats"]["gap"].as_f64().expect("gap") > 0.01, "{doc}");
    assert_eq!(doc["stats"]["split_fill"], serde_json::json!(0.285));
}
