//! `kinofleet-planner serve` as a process: a late subscriber still receives the schedule, the
//! status query answers, SIGTERM ends it cleanly and nothing is left in /dev/shm. A watchdog
//! bounds every wait; nothing asserts a duration.

use kinofleet_shared::ipc::services::{planner_status_service, schedule_service};
use kinofleet_shared::ipc::{ServiceNames, decode_schedule, iceoryx_resources};
use kinofleet_shared::time::monotonic_now_ns;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const WATCHDOG: Duration = Duration::from_secs(60);

#[test]
fn serve_publishes_answers_status_and_exits_cleanly_on_sigterm() {
    let before = iceoryx_resources();
    let prefix = format!("serve-test-{}", std::process::id());
    let scenario =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenarios/cross5.json");
    let launched = monotonic_now_ns();
    let mut child = Command::new(env!("CARGO_BIN_EXE_kinofleet-planner"))
        .args([
            "serve",
            scenario.to_str().expect("utf8"),
            "--prefix",
            &prefix,
            "--start-delay",
            "5",
            "--exit-after",
            "120",
        ])
        .stdout(Stdio::piped())
        .spawn()
        .expect("planner starts");
    let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
    let mut line = String::new();
    while !line.starts_with("serving schedule") {
        line.clear();
        assert!(
            stdout.read_line(&mut line).expect("stdout") > 0,
            "planner exited before serving"
        );
    }
    let names = ServiceNames::new(&prefix).expect("prefix");
    {
        let node = kinofleet_shared::ipc::open_node().expect("node");
        // subscribing after the schedule went out: the service's history delivers it
        let subscriber = schedule_service(&node, &names)
            .expect("service")
            .subscriber_builder()
            .create()
            .expect("subscriber");
        let began = Instant::now();
        let schedule = loop {
            if let Some(sample) = subscriber.receive().expect("receive") {
                break decode_schedule(&sample).expect("valid schedule");
            }
            assert!(began.elapsed() < WATCHDOG, "watchdog: no schedule");
            std::thread::sleep(Duration::from_millis(5));
        };
        // The id is the planner's start instant on CLOCK_MONOTONIC: unique across restarts.
        assert_eq!(schedule.robots.len(), 5);
        assert!(
            schedule.schedule_id > launched && schedule.schedule_id < monotonic_now_ns(),
            "schedule id {} is not an instant of this planner's life",
            schedule.schedule_id
        );
        assert!(
            schedule.start_ns > monotonic_now_ns(),
            "the start lies in the future (5 s delay)"
        );
        let client = planner_status_service(&node, &names)
            .expect("service")
            .client_builder()
            .create()
            .expect("client");
        let pending = client.send_copy(0).expect("request");
        let began = Instant::now();
        let status = loop {
            if let Some(response) = pending.receive().expect("receive") {
                break *response;
            }
            assert!(began.elapsed() < WATCHDOG, "watchdog: no status");
            std::thread::sleep(Duration::from_millis(5));
        };
        assert_eq!(
            (status.schedule_id, status.robot_count, status.start_ns),
            (schedule.schedule_id, 5, schedule.start_ns)
        );
        assert_eq!(status.makespan, schedule.makespan);
        assert!(status.lower_bound <= status.makespan);
    }
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .expect("signal");
    let began = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        assert!(
            began.elapsed() < WATCHDOG,
            "watchdog: serve ignored SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(status.success(), "{status:?}");
    let leftovers: Vec<_> = iceoryx_resources().difference(&before).cloned().collect();
    assert!(
        leftovers.is_empty(),
        "left behind in /dev/shm: {leftovers:?}"
    );
}
