//! The validated form of a scenario: every rule of `shared/FORMATS.md` checked once, at the boundary.
//!
//! When to use: call [`Fleet::load`] (or [`Fleet::from_json`] / [`Fleet::from_scenario`]) and
//! work with the [`Fleet`] afterwards; nothing downstream re-checks the document.

use crate::document::{SCENARIO_FORMAT, ScenarioDoc};
use crate::dynamics::{Dynamics, LimitsError};
use crate::geometry::{Footprint, FootprintError, ObstacleError, ObstaclePolygon, Placement};
use crate::path::{Path, PathError, Pose};
use crate::profile::{Profile, ProfileError};
use std::fmt;

/// Longest id in bytes (`shared/FORMATS.md`).
pub const MAX_ID_BYTES: usize = 31;
/// Junction curvature jump (1/m) a car-like robot's path may have.
pub const CURVATURE_CONTINUITY_TOLERANCE: f64 = 1e-6;
/// Clearance (metres) below which a footprint counts as touching a static obstacle.
pub const OBSTACLE_CONTACT_TOLERANCE: f64 = 1e-4;

/// Which body of a scenario an error is about.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Culprit {
    /// A robot, by id.
    Robot(String),
    /// A moving obstacle, by id.
    MovingObstacle(String),
}

impl fmt::Display for Culprit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Culprit::Robot(id) => write!(f, "robot {id:?}"),
            Culprit::MovingObstacle(id) => write!(f, "moving obstacle {id:?}"),
        }
    }
}

/// What is wrong with one body of a scenario.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BodyError {
    /// Bad `footprint`.
    #[error("`footprint`: {0}")]
    Footprint(#[from] FootprintError),
    /// Bad `limits` or `car`.
    #[error("{0}")]
    Limits(#[from] LimitsError),
    /// Bad `path`.
    #[error("{0}")]
    Path(#[from] PathError),
    /// Bad `profile` (moving obstacles).
    #[error("`profile`: {0}")]
    Profile(#[from] ProfileError),
    /// A car-like robot's path is sharper than its minimum steering radius allows.
    #[error(
        "`path` curvature {kappa:.6} 1/m at arc length s = {s:.4} m exceeds the car's limit {bound:.6} 1/m (rho_min = {rho_min:.4} m)",
        rho_min = 1.0 / bound
    )]
    CurvatureAboveLimit {
        /// Arc length of the first violation.
        s: f64,
        /// Curvature there.
        kappa: f64,
        /// The car's curvature bound.
        bound: f64,
    },
    /// A car-like robot's path has a curvature jump (it is not an SCC path).
    #[error(
        "`path` curvature jumps from {before:.6} to {after:.6} 1/m at arc length s = {s:.4} m; a `car` robot needs a curvature-continuous path"
    )]
    CurvatureJump {
        /// Arc length of the junction.
        s: f64,
        /// Curvature before.
        before: f64,
        /// Curvature after.
        after: f64,
    },
    /// The body's path runs into a static obstacle.
    #[error("`path` touches static_obstacles[{obstacle}] at arc length s = {s:.4} m")]
    HitsStaticObstacle {
        /// Obstacle index.
        obstacle: usize,
        /// First arc length of contact.
        s: f64,
    },
}

/// Why a scenario document is not a valid scenario.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// Wrong `format`.
    #[error("`format` must be {SCENARIO_FORMAT:?}, got {found:?}")]
    Format {
        /// The format given.
        found: String,
    },
    /// `robots` is empty.
    #[error("`robots` is empty: a scenario needs at least one robot")]
    NoRobots,
    /// An id is empty or too long.
    #[error("{list}[{index}]: `id` {id:?} must be 1 to {MAX_ID_BYTES} bytes")]
    BadId {
        /// `robots` or `moving_obstacles`.
        list: &'static str,
        /// Index in that list.
        index: usize,
        /// The id.
        id: String,
    },
    /// Two bodies share an id.
    #[error("id {id:?} is used twice (robots and moving obstacles share one namespace)")]
    DuplicateId {
        /// The id.
        id: String,
    },
    /// A robot or moving obstacle is invalid.
    #[error("{culprit}: {error}")]
    Body {
        /// Which body.
        culprit: Culprit,
        /// What is wrong.
        error: BodyError,
    },
    /// A static obstacle polygon is invalid.
    #[error("static_obstacles[{index}]: {error}")]
    StaticObstacle {
        /// Obstacle index.
        index: usize,
        /// What is wrong.
        error: ObstacleError,
    },
    /// Two bodies overlap at their start poses, so no schedule can exist.
    #[error("{a} and {b} overlap at their start poses")]
    StartsOverlap {
        /// First body.
        a: Culprit,
        /// Second body.
        b: Culprit,
    },
    /// Two bodies overlap at their goal poses, so no schedule can exist.
    #[error("{a} and {b} overlap at their goal poses")]
    GoalsOverlap {
        /// First body.
        a: Culprit,
        /// Second body.
        b: Culprit,
    },
}

/// Why a scenario file could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioLoadError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not a scenario document (syntax, unknown field, wrong type).
    #[error("{path}: not a kinofleet scenario document: {source}")]
    Parse {
        /// The file.
        path: String,
        /// serde_json's message, with line and column.
        source: serde_json::Error,
    },
    /// The document breaks a rule of `shared/FORMATS.md`.
    #[error("{path}: {source}")]
    Invalid {
        /// The file.
        path: String,
        /// The broken rule.
        source: ScenarioError,
    },
}

impl crate::document::ScheduleDoc {
    /// Every robot driving its path as fast as it can, ignoring the others: a baseline and a
    /// test input for the executor and the message codec. Not collision-free in general.
    pub fn uncoordinated(fleet: &Fleet) -> crate::document::ScheduleDoc {
        let robots: Vec<crate::document::RobotScheduleDoc> = fleet
            .robots
            .iter()
            .map(|r| {
                let length = r.body.path.length();
                let phases = Profile::fastest_alone(length, &r.dynamics.limits)
                    .phases()
                    .to_vec();
                crate::document::RobotScheduleDoc {
                    id: r.body.id.clone(),
                    length,
                    phases,
                }
            })
            .collect();
        let makespan = robots
            .iter()
            .filter_map(|r| r.phases.last())
            .map(|p| p.t)
            .fold(0.0, f64::max);
        crate::document::ScheduleDoc {
            format: crate::document::SCHEDULE_FORMAT.to_string(),
            scenario: fleet.name.clone(),
            model: "uncoordinated".to_string(),
            makespan,
            lower_bound: None,
            robots,
            stats: None,
        }
    }
}

/// A body following a fixed path: a robot or a moving obstacle.
#[derive(Debug, Clone)]
pub struct Body {
    /// Unique id.
    pub id: String,
    /// Body-frame footprint.
    pub footprint: Footprint,
    /// The path its reference point follows.
    pub path: Path,
}

impl Body {
    /// Pose at arc length `s`.
    pub fn pose_at(&self, s: f64) -> Pose {
        self.path.pose_at(s)
    }

    /// Where the body's footprint is at arc length `s`.
    pub fn placement_at(&self, s: f64) -> Placement {
        Placement::at(&self.path.pose_at(s))
    }
}

/// A robot to schedule.
#[derive(Debug, Clone)]
pub struct Robot {
    /// Id, footprint and path.
    pub body: Body,
    /// Its limits.
    pub dynamics: Dynamics,
    /// Its speed at time 0, m/s: 0 for every scenario robot; a replanned remainder starts
    /// robots in motion.
    pub start_speed: f64,
}

impl Robot {
    /// `phases` as a validated profile of this robot's path, limits and start speed.
    pub fn profile(&self, phases: Vec<crate::document::Phase>) -> Result<Profile, ProfileError> {
        Profile::starting_at_speed(
            phases,
            self.body.path.length(),
            Some(&self.dynamics.limits),
            self.start_speed,
        )
    }
}

/// An obstacle with a fixed motion along its path.
#[derive(Debug, Clone)]
pub struct MovingObstacle {
    /// Id, footprint and path.
    pub body: Body,
    /// Its fixed motion.
    pub profile: Profile,
}

/// A validated scenario.
#[derive(Debug, Clone)]
pub struct Fleet {
    /// Scenario name.
    pub name: String,
    /// Robots, in document order.
    pub robots: Vec<Robot>,
    /// Moving obstacles, in document order.
    pub moving_obstacles: Vec<MovingObstacle>,
    /// Static obstacles, in document order.
    pub static_obstacles: Vec<ObstaclePolygon>,
}

impl Fleet {
    /// This fleet with every robot's footprint grown by `margin` metres
    /// ([`Footprint::grown`]); obstacles keep theirs. Planning on it gives schedules that stay
    /// collision-free while every robot tracks its setpoints within `margin`.
    pub fn with_tracking_margin(
        &self,
        margin: f64,
    ) -> Result<Fleet, crate::geometry::FootprintError> {
        let mut padded = self.clone();
        for robot in &mut padded.robots {
            robot.body.footprint = robot.body.footprint.grown(margin)?;
        }
        Ok(padded)
    }

    /// Reads, parses and validates a scenario file.
    pub fn load(path: impl AsRef<std::path::Path>) -> Result<Fleet, ScenarioLoadError> {
        let name = path.as_ref().display().to_string();
        let text =
            std::fs::read_to_string(path.as_ref()).map_err(|source| ScenarioLoadError::Io {
                path: name.clone(),
                source,
            })?;
        Fleet::from_json(&text).map_err(|e| match e {
            ScenarioLoadError::Parse { source, .. } => {
                ScenarioLoadError::Parse { path: name, source }
            }
            ScenarioLoadError::Invalid { source, .. } => {
                ScenarioLoadError::Invalid { path: name, source }
            }
            other => other,
        })
    }

    /// Parses and validates scenario JSON text.
    pub fn from_json(text: &str) -> Result<Fleet, ScenarioLoadError> {
        let doc: ScenarioDoc =
            serde_json::from_str(text).map_err(|source| ScenarioLoadError::Parse {
                path: "<input>".into(),
                source,
            })?;
        Fleet::from_scenario(&doc).map_err(|source| ScenarioLoadError::Invalid {
            path: "<input>".into(),
            source,
        })
    }

    /// Validates a parsed scenario document against every rule of `shared/FORMATS.md`.
    pub fn from_scenario(doc: &ScenarioDoc) -> Result<Fleet, ScenarioError> {
        if doc.format != SCENARIO_FORMAT {
            return Err(ScenarioError::Format {
                found: doc.format.clone(),
            });
        }
        if doc.robots.is_empty() {
            return Err(ScenarioError::NoRobots);
        }
        check_ids(doc)?;
        let static_obstacles = doc
            .static_obstacles
            .iter()
            .enumerate()
            .map(|(index, v)| {
                ObstaclePolygon::new(v)
                    .map_err(|error| ScenarioError::StaticObstacle { index, error })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let body_err =
            |culprit: Culprit| move |error: BodyError| ScenarioError::Body { culprit, error };
        let mut robots = Vec::with_capacity(doc.robots.len());
        for spec in &doc.robots {
            let culprit = Culprit::Robot(spec.id.clone());
            let robot = (|| {
                let body = build_body(&spec.id, &spec.footprint, &spec.path)?;
                let dynamics = Dynamics::from_specs(spec.limits.as_ref(), spec.car.as_ref())?;
                if let Some(bound) = dynamics.max_curvature {
                    check_car_path(&body.path, bound)?;
                }
                check_static_obstacles(&body, &static_obstacles)?;
                Ok(Robot {
                    body,
                    dynamics,
                    start_speed: 0.0,
                })
            })()
            .map_err(body_err(culprit))?;
            robots.push(robot);
        }
        let mut moving_obstacles = Vec::with_capacity(doc.moving_obstacles.len());
        for spec in &doc.moving_obstacles {
            let culprit = Culprit::MovingObstacle(spec.id.clone());
            let obstacle = (|| {
                let body = build_body(&spec.id, &spec.footprint, &spec.path)?;
                let profile = Profile::new(spec.profile.clone(), body.path.length(), None)?;
                Ok(MovingObstacle { body, profile })
            })()
            .map_err(body_err(culprit))?;
            moving_obstacles.push(obstacle);
        }
        let fleet = Fleet {
            name: doc.name.clone(),
            robots,
            moving_obstacles,
            static_obstacles,
        };
        fleet.check_rest_poses()?;
        Ok(fleet)
    }

    /// Every body (robots first, then moving obstacles) with its culprit name.
    pub fn bodies(&self) -> impl Iterator<Item = (Culprit, &Body)> {
        let robots = self
            .robots
            .iter()
            .map(|r| (Culprit::Robot(r.body.id.clone()), &r.body));
        let obstacles = self
            .moving_obstacles
            .iter()
            .map(|o| (Culprit::MovingObstacle(o.body.id.clone()), &o.body));
        robots.chain(obstacles)
    }

    /// Rejects bodies overlapping at their start poses or at their goal poses: both occupy
    /// them at the same time (everyone is at its start at t = 0 and at its goal forever).
    fn check_rest_poses(&self) -> Result<(), ScenarioError> {
        let bodies: Vec<_> = self.bodies().collect();
        for (i, (ca, a)) in bodies.iter().enumerate() {
            for (cb, b) in &bodies[i + 1..] {
                for (at_goal, sa, sb) in
                    [(false, 0.0, 0.0), (true, a.path.length(), b.path.length())]
                {
                    if Footprint::overlaps(
                        &a.footprint,
                        &a.placement_at(sa),
                        &b.footprint,
                        &b.placement_at(sb),
                    ) {
                        let (a, b) = (ca.clone(), cb.clone());
                        return Err(if at_goal {
                            ScenarioError::GoalsOverlap { a, b }
                        } else {
                            ScenarioError::StartsOverlap { a, b }
                        });
                    }
                }
            }
        }
        Ok(())
    }
}

fn check_ids(doc: &ScenarioDoc) -> Result<(), ScenarioError> {
    let ids = doc.robots.iter().map(|r| ("robots", &r.id)).chain(
        doc.moving_obstacles
            .iter()
            .map(|o| ("moving_obstacles", &o.id)),
    );
    let mut seen = std::collections::HashSet::new();
    let mut counters = std::collections::HashMap::new();
    for (list, id) in ids {
        let index = counters.entry(list).or_insert(0usize);
        if id.is_empty() || id.len() > MAX_ID_BYTES {
            return Err(ScenarioError::BadId {
                list,
                index: *index,
                id: id.clone(),
            });
        }
        *index += 1;
        if !seen.insert(id.as_str()) {
            return Err(ScenarioError::DuplicateId { id: id.clone() });
        }
    }
    Ok(())
}

fn build_body(
    id: &str,
    footprint: &[[f64; 2]],
    path: &crate::document::PathSpec,
) -> Result<Body, BodyError> {
    Ok(Body {
        id: id.to_string(),
        footprint: Footprint::new(footprint)?,
        path: Path::from_spec(path)?,
    })
}

/// Checks a robot's (new) path as scenario loading does: curvature continuity and bound for
/// car-like robots, and an exact sweep against `static_obstacles` (index into that list).
pub fn validate_robot_path(
    robot: &Robot,
    static_obstacles: &[ObstaclePolygon],
) -> Result<(), BodyError> {
    if let Some(bound) = robot.dynamics.max_curvature {
        check_car_path(&robot.body.path, bound)?;
    }
    check_static_obstacles(&robot.body, static_obstacles)
}

/// A car-like robot needs a curvature-continuous path within its curvature bound.
fn check_car_path(path: &Path, bound: f64) -> Result<(), BodyError> {
    if let Some((s, before, after)) = path
        .junctions()
        .find(|(_, before, after)| (before - after).abs() > CURVATURE_CONTINUITY_TOLERANCE)
    {
        return Err(BodyError::CurvatureJump { s, before, after });
    }
    if let Some((s, kappa)) = path.first_curvature_above(bound) {
        return Err(BodyError::CurvatureAboveLimit { s, kappa, bound });
    }
    Ok(())
}

/// Sweeps the body along its whole path by conservative advancement: no footprint point moves
/// more than `(1 + kappa_max * radius)` per metre of arc length, so stepping by the current
/// clearance divided by that factor can never jump over an obstacle.
fn check_static_obstacles(body: &Body, obstacles: &[ObstaclePolygon]) -> Result<(), BodyError> {
    let length = body.path.length();
    let speed = 1.0 + body.path.max_abs_curvature(0.0, length) * body.footprint.radius();
    for (obstacle, polygon) in obstacles.iter().enumerate() {
        let mut s = 0.0;
        loop {
            let clearance = polygon.distance(&body.footprint, &body.placement_at(s));
            if clearance <= OBSTACLE_CONTACT_TOLERANCE {
                return Err(BodyError::HitsStaticObstacle { obstacle, s });
            }
            if s >= length {
                break;
            }
            s = (s + clearance / speed).min(length);
        }
    }
    Ok(())
}
