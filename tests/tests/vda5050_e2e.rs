//! VDA 5050 end to end: the planner, the master control (`kinofleet-executor vda5050`) with
//! its embedded MQTT broker (and against mosquitto) and simulated VDA 5050 vehicles as
//! separate processes. Every vehicle must arrive, the vehicles' trace must pass
//! `check-trace` (no collision, limits kept, goals reached), and every message on the broker
//! must validate against the official 2.1.0 schema of its topic. Figures (messages per
//! second, order-update latency, makespan achieved) are printed for the closing note.
//!
//! The watchdog is a timeout, not a performance assertion.

use kinofleet_executor::vda5050::topics::Topic;
use kinofleet_tests::vda_run::{VdaRunConfig, VdaRunSummary, run_vda_fleet};
use std::collections::HashMap;
use std::sync::Mutex;

/// One fleet run at a time: they share two cores.
static SERIAL: Mutex<()> = Mutex::new(());

fn validators() -> HashMap<Topic, jsonschema::Validator> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../executor/vda5050/2.1.0");
    [
        (Topic::Order, "order"),
        (Topic::InstantActions, "instantActions"),
        (Topic::State, "state"),
        (Topic::Connection, "connection"),
        (Topic::Factsheet, "factsheet"),
    ]
    .into_iter()
    .map(|(topic, file)| {
        let text = std::fs::read_to_string(format!("{dir}/{file}.schema")).expect("schema");
        let schema: serde_json::Value = serde_json::from_str(&text).expect("schema is JSON");
        (
            topic,
            jsonschema::validator_for(&schema).expect("valid schema"),
        )
    })
    .collect()
}

/// Every message seen is schema-valid (but those the test itself injected); returns the
/// count per topic.
fn assert_every_message_valid(
    summary: &VdaRunSummary,
    injected: &[(f64, String, Vec<u8>)],
) -> HashMap<Topic, usize> {
    let validators = validators();
    let mut counts = HashMap::new();
    for m in &summary.messages {
        if injected.iter().any(|i| i.2 == m.payload) {
            continue;
        }
        let (_, _, topic) = Topic::parse(&m.topic).unwrap_or_else(|| panic!("topic {}", m.topic));
        *counts.entry(topic).or_insert(0) += 1;
        let value: serde_json::Value = serde_json::from_slice(&m.payload)
            .unwrap_or_else(|e| panic!("{}: not JSON: {e}", m.topic));
        let validator = validators
            .get(&topic)
            .unwrap_or_else(|| panic!("no schema for {}", m.topic));
        let errors: Vec<String> = validator
            .iter_errors(&value)
            .map(|e| format!("{e} at {}", e.instance_path))
            .collect();
        assert!(errors.is_empty(), "{}: {errors:?}", m.topic);
    }
    counts
}

fn percentile(sorted: &[u64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize] as f64 / 1e6
}

/// No vehicle refused an order (the simulated vehicles count them and report the count
/// when they stop): a refusal means the master control sent an order the vehicle could not
/// follow, even if the fleet recovered.
fn assert_no_order_refused(summary: &VdaRunSummary) {
    assert_eq!(summary.vehicles_report, "0 orders refused");
}

/// Runs, checks arrival, the trace, every message and that no order was refused; prints the
/// figures.
fn run_and_judge(config: &VdaRunConfig) -> VdaRunSummary {
    let summary = run_vda_fleet(config).unwrap_or_else(|e| panic!("run failed: {e}"));
    assert!(
        summary.check.is_valid(),
        "check-trace: {:?}",
        summary.check.violations
    );
    let counts = assert_every_message_valid(&summary, &config.inject);
    let mut latencies = summary.update_latencies_ns();
    latencies.sort_unstable();
    let achieved = summary.check.makespan().unwrap_or(f64::NAN);
    eprintln!(
        "{}: {} messages ({:.0}/s at the broker; {:?}); order updates {} acknowledged, update to state p50 {:.1} ms p99 {:.1} ms; makespan achieved {achieved:.3} s vs planned {:.3} s; {}",
        config.fleet.scenario.display(),
        summary.messages.len(),
        summary.messages_per_second(),
        counts,
        latencies.len(),
        percentile(&latencies, 0.5),
        percentile(&latencies, 0.99),
        summary.planner.makespan,
        summary.bridge_report,
    );
    assert!(
        summary.bridge_report.contains("every vehicle arrived"),
        "{}",
        summary.bridge_report
    );
    assert_no_order_refused(&summary);
    let rejected = format!(" {} rejected", config.inject.len());
    assert!(
        summary.bridge_report.contains(&rejected),
        "{rejected}: {}",
        summary.bridge_report
    );
    summary
}

#[test]
fn cross12_drives_through_vda5050_with_every_message_schema_valid() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let summary = run_and_judge(&VdaRunConfig::for_test("cross12", "vda"));
    // The gates held somebody, so order updates carried the releases.
    assert!(!summary.update_latencies_ns().is_empty());
}

#[test]
fn warehouse24_drives_through_vda5050() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    run_and_judge(&VdaRunConfig::for_test("warehouse24", "vda"));
}

#[test]
fn stalls_dropped_connections_emergency_stops_and_restarts_cause_no_collision() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut config = VdaRunConfig::for_test("cross12", "vda-faults");
    config.stall = vec![("r03".into(), 4.0, 5.0)];
    config.drop_connection = vec![("r07".into(), 3.0, 4.0)];
    // r10's emergency stop (a fault it reports): its order is cancelled, and once released
    // it gets a new one from where it stands.
    config.e_stop = vec![("r10".into(), 5.0, 3.0)];
    // r01 restarts: it stops, its last will goes out, and it comes back 2 s later with no
    // order; it gets a new one from where it stands.
    config.restart = vec![("r01".into(), 5.0, 2.0)];
    // A foreign publisher on r05's state topic: a torn message, a stale state (headerId 1)
    // and another vehicle's state. Each is counted as rejected, none is acted on.
    let topic = Topic::State.of("kinofleet", "r05");
    let state = |serial: &str| {
        serde_json::json!({
            "headerId": 1, "manufacturer": "kinofleet", "serialNumber": serial,
            "orderId": "", "orderUpdateId": 0, "lastNodeId": "", "lastNodeSequenceId": 0,
            "driving": false, "operatingMode": "AUTOMATIC",
            "safetyState": {"eStop": "NONE", "fieldViolation": false}, "errors": []
        })
        .to_string()
        .into_bytes()
    };
    config.inject = vec![
        (6.0, topic.clone(), b"{\"headerId\": 9, \"manufact".to_vec()),
        (6.5, topic.clone(), state("r05")),
        (7.0, topic, state("r06")),
    ];
    let summary = run_and_judge(&config);
    // The broker sent r07's last will, and r07 came back online.
    let states: Vec<String> = summary
        .messages
        .iter()
        .filter(|m| m.topic.ends_with("/r07/connection"))
        .filter_map(|m| {
            serde_json::from_slice::<serde_json::Value>(&m.payload)
                .ok()?
                .get("connectionState")?
                .as_str()
                .map(String::from)
        })
        .collect();
    let broken = states.iter().position(|s| s == "CONNECTIONBROKEN");
    assert!(broken.is_some(), "no last will for r07: {states:?}");
    assert!(
        states[broken.unwrap_or(0)..].iter().any(|s| s == "ONLINE"),
        "r07 never came back: {states:?}"
    );
    let report = &summary.bridge_report;
    assert!(
        report.contains(
            "1 orders cancelled for faults, 1 vehicles restarted, 2 new orders after them"
        ),
        "{report}"
    );
    for robot in ["r01", "r10"] {
        let suffix = format!("/{robot}/order");
        let ids: std::collections::BTreeSet<String> = summary
            .messages
            .iter()
            .filter(|m| m.topic.ends_with(&suffix))
            .filter_map(|m| {
                let order: serde_json::Value = serde_json::from_slice(&m.payload).ok()?;
                Some(order.get("orderId")?.as_str()?.to_string())
            })
            .collect();
        assert_eq!(
            ids.len(),
            2,
            "{robot}'s first order and its new one: {ids:?}"
        );
    }
}

/// mosquitto, the broker many fleets run: installed by `.ci/run` (Debian package
/// `mosquitto`). Without it this test fails, naming the package.
#[test]
fn cross5_drives_through_vda5050_on_mosquitto() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let binary = ["/usr/sbin/mosquitto", "/usr/bin/mosquitto"]
        .into_iter()
        .find(|p| std::path::Path::new(p).is_file())
        .unwrap_or_else(|| {
            panic!("mosquitto is not installed: apt-get install -y mosquitto (.ci/run does)")
        });
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let conf =
        std::env::temp_dir().join(format!("kinofleet-mosquitto-{}.conf", std::process::id()));
    std::fs::write(
        &conf,
        format!("listener {port} 127.0.0.1\nallow_anonymous true\n"),
    )
    .expect("config written");
    let mut broker = std::process::Command::new(binary)
        .arg("-c")
        .arg(&conf)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("mosquitto starts");
    let addr = format!("127.0.0.1:{port}");
    let started = std::time::Instant::now();
    while std::net::TcpStream::connect(&addr).is_err() {
        assert!(started.elapsed().as_secs() < 10, "mosquitto did not listen");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let mut config = VdaRunConfig::for_test("cross5", "vda-mosquitto");
    config.broker = Some(addr);
    let outcome = std::panic::catch_unwind(|| run_and_judge(&config));
    let _ = broker.kill();
    let _ = broker.wait();
    let _ = std::fs::remove_file(&conf);
    if let Err(e) = outcome {
        std::panic::resume_unwind(e);
    }
}

/// A route change during the run: the planner replans with every vehicle committed to the
/// end of its released base (the master control's `rest_s`), so the new schedule lets each go
/// first through the zones its base enters, and the master control takes it over (its updates
/// stitch at every base's end). Should a base have grown past a new stop line between the
/// status and the take-over, the master control refuses the schedule, naming the robot, and
/// the planner plans the change again from the newest status: the change takes over either
/// way. Regression: r03's base ended at its stop line for r10, which the replan's recomputed
/// zone put 13 mm earlier, and every such change was refused.
#[test]
fn a_route_change_during_the_run_takes_over_at_the_ends_of_the_released_bases() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut config = VdaRunConfig::for_test("cross12", "vda-replan");
    config.fleet.replans = vec![kinofleet_tests::fleet_run::ScheduledReplan {
        at: 5.5,
        robots: vec![("r03".to_string(), 0.3)],
    }];
    let summary = run_and_judge(&config);
    let answer = summary.replans[0]
        .answer
        .as_ref()
        .expect("the planner answered");
    assert_eq!(
        answer.outcome,
        kinofleet_shared::ipc::replan::REPLAN_ACCEPTED,
        "the planner accepted the change"
    );
    let report = &summary.bridge_report;
    let taken = report
        .split(" replans taken over")
        .next()
        .and_then(|head| head.rsplit(' ').next())
        .and_then(|n| n.parse::<u32>().ok());
    assert_eq!(taken, Some(1), "{report}");
}
