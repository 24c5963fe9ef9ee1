//! `kinofleet-executor run`: receives schedules over iceoryx2 and publishes every robot's
//! setpoint at a fixed rate, gated on the robots' reported states; `pause` and `resume`
//! command a running executor; `vda5050` is the master control of vehicles that speak VDA
//! 5050, and `broker` the MQTT broker it embeds.
#![forbid(unsafe_code)]

use clap::{Parser, Subcommand};
use iceoryx2::prelude::*;
use kinofleet_executor::clock::MonotonicClock;
use kinofleet_executor::executor::{DEFAULT_SETPOINT_HORIZON_NS, Executor};
use kinofleet_executor::gating::{DEFAULT_LEAD_LIMIT, DEFAULT_STATE_TIMEOUT_NS, GatingConfig};
use kinofleet_executor::latency::{self, FleetSource, LatencyOptions};
use kinofleet_executor::plan::ActivePlan;
use kinofleet_executor::realtime::{go_realtime, lock_memory, prefault_stack};
use kinofleet_executor::receiver::{ReceiverShared, receive};
use kinofleet_executor::run::{HANDOVER_SLOTS, Handover, LoopConfig, run};
use kinofleet_executor::sink::{IceoryxSink, LoopService, PortPreparer};
use kinofleet_executor::stats::{LoopStats, Percentiles};
use kinofleet_executor::vda5050::bridge::{BridgeSettings, BrokerChoice, run_bridge};
use kinofleet_executor::vda5050::master::MasterConfig;
use kinofleet_executor::vda5050::mqtt::EmbeddedBroker;
use kinofleet_shared::cli::positive;
use kinofleet_shared::ipc::services::executor_command_service;
use kinofleet_shared::ipc::{
    COMMAND_PAUSE, COMMAND_RESUME, EXECUTOR_PAUSED, ExecutorCommandMsg, MESSAGE_VERSION,
    ServiceNames,
};
use std::io::Write as _;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// kinofleet executor: drives the fleet through its schedule in real time.
#[derive(Parser)]
#[command(name = "kinofleet-executor", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Waits for schedules and publishes setpoints until interrupted (or done).
    Run {
        /// Loop rate, Hz.
        #[arg(long, default_value_t = 100.0, value_parser = positive)]
        rate: f64,
        /// Service prefix (fleets and tests side by side use different prefixes).
        #[arg(long, default_value = "default")]
        prefix: String,
        /// Schedule seconds per real second (tests run faster than real time).
        #[arg(long, default_value_t = 1.0, value_parser = positive)]
        time_scale: f64,
        /// Exit once the running schedule has finished and none is pending.
        #[arg(long)]
        exit_when_done: bool,
        /// Exit after this many ticks.
        #[arg(long)]
        ticks: Option<u64>,
        /// How long an endpoint may extrapolate a setpoint past its tick, ms: one that hears
        /// nothing newer brakes to a stop (the endpoint watchdog).
        #[arg(long, default_value_t = DEFAULT_SETPOINT_HORIZON_NS as f64 / 1e6, value_parser = positive)]
        setpoint_horizon_ms: f64,
        /// SCHED_FIFO priority of the loop thread, 1 to 99 (0: keep the normal scheduler).
        #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u8).range(0..=99))]
        realtime_priority: u8,
        /// A robot whose newest state is older than this, ms, is lost: its command brakes
        /// and holds, and the robots ordered after it wait at their gates.
        #[arg(long, default_value_t = DEFAULT_STATE_TIMEOUT_NS as f64 / 1e6, value_parser = positive)]
        state_timeout_ms: f64,
        /// Farthest a robot's command may run ahead of its measured position, m (keep it
        /// below the planner's --tracking-margin).
        #[arg(long, default_value_t = DEFAULT_LEAD_LIMIT, value_parser = positive)]
        lead_limit: f64,
        /// Run without robot states, taking every command as reached (benchmarks and latency
        /// measurement without endpoints only; never on a real fleet).
        #[arg(long)]
        open_loop: bool,
    },
    /// Measures the loop as cyclictest measures a machine: drives a fleet open loop (no robot
    /// moves) with the same loop and iceoryx2 publishing as `run`, beside a reference thread.
    Latency {
        /// Drive this scenario's robots (on their uncoordinated schedule).
        #[arg(long, conflicts_with = "robots")]
        scenario: Option<std::path::PathBuf>,
        /// Or a synthetic fleet of this many robots (1 to 64).
        #[arg(long, default_value_t = 12)]
        robots: usize,
        /// Loop rate, Hz.
        #[arg(long, default_value_t = 1000.0, value_parser = positive)]
        rate: f64,
        /// Measured time, s.
        #[arg(long, default_value_t = 20.0, value_parser = positive)]
        seconds: f64,
        /// SCHED_FIFO priority of the loop and the reference thread (0: normal scheduler).
        #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(u8).range(0..=99))]
        priority: u8,
        /// Pin the loop and the reference thread to this CPU.
        #[arg(long)]
        cpu: Option<usize>,
        /// Hybrid wake: sleep until this long before each deadline, then spin, us.
        #[arg(long, default_value_t = 0.0)]
        spin_us: f64,
        /// Skip the reference thread.
        #[arg(long)]
        no_reference: bool,
        /// Start this many CPU hogs beside the loop (busy loops, normal scheduler).
        #[arg(long, default_value_t = 0)]
        hogs: usize,
        /// Start a busy-polling endpoint subscribed to every robot (setpoint latency).
        #[arg(long)]
        endpoints: bool,
        /// Run the planner replanning this scenario beside the loop (`kinofleet-planner
        /// bench-replan`, found beside this executable or at $KINOFLEET_PLANNER).
        #[arg(long, value_name = "SCENARIO")]
        replanning: Option<std::path::PathBuf>,
        /// Run this many `kinofleet-sim` processes as the robots' endpoints (busy-polling;
        /// each reports the setpoint latency it saw; found beside this executable or at
        /// $KINOFLEET_SIM).
        #[arg(long, default_value_t = 0)]
        sim_endpoints: usize,
        /// Write the report as JSON here.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
        /// Write the histogram and jitter over time as SVG here.
        #[arg(long)]
        svg: Option<std::path::PathBuf>,
    },
    /// The VDA 5050 master control: drives vehicles that speak VDA 5050 through the
    /// planner's schedules, over MQTT (an embedded broker unless --mqtt is given).
    Vda5050 {
        /// Service prefix (the planner's).
        #[arg(long, default_value = "default")]
        prefix: String,
        /// Use the fleet's MQTT broker at HOST:PORT instead of starting one.
        #[arg(long, value_name = "HOST:PORT", conflicts_with = "listen")]
        mqtt: Option<String>,
        /// Where the embedded broker listens (port 0: any free port, printed on stdout).
        #[arg(long, default_value = "127.0.0.1:1883", value_name = "HOST:PORT")]
        listen: String,
        /// The vehicles' manufacturer (topic level); their serial numbers are robot ids.
        #[arg(long, default_value = "kinofleet")]
        manufacturer: String,
        /// The map id of every node position.
        #[arg(long, default_value = "floor")]
        map_id: String,
        /// How far from a node a vehicle may be and still count as on it, m (keep it at the
        /// planner's --tracking-margin).
        #[arg(long, default_value_t = 0.05, value_parser = positive)]
        allowed_deviation: f64,
        /// A vehicle silent this long is lost, ms: the vehicles ordered after it wait.
        #[arg(long, default_value_t = 2000.0, value_parser = positive)]
        state_timeout_ms: f64,
        /// Nodes between the stop lines at most this far apart, m.
        #[arg(long, default_value_t = kinofleet_executor::vda5050::master::DEFAULT_NODE_SPACING, value_parser = positive)]
        node_spacing: f64,
        /// A base reaches no further than the vehicle's braking distance plus what it drives
        /// at top speed in this many seconds (and its minOrderInterval) plus a node spacing.
        #[arg(long, default_value_t = kinofleet_executor::vda5050::master::DEFAULT_BASE_LOOKAHEAD_S, value_parser = positive)]
        base_lookahead_s: f64,
        /// Release every base to the next stop line whose gate has not released (no
        /// lookahead): fewer order updates, but a route can change only after it.
        #[arg(long)]
        long_bases: bool,
        /// Schedule seconds per real second (the planner's; moving obstacles' gates run on it).
        #[arg(long, default_value_t = 1.0, value_parser = positive)]
        time_scale: f64,
        /// Exit once every vehicle stands at its goal.
        #[arg(long)]
        exit_when_done: bool,
    },
    /// Runs an MQTT broker (the one `vda5050` embeds) until interrupted.
    Broker {
        /// Where it listens.
        #[arg(long, default_value = "127.0.0.1:1883", value_name = "HOST:PORT")]
        listen: String,
    },
    /// Pauses the fleet: every robot brakes within its limits and holds.
    Pause {
        /// Service prefix of the fleet.
        #[arg(long, default_value = "default")]
        prefix: String,
    },
    /// Resumes a paused fleet on the same schedule, without a jump.
    Resume {
        /// Service prefix of the fleet.
        #[arg(long, default_value = "default")]
        prefix: String,
    },
}

fn line(name: &str, p: Percentiles) -> String {
    let us = |ns: u64| ns as f64 / 1e3;
    format!(
        "{name} p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us ({} ticks)",
        us(p.p50),
        us(p.p99),
        us(p.p999),
        us(p.max),
        p.count
    )
}

fn main() -> ExitCode {
    // iceoryx2 warns that it runs with its default configuration; keep that out of the
    // operator's log unless asked for (IOX2_LOG_LEVEL=Warn).
    set_log_level_from_env_or(LogLevel::Error);
    match Cli::parse().command {
        Command::Run {
            rate,
            prefix,
            time_scale,
            exit_when_done,
            ticks,
            setpoint_horizon_ms,
            realtime_priority,
            state_timeout_ms,
            lead_limit,
            open_loop,
        } => {
            let settings = RunSettings {
                rate,
                time_scale,
                exit_when_done,
                ticks,
                horizon_ns: (setpoint_horizon_ms * 1e6).round() as u64,
                realtime_priority,
                gating: GatingConfig {
                    state_timeout_ns: (state_timeout_ms * 1e6).round() as u64,
                    lead_limit,
                    open_loop,
                },
            };
            run_executor(&prefix, &settings)
        }
        Command::Vda5050 {
            prefix,
            mqtt,
            listen,
            manufacturer,
            map_id,
            allowed_deviation,
            state_timeout_ms,
            node_spacing,
            base_lookahead_s,
            long_bases,
            time_scale,
            exit_when_done,
        } => {
            let settings = BridgeSettings {
                prefix,
                broker: mqtt.map_or(BrokerChoice::Embedded(listen), BrokerChoice::External),
                master: MasterConfig {
                    map_id,
                    allowed_deviation,
                    state_timeout_ns: (state_timeout_ms * 1e6).round() as u64,
                    node_spacing,
                    base_lookahead_s: (!long_bases).then_some(base_lookahead_s),
                    ..MasterConfig::new(&manufacturer)
                },
                time_scale,
                exit_when_done,
            };
            run_vda5050(&settings)
        }
        Command::Broker { listen } => match EmbeddedBroker::start(&listen) {
            Ok(broker) => {
                println!("ready: MQTT broker {}", broker.addr);
                let _ = std::io::stdout().flush();
                loop {
                    std::thread::park();
                }
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(2)
            }
        },
        Command::Latency {
            scenario,
            robots,
            rate,
            seconds,
            priority,
            cpu,
            spin_us,
            no_reference,
            hogs,
            endpoints,
            replanning,
            sim_endpoints,
            json,
            svg,
        } => {
            let options = LatencyOptions {
                fleet: scenario.map_or(FleetSource::Synthetic(robots), FleetSource::Scenario),
                rate_hz: rate,
                seconds,
                priority,
                cpu,
                spin_ns: (spin_us.max(0.0) * 1e3).round() as u64,
                reference: !no_reference,
                hogs,
                endpoints,
                replanning,
                sim_endpoints,
            };
            run_latency(&options, json.as_deref(), svg.as_deref())
        }
        Command::Pause { prefix } => run_command(&prefix, COMMAND_PAUSE),
        Command::Resume { prefix } => run_command(&prefix, COMMAND_RESUME),
    }
}

/// `latency`: measures, prints the table, writes the JSON and SVG when asked.
fn run_latency(
    options: &LatencyOptions,
    json: Option<&std::path::Path>,
    svg: Option<&std::path::Path>,
) -> ExitCode {
    let measured = match latency::measure(options) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    println!("{}", measured.report.table());
    let outputs = [
        json.map(|p| (p, measured.report.json().to_string() + "\n")),
        svg.map(|p| (p, latency::svg::render(&measured.stats, &measured.report))),
    ];
    for (path, text) in outputs.into_iter().flatten() {
        if let Err(e) = std::fs::write(path, text) {
            eprintln!("error: cannot write {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}

/// How `run` was asked to run.
struct RunSettings {
    rate: f64,
    time_scale: f64,
    exit_when_done: bool,
    ticks: Option<u64>,
    horizon_ns: u64,
    realtime_priority: u8,
    gating: GatingConfig,
}

/// `pause` / `resume`: sends the command to the running executor and waits for its answer.
fn run_command(prefix: &str, command: u32) -> ExitCode {
    match send_command(prefix, command) {
        Ok(flags) => {
            let state = if flags & EXECUTOR_PAUSED != 0 {
                "paused"
            } else {
                "running"
            };
            println!("fleet {prefix}: {state}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// How long `pause` / `resume` wait for the executor's answer.
const COMMAND_TIMEOUT: Duration = Duration::from_secs(2);

fn send_command(prefix: &str, command: u32) -> Result<u64, String> {
    let names = ServiceNames::new(prefix).map_err(|e| e.to_string())?;
    let node = kinofleet_shared::ipc::open_node().map_err(|e| e.to_string())?;
    let service = executor_command_service(&node, &names).map_err(|e| e.to_string())?;
    if service.dynamic_config().number_of_servers() == 0 {
        return Err(format!("no executor is running under prefix {prefix:?}"));
    }
    let client = service
        .client_builder()
        .create()
        .map_err(|e| format!("cannot create the command client: {e}"))?;
    let pending = client
        .send_copy(ExecutorCommandMsg {
            version: MESSAGE_VERSION,
            command,
        })
        .map_err(|e| format!("cannot send the command: {e}"))?;
    let began = std::time::Instant::now();
    while began.elapsed() < COMMAND_TIMEOUT {
        if let Ok(Some(answer)) = pending.receive() {
            return Ok(*answer);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    Err(format!(
        "the executor under prefix {prefix:?} did not answer within {COMMAND_TIMEOUT:?}"
    ))
}

/// `run`: the receiver thread, the loop, and the closing figures.
fn run_vda5050(settings: &BridgeSettings) -> ExitCode {
    match run_bridge(settings) {
        Ok(report) => {
            let c = report.counters;
            println!(
                "vda5050: {} orders, {} updates, {} resent, {} instant actions; {} orders cancelled for faults, {} vehicles restarted, {} new orders after them; {} replans taken over, {} refused; {} states taken, {} rejected, {} foreign; {} published, {} received{}",
                c.orders,
                c.updates,
                c.resent,
                c.instant_actions,
                c.cancels,
                c.restarts,
                c.reorders,
                c.takeovers,
                c.refused_takeovers,
                c.states,
                c.rejected_states,
                c.foreign,
                report.published,
                report.received,
                if report.finished {
                    "; every vehicle arrived"
                } else {
                    ""
                }
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn run_executor(prefix: &str, settings: &RunSettings) -> ExitCode {
    let &RunSettings {
        rate,
        time_scale,
        exit_when_done,
        ticks,
        horizon_ns,
        realtime_priority,
        gating,
    } = settings;
    let names = match ServiceNames::new(prefix) {
        Ok(n) => n,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    eprintln!("kinofleet-executor: {}", lock_memory());
    let mut incoming = heapless::spsc::Queue::<Arc<ActivePlan>, HANDOVER_SLOTS>::new();
    let mut outgoing = heapless::spsc::Queue::<Arc<ActivePlan>, HANDOVER_SLOTS>::new();
    let (tx, rx) = incoming.split();
    let (retired_tx, retired_rx) = outgoing.split();
    let flags = ReceiverShared::default();
    let node = match kinofleet_shared::ipc::open_node_of::<LoopService>() {
        Ok(n) => n,
        Err(e) => {
            eprintln!("error: cannot create the executor node: {e}");
            return ExitCode::FAILURE;
        }
    };
    let (mut preparer, prepared) = PortPreparer::new(&node, names.clone());
    let outcome: Result<(), String> = std::thread::scope(|scope| {
        let receiver = scope.spawn(|| {
            let prepare = |plan: &ActivePlan| preparer.prepare(plan);
            receive(&names, time_scale, tx, retired_rx, &flags, prepare)
        });
        while !flags.ready.load(Ordering::Acquire) && !receiver.is_finished() {
            std::thread::sleep(Duration::from_millis(1));
        }
        eprintln!(
            "kinofleet-executor: the loop thread runs {}",
            go_realtime(realtime_priority)
        );
        prefault_stack();
        println!("ready: prefix {prefix}, {rate} Hz");
        let _ = std::io::stdout().flush();
        let mut sink =
            IceoryxSink::new(&node, names.clone(), &flags.rejected).with_prepared(prepared);
        let mut stats = LoopStats::new();
        let mut executor = Executor::with_config(horizon_ns, gating);
        let mut handover = Handover {
            incoming: rx,
            retired: retired_tx,
        };
        let config = LoopConfig {
            period_ns: (1e9 / rate).round() as u64,
            max_ticks: ticks,
            stop_when_finished: exit_when_done,
            status_every: ((rate / 10.0).round() as u64).max(1),
        };
        run(
            &MonotonicClock,
            config,
            &mut executor,
            &mut handover,
            &mut sink,
            &mut stats,
            &flags.terminate,
        );
        flags.stop.store(true, Ordering::Release);
        let received = receiver
            .join()
            .map_err(|_| "the receiver thread panicked".to_string())?;
        received.map_err(|e| e.to_string())?;
        println!("{}", line("loop jitter", stats.jitter()));
        println!("{}", line("compute per tick", stats.compute()));
        println!(
            "overruns {}, skipped deadlines {}, rejected schedules {}, unsent setpoints {}",
            stats.overruns,
            stats.skipped,
            flags.rejected.load(Ordering::Relaxed),
            sink.send_failures
        );
        Ok(())
    });
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
