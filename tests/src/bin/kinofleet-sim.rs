//! `kinofleet-sim`: simulated robot endpoints. Each robot subscribes to its setpoints, tracks
//! them with a lagging, noisy vehicle model, publishes its state, and the run is recorded as a
//! trace for `kinofleet-planner check-trace`.
#![forbid(unsafe_code)]

use clap::Parser;
use kinofleet_shared::Fleet;
use kinofleet_shared::cli::{non_negative, positive};
use kinofleet_shared::document::TraceDoc;
use kinofleet_shared::ipc::ServiceNames;
use kinofleet_tests::sim::{SimConfig, SimFault, resume_points, run_sim};
use kinofleet_tests::vehicle::VehicleModel;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Simulated robot endpoints for a kinofleet fleet.
#[derive(Parser)]
#[command(name = "kinofleet-sim", version, about)]
struct Cli {
    /// Scenario file (for the robots' ids and footprints; paths come with the schedule).
    scenario: PathBuf,
    /// Service prefix (must match the executor's).
    #[arg(long, default_value = "default")]
    prefix: String,
    /// Robots to simulate, comma-separated (default: every robot of the scenario).
    #[arg(long, value_delimiter = ',')]
    robots: Vec<String>,
    /// Schedule seconds per real second (the executor's --time-scale).
    #[arg(long, default_value_t = 1.0, value_parser = positive)]
    time_scale: f64,
    /// Velocity response time constant, s.
    #[arg(long, default_value_t = VehicleModel::default().lag, value_parser = non_negative)]
    lag: f64,
    /// Position feedback gain, 1/s.
    #[arg(long, default_value_t = VehicleModel::default().gain, value_parser = non_negative)]
    gain: f64,
    /// Standard deviation of the random acceleration disturbance, m/s^2.
    #[arg(long, default_value_t = VehicleModel::default().noise, value_parser = non_negative)]
    noise: f64,
    /// Seed of the disturbance.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulation step, real milliseconds.
    #[arg(long, default_value_t = 1.0, value_parser = positive)]
    step_ms: f64,
    /// Schedule seconds between recorded samples.
    #[arg(long, default_value_t = 0.005, value_parser = positive)]
    record_step: f64,
    /// Spin between steps so setpoints are received at once (measures transport latency;
    /// costs a core).
    #[arg(long)]
    busy_poll: bool,
    /// Exit once every robot has arrived.
    #[arg(long)]
    exit_when_arrived: bool,
    /// Give up after this many real seconds.
    #[arg(long, value_parser = positive)]
    timeout: Option<f64>,
    /// Stream the recorded trace (kinofleet-trace/3, JSON Lines) here as it is recorded: a
    /// killed endpoint leaves a readable trace up to its death.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Fault: robot ID brakes with its braking limit at schedule time AT and stands for
    /// SECONDS, ignoring its setpoints (repeatable).
    #[arg(long, value_name = "ID:AT:SECONDS", value_parser = |v: &str| SimFault::parse("stall", v))]
    stall: Vec<SimFault>,
    /// Fault: robot ID cannot exceed FACTOR times its v_max (repeatable).
    #[arg(long, value_name = "ID:FACTOR", value_parser = |v: &str| SimFault::parse("slow", v))]
    slow: Vec<SimFault>,
    /// Fault: robot ID stops publishing its state at schedule time AT and keeps driving
    /// (repeatable).
    #[arg(long, value_name = "ID:AT", value_parser = |v: &str| SimFault::parse("drop", v))]
    drop: Vec<SimFault>,
    /// Restart of a killed endpoint: start each robot where the trace the dead endpoint
    /// streamed last saw it (plus its braking distance), not at its path's start.
    #[arg(long, value_name = "TRACE")]
    resume_from: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let fail = |e: &dyn std::fmt::Display| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    };
    let names = match ServiceNames::new(&cli.prefix) {
        Ok(n) => n,
        Err(e) => return fail(&e),
    };
    let fleet = match Fleet::load(&cli.scenario) {
        Ok(f) => f,
        Err(e) => return fail(&e),
    };
    let resume = match &cli.resume_from {
        Some(path) => match std::fs::read_to_string(path)
            .map_err(|e| e.to_string())
            .and_then(|text| TraceDoc::parse(&text).map_err(|e| e.to_string()))
        {
            Ok(trace) => resume_points(&trace, &fleet),
            Err(e) => return fail(&format!("--resume-from {}: {e}", path.display())),
        },
        None => Vec::new(),
    };
    let config = SimConfig {
        resume,
        names,
        robots: cli.robots,
        time_scale: cli.time_scale,
        model: VehicleModel {
            lag: cli.lag,
            gain: cli.gain,
            noise: cli.noise,
            seed: cli.seed,
        },
        step_ns: (cli.step_ms * 1e6).round().max(1.0) as u64,
        record_step: cli.record_step,
        busy_poll: cli.busy_poll,
        exit_when_arrived: cli.exit_when_arrived,
        timeout: cli.timeout.map(Duration::from_secs_f64),
        arrival_tolerance: 0.01,
        trace: cli.trace.clone(),
        faults: cli
            .stall
            .iter()
            .chain(&cli.slow)
            .chain(&cli.drop)
            .cloned()
            .collect(),
    };
    println!("ready: {} robots", fleet.robots.len());
    let outcome = match run_sim(&fleet, &config) {
        Ok(o) => o,
        Err(e) => return fail(&e),
    };
    if let Some(l) = &outcome.trace.setpoint_latency_ns {
        println!(
            "setpoint latency p50 {:.2} us, p99 {:.2} us, p99.9 {:.2} us, max {:.2} us ({} setpoints{})",
            l.p50 as f64 / 1e3,
            l.p99 as f64 / 1e3,
            l.p999 as f64 / 1e3,
            l.max as f64 / 1e3,
            l.count,
            if cli.busy_poll {
                ", busy polling"
            } else {
                ", polled each step"
            }
        );
    }
    println!(
        "received {} setpoints, rejected {}, lost {}; watchdog stops {}",
        outcome.received, outcome.rejected, outcome.lost, outcome.watchdog_stops
    );
    if outcome.not_arrived.is_empty() {
        println!("all {} robots arrived", outcome.trace.robots.len());
        ExitCode::SUCCESS
    } else {
        println!(
            "not arrived{}: {}",
            if outcome.timed_out { " (timeout)" } else { "" },
            outcome.not_arrived.join(", ")
        );
        if config.exit_when_arrived {
            ExitCode::FAILURE
        } else {
            ExitCode::SUCCESS
        }
    }
}
