//! Planning a fleet end to end (`kinofleet-planner plan`): zones, segments, a heuristic
//! schedule, the crossing order of the setpoint model (the continuous-velocity upper bound), the
//! lower bound, and the synthesis of every robot's bang-off-bang profile. The schedule is checked by the
//! independent validator before it is returned: one that fails its own check is a bug and is
//! reported as such, never output.

use crate::check::{self, DEFAULT_TIME_STEP};
use crate::coordination::free_speeds;
use crate::coordination::heuristic::{greedy_schedule, search_release_orders};
use crate::coordination::kinodynamic::{self, KinodynamicBound, KinodynamicConfig, Orders};
use crate::coordination::lp::{Backend, SolveError, SolveSettings, SolveStatus};
use crate::coordination::precedence::{SearchObjective, improve_critical_path, search_free_zones};
use crate::coordination::strategy::solve_exactly;
use crate::coordination::{
    Assignment, CoordinationProblem, CoordinationSolution, PartialOrder, ProblemError,
    RemainderStarts, TimingModel,
};
use crate::parallel::{cores, map_on_threads};
use crate::segments::Segmentation;
use crate::timing::{SynthesisError, synthesize};
use crate::zones::{ZoneConfig, ZoneSet, compute_zones};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{Phase, RobotScheduleDoc, SCHEDULE_FORMAT, ScheduleDoc};
use kinofleet_shared::fleet::Robot;
use kinofleet_shared::profile::{Profile, ProfileError};
use std::borrow::Cow;
use std::time::{Duration, Instant};

/// Which model chooses the crossing order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OrderModel {
    /// The setpoint MILP (`planner/METHOD.md`'s upper-bound model).
    #[default]
    Setpoint,
    /// The instantaneous MILP (infinite acceleration) picks the order; the setpoint model then
    /// times it (a linear program), so the profiles still have continuous velocity.
    Instantaneous,
}

/// Which model gives the lower bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BoundModel {
    /// Segment times from the single-robot speed ceiling (tighter; default).
    #[default]
    Ceiling,
    /// The paper's improved instantaneous model.
    Improved,
    /// No bound MILP, only the structural bounds (replanning, where time is short).
    StructuralOnly,
}

/// Settings of a planning run.
#[derive(Debug, Clone)]
pub struct PlanConfig {
    /// Zone sampling.
    pub zones: ZoneConfig,
    /// Order model.
    pub model: OrderModel,
    /// Lower-bound model.
    pub bound: BoundModel,
    /// Solver settings (the order and the bound program each get the full time limit).
    pub solver: SolveSettings,
    /// Tracking-error budget, metres: robot footprints are grown by this much for planning,
    /// so robots that stay within it of their setpoints never touch (0: the paper's model).
    pub tracking_margin: f64,
    /// Run the independent check on the result (replanning checks the joined schedule
    /// instead).
    pub self_check: bool,
}

impl Default for PlanConfig {
    fn default() -> Self {
        PlanConfig {
            zones: ZoneConfig::default(),
            model: OrderModel::default(),
            bound: BoundModel::default(),
            solver: SolveSettings {
                backend: Backend::default(),
                time_limit: Duration::from_secs(30),
                mip_gap: 0.0,
            },
            tracking_margin: 0.0,
            self_check: true,
        }
    }
}

/// A stage of planning, reported to a progress callback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Computing collision zones.
    Zones,
    /// Finding a heuristic schedule.
    Heuristic,
    /// Choosing the crossing order (precedence search, then the MILP if needed).
    Order,
    /// Proving the lower bound.
    Bound,
    /// Synthesising and checking profiles.
    Profiles,
    /// Planning again over finer zones ([`refine_zones`]); the stages above follow once more.
    Refinement,
}

impl Stage {
    /// Label for progress output.
    pub fn label(self) -> &'static str {
        match self {
            Stage::Zones => "collision zones",
            Stage::Heuristic => "heuristic schedule",
            Stage::Order => "crossing order",
            Stage::Bound => "lower bound",
            Stage::Profiles => "profiles and check",
            Stage::Refinement => "starting",
        }
    }
}

/// What planning reports as it goes, to a progress callback.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Progress {
    /// A stage starts.
    Stage(Stage),
    /// A valid (setpoint-model) schedule better than any before: its makespan, s. The
    /// heuristic's comes first, then each the order search improves on.
    Schedule(f64),
    /// A proven lower bound on the makespan, s: the structural one first, the program's when
    /// it is solved.
    Bound(f64),
}

/// Why planning failed.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The scenario admits no schedule under the zone model (contradictory start/goal rules).
    #[error("infeasible scenario: {0}")]
    Infeasible(#[from] ProblemError),
    /// No schedule avoids the moving obstacles.
    #[error(
        "infeasible scenario: no schedule keeps every robot clear of the moving obstacles ({0})"
    )]
    NoScheduleFound(SolveError),
    /// The order search was exhausted without a schedule: no crossing order of the zones
    /// admits one (replanning).
    #[error(
        "infeasible: no crossing order of the collision zones admits a schedule (search exhausted); robots moving at the switch that cannot stop before a zone they would have to yield at, or moving obstacles, can make it so"
    )]
    NoCrossingOrder,
    /// No realisable order was found within the MILP time limit (replanning's budget).
    #[error("no collision-free order found within the {0:?} planning budget")]
    OutOfTime(Duration),
    /// The order MILP failed.
    #[error("the {model} MILP failed: {error}")]
    Solver {
        /// The model.
        model: &'static str,
        /// The failure.
        error: SolveError,
    },
    /// Profile synthesis failed (a bug: please report).
    #[error(
        "internal error: profile synthesis failed for robot {robot:?}, segment {segment}: {error}"
    )]
    Synthesis {
        /// Robot id.
        robot: String,
        /// Segment index.
        segment: usize,
        /// The failure.
        error: SynthesisError,
    },
    /// A synthesised profile broke `shared/FORMATS.md` (a bug: please report).
    #[error("internal error: robot {robot:?}'s synthesised profile is invalid: {error}")]
    Profile {
        /// Robot id.
        robot: String,
        /// The broken rule.
        error: ProfileError,
    },
    /// The tracking margin is unusable.
    #[error("tracking margin {margin} m: {error}")]
    TrackingMargin {
        /// The margin.
        margin: f64,
        /// Why.
        error: kinofleet_shared::geometry::FootprintError,
    },
    /// The schedule failed the independent check (a bug: please report).
    #[error("internal error: the planned schedule fails its own check: {0}")]
    FailedOwnCheck(String),
    /// The order bound's program gave no bound.
    #[error("order bound: {0}")]
    OrderBound(String),
    /// Free boundary speeds: the kinodynamic program failed.
    #[error("free speeds: {0}")]
    FreeSpeeds(#[from] free_speeds::FreeSpeedError),
}

/// Wall time of each stage.
#[derive(Debug, Clone, Default)]
pub struct StageTimes {
    /// Zones and segments.
    pub zones: Duration,
    /// Heuristic.
    pub heuristic: Duration,
    /// Crossing order (search or MILP, and compaction).
    pub order: Duration,
    /// Lower bound.
    pub bound: Duration,
    /// Synthesis.
    pub synthesis: Duration,
    /// Independent check.
    pub check: Duration,
}

/// A planned fleet.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The schedule document (`shared/FORMATS.md`).
    pub schedule: ScheduleDoc,
    /// The zones it was planned on.
    pub zones: ZoneSet,
    /// The segments.
    pub segments: Segmentation,
    /// Makespan of the heuristic schedule (the MILP horizon), s; `None` when none ran (a
    /// replan's order search needs none).
    pub heuristic_makespan: Option<f64>,
    /// How the crossing order was found (precedence search or MILP), with its makespan, status,
    /// bound and the number of undecided zones (binaries).
    pub order: CoordinationSolution,
    /// The lower-bound program's result (precedence search or MILP), if it ran to a solution.
    pub bound: Option<CoordinationSolution>,
    /// The proven lower bound, s.
    pub lower_bound: f64,
    /// Relative gap `(makespan - lower_bound) / makespan`.
    pub gap: f64,
    /// Stage times.
    pub times: StageTimes,
    /// With a [`WarmStart`]: how the order search went (`None` without one: the MILP chose).
    pub order_search: Option<OrderSearch>,
    /// After [`prove_order_bound`]: the lower bound on any motion keeping this schedule's
    /// crossing order (how much free boundary speeds could still win).
    pub order_bound: Option<KinodynamicBound>,
    /// After [`shorten_with_free_speeds`]: how free boundary speeds did.
    pub free_speeds: Option<FreeSpeedOutcome>,
    /// After [`refine_zones`]: how planning over finer zones did.
    pub refinement: Option<Refinement>,
}

/// What replanning hands the planner besides the fleet: the zones, already computed, and the
/// running schedule's crossing order where it still applies. The order is then chosen by the
/// precedence-graph search (see `search_order`), not by the MILP.
#[derive(Debug, Clone)]
pub struct WarmStart {
    /// Zones on the fleet grown by the tracking margin.
    pub zones: ZoneSet,
    /// Per zone (indices of `zones`): `Some(true)` if the zone's robot passes first in the
    /// running schedule, `Some(false)` if the other party does, `None` where the running
    /// schedule says nothing (a changed robot takes part).
    pub keep: Vec<Option<bool>>,
    /// Time for improving the kept-order schedule by local search (zero: none).
    pub improve: Duration,
    /// Per robot, the arc length it will pass whatever the schedule says
    /// ([`Segmentation::committed`]; empty: none).
    pub committed: Vec<f64>,
    /// How the remainder's robots start: ready to stop, or standing a while first.
    pub starts: RemainderStarts,
}

/// How a replan's order search went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrderSearch {
    /// Whether the running order could be kept for unchanged robots (otherwise the whole
    /// order was searched).
    pub kept_running_order: bool,
    /// Makespan of the first schedule: the best keeping the running order, else the best of
    /// the whole search, s.
    pub first_makespan: f64,
    /// Makespan after the local search, s.
    pub improved_makespan: f64,
    /// Local-search steps that improved it.
    pub steps: usize,
    /// Branch-and-bound nodes of the first search.
    pub nodes: usize,
    /// Whether the local search proved the makespan optimal for the whole order problem.
    pub proven_optimal: bool,
}

/// Plans `fleet`. `progress` is told when each stage starts, of every better schedule and of
/// every bound.
pub fn plan(
    fleet: &Fleet,
    config: &PlanConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Plan, PlanError> {
    plan_observed(fleet, config, Observers::new(progress), None)
}

/// Like [`plan`], and hands `on_schedule` every checked schedule document it has before the
/// final one: the heuristic's, then the chosen order's when that differs, each while the lower
/// bound is still being proven. These documents passed the independent check; they carry no
/// `lower_bound` and their stats say `"provisional": true`.
///
/// When to use: a caller that must have a usable schedule as early as possible, or must not
/// lose one if it is stopped during the bound (`kinofleet-planner plan -o` writes each).
pub fn plan_anytime(
    fleet: &Fleet,
    config: &PlanConfig,
    progress: &(dyn Fn(Progress) + Sync),
    on_schedule: &(dyn Fn(&ScheduleDoc) + Sync),
) -> Result<Plan, PlanError> {
    let observers = Observers {
        progress,
        on_schedule: Some(on_schedule),
    };
    plan_observed(fleet, config, observers, None)
}

/// Like [`plan`], from a replan's [`WarmStart`] when given: its zones are used as they are, no
/// heuristic runs, and the order is chosen by the precedence-graph search keeping the running
/// order where it applies (`search_order`).
pub fn plan_with_zones(
    fleet: &Fleet,
    config: &PlanConfig,
    progress: &(dyn Fn(Progress) + Sync),
    warm: Option<WarmStart>,
) -> Result<Plan, PlanError> {
    plan_observed(fleet, config, Observers::new(progress), warm)
}

/// Who hears of a plan as it goes.
#[derive(Clone, Copy)]
struct Observers<'a> {
    /// Told of stages, schedules and bounds.
    progress: &'a (dyn Fn(Progress) + Sync),
    /// Handed each checked provisional document ([`plan_anytime`]).
    on_schedule: Option<&'a (dyn Fn(&ScheduleDoc) + Sync)>,
}

impl<'a> Observers<'a> {
    /// Progress only.
    fn new(progress: &'a (dyn Fn(Progress) + Sync)) -> Observers<'a> {
        Observers {
            progress,
            on_schedule: None,
        }
    }

    /// Hands `checked` to `on_schedule`, marked provisional, saying which schedule it is.
    fn provisional(&self, checked: &CheckedDocument, from: &str) {
        if let Some(sink) = self.on_schedule {
            sink(&provisional_copy(&checked.document, from));
        }
    }
}

/// `doc` as a provisional document ([`plan_anytime`]): no lower bound, and stats that say
/// `"provisional": true` and which schedule it is (`from`).
pub fn provisional_copy(doc: &ScheduleDoc, from: &str) -> ScheduleDoc {
    ScheduleDoc {
        lower_bound: None,
        stats: Some(serde_json::json!({ "provisional": true, "from": from })),
        ..doc.clone()
    }
}

/// The stages: [`planning_fleet`] (footprints grown by the tracking margin), zones and
/// segments, the order (`choose_order`) with its profiles and check (`checked_document`)
/// while the lower bound (`prove_bound`) is proven beside them, then the final document.
fn plan_observed(
    fleet: &Fleet,
    config: &PlanConfig,
    observers: Observers<'_>,
    warm: Option<WarmStart>,
) -> Result<Plan, PlanError> {
    let fleet = &planning_fleet(fleet, config)?;
    let mut times = StageTimes::default();
    (observers.progress)(Progress::Stage(Stage::Zones));
    let started = Instant::now();
    let (zones, keep, committed, starts) = match warm {
        Some(w) => (w.zones, Some((w.keep, w.improve)), w.committed, w.starts),
        None => (
            compute_zones(fleet, &config.zones),
            None,
            Vec::new(),
            RemainderStarts::default(),
        ),
    };
    let segments = Segmentation::committed(fleet, &zones, &committed);
    times.zones = started.elapsed();

    let setpoint =
        CoordinationProblem::for_remainder(fleet, &segments, TimingModel::Setpoint, &starts)?;
    let Ordered {
        chosen,
        checked,
        bound: (bound, structural_bound),
    } = order_and_bound(
        Planning {
            fleet,
            segments: &segments,
            setpoint: &setpoint,
            config,
        },
        keep,
        observers,
        &mut times,
    )?;
    times.synthesis = checked.synthesis;
    times.check = checked.check;
    let mut schedule = checked.document;
    let makespan = schedule.makespan;
    let milp_bound = bound.as_ref().and_then(|b| b.best_bound).unwrap_or(0.0);
    let lower_bound = milp_bound.max(structural_bound).min(makespan);
    schedule.lower_bound = Some(lower_bound);
    let gap = relative_gap(makespan, lower_bound);
    let mut plan = Plan {
        schedule,
        zones,
        segments,
        heuristic_makespan: chosen.heuristic_makespan,
        order: chosen.solution,
        bound,
        lower_bound,
        gap,
        times,
        order_search: chosen.search,
        order_bound: None,
        free_speeds: None,
        refinement: None,
    };
    plan.schedule.stats = Some(stats_json(&plan, config));
    Ok(plan)
}

/// What every stage after the zones works on: the fleet as planned, its segments, the
/// setpoint problem over them and the settings.
#[derive(Clone, Copy)]
struct Planning<'a> {
    /// The fleet, footprints grown by the tracking margin.
    fleet: &'a Fleet,
    /// Its paths cut at every zone end.
    segments: &'a Segmentation,
    /// The setpoint problem (the upper-bound model) over them.
    setpoint: &'a CoordinationProblem,
    /// The settings.
    config: &'a PlanConfig,
}

/// The lower bound of `problem` that needs no program: its structural bound (each robot alone,
/// each shared-core clique) and, unless that already reaches `target` (a schedule's makespan)
/// or `config` asks for the structural bound alone (a replan, where time is short), the
/// sequence bound of its cliques ([`CoordinationProblem::sequence_bound`]: about 1.2 s
/// on an 18-robot hub).
fn floor_of(problem: &CoordinationProblem, config: &PlanConfig, target: f64) -> f64 {
    let structural = problem.structural_bound();
    match config.bound {
        _ if structural >= target - 1e-9 => structural,
        BoundModel::StructuralOnly => structural,
        BoundModel::Ceiling | BoundModel::Improved => structural.max(problem.sequence_bound()),
    }
}

impl Planning<'_> {
    /// The setpoint problem's zones timed by `model`, every robot leaving at once.
    fn retimed(&self, model: TimingModel) -> Result<CoordinationProblem, PlanError> {
        Ok(self.setpoint.retimed(self.fleet, self.segments, model)?)
    }
}

/// A schedule document synthesised from a timed order and checked, before its lower bound is
/// known.
struct CheckedDocument {
    /// Profiles and makespan; no lower bound or stats yet.
    document: ScheduleDoc,
    /// Wall time of the synthesis.
    synthesis: Duration,
    /// Wall time of the independent check.
    check: Duration,
}

/// Stage profiles: every robot's phases from `timed`, in a document that passed the
/// independent check (unless `config.self_check` is off).
fn checked_document(
    planning: Planning<'_>,
    timed: &Assignment,
) -> Result<CheckedDocument, PlanError> {
    let (fleet, config) = (planning.fleet, planning.config);
    let started = Instant::now();
    let robots = synthesize_all(planning, timed)?;
    let synthesis = started.elapsed();
    let makespan = robots
        .iter()
        .map(|r| r.phases.last().map_or(0.0, |p| p.t))
        .fold(0.0, f64::max);
    let document = ScheduleDoc {
        format: SCHEDULE_FORMAT.to_string(),
        scenario: fleet.name.clone(),
        model: match config.model {
            OrderModel::Setpoint => "setpoint".to_string(),
            OrderModel::Instantaneous => "setpoint (instantaneous order)".to_string(),
        },
        makespan,
        lower_bound: None,
        robots,
        stats: None,
    };
    let started = Instant::now();
    check_own_schedule(fleet, &document, config)?;
    Ok(CheckedDocument {
        document,
        synthesis,
        check: started.elapsed(),
    })
}

/// Each robot's phases in `robots` (fleet order) as a validated profile of its path, limits
/// and start speed; the first that is not valid, by robot id.
pub fn robot_profiles(
    fleet: &Fleet,
    robots: &[RobotScheduleDoc],
) -> Result<Vec<Profile>, (String, ProfileError)> {
    fleet
        .robots
        .iter()
        .zip(robots)
        .map(|(robot, doc)| {
            robot
                .profile(doc.phases.clone())
                .map_err(|e| (robot.body.id.clone(), e))
        })
        .collect()
}

/// Proves how close `plan`'s motion is to the best any motion with its crossing order could
/// do: the kinodynamic bound with that order fixed
/// ([`crate::coordination::kinodynamic`]), within the solver's time limit; it goes into
/// `plan.order_bound` and the schedule's stats.
pub fn prove_order_bound(
    fleet: &Fleet,
    plan: &mut Plan,
    config: &PlanConfig,
) -> Result<(), PlanError> {
    let fleet = &planning_fleet(fleet, config)?;
    let profiles = robot_profiles(fleet, &plan.schedule.robots)
        .map_err(|(id, e)| PlanError::FailedOwnCheck(format!("robot {id:?}: {e}")))?;
    let settings = KinodynamicConfig {
        sample_step: kinodynamic::DEFAULT_SAMPLE_STEP,
        rounds: kinodynamic::DEFAULT_ROUNDS,
        solve: config.solver.clone(),
    };
    let bound = kinodynamic::lower_bound(
        fleet,
        &plan.zones.zones,
        &profiles,
        &Orders::OfStart,
        &settings,
    )
    .map_err(|e| PlanError::OrderBound(e.to_string()))?;
    plan.order_bound = Some(bound);
    plan.schedule.stats = Some(stats_json(plan, config));
    Ok(())
}

/// The split fill of [`refine_zones`]' zones: every region whose staircase climbs is cut,
/// crossings included (no threshold the fill could straddle).
pub const REFINED_SPLIT_FILL: f64 = f64::INFINITY;

/// A plan whose gap is at most this (or the solver's MIP gap, if larger) counts as proven
/// optimal, and [`refine_zones`] leaves it alone.
pub const PROVEN_GAP: f64 = 1e-6;

/// When [`refine_zones`] plans a fleet again over finer zones.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Refine {
    /// Never: the plan over the configured zones stands.
    Never,
    /// When the plan is not proven optimal over its zones (`plan` and `bench` by default).
    #[default]
    Unproven,
    /// Whenever the zones were cut coarser: a crossing's staircase lets robots pass closer
    /// than its box, and the schedule is often shorter even where the boxes' plan is proven.
    Always,
}

/// A plan in brief: what [`Refinement`] keeps of each of its two plans.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanOutline {
    /// Makespan, s.
    pub makespan: f64,
    /// Proven lower bound, s.
    pub lower_bound: f64,
    /// Number of zones.
    pub zones: usize,
}

impl PlanOutline {
    /// The outline of `plan`.
    pub fn of(plan: &Plan) -> PlanOutline {
        PlanOutline {
            makespan: plan.schedule.makespan,
            lower_bound: plan.lower_bound,
            zones: plan.zones.zones.len(),
        }
    }

    /// Its [`relative_gap`].
    pub fn gap(&self) -> f64 {
        relative_gap(self.makespan, self.lower_bound)
    }

    /// As schedule stats.
    fn json(&self) -> serde_json::Value {
        serde_json::json!({ "makespan": self.makespan, "lower_bound": self.lower_bound, "zones": self.zones })
    }
}

/// How [`refine_zones`] went.
#[derive(Debug, Clone, PartialEq)]
pub struct Refinement {
    /// The plan over the first zones.
    pub coarse: PlanOutline,
    /// The plan over the finer zones, when it succeeded.
    pub refined: Option<PlanOutline>,
    /// Whether the refined plan replaced the first.
    pub taken: bool,
    /// Why planning over the finer zones failed, if it did.
    pub failed: Option<String>,
    /// Wall time.
    pub elapsed: Duration,
}

/// Plans `plan`'s fleet again over finer zones, every climbing region cut into its staircase
/// ([`REFINED_SPLIT_FILL`]), when `when` asks for it ([`needs_refinement`]).
/// The refined plan replaces `plan` when its makespan is shorter, or as short with a smaller
/// gap; `plan` stays otherwise, and when the refined one fails. The outcome goes into
/// `plan.refinement` and the stats. The refined run has `config`'s time limits again.
///
/// Why it is sound: each staircase piece lies inside its region's box, so every schedule that
/// clears the boxes clears the staircases too, and the refined model's optimum is never
/// longer. Its lower bound holds for schedules over the staircases, the zones the refined
/// schedule is checked and executed with.
///
/// When to use: offline planning, where a box kept over a crossing (`--split-fill`) may be
/// what keeps the gap open (cross8's 2.48 % at the default fill). Not in `serve`, whose
/// replans reuse the running plan's zones.
pub fn refine_zones(
    fleet: &Fleet,
    plan: &mut Plan,
    config: &PlanConfig,
    when: Refine,
    progress: &(dyn Fn(Progress) + Sync),
) {
    if !needs_refinement(plan, config, when) {
        return;
    }
    let started = Instant::now();
    progress(Progress::Stage(Stage::Refinement));
    let refined_config = PlanConfig {
        zones: ZoneConfig {
            split_fill: REFINED_SPLIT_FILL,
            ..config.zones
        },
        ..config.clone()
    };
    let mut outcome = Refinement {
        coarse: PlanOutline::of(plan),
        refined: None,
        taken: false,
        failed: None,
        elapsed: Duration::ZERO,
    };
    match self::plan(fleet, &refined_config, progress) {
        Ok(refined) => {
            outcome.refined = Some(PlanOutline::of(&refined));
            outcome.taken = refines(&refined, plan);
            if outcome.taken {
                *plan = refined;
            }
        }
        Err(e) => outcome.failed = Some(e.to_string()),
    }
    outcome.elapsed = started.elapsed();
    plan.refinement = Some(outcome);
    plan.schedule.stats = Some(stats_json(plan, config));
}

/// The split fill `plan`'s zones were cut with: [`REFINED_SPLIT_FILL`] after a taken
/// refinement, else `config`'s.
pub fn split_fill_of(plan: &Plan, config: &PlanConfig) -> f64 {
    if plan.refinement.as_ref().is_some_and(|r| r.taken) {
        REFINED_SPLIT_FILL
    } else {
        config.zones.split_fill
    }
}

/// A schedule's `stats.split_fill`: the number, or [`EVERY_CLIMBING_REGION`] when infinite
/// (JSON has no infinity).
fn split_fill_json(fill: f64) -> serde_json::Value {
    if fill.is_finite() {
        serde_json::json!(fill)
    } else {
        serde_json::json!(EVERY_CLIMBING_REGION)
    }
}

/// `stats.split_fill` of a schedule whose zones cut every climbing region.
pub const EVERY_CLIMBING_REGION: &str = "every climbing region";

/// The split fill a schedule document says its zones were cut with (`stats.split_fill`),
/// if it says.
///
/// When to use: drawing or explaining a schedule with the zones it was planned on (`replay`).
pub fn split_fill_in(doc: &ScheduleDoc) -> Option<f64> {
    match doc.stats.as_ref()?.get("split_fill")? {
        serde_json::Value::String(s) if s == EVERY_CLIMBING_REGION => Some(f64::INFINITY),
        value => value.as_f64().filter(|f| *f >= 0.0),
    }
}

/// Whether [`refine_zones`] would plan `plan` again when `when`: its zones were cut with a
/// lower split fill than [`REFINED_SPLIT_FILL`] and, for [`Refine::Unproven`], it is not
/// proven optimal over them.
pub fn needs_refinement(plan: &Plan, config: &PlanConfig, when: Refine) -> bool {
    let unproven = plan.gap > config.solver.mip_gap.max(PROVEN_GAP);
    config.zones.split_fill < REFINED_SPLIT_FILL
        && match when {
            Refine::Never => false,
            Refine::Unproven => unproven,
            Refine::Always => true,
        }
}

/// Whether `refined` should replace `coarse`: a shorter makespan, or as short with a smaller
/// gap.
fn refines(refined: &Plan, coarse: &Plan) -> bool {
    const SAME: f64 = 1e-9;
    let (r, c) = (refined.schedule.makespan, coarse.schedule.makespan);
    r < c - SAME || (r <= c + SAME && refined.gap < coarse.gap)
}

/// Sequential-LP steps of [`shorten_with_free_speeds`] (on the bundled scenarios the last
/// gain came by step 12).
pub const FREE_SPEED_STEPS: usize = 12;

/// How [`shorten_with_free_speeds`] went.
#[derive(Debug, Clone, PartialEq)]
pub struct FreeSpeedOutcome {
    /// The setpoint schedule's makespan, s.
    pub setpoint_makespan: f64,
    /// The free-speed schedule's makespan when it was taken (valid and shorter), s.
    pub makespan: Option<f64>,
    /// Steps solved.
    pub steps: usize,
    /// Steps that shortened the schedule.
    pub taken: usize,
    /// Why the last step that failed did (`free_speeds::Improvement::failed`).
    pub failed: Option<String>,
    /// Why a shorter schedule was not taken (it failed the independent check: a bug).
    pub rejected: Option<String>,
    /// Wall time.
    pub elapsed: Duration,
}

/// Shortens `plan`'s schedule with free boundary speeds, keeping its crossing order
/// ([`crate::coordination::free_speeds`]), within the solver's time limit. The result
/// replaces the schedule only if it passes the independent check and is shorter; the setpoint
/// schedule stays otherwise. The outcome goes into `plan.free_speeds` and the stats.
pub fn shorten_with_free_speeds(
    fleet: &Fleet,
    plan: &mut Plan,
    config: &PlanConfig,
) -> Result<(), PlanError> {
    let started = Instant::now();
    let fleet = &planning_fleet(fleet, config)?;
    let profiles = robot_profiles(fleet, &plan.schedule.robots)
        .map_err(|(id, e)| PlanError::FailedOwnCheck(format!("robot {id:?}: {e}")))?;
    let zones = &plan.zones.zones;
    let given = kinodynamic::orders_of(fleet, zones, &profiles);
    let settings = KinodynamicConfig {
        sample_step: kinodynamic::DEFAULT_SAMPLE_STEP,
        rounds: kinodynamic::DEFAULT_ROUNDS,
        solve: config.solver.clone(),
    };
    let deadline = started + config.solver.time_limit;
    let improvement = free_speeds::improve(
        fleet,
        zones,
        &profiles,
        &given,
        &settings,
        FREE_SPEED_STEPS,
        deadline,
    );
    let mut outcome = FreeSpeedOutcome {
        setpoint_makespan: plan.schedule.makespan,
        makespan: None,
        steps: improvement.steps,
        taken: improvement.taken,
        failed: improvement.failed,
        rejected: None,
        elapsed: Duration::ZERO,
    };
    if let Some(best) = improvement.best {
        match free_speed_document(fleet, &plan.schedule, best, config) {
            Ok(document) => {
                outcome.makespan = Some(document.makespan);
                take_schedule(plan, document);
            }
            Err(e) => outcome.rejected = Some(e.to_string()),
        }
    }
    outcome.elapsed = started.elapsed();
    plan.free_speeds = Some(outcome);
    plan.schedule.stats = Some(stats_json(plan, config));
    Ok(())
}

/// The schedule document of `best` (the rest as in `setpoint`), each robot's phases validated
/// as a profile and the whole passed through the independent check.
fn free_speed_document(
    fleet: &Fleet,
    setpoint: &ScheduleDoc,
    best: free_speeds::FreeSpeedSchedule,
    config: &PlanConfig,
) -> Result<ScheduleDoc, PlanError> {
    let robots = fleet
        .robots
        .iter()
        .zip(best.phases)
        .map(|(robot, mut phases)| {
            let arrival = phases.pop().map_or(0.0, |p| p.t);
            arrival_document(robot, phases, arrival)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let document = ScheduleDoc {
        model: FREE_SPEED_MODEL.to_string(),
        makespan: best.makespan,
        robots,
        ..setpoint.clone()
    };
    check_own_schedule(fleet, &document, config)?;
    Ok(document)
}

/// The schedule document's `model` for a free-speed schedule.
pub const FREE_SPEED_MODEL: &str = "free speeds (setpoint order)";

/// Makes `document` `plan`'s schedule, with the plan's lower bound and gap.
fn take_schedule(plan: &mut Plan, document: ScheduleDoc) {
    let makespan = document.makespan;
    plan.schedule = ScheduleDoc {
        lower_bound: Some(plan.lower_bound.min(makespan)),
        ..document
    };
    plan.lower_bound = plan.lower_bound.min(makespan);
    plan.gap = relative_gap(makespan, plan.lower_bound);
}

/// The relative gap of a schedule to its proven lower bound: `(makespan - lower_bound) /
/// makespan`, 0 for an empty schedule.
pub fn relative_gap(makespan: f64, lower_bound: f64) -> f64 {
    if makespan > 0.0 {
        (makespan - lower_bound) / makespan
    } else {
        0.0
    }
}

/// The fleet as planned: footprints grown by the tracking margin (the fleet itself at 0).
pub fn planning_fleet<'f>(
    fleet: &'f Fleet,
    config: &PlanConfig,
) -> Result<Cow<'f, Fleet>, PlanError> {
    if config.tracking_margin > 0.0 {
        fleet
            .with_tracking_margin(config.tracking_margin)
            .map(Cow::Owned)
            .map_err(|error| PlanError::TrackingMargin {
                margin: config.tracking_margin,
                error,
            })
    } else {
        Ok(Cow::Borrowed(fleet))
    }
}

/// The crossing order and its earliest timing in the setpoint windows.
struct ChosenOrder {
    /// How the order was found.
    solution: CoordinationSolution,
    /// The order's earliest schedule within the solution's makespan.
    timed: Assignment,
    /// Makespan of the heuristic schedule, when one ran.
    heuristic_makespan: Option<f64>,
    /// With a kept running order: how the search went.
    search: Option<OrderSearch>,
}

/// Stage order: the order of `config.model` (`solve_order`) from the heuristic schedule (from
/// scratch only: it gives the MILP its horizon and start), re-timed so every robot moves as
/// early as it can.
#[allow(clippy::too_many_arguments)]
fn choose_order(
    planning: Planning<'_>,
    heuristic: Option<&Assignment>,
    keep: Option<(Vec<Option<bool>>, Duration)>,
    progress: &(dyn Fn(Progress) + Sync),
    times: &mut StageTimes,
) -> Result<ChosenOrder, PlanError> {
    let Planning {
        fleet,
        setpoint,
        config,
        ..
    } = planning;
    // Without a heuristic schedule (moving obstacles, or robots that start moving, can defeat
    // it) the horizon is a generous guess.
    let horizon = heuristic.map_or_else(|| setpoint.sequential_horizon(), Assignment::makespan);
    let keep = keep.map(|(k, improve)| (PartialOrder::from_zone_orders(setpoint, &k), improve));

    progress(Progress::Stage(Stage::Order));
    let started = Instant::now();
    // A heuristic schedule as short as the floor (the slowest robot alone, the busiest shared
    // core, the best sequence through it) is optimal: nothing for the MILP to find. Its own
    // timing is kept: each robot waits at its start, then drives its fastest, where the
    // earliest re-timing of its order would have followers brake and speed up again at every
    // piece of a lane.
    if let Some(h) =
        heuristic.filter(|h| h.makespan() <= floor_of(setpoint, config, h.makespan()) + 1e-9)
    {
        times.order = started.elapsed();
        return Ok(ChosenOrder {
            solution: CoordinationSolution {
                makespan: h.makespan(),
                assignment: h.clone(),
                status: SolveStatus::Optimal,
                best_bound: Some(h.makespan()),
                elapsed: times.order,
                binaries: setpoint.free_zone_count(),
            },
            timed: h.clone(),
            heuristic_makespan: Some(h.makespan()),
            search: None,
        });
    }
    // The floor's program (up to a second on a large hub) comes out of the search's time.
    let searching = PlanConfig {
        solver: config.solver.remaining_after(started),
        ..config.clone()
    };
    let (solution, search) = solve_order(
        Planning {
            config: &searching,
            ..planning
        },
        horizon,
        heuristic,
        keep.as_ref().map(|(k, improve)| (k, *improve)),
        &|makespan| progress(Progress::Schedule(makespan)),
    )
    .map_err(|e| match setpoint.forced_cycle_error(fleet) {
        Some(cycle) if heuristic.is_none() => PlanError::Infeasible(cycle),
        _ => e,
    })?;
    let timed = match setpoint.compact(&solution.assignment.order, solution.makespan) {
        Ok(c) => c,
        // The heuristic's order (kept when the MILP ran out of time) must be realisable in
        // the setpoint windows; if it is not, there is no schedule within the budget.
        Err(_) if solution.binaries == 0 && solution.status == SolveStatus::TimeLimit => {
            return Err(PlanError::OutOfTime(config.solver.time_limit));
        }
        Err(_) => solution.assignment.clone(),
    };
    times.order = started.elapsed();
    Ok(ChosenOrder {
        solution,
        timed,
        heuristic_makespan: heuristic.map(Assignment::makespan),
        search,
    })
}

/// The share of the time limit the release-order search may take before the order search.
const RELEASE_SEARCH_SHARE: u32 = 10;

/// The most time the release-order search takes, whatever the time limit.
const MAX_RELEASE_SEARCH: Duration = Duration::from_secs(2);

/// What the order stage hands on: the chosen order, its checked document and the bound.
struct Ordered {
    /// The crossing order and its timing.
    chosen: ChosenOrder,
    /// Its profiles, checked.
    checked: CheckedDocument,
    /// The lower-bound program's result and the structural bound.
    bound: (Option<CoordinationSolution>, f64),
}

/// Stages heuristic, order, profiles and bound: the heuristic schedule, then the lower bound
/// proven on a second thread while this one chooses the order and makes its checked
/// document (`order_and_document`).
fn order_and_bound(
    planning: Planning<'_>,
    keep: Option<(Vec<Option<bool>>, Duration)>,
    observers: Observers<'_>,
    times: &mut StageTimes,
) -> Result<Ordered, PlanError> {
    let Planning {
        setpoint, config, ..
    } = planning;
    let progress = observers.progress;
    progress(Progress::Stage(Stage::Heuristic));
    let started = Instant::now();
    let heuristic = match keep {
        Some(_) => None,
        None => greedy_schedule(setpoint),
    };
    if let Some(h) = &heuristic {
        progress(Progress::Schedule(h.makespan()));
    }
    let heuristic = heuristic.map(|h| {
        let budget = (config.solver.time_limit / RELEASE_SEARCH_SHARE).min(MAX_RELEASE_SEARCH);
        let first = h.makespan();
        let better = search_release_orders(setpoint, h, Instant::now() + budget);
        if better.makespan() < first {
            progress(Progress::Schedule(better.makespan()));
        }
        better.schedule
    });
    times.heuristic = started.elapsed();
    let (ordered, bound) = std::thread::scope(|scope| {
        let beside = heuristic
            .as_ref()
            .map(|h| scope.spawn(|| timed_bound(planning, h, progress)));
        let ordered = order_and_document(planning, heuristic.as_ref(), keep, observers, times);
        progress(Progress::Stage(Stage::Bound));
        let bound = match (beside, &ordered) {
            (Some(handle), _) => handle
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic)),
            (None, Ok((chosen, _))) => timed_bound(planning, &chosen.timed, progress),
            (None, Err(_)) => Ok(Default::default()),
        };
        (ordered, bound)
    });
    let (chosen, checked) = ordered?;
    let (bound, bound_time) = bound?;
    times.bound = bound_time;
    Ok(Ordered {
        chosen,
        checked,
        bound,
    })
}

/// The order (`choose_order`) and its checked document. With an `on_schedule` observer the
/// heuristic's schedule is synthesised and checked first and handed over before the order is
/// chosen; the chosen order's document is handed over too when it differs. When the order
/// keeps the heuristic's timing its document is made once.
fn order_and_document(
    planning: Planning<'_>,
    heuristic: Option<&Assignment>,
    keep: Option<(Vec<Option<bool>>, Duration)>,
    observers: Observers<'_>,
    times: &mut StageTimes,
) -> Result<(ChosenOrder, CheckedDocument), PlanError> {
    let profiles = |timed: &Assignment| {
        (observers.progress)(Progress::Stage(Stage::Profiles));
        checked_document(planning, timed)
    };
    let early = match heuristic.filter(|_| observers.on_schedule.is_some()) {
        Some(h) => {
            let checked = profiles(h)?;
            observers.provisional(&checked, "heuristic");
            Some(checked)
        }
        None => None,
    };
    let chosen = choose_order(planning, heuristic, keep, observers.progress, times)?;
    let checked = match early {
        Some(checked) if heuristic == Some(&chosen.timed) => checked,
        _ => {
            let checked = profiles(&chosen.timed)?;
            observers.provisional(&checked, "order");
            checked
        }
    };
    Ok((chosen, checked))
}

/// [`prove_bound`] from `start`, with its wall time.
fn timed_bound(
    planning: Planning<'_>,
    start: &Assignment,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<((Option<CoordinationSolution>, f64), Duration), PlanError> {
    let started = Instant::now();
    let bound = prove_bound(planning, start, progress)?;
    Ok((bound, started.elapsed()))
}

/// Stage bound: the lower-bound program of `config.bound` (the `setpoint` problem's zones
/// timed by the bound's model, every robot leaving at once), solved exactly within the time
/// limit from the chosen schedule, and the bound that needs no solve ([`floor_of`]: each robot
/// alone, each shared-core clique and its best sequence).
fn prove_bound(
    planning: Planning<'_>,
    timed: &Assignment,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<(Option<CoordinationSolution>, f64), PlanError> {
    let config = planning.config;
    let bound_model = match config.bound {
        BoundModel::Ceiling => TimingModel::Ceiling,
        BoundModel::Improved => TimingModel::Improved,
        BoundModel::StructuralOnly => TimingModel::Instantaneous,
    };
    let started = Instant::now();
    let problem = planning.retimed(bound_model)?;
    let structural = floor_of(&problem, config, timed.makespan());
    progress(Progress::Bound(structural));
    // A schedule as short as that bound needs no program to prove it.
    let bound = (config.bound != BoundModel::StructuralOnly
        && timed.makespan() > structural + 1e-9)
        .then(|| {
            solve_exactly(
                &problem,
                timed.makespan(),
                Some(timed),
                // The floor's program comes out of the search's time.
                &config.solver.remaining_after(started),
                // A bound needs the shortest makespan only.
                SearchObjective::Makespan,
                &|_| {},
            )
            .ok()
        })
        .flatten();
    if let Some(proven) = bound.as_ref().and_then(|b| b.best_bound) {
        progress(Progress::Bound(proven.max(structural)));
    }
    Ok((bound, structural))
}

/// Stage check: the independent validator on the finished schedule (unless the caller checks
/// a joined schedule instead); a schedule that fails it is a bug and never returned.
fn check_own_schedule(
    fleet: &Fleet,
    document: &ScheduleDoc,
    config: &PlanConfig,
) -> Result<(), PlanError> {
    if !config.self_check {
        return Ok(());
    }
    let report = check::check(fleet, document, DEFAULT_TIME_STEP);
    if report.is_valid() {
        Ok(())
    } else {
        Err(PlanError::FailedOwnCheck(report.first_violations(3)))
    }
}

/// A replan's order search, on the precedence graph (no solver): the zones the running order
/// fixes stay as they are and a branch and bound over the free ones finds the shortest
/// makespan keeping them; if keeping them admits no schedule, the same search runs over every
/// zone. Then a local search over the orders on the critical path
/// ([`improve_critical_path`]) wins back what keeping costs, for at most `improve`. An
/// exhausted search without a schedule proves there is none.
fn search_order(
    fleet: &Fleet,
    setpoint: &CoordinationProblem,
    keep: &PartialOrder,
    improve: Duration,
    config: &PlanConfig,
) -> Result<(CoordinationSolution, OrderSearch), PlanError> {
    let started = Instant::now();
    let deadline = started + config.solver.time_limit;
    let mut kept_running_order = true;
    let mut found = search_free_zones(setpoint, keep, deadline);
    if found.best.is_none() {
        kept_running_order = false;
        found = search_free_zones(setpoint, &PartialOrder::open(setpoint), deadline);
    }
    let first = match found.best {
        Some(first) => first,
        None if found.complete => {
            return Err(match setpoint.forced_cycle_error(fleet) {
                Some(cycle) => PlanError::Infeasible(cycle),
                None => PlanError::NoCrossingOrder,
            });
        }
        None => return Err(PlanError::OutOfTime(config.solver.time_limit)),
    };
    let first_makespan = first.makespan();
    let improved = improve_critical_path(setpoint, first, Instant::now() + improve);
    let makespan = improved.assignment.makespan();
    let report = OrderSearch {
        kept_running_order,
        first_makespan,
        improved_makespan: makespan,
        steps: improved.steps,
        nodes: found.nodes,
        proven_optimal: improved.proven_optimal,
    };
    let solution = CoordinationSolution {
        makespan,
        assignment: improved.assignment,
        status: if improved.proven_optimal {
            SolveStatus::Optimal
        } else {
            SolveStatus::TimeLimit
        },
        best_bound: improved.proven_optimal.then_some(makespan),
        elapsed: started.elapsed(),
        binaries: keep.free_count(),
    };
    Ok((solution, report))
}

/// Chooses the order of `config.model` (exactly: [`solve_exactly`], the precedence search
/// first, the MILP if it is not exhausted); for the instantaneous model its order is then timed
/// with the setpoint windows. With a kept running order (replanning) the setpoint search starts
/// from it.
fn solve_order(
    planning: Planning<'_>,
    horizon: f64,
    heuristic: Option<&Assignment>,
    keep: Option<(&PartialOrder, Duration)>,
    on_schedule: &(dyn Fn(f64) + Sync),
) -> Result<(CoordinationSolution, Option<OrderSearch>), PlanError> {
    let Planning {
        fleet,
        setpoint,
        config,
        ..
    } = planning;
    if let Some((keep, improve)) = keep.filter(|_| config.model == OrderModel::Setpoint) {
        return search_order(fleet, setpoint, keep, improve, config)
            .map(|(solution, report)| (solution, Some(report)));
    }
    let setpoint_milp = || {
        let objective = SearchObjective::MakespanThenArrivals;
        solve_exactly(
            setpoint,
            horizon,
            heuristic,
            &config.solver,
            objective,
            on_schedule,
        )
        .or_else(|error| match (error, heuristic) {
            // Out of time before the solver had its own solution: the heuristic's
            // schedule is feasible, keep it (replanning runs on a deadline).
            (SolveError::NoSolutionInTime, Some(h)) => Ok(CoordinationSolution {
                makespan: h.makespan(),
                assignment: h.clone(),
                status: SolveStatus::TimeLimit,
                best_bound: None,
                elapsed: config.solver.time_limit,
                binaries: 0,
            }),
            (error, _) => Err(error),
        })
        .map_err(|error| match (error, heuristic) {
            (SolveError::Infeasible, None) => PlanError::NoScheduleFound(SolveError::Infeasible),
            (error, _) => PlanError::Solver {
                model: "setpoint",
                error,
            },
        })
    };
    let solution = match config.model {
        OrderModel::Setpoint => setpoint_milp(),
        OrderModel::Instantaneous => {
            let instantaneous = planning.retimed(TimingModel::Instantaneous)?;
            let chosen = instantaneous
                .solve(horizon, heuristic, &config.solver)
                .map_err(|error| PlanError::Solver {
                    model: "instantaneous",
                    error,
                })?;
            // Time that order with the setpoint windows (its earliest schedule). If the
            // setpoint windows cannot realise it, fall back to the setpoint MILP.
            match setpoint.compact(&chosen.assignment.order, horizon) {
                Ok(timed) => Ok(CoordinationSolution {
                    makespan: timed.makespan(),
                    assignment: timed,
                    ..chosen
                }),
                Err(_) => setpoint_milp(),
            }
        }
    };
    solution.map(|s| (s, None))
}

/// Fewest robots worth synthesising on a second core.
const PARALLEL_ROBOTS: usize = 64;

/// Builds every robot's phases from the boundary times, segment by segment; robots are
/// independent, so many share the machine's cores.
fn synthesize_all(
    planning: Planning<'_>,
    a: &Assignment,
) -> Result<Vec<RobotScheduleDoc>, PlanError> {
    let robots: Vec<usize> = (0..planning.fleet.robots.len()).collect();
    map_on_threads(&robots, cores(), PARALLEL_ROBOTS, |&i| {
        synthesize_robot(planning, a, i)
    })
    .into_iter()
    .collect()
}

/// Robot `i`'s phases from the boundary times: a standing start if it has one, each segment
/// in turn (`append_segment`), then its arrival (`arrival_document`).
fn synthesize_robot(
    planning: Planning<'_>,
    a: &Assignment,
    i: usize,
) -> Result<RobotScheduleDoc, PlanError> {
    let robot = &planning.fleet.robots[i];
    let mut phases: Vec<Phase> = Vec::new();
    // A robot that stands at its start first: at rest until it leaves, then its first segment
    // in what remains of that window.
    let standing = planning.setpoint.departure.get(i).copied().unwrap_or(0.0);
    if standing > 0.0 {
        phases.push(Phase {
            t: 0.0,
            s: planning.segments.robots[i].cuts()[0],
            v: 0.0,
            a: 0.0,
        });
    }
    let mut t = standing;
    for k in 0..planning.setpoint.robots[i].segments().len() {
        let stood = if k == 0 { standing } else { 0.0 };
        t += append_segment(planning, a, (i, k), t, stood, &mut phases)?;
    }
    arrival_document(robot, phases, t)
}

/// Appends the phases of robot `i`'s segment `k` (`(i, k)`), entered at time `t` after
/// standing `stood` of its window, to `phases`, merging phases of equal acceleration; its
/// duration.
fn append_segment(
    planning: Planning<'_>,
    a: &Assignment,
    (i, k): (usize, usize),
    t: f64,
    stood: f64,
    phases: &mut Vec<Phase>,
) -> Result<f64, PlanError> {
    let speeds = planning
        .setpoint
        .speeds
        .as_ref()
        .expect("the setpoint problem carries boundary speeds");
    let robot = &planning.fleet.robots[i];
    let cuts = planning.segments.robots[i].cuts();
    let w = planning.setpoint.robots[i].segments()[k];
    // Solver tolerances: keep each duration inside its window.
    let raw = a.times[i][k + 1] - a.times[i][k];
    let duration = raw.max(w.min).min(w.max.unwrap_or(f64::INFINITY)) - stood;
    let profile = synthesize(
        cuts[k + 1] - cuts[k],
        speeds[i][k],
        speeds[i][k + 1],
        duration,
        &robot.dynamics.limits,
    )
    .map_err(|error| PlanError::Synthesis {
        robot: robot.body.id.clone(),
        segment: k,
        error,
    })?;
    let duration = profile.duration;
    profile.append_to(phases, t, cuts[k]);
    Ok(duration)
}

/// `robot`'s schedule entry: `phases` closed by its arrival at rest at time `t`, validated as
/// a profile of its path, limits and start speed.
fn arrival_document(
    robot: &Robot,
    mut phases: Vec<Phase>,
    t: f64,
) -> Result<RobotScheduleDoc, PlanError> {
    let length = robot.body.path.length();
    phases.push(Phase {
        t,
        s: length,
        v: 0.0,
        a: 0.0,
    });
    let phases = robot
        .profile(phases)
        .map_err(|error| PlanError::Profile {
            robot: robot.body.id.clone(),
            error,
        })?
        .phases()
        .to_vec();
    Ok(RobotScheduleDoc {
        id: robot.body.id.clone(),
        length,
        phases,
    })
}

fn stats_json(plan: &Plan, config: &PlanConfig) -> serde_json::Value {
    let secs = |d: Duration| d.as_secs_f64();
    let status = |s: SolveStatus| s.name();
    serde_json::json!({
        "zones": plan.zones.zones.len(),
        "split_fill": split_fill_json(split_fill_of(plan, config)),
        "segments": plan.segments.segment_count(),
        "binaries": plan.order.binaries,
        "backend": config.solver.backend.name(),
        "order_model": match config.model { OrderModel::Setpoint => "setpoint", OrderModel::Instantaneous => "instantaneous" },
        "bound_model": match config.bound { BoundModel::Ceiling => "ceiling", BoundModel::Improved => "improved", BoundModel::StructuralOnly => "structural" },
        "order_status": status(plan.order.status),
        "bound_status": plan.bound.as_ref().map(|b| status(b.status)),
        "proven_optimal": plan.order.status == SolveStatus::Optimal,
        "heuristic_makespan": plan.heuristic_makespan,
        "gap": plan.gap,
        "order_bound": plan.order_bound.as_ref().map(|b| serde_json::json!({
            "bound": b.bound,
            "gap": plan.schedule.makespan / b.bound.max(1e-9) - 1.0,
            "converged": b.converged,
            "rounds": b.rounds,
            "samples": b.samples,
            "time_s": secs(b.elapsed),
        })),
        "refinement": plan.refinement.as_ref().map(|r| serde_json::json!({
            "coarse": r.coarse.json(),
            "refined": r.refined.as_ref().map(PlanOutline::json),
            "taken": r.taken,
            "failed": r.failed,
            "time_s": secs(r.elapsed),
        })),
        "free_speeds": plan.free_speeds.as_ref().map(|f| serde_json::json!({
            "setpoint_makespan": f.setpoint_makespan,
            "makespan": f.makespan,
            "steps": f.steps,
            "taken": f.taken,
            "failed": f.failed,
            "rejected": f.rejected,
            "time_s": secs(f.elapsed),
        })),
        "time_s": {
            "zones": secs(plan.times.zones),
            "heuristic": secs(plan.times.heuristic),
            "order": secs(plan.times.order),
            "bound": secs(plan.times.bound),
            "synthesis": secs(plan.times.synthesis),
            "check": secs(plan.times.check),
        },
    })
}
