//! The Python client interface (`python/kinofleet_ipc.py`): its ctypes layouts match the Rust
//! messages exactly (sizes, alignments, every field's offset, type names), and its example
//! endpoint (`python/examples/endpoint.py`) drives cross5 to its goals through a real
//! executor and planner: the executor gates every robot on the states Python publishes.
//!
//! Needs `python3` (layouts) and the `iceoryx2` Python package of kinofleet's iceoryx2
//! version (the endpoint: `pip install iceoryx2==0.10.0`, which `.ci/run` does); without it
//! the endpoint test fails, naming the package.

use kinofleet_shared::Fleet;
use kinofleet_shared::ipc::{ExecutorStatusMsg, SetpointMsg, StateMsg};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The size of the field `field` picks out of a `T`.
fn field_size<T, F>(_field: fn(&T) -> &F) -> usize {
    std::mem::size_of::<F>()
}

/// Size, alignment and field offsets and sizes of a Rust message, listed field by field.
macro_rules! layout {
    ($t:ty, $name:expr, [$($field:ident),* $(,)?]) => {
        (
            $name.to_string(),
            std::mem::size_of::<$t>(),
            std::mem::align_of::<$t>(),
            BTreeMap::from([$((
                stringify!($field).to_string(),
                (std::mem::offset_of!($t, $field), field_size(|m: &$t| &m.$field)),
            )),*]),
        )
    };
}

#[test]
fn the_python_layouts_match_the_rust_messages_field_for_field() {
    let out = Command::new("python3")
        .arg(repo().join("python/kinofleet_ipc.py"))
        .arg("--layout")
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let python: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let rust = [
        layout!(
            SetpointMsg,
            "kinofleet::SetpointV5",
            [
                version,
                robot,
                flags,
                schedule_id,
                tick,
                stamp_ns,
                sent_ns,
                t,
                s,
                v,
                a,
                pose,
                curvature,
                valid_until_ns,
                v_max,
                a_max,
                d_max,
            ]
        ),
        layout!(
            StateMsg,
            "kinofleet::StateV3",
            [
                version,
                flags,
                stamp_ns,
                schedule_id,
                s,
                v,
                pose,
                tracking_error,
                following_s,
                following_v,
            ]
        ),
        layout!(
            ExecutorStatusMsg,
            "kinofleet::ExecutorStatusV8",
            [
                version,
                robot_count,
                schedule_id,
                ticks,
                stamp_ns,
                progress,
                jitter_ns,
                compute_ns,
                overruns,
                skipped,
                period_ns,
                rejected_schedules,
                unsent_setpoints,
                refused_takeovers,
                last_refused_schedule,
                last_refusal,
                last_refusal_robot,
                last_refusal_by,
                flags,
                delay,
                holds,
                held_mask,
                lost_mask,
                rest_s,
                off_schedule_mask,
                held_back_mask,
            ]
        ),
    ];
    // The type names are the Rust ones (iceoryx2 refuses a service of another type name).
    for (name, size, align, fields) in &rust {
        let p = &python[name];
        assert!(p.is_object(), "python/kinofleet_ipc.py has no {name}");
        assert_eq!(p["size"].as_u64(), Some(*size as u64), "{name}: size");
        assert_eq!(
            p["align"].as_u64(),
            Some(*align as u64),
            "{name}: alignment"
        );
        let theirs: BTreeMap<String, (usize, usize)> = p["fields"]
            .as_object()
            .expect("fields")
            .iter()
            .map(|(k, v)| {
                let at = |i: usize| v[i].as_u64().expect("offset and size") as usize;
                (k.clone(), (at(0), at(1)))
            })
            .collect();
        assert_eq!(&theirs, fields, "{name}: field offsets and sizes");
    }
    assert_eq!(python.as_object().map(|o| o.len()), Some(rust.len()));
}

#[test]
fn the_rust_type_names_are_the_ones_python_uses() {
    // The names as the Rust source declares them (`#[type_name(...)]` before each struct).
    let rust = std::fs::read_to_string(repo().join("shared/src/ipc/messages.rs")).expect("source");
    let python = std::fs::read_to_string(repo().join("python/kinofleet_ipc.py")).expect("module");
    for message in ["SetpointMsg", "StateMsg", "ExecutorStatusMsg"] {
        let at = rust
            .find(&format!("pub struct {message} "))
            .unwrap_or_else(|| panic!("{message} in messages.rs"));
        let name = rust[..at]
            .rsplit("#[type_name(\"")
            .next()
            .and_then(|rest| rest.split('"').next())
            .unwrap_or_else(|| panic!("{message} has a type name"));
        assert!(name.starts_with("kinofleet::"), "{message}: {name}");
        assert!(
            python.contains(&format!("return \"{name}\"")),
            "{name} is not in the module"
        );
    }
}

/// Kills a child process when dropped (a failed assertion leaves nothing running).
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn the_python_example_endpoint_drives_cross5_to_its_goals() {
    let import = Command::new("python3")
        .args(["-c", "import iceoryx2"])
        .output()
        .expect("python3 runs");
    assert!(
        import.status.success(),
        "the iceoryx2 Python package is missing: pip install iceoryx2==0.10.0 (.ci/run does)"
    );
    let bin = kinofleet_tests::fleet_run::default_bin_dir();
    let scenario = repo().join("tests/scenarios/cross5.json");
    let fleet = Fleet::load(&scenario).expect("scenario");
    let prefix = format!("python-{}", std::process::id());
    let spawn = |cmd: &mut Command| {
        Child(
            cmd.stdout(Stdio::piped())
                .stderr(Stdio::null())
                .spawn()
                .expect("starts"),
        )
    };
    let executor = spawn(Command::new(bin.join("kinofleet-executor")).args([
        "run",
        "--prefix",
        &prefix,
        "--time-scale",
        "4",
        "--exit-when-done",
        "--realtime-priority",
        "0",
    ]));
    let ids: Vec<String> = fleet.robots.iter().map(|r| r.body.id.clone()).collect();
    let mut endpoint = spawn(
        Command::new("python3")
            .arg(repo().join("python/examples/endpoint.py"))
            .args(["--prefix", &prefix, "--timeout", "200"])
            .args(&ids),
    );
    // The endpoint's subscribers exist before the schedule is published.
    std::thread::sleep(Duration::from_secs(2));
    let _planner = spawn(Command::new(bin.join("kinofleet-planner")).args([
        "serve",
        &scenario.display().to_string(),
        "--prefix",
        &prefix,
        "--time-scale",
        "4",
        "--start-delay",
        "1",
    ]));
    // Watchdog, not a performance assertion.
    let until = Instant::now() + Duration::from_secs(240);
    let status = loop {
        if let Some(status) = endpoint.0.try_wait().expect("waits") {
            break status;
        }
        assert!(Instant::now() < until, "the Python endpoint did not finish");
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut out = String::new();
    std::io::Read::read_to_string(endpoint.0.stdout.as_mut().expect("stdout"), &mut out)
        .expect("reads");
    assert!(status.success(), "the endpoint saw no final status: {out}");
    drop(executor);
    for robot in &fleet.robots {
        let line = out
            .lines()
            .find(|l| l.starts_with(&format!("{}:", robot.body.id)))
            .unwrap_or_else(|| panic!("no line for {}: {out}", robot.body.id));
        let reached: f64 = line
            .rsplit("s = ")
            .next()
            .and_then(|s| s.trim().parse().ok())
            .unwrap_or_else(|| panic!("{line}"));
        let length = robot.body.path.length();
        assert!(
            (reached - length).abs() < 1e-3,
            "{line}: its path is {length:.6} m"
        );
    }
}
