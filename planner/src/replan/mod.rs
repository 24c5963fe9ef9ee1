//! Hot replanning: new paths for some robots while the whole fleet moves.
//!
//! At a switch time `t_s` every robot's state `(s, v)` is predicted from the running schedule.
//! The remainder of every path from there is planned with the same pipeline (robots start
//! moving: [`Robot::start_speed`]; a robot inside a zone starts inside it, which forces its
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

mod client;

pub use client::{RequestError, describe_answer, request_replan};

use crate::check::{DEFAULT_TIME_STEP, check_from};
use crate::schedule::{
    BoundModel, OrderSearch, Plan, PlanConfig, PlanError, WarmStart, plan_with_zones,
};
use crate::zones::{Interval, Other, Zone, ZoneSet, compute_zones_reusing};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{PathSpec, Phase, RobotScheduleDoc, SCHEDULE_FORMAT, ScheduleDoc};
use kinofleet_shared::fleet::{Body, BodyError, MovingObstacle, Robot, validate_robot_path};
use kinofleet_shared::geometry::ObstaclePolygon;
use kinofleet_shared::ipc::MAX_PIECES;
use kinofleet_shared::path::{Path, PathError, PieceSpec, Pose, wrap_angle};
use kinofleet_shared::profile::{MotionState, Profile};
use std::collections::HashMap;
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
    /// The new path from (about) its current position onward, as formats.md describes.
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
    /// Heuristic, order MILP and compaction.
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
}

/// The arc length of `path` nearest to `pose`, and the distance there.
fn project(path: &Path, pose: &Pose) -> (f64, f64) {
    let distance = |s: f64| {
        let p = path.pose_at(s);
        (p.x - pose.x).hypot(p.y - pose.y)
    };
    let step = 0.01;
    let n = (path.length() / step).ceil().max(1.0) as usize;
    let h = path.length() / n as f64;
    let (mut best_s, mut best) = (0.0, f64::INFINITY);
    for k in 0..=n {
        let s = k as f64 * h;
        let d = distance(s);
        if d < best {
            (best_s, best) = (s, d);
        }
    }
    // Golden-section refinement around the best sample.
    let (mut lo, mut hi) = ((best_s - h).max(0.0), (best_s + h).min(path.length()));
    let g = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..40 {
        let (a, b) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if distance(a) < distance(b) {
            hi = b;
        } else {
            lo = a;
        }
    }
    let s = 0.5 * (lo + hi);
    let d = distance(s);
    if d < best { (s, d) } else { (best_s, best) }
}

/// Time step of the check of a joined schedule. The check places footprints grown by the
/// tracking margin; between two samples no footprint point moves more than `v_max (1 +
/// kappa_max r)` times the step, so a step of a quarter of the margin over the fastest
/// relative speed keeps the unpadded footprints at least 3/4 of the margin apart wherever the
/// padded ones are clear at the samples. Without a margin, the schedule check's 1 ms.
fn check_step(fleet: &Fleet, margin: f64) -> f64 {
    if margin <= 0.0 {
        return DEFAULT_TIME_STEP;
    }
    let fastest_point = fleet
        .robots
        .iter()
        .map(|r| {
            let path = &r.body.path;
            r.dynamics.limits.v_max
                * (1.0 + path.max_abs_curvature(0.0, path.length()) * r.body.footprint.radius())
        })
        .chain(fleet.moving_obstacles.iter().map(|o| {
            let path = &o.body.path;
            let top = o.profile.phases().iter().map(|p| p.v).fold(0.0, f64::max);
            top * (1.0 + path.max_abs_curvature(0.0, path.length()) * o.body.footprint.radius())
        }))
        .fold(1e-9, f64::max);
    // Relative motion of two bodies: twice the fastest point.
    (margin / (4.0 * 2.0 * fastest_point)).clamp(DEFAULT_TIME_STEP / 2.0, 5.0 * DEFAULT_TIME_STEP)
}

/// Phases of `profile` from time `t` on, shifted to start at time 0 and arc length 0.
fn remainder_phases(phases: &[Phase], t: f64, state: MotionState) -> Vec<Phase> {
    let mut out = vec![Phase {
        t: 0.0,
        s: 0.0,
        v: state.v,
        a: state.a,
    }];
    out.extend(phases.iter().filter(|p| p.t > t).map(|p| Phase {
        t: p.t - t,
        s: p.s - state.s,
        v: p.v,
        a: p.a,
    }));
    out
}

/// Footprint of a body parked at the end of its path, as a static obstacle.
fn parked(body: &Body) -> Option<ObstaclePolygon> {
    let goal = body.path.pose_at(body.path.length());
    ObstaclePolygon::new(&body.footprint.world_vertices(&goal)).ok()
}

/// Who passes zone `z` first in the running schedule (`true`: the zone's robot), judged from
/// the bodies' motions (`mine`, `other`); `None` if neither clears it before the other enters.
fn order_in(z: &Zone, mine: &Profile, other: &Profile) -> Option<bool> {
    const TIME_TOLERANCE: f64 = 1e-6;
    let (enter, leave) = (
        mine.time_reaching(z.on_robot.start),
        mine.time_leaving(z.on_robot.end),
    );
    let (other_enter, other_leave) = (
        other.time_reaching(z.on_other.start),
        other.time_leaving(z.on_other.end),
    );
    if leave <= other_enter + TIME_TOLERANCE {
        Some(true)
    } else if other_leave <= enter + TIME_TOLERANCE {
        Some(false)
    } else {
        None
    }
}

fn cut_interval(i: &Interval, cut: f64, length: f64) -> Option<Interval> {
    let (start, end) = ((i.start - cut).max(0.0), (i.end - cut).min(length));
    (end > ARRIVED && start <= end).then_some(Interval { start, end })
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
    let started = Instant::now();
    let mut times = ReplanTimes::default();
    if changes.is_empty() {
        return Err(ReplanError::Empty);
    }
    let fleet = &running.fleet;
    let t_s = switch_time.max(0.0);
    let mut changed: HashMap<&str, &PathChange> = HashMap::new();
    for c in changes {
        if !fleet.robots.iter().any(|r| r.body.id == c.robot) {
            return Err(ReplanError::UnknownRobot(c.robot.clone()));
        }
        if changed.insert(c.robot.as_str(), c).is_some() {
            return Err(ReplanError::DuplicateRobot(c.robot.clone()));
        }
    }
    // Static obstacles of the remainder: the scenario's, plus robots and moving obstacles
    // that have stopped for good.
    let mut statics = fleet.static_obstacles.clone();
    let states: Vec<MotionState> = (0..fleet.robots.len())
        .map(|i| running.state_at(i, t_s))
        .collect();
    for (i, robot) in fleet.robots.iter().enumerate() {
        let remaining = robot.body.path.length() - states[i].s;
        if remaining <= ARRIVED && !changed.contains_key(robot.body.id.as_str()) {
            statics.extend(parked(&robot.body));
        }
    }
    let mut obstacles = Vec::new();
    let mut obstacle_index = Vec::new();
    let mut obstacle_cut = Vec::new();
    for (k, o) in fleet.moving_obstacles.iter().enumerate() {
        if t_s >= o.profile.arrival_time() {
            statics.extend(parked(&o.body));
            continue;
        }
        let state = o.profile.state_at(t_s);
        let Ok(path) = Path::from_pieces(&o.body.path.split_at(state.s).1) else {
            statics.extend(parked(&o.body));
            continue;
        };
        let phases = remainder_phases(o.profile.phases(), t_s, state);
        let Ok(profile) = Profile::starting_at_speed(phases, path.length(), None, state.v) else {
            return Err(ReplanError::Check(format!(
                "moving obstacle {:?} cannot be cut at t = {t_s}",
                o.body.id
            )));
        };
        obstacles.push(MovingObstacle {
            body: Body {
                id: o.body.id.clone(),
                footprint: o.body.footprint.clone(),
                path,
            },
            profile,
        });
        obstacle_index.push(k);
        obstacle_cut.push(state.s);
    }
    // Remainder robots, and the joined full paths of changed robots.
    let mut robots = Vec::new();
    let mut robot_index = Vec::new();
    let mut robot_cut = Vec::new();
    let mut joined: Vec<Option<Path>> = vec![None; fleet.robots.len()];
    for (i, robot) in fleet.robots.iter().enumerate() {
        let id = &robot.body.id;
        let state = states[i];
        let (head, tail) = robot.body.path.split_at(state.s);
        let tail = match changed.get(id.as_str()) {
            Some(change) => {
                let path_error = |error| ReplanError::Path {
                    robot: id.clone(),
                    error,
                };
                let new = Path::from_spec(&change.path).map_err(path_error)?;
                let predicted = robot.body.path.pose_at(state.s);
                let (s_join, distance) = project(&new, &predicted);
                let heading = wrap_angle(new.pose_at(s_join).theta - predicted.theta).abs();
                if distance > JOIN_TOLERANCE || heading > HEADING_TOLERANCE {
                    return Err(ReplanError::OffPath {
                        robot: id.clone(),
                        distance,
                        heading,
                        x: predicted.x,
                        y: predicted.y,
                        theta: predicted.theta,
                        t: t_s,
                    });
                }
                if robot.dynamics.max_curvature.is_some() {
                    let (before, after) = (
                        robot.body.path.curvature_at(state.s),
                        new.curvature_at(s_join),
                    );
                    if (before - after).abs() > CAR_CURVATURE_JUMP {
                        return Err(ReplanError::CurvatureJump {
                            robot: id.clone(),
                            before,
                            after,
                        });
                    }
                }
                let tail: Vec<PieceSpec> = new.split_at(s_join).1;
                if tail.is_empty() {
                    return Err(ReplanError::NothingAhead { robot: id.clone() });
                }
                let pieces = head.len() + tail.len();
                if pieces > MAX_PIECES {
                    return Err(ReplanError::TooManyPieces {
                        robot: id.clone(),
                        pieces,
                    });
                }
                let full: Vec<PieceSpec> = head.iter().chain(&tail).cloned().collect();
                joined[i] = Some(Path::from_pieces(&full).map_err(path_error)?);
                tail
            }
            None if tail.is_empty() || robot.body.path.length() - state.s <= ARRIVED => continue,
            None => tail,
        };
        let path = Path::from_pieces(&tail).map_err(|error| ReplanError::Path {
            robot: id.clone(),
            error,
        })?;
        let remainder = Robot {
            body: Body {
                id: id.clone(),
                footprint: robot.body.footprint.clone(),
                path,
            },
            dynamics: robot.dynamics,
            start_speed: state.v,
        };
        if changed.contains_key(id.as_str()) {
            validate_robot_path(&remainder, &statics).map_err(|error| ReplanError::Body {
                robot: id.clone(),
                where_: "from the switch point on",
                error,
            })?;
        }
        robots.push(remainder);
        robot_index.push(i);
        robot_cut.push(state.s);
    }
    let remainder = Fleet {
        name: fleet.name.clone(),
        robots,
        moving_obstacles: obstacles,
        static_obstacles: statics,
    };
    times.prepare = started.elapsed();

    // Zones on the full joined paths, sampled from each path's start as the running plan's
    // were (so unchanged geometry gives identical zones): unchanged pairs are taken over,
    // pairs involving a changed robot computed; then all are cut at the switch.
    let started = Instant::now();
    let mut new_fleet = fleet.clone();
    for (i, path) in joined.into_iter().enumerate() {
        if let Some(path) = path {
            new_fleet.robots[i].body.path = path;
        }
    }
    let margin = running.config.tracking_margin;
    let padded_full = if margin > 0.0 {
        new_fleet
            .with_tracking_margin(margin)
            .map_err(|error| PlanError::TrackingMargin { margin, error })?
    } else {
        new_fleet.clone()
    };
    let mut old: HashMap<(usize, Other), Vec<Zone>> = HashMap::new();
    for z in &running.zones.zones {
        old.entry((z.robot, z.other)).or_default().push(*z);
    }
    let in_remainder: Vec<Option<usize>> = (0..fleet.robots.len())
        .map(|i| robot_index.iter().position(|&q| q == i))
        .collect();
    let obstacle_in_remainder: Vec<Option<usize>> = (0..fleet.moving_obstacles.len())
        .map(|k| obstacle_index.iter().position(|&q| q == k))
        .collect();
    let is_changed = |i: usize| changed.contains_key(fleet.robots[i].body.id.as_str());
    let reuse = |i: usize, other: Other| -> Option<Vec<Zone>> {
        let other_gone = match other {
            Other::Robot(q) => in_remainder[q].is_none(),
            Other::Obstacle(k) => obstacle_in_remainder[k].is_none(),
        };
        if in_remainder[i].is_none() || other_gone {
            // Whoever has stopped for good is a static obstacle of the remainder.
            return Some(Vec::new());
        }
        let other_changed = matches!(other, Other::Robot(q) if is_changed(q));
        if is_changed(i) || other_changed {
            return None;
        }
        Some(old.get(&(i, other)).cloned().unwrap_or_default())
    };
    let (full_zones, zones_reused) =
        compute_zones_reusing(&padded_full, &running.config.zones, &reuse);
    let zones_recomputed = full_zones.zones.len() - zones_reused;
    // The running order of every zone between unchanged bodies: the remainder keeps it
    // unless the order search finds better within its budget.
    let profiles: Vec<Option<Profile>> = (0..fleet.robots.len())
        .map(|i| running.profile(i))
        .collect();
    let running_order = |z: &Zone| -> Option<bool> {
        let mine = profiles[z.robot]
            .as_ref()
            .filter(|_| !is_changed(z.robot))?;
        match z.other {
            Other::Robot(q) => order_in(z, mine, profiles[q].as_ref().filter(|_| !is_changed(q))?),
            Other::Obstacle(k) => order_in(z, mine, &fleet.moving_obstacles[k].profile),
        }
    };
    let (cut_zones, keep): (Vec<Zone>, Vec<Option<bool>>) = full_zones
        .zones
        .iter()
        .filter_map(|z| {
            let r = in_remainder[z.robot]?;
            let (other, other_cut, other_length) = match z.other {
                Other::Robot(q) => {
                    let rq = in_remainder[q]?;
                    (
                        Other::Robot(rq),
                        robot_cut[rq],
                        remainder.robots[rq].body.path.length(),
                    )
                }
                Other::Obstacle(k) => {
                    let rk = obstacle_in_remainder[k]?;
                    (
                        Other::Obstacle(rk),
                        obstacle_cut[rk],
                        remainder.moving_obstacles[rk].body.path.length(),
                    )
                }
            };
            let length = remainder.robots[r].body.path.length();
            let cut = Zone {
                robot: r,
                other,
                on_robot: cut_interval(&z.on_robot, robot_cut[r], length)?,
                on_other: cut_interval(&z.on_other, other_cut, other_length)?,
            };
            Some((cut, running_order(z)))
        })
        .unzip();
    let remainder_zones = ZoneSet {
        zones: cut_zones,
        robot_steps: robot_index
            .iter()
            .map(|&i| full_zones.robot_steps[i])
            .collect(),
        obstacle_steps: obstacle_index
            .iter()
            .map(|&k| full_zones.obstacle_steps[k])
            .collect(),
        narrow_tests: full_zones.narrow_tests,
        elapsed: full_zones.elapsed,
    };
    times.zones = started.elapsed();

    let mut config = running.config.clone();
    config.bound = BoundModel::StructuralOnly;
    config.self_check = false;
    config.solver.time_limit = budget.search;
    let warm = WarmStart {
        zones: remainder_zones,
        keep,
        improve: budget.improve,
    };
    let plan = plan_with_zones(&remainder, &config, &|_| {}, Some(warm))?;
    times.order = plan.times.heuristic + plan.times.order + plan.times.bound;
    times.synthesis = plan.times.synthesis;

    // Join: the past of the running schedule up to the switch, then the remainder.
    let started = Instant::now();
    let mut robots_doc = Vec::new();
    for (i, robot) in fleet.robots.iter().enumerate() {
        let id = &robot.body.id;
        let old_entry = running.schedule.robots.iter().find(|r| r.id == *id);
        let mut phases: Vec<Phase> = match robot_index.iter().position(|&q| q == i) {
            Some(r) => {
                let past = old_entry.map_or(Vec::new(), |e| {
                    e.phases.iter().filter(|p| p.t < t_s).cloned().collect()
                });
                let ahead = plan.schedule.robots[r].phases.iter().map(|p| Phase {
                    t: p.t + t_s,
                    s: p.s + robot_cut[r],
                    v: p.v,
                    a: p.a,
                });
                past.into_iter().chain(ahead).collect()
            }
            None => old_entry.map_or(Vec::new(), |e| e.phases.clone()),
        };
        phases.dedup_by(|b, a| a.a == b.a && b.t > a.t && a.t < t_s && b.t >= t_s);
        robots_doc.push(RobotScheduleDoc {
            id: id.clone(),
            length: new_fleet.robots[i].body.path.length(),
            phases,
        });
    }
    let makespan = robots_doc
        .iter()
        .filter_map(|r| r.phases.last().map(|p| p.t))
        .fold(0.0, f64::max);
    let schedule = ScheduleDoc {
        format: SCHEDULE_FORMAT.to_string(),
        scenario: fleet.name.clone(),
        model: running.schedule.model.clone(),
        makespan,
        lower_bound: None,
        robots: robots_doc,
        stats: None,
    };
    let report = check_from(&padded_full, &schedule, check_step(&new_fleet, margin), t_s);
    if !report.is_valid() {
        return Err(ReplanError::Check(report.first_violations(3)));
    }
    times.check = started.elapsed();
    Ok(Replanned {
        running: RunningPlan {
            fleet: new_fleet,
            schedule,
            zones: full_zones,
            config: running.config.clone(),
        },
        switch_time: t_s,
        times,
        zones_reused,
        zones_recomputed,
        order_search: plan.order_search.map(|k| OrderSearch {
            first_makespan: k.first_makespan + t_s,
            improved_makespan: k.improved_makespan + t_s,
            ..k
        }),
    })
}
