//! Stage 2 of a replan: the fleet cut at the switch. Every robot's and moving obstacle's state
//! there is predicted from the running schedule (for robots, shifted by what the executor
//! measured when given); what is left of each path becomes the
//! remainder fleet (moving starts, remaining obstacle motion), bodies that have stopped for
//! good become static obstacles, and a changed robot's new path is joined at the point nearest
//! its predicted pose.

use super::{
    ARRIVED, CAR_CURVATURE_JUMP, HEADING_TOLERANCE, JOIN_TOLERANCE, Measured, PathChange,
    ReplanError, RunningPlan,
};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::Phase;
use kinofleet_shared::fleet::{Body, MovingObstacle, Robot, validate_robot_path};
use kinofleet_shared::geometry::ObstaclePolygon;
use kinofleet_shared::ipc::MAX_PIECES;
use kinofleet_shared::path::{Path, PieceSpec, Pose, wrap_angle};
use kinofleet_shared::profile::{MotionState, Profile};
use std::collections::HashMap;

/// The fleet cut at the switch, with the maps between it and the running fleet.
#[derive(Debug, Clone)]
pub(super) struct Remainder {
    /// What is left to plan: remaining paths, start speeds, remaining obstacle motion, and
    /// static obstacles for everything that has stopped for good.
    pub fleet: Fleet,
    /// Per remainder robot, its index in the running fleet.
    pub robot_index: Vec<usize>,
    /// Per remainder robot, the arc length of its running path where the remainder starts.
    pub robot_cut: Vec<f64>,
    /// Per remainder moving obstacle, its index in the running fleet.
    pub obstacle_index: Vec<usize>,
    /// Per remainder moving obstacle, the arc length where its remainder starts.
    pub obstacle_cut: Vec<f64>,
    /// The running fleet with every changed robot on its joined full path.
    pub joined_fleet: Fleet,
}

impl Remainder {
    /// Position in the remainder of running robot `i` (`None`: it has arrived).
    pub fn robot(&self, i: usize) -> Option<usize> {
        self.robot_index.iter().position(|&q| q == i)
    }

    /// Per remainder robot, how long after the switch `t_s` it stands before it may leave:
    /// until a robot still braking at the switch ([`Measured::Stopping`]) has come to rest,
    /// and a lost one ([`Measured::Lost`]) until schedule time `others_done` too, when the
    /// running schedule has the others arrived.
    pub fn departures(
        &self,
        measured: &[Option<Measured>],
        t_s: f64,
        others_done: f64,
    ) -> Vec<f64> {
        self.robot_index
            .iter()
            .map(|&i| match measured.get(i) {
                Some(Some(Measured::Stopping { until, .. })) => (until - t_s).max(0.0),
                Some(Some(Measured::Lost { until, .. })) => (until.max(others_done) - t_s).max(0.0),
                _ => 0.0,
            })
            .collect()
    }

    /// Per remainder robot, how far into its remainder it is committed to go: `committed`
    /// (per running robot, arc length of its running path) less where its remainder starts,
    /// 0 where that is not ahead.
    pub fn committed(&self, committed: &[f64]) -> Vec<f64> {
        self.robot_index
            .iter()
            .zip(&self.robot_cut)
            .map(|(&q, &cut)| committed.get(q).map_or(0.0, |c| (c - cut).max(0.0)))
            .collect()
    }

    /// Position in the remainder of running moving obstacle `k` (`None`: it has finished).
    pub fn obstacle(&self, k: usize) -> Option<usize> {
        self.obstacle_index.iter().position(|&q| q == k)
    }
}

/// Cuts the fleet of `running` at schedule time `t_s`, applying `changed`.
pub(super) fn cut_at_switch(
    running: &RunningPlan,
    changed: &HashMap<&str, &PathChange>,
    t_s: f64,
    measured: &[Option<Measured>],
) -> Result<Remainder, ReplanError> {
    let fleet = &running.fleet;
    let states: Vec<MotionState> = (0..fleet.robots.len())
        .map(|i| Measured::state(measured.get(i).and_then(Option::as_ref), running, i, t_s))
        .collect();
    // Static obstacles of the remainder: the scenario's, plus robots and moving obstacles
    // that have stopped for good.
    let mut statics = fleet.static_obstacles.clone();
    for (robot, state) in fleet.robots.iter().zip(&states) {
        let remaining = robot.body.path.length() - state.s;
        if remaining <= ARRIVED && !changed.contains_key(robot.body.id.as_str()) {
            statics.extend(parked(&robot.body));
        }
    }
    let (obstacles, obstacle_index, obstacle_cut) = cut_obstacles(fleet, t_s, &mut statics)?;
    let mut robots = Vec::new();
    let mut robot_index = Vec::new();
    let mut robot_cut = Vec::new();
    let mut joined_fleet = fleet.clone();
    for (i, robot) in fleet.robots.iter().enumerate() {
        let id = &robot.body.id;
        let state = states[i];
        let (head, tail) = robot.body.path.split_at(state.s);
        let tail = match changed.get(id.as_str()) {
            Some(change) => {
                let (full, tail) = join_new_path(robot, &head, change, state, t_s)?;
                joined_fleet.robots[i].body.path = full;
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
    Ok(Remainder {
        fleet: Fleet {
            name: fleet.name.clone(),
            robots,
            moving_obstacles: obstacles,
            static_obstacles: statics,
        },
        robot_index,
        robot_cut,
        obstacle_index,
        obstacle_cut,
        joined_fleet,
    })
}

/// The moving obstacles still under way at the switch, each with its index in the running
/// fleet and the arc length where its remainder starts.
type CutObstacles = (Vec<MovingObstacle>, Vec<usize>, Vec<f64>);

/// The moving obstacles still under way at `t_s`, cut there (with their indices and cut arc
/// lengths); finished ones are parked in `statics`.
fn cut_obstacles(
    fleet: &Fleet,
    t_s: f64,
    statics: &mut Vec<ObstaclePolygon>,
) -> Result<CutObstacles, ReplanError> {
    let mut obstacles = Vec::new();
    let mut index = Vec::new();
    let mut cuts = Vec::new();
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
        let profile =
            Profile::starting_at_speed(phases, path.length(), None, state.v).map_err(|error| {
                ReplanError::ObstacleCut {
                    obstacle: o.body.id.clone(),
                    t: t_s,
                    error,
                }
            })?;
        obstacles.push(MovingObstacle {
            body: Body {
                id: o.body.id.clone(),
                footprint: o.body.footprint.clone(),
                path,
            },
            profile,
        });
        index.push(k);
        cuts.push(state.s);
    }
    Ok((obstacles, index, cuts))
}

/// A changed robot's joined full path (`head`, the path driven so far, then its new path from
/// the point nearest its predicted pose), and the new part alone. Refused when the new path
/// misses the robot, jumps in curvature (car-like robots), leaves nothing ahead, or has more
/// pieces than a schedule carries.
fn join_new_path(
    robot: &Robot,
    head: &[PieceSpec],
    change: &PathChange,
    state: MotionState,
    t_s: f64,
) -> Result<(Path, Vec<PieceSpec>), ReplanError> {
    let id = &robot.body.id;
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
    Ok((Path::from_pieces(&full).map_err(path_error)?, tail))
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
