//! `kinofleet-planner`: command-line front end of the planner.
#![forbid(unsafe_code)]

use clap::{Parser, Subcommand};
use kinofleet_planner::report;
use std::path::PathBuf;
use std::process::ExitCode;

/// kinofleet planner: coordinates robots on fixed paths.
#[derive(Parser)]
#[command(name = "kinofleet-planner", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Computes the collision zones of a scenario and the segments they cut paths into.
    Zones {
        /// Scenario file (formats.md).
        scenario: PathBuf,
        /// Largest sampling step along each path, metres.
        #[arg(long, default_value_t = kinofleet_planner::zones::DEFAULT_STEP)]
        step: f64,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

/// Exit code for input that cannot be used (missing file, invalid scenario, bad option).
const EXIT_BAD_INPUT: u8 = 2;

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Zones {
            scenario,
            step,
            json,
        } => match report::zones_report(&scenario, step) {
            Ok(report) => {
                if json {
                    println!("{}", report.to_json());
                } else {
                    print!("{}", report.to_text());
                }
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(EXIT_BAD_INPUT)
            }
        },
    }
}
