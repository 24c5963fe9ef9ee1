//! Hot replanning: new paths for some robots while the whole fleet moves.
//!
//! At a switch time `t_s` every robot's state `(s, v)` is predicted from the running schedule.
//! The remainder of every path from there is planned with the same pipeline (robots start
//! moving: [`Robot::start_speed`](kinofleet_shared::fleet::Robot::start_speed); a robot inside a zone starts inside it, which forces its
//! order; arrived robots and finished moving obstacles stay where they are, as static
//! obstacles; moving obstacles keep their remaining motion). Zones of pairs of unchanged
//! robots are reused (cut at the switch), only pairs involving a changed robot are computed.
//! The remainder's motion is joined to the running schedule's past at `t_s`, so position and
//! velocity are continuous, and the joined schedule is checked independently from `t_s` on.
//!
//! A changed robot's new path starts "from its current position onward": the planner finds
//! the point of the new path nearest to the robot's predicted pose at the switch and drives
//! the new path from there; it must lie within [`JOIN_TOLERANCE`] (heading within
//! [`HEADING_TOLERANCE`]) or the change is refused.
//!
//! The stages of [`replan`], one file each, timed in [`ReplanTimes`]:
//! 1. `validate`: the request names each fleet robot at most once;
//! 2. `remainder`: the fleet cut at the switch, new paths joined (prepare);
//! 3. `zone_reuse`: zones of unchanged pairs taken over, the others computed, all cut at the
//!    switch with the running order (zones);
//! 4. planning the remainder from the kept order (order, profiles: the planner's pipeline);
//! 5. `join`: past and remainder joined into one schedule;
//! 6. `join`: the joined schedule checked from the switch on (check).
//!
//! A replan from the robots' real states takes their [`Measured`] states from an executor
//! status ([`measure`]).

mod client;
mod join;
pub mod measure;
mod remainder;
mod validate;
mod zone_reuse;

pub use client::{
    FollowError, RequestError, Takeover, describe_answer, describe_takeover, follow_takeover,
    request_replan,
};

use crate::coordination::RemainderStarts;
use crate::schedule::{
    BoundModel, OrderSearch, Plan, PlanConfig, PlanError, WarmStart, plan_with_zones,
};
use crate::zones::ZoneSet;
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{PathSpec, ScheduleDoc};
use kinofleet_shared::fleet::BodyError;
use kinofleet_shared::ipc::MAX_PIECES;
use kinofleet_shared::path::{PathError, Pose};
use kinofleet_shared::profile::{MotionState, Profile, ProfileError};
use std::time::{Duration, Instant};

/// Largest distance between a robot's predicted pose at the switch and its new path, m.
pub const JOIN_TOLERANCE: f64 = 0.02;
/// Largest heading difference there, rad.
pub const HEADING_TOLERANCE: f64 = 0.1;
/// Largest curvature jump at the join for car-like robots, 1/m.
const CAR_CURVATURE_JUMP: f64 = 0.01;
/// Remaining path below which a robot counts as arrived, m.
const ARRIVED: f64 = 1e-6;

/// The schedule the fleet is driving, with what replanning needs to continue it.
#[derive(Debug, Clone)]
pub struct RunningPlan {
    /// The fleet with its paths as driven so far (joined paths after replans).
    pub fleet: Fleet,
    /// Its full schedule (schedule time since the first schedule's start).
    pub schedule: ScheduleDoc,
    /// Zones on the full paths (grown by the tracking margin), at least ahead of the last
    /// switch; reused by the next replan.
    pub zones: ZoneSet,
    /// The planning settings.
    pub config: PlanConfig,
}

impl RunningPlan {
    /// The running plan of a fresh `plan` of `fleet`.
    pub fn new(fleet: Fleet, plan: &Plan, config: PlanConfig) -> RunningPlan {
        RunningPlan {
            fleet,
            schedule: plan.schedule.clone(),
            zones: plan.zones.clone(),
            config,
        }
    }

    /// Robot `i`'s planned motion (`None` if the schedule lacks it).
    pub fn profile(&self, i: usize) -> Option<Profile> {
        let robot = &self.fleet.robots[i];
        self.schedule
            .robots
            .iter()
            .find(|r| r.id == robot.body.id)
            .and_then(|r| Profile::new(r.phases.clone(), robot.body.path.length(), None).ok())
    }

    /// Robot `i`'s planned state at schedule time `t`.
    pub fn state_at(&self, i: usize, t: f64) -> MotionState {
        self.profile(i).map_or(
            MotionState {
                s: 0.0,
                v: 0.0,
                a: 0.0,
            },
            |p| p.state_at(t),
        )
    }

    /// Robot `i`'s planned pose at schedule time `t`.
    pub fn pose_at(&self, i: usize, t: f64) -> Pose {
        self.fleet.robots[i]
            .body
            .path
            .pose_at(self.state_at(i, t).s)
    }
}

/// One robot's new path.
#[derive(Debug, Clone, PartialEq)]
pub struct PathChange {
    /// Robot id.
    pub robot: String,
    /// The new path from (about) its current position onward, as `shared/FORMATS.md` describes.
    pub path: PathSpec,
}

/// Why a replan was refused. The running schedule is untouched in every case.
#[derive(Debug, thiserror::Error)]
pub enum ReplanError {
    /// No change given.
    #[error("the request changes no robot")]
    Empty,
    /// The robot is not in the fleet.
    #[error("robot {0:?} is not in the fleet")]
    UnknownRobot(String),
    /// The robot is changed twice.
    #[error("robot {0:?} is changed twice in one request")]
    DuplicateRobot(String),
    /// The new path is malformed.
    #[error("robot {robot:?}: new `path`: {error}")]
    Path {
        /// Robot id.
        robot: String,
        /// The defect.
        error: PathError,
    },
    /// The new path breaks a car-like robot's limits or hits a static obstacle.
    #[error("robot {robot:?}: new path, {where_}: {error}")]
    Body {
        /// Robot id.
        robot: String,
        /// Which part (arc lengths counted from the switch point).
        where_: &'static str,
        /// The defect.
        error: BodyError,
    },
    /// The new path does not pass through the robot's predicted pose at the switch.
    #[error(
        "robot {robot:?}: the new path passes {distance:.3} m from its predicted pose ({x:.3}, {y:.3}, heading {theta:.3} rad) at the switch (t = {t:.3} s), heading off by {heading:.3} rad; it must pass within {JOIN_TOLERANCE} m and {HEADING_TOLERANCE} rad"
    )]
    OffPath {
        /// Robot id.
        robot: String,
        /// Distance to the nearest point of the new path, m.
        distance: f64,
        /// Heading difference there, rad.
        heading: f64,
        /// Predicted x, m.
        x: f64,
        /// Predicted y, m.
        y: f64,
        /// Predicted heading, rad.
        theta: f64,
        /// Switch time, s.
        t: f64,
    },
    /// The new path ends at (or before) the switch point.
    #[error("robot {robot:?}: the new path ends before the robot's position at the switch")]
    NothingAhead {
        /// Robot id.
        robot: String,
    },
    /// A car-like robot's curvature would jump at the join.
    #[error(
        "robot {robot:?}: curvature jumps from {before:.4} to {after:.4} 1/m where the new path joins; a car needs a curvature-continuous join"
    )]
    CurvatureJump {
        /// Robot id.
        robot: String,
        /// Curvature of the old path at the switch.
        before: f64,
        /// Curvature of the new path at the join.
        after: f64,
    },
    /// The joined path has more pieces than a schedule message carries.
    #[error(
        "robot {robot:?}: the joined path has {pieces} pieces; a schedule carries {MAX_PIECES}"
    )]
    TooManyPieces {
        /// Robot id.
        robot: String,
        /// Pieces needed.
        pieces: usize,
    },
    /// A moving obstacle's remaining motion cannot be cut at the switch (its phases break the
    /// profile rules from there on).
    #[error("moving obstacle {obstacle:?}: its motion cannot be cut at t = {t:.3} s: {error}")]
    ObstacleCut {
        /// Obstacle id.
        obstacle: String,
        /// Switch time, s.
        t: f64,
        /// The broken rule.
        error: ProfileError,
    },
    /// No collision-free continuation exists (or planning failed).
    #[error("no schedule for the changed fleet: {0}")]
    Plan(#[from] PlanError),
    /// The joined schedule fails the independent check (a bug: please report).
    #[error("internal error: the joined schedule fails its check: {0}")]
    Check(String),
}

/// Stage times of one replan.
#[derive(Debug, Clone, Copy, Default)]
pub struct ReplanTimes {
    /// Predicting states, cutting and joining paths, building the remainder fleet.
    pub prepare: Duration,
    /// Zones of pairs involving changed robots.
    pub zones: Duration,
    /// Crossing order (precedence search, local search) and compaction.
    pub order: Duration,
    /// Profile synthesis.
    pub synthesis: Duration,
    /// Checking the joined schedule from the switch on.
    pub check: Duration,
}

/// Time a replan may spend choosing the crossing order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OrderBudget {
    /// For the first schedule: the search keeping the running order for unchanged robots (or
    /// over every zone when keeping it admits no schedule).
    pub search: Duration,
    /// For improving a kept-order schedule by local search (zero: take it as found).
    pub improve: Duration,
}

impl OrderBudget {
    /// The same time for both.
    pub fn uniform(budget: Duration) -> OrderBudget {
        OrderBudget {
            search: budget,
            improve: budget,
        }
    }
}

/// A successful replan.
#[derive(Debug, Clone)]
pub struct Replanned {
    /// The new running plan (joined paths and schedule).
    pub running: RunningPlan,
    /// Schedule time of the switch, s.
    pub switch_time: f64,
    /// Stage times.
    pub times: ReplanTimes,
    /// Zones taken over from the running plan.
    pub zones_reused: usize,
    /// Zones computed anew.
    pub zones_recomputed: usize,
    /// How the order search went, makespans in schedule time.
    pub order_search: Option<OrderSearch>,
    /// Robots moving at the switch that the schedule has ready to stop before the zones ahead
    /// (the fallback when no crossing order admits a schedule at their largest speeds; empty
    /// otherwise).
    pub ready_to_stop: Vec<String>,
}

/// Where a robot will be at the switch, from the executor's status (its commanded progress),
/// when that differs from the running schedule's prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Measured {
    /// Following its schedule with its own clock `lag` seconds behind the fleet's (it was
    /// held or lagged before): at the switch it is where the schedule is `lag` earlier.
    Behind {
        /// Schedule seconds.
        lag: f64,
    },
    /// Held, lost or paused: commanded at rest at arc length `s`.
    Standing {
        /// Arc length, m.
        s: f64,
    },
    /// Held, lost or paused, and still braking at the switch: commanded to rest at arc
    /// length `s`, which it reaches at schedule time `until` (after the switch). Planned from
    /// rest there like [`Measured::Standing`]; the joined schedule has it brake until then and
    /// leave no earlier.
    Stopping {
        /// Arc length, m.
        s: f64,
        /// Schedule time it comes to rest, s.
        until: f64,
    },
    /// Lost (it stopped reporting): commanded to rest at arc length `s`, reached at schedule
    /// time `until` (before the switch when it already stands). Nobody knows when it will
    /// move again, so it is planned standing there until the rest of the fleet has had the
    /// time the running schedule gave it ([`Remainder::departures`](remainder::Remainder::departures)):
    /// the robots that were ordered after it in zones ahead of it go first, and only those
    /// whose way its footprint blocks keep waiting. When it reports again, `serve` replans it.
    Lost {
        /// Arc length, m.
        s: f64,
        /// Schedule time it comes to rest, s.
        until: f64,
    },
    /// Off its schedule (its command slowed for a late robot ahead, braking for a gate that
    /// stays closed, or held back by its stalled robot), so its clock no longer says where it
    /// is: at the switch at arc length `s`, moving at `v`.
    Moving {
        /// Arc length, m.
        s: f64,
        /// Speed, m/s.
        v: f64,
    },
}

impl Measured {
    /// Robot `i`'s state at schedule time `t_s` given this measurement (`None`: on time).
    pub fn state(
        measured: Option<&Measured>,
        running: &RunningPlan,
        i: usize,
        t_s: f64,
    ) -> MotionState {
        match measured {
            None => running.state_at(i, t_s),
            Some(Measured::Behind { lag }) => running.state_at(i, t_s - lag.max(0.0)),
            Some(
                Measured::Standing { s } | Measured::Stopping { s, .. } | Measured::Lost { s, .. },
            ) => MotionState {
                s: *s,
                v: 0.0,
                a: 0.0,
            },
            Some(Measured::Moving { s, v }) => MotionState {
                s: *s,
                v: *v,
                a: 0.0,
            },
        }
    }
}

/// Replans the fleet of `running` with `changes` from schedule time `switch_time` on.
///
/// The crossing order starts from the running one: zones between unchanged bodies keep their
/// order and only zones of changed robots are chosen (a branch and bound on the precedence
/// graph, sub-millisecond on the 12-robot fleets; the whole order is searched if keeping it
/// admits no schedule), within `budget.search`; then a local search re-decides orders on the
/// critical path, within `budget.improve`.
pub fn replan(
    running: &RunningPlan,
    changes: &[PathChange],
    switch_time: f64,
    budget: OrderBudget,
) -> Result<Replanned, ReplanError> {
    replan_measured(running, changes, switch_time, budget, &[], &[])
}

/// Like [`replan`], predicting each robot's state at the switch from `measured` (per robot of
/// the running fleet; missing or `None`: from the running schedule). The joined schedule's
/// past is then each robot's motion as it really went (its schedule shifted by its lag, or a
/// motion to where it stands), so the executor restarts every clock on it at the switch.
///
/// With no `changes`, the remainder is re-timed from the measured states (the paths stay).
///
/// `committed` (per running robot, arc length of its running path; missing or short of the
/// switch: none) is where each robot will get to whatever the new schedule says: the end of a
/// VDA 5050 vehicle's released base, or the stopping point of an executor's command. The new
/// schedule lets it go first through every zone it enters before that point (the running
/// schedule already does), so the executor or master control never has to refuse it for a
/// stop line the robot has been released past.
///
/// When to use: `serve`, with what the executor's status says of the robots (their delays,
/// who is held); [`replan`] where the fleet runs on time (benchmarks, tests).
pub fn replan_measured(
    running: &RunningPlan,
    changes: &[PathChange],
    switch_time: f64,
    budget: OrderBudget,
    measured: &[Option<Measured>],
    committed: &[f64],
) -> Result<Replanned, ReplanError> {
    let mut times = ReplanTimes::default();
    let t_s = switch_time.max(0.0);
    let started = Instant::now();
    // No change but measurements: the remainder re-timed from where the robots really are.
    let changed = if changes.is_empty() && measured.iter().any(Option::is_some) {
        std::collections::HashMap::new()
    } else {
        validate::validate_changes(&running.fleet, changes)?
    };
    let remainder = remainder::cut_at_switch(running, &changed, t_s, measured)?;
    times.prepare = started.elapsed();

    let started = Instant::now();
    let zone_reuse::ReplanZones {
        full,
        padded_full,
        remainder: cut_zones,
        keep,
        reused,
    } = zone_reuse::reuse_zones(running, &changed, &remainder)?;
    times.zones = started.elapsed();

    let keep = open_zones_of_lost(keep, &cut_zones.zones, &remainder, measured);
    let warm = WarmStart {
        zones: cut_zones,
        keep,
        improve: budget.improve,
        committed: remainder.committed(committed),
        starts: RemainderStarts {
            ready_to_stop: Vec::new(),
            departure: remainder.departures(measured, t_s, others_done(running, measured)),
        },
    };
    // A held robot (measured standing) may be released before the switch; a schedule that
    // needs others ready to stop around it then fails at its take-over, so while one is held
    // the fallback only has robots whose commands are off their schedules (slowing already).
    let held = measured.iter().any(|m| {
        matches!(
            m,
            Some(Measured::Standing { .. } | Measured::Stopping { .. } | Measured::Lost { .. })
        )
    });
    let may_stop: Vec<bool> = remainder
        .robot_index
        .iter()
        .map(|&i| !held || matches!(measured.get(i), Some(Some(Measured::Moving { .. }))))
        .collect();
    let (plan, ready_to_stop) =
        plan_remainder_or_stop(running, &remainder, warm, budget, &may_stop)?;
    times.order = plan.times.heuristic + plan.times.order + plan.times.bound;
    times.synthesis = plan.times.synthesis;

    let started = Instant::now();
    let schedule = join::join_schedule(running, &remainder, &plan.schedule, t_s, measured);
    let margin = running.config.tracking_margin;
    join::check_joined(
        &padded_full,
        &remainder.joined_fleet,
        margin,
        &schedule,
        t_s,
    )?;
    times.check = started.elapsed();
    Ok(Replanned {
        zones_reused: reused,
        zones_recomputed: full.zones.len() - reused,
        running: RunningPlan {
            fleet: remainder.joined_fleet,
            schedule,
            zones: full,
            config: running.config.clone(),
        },
        switch_time: t_s,
        times,
        ready_to_stop: ready_to_stop
            .iter()
            .map(|&i| remainder.fleet.robots[i].body.id.clone())
            .collect(),
        order_search: plan.order_search.map(|k| OrderSearch {
            first_makespan: k.first_makespan + t_s,
            improved_makespan: k.improved_makespan + t_s,
            ..k
        }),
    })
}

/// `keep` (per zone of the remainder, its running order) with the zones of lost robots
/// ([`Measured::Lost`]) open: their running order had them go first where they now stand, so
/// the order search chooses again who passes first.
fn open_zones_of_lost(
    mut keep: Vec<Option<bool>>,
    zones: &[crate::zones::Zone],
    remainder: &remainder::Remainder,
    measured: &[Option<Measured>],
) -> Vec<Option<bool>> {
    let lost = |q: usize| {
        matches!(
            remainder.robot_index.get(q).and_then(|&i| measured.get(i)),
            Some(Some(Measured::Lost { .. }))
        )
    };
    for (kept, z) in keep.iter_mut().zip(zones) {
        if lost(z.robot) || matches!(z.other, crate::zones::Other::Robot(q) if lost(q)) {
            *kept = None;
        }
    }
    keep
}

/// When the running schedule has every robot that is not lost ([`Measured::Lost`]) arrived,
/// s: how long a lost robot is planned to stand.
fn others_done(running: &RunningPlan, measured: &[Option<Measured>]) -> f64 {
    (0..running.fleet.robots.len())
        .filter(|&i| !matches!(measured.get(i), Some(Some(Measured::Lost { .. }))))
        .filter_map(|i| running.profile(i))
        .map(|p| p.arrival_time())
        .fold(0.0, f64::max)
}

/// Stage 4 with its fallback. If no crossing order admits a schedule, a robot moving at the
/// switch may be what prevents one: at its largest speeds it has no segment to wait in before
/// a zone it must yield at. Each moving robot is then planned ready to stop
/// ([`crate::timing::ready_to_stop_speeds`]) alone, and the shortest schedule is kept; if none
/// alone helps, all of them at once, then as few as still have a schedule (each dropped in
/// turn while one remains). The fallback's attempts have no local search, and the search and
/// the attempts share one deadline: the order search's and the local search's budgets; each
/// attempt's search gets an equal share of what is left for those still to run.
///
/// Regression (`kinofleet-demo tests/scenarios/hub12.json` with 18 replans): the fallback had
/// the search's budget once more and each attempt its own local search, so a replan that
/// needed it missed its switch and was planned again with a lead three times as long
/// (request to take-over 298 ms). Then the first attempt that found a schedule searched its
/// order until the whole deadline (40 of 50 ms) and the rest had none: p90 125-134 ms.
/// Only robots `may_stop` names (per remainder robot) are planned ready to stop. Returns the
/// plan and the robots planned ready to stop (remainder indices). When no attempt found a
/// schedule and one of them ran out of time, the error is [`PlanError::OutOfTime`], not the
/// first search's refusal: only attempts that were all exhausted prove there is no order.
fn plan_remainder_or_stop(
    running: &RunningPlan,
    remainder: &remainder::Remainder,
    warm: WarmStart,
    budget: OrderBudget,
    may_stop: &[bool],
) -> Result<(Plan, Vec<usize>), PlanError> {
    // The fallback's attempts share what the order stage may take in all (the failed search
    // used no local search), so a replan that needs them still fits its lead.
    let deadline = Instant::now() + budget.search + budget.improve;
    // No order found; the start/goal rules' cycle is then only the likeliest explanation.
    let refusal = match plan_remainder(running, remainder, warm.clone(), budget) {
        Err(e @ (PlanError::NoCrossingOrder | PlanError::Infeasible(_))) => e,
        other => return other.map(|p| (p, Vec::new())),
    };
    let robots = &remainder.fleet.robots;
    let moving: Vec<usize> = (0..robots.len())
        .filter(|&i| robots[i].start_speed > 0.0 && may_stop[i])
        .collect();
    // An attempt that runs out of time proves nothing: the refusal must then say so.
    let timed_out = std::cell::Cell::new(false);
    // An attempt's search runs until its time limit unless it proves its order optimal, so
    // each gets its share of what is left: `share` attempts, this one included, still to run.
    let attempt = |ready: &[usize], share: usize| {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            timed_out.set(true);
            return None;
        }
        let mut warm = warm.clone();
        warm.starts.ready_to_stop = (0..robots.len()).map(|i| ready.contains(&i)).collect();
        warm.improve = Duration::ZERO;
        let budget = OrderBudget {
            search: left / u32::try_from(share.max(1)).unwrap_or(u32::MAX),
            improve: Duration::ZERO,
        };
        match plan_remainder(running, remainder, warm, budget) {
            Ok(plan) => Some(plan),
            Err(PlanError::OutOfTime(_)) => {
                timed_out.set(true);
                None
            }
            Err(_) => None,
        }
    };
    let mut best: Option<(Plan, Vec<usize>)> = None;
    for (k, &i) in moving.iter().enumerate() {
        if let Some(p) = attempt(&[i], moving.len() - k)
            && best
                .as_ref()
                .is_none_or(|(b, _)| p.schedule.makespan < b.schedule.makespan)
        {
            best = Some((p, vec![i]));
        }
    }
    if best.is_none() && moving.len() > 1 {
        best = attempt(&moving, moving.len() + 1).map(|plan| {
            // Every robot ready to stop slows down: keep only those the schedule needs.
            let (mut plan, mut ready) = (plan, moving.clone());
            for (k, &r) in moving.iter().enumerate() {
                let fewer: Vec<usize> = ready.iter().copied().filter(|&x| x != r).collect();
                if let Some(p) = attempt(&fewer, moving.len() - k) {
                    (plan, ready) = (p, fewer);
                }
            }
            (plan, ready)
        });
    }
    // Without a proof from every attempt, the budget ran out (`serve` then tries again with
    // a longer lead); with one, the first search's refusal stands.
    best.ok_or_else(|| {
        if timed_out.get() {
            PlanError::OutOfTime(budget.search + budget.improve)
        } else {
            refusal
        }
    })
}

/// Stage 4: the remainder planned by the planner's pipeline from the reused zones and the
/// running order, without the bound MILP and without the self-check (the joined schedule is
/// checked instead).
fn plan_remainder(
    running: &RunningPlan,
    remainder: &remainder::Remainder,
    warm: WarmStart,
    budget: OrderBudget,
) -> Result<Plan, PlanError> {
    let mut config = running.config.clone();
    config.bound = BoundModel::StructuralOnly;
    config.self_check = false;
    config.solver.time_limit = budget.search;
    plan_with_zones(&remainder.fleet, &config, &|_| {}, Some(warm))
}
