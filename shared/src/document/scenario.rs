use super::Phase;
use serde::{Deserialize, Serialize};

/// The `format` value of a version-1 scenario.
pub const SCENARIO_FORMAT: &str = "kinofleet-scenario/1";

/// A scenario document: robots, moving obstacles, static obstacles.
///
/// `moving_obstacles` and `static_obstacles` may be omitted and then mean "none".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioDoc {
    /// Must be [`SCENARIO_FORMAT`].
    pub format: String,
    /// Scenario name, echoed in the schedule.
    pub name: String,
    /// The robots to coordinate.
    pub robots: Vec<RobotSpec>,
    /// Obstacles following fixed paths with fixed profiles.
    #[serde(default)]
    pub moving_obstacles: Vec<MovingObstacleSpec>,
    /// World-frame polygons no robot may touch.
    #[serde(default)]
    pub static_obstacles: Vec<Vec<[f64; 2]>>,
}

/// One robot of a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Unique id, 1 to 31 bytes.
    pub id: String,
    /// Convex counter-clockwise polygon in the robot frame.
    pub footprint: Vec<[f64; 2]>,
    /// Double-integrator limits (exactly one of `limits` and `car`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limits: Option<LimitsSpec>,
    /// Car-like model (exactly one of `limits` and `car`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub car: Option<CarSpec>,
    /// The fixed path.
    pub path: PathSpec,
}

/// Double-integrator limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsSpec {
    /// Top speed, m/s.
    pub v_max: f64,
    /// Acceleration limit, m/s^2.
    pub a_max: f64,
    /// Braking limit, m/s^2; defaults to `a_max`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_max: Option<f64>,
}

/// Car-like model of the method, section 4.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CarSpec {
    /// Mass, kg.
    pub mass: f64,
    /// Largest tangential (driving) force, N, > 0.
    pub f_max: f64,
    /// Smallest tangential (braking) force, N, < 0.
    pub f_min: f64,
    /// Friction coefficient.
    pub mu: f64,
    /// Top speed, m/s.
    pub v_max: f64,
}

/// A path object: exactly one of the three kinds of `shared/FORMATS.md`. Kept flat so a wrong
/// combination gets a precise message from [`crate::path::Path::from_spec`].
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathSpec {
    /// Start pose `[x, y, theta]` of a primitive path.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<[f64; 3]>,
    /// Primitives of a primitive path.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segments: Option<Vec<PathPrimitive>>,
    /// Poses `[x, y, theta]` of a pose path.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poses: Option<Vec<[f64; 3]>>,
    /// Points `[x, y]` of a waypoint path.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub waypoints: Option<Vec<[f64; 2]>>,
    /// Largest curvature of a waypoint path's turns, 1/m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kappa_max: Option<f64>,
    /// Largest curvature rate of a waypoint path's SCC turns, 1/m^2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_max: Option<f64>,
}

/// A path primitive: `{"line": L}`, `{"arc": {...}}` or `{"clothoid": {...}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum PathPrimitive {
    /// Straight line of the given length.
    Line(f64),
    /// Circular arc; `angle > 0` turns left. Length `radius * |angle|`.
    Arc {
        /// Radius, > 0.
        radius: f64,
        /// Signed turn angle, radians.
        angle: f64,
    },
    /// Clothoid with curvature linear from `k0` to `k1`.
    Clothoid {
        /// Length, > 0.
        length: f64,
        /// Start curvature.
        k0: f64,
        /// End curvature.
        k1: f64,
    },
}

/// A moving obstacle: a path and a fixed motion along it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MovingObstacleSpec {
    /// Unique id (shared namespace with robots).
    pub id: String,
    /// Convex counter-clockwise polygon in the obstacle frame.
    pub footprint: Vec<[f64; 2]>,
    /// The obstacle's path.
    pub path: PathSpec,
    /// Its fixed motion, in the schedule's phase format.
    pub profile: Vec<Phase>,
}
