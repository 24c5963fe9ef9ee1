//! `kinofleet-faults`: closed-loop execution in simulated time (the executor library driving
//! simulated vehicles, judged independently; see `kinofleet_tests::closed_loop`).
//!
//! - `kinofleet-faults figures`: makespan lost to one 5 s stall mid-path in cross12 and
//!   radial12 with gating and time warp, against stopping the whole fleet for those 5 s, and
//!   the latency from a gate's release to its robot moving again.
//! - `kinofleet-faults random --runs N --seed S`: N randomized fault runs over the bundled
//!   scenarios; prints throughput and stops at the first run a judge rejects, with its seed.
#![forbid(unsafe_code)]

use clap::{Parser, Subcommand};
use kinofleet_tests::closed_loop::{
    FAULT_SCENARIOS, Fault, Outcome, RunConfig, prepare_bundled, randomized_run, run,
};
use std::process::ExitCode;
use std::time::Instant;

/// Closed-loop execution with faults, in simulated time.
#[derive(Parser)]
#[command(name = "kinofleet-faults", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The stall-against-pause figures and the release latency.
    Figures,
    /// Randomized fault runs over the bundled scenarios.
    Random {
        /// Number of runs.
        #[arg(long, default_value_t = 1000)]
        runs: u64,
        /// First seed (run k uses seed + k).
        #[arg(long, default_value_t = 0x9E37_79B9)]
        seed: u64,
    },
}

fn makespan(outcome: &Outcome) -> Result<f64, String> {
    if !outcome.clean() {
        return Err(format!(
            "judged unclean: contacts {:?}, breaches {:?}, stranded {:?}",
            outcome.contacts,
            outcome.breaches.first(),
            outcome.stranded
        ));
    }
    outcome
        .makespan()
        .ok_or_else(|| "a robot did not arrive".into())
}

fn figures() -> Result<(), String> {
    println!(
        "scenario  | plan s | gated s | stall 5 s gated s (lost) | stall + fleet stopped 5 s s (lost) | releases | release to moving, ticks max"
    );
    for (name, robot) in [("cross12", "r03"), ("radial12", "r03")] {
        let p = prepare_bundled(name)?;
        let i = p
            .plan
            .robots
            .iter()
            .position(|r| r.id == robot)
            .ok_or_else(|| format!("{name} has no {robot}"))?;
        let track = &p.plan.robots[i];
        let mid = track.profile.time_reaching(track.path.length() / 2.0);
        let stall = Fault::Stall {
            robot: i,
            at: mid,
            seconds: 5.0,
        };
        let pause = Fault::Pause {
            at: mid,
            seconds: 5.0,
        };
        let with = |faults: Vec<Fault>| {
            run(
                &p,
                &RunConfig {
                    faults,
                    ..RunConfig::default()
                },
            )
        };
        let base = with(Vec::new());
        let stalled = with(vec![stall]);
        let stopped = with(vec![stall, pause]);
        let (m0, m1, m2) = (makespan(&base)?, makespan(&stalled)?, makespan(&stopped)?);
        let latencies: Vec<u64> = [&base, &stalled, &stopped]
            .iter()
            .flat_map(|o| o.release_latency_ticks.iter().copied())
            .collect();
        println!(
            "{name:9} | {:6.2} | {m0:7.2} | {m1:7.2} ({:+.2}) {robot} at {mid:.1} s | {m2:7.2} ({:+.2}) | {:8} | {}",
            p.makespan,
            m1 - m0,
            m2 - m0,
            latencies.len(),
            latencies.iter().max().copied().unwrap_or(0)
        );
    }
    Ok(())
}

fn random(runs: u64, seed0: u64) -> Result<(), String> {
    let plans = FAULT_SCENARIOS
        .iter()
        .map(|n| prepare_bundled(n))
        .collect::<Result<Vec<_>, _>>()?;
    let began = Instant::now();
    let mut unavoidable = 0;
    for k in 0..runs {
        let (p, faults, outcome) = randomized_run(&plans, seed0, k);
        if !outcome.clean() {
            return Err(format!(
                "run {k} (--seed {seed0}, {}) with {faults:?}: {}",
                p.fleet.name,
                outcome.findings()
            ));
        }
        unavoidable += outcome.unavoidable.len();
        if (k + 1) % 10_000 == 0 {
            eprintln!(
                "{} runs clean ({:.0} s)",
                k + 1,
                began.elapsed().as_secs_f64()
            );
        }
    }
    let secs = began.elapsed().as_secs_f64();
    println!(
        "{runs} randomized fault runs clean in {secs:.1} s ({:.2} ms per run, one core); {unavoidable} unavoidable contacts with moving obstacles after a fault hit a robot inside the obstacle's zone",
        1e3 * secs / runs.max(1) as f64
    );
    Ok(())
}

fn main() -> ExitCode {
    let outcome = match Cli::parse().command {
        Command::Figures => figures(),
        Command::Random { runs, seed } => random(runs, seed),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
