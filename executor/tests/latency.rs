//! `kinofleet-executor latency` as a user runs it: the report's figures are consistent with
//! each other and with the run asked for, the JSON and SVG are written, bad input is refused
//! naming the culprit, and nothing is left in /dev/shm. No figure is asserted against a time
//! budget (that is the benchmark's job, see the README's latency section).

use kinofleet_shared::ipc::iceoryx_resources;
use std::process::Command;

/// Runs share the machine and /dev/shm: one at a time, so each sees only its own leftovers.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn latency(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_kinofleet-executor"))
        .arg("latency")
        .args(args)
        .output()
        .expect("the executor runs")
}

fn quantiles(v: &serde_json::Value) -> Vec<u64> {
    [
        "p50_ns",
        "p90_ns",
        "p99_ns",
        "p99_9_ns",
        "p99_99_ns",
        "max_ns",
    ]
    .iter()
    .map(|k| v[*k].as_u64().unwrap_or_else(|| panic!("{k} in {v}")))
    .collect()
}

#[test]
fn a_short_run_reports_every_tick_the_worst_ones_the_reference_and_the_endpoint() {
    let _serial = serial();
    let dir = std::env::temp_dir().join(format!("kinofleet-latency-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let (json, svg) = (dir.join("report.json"), dir.join("report.svg"));
    let before = iceoryx_resources();
    let out = latency(&[
        "--robots",
        "4",
        "--rate",
        "500",
        "--seconds",
        "1",
        "--priority",
        "0",
        "--spin-us",
        "50",
        "--endpoints",
        "--json",
        json.to_str().expect("utf-8"),
        "--svg",
        svg.to_str().expect("utf-8"),
    ]);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{table}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for row in [
        "loop jitter",
        "reference jitter",
        "compute per tick",
        "setpoint latency",
    ] {
        assert!(table.contains(row), "no {row:?} in\n{table}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json written")).expect("json");
    assert_eq!(report["format"], "kinofleet-latency/1");
    assert_eq!(report["conditions"]["robots"], 4);
    // Every one of the 500 ticks asked for is measured (skipped deadlines are not ticks).
    assert_eq!(report["jitter"]["count"], 500);
    assert_eq!(report["compute"]["count"], 500);
    for figure in ["jitter", "compute"] {
        let q = quantiles(&report[figure]);
        assert!(q.windows(2).all(|w| w[0] <= w[1]), "{figure}: {q:?}");
    }
    // The worst ticks are the latest wake-ups, latest first, and the first is the maximum
    // (to the histogram's 3 significant digits).
    let worst = report["worst"].as_array().expect("worst");
    assert_eq!(worst.len(), 10);
    let jitters: Vec<u64> = worst
        .iter()
        .map(|w| w["jitter_ns"].as_u64().expect("jitter"))
        .collect();
    assert!(jitters.windows(2).all(|w| w[0] >= w[1]), "{jitters:?}");
    let max = report["jitter"]["max_ns"].as_u64().expect("max") as f64;
    assert!((jitters[0] as f64 - max).abs() <= max * 1e-3 + 1.0);
    // Each happened within the run: 500 ticks and the skipped deadlines, 2 ms apart.
    let skipped = report["skipped"].as_u64().expect("skipped") as f64;
    for w in worst {
        let at = w["at_ms"].as_f64().expect("at");
        assert!((0.0..=(500.0 + skipped) * 2.0).contains(&at), "{w}");
    }
    // The reference thread ran beside the loop, and the endpoint heard setpoints (at most one
    // per robot and tick; a busy machine may overwrite some before it polls).
    let reference = report["reference"]["jitter"]["count"]
        .as_u64()
        .expect("reference");
    assert!(reference > 100, "{reference}");
    let heard = report["setpoint_latency"]["count"]
        .as_u64()
        .expect("endpoint");
    assert!(heard > 0 && heard <= 4 * 500 + 4 * 150, "{heard}");
    assert_eq!(report["conditions"]["spin_ns"], 50_000);
    assert!(report["spun_ns"].is_u64());
    let picture = std::fs::read_to_string(&svg).expect("svg written");
    assert!(picture.starts_with("<svg") && picture.contains("<polyline"));
    let leftovers: Vec<_> = iceoryx_resources().difference(&before).cloned().collect();
    assert!(leftovers.is_empty(), "left behind {leftovers:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_is_refused_naming_the_culprit() {
    let _serial = serial();
    let out = latency(&["--robots", "65", "--seconds", "0.1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--robots 65"));
    let out = latency(&["--scenario", "/nonexistent/fleet.json", "--seconds", "0.1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/fleet.json"));
}

/// The planner replanning as load: the report names it, and a planner that cannot be
/// started is named instead of measuring without the load asked for.
#[test]
fn the_planner_replanning_beside_the_loop_is_named_in_the_report() {
    let _serial = serial();
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/scenarios/cross12.json"
    );
    let out = latency(&[
        "--robots",
        "4",
        "--seconds",
        "0.5",
        "--priority",
        "0",
        "--replanning",
        scenario,
    ]);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{table}\n{} (the planner binary comes with `cargo test --workspace`)",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        table.contains("load      the planner replanning") && table.contains("cross12.json"),
        "{table}"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_kinofleet-executor"))
        .args([
            "latency",
            "--robots",
            "4",
            "--seconds",
            "0.2",
            "--priority",
            "0",
        ])
        .args(["--replanning", scenario])
        .env("KINOFLEET_PLANNER", "/nonexistent/kinofleet-planner")
        .output()
        .expect("the executor runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/kinofleet-planner"), "{err}");
}

/// `kinofleet-sim` processes as endpoints: each reports the setpoint latency it saw, for the
/// robots it drove, with consistent figures; nothing is left in /dev/shm.
#[test]
fn simulated_endpoint_processes_report_the_setpoint_latency_they_saw() {
    let _serial = serial();
    let dir = std::env::temp_dir().join(format!("kinofleet-latency-sims-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let json = dir.join("report.json");
    let before = iceoryx_resources();
    let out = latency(&[
        "--robots",
        "5",
        "--rate",
        "200",
        "--seconds",
        "0.5",
        "--priority",
        "0",
        "--sim-endpoints",
        "2",
        "--json",
        json.to_str().expect("utf-8"),
    ]);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{table}\n{} (kinofleet-sim comes with `cargo test --workspace`)",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(table.contains("2 kinofleet-sim process(es)"), "{table}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("parses");
    let sims = report["sim_setpoint_latency"].as_array().expect("sims");
    assert_eq!(sims.len(), 2, "{report}");
    let mut robots = 0;
    for sim in sims {
        let n = sim["robots"].as_array().expect("robots").len();
        robots += n;
        let l = &sim["latency"];
        let q: Vec<u64> = ["p50_ns", "p99_ns", "p99_9_ns", "max_ns"]
            .iter()
            .map(|k| l[*k].as_u64().unwrap_or_else(|| panic!("{k} in {sim}")))
            .collect();
        assert!(q.windows(2).all(|w| w[0] <= w[1]), "{sim}");
        // Every tick of the measured run reached every robot of this endpoint.
        let count = l["count"].as_u64().expect("count");
        assert!(count >= 100 * n as u64, "{sim}");
    }
    assert_eq!(robots, 5, "every robot has one endpoint");
    let leftovers: Vec<_> = iceoryx_resources().difference(&before).cloned().collect();
    assert!(leftovers.is_empty(), "left behind {leftovers:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
