//! The executor as a process: a schedule published over iceoryx2 comes back as setpoints that
//! follow every robot's profile and path, continuous in velocity, until every robot arrives;
//! then the process exits and leaves nothing behind. A watchdog bounds the test; nothing here
//! asserts a duration.

mod support;

use kinofleet_shared::ipc::services::{
    executor_status_service, schedule_service, setpoint_service,
};
use kinofleet_shared::ipc::zeroed::publish_in_place;
use kinofleet_shared::ipc::{ServiceNames, SetpointMsg, encode_schedule, iceoryx_resources};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const WATCHDOG: Duration = Duration::from_secs(60);

/// The leftover checks compare snapshots of /dev/shm, so the tests of this binary that start
/// iceoryx2 processes run one at a time.
static SHARED_MEMORY: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Starts the executor with `args` (whose `--prefix` is `prefix`) and waits until it is
/// ready: its first status on the typed status service (its loop runs and its receiver is
/// subscribed), not a line on its stdout.
fn start_executor(
    prefix: &str,
    args: &[&str],
    stderr: Stdio,
) -> (std::process::Child, BufReader<std::process::ChildStdout>) {
    let names = ServiceNames::new(prefix).expect("prefix");
    let node = kinofleet_shared::ipc::open_node().expect("node");
    let status = executor_status_service(&node, &names)
        .expect("status service")
        .subscriber_builder()
        .create()
        .expect("status subscriber");
    let mut child = Command::new(env!("CARGO_BIN_EXE_kinofleet-executor"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(stderr)
        .spawn()
        .expect("executor starts");
    let began = Instant::now();
    while status.receive().expect("receive").is_none() {
        assert!(
            child.try_wait().expect("wait").is_none(),
            "the executor exited before it was ready"
        );
        assert!(began.elapsed() < WATCHDOG, "watchdog: no executor status");
        std::thread::sleep(Duration::from_millis(2));
    }
    let stdout = BufReader::new(child.stdout.take().expect("stdout"));
    (child, stdout)
}

fn now_ns() -> u64 {
    let t = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC).expect("monotonic clock");
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

#[test]
fn executor_process_drives_a_schedule_to_arrival() {
    let _serial = SHARED_MEMORY.lock().unwrap_or_else(|e| e.into_inner());
    let before = iceoryx_resources();
    let prefix = format!("exec-test-{}", std::process::id());
    let names = ServiceNames::new(&prefix).expect("prefix");
    let fleet = support::scenario("poses4");
    let doc = support::fastest_schedule(&fleet);
    let scale = 4.0;
    let (mut child, stdout) = start_executor(
        &prefix,
        &[
            "run",
            "--prefix",
            &prefix,
            "--rate",
            "500",
            "--time-scale",
            "4",
            "--exit-when-done",
            // No endpoints here: the commands are taken as reached. Closed loop through the
            // real processes is the end-to-end suites' part.
            "--open-loop",
        ],
        Stdio::piped(),
    );
    {
        let node = kinofleet_shared::ipc::open_node().expect("node");
        let subscribers: Vec<_> = fleet
            .robots
            .iter()
            .map(|r| {
                setpoint_service(&node, &names, &r.body.id)
                    .expect("service")
                    .subscriber_builder()
                    .create()
                    .expect("subscriber")
            })
            .collect();
        let status_subscriber = executor_status_service(&node, &names)
            .expect("service")
            .subscriber_builder()
            .create()
            .expect("subscriber");
        let publisher = schedule_service(&node, &names)
            .expect("service")
            .publisher_builder()
            .create()
            .expect("publisher");
        let start = now_ns() + 300_000_000;
        publish_in_place(&publisher, |msg| {
            encode_schedule(msg, &fleet, &doc, 77, start, 0)
        })
        .expect("published");
        let mut received: Vec<Vec<SetpointMsg>> = vec![Vec::new(); fleet.robots.len()];
        let began = Instant::now();
        let status = loop {
            for (sub, got) in subscribers.iter().zip(received.iter_mut()) {
                loop {
                    match sub.receive() {
                        Ok(Some(sample)) => got.push(*sample),
                        Ok(None) => break,
                        Err(e) => {
                            eprintln!("receive error: {e:?}");
                            break;
                        }
                    }
                }
            }
            if let Some(status) = child.try_wait().expect("wait") {
                break status;
            }
            if began.elapsed() > WATCHDOG {
                let _ = child.kill();
                panic!("watchdog: the executor did not finish");
            }
            std::thread::sleep(Duration::from_micros(200));
        };
        for (sub, got) in subscribers.iter().zip(received.iter_mut()) {
            while let Ok(Some(sample)) = sub.receive() {
                got.push(*sample);
            }
        }
        let mut last_status = None;
        while let Ok(Some(sample)) = status_subscriber.receive() {
            last_status = Some(*sample);
        }
        let reported = last_status.expect("the executor published its status");
        assert_eq!(
            (reported.schedule_id, reported.robot_count as usize),
            (77, fleet.robots.len())
        );
        assert!(
            reported.progress[..fleet.robots.len()]
                .iter()
                .all(|p| *p > 0.9),
            "{:?}",
            &reported.progress[..fleet.robots.len()]
        );
        assert!(reported.ticks > 0 && reported.jitter_ns[3] >= reported.jitter_ns[0]);
        let mut rest = String::new();
        for line in stdout.lines() {
            rest.push_str(&line.expect("utf8"));
            rest.push('\n');
        }
        assert!(status.success(), "executor failed: {rest}");
        eprintln!("executor said: {rest}");
        assert!(
            rest.contains("loop jitter p50") && rest.contains("rejected schedules 0"),
            "{rest}"
        );
        for ((robot, entry), got) in fleet.robots.iter().zip(&doc.robots).zip(&received) {
            assert!(
                got.len() > 50,
                "{}: only {} setpoints",
                robot.body.id,
                got.len()
            );
            let profile = kinofleet_shared::profile::Profile::new(
                entry.phases.clone(),
                entry.length,
                Some(&robot.dynamics.limits),
            )
            .expect("valid");
            for w in got.windows(2) {
                assert!(
                    w[1].tick > w[0].tick && w[1].stamp_ns > w[0].stamp_ns,
                    "{}: setpoints out of order",
                    robot.body.id
                );
                // velocity continuous: no jump beyond what the limits allow in the elapsed time
                let dt = (w[1].stamp_ns - w[0].stamp_ns) as f64 * 1e-9 * scale;
                let dv = (w[1].v - w[0].v).abs();
                assert!(
                    dv <= robot.dynamics.limits.a_max.max(robot.dynamics.limits.d_max) * dt + 1e-9,
                    "{}: speed jumps by {dv}",
                    robot.body.id
                );
            }
            for sp in got {
                assert_eq!(sp.schedule_id, 77);
                let state = profile.state_at(sp.t);
                assert!(
                    (sp.s - state.s).abs() < 1e-9 && (sp.v - state.v).abs() < 1e-9,
                    "{} at t = {}",
                    robot.body.id,
                    sp.t
                );
                let pose = robot.body.path.pose_at(sp.s);
                assert!((sp.pose[0] - pose.x).abs() < 1e-9 && (sp.pose[1] - pose.y).abs() < 1e-9);
                assert!((sp.t - (sp.stamp_ns as f64 - start as f64) * 1e-9 * scale).abs() < 1e-6);
            }
            let last = got.last().expect("setpoints");
            assert!(
                (last.s - entry.length).abs() < 1e-9 && last.v == 0.0,
                "{} did not arrive: {last:?}",
                robot.body.id
            );
        }
    }
    let leftovers: Vec<_> = iceoryx_resources().difference(&before).cloned().collect();
    assert!(
        leftovers.is_empty(),
        "left behind in /dev/shm: {leftovers:?}"
    );
}

#[test]
fn sigint_stops_the_executor_cleanly_with_its_statistics() {
    let _serial = SHARED_MEMORY.lock().unwrap_or_else(|e| e.into_inner());
    let before = iceoryx_resources();
    let prefix = format!("exec-sigint-{}", std::process::id());
    let (mut child, stdout) = start_executor(
        &prefix,
        &["run", "--prefix", &prefix, "--rate", "200"],
        Stdio::null(),
    );
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .expect("signal");
    let began = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if began.elapsed() > WATCHDOG {
            let _ = child.kill();
            panic!("watchdog: the executor ignored SIGINT");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let rest: String = stdout.lines().map(|l| l.expect("utf8") + "\n").collect();
    assert!(status.success(), "{status:?}: {rest}");
    assert!(rest.contains("loop jitter p50"), "{rest}");
    let leftovers: Vec<_> = iceoryx_resources().difference(&before).cloned().collect();
    assert!(leftovers.is_empty(), "left behind: {leftovers:?}");
}
