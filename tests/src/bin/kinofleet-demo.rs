//! `kinofleet-demo`: runs a whole fleet as separate processes (planner, executor, simulated
//! robots) on a scenario, shows live progress and ends with a checked summary.
#![forbid(unsafe_code)]

use clap::Parser;
use kinofleet_tests::fleet_run::{FleetRunConfig, SETTLED_FOR, ScheduledReplan, run_fleet};
use kinofleet_tests::vda_run::{VdaRunConfig, run_vda_fleet};
use kinofleet_tests::vehicle::VehicleModel;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Runs a kinofleet fleet end to end: kinofleet-planner serve, kinofleet-executor run and
/// kinofleet-sim, then verifies the recorded trajectories.
#[derive(Parser)]
#[command(name = "kinofleet-demo", version, about)]
struct Cli {
    /// Scenario file (`shared/FORMATS.md`), e.g. tests/scenarios/cross12.json.
    scenario: PathBuf,
    /// Executor loop rate, Hz.
    #[arg(long, default_value_t = 100.0)]
    rate: f64,
    /// Schedule seconds per real second (2 runs twice as fast as real time).
    #[arg(long, default_value_t = 1.0)]
    time_scale: f64,
    /// Planner tracking-error budget, m.
    #[arg(long, default_value_t = 0.05)]
    tracking_margin: f64,
    /// Simulated robots' velocity time constant, s.
    #[arg(long, default_value_t = VehicleModel::default().lag)]
    lag: f64,
    /// Simulated robots' position gain, 1/s.
    #[arg(long, default_value_t = VehicleModel::default().gain)]
    gain: f64,
    /// Simulated robots' acceleration noise, m/s^2.
    #[arg(long, default_value_t = VehicleModel::default().noise)]
    noise: f64,
    /// Simulated robots sleep between steps instead of spinning (saves a core; the measured
    /// latency then includes up to one simulation step).
    #[arg(long)]
    no_busy_poll: bool,
    /// SCHED_FIFO priority of the executor loop (0: normal scheduler).
    #[arg(long, default_value_t = 50)]
    realtime_priority: u8,
    /// Where to write the recorded trajectories.
    #[arg(long, default_value = "kinofleet-trace.json")]
    trace: PathBuf,
    /// Also write a replay of the run (`kinofleet-planner replay`: one self-contained HTML
    /// page, the real and the setpoint poses moving over the floor) to this file.
    #[arg(long)]
    replay: Option<PathBuf>,
    /// Drive simulated VDA 5050 vehicles (kinofleet-vda-sim) through the VDA 5050 master
    /// control (kinofleet-executor vda5050) over MQTT instead of the iceoryx2 executor.
    #[arg(long)]
    vda5050: bool,
    /// With --vda5050: the fleet's MQTT broker, HOST:PORT (default: the master control
    /// embeds one).
    #[arg(long, requires = "vda5050", value_name = "HOST:PORT")]
    mqtt: Option<String>,
    /// Benchmark mode: keep the executor running this many seconds (robots stay at their
    /// goals once arrived), then report loop jitter and setpoint latency over the whole run.
    #[arg(long)]
    hold_seconds: Option<f64>,
    /// Hot replanning: at schedule time AT, re-route robots with a sideways detour from where
    /// they are (`AT:ROBOT:ANGLE[:ROBOT:ANGLE...]`, angle in rad; repeatable), e.g.
    /// `--replan 8:r03:0.3`.
    #[arg(long = "replan", value_parser = parse_replan)]
    replans: Vec<ScheduledReplan>,
    /// Service prefix (default: unique per run).
    #[arg(long)]
    prefix: Option<String>,
    /// Fault: robot ID stops at schedule time AT for SECONDS (repeatable), e.g.
    /// `--stall r03:18:5`.
    #[arg(long, value_name = "ID:AT:SECONDS")]
    stall: Vec<String>,
    /// Fault: robot ID cannot exceed FACTOR times its v_max (repeatable).
    #[arg(long, value_name = "ID:FACTOR")]
    slow: Vec<String>,
    /// Fault: robot ID stops reporting its state at schedule time AT (repeatable); the run
    /// then ends at --stop-at, or once every robot has arrived, is lost, or is held and
    /// standing for 20 schedule seconds.
    #[arg(long, value_name = "ID:AT")]
    drop: Vec<String>,
    /// Random faults from this seed: one to three stalls of random robots, 1 to 8 s each, in
    /// the first 30 s.
    #[arg(long, value_name = "SEED")]
    random_faults: Option<u64>,
    /// Operator pause at schedule time AT for SECONDS (`kinofleet-executor pause`/`resume`).
    #[arg(long, value_name = "AT:SECONDS", value_parser = parse_pause)]
    pause: Option<(f64, f64)>,
    /// End the run at this schedule time even if not every robot has arrived.
    #[arg(long)]
    stop_at: Option<f64>,
}

/// Writes the replay page of the recorded run.
fn write_replay(
    fleet: &kinofleet_shared::Fleet,
    trace: &kinofleet_shared::document::TraceDoc,
    tracking_margin: f64,
    path: &std::path::Path,
) -> Result<(), String> {
    use kinofleet_planner::replay::{ReplayConfig, from_trace};
    let config = ReplayConfig {
        tracking_margin,
        ..ReplayConfig::default()
    };
    let doc = from_trace(fleet, trace, &config).map_err(|e| format!("replay: {e}"))?;
    std::fs::write(path, doc.html()).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

fn parse_pause(text: &str) -> Result<(f64, f64), String> {
    let bad = || format!("expected AT:SECONDS, got {text:?}");
    let (at, seconds) = text.split_once(':').ok_or_else(bad)?;
    Ok((
        at.parse().map_err(|_| bad())?,
        seconds.parse().map_err(|_| bad())?,
    ))
}

/// `kinofleet-sim` fault arguments for the demo's fault flags; each is checked here so a
/// typo is named before any process starts.
fn sim_faults(cli: &Cli, fleet: &kinofleet_shared::Fleet) -> Result<Vec<String>, String> {
    let mut args = Vec::new();
    for (flag, values) in [
        ("stall", &cli.stall),
        ("slow", &cli.slow),
        ("drop", &cli.drop),
    ] {
        for value in values {
            let fault = kinofleet_tests::sim::SimFault::parse(flag, value)?;
            if !fleet.robots.iter().any(|r| r.body.id == fault.robot()) {
                return Err(format!(
                    "--{flag} {value}: robot {:?} is not in the scenario",
                    fault.robot()
                ));
            }
            args.extend([format!("--{flag}"), value.clone()]);
        }
    }
    if let Some(seed) = cli.random_faults {
        let mut rng = kinofleet_tests::closed_loop::FaultRng::new(seed);
        for _ in 0..1 + rng.below(3) {
            let robot = &fleet.robots[rng.below(fleet.robots.len())].body.id;
            let at = 30.0 * rng.uniform();
            let seconds = 1.0 + 7.0 * rng.uniform();
            args.extend([
                "--stall".to_string(),
                format!("{robot}:{at:.2}:{seconds:.2}"),
            ]);
        }
    }
    Ok(args)
}

fn parse_replan(text: &str) -> Result<ScheduledReplan, String> {
    let parts: Vec<&str> = text.split(':').collect();
    let bad = || format!("expected AT:ROBOT:ANGLE[:ROBOT:ANGLE...], got {text:?}");
    if parts.len() < 3 || parts.len().is_multiple_of(2) {
        return Err(bad());
    }
    let at: f64 = parts[0].parse().map_err(|_| bad())?;
    let robots = parts[1..]
        .chunks(2)
        .map(|c| Ok((c[0].to_string(), c[1].parse::<f64>().map_err(|_| bad())?)))
        .collect::<Result<Vec<_>, String>>()?;
    Ok(ScheduledReplan { at, robots })
}

/// Holds, delays and lost robots from the executor's statuses.
fn print_closed_loop(summary: &kinofleet_tests::fleet_run::FleetRunSummary) {
    let ids: Vec<&str> = summary.robot_ids.iter().map(String::as_str).collect();
    let Some(last) = summary.statuses.iter().rev().find(|s| s.robot_count > 0) else {
        return;
    };
    let n = (last.robot_count as usize).min(ids.len());
    let mut worst_delay = vec![0.0_f32; n];
    for s in &summary.statuses {
        for (w, d) in worst_delay.iter_mut().zip(&s.delay[..n]) {
            *w = w.max(*d);
        }
    }
    let holds: Vec<String> = (0..n)
        .filter(|&i| last.holds[i] > 0)
        .map(|i| format!("{} {}", ids[i], last.holds[i]))
        .collect();
    println!(
        "  gates: {} holds{}",
        last.holds[..n].iter().sum::<u32>(),
        if holds.is_empty() {
            String::new()
        } else {
            format!(" ({})", holds.join(", "))
        }
    );
    let total: f32 = worst_delay.iter().sum();
    let (who, most) = worst_delay
        .iter()
        .enumerate()
        .fold((0, 0.0_f32), |b, (i, d)| if *d > b.1 { (i, *d) } else { b });
    println!(
        "  delay behind the schedule: total {total:.2} s over all robots, most {most:.2} s ({})",
        ids.get(who).copied().unwrap_or("-")
    );
    let lost: Vec<&str> = (0..n)
        .filter(|&i| last.lost_mask >> i & 1 == 1)
        .map(|i| ids[i])
        .collect();
    if !lost.is_empty() {
        println!("  lost at the end (no fresh state): {}", lost.join(", "));
    }
    if let Some(m) = summary.check.makespan() {
        println!(
            "  makespan against the undisturbed plan: {:+.3} s",
            m - summary.planner.makespan
        );
    }
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let mut config = FleetRunConfig::new(&cli.scenario);
    config.rate = cli.rate;
    config.time_scale = cli.time_scale;
    config.tracking_margin = cli.tracking_margin;
    config.model = VehicleModel {
        lag: cli.lag,
        gain: cli.gain,
        noise: cli.noise,
        seed: 1,
    };
    config.busy_poll = !cli.no_busy_poll;
    config.realtime_priority = cli.realtime_priority;
    config.trace = cli.trace.clone();
    config.progress = true;
    config.timeout = Duration::from_secs(900);
    config.hold = cli.hold_seconds.map(Duration::from_secs_f64);
    config.replans = cli.replans.clone();
    if let Some(p) = &cli.prefix {
        config.prefix = p.clone();
    }
    let fleet = match kinofleet_shared::Fleet::load(&cli.scenario) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    config.sim_faults = match sim_faults(&cli, &fleet) {
        Ok(args) => args,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if !config.sim_faults.is_empty() {
        eprintln!("faults: {}", config.sim_faults.join(" "));
    }
    config.pause = cli.pause;
    // A robot that stops reporting holds the robots ordered after it for good: end the run.
    config.stop_at = cli.stop_at;
    if !cli.drop.is_empty() {
        config.stop_when_settled = Some(SETTLED_FOR);
    }
    if cli.vda5050 {
        return run_vda(config, cli.mqtt.clone(), &fleet, cli.replay.as_deref());
    }
    let summary = match run_fleet(&config) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let p = &summary.planner;
    let achieved = summary.check.makespan();
    println!(
        "fleet {} ({} robots)",
        summary.trace.scenario, p.robot_count
    );
    println!(
        "  makespan planned   {:.3} s (proven lower bound {:.3} s, tracking margin {} m)",
        p.makespan, p.lower_bound, config.tracking_margin
    );
    match achieved {
        Some(m) => println!(
            "  makespan achieved  {m:.3} s (last robot within {} m of its goal)",
            kinofleet_planner::check::trace::DEFAULT_ARRIVAL_TOLERANCE
        ),
        None => println!("  makespan achieved  - (a robot did not arrive)"),
    }
    print_closed_loop(&summary);
    println!(
        "  worst tracking error {:.1} mm (robot {})",
        summary.check.worst_error.1 * 1e3,
        summary.check.worst_error.0
    );
    let e = &summary.executor;
    if let Some(s) = e.status {
        println!(
            "  executor loop at {:.0} Hz (measured {:.1} Hz): jitter p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us",
            config.rate,
            e.measured_rate,
            us(s.jitter_ns[0]),
            us(s.jitter_ns[1]),
            us(s.jitter_ns[2]),
            us(s.jitter_ns[3])
        );
        println!(
            "  compute per tick p50 {:.1} us, p99 {:.1} us; overruns {}, skipped deadlines {}",
            us(s.compute_ns[0]),
            us(s.compute_ns[1]),
            e.overruns,
            e.skipped
        );
    }
    if let Some(l) = summary.trace.setpoint_latency_ns {
        println!(
            "  setpoint latency (publish to receive{}) p50 {:.2} us, p99 {:.2} us, p99.9 {:.2} us, max {:.2} us over {} setpoints",
            if config.busy_poll {
                ", busy polling"
            } else {
                ", polled each 1 ms step"
            },
            us(l.p50),
            us(l.p99),
            us(l.p999),
            us(l.max),
            l.count
        );
    }
    // Request to take-over: the first setpoint from the new schedule leaving the executor.
    let mut takeover_ms = Vec::new();
    for r in &summary.replans {
        match &r.answer {
            Ok(a) if a.outcome == kinofleet_shared::ipc::replan::REPLAN_ACCEPTED => {
                let due_ms = (a.switch_ns as f64 - r.sent_ns as f64) / 1e6;
                let taken = summary
                    .trace
                    .takeovers
                    .iter()
                    .find(|t| t.schedule_id == a.schedule_id)
                    .map(|t| (t.first_setpoint_ns as f64 - r.sent_ns as f64) / 1e6);
                let when = match taken {
                    Some(ms) => {
                        takeover_ms.push(ms);
                        format!(
                            "took over {ms:.1} ms after the request (switch due at {due_ms:.1} ms)"
                        )
                    }
                    None => {
                        format!("superseded before it took over (switch was due at {due_ms:.1} ms)")
                    }
                };
                println!(
                    "  replan at t = {:.1} s: {when}; {}",
                    r.requested_at,
                    kinofleet_planner::replan::describe_answer(a)
                );
            }
            Ok(a) => println!(
                "  replan at t = {:.1} s: {}",
                r.requested_at,
                kinofleet_planner::replan::describe_answer(a)
            ),
            Err(e) => println!("  replan at t = {:.1} s: no answer: {e}", r.requested_at),
        }
    }
    if !takeover_ms.is_empty() {
        takeover_ms.sort_by(f64::total_cmp);
        let q = |p: f64| takeover_ms[((takeover_ms.len() - 1) as f64 * p).round() as usize];
        println!(
            "  replans: {} of {} requests took over; request to first setpoint of the new schedule p50 {:.1} ms, p90 {:.1} ms, max {:.1} ms",
            takeover_ms.len(),
            summary.replans.len(),
            q(0.5),
            q(0.9),
            q(1.0)
        );
    }
    println!(
        "  trace: {} (wall time {:.1} s)",
        cli.trace.display(),
        summary.wall.as_secs_f64()
    );
    if let Some(path) = &cli.replay {
        if let Err(e) = write_replay(&fleet, &summary.trace, config.tracking_margin, path) {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
        println!("  replay: {}", path.display());
    }
    if summary.check.is_valid() {
        println!(
            "  check-trace: valid, no overlap of real footprints in {} samples every 1 ms",
            summary.check.steps
        );
        ExitCode::SUCCESS
    } else {
        println!("  check-trace: INVALID");
        for v in &summary.check.violations {
            println!("    {v}");
        }
        ExitCode::FAILURE
    }
}

/// `--vda5050`: the fleet through VDA 5050 over MQTT, and its summary.
fn run_vda(
    run: FleetRunConfig,
    broker: Option<String>,
    fleet: &kinofleet_shared::Fleet,
    replay: Option<&std::path::Path>,
) -> ExitCode {
    let config = VdaRunConfig {
        broker,
        ..VdaRunConfig::new(run)
    };
    eprintln!(
        "running {} through VDA 5050 ...",
        config.fleet.scenario.display()
    );
    let summary = match run_vda_fleet(&config) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let p = &summary.planner;
    println!(
        "fleet {} ({} VDA 5050 vehicles)",
        summary.trace.scenario, p.robot_count
    );
    println!(
        "  makespan planned   {:.3} s (proven lower bound {:.3} s)",
        p.makespan, p.lower_bound
    );
    match summary.check.makespan() {
        Some(m) => println!("  makespan achieved  {m:.3} s"),
        None => println!("  makespan achieved  - (a vehicle did not arrive)"),
    }
    let mut latencies = summary.update_latencies_ns();
    latencies.sort_unstable();
    let pct = |q: f64| {
        latencies
            .get(((latencies.len().max(1) - 1) as f64 * q).round() as usize)
            .map_or(f64::NAN, |ns| *ns as f64 / 1e6)
    };
    println!(
        "  MQTT: {} messages, {:.0}/s at the broker; order update to the vehicle's state p50 {:.1} ms, p99 {:.1} ms ({} updates)",
        summary.messages.len(),
        summary.messages_per_second(),
        pct(0.5),
        pct(0.99),
        latencies.len()
    );
    println!("  master control: {}", summary.bridge_report);
    println!("  trace: {}", config.fleet.trace.display());
    if let Some(path) = replay {
        if let Err(e) = write_replay(fleet, &summary.trace, config.fleet.tracking_margin, path) {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
        println!("  replay: {}", path.display());
    }
    if summary.check.is_valid() {
        println!("  check-trace: valid");
        ExitCode::SUCCESS
    } else {
        println!("  check-trace: INVALID: {:?}", summary.check.violations);
        ExitCode::FAILURE
    }
}
