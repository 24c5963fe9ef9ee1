//! `kinofleet-planner`: command-line front end of the planner.
#![forbid(unsafe_code)]

use clap::{Parser, Subcommand, ValueEnum};
use kinofleet_planner::check::{DEFAULT_TIME_STEP, check};
use kinofleet_planner::milp::lp::Backend;
use kinofleet_planner::report;
use kinofleet_planner::schedule::{BoundModel, OrderModel, PlanConfig, plan};
use kinofleet_planner::zones::ZoneConfig;
use kinofleet_shared::Fleet;
use kinofleet_shared::cli::{non_negative, positive};
use kinofleet_shared::document::ScheduleDoc;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

/// kinofleet planner: coordinates robots on fixed paths.
#[derive(Parser)]
#[command(name = "kinofleet-planner", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModelArg {
    /// The setpoint MILP chooses the order (continuous velocity, the upper bound).
    Setpoint,
    /// The instantaneous MILP chooses the order; the setpoint model times it.
    Instantaneous,
}

#[derive(Clone, Copy, ValueEnum)]
enum BoundArg {
    /// Single-robot speed ceiling (tighter).
    Ceiling,
    /// The paper's improved instantaneous model.
    Improved,
}

#[derive(Clone, Copy, ValueEnum)]
enum SolverArg {
    /// Pure-Rust microlp (always built).
    Microlp,
    /// HiGHS (needs the `highs` cargo feature).
    Highs,
}

#[derive(Subcommand)]
enum Command {
    /// Computes the collision zones of a scenario and the segments they cut paths into.
    Zones {
        /// Scenario file (formats.md).
        scenario: PathBuf,
        /// Largest sampling step along each path, metres.
        #[arg(long, default_value_t = kinofleet_planner::zones::DEFAULT_STEP, value_parser = positive)]
        step: f64,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Plans a collision-free, continuous-velocity schedule that finishes the fleet early.
    Plan {
        /// Scenario file (formats.md).
        scenario: PathBuf,
        /// Where to write the schedule (formats.md); printed summary only if omitted.
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// Model that chooses the crossing order.
        #[arg(long, value_enum, default_value = "setpoint")]
        model: ModelArg,
        /// Model of the proven lower bound.
        #[arg(long, value_enum, default_value = "ceiling")]
        bound: BoundArg,
        /// Time limit of each MILP, seconds; the best schedule found is kept when it expires.
        #[arg(long, default_value_t = 30.0, value_parser = positive)]
        time_limit: f64,
        /// Relative MIP gap at which a MILP may stop.
        #[arg(long, default_value_t = 0.0, value_parser = non_negative)]
        mip_gap: f64,
        /// MILP backend.
        #[arg(long, value_enum, default_value = "microlp")]
        solver: SolverArg,
        /// Largest zone sampling step along each path, metres.
        #[arg(long, default_value_t = kinofleet_planner::zones::DEFAULT_STEP, value_parser = positive)]
        step: f64,
        /// Tracking-error budget, metres: footprints are grown by this much for planning.
        #[arg(long, default_value_t = 0.0, value_parser = non_negative)]
        tracking_margin: f64,
        /// Also draw paths, zones, velocities and a coordination diagram to this SVG file.
        #[arg(long)]
        svg: Option<PathBuf>,
    },
    /// Plans a scenario, publishes the schedule over iceoryx2 and answers status requests
    /// until interrupted.
    Serve {
        /// Scenario file (formats.md).
        scenario: PathBuf,
        /// Service prefix (must match the executor's).
        #[arg(long, default_value = "default")]
        prefix: String,
        /// Seconds from publication to the schedule's start.
        #[arg(long, default_value_t = 1.0, value_parser = positive)]
        start_delay: f64,
        /// Exit after this many seconds (default: run until interrupted).
        #[arg(long, value_parser = positive)]
        exit_after: Option<f64>,
        /// Time limit of each MILP, seconds.
        #[arg(long, default_value_t = 30.0, value_parser = positive)]
        time_limit: f64,
        /// Tracking-error budget, metres: footprints are grown by this much for planning, so
        /// endpoints that track their setpoints within it never touch.
        #[arg(long, default_value_t = DEFAULT_SERVE_MARGIN, value_parser = non_negative)]
        tracking_margin: f64,
        /// Schedule seconds per real second: must match the executor's --time-scale, so
        /// replanning predicts the fleet's state at the right instant.
        #[arg(long, default_value_t = 1.0, value_parser = positive)]
        time_scale: f64,
        /// Shortest lead from a replan request to its switch, ms (the lead also grows with
        /// the measured planning time).
        #[arg(long, default_value_t = 40.0, value_parser = positive)]
        min_lead_ms: f64,
        /// Longest local search improving a replan's crossing order, ms (it stops earlier
        /// when no step helps; 0: keep the running order where it applies).
        #[arg(long, default_value_t = DEFAULT_IMPROVE_MS, value_parser = non_negative)]
        improve_ms: f64,
    },
    /// Changes robots' paths while the fleet moves: sends a path change request to a running
    /// `serve` and prints its answer. Exit status: 0 accepted, 1 refused, 2 unusable input or
    /// no planner answering.
    Replan {
        /// Robot to re-route (repeat with --path for several robots at once).
        #[arg(long = "robot", required = true)]
        robots: Vec<String>,
        /// File with the robot's new path from its current position onward: a formats.md
        /// `path` object (one per --robot, in the same order).
        #[arg(long = "path", required = true)]
        paths: Vec<PathBuf>,
        /// Service prefix of the running planner.
        #[arg(long, default_value = "default")]
        prefix: String,
        /// Seconds to wait for the answer.
        #[arg(long, default_value_t = 10.0, value_parser = positive)]
        timeout: f64,
    },
    /// Plans scenarios repeatedly and prints a table of stage times, bounds and gaps.
    Bench {
        /// Scenario files.
        #[arg(required = true)]
        scenarios: Vec<PathBuf>,
        /// Runs per scenario (median and max are reported).
        #[arg(long, default_value_t = 5)]
        repeat: usize,
        /// Time limit of each MILP, seconds.
        #[arg(long, default_value_t = 30.0, value_parser = positive)]
        time_limit: f64,
        /// MILP backend.
        #[arg(long, value_enum, default_value = "microlp")]
        solver: SolverArg,
    },
    /// Verifies a recorded trace (kinofleet-sim --trace) against its scenario: real
    /// footprints never overlap, every robot arrives, setpoint speeds are continuous.
    /// Exit status: 0 valid, 1 invalid, 2 unusable input.
    CheckTrace {
        /// Scenario file.
        scenario: PathBuf,
        /// Trace file (kinofleet-trace/1).
        trace: PathBuf,
        /// Time step of the overlap sweep, seconds.
        #[arg(long, default_value_t = DEFAULT_TIME_STEP, value_parser = positive)]
        time_step: f64,
        /// Distance from the goal within which a robot counts as arrived, metres.
        #[arg(long, default_value_t = kinofleet_planner::check::trace::DEFAULT_ARRIVAL_TOLERANCE, value_parser = positive)]
        arrival_tolerance: f64,
    },
    /// Times hot replanning in process: repeated detours of one or three robots joined to the
    /// running schedule; prints stage percentiles and the final makespan against a
    /// from-scratch plan of the final paths.
    BenchReplan {
        /// Scenario files.
        #[arg(required = true)]
        scenarios: Vec<PathBuf>,
        /// Changes per scenario.
        #[arg(long, default_value_t = 30)]
        count: usize,
        /// Order-search budget per replan, ms (the running order kept for unchanged robots,
        /// or every zone searched when keeping it admits no schedule).
        #[arg(long, default_value_t = 40.0, value_parser = positive)]
        budget_ms: f64,
        /// Longest local search improving each replan's order, ms.
        #[arg(long, default_value_t = DEFAULT_IMPROVE_MS, value_parser = non_negative)]
        improve_ms: f64,
        /// Tracking-error budget, m.
        #[arg(long, default_value_t = DEFAULT_SERVE_MARGIN, value_parser = non_negative)]
        tracking_margin: f64,
    },
    /// Validates a schedule against its scenario, independently of the planner's zones.
    /// Exit status: 0 valid, 1 invalid, 2 unusable input.
    Check {
        /// Scenario file.
        scenario: PathBuf,
        /// Schedule file.
        schedule: PathBuf,
        /// Time step of the overlap sweep, seconds.
        #[arg(long, default_value_t = DEFAULT_TIME_STEP, value_parser = positive)]
        time_step: f64,
    },
}

/// A finite number > 0 (for steps and time limits).
/// Default longest local search of a replan's order, ms.
const DEFAULT_IMPROVE_MS: f64 = 10.0;

/// Default tracking-error budget of `serve`, metres: a live fleet never tracks exactly.
const DEFAULT_SERVE_MARGIN: f64 = 0.05;

/// Exit code for input that cannot be used (missing file, invalid scenario, bad option).
const EXIT_BAD_INPUT: u8 = 2;
/// Exit code of `check` for an invalid schedule, and of `plan` for an infeasible scenario.
const EXIT_INVALID: u8 = 1;

fn bad_input(message: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {message}");
    ExitCode::from(EXIT_BAD_INPUT)
}

fn main() -> ExitCode {
    match Cli::parse().command {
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
            Err(e) => bad_input(e),
        },
        Command::Serve {
            scenario,
            prefix,
            start_delay,
            exit_after,
            time_limit,
            tracking_margin,
            time_scale,
            min_lead_ms,
            improve_ms,
        } => {
            let names = match kinofleet_shared::ipc::ServiceNames::new(&prefix) {
                Ok(n) => n,
                Err(e) => return bad_input(e),
            };
            let fleet = match Fleet::load(&scenario) {
                Ok(f) => f,
                Err(e) => return bad_input(e),
            };
            let mut config = PlanConfig::default();
            config.solver.time_limit = Duration::from_secs_f64(time_limit);
            config.tracking_margin = tracking_margin;
            let plan = match plan(&fleet, &config, &|_| {}) {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("error: {}: {e}", scenario.display());
                    return ExitCode::from(EXIT_INVALID);
                }
            };
            print!("{}", kinofleet_planner::report::plan_summary(&fleet, &plan));
            let options = kinofleet_planner::serve::ServeOptions {
                start_delay: Duration::from_secs_f64(start_delay),
                exit_after: exit_after.map(Duration::from_secs_f64),
                time_scale,
                min_lead: Duration::from_secs_f64(min_lead_ms / 1e3),
                improve: Duration::from_secs_f64(improve_ms / 1e3),
            };
            let served = kinofleet_planner::serve::serve(
                &fleet,
                &plan,
                &config,
                &names,
                options,
                |s| {
                    println!(
                        "serving schedule {} under prefix {prefix}: starts at monotonic {} ns",
                        s.schedule_id, s.start_ns
                    );
                    use std::io::Write as _;
                    let _ = std::io::stdout().flush();
                },
                |answer| {
                    println!("{}", kinofleet_planner::replan::describe_answer(answer));
                    use std::io::Write as _;
                    let _ = std::io::stdout().flush();
                },
            );
            match served {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::BenchReplan {
            scenarios,
            count,
            budget_ms,
            improve_ms,
            tracking_margin,
        } => {
            let config = PlanConfig {
                tracking_margin,
                ..PlanConfig::default()
            };
            let budget = kinofleet_planner::replan::OrderBudget {
                search: Duration::from_secs_f64(budget_ms / 1e3),
                improve: Duration::from_secs_f64(improve_ms / 1e3),
            };
            match kinofleet_planner::bench::run_replan(&scenarios, count, budget, &config) {
                Ok(table) => {
                    print!("{table}");
                    ExitCode::SUCCESS
                }
                Err(e) => bad_input(e),
            }
        }
        Command::Bench {
            scenarios,
            repeat,
            time_limit,
            solver,
        } => {
            let backend = match backend(solver) {
                Ok(b) => b,
                Err(e) => return bad_input(e),
            };
            let mut config = PlanConfig::default();
            config.solver.backend = backend;
            config.solver.time_limit = Duration::from_secs_f64(time_limit);
            match kinofleet_planner::bench::run(&scenarios, repeat, &config) {
                Ok(table) => {
                    print!("{table}");
                    ExitCode::SUCCESS
                }
                Err(e) => bad_input(e),
            }
        }
        Command::Plan {
            scenario,
            output,
            model,
            bound,
            time_limit,
            mip_gap,
            solver,
            step,
            tracking_margin,
            svg,
        } => {
            let backend = match backend(solver) {
                Ok(b) => b,
                Err(e) => return bad_input(e),
            };
            let config = PlanConfig {
                zones: ZoneConfig { step },
                model: match model {
                    ModelArg::Setpoint => OrderModel::Setpoint,
                    ModelArg::Instantaneous => OrderModel::Instantaneous,
                },
                bound: match bound {
                    BoundArg::Ceiling => BoundModel::Ceiling,
                    BoundArg::Improved => BoundModel::Improved,
                },
                solver: kinofleet_planner::milp::lp::SolveSettings {
                    backend,
                    time_limit: Duration::from_secs_f64(time_limit),
                    mip_gap,
                },
                tracking_margin,
                self_check: true,
            };
            run_plan(&scenario, output.as_deref(), svg.as_deref(), &config)
        }
        Command::Replan {
            robots,
            paths,
            prefix,
            timeout,
        } => run_replan(&robots, &paths, &prefix, Duration::from_secs_f64(timeout)),
        Command::CheckTrace {
            scenario,
            trace,
            time_step,
            arrival_tolerance,
        } => run_check_trace(&scenario, &trace, time_step, arrival_tolerance),
        Command::Check {
            scenario,
            schedule,
            time_step,
        } => {
            let fleet = match Fleet::load(&scenario) {
                Ok(f) => f,
                Err(e) => return bad_input(e),
            };
            let doc = match read_schedule(&schedule) {
                Ok(d) => d,
                Err(e) => return bad_input(e),
            };
            let report = check(&fleet, &doc, time_step);
            if report.is_valid() {
                println!(
                    "valid: {} robots, makespan {:.3} s, no overlap in {} samples every {} s up to t = {:.3} s",
                    doc.robots.len(),
                    doc.makespan,
                    report.steps,
                    time_step,
                    report.until
                );
                ExitCode::SUCCESS
            } else {
                print_invalid(&report.violations)
            }
        }
    }
}

fn backend(solver: SolverArg) -> Result<Backend, &'static str> {
    match solver {
        SolverArg::Microlp => Ok(Backend::Microlp),
        #[cfg(feature = "highs")]
        SolverArg::Highs => Ok(Backend::Highs),
        #[cfg(not(feature = "highs"))]
        SolverArg::Highs => {
            Err("--solver highs needs a build with `--features highs` (see README)")
        }
    }
}

fn read_schedule(path: &Path) -> Result<ScheduleDoc, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    serde_json::from_str(&text)
        .map_err(|e| format!("{}: not a kinofleet schedule document: {e}", path.display()))
}

fn run_plan(
    scenario: &Path,
    output: Option<&Path>,
    svg: Option<&Path>,
    config: &PlanConfig,
) -> ExitCode {
    let fleet = match Fleet::load(scenario) {
        Ok(f) => f,
        Err(e) => return bad_input(e),
    };
    let spinner = indicatif::ProgressBar::hidden();
    spinner.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {msg} {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    let result = std::thread::scope(|scope| {
        let shown = spinner.clone();
        // Show progress only when planning takes longer than a second.
        let watcher = scope.spawn(move || {
            std::thread::sleep(Duration::from_secs(1));
            if !shown.is_finished() {
                shown.set_draw_target(indicatif::ProgressDrawTarget::stderr());
                shown.enable_steady_tick(Duration::from_millis(120));
            }
        });
        let label = spinner.clone();
        let progress = move |stage: kinofleet_planner::schedule::Stage| {
            label.set_message(format!("planning: {}", stage.label()))
        };
        let result = plan(&fleet, config, &progress);
        spinner.finish_and_clear();
        let _ = watcher.join();
        result
    });
    let plan = match result {
        Ok(p) => p,
        Err(
            e @ (kinofleet_planner::schedule::PlanError::Infeasible(_)
            | kinofleet_planner::schedule::PlanError::NoScheduleFound(_)),
        ) => {
            eprintln!("error: {}: {e}", scenario.display());
            return ExitCode::from(EXIT_INVALID);
        }
        Err(e) => {
            eprintln!("error: {}: {e}", scenario.display());
            return ExitCode::FAILURE;
        }
    };
    print!("{}", kinofleet_planner::report::plan_summary(&fleet, &plan));
    if let Some(path) = output {
        let text = match serde_json::to_string_pretty(&plan.schedule) {
            Ok(t) => t,
            Err(e) => return bad_input(e),
        };
        if let Err(e) = std::fs::write(path, text + "\n") {
            return bad_input(format!("cannot write {}: {e}", path.display()));
        }
        println!("schedule written to {}", path.display());
    }
    if let Some(path) = svg {
        let picture = kinofleet_planner::svg::render(&fleet, &plan);
        if let Err(e) = std::fs::write(path, picture) {
            return bad_input(format!("cannot write {}: {e}", path.display()));
        }
        println!("picture written to {}", path.display());
    }
    ExitCode::SUCCESS
}

fn run_check_trace(
    scenario: &Path,
    trace: &Path,
    time_step: f64,
    arrival_tolerance: f64,
) -> ExitCode {
    use kinofleet_planner::check::trace::check_trace;
    let fleet = match Fleet::load(scenario) {
        Ok(f) => f,
        Err(e) => return bad_input(e),
    };
    let doc: kinofleet_shared::document::TraceDoc = match std::fs::read_to_string(trace)
        .map_err(|e| e.to_string())
        .and_then(|t| serde_json::from_str(&t).map_err(|e| e.to_string()))
    {
        Ok(d) => d,
        Err(e) => return bad_input(format!("{}: {e}", trace.display())),
    };
    let report = check_trace(&fleet, &doc, time_step, arrival_tolerance);
    if report.is_valid() {
        println!(
            "valid: {} robots arrived by t = {:.3} s, no overlap in {} samples every {} s, worst tracking error {:.4} m (robot {:?})",
            report.arrivals.len(),
            report.makespan().unwrap_or(f64::NAN),
            report.steps,
            time_step,
            report.worst_error.1,
            report.worst_error.0
        );
        ExitCode::SUCCESS
    } else {
        print_invalid(&report.violations)
    }
}

fn run_replan(robots: &[String], paths: &[PathBuf], prefix: &str, timeout: Duration) -> ExitCode {
    use kinofleet_planner::replan::request_replan;
    use kinofleet_shared::ipc::replan::{DecodedChange, REPLAN_ACCEPTED};
    if robots.len() != paths.len() {
        return bad_input(format!(
            "{} --robot but {} --path: give one path per robot",
            robots.len(),
            paths.len()
        ));
    }
    let mut changes = Vec::new();
    for (robot, path) in robots.iter().zip(paths) {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) => return bad_input(format!("{}: {e}", path.display())),
        };
        // Validate locally first, so a typo is named before anything is sent.
        if let Err(e) = serde_json::from_str::<kinofleet_shared::document::PathSpec>(&text)
            .map_err(|e| e.to_string())
            .and_then(|spec| {
                kinofleet_shared::path::Path::from_spec(&spec)
                    .map(|_| ())
                    .map_err(|e| e.to_string())
            })
        {
            return bad_input(format!("{} (robot {robot:?}): {e}", path.display()));
        }
        changes.push(DecodedChange {
            robot: robot.clone(),
            path_json: text,
        });
    }
    let names = match kinofleet_shared::ipc::ServiceNames::new(prefix) {
        Ok(n) => n,
        Err(e) => return bad_input(e),
    };
    match request_replan(&names, &changes, timeout) {
        Ok(answer) => {
            println!("{}", kinofleet_planner::replan::describe_answer(&answer));
            if answer.outcome == REPLAN_ACCEPTED {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(EXIT_INVALID)
            }
        }
        // No answer (no planner, timeout, iceoryx2, unencodable request): unusable input.
        Err(e) => bad_input(e),
    }
}

/// Lists violations and returns the "invalid" exit status.
fn print_invalid<V: std::fmt::Display>(violations: &[V]) -> ExitCode {
    println!("invalid: {} violation(s)", violations.len());
    for v in violations {
        println!("  {v}");
    }
    ExitCode::from(EXIT_INVALID)
}
