//! A whole fleet run as separate processes: `kinofleet-planner serve`, `kinofleet-executor
//! run` and `kinofleet-sim`, watched over iceoryx2 (executor status, robot states, planner
//! status), with a live progress line and a summary checked by `check_trace`.
//!
//! When to use: the demo (`kinofleet-demo`) and the end-to-end tests. The binaries are taken
//! from one directory (by default the one holding the running executable), so build the
//! workspace first (`cargo build --workspace`, or `--release`).

use crate::vehicle::VehicleModel;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use kinofleet_planner::check::trace::{TraceCheckConfig, TraceReport, check_trace};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::TraceDoc;
use kinofleet_shared::ipc::IpcSetupError;
use kinofleet_shared::ipc::services::{
    executor_status_service, planner_status_service, state_service,
};
use kinofleet_shared::ipc::{ExecutorStatusMsg, PlannerStatusMsg, STATE_ARRIVED, ServiceNames};
use kinofleet_shared::time::{ScheduleClock, monotonic_now_ns};
use std::io::{BufRead, BufReader, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Settings of a fleet run.
#[derive(Debug, Clone)]
pub struct FleetRunConfig {
    /// Scenario file.
    pub scenario: PathBuf,
    /// Service prefix (unique per run when runs share a machine).
    pub prefix: String,
    /// Executor loop rate, Hz.
    pub rate: f64,
    /// Schedule seconds per real second.
    pub time_scale: f64,
    /// The planner's tracking-error budget, m.
    pub tracking_margin: f64,
    /// The simulated robots' behaviour.
    pub model: VehicleModel,
    /// Simulated robots spin instead of sleeping between steps (true transport latency).
    pub busy_poll: bool,
    /// SCHED_FIFO priority of the executor loop (0: normal scheduler).
    pub realtime_priority: u8,
    /// Where the recorded trace goes.
    pub trace: PathBuf,
    /// Seconds from publication to the schedule's start.
    pub start_delay: f64,
    /// MILP time limit, s.
    pub time_limit: f64,
    /// Give up after this long (real time).
    pub timeout: Duration,
    /// Print a progress line to stderr.
    pub progress: bool,
    /// Directory of the kinofleet binaries.
    pub bin_dir: PathBuf,
    /// Keep the executor running this long (then stop the robots) instead of ending when
    /// the fleet has arrived: for loop-jitter and latency benchmarks.
    pub hold: Option<Duration>,
    /// Path changes to request while the fleet moves.
    pub replans: Vec<ScheduledReplan>,
    /// The planner's shortest replan lead (`None`: its default).
    pub min_lead: Option<Duration>,
    /// Fault injection: SIGKILL the executor at this schedule time, then let the blind
    /// endpoints settle for [`EXECUTOR_KILL_SETTLE`] and end the run.
    pub kill_executor_at: Option<f64>,
    /// Fault injection: SIGKILL the planner at this schedule time and start a new one with
    /// the same prefix while the fleet moves.
    pub restart_planner_at: Option<f64>,
    /// Fault injection: SIGKILL the executor at this schedule time and start a new one at
    /// once, while the fleet moves (it resumes from the robots' reported states).
    pub restart_executor_at: Option<f64>,
    /// Fault injection in the simulated robots: `kinofleet-sim` arguments such as
    /// `--stall r03:18:5`, `--slow r02:0.5`, `--drop r00:10`.
    pub sim_faults: Vec<String>,
    /// Operator pause at this schedule time, resumed after this many schedule seconds
    /// (`kinofleet-executor pause` / `resume`).
    pub pause: Option<(f64, f64)>,
    /// End the run at this schedule time whether or not every robot has arrived (a robot
    /// that stopped reporting holds the robots ordered after it for good).
    pub stop_at: Option<f64>,
    /// End the run once the fleet has settled for this many schedule seconds: every robot
    /// arrived, lost, or held at a stop line and standing (a robot that stopped reporting
    /// holds the robots ordered after it for good). Judged on the robots, not on a clock: a
    /// replan may rightly move arrivals past the first plan's makespan.
    pub stop_when_settled: Option<f64>,
    /// Planner `serve --replan-delay` (`None`: its default; 0 never replans for delays).
    pub replan_delay: Option<f64>,
    /// The executor's setpoint validity horizon, real ms (`None`: its default).
    pub setpoint_horizon_ms: Option<f64>,
    /// Fault injection: one robot's endpoint runs as its own process and is SIGKILLed.
    pub kill_endpoint: Option<EndpointKill>,
}

/// An endpoint killed mid-run (and perhaps started again).
#[derive(Debug, Clone, PartialEq)]
pub struct EndpointKill {
    /// The robot whose endpoint dies.
    pub robot: String,
    /// Schedule time of the SIGKILL, s.
    pub at: f64,
    /// Start a new endpoint this many schedule seconds later, continuing from where the
    /// dead one's trace last saw the robot (`None`: it stays dead).
    pub restart_after: Option<f64>,
}

/// How long a fleet at rest is watched before its run ends, schedule s: no robot under way
/// is left to release a held one and no delay replan starts without one, but a replan for a
/// lost robot may still come, as late as its longest retry gap after the last
/// (`FleetRunConfig::stop_when_settled`).
pub const SETTLED_FOR: f64 = kinofleet_planner::serve::LONGEST_LOST_REPLAN_GAP + 4.0;

/// A robot slower than this stands, m/s (`FleetRunConfig::stop_when_settled`).
const SETTLED_SPEED: f64 = 1e-3;

/// Real time the endpoints get to brake to a stop after the executor was killed.
pub const EXECUTOR_KILL_SETTLE: Duration = Duration::from_secs(3);

/// A path change the run requests at a given schedule time: each robot gets a sideways
/// detour ([`kinofleet_planner::synthetic::detour_path`]) starting where it then is.
#[derive(Debug, Clone)]
pub struct ScheduledReplan {
    /// Schedule time of the request, s.
    pub at: f64,
    /// Robots and their detour turn angles, rad.
    pub robots: Vec<(String, f64)>,
}

/// What became of one requested change.
#[derive(Debug, Clone)]
pub struct ReplanRecord {
    /// Schedule time of the request, s.
    pub requested_at: f64,
    /// CLOCK_MONOTONIC time the request was sent, ns.
    pub sent_ns: u64,
    /// CLOCK_MONOTONIC time the answer arrived, ns.
    pub answered_ns: u64,
    /// The planner's answer, or why there was none.
    pub answer: Result<kinofleet_shared::ipc::replan::ReplanResponseMsg, String>,
}

impl FleetRunConfig {
    /// Defaults for `scenario`: 100 Hz, real time, 5 cm budget, default vehicle model, trace
    /// next to the working directory, binaries next to the running executable.
    pub fn new(scenario: impl Into<PathBuf>) -> FleetRunConfig {
        FleetRunConfig {
            scenario: scenario.into(),
            prefix: format!("demo-{}", std::process::id()),
            rate: 100.0,
            time_scale: 1.0,
            tracking_margin: 0.05,
            model: VehicleModel::default(),
            busy_poll: false,
            realtime_priority: 50,
            trace: PathBuf::from("kinofleet-trace.json"),
            start_delay: 1.0,
            time_limit: 30.0,
            timeout: Duration::from_secs(600),
            progress: false,
            bin_dir: default_bin_dir(),
            hold: None,
            replans: Vec::new(),
            min_lead: None,
            kill_executor_at: None,
            restart_planner_at: None,
            restart_executor_at: None,
            sim_faults: Vec::new(),
            pause: None,
            stop_at: None,
            stop_when_settled: None,
            replan_delay: None,
            setpoint_horizon_ms: None,
            kill_endpoint: None,
        }
    }
}

impl FleetRunConfig {
    /// Settings for an end-to-end test of the bundled scenario `name` (`tests/scenarios/`):
    /// a service prefix and trace file unique to `tag` and this process, the executor under
    /// the normal scheduler, a 5 s planning limit, four times real time at 100 Hz, and a 240 s
    /// watchdog (not a performance assertion).
    ///
    /// Why not SCHED_FIFO, as in production: with it the simulated robots twice missed 23-60 ms
    /// of recording just before the start (two failures in one round of the suites), most
    /// likely because the loop thread also creates every robot's ports at a take-over (and
    /// `mlockall` populates their memory) and, under SCHED_FIFO, holds a core while it does. Under the
    /// normal scheduler, a heavy job beside the fleet (linking test binaries) delays the
    /// loop's wake-ups by up to 295 ms instead (the planner-restart test failed 3 of 60 runs
    /// with such a job beside it): run the suites on an otherwise idle machine. Ports created
    /// before the first tick (issue 17) make SCHED_FIFO safe here.
    pub fn for_test(name: &str, tag: &str) -> FleetRunConfig {
        let scenario =
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("scenarios/{name}.json"));
        let mut c = FleetRunConfig::new(scenario);
        let id = format!("{tag}-{name}-{}", std::process::id());
        c.prefix = id.clone();
        c.trace = std::env::temp_dir().join(format!("kinofleet-{id}.json"));
        c.time_scale = 4.0;
        c.rate = 100.0;
        c.realtime_priority = 0;
        c.time_limit = 5.0;
        c.timeout = Duration::from_secs(240);
        c
    }
}

/// The directory of the running executable (for test executables in `target/*/deps`, the
/// profile directory above it), where cargo puts the workspace's binaries.
pub fn default_bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    let dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    if dir.file_name().is_some_and(|n| n == "deps") {
        dir.parent().map(Path::to_path_buf).unwrap_or(dir)
    } else {
        dir
    }
}

/// Why a fleet run failed.
#[derive(Debug, thiserror::Error)]
pub enum FleetRunError {
    /// The scenario is unusable.
    #[error("{0}")]
    Scenario(String),
    /// A binary is missing.
    #[error("{name} not found in {dir}: build the workspace first (cargo build --workspace)")]
    MissingBinary {
        /// Binary name.
        name: &'static str,
        /// Where it was looked for.
        dir: PathBuf,
    },
    /// A process could not start or failed.
    #[error("{name}: {reason}")]
    Process {
        /// Binary name.
        name: &'static str,
        /// What happened (with the end of its stderr).
        reason: String,
    },
    /// The run took longer than the timeout.
    #[error("the fleet run timed out after {0:?}")]
    Timeout(Duration),
    /// iceoryx2 failed in the orchestrator.
    #[error("iceoryx2: {0}")]
    Ipc(#[from] IpcSetupError),
    /// iceoryx2 could not send the planner status request.
    #[error("iceoryx2: cannot ask the planner for its status: {0}")]
    StatusRequest(#[from] iceoryx2::port::client::RequestSendError),
    /// The trace could not be read.
    #[error("trace {path}: {reason}")]
    Trace {
        /// Its path.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// The executor's figures at the end of a run.
#[derive(Debug, Clone, Default)]
pub struct ExecutorReport {
    /// Its last status.
    pub status: Option<ExecutorStatusMsg>,
    /// Achieved loop rate between the first and the last status, Hz.
    pub measured_rate: f64,
    /// Ticks that overran their period.
    pub overruns: u64,
    /// Deadlines skipped after overruns.
    pub skipped: u64,
    /// Schedules it rejected.
    pub rejected: u64,
    /// Setpoints it could not send.
    pub unsent: u64,
    /// Period boundaries between its first and final status that are neither a tick nor a
    /// counted skipped deadline (0 for a loop that accounts for every deadline).
    pub unaccounted_deadlines: i64,
}

/// What a fleet run did.
#[derive(Debug, Clone)]
pub struct FleetRunSummary {
    /// The planner's status (makespan, lower bound, schedule id).
    pub planner: PlannerStatusMsg,
    /// The independent check of the recorded trace.
    pub check: TraceReport,
    /// The executor's figures.
    pub executor: ExecutorReport,
    /// The recorded trace (with the setpoint latency the robots measured).
    pub trace: TraceDoc,
    /// Wall-clock duration.
    pub wall: Duration,
    /// The path changes requested, in order.
    pub replans: Vec<ReplanRecord>,
    /// Schedule ids the executor ran (from its status), in order.
    pub executed_schedules: Vec<u64>,
    /// Schedule time at which the executor was killed (fault injection), s.
    pub executor_killed_at: Option<f64>,
    /// How the planner started after a SIGKILL mid-run (fault injection) ended: its exit
    /// status and stderr (`None`: no restart, or it was still running at the end).
    pub planner_restart: Option<(std::process::ExitStatus, String)>,
    /// Schedule time at which the executor was killed and restarted, s.
    pub executor_restarted_at: Option<f64>,
    /// What `kinofleet-executor pause` and `resume` printed, in order.
    pub operator_answers: Vec<String>,
    /// The executor's statuses, every one received (for holds, delays, pauses).
    pub statuses: Vec<ExecutorStatusMsg>,
    /// The robots' ids in schedule order (the order of the executor status's per-robot
    /// fields and bit masks).
    pub robot_ids: Vec<String>,
    /// Schedule time at which the separate endpoint was killed, s.
    pub endpoint_killed_at: Option<f64>,
    /// Schedule time at which the killed endpoint was started again, s.
    pub endpoint_restarted_at: Option<f64>,
}

/// The run's fault injections and operator commands, fired at their schedule times.
#[derive(Default)]
struct Injector {
    /// When the executor was killed for good (schedule s, and the instant).
    killed: Option<(f64, Instant)>,
    /// The planner restart: `Some(None)` while the new planner runs.
    planner_restart: Option<Option<(std::process::ExitStatus, String)>>,
    /// When the executor was restarted, schedule s.
    executor_restarted: Option<f64>,
    /// When the separate endpoint was killed and restarted, schedule s.
    endpoint_killed: Option<f64>,
    endpoint_restarted: Option<f64>,
    /// Pause and resume sent.
    paused: bool,
    resumed: bool,
    answers: Vec<String>,
}

impl Injector {
    /// Fires whatever is due at schedule time `now_t`.
    fn fire(
        &mut self,
        config: &FleetRunConfig,
        now_t: f64,
        procs: &mut Processes,
    ) -> Result<(), FleetRunError> {
        if let Some(at) = config.kill_executor_at
            && self.killed.is_none()
            && now_t >= at
        {
            procs.executor.kill();
            self.killed = Some((now_t, Instant::now()));
        }
        if let Some(at) = config.restart_executor_at
            && self.executor_restarted.is_none()
            && now_t >= at
        {
            procs.executor.kill();
            procs.executor =
                Proc::start("kinofleet-executor", &config.bin_dir, &procs.executor_args)?;
            self.executor_restarted = Some(now_t);
        }
        if let Some(at) = config.restart_planner_at
            && self.planner_restart.is_none()
            && now_t >= at
        {
            // SIGKILL, then a new planner with the same prefix while the fleet moves.
            procs.planner.kill();
            procs.planner = Proc::start("kinofleet-planner", &config.bin_dir, &procs.planner_args)?;
            self.planner_restart = Some(None);
        }
        if let Some(None) = self.planner_restart
            && let Some(status) = procs.planner.exited()
        {
            let stderr = procs.planner.stderr_to_the_end();
            self.planner_restart = Some(Some((status, stderr)));
        }
        if let Some(kill) = &config.kill_endpoint {
            if self.endpoint_killed.is_none() && now_t >= kill.at {
                if let Some(solo) = procs.solo.as_mut() {
                    solo.kill();
                }
                self.endpoint_killed = Some(now_t);
            }
            if let (Some(killed), Some(after)) = (self.endpoint_killed, kill.restart_after)
                && self.endpoint_restarted.is_none()
                && now_t >= killed + after
            {
                let args = sim_args(
                    config,
                    Some(std::slice::from_ref(&kill.robot)),
                    &solo_trace(config, 1),
                    Some(&solo_trace(config, 0)),
                );
                procs.solo = Some(Proc::start("kinofleet-sim", &config.bin_dir, &args)?);
                self.endpoint_restarted = Some(now_t);
            }
        }
        if let Some((at, seconds)) = config.pause {
            if !self.paused && now_t >= at {
                self.paused = true;
                self.answers.push(operator(config, "pause"));
            }
            if self.paused && !self.resumed && now_t >= at + seconds {
                self.resumed = true;
                self.answers.push(operator(config, "resume"));
            }
        }
        Ok(())
    }
}

/// Runs `kinofleet-executor pause|resume` and returns what it printed (or why it failed).
fn operator(config: &FleetRunConfig, command: &str) -> String {
    let out = Command::new(config.bin_dir.join("kinofleet-executor"))
        .args([command, "--prefix", &config.prefix])
        .output();
    match out {
        Ok(o) => format!(
            "{command}: {}{}",
            String::from_utf8_lossy(&o.stdout).trim(),
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => format!("{command}: cannot run: {e}"),
    }
}

/// `KINOFLEET_LOG_DIR/<name>.<stream>.log`, opened for appending (`None`: no log directory).
pub(crate) fn log_file(name: &str, stream: &str) -> Option<std::fs::File> {
    let dir = std::env::var_os("KINOFLEET_LOG_DIR")?;
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(Path::new(&dir).join(format!("{name}.{stream}.log")))
        .ok()
}

/// The fleet's processes and how to start them again.
struct Processes {
    executor: Proc,
    executor_args: Vec<String>,
    sim: Proc,
    /// The endpoint of [`FleetRunConfig::kill_endpoint`]'s robot, as its own process.
    solo: Option<Proc>,
    planner: Proc,
    planner_args: Vec<String>,
}

/// A started process whose stdout lines arrive on a channel; killed if dropped while running.
pub struct Proc {
    name: &'static str,
    child: Child,
    /// Its stdout, line by line.
    pub lines: mpsc::Receiver<String>,
    stderr: std::sync::Arc<std::sync::Mutex<String>>,
    /// The thread collecting stderr; it ends when the process closes its stderr.
    stderr_reader: Option<std::thread::JoinHandle<()>>,
}

impl Proc {
    /// Starts binary `name` of `dir` with `args`.
    pub fn start(name: &'static str, dir: &Path, args: &[String]) -> Result<Proc, FleetRunError> {
        let exe = dir.join(name);
        if !exe.is_file() {
            return Err(FleetRunError::MissingBinary {
                name,
                dir: dir.to_path_buf(),
            });
        }
        // KINOFLEET_LOG_DIR also appends each process's stdout and stderr to
        // DIR/<name>.std{out,err}.log (a restarted process adds to its predecessor's log); the
        // run reads the same lines either way.
        let mut log = log_file(name, "stderr");
        let mut out_log = log_file(name, "stdout");
        let mut child = Command::new(&exe)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| FleetRunError::Process {
                name,
                reason: format!("cannot start: {e}"),
            })?;
        let (tx, lines) = mpsc::channel();
        if let Some(out) = child.stdout.take() {
            std::thread::spawn(move || {
                for line in BufReader::new(out).lines().map_while(Result::ok) {
                    if let Some(file) = out_log.as_mut() {
                        let _ = writeln!(file, "{line}");
                    }
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            });
        }
        let stderr = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let stderr_reader = child.stderr.take().map(|err| {
            let keep = stderr.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(err).lines().map_while(Result::ok) {
                    if let Some(file) = log.as_mut() {
                        let _ = writeln!(file, "{line}");
                    }
                    if let Ok(mut s) = keep.lock() {
                        s.push_str(&line);
                        s.push('\n');
                    }
                }
            })
        });
        Ok(Proc {
            name,
            child,
            lines,
            stderr,
            stderr_reader,
        })
    }

    /// What the process wrote to stderr: all of it once it has exited (the reader is joined,
    /// so the last lines are never missed), else what has arrived so far.
    fn stderr_to_the_end(&mut self) -> String {
        if self.exited().is_some()
            && let Some(reader) = self.stderr_reader.take()
        {
            let _ = reader.join();
        }
        self.stderr.lock().map(|s| s.clone()).unwrap_or_default()
    }

    pub(crate) fn failure(&mut self, what: String) -> FleetRunError {
        let stderr = self.stderr_to_the_end();
        // A panic's message first (its backtrace would crowd it out), else the last lines.
        let lines: Vec<&str> = stderr.lines().collect();
        let tail: Vec<&str> = match lines.iter().position(|l| l.contains("panicked")) {
            Some(i) => lines[i..(i + 2).min(lines.len())].to_vec(),
            None => lines[lines.len().saturating_sub(5)..].to_vec(),
        };
        FleetRunError::Process {
            name: self.name,
            reason: format!("{what}; its stderr ends: {}", tail.join(" | ")),
        }
    }

    /// What the process wrote to stderr so far.
    pub fn stderr_so_far(&self) -> String {
        self.stderr.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Its exit status once it has exited.
    pub fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// The rest of its stdout (after it exited).
    pub(crate) fn drain(&self) -> Vec<String> {
        let mut out = Vec::new();
        while let Ok(line) = self.lines.recv_timeout(Duration::from_millis(200)) {
            out.push(line);
        }
        out
    }

    /// SIGKILL: the process gets no chance to clean up (fault injection).
    fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    pub(crate) fn terminate(&mut self) {
        if self.exited().is_some() {
            return;
        }
        let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            if self.exited().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.terminate();
    }
}

/// The fleet's services as the orchestrator watches them.
pub(crate) struct Watch {
    node: Node<ipc::Service>,
    names: ServiceNames,
    pub(crate) status: Subscriber<ipc::Service, ExecutorStatusMsg, ()>,
}

impl Watch {
    pub(crate) fn open(names: &ServiceNames) -> Result<Watch, FleetRunError> {
        let node = kinofleet_shared::ipc::open_node()?;
        let status = executor_status_service(&node, names)
            .map_err(IpcSetupError::from)?
            .subscriber_builder()
            .create()
            .map_err(IpcSetupError::from)?;
        Ok(Watch {
            node,
            names: names.clone(),
            status,
        })
    }

    /// Waits for the executor's first status: its loop runs and its receiver is subscribed.
    fn executor_ready(
        &self,
        executor: &mut Proc,
        until: Instant,
    ) -> Result<ExecutorStatusMsg, FleetRunError> {
        loop {
            if let Ok(Some(status)) = self.status.receive() {
                return Ok(*status);
            }
            self.check_alive(executor, until, "published no status")?;
        }
    }

    /// Waits until every robot of `fleet` has its state publisher (the endpoints are up).
    fn endpoints_ready(
        &self,
        fleet: &Fleet,
        sim: &mut Proc,
        until: Instant,
    ) -> Result<(), FleetRunError> {
        let mut services = Vec::new();
        for robot in &fleet.robots {
            services.push(
                state_service(&self.node, &self.names, &robot.body.id)
                    .map_err(IpcSetupError::from)?,
            );
        }
        while !services
            .iter()
            .all(|s| s.dynamic_config().number_of_publishers() > 0)
        {
            self.check_alive(sim, until, "opened no state publisher for every robot")?;
        }
        Ok(())
    }

    /// Asks the planner for its status until it answers with a published schedule.
    pub(crate) fn planner_serving(
        &self,
        planner: &mut Proc,
        until: Instant,
    ) -> Result<PlannerStatusMsg, FleetRunError> {
        let service =
            planner_status_service(&self.node, &self.names).map_err(IpcSetupError::from)?;
        let client = service
            .client_builder()
            .create()
            .map_err(IpcSetupError::from)?;
        loop {
            // The planner opens its server only after planning.
            if service.dynamic_config().number_of_servers() > 0 {
                let pending = client.send_copy(0)?;
                let asked = Instant::now();
                while asked.elapsed() < STATUS_ANSWER {
                    if let Ok(Some(answer)) = pending.receive()
                        && answer.schedule_id != 0
                    {
                        return Ok(*answer);
                    }
                    std::thread::sleep(POLL);
                }
            }
            self.check_alive(planner, until, "served no schedule")?;
        }
    }

    /// Fails when `process` has ended or `until` has passed; otherwise waits a moment.
    pub(crate) fn check_alive(
        &self,
        process: &mut Proc,
        until: Instant,
        what: &str,
    ) -> Result<(), FleetRunError> {
        if let Some(status) = process.exited() {
            return Err(process.failure(format!("ended ({status}) and {what}")));
        }
        if Instant::now() >= until {
            return Err(process.failure(format!("{what} in time")));
        }
        std::thread::sleep(POLL);
        Ok(())
    }
}

/// How often the orchestrator polls while it waits.
const POLL: Duration = Duration::from_millis(5);
/// How long the planner may take to answer one status request.
const STATUS_ANSWER: Duration = Duration::from_millis(500);

/// The executor's figures from its first and final status.
fn executor_report(
    first: Option<ExecutorStatusMsg>,
    last: Option<ExecutorStatusMsg>,
) -> ExecutorReport {
    let mut report = ExecutorReport {
        status: last,
        ..ExecutorReport::default()
    };
    if let Some(b) = last {
        report.overruns = b.overruns;
        report.skipped = b.skipped;
        report.rejected = b.rejected_schedules;
        report.unsent = b.unsent_setpoints;
    }
    if let (Some(a), Some(b)) = (first, last)
        && b.stamp_ns > a.stamp_ns
        && b.period_ns > 0
    {
        let seconds = (b.stamp_ns - a.stamp_ns) as f64 * 1e-9;
        report.measured_rate = (b.ticks - a.ticks) as f64 / seconds;
        // Deadlines are absolute: every period boundary is a tick or a skipped deadline.
        // Both statuses are stamped after their tick's compute, so allow one period of
        // jitter at each end.
        let boundaries = ((b.stamp_ns - a.stamp_ns) as f64 / b.period_ns as f64).round() as i64;
        let counted = (b.ticks - a.ticks + b.skipped - a.skipped) as i64;
        let off = boundaries - counted;
        report.unaccounted_deadlines = if off.abs() <= 2 { 0 } else { off };
    }
    report
}

/// Runs the fleet of `config.scenario` to completion and checks the recorded trace.
///
/// Stages: start the processes ([`start_processes`]), supervise the run with its fault
/// injections ([`supervise`]), then wait for the executor's end and judge the trace.
pub fn run_fleet(config: &FleetRunConfig) -> Result<FleetRunSummary, FleetRunError> {
    set_log_level_from_env_or(LogLevel::Error);
    let began = Instant::now();
    let until = began + config.timeout;
    let fleet =
        Fleet::load(&config.scenario).map_err(|e| FleetRunError::Scenario(e.to_string()))?;
    let names =
        ServiceNames::new(&config.prefix).map_err(|e| FleetRunError::Scenario(e.to_string()))?;
    let _ = std::fs::remove_file(&config.trace);
    let watch = Watch::open(&names)?;
    let (mut procs, first_status, planner_status) = start_processes(config, &fleet, &watch, until)?;
    let run = supervise(config, &fleet, &watch, &mut procs, planner_status, until)?;
    let mut last_status = run.last_status.or(Some(first_status));
    // The executor ends by itself once the schedule is done (or was stopped with the run).
    while procs.executor.exited().is_none() {
        if Instant::now() >= until {
            return Err(FleetRunError::Timeout(config.timeout));
        }
        while let Ok(Some(status)) = watch.status.receive() {
            last_status = Some(*status);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // Its final status comes last, after its loop ended.
    while let Ok(Some(status)) = watch.status.receive() {
        last_status = Some(*status);
    }
    procs.planner.terminate();
    drop(watch);
    let trace_error = |reason: String| FleetRunError::Trace {
        path: config.trace.clone(),
        reason,
    };
    let text = std::fs::read_to_string(&config.trace).map_err(|e| trace_error(e.to_string()))?;
    let mut trace = TraceDoc::parse(&text).map_err(|e| trace_error(e.to_string()))?;
    // A separate endpoint's lives, the killed one's trace up to its death included, over
    // the run the main endpoints recorded (the separate one is stopped after them, or with
    // them once every robot has arrived when it was restarted).
    let run_end = trace
        .robots
        .iter()
        .filter_map(|r| r.samples.last().map(|s| s.t))
        .fold(f64::NEG_INFINITY, f64::max);
    for k in 0..2 {
        let path = solo_trace(config, k);
        if let Ok(text) = std::fs::read_to_string(&path) {
            let mut life = TraceDoc::parse(&text)
                .map_err(|e| trace_error(format!("{}: {e}", path.display())))?;
            for robot in &mut life.robots {
                robot.samples.retain(|s| s.t <= run_end);
            }
            // The killed endpoint's recording ends without its end line: the judge says so.
            trace = trace.merged_with(life);
            let _ = std::fs::remove_file(&path);
        }
    }
    let check = check_trace(
        &fleet,
        &trace,
        &TraceCheckConfig {
            tracking_margin: Some(config.tracking_margin),
            ..TraceCheckConfig::default()
        },
    );
    let _ = std::io::stderr().flush();
    let injector = run.injector;
    Ok(FleetRunSummary {
        replans: run.records,
        executed_schedules: run.executed,
        executor_killed_at: injector.killed.map(|(t, _)| t),
        planner_restart: injector.planner_restart.flatten(),
        executor_restarted_at: injector.executor_restarted,
        robot_ids: fleet.robots.iter().map(|r| r.body.id.clone()).collect(),
        endpoint_killed_at: injector.endpoint_killed,
        endpoint_restarted_at: injector.endpoint_restarted,
        operator_answers: injector.answers,
        statuses: run.statuses,
        planner: planner_status,
        check,
        executor: executor_report(Some(first_status), last_status),
        trace,
        wall: began.elapsed(),
    })
}

/// The executor's command line for `config`.
fn executor_args(config: &FleetRunConfig) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "run".into(),
        "--prefix".into(),
        config.prefix.clone(),
        "--rate".into(),
        config.rate.to_string(),
        "--time-scale".into(),
        config.time_scale.to_string(),
        "--realtime-priority".into(),
        config.realtime_priority.to_string(),
    ];
    match config.hold {
        Some(hold) => {
            let ticks = (hold.as_secs_f64() * config.rate).round() as u64;
            args.extend(["--ticks".into(), ticks.to_string()]);
        }
        None => args.push("--exit-when-done".into()),
    }
    if let Some(ms) = config.setpoint_horizon_ms {
        args.extend(["--setpoint-horizon-ms".into(), ms.to_string()]);
    }
    args
}

/// Trace file of the separate endpoint's `k`-th life.
fn solo_trace(config: &FleetRunConfig, k: usize) -> PathBuf {
    let mut name = config.trace.clone().into_os_string();
    name.push(format!(".endpoint{k}"));
    PathBuf::from(name)
}

/// The simulated endpoints' command line: for `robots` (all of the scenario's if `None`),
/// recording to `trace`, continuing a dead endpoint's robots from `resume`.
fn sim_args(
    config: &FleetRunConfig,
    robots: Option<&[String]>,
    trace: &Path,
    resume: Option<&Path>,
) -> Vec<String> {
    let s = |x: f64| x.to_string();
    let mut args = vec![
        config.scenario.display().to_string(),
        "--prefix".into(),
        config.prefix.clone(),
        "--time-scale".into(),
        s(config.time_scale),
        "--lag".into(),
        s(config.model.lag),
        "--gain".into(),
        s(config.model.gain),
        "--noise".into(),
        s(config.model.noise),
        "--seed".into(),
        config.model.seed.to_string(),
        "--timeout".into(),
        s(config.timeout.as_secs_f64()),
        "--trace".into(),
        trace.display().to_string(),
    ];
    if let Some(robots) = robots {
        args.extend(["--robots".into(), robots.join(",")]);
    }
    if let Some(from) = resume {
        args.extend(["--resume-from".into(), from.display().to_string()]);
    }
    if config.busy_poll {
        args.push("--busy-poll".into());
    }
    // The separate endpoint of a killed-endpoint run is ended with the others instead.
    let separate = config
        .kill_endpoint
        .as_ref()
        .is_some_and(|k| robots == Some(std::slice::from_ref(&k.robot)));
    if config.hold.is_none()
        && config.stop_at.is_none()
        && config.stop_when_settled.is_none()
        && !separate
        && !restarts_endpoint(config)
    {
        args.push("--exit-when-arrived".into());
    }
    args.extend(config.sim_faults.iter().cloned());
    args
}

/// Whether `config` kills an endpoint and starts it again mid-run: then the endpoints are
/// stopped by hand once every robot has arrived, instead of each ending on its own.
fn restarts_endpoint(config: &FleetRunConfig) -> bool {
    config
        .kill_endpoint
        .as_ref()
        .is_some_and(|k| k.restart_after.is_some())
}

/// The arguments of `kinofleet-planner serve` for `config`.
pub fn planner_args(config: &FleetRunConfig) -> Vec<String> {
    let s = |x: f64| x.to_string();
    let mut args: Vec<String> = vec![
        "serve".into(),
        config.scenario.display().to_string(),
        "--prefix".into(),
        config.prefix.clone(),
        "--start-delay".into(),
        s(config.start_delay),
        "--tracking-margin".into(),
        s(config.tracking_margin),
        "--time-limit".into(),
        s(config.time_limit),
        "--time-scale".into(),
        s(config.time_scale),
        "--min-lead-ms".into(),
        s(config.min_lead.map_or(40.0, |d| d.as_secs_f64() * 1e3)),
    ];
    if let Some(delay) = config.replan_delay {
        args.extend(["--replan-delay".into(), s(delay)]);
    }
    args
}

/// Starts the executor, then the endpoints, then the planner, each once the one before is
/// ready (over the typed services); returns them with the executor's first status and the
/// planner's.
fn start_processes(
    config: &FleetRunConfig,
    fleet: &Fleet,
    watch: &Watch,
    until: Instant,
) -> Result<(Processes, ExecutorStatusMsg, PlannerStatusMsg), FleetRunError> {
    let dir = &config.bin_dir;
    let executor_args = executor_args(config);
    let mut executor = Proc::start("kinofleet-executor", dir, &executor_args)?;
    let first_status = watch.executor_ready(&mut executor, until)?;
    // With an endpoint to kill, that robot's endpoint runs as a process of its own.
    let others: Option<Vec<String>> = config.kill_endpoint.as_ref().map(|kill| {
        fleet
            .robots
            .iter()
            .map(|r| r.body.id.clone())
            .filter(|id| *id != kill.robot)
            .collect()
    });
    let mut sim = Proc::start(
        "kinofleet-sim",
        dir,
        &sim_args(config, others.as_deref(), &config.trace, None),
    )?;
    let solo = match &config.kill_endpoint {
        Some(kill) => {
            let args = sim_args(
                config,
                Some(std::slice::from_ref(&kill.robot)),
                &solo_trace(config, 0),
                None,
            );
            Some(Proc::start("kinofleet-sim", dir, &args)?)
        }
        None => None,
    };
    watch.endpoints_ready(fleet, &mut sim, until)?;
    let planner_args = planner_args(config);
    let mut planner = Proc::start("kinofleet-planner", dir, &planner_args)?;
    if config.progress {
        eprint!("planning {} ...", fleet.name);
    }
    let planner_status = watch.planner_serving(&mut planner, until)?;
    if config.progress {
        eprintln!(" published");
    }
    let procs = Processes {
        executor,
        executor_args,
        sim,
        solo,
        planner,
        planner_args,
    };
    Ok((procs, first_status, planner_status))
}

/// What supervising a run gathered.
struct Supervised {
    last_status: Option<ExecutorStatusMsg>,
    statuses: Vec<ExecutorStatusMsg>,
    executed: Vec<u64>,
    records: Vec<ReplanRecord>,
    injector: Injector,
}

/// The fleet as the supervisor last heard it.
struct Observed {
    state_subs: Vec<Subscriber<ipc::Service, kinofleet_shared::ipc::StateMsg, ()>>,
    schedule_sub: Subscriber<ipc::Service, kinofleet_shared::ipc::ScheduleMsg, ()>,
    paths: std::collections::HashMap<String, kinofleet_shared::path::Path>,
    latest_state: Vec<Option<kinofleet_shared::ipc::StateMsg>>,
    arrived: Vec<bool>,
    worst_error: f64,
}

impl Observed {
    fn open(fleet: &Fleet, watch: &Watch) -> Result<Observed, FleetRunError> {
        let mut state_subs = Vec::new();
        for robot in &fleet.robots {
            state_subs.push(
                state_service(&watch.node, &watch.names, &robot.body.id)
                    .map_err(IpcSetupError::from)?
                    .subscriber_builder()
                    .create()
                    .map_err(IpcSetupError::from)?,
            );
        }
        let schedule_sub =
            kinofleet_shared::ipc::services::schedule_service(&watch.node, &watch.names)
                .map_err(IpcSetupError::from)?
                .subscriber_builder()
                .create()
                .map_err(IpcSetupError::from)?;
        Ok(Observed {
            state_subs,
            schedule_sub,
            paths: std::collections::HashMap::new(),
            latest_state: vec![None; fleet.robots.len()],
            arrived: vec![false; fleet.robots.len()],
            worst_error: 0.0,
        })
    }

    /// Takes every new robot state and schedule.
    fn update(&mut self) {
        for (i, sub) in self.state_subs.iter().enumerate() {
            while let Ok(Some(state)) = sub.receive() {
                self.arrived[i] = state.flags & STATE_ARRIVED != 0;
                self.worst_error = self.worst_error.max(state.tracking_error);
                self.latest_state[i] = Some(*state);
            }
        }
        while let Ok(Some(sample)) = self.schedule_sub.receive() {
            if let Ok(decoded) = kinofleet_shared::ipc::decode_schedule(&sample) {
                for r in decoded.robots {
                    self.paths.insert(r.id, r.path);
                }
            }
        }
    }

    /// Whether nothing will move any more: every robot arrived, lost, or held at a stop line
    /// and standing (by its own state).
    fn at_rest(&self, status: Option<&ExecutorStatusMsg>) -> bool {
        let Some(status) = status.filter(|s| s.robot_count as usize == self.arrived.len()) else {
            return false;
        };
        let bit = |mask: u64, i: usize| mask >> i & 1 == 1;
        (0..self.arrived.len()).all(|i| {
            let standing = self.latest_state[i].is_some_and(|s| s.v.abs() < SETTLED_SPEED);
            self.arrived[i] || bit(status.lost_mask, i) || (bit(status.held_mask, i) && standing)
        })
    }

    /// The live progress line.
    fn progress_line(&self, t: f64, planned: f64, status: Option<&ExecutorStatusMsg>) -> String {
        let jitter = status.map_or(0.0, |s| s.jitter_ns[1] as f64 / 1e3);
        let held = status.map_or(0, |s| s.held_mask.count_ones());
        format!(
            "t {t:6.1} s of {planned:.1} s | arrived {:2}/{} | held {held} | worst tracking error {:5.1} mm | loop jitter p99 {jitter:.0} us",
            self.arrived.iter().filter(|a| **a).count(),
            self.arrived.len(),
            self.worst_error * 1e3
        )
    }
}

/// Watches the run until the endpoints end: executor statuses, robot states, scheduled path
/// changes, fault injections and operator commands, the progress line.
fn supervise(
    config: &FleetRunConfig,
    fleet: &Fleet,
    watch: &Watch,
    procs: &mut Processes,
    planner_status: PlannerStatusMsg,
    until: Instant,
) -> Result<Supervised, FleetRunError> {
    let mut observed = Observed::open(fleet, watch)?;
    let mut replans = config.replans.clone();
    replans.sort_by(|a, b| a.at.total_cmp(&b.at));
    let mut replans = std::collections::VecDeque::from(replans);
    let mut out = Supervised {
        last_status: None,
        statuses: Vec::new(),
        executed: Vec::new(),
        records: Vec::new(),
        injector: Injector::default(),
    };
    let clock = ScheduleClock::new(planner_status.start_ns, config.time_scale);
    let mut at_rest_since: Option<f64> = None;
    let mut last_print = Instant::now();
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let sim_status = loop {
        while let Ok(Some(status)) = watch.status.receive() {
            out.last_status = Some(*status);
            out.statuses.push(*status);
            if status.schedule_id != 0 && out.executed.last() != Some(&status.schedule_id) {
                out.executed.push(status.schedule_id);
            }
        }
        observed.update();
        let now_t = clock.schedule_time(monotonic_now_ns());
        if replans.front().is_some_and(|r| now_t >= r.at)
            && let Some(request) = replans.pop_front()
        {
            let positions: Vec<Option<(f64, f64)>> = observed
                .latest_state
                .iter()
                .map(|s| s.map(|s| (s.s, s.s)))
                .collect();
            out.records.push(request_detours(
                fleet,
                &watch.names,
                &request,
                &observed.paths,
                &positions,
            ));
        }
        if config.progress
            && last_print.elapsed() >= Duration::from_millis(if tty { 200 } else { 5000 })
        {
            last_print = Instant::now();
            let line =
                observed.progress_line(now_t, planner_status.makespan, out.last_status.as_ref());
            if tty {
                eprint!("\r{line}   ");
            } else {
                eprintln!("{line}");
            }
        }
        out.injector.fire(config, now_t, procs)?;
        let braked_after_kill = out
            .injector
            .killed
            .is_some_and(|(_, when)| when.elapsed() >= EXECUTOR_KILL_SETTLE);
        at_rest_since = observed
            .at_rest(out.last_status.as_ref())
            .then(|| at_rest_since.unwrap_or(now_t));
        let at_rest_long_enough = config
            .stop_when_settled
            .zip(at_rest_since)
            .is_some_and(|(wait, since)| now_t - since >= wait);
        if braked_after_kill || at_rest_long_enough || config.stop_at.is_some_and(|at| now_t >= at)
        {
            procs.sim.terminate();
            if let Some(solo) = procs.solo.as_mut() {
                solo.terminate();
            }
            procs.executor.terminate();
        }
        // The separate endpoint (if any) must be done too, and restarted first if it is to be.
        let restart_pending = config.kill_endpoint.as_ref().is_some_and(|k| {
            k.restart_after.is_some() && out.injector.endpoint_restarted.is_none()
        });
        // With an endpoint restarted mid-run, every endpoint records until every robot has
        // arrived: the restarted one's robot may well arrive last (a lost robot is planned
        // to go last), and the judge wants every robot recorded over the same span.
        if restarts_endpoint(config)
            && out.injector.endpoint_restarted.is_some()
            && observed.arrived.iter().all(|a| *a)
        {
            procs.sim.terminate();
            if let Some(solo) = procs.solo.as_mut() {
                solo.terminate();
            }
        }
        if let Some(status) = procs.sim.exited()
            && !restart_pending
        {
            // The separate endpoint records until the others end, then ends its trace.
            if let Some(solo) = procs.solo.as_mut() {
                solo.terminate();
            }
            break status;
        }
        if let Some(status) = procs
            .executor
            .exited()
            .filter(|_| out.injector.killed.is_none())
        {
            if !status.success() {
                return Err(procs.executor.failure(format!("exited with {status}")));
            }
            if config.hold.is_some() {
                // The benchmark is over: the robots stop and write their trace.
                procs.sim.terminate();
                if let Some(status) = procs.sim.exited() {
                    break status;
                }
            }
        }
        if out.injector.planner_restart.is_none() && procs.planner.exited().is_some() {
            return Err(procs
                .planner
                .failure("ended while the fleet was running".into()));
        }
        if Instant::now() >= until {
            return Err(FleetRunError::Timeout(config.timeout));
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    if config.progress {
        eprintln!();
    }
    let sim_lines = procs.sim.drain();
    // After a fault, or at the stated end, the endpoints are stopped by hand.
    let stopped = out.injector.killed.is_some()
        || config.stop_at.is_some()
        || config.stop_when_settled.is_some()
        || restarts_endpoint(config);
    if !sim_status.success() && !stopped {
        return Err(procs.sim.failure(format!(
            "exited with {sim_status}: {}",
            sim_lines.join(" | ")
        )));
    }
    Ok(out)
}

/// Builds each robot's detour and asks the planner. `positions` (scenario order) holds each
/// robot's latest reported arc length and the earliest arc length its path may change at
/// (a VDA 5050 vehicle's released base cannot change).
pub(crate) fn request_detours(
    fleet: &Fleet,
    names: &ServiceNames,
    request: &ScheduledReplan,
    paths: &std::collections::HashMap<String, kinofleet_shared::path::Path>,
    positions: &[Option<(f64, f64)>],
) -> ReplanRecord {
    use kinofleet_shared::ipc::replan::DecodedChange;
    let sent_ns = monotonic_now_ns();
    let record = |answer| ReplanRecord {
        requested_at: request.at,
        sent_ns,
        answered_ns: monotonic_now_ns(),
        answer,
    };
    let mut changes = Vec::new();
    for (robot, angle) in &request.robots {
        let Some(i) = fleet.robots.iter().position(|r| &r.body.id == robot) else {
            return record(Err(format!("robot {robot:?} is not in the scenario")));
        };
        let (Some(path), Some((s, earliest))) = (paths.get(robot), positions[i]) else {
            return record(Err(format!("robot {robot:?} has no path or state yet")));
        };
        let Some(spec) = (0..60).find_map(|k| {
            let ahead = 2.5 + 0.5 * k as f64;
            if s + ahead < earliest {
                return None;
            }
            kinofleet_planner::synthetic::detour_path(
                path,
                s,
                ahead,
                &kinofleet_planner::synthetic::DetourShape::for_robot(&fleet.robots[i], *angle),
            )
        }) else {
            return record(Err(format!(
                "robot {robot:?}: no straight stretch ahead to detour along"
            )));
        };
        match serde_json::to_string(&spec) {
            Ok(path_json) => changes.push(DecodedChange {
                robot: robot.clone(),
                path_json,
            }),
            Err(e) => return record(Err(e.to_string())),
        }
    }
    let answer =
        kinofleet_planner::replan::request_replan(names, &changes, Duration::from_secs(10))
            .map_err(|e| e.to_string());
    record(answer)
}
