//! `kinofleet-executor latency`: the executor loop measured the way cyclictest measures a
//! machine. It drives a fleet (a scenario, or a synthetic fleet of 1-64 robots) open loop at a
//! fixed rate with the same loop, executor and iceoryx2 sink as `run`, and reports wake-up
//! jitter and compute time per tick (percentiles to p99.99, the worst ticks and when they
//! happened, overruns, skipped deadlines), beside a reference thread that only sleeps to the
//! same absolute deadlines at the same priority: the machine's floor under the same load.
//!
//! When to use: qualifying a fleet computer, or checking a change to the loop. The fleet moves
//! on an uncoordinated schedule and no robot is driven; it is a load, not a plan.
//!
//! - [`fleet`]: the driven fleet and its plan.
//! - [`load`]: load generators (CPU hogs, busy-polling endpoints), named in the report.
//! - [`reference`]: the reference thread.
//! - [`report`]: the figures, as a table for people and JSON for machines.
//! - [`svg`]: the jitter histogram and jitter over time.

pub mod fleet;
pub mod load;
pub mod reference;
pub mod report;
pub mod svg;

use crate::clock::{Clock, HybridClock};
use crate::executor::{DEFAULT_SETPOINT_HORIZON_NS, Executor};
use crate::gating::GatingConfig;
use crate::plan::ActivePlan;
use crate::realtime::{go_realtime, lock_memory, pin_to_cpu, prefault_stack};
use crate::run::{HANDOVER_SLOTS, Handover, LoopConfig, run};
use crate::sink::{IceoryxSink, LoopService};
use crate::stats::LoopStats;
use kinofleet_shared::ipc::ServiceNames;
use report::{Conditions, LatencyReport};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Which fleet the loop drives.
#[derive(Debug, Clone, PartialEq)]
pub enum FleetSource {
    /// A scenario file's robots and paths.
    Scenario(PathBuf),
    /// `n` robots on line-arc-line paths (1 to 64).
    Synthetic(usize),
}

/// How to measure.
#[derive(Debug, Clone, PartialEq)]
pub struct LatencyOptions {
    /// The fleet.
    pub fleet: FleetSource,
    /// Loop rate, Hz.
    pub rate_hz: f64,
    /// Measured time, s (after a warm-up of [`WARM_UP_S`]).
    pub seconds: f64,
    /// SCHED_FIFO priority of the loop and the reference thread (0: normal scheduler).
    pub priority: u8,
    /// CPU to pin the loop and the reference thread to.
    pub cpu: Option<usize>,
    /// Hybrid wake: sleep until this long before each deadline, then spin, ns (0: sleep).
    pub spin_ns: u64,
    /// Run the reference thread.
    pub reference: bool,
    /// CPU hogs to run beside (busy loops under the normal scheduler).
    pub hogs: usize,
    /// A busy-polling endpoint thread subscribing to every robot's setpoints: measures the
    /// setpoint latency executor to endpoint.
    pub endpoints: bool,
    /// The planner replanning this scenario beside the loop ([`load::Replanning`]).
    pub replanning: Option<PathBuf>,
    /// This many `kinofleet-sim` processes as the robots' endpoints, each measuring the
    /// setpoint latency it sees ([`load::SimEndpoints`]; 0: none).
    pub sim_endpoints: usize,
}

/// Warm-up before the measurement, s: ports are created and the plan taken over in it.
pub const WARM_UP_S: f64 = 0.3;

/// Why a measurement could not run.
#[derive(Debug, thiserror::Error)]
pub enum LatencyError {
    /// The scenario could not be read or is not valid.
    #[error("scenario {path}: {reason}")]
    Scenario {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A synthetic fleet outside 1 to 64 robots.
    #[error("--robots {0}: a synthetic fleet has 1 to 64 robots")]
    FleetSize(usize),
    /// A rate or duration that is not positive, or too many ticks to keep.
    #[error("{0}")]
    Settings(String),
    /// The iceoryx2 services could not be set up.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// A load generator could not be started, or stopped during the run.
    #[error("load: {0}")]
    Load(String),
}

/// Most ticks a measurement keeps in its timeline (an hour at 1 kHz).
pub const MAX_TICKS: u64 = 3_600_000;

/// A measured run: its report, and every tick (for [`svg::render`]).
#[derive(Debug)]
pub struct Measurement {
    /// The figures.
    pub report: LatencyReport,
    /// The loop's statistics with its timeline.
    pub stats: LoopStats,
}

/// Runs the measurement on the calling thread (which becomes the loop thread).
pub fn measure(options: &LatencyOptions) -> Result<Measurement, LatencyError> {
    if !(options.rate_hz > 0.0 && options.seconds > 0.0) {
        return Err(LatencyError::Settings(format!(
            "rate {} Hz and duration {} s must be positive",
            options.rate_hz, options.seconds
        )));
    }
    let period_ns = (1e9 / options.rate_hz).round().max(1.0) as u64;
    let ticks = (options.seconds * options.rate_hz).round() as u64;
    if ticks > MAX_TICKS {
        return Err(LatencyError::Settings(format!(
            "{ticks} ticks: at most {MAX_TICKS} are kept (shorten --seconds or lower --rate)"
        )));
    }
    let (fleet, scenario_json) = fleet::load(&options.fleet, options.seconds + WARM_UP_S)?;
    let prefix = format!("latency-{}", std::process::id());
    let names = ServiceNames::new(&prefix).map_err(|e| LatencyError::Ipc(e.to_string()))?;
    let plan = fleet::plan(&fleet, kinofleet_shared::time::monotonic_now_ns())?;
    let robot_ids: Vec<String> = plan.robots.iter().map(|r| r.id.clone()).collect();
    let mut replanning = options
        .replanning
        .as_deref()
        .map(load::Replanning::start)
        .transpose()
        .map_err(LatencyError::Load)?;
    let sims = (options.sim_endpoints > 0)
        .then(|| {
            load::SimEndpoints::start(&scenario_json, &prefix, &robot_ids, options.sim_endpoints)
        })
        .transpose()
        .map_err(LatencyError::Load)?;
    let memory = lock_memory();
    let stop = &AtomicBool::new(false);
    let endpoint_ready = &AtomicBool::new(!options.endpoints);
    let (names, robot_ids) = (&names, &robot_ids);
    std::thread::scope(|scope| {
        let hogs = load::spawn_hogs(scope, options.hogs, stop);
        let endpoint = options.endpoints.then(|| {
            let endpoint = load::Endpoint {
                names,
                robots: robot_ids,
                ready: endpoint_ready,
                stop,
            };
            load::spawn_endpoint(scope, endpoint)
        });
        // The load is in place before the loop starts (an endpoint subscribing to 64 robots
        // takes a while): the first ticks measure the loop, not the load's set-up.
        while !endpoint_ready.load(Ordering::Acquire)
            && !endpoint.as_ref().is_some_and(|h| h.is_finished())
        {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        let reference = options.reference.then(|| {
            let settings = reference::ReferenceSettings {
                period_ns,
                priority: options.priority,
                cpu: options.cpu,
            };
            scope.spawn(move || reference::run(settings, stop))
        });
        let measured = drive(options, names, plan, period_ns, ticks);
        stop.store(true, Ordering::Release);
        let reference = reference.and_then(|h| h.join().ok());
        let endpoint = endpoint.and_then(|h| h.join().ok()).flatten();
        for hog in hogs {
            let _ = hog.join();
        }
        let (stats, loop_conditions, spun_ns) = measured?;
        // A load that died early would leave a figure under less load than it names.
        if let Some(r) = replanning.as_mut()
            && !r.running()
        {
            return Err(LatencyError::Load(format!(
                "{} stopped before the end of the run",
                r.description
            )));
        }
        let conditions = Conditions {
            memory,
            load: load::describe(
                options.hogs,
                options.endpoints,
                replanning.as_ref(),
                sims.as_ref(),
            ),
            robots: robot_ids.len(),
            ..loop_conditions
        };
        let mut report = LatencyReport::new(conditions, &stats, spun_ns, reference, endpoint);
        report.sims = sims.map(load::SimEndpoints::finish).unwrap_or_default();
        Ok(Measurement { report, stats })
    })
}

/// The loop thread's part: real-time settings, warm-up, the measured run. Returns the
/// statistics, the conditions it ran under and the time it spun, ns.
fn drive(
    options: &LatencyOptions,
    names: &ServiceNames,
    plan: Arc<ActivePlan>,
    period_ns: u64,
    ticks: u64,
) -> Result<(LoopStats, Conditions, u64), LatencyError> {
    let affinity = options
        .cpu
        .map_or_else(|| "not pinned".to_string(), pin_to_cpu);
    let scheduler = go_realtime(options.priority);
    prefault_stack();
    let node = kinofleet_shared::ipc::open_node_of::<LoopService>()
        .map_err(|e| LatencyError::Ipc(e.to_string()))?;
    let rejected = AtomicU64::new(0);
    let mut sink = IceoryxSink::new(&node, names.clone(), &rejected);
    let gating = GatingConfig {
        open_loop: true,
        ..GatingConfig::default()
    };
    let mut executor = Executor::with_config(DEFAULT_SETPOINT_HORIZON_NS, gating);
    let mut incoming = heapless::spsc::Queue::<Arc<ActivePlan>, HANDOVER_SLOTS>::new();
    let mut outgoing = heapless::spsc::Queue::<Arc<ActivePlan>, HANDOVER_SLOTS>::new();
    let (mut tx, rx) = incoming.split();
    let (retired_tx, _retired_rx) = outgoing.split();
    if tx.enqueue(plan).is_err() {
        unreachable!("an empty queue takes a plan");
    }
    let mut handover = Handover {
        incoming: rx,
        retired: retired_tx,
    };
    let clock = HybridClock::new(options.spin_ns);
    let never = AtomicBool::new(false);
    let mut run_for = |ticks: u64, stats: &mut LoopStats| {
        let config = LoopConfig {
            period_ns,
            max_ticks: Some(ticks),
            stop_when_finished: false,
            status_every: 0,
        };
        let (executor, handover, sink) = (&mut executor, &mut handover, &mut sink);
        run(&clock, config, executor, handover, sink, stats, &never);
    };
    // Warm-up: the plan arrives (ports are made) and takes over; its figures are dropped.
    let warm_up_ticks = ((WARM_UP_S * 1e9) as u64 / period_ns).max(1);
    run_for(warm_up_ticks, &mut LoopStats::new());
    let spun_before = clock.spun_ns();
    let mut stats = LoopStats::with_timeline(ticks as usize);
    let started_ns = clock.now_ns();
    run_for(ticks, &mut stats);
    let conditions = Conditions {
        rate_hz: options.rate_hz,
        seconds: options.seconds,
        scheduler,
        affinity,
        spin_ns: options.spin_ns,
        started_ns,
        unsent_setpoints: sink.send_failures,
        ..Conditions::default()
    };
    Ok((stats, conditions, clock.spun_ns() - spun_before))
}
