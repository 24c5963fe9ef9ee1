//! `kinofleet-planner`: command-line front end of the planner.
#![forbid(unsafe_code)]

use clap::{Parser, Subcommand, ValueEnum};
use kinofleet_planner::check::trace::{TraceCheckConfig, check_trace};
use kinofleet_planner::check::{DEFAULT_TIME_STEP, check};
use kinofleet_planner::coordination::lp::{Backend, SolveSettings};
use kinofleet_planner::replan::{self, OrderBudget};
use kinofleet_planner::schedule::{
    BoundModel, OrderModel, Plan, PlanConfig, PlanError, Progress, Refine, Stage, needs_refinement,
    plan, plan_anytime, prove_order_bound, provisional_copy, refine_zones,
    shorten_with_free_speeds, split_fill_in,
};
use kinofleet_planner::serve::{self, ServeOptions};
use kinofleet_planner::zones::ZoneConfig;
use kinofleet_planner::{bench, report};
use kinofleet_shared::Fleet;
use kinofleet_shared::cli::{non_negative, positive};
use kinofleet_shared::document::{PathSpec, ScheduleDoc, TraceDoc};
use kinofleet_shared::ipc::ServiceNames;
use kinofleet_shared::ipc::replan::{DecodedChange, REPLAN_ACCEPTED};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::mpsc::RecvTimeoutError;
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

/// Families of synthetic scenarios (`planner/src/synthetic.rs`).
#[derive(Clone, Copy, ValueEnum)]
enum SyntheticKind {
    /// AGVs on an aisle grid, L-routes from two edges to the other two (as warehouse24/60).
    Warehouse,
    /// Robots crossing a disc along chords at many angles.
    Crossing,
    /// Robots on diameters of one disc, all through its centre (as hub12/hub16; no seed).
    Hub,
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
    /// Writes a synthetic scenario (`shared/FORMATS.md`) of any size, deterministic for a seed.
    Synthetic {
        /// The family.
        #[arg(value_enum)]
        kind: SyntheticKind,
        /// Number of robots.
        #[arg(long)]
        robots: usize,
        /// Seed of the family's random choices.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Where to write the scenario.
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Computes the collision zones of a scenario and the segments they cut paths into.
    Zones {
        /// Scenario file (`shared/FORMATS.md`).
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
        /// Scenario file (`shared/FORMATS.md`).
        scenario: PathBuf,
        /// Where to write the schedule (`shared/FORMATS.md`); printed summary only if omitted.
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
        /// Cut a collision region into a staircase of pieces when their area is at most this
        /// fraction of its bounding box (lanes, aisles); 0: one box per region.
        #[arg(long, default_value_t = kinofleet_planner::zones::pieces::SPLIT_FILL, value_parser = non_negative)]
        split_fill: f64,
        /// Tracking-error budget, metres: footprints are grown by this much for planning.
        #[arg(long, default_value_t = 0.0, value_parser = non_negative)]
        tracking_margin: f64,
        /// Also draw paths, zones, velocities and a coordination diagram to this SVG file.
        #[arg(long)]
        svg: Option<PathBuf>,
        /// Also prove how close the schedule is to the best motion keeping its crossing order
        /// (free boundary speeds: the kinodynamic bound, section 3.1 of METHOD.md).
        #[arg(long)]
        order_bound: bool,
        /// Then shorten the schedule with free boundary speeds, keeping its crossing order
        /// (sequential linear programming within the time limit; kept only if shorter and
        /// valid).
        #[arg(long)]
        free_speeds: bool,
        /// When to plan again over every climbing region's staircase, keeping the result if
        /// shorter (or as short with a smaller gap).
        #[arg(long, value_enum, default_value = "unproven")]
        refine: RefineArg,
    },
    /// Plans a scenario, publishes the schedule over iceoryx2 and answers status requests
    /// until interrupted.
    Serve {
        /// Scenario file (`shared/FORMATS.md`).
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
        /// Replan the remainder from the robots' real states (the executor's status) when the
        /// delays of the robots under way (neither held nor lost) spread over this many
        /// schedule seconds (0: never; a delay all share, as after a pause, changes nothing).
        #[arg(long, default_value_t = kinofleet_planner::serve::DEFAULT_REPLAN_DELAY, value_parser = non_negative)]
        replan_delay: f64,
    },
    /// Changes robots' paths while the fleet moves: sends a path change request to a running
    /// `serve`, prints its answer, then follows the accepted schedule until the executor takes
    /// it (or the planner's retry of it) over. Exit status: 0 taken over (with --no-wait:
    /// accepted), 1 refused at planning or given up after refusals at take-over, 2 unusable
    /// input, no planner answering, or no executor running it in time.
    Replan {
        /// Robot to re-route (repeat with --path for several robots at once).
        #[arg(long = "robot", required = true)]
        robots: Vec<String>,
        /// File with the robot's new path from its current position onward: a `shared/FORMATS.md`
        /// `path` object (one per --robot, in the same order).
        #[arg(long = "path", required = true)]
        paths: Vec<PathBuf>,
        /// Service prefix of the running planner.
        #[arg(long, default_value = "default")]
        prefix: String,
        /// Seconds to wait for the answer, and again for the take-over.
        #[arg(long, default_value_t = 10.0, value_parser = positive)]
        timeout: f64,
        /// Return with the planner's answer, without waiting for the executor to take the
        /// new schedule over (an accepted schedule can still be refused at its take-over).
        #[arg(long)]
        no_wait: bool,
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
        /// When to plan again over finer zones (as `plan --refine`).
        #[arg(long, value_enum, default_value = "unproven")]
        refine: RefineArg,
    },
    /// Verifies a recorded trace (kinofleet-sim --trace) against its scenario: real
    /// footprints never overlap, every robot arrives, setpoint speeds are continuous.
    /// Exit status: 0 valid, 1 invalid, 2 unusable input.
    CheckTrace {
        /// Scenario file.
        scenario: PathBuf,
        /// Trace file (kinofleet-trace/3; /2 and /1 of earlier versions are read too).
        trace: PathBuf,
        /// Time step of the overlap sweep, seconds.
        #[arg(long, default_value_t = DEFAULT_TIME_STEP, value_parser = positive)]
        time_step: f64,
        /// Distance from the goal within which a robot counts as arrived, metres.
        #[arg(long, default_value_t = kinofleet_planner::check::trace::DEFAULT_ARRIVAL_TOLERANCE, value_parser = positive)]
        arrival_tolerance: f64,
        /// The tracking margin the plan used, metres (serve's default): a tracking error
        /// beyond it is reported.
        #[arg(long, default_value_t = DEFAULT_SERVE_MARGIN, value_parser = non_negative)]
        tracking_margin: f64,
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
    /// Writes one self-contained HTML page (no network needed) that replays a schedule or a
    /// recorded trace: the fleet moving on the floor, play/pause, speed, a timeline of waits,
    /// and per robot its velocity, the zones it waits for and who holds them, and (traces) its
    /// setpoint pose and tracking error.
    Replay {
        /// Scenario file.
        scenario: PathBuf,
        /// A schedule (`plan -o`) or a trace (`kinofleet-sim --trace`, the demo's trace).
        input: PathBuf,
        /// Where to write the page.
        #[arg(short, long)]
        output: PathBuf,
        /// Time between the page's samples, s (it interpolates between them).
        #[arg(long, default_value_t = kinofleet_planner::replay::DEFAULT_STEP, value_parser = positive)]
        step: f64,
        /// Tracking-error budget the plan used, m: zones are drawn on footprints grown by it
        /// (default: 0 for a schedule, as `plan`; serve's 0.05 for a trace).
        #[arg(long, value_parser = non_negative)]
        tracking_margin: Option<f64>,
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

/// Default longest local search of a replan's order, ms.
const DEFAULT_IMPROVE_MS: f64 = 10.0;

/// Default tracking-error budget of `serve`, metres: a live fleet never tracks exactly.
const DEFAULT_SERVE_MARGIN: f64 = 0.05;

/// How long a plan runs before its progress spinner appears.
const PROGRESS_AFTER: Duration = Duration::from_secs(1);

/// Why a command failed, and so its exit status.
#[derive(Debug, thiserror::Error)]
enum CliError {
    /// Input that cannot be used (missing file, invalid scenario, bad option, no planner
    /// answering): exit status 2.
    #[error("{0}")]
    BadInput(String),
    /// The scenario admits no schedule, or a schedule, trace or replan was found wanting:
    /// exit status 1.
    #[error("{0}")]
    Infeasible(String),
    /// The command itself failed (iceoryx2, an internal error): exit status 1.
    #[error("{0}")]
    Failed(String),
}

impl CliError {
    fn bad_input(message: impl std::fmt::Display) -> CliError {
        CliError::BadInput(message.to_string())
    }

    fn exit_code(&self) -> ExitCode {
        match self {
            CliError::BadInput(_) => ExitCode::from(EXIT_BAD_INPUT),
            CliError::Infeasible(_) => ExitCode::from(EXIT_INVALID),
            CliError::Failed(_) => ExitCode::FAILURE,
        }
    }
}

/// Exit code for input that cannot be used (missing file, invalid scenario, bad option).
const EXIT_BAD_INPUT: u8 = 2;
/// Exit code of `check` for an invalid schedule, and of `plan` for an infeasible scenario.
const EXIT_INVALID: u8 = 1;

fn main() -> ExitCode {
    match run(Cli::parse().command) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            e.exit_code()
        }
    }
}

fn run(command: Command) -> Result<ExitCode, CliError> {
    match command {
        Command::Synthetic {
            kind,
            robots,
            seed,
            output,
        } => run_synthetic(kind, robots, seed, &output),
        Command::Zones {
            scenario,
            step,
            json,
        } => run_zones(&scenario, step, json),
        Command::Plan {
            scenario,
            output,
            model,
            bound,
            time_limit,
            mip_gap,
            solver,
            step,
            split_fill,
            tracking_margin,
            svg,
            order_bound,
            free_speeds,
            refine,
        } => {
            let config = PlanConfig {
                zones: ZoneConfig { step, split_fill },
                model: model.into(),
                bound: bound.into(),
                solver: SolveSettings {
                    backend: solver.backend()?,
                    time_limit: Duration::from_secs_f64(time_limit),
                    mip_gap,
                },
                tracking_margin,
                self_check: true,
            };
            let extras = PlanExtras {
                order_bound,
                free_speeds,
                refine: refine.into(),
            };
            run_plan(
                &scenario,
                output.as_deref(),
                svg.as_deref(),
                extras,
                &config,
            )
        }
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
            replan_delay,
        } => {
            let mut config = PlanConfig::default();
            config.solver.time_limit = Duration::from_secs_f64(time_limit);
            config.tracking_margin = tracking_margin;
            let options = ServeOptions {
                start_delay: Duration::from_secs_f64(start_delay),
                exit_after: exit_after.map(Duration::from_secs_f64),
                time_scale,
                min_lead: milliseconds(min_lead_ms),
                improve: milliseconds(improve_ms),
                replan_delay: (replan_delay > 0.0).then_some(replan_delay),
            };
            run_serve(&scenario, &prefix, &config, options)
        }
        Command::Replan {
            robots,
            paths,
            prefix,
            timeout,
            no_wait,
        } => run_replan(
            &robots,
            &paths,
            &prefix,
            Duration::from_secs_f64(timeout),
            !no_wait,
        ),
        Command::Bench {
            scenarios,
            repeat,
            time_limit,
            solver,
            refine,
        } => {
            let mut config = PlanConfig::default();
            config.solver.backend = solver.backend()?;
            config.solver.time_limit = Duration::from_secs_f64(time_limit);
            let table = bench::run(&scenarios, repeat, &config, refine.into())
                .map_err(CliError::BadInput)?;
            print!("{table}");
            Ok(ExitCode::SUCCESS)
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
            let budget = OrderBudget {
                search: milliseconds(budget_ms),
                improve: milliseconds(improve_ms),
            };
            let table = bench::run_replan(&scenarios, count, budget, &config)
                .map_err(CliError::BadInput)?;
            print!("{table}");
            Ok(ExitCode::SUCCESS)
        }
        Command::CheckTrace {
            scenario,
            trace,
            time_step,
            arrival_tolerance,
            tracking_margin,
        } => run_check_trace(
            &scenario,
            &trace,
            &TraceCheckConfig {
                time_step,
                arrival_tolerance,
                tracking_margin: Some(tracking_margin),
            },
        ),
        Command::Check {
            scenario,
            schedule,
            time_step,
        } => run_check(&scenario, &schedule, time_step),
        Command::Replay {
            scenario,
            input,
            output,
            step,
            tracking_margin,
        } => run_replay(&scenario, &input, &output, step, tracking_margin),
    }
}

/// `--refine`: when to plan again over finer zones.
#[derive(Clone, Copy, ValueEnum)]
enum RefineArg {
    /// Never: the --split-fill zones' plan stands.
    Never,
    /// When the plan is not proven optimal over its zones.
    Unproven,
    /// Whenever the zones were cut coarser (often shorter, even where proven).
    Always,
}

impl From<RefineArg> for Refine {
    fn from(when: RefineArg) -> Refine {
        match when {
            RefineArg::Never => Refine::Never,
            RefineArg::Unproven => Refine::Unproven,
            RefineArg::Always => Refine::Always,
        }
    }
}

impl From<ModelArg> for OrderModel {
    fn from(model: ModelArg) -> OrderModel {
        match model {
            ModelArg::Setpoint => OrderModel::Setpoint,
            ModelArg::Instantaneous => OrderModel::Instantaneous,
        }
    }
}

impl From<BoundArg> for BoundModel {
    fn from(bound: BoundArg) -> BoundModel {
        match bound {
            BoundArg::Ceiling => BoundModel::Ceiling,
            BoundArg::Improved => BoundModel::Improved,
        }
    }
}

impl SolverArg {
    /// The backend, if this build has it.
    fn backend(self) -> Result<Backend, CliError> {
        match self {
            SolverArg::Microlp => Ok(Backend::Microlp),
            #[cfg(feature = "highs")]
            SolverArg::Highs => Ok(Backend::Highs),
            #[cfg(not(feature = "highs"))]
            SolverArg::Highs => Err(CliError::bad_input(
                "--solver highs needs a build with `--features highs` (see README)",
            )),
        }
    }
}

fn milliseconds(ms: f64) -> Duration {
    Duration::from_secs_f64(ms / 1e3)
}

fn load_fleet(scenario: &Path) -> Result<Fleet, CliError> {
    Fleet::load(scenario).map_err(CliError::bad_input)
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::bad_input(format!("cannot read {}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| {
        CliError::bad_input(format!(
            "{}: not a kinofleet {what} document: {e}",
            path.display()
        ))
    })
}

/// Writes `text` to `path` whole or not at all: into a temporary file beside it, then renamed
/// over it, so a reader (or a planner stopped mid-write) never sees half a file.
fn write_file(path: &Path, text: &str) -> Result<(), CliError> {
    let cannot =
        |e: std::io::Error| CliError::bad_input(format!("cannot write {}: {e}", path.display()));
    let name = path.file_name().ok_or_else(|| {
        CliError::bad_input(format!("cannot write {}: not a file name", path.display()))
    })?;
    let mut temporary = name.to_os_string();
    temporary.push(format!(".{}.partial", std::process::id()));
    let temporary = path.with_file_name(temporary);
    std::fs::write(&temporary, text).map_err(cannot)?;
    std::fs::rename(&temporary, path).map_err(|e| {
        let _ = std::fs::remove_file(&temporary);
        cannot(e)
    })
}

/// A schedule document as the file `plan -o` writes.
fn write_schedule(path: &Path, doc: &ScheduleDoc) -> Result<(), CliError> {
    let text = serde_json::to_string_pretty(doc).map_err(CliError::bad_input)?;
    write_file(path, &(text + "\n"))
}

fn run_synthetic(
    kind: SyntheticKind,
    robots: usize,
    seed: u64,
    output: &Path,
) -> Result<ExitCode, CliError> {
    if robots == 0 {
        return Err(CliError::bad_input("--robots must be at least 1"));
    }
    let doc = match kind {
        SyntheticKind::Warehouse => kinofleet_planner::synthetic::warehouse_fleet(robots, seed),
        SyntheticKind::Crossing => kinofleet_planner::synthetic::crossing_fleet(robots, seed),
        SyntheticKind::Hub => kinofleet_planner::synthetic::hub_fleet(robots),
    };
    let text = serde_json::to_string_pretty(&doc)
        .map_err(|e| CliError::Failed(format!("cannot serialise the scenario: {e}")))?;
    write_file(output, &(text + "\n"))?;
    println!(
        "{} robots written to {}",
        doc.robots.len(),
        output.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn run_zones(scenario: &Path, step: f64, json: bool) -> Result<ExitCode, CliError> {
    let report = report::zones_report(scenario, step).map_err(CliError::bad_input)?;
    if json {
        println!("{}", report.to_json());
    } else {
        print!("{}", report.to_text());
    }
    Ok(ExitCode::SUCCESS)
}

/// Plans with a progress spinner that appears only when planning takes longer than
/// [`PROGRESS_AFTER`]; a short plan returns as soon as it is done (the watcher wakes when the
/// channel closes, not after a fixed sleep).
fn plan_with_progress(
    fleet: &Fleet,
    config: &PlanConfig,
    on_schedule: Option<&(dyn Fn(&ScheduleDoc) + Sync)>,
    refine: Refine,
) -> Result<Plan, PlanError> {
    let spinner = indicatif::ProgressBar::hidden();
    spinner.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {msg} {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    let (done, finished) = std::sync::mpsc::channel::<()>();
    std::thread::scope(|scope| {
        let shown = spinner.clone();
        let watcher = scope.spawn(move || {
            if finished.recv_timeout(PROGRESS_AFTER) == Err(RecvTimeoutError::Timeout)
                && !shown.is_finished()
            {
                shown.set_draw_target(indicatif::ProgressDrawTarget::stderr());
                shown.enable_steady_tick(Duration::from_millis(120));
            }
        });
        let label = spinner.clone();
        let state = std::sync::Mutex::new(ProgressLine::default());
        let progress = move |event: Progress| {
            let mut line = state
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            line.update(event);
            label.set_message(line.to_string());
        };
        let mut result = match on_schedule {
            Some(sink) => plan_anytime(fleet, config, &progress, sink),
            None => plan(fleet, config, &progress),
        };
        if let Ok(plan) = result.as_mut()
            && needs_refinement(plan, config, refine)
        {
            // The finer zones' run may be stopped: the first zones' schedule is kept meanwhile.
            if let Some(sink) = on_schedule {
                sink(&provisional_copy(&plan.schedule, "first zones"));
            }
            refine_zones(fleet, plan, config, refine, &progress);
        }
        drop(done);
        spinner.finish_and_clear();
        let _ = watcher.join();
        result
    })
}

/// The progress spinner's message: the stage, the best schedule so far and the best bound.
#[derive(Debug, Default)]
struct ProgressLine {
    stage: Option<Stage>,
    /// Planning again over finer zones.
    refining: bool,
    makespan: Option<f64>,
    bound: Option<f64>,
}

impl ProgressLine {
    /// Takes in one progress event.
    fn update(&mut self, event: Progress) {
        match event {
            // The finer zones' bounds hold for their own zones only; their schedules are
            // valid over them too, since every staircase lies inside its box.
            Progress::Stage(Stage::Refinement) => {
                (self.stage, self.refining, self.bound) = (Some(Stage::Refinement), true, None);
            }
            Progress::Stage(stage) => self.stage = Some(stage),
            Progress::Schedule(m) => self.makespan = Some(self.makespan.map_or(m, |b| b.min(m))),
            Progress::Bound(b) => self.bound = Some(self.bound.map_or(b, |x| x.max(b))),
        }
    }
}

impl std::fmt::Display for ProgressLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let again = if self.refining { "finer zones, " } else { "" };
        write!(
            f,
            "planning: {again}{}",
            self.stage.map_or("starting", Stage::label)
        )?;
        if let Some(m) = self.makespan {
            write!(f, ", best makespan {m:.3} s")?;
        }
        if let Some(b) = self.bound {
            write!(f, ", lower bound {b:.3} s")?;
            if let Some(m) = self.makespan.filter(|m| *m > 0.0) {
                write!(f, " (gap {:.2} %)", 100.0 * (m - b).max(0.0) / m)?;
            }
        }
        Ok(())
    }
}

/// How a planning failure ends the command: an infeasible scenario exits 1 with its reason,
/// anything else is a failure of the planner.
fn plan_failure(scenario: &Path, error: PlanError) -> CliError {
    let message = format!("{}: {error}", scenario.display());
    match error {
        PlanError::Infeasible(_) | PlanError::NoScheduleFound(_) => CliError::Infeasible(message),
        _ => CliError::Failed(message),
    }
}

/// What `plan` does after planning.
#[derive(Debug, Clone, Copy)]
struct PlanExtras {
    /// `--order-bound`.
    order_bound: bool,
    /// `--free-speeds`.
    free_speeds: bool,
    /// `--refine`.
    refine: Refine,
}

fn run_plan(
    scenario: &Path,
    output: Option<&Path>,
    svg: Option<&Path>,
    extras: PlanExtras,
    config: &PlanConfig,
) -> Result<ExitCode, CliError> {
    let fleet = load_fleet(scenario)?;
    // Each checked provisional schedule goes to the output at once, so stopping the planner
    // during the lower bound still leaves the best schedule so far.
    let provisional = |path: &Path, doc: &ScheduleDoc| match write_schedule(path, doc) {
        Ok(()) => println!(
            "provisional schedule written to {} (makespan {:.3} s)",
            path.display(),
            doc.makespan
        ),
        Err(e) => eprintln!("{e}"),
    };
    let sink = output.map(|path| move |doc: &ScheduleDoc| provisional(path, doc));
    let sink = sink.as_ref().map(|f| f as &(dyn Fn(&ScheduleDoc) + Sync));
    let mut plan = plan_with_progress(&fleet, config, sink, extras.refine)
        .map_err(|e| plan_failure(scenario, e))?;
    if extras.free_speeds {
        shorten_with_free_speeds(&fleet, &mut plan, config)
            .map_err(|e| plan_failure(scenario, e))?;
    }
    if extras.order_bound {
        prove_order_bound(&fleet, &mut plan, config).map_err(|e| plan_failure(scenario, e))?;
    }
    print!("{}", report::plan_summary(&fleet, &plan));
    if let Some(path) = output {
        write_schedule(path, &plan.schedule)?;
        println!("schedule written to {}", path.display());
    }
    if let Some(path) = svg {
        write_file(path, &kinofleet_planner::svg::render(&fleet, &plan))?;
        println!("picture written to {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn run_serve(
    scenario: &Path,
    prefix: &str,
    config: &PlanConfig,
    options: ServeOptions,
) -> Result<ExitCode, CliError> {
    let names = ServiceNames::new(prefix).map_err(CliError::bad_input)?;
    let fleet = load_fleet(scenario)?;
    let plan = plan(&fleet, config, &|_| {}).map_err(|e| plan_failure(scenario, e))?;
    print!("{}", report::plan_summary(&fleet, &plan));
    let flush = || {
        use std::io::Write as _;
        let _ = std::io::stdout().flush();
    };
    serve::serve(
        &fleet,
        &plan,
        config,
        &names,
        options,
        |s| {
            println!(
                "serving schedule {} under prefix {prefix}: starts at monotonic {} ns",
                s.schedule_id, s.start_ns
            );
            flush();
        },
        |answer| {
            println!("{}", replan::describe_answer(answer));
            flush();
        },
    )
    .map_err(|e| CliError::Failed(e.to_string()))?;
    Ok(ExitCode::SUCCESS)
}

fn run_check(scenario: &Path, schedule: &Path, time_step: f64) -> Result<ExitCode, CliError> {
    let fleet = load_fleet(scenario)?;
    let doc: ScheduleDoc = read_json(schedule, "schedule")?;
    let report = check(&fleet, &doc, time_step);
    if !report.is_valid() {
        return Ok(print_invalid(&report.violations));
    }
    println!(
        "valid: {} robots, makespan {:.3} s, no overlap in {} samples every {} s up to t = {:.3} s",
        doc.robots.len(),
        doc.makespan,
        report.steps,
        time_step,
        report.until
    );
    Ok(ExitCode::SUCCESS)
}

fn run_replay(
    scenario: &Path,
    input: &Path,
    output: &Path,
    step: f64,
    tracking_margin: Option<f64>,
) -> Result<ExitCode, CliError> {
    use kinofleet_planner::replay::{self, ReplayConfig};
    let fleet = load_fleet(scenario)?;
    let text = std::fs::read_to_string(input)
        .map_err(|e| CliError::bad_input(format!("cannot read {}: {e}", input.display())))?;
    let config = |margin: f64| ReplayConfig {
        step,
        tracking_margin: tracking_margin.unwrap_or(margin),
        ..ReplayConfig::default()
    };
    let doc = match serde_json::from_str::<ScheduleDoc>(&text) {
        Ok(schedule) => {
            // Drawn over the zones it was planned on (a refined plan's staircases).
            let mut config = config(0.0);
            config.zones.split_fill = split_fill_in(&schedule).unwrap_or(config.zones.split_fill);
            replay::from_schedule(&fleet, &schedule, &config)
        }
        Err(as_schedule) => {
            let trace = TraceDoc::parse(&text).map_err(|as_trace| {
                CliError::bad_input(format!(
                    "{} is neither a kinofleet schedule ({as_schedule}) nor a trace ({as_trace})",
                    input.display()
                ))
            })?;
            replay::from_trace(&fleet, &trace, &config(DEFAULT_SERVE_MARGIN))
        }
    }
    .map_err(|e| CliError::bad_input(format!("{}: {e}", input.display())))?;
    write_file(output, &doc.html())?;
    println!(
        "replay of {} ({} robots, {:.2} s to {:.2} s) written to {}",
        doc.source,
        doc.robots.len(),
        doc.start,
        doc.end,
        output.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn run_check_trace(
    scenario: &Path,
    trace: &Path,
    config: &TraceCheckConfig,
) -> Result<ExitCode, CliError> {
    let fleet = load_fleet(scenario)?;
    let text = std::fs::read_to_string(trace)
        .map_err(|e| CliError::bad_input(format!("cannot read {}: {e}", trace.display())))?;
    let doc = TraceDoc::parse(&text)
        .map_err(|e| CliError::bad_input(format!("{}: {e}", trace.display())))?;
    let report = check_trace(&fleet, &doc, config);
    let planned = report
        .planned_makespan
        .map_or(String::new(), |p| format!(" (planned {p:.3} s)"));
    if !report.is_valid() {
        if let Some(achieved) = report.makespan() {
            println!("makespan achieved {achieved:.3} s{planned}");
        }
        return Ok(print_invalid(&report.violations));
    }
    println!(
        "valid: {} robots arrived by t = {:.3} s{planned}, no overlap in {} samples every {} s, worst tracking error {:.4} m (robot {:?}) within the {} m margin",
        report.arrivals.len(),
        report.makespan().unwrap_or(f64::NAN),
        report.steps,
        config.time_step,
        report.worst_error.1,
        report.worst_error.0,
        config.tracking_margin.unwrap_or(f64::NAN)
    );
    Ok(ExitCode::SUCCESS)
}

/// Reads one `--path` file and validates it locally, so a typo is named before anything is
/// sent.
fn read_change(robot: &str, path: &Path) -> Result<DecodedChange, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::bad_input(format!("{}: {e}", path.display())))?;
    serde_json::from_str::<PathSpec>(&text)
        .map_err(|e| e.to_string())
        .and_then(|spec| {
            kinofleet_shared::path::Path::from_spec(&spec)
                .map(|_| ())
                .map_err(|e| e.to_string())
        })
        .map_err(|e| CliError::bad_input(format!("{} (robot {robot:?}): {e}", path.display())))?;
    Ok(DecodedChange {
        robot: robot.to_string(),
        path_json: text,
    })
}

fn run_replan(
    robots: &[String],
    paths: &[PathBuf],
    prefix: &str,
    timeout: Duration,
    wait: bool,
) -> Result<ExitCode, CliError> {
    if robots.len() != paths.len() {
        return Err(CliError::bad_input(format!(
            "{} --robot but {} --path: give one path per robot",
            robots.len(),
            paths.len()
        )));
    }
    let changes = robots
        .iter()
        .zip(paths)
        .map(|(robot, path)| read_change(robot, path))
        .collect::<Result<Vec<_>, _>>()?;
    let names = ServiceNames::new(prefix).map_err(CliError::bad_input)?;
    // No answer (no planner, timeout, iceoryx2, unencodable request): unusable input.
    let answer = replan::request_replan(&names, &changes, timeout).map_err(CliError::bad_input)?;
    println!("{}", replan::describe_answer(&answer));
    if answer.outcome != REPLAN_ACCEPTED {
        return Ok(ExitCode::from(EXIT_INVALID));
    }
    if !wait {
        return Ok(ExitCode::SUCCESS);
    }
    // Neither a take-over nor a refusal (no executor, timeout): unusable, like no answer.
    let takeover = replan::follow_takeover(&names, answer.schedule_id, timeout)
        .map_err(CliError::bad_input)?;
    println!("{}", replan::describe_takeover(&takeover));
    Ok(match takeover {
        replan::Takeover::TookOver { .. } => ExitCode::SUCCESS,
        replan::Takeover::GivenUp { .. } => ExitCode::from(EXIT_INVALID),
    })
}

/// Lists violations and returns the "invalid" exit status.
fn print_invalid<V: std::fmt::Display>(violations: &[V]) -> ExitCode {
    println!("invalid: {} violation(s)", violations.len());
    for v in violations {
        println!("  {v}");
    }
    ExitCode::from(EXIT_INVALID)
}
