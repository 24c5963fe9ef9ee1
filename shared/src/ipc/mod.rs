//! The iceoryx2 messages between the planner, the executor and each robot's endpoint.
//!
//! Every message is `#[repr(C)]`, [`ZeroCopySend`](iceoryx2::prelude::ZeroCopySend) and has a
//! versioned `type_name`, so processes built from different versions refuse to connect instead
//! of misreading each other. Capacities are fixed (arrays plus a count):
//!
//! | limit | value |
//! |---|---|
//! | robots per schedule | [`MAX_ROBOTS`] |
//! | phases per robot | [`MAX_PHASES`] |
//! | path pieces per robot | [`MAX_PIECES`] |
//! | id bytes | [`MAX_ID_BYTES`](crate::fleet::MAX_ID_BYTES) |
//!
//! Layout of [`ScheduleMsg`] (about 1 MB, so it is filled in place in shared memory with
//! [`zeroed::publish_in_place`]): a header (version, counts, schedule id, start time on the
//! shared monotonic clock, switch time) and one [`RobotPlanMsg`] per robot holding its id,
//! limits, phases and exact path pieces. Receivers validate everything with
//! [`decode_schedule`] before use; a malformed message is rejected, never executed.
//!
//! Every message type lives in `messages` (re-exported here), except the replan request and
//! response, which live with their codec in [`replan`]:
//!
//! | message | service | publisher / server | subscriber / client |
//! |---|---|---|---|
//! | [`ScheduleMsg`] | `schedule` | planner | executor, endpoints |
//! | [`SetpointMsg`] | `robot/<id>/setpoint` | executor | the robot's endpoint |
//! | [`StateMsg`] | `robot/<id>/state` | the robot's endpoint | anyone watching |
//! | [`ExecutorStatusMsg`] | `executor/status` | executor | anyone watching |
//! | [`PlannerStatusMsg`] | `planner/status` (request-response) | planner | anyone asking |
//! | [`replan::ReplanRequestMsg`], [`replan::ReplanResponseMsg`] | `planner/replan` | planner | operators |
//!
//! Services are named under one prefix ([`ServiceNames`]) so that several fleets (or tests) can
//! run side by side on one machine.

pub mod error;
mod messages;
pub mod node;
pub mod replan;
mod schedule_codec;
pub mod services;
pub mod zeroed;

pub use error::{IpcSetupError, ServiceError, ServiceOpenCause};
pub use messages::{
    COMMAND_PAUSE, COMMAND_RESUME, EXECUTOR_FINAL, EXECUTOR_PAUSED, ExecutorCommandMsg,
    ExecutorStatusMsg, GATE_OBSTACLE, GATE_ROBOT, GateMsg, MAX_PHASES, MAX_PIECES, MAX_ROBOTS,
    MAX_TAKEOVER_REFUSALS, MESSAGE_VERSION, PhaseMsg, PieceKind, PieceMsg, PlannerStatusMsg,
    REFUSAL_GIVEN_UP, REFUSAL_NOTHING_TO_REDO, REFUSAL_REPLANNED, REFUSAL_REPLANNING,
    REFUSED_CANNOT_STOP, REFUSED_OFF_PATH, REFUSED_OFF_PLAN_POSITION, REFUSED_OFF_PLAN_SPEED,
    RobotPlanMsg, SCHEDULE_RESETS_CLOCKS, SETPOINT_HELD, STATE_ARRIVED, STATE_FAULT, ScheduleMsg,
    SetpointMsg, StateMsg, TAKEOVER_TRAIL, TakeoverRefusalMsg, refusal_reason,
};
pub use node::{CONFIG_ENV, iceoryx_config, open_node, open_node_of};
pub use schedule_codec::{
    DecodeError, DecodedRobot, DecodedSchedule, EncodeError, RobotDecodeError, decode_schedule,
    encode_gates, encode_schedule,
};

/// The iceoryx2 files this machine holds right now (in `/dev/shm` and `/tmp/iceoryx2`),
/// except iceoryx2's one persistent, machine-wide node counter (`*.global_mgmt`), which it
/// keeps on purpose. Compare two snapshots to see what a run left behind.
pub fn iceoryx_resources() -> std::collections::BTreeSet<std::path::PathBuf> {
    fn walk(dir: &std::path::Path, out: &mut std::collections::BTreeSet<std::path::PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                walk(&path, out);
            } else if !path.to_string_lossy().ends_with(".global_mgmt") {
                out.insert(path);
            }
        }
    }
    let mut out = std::collections::BTreeSet::new();
    for dir in ["/dev/shm", "/tmp/iceoryx2"] {
        walk(std::path::Path::new(dir), &mut out);
    }
    out
}

/// Service names of one fleet, all under `kinofleet/<prefix>/`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    prefix: String,
}

/// Why a service prefix is unusable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("service prefix {0:?} must be 1 to 64 characters of A-Z, a-z, 0-9, '-' or '_'")]
pub struct PrefixError(pub String);

impl ServiceNames {
    /// Names under `prefix`.
    pub fn new(prefix: &str) -> Result<ServiceNames, PrefixError> {
        let ok = !prefix.is_empty()
            && prefix.len() <= 64
            && prefix
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if ok {
            Ok(ServiceNames {
                prefix: prefix.to_string(),
            })
        } else {
            Err(PrefixError(prefix.to_string()))
        }
    }

    /// The schedule service (planner publishes, executor subscribes).
    pub fn schedule(&self) -> String {
        format!("kinofleet/{}/schedule", self.prefix)
    }

    /// One robot's setpoints (executor publishes, the robot's endpoint subscribes).
    pub fn setpoints(&self, robot: &str) -> String {
        format!("kinofleet/{}/robot/{robot}/setpoint", self.prefix)
    }

    /// One robot's state (the endpoint publishes).
    pub fn state(&self, robot: &str) -> String {
        format!("kinofleet/{}/robot/{robot}/state", self.prefix)
    }

    /// The planner's path change requests.
    pub fn replan(&self) -> String {
        format!("kinofleet/{}/planner/replan", self.prefix)
    }

    /// The planner's status query.
    pub fn planner_status(&self) -> String {
        format!("kinofleet/{}/planner/status", self.prefix)
    }

    /// The executor's status.
    pub fn status(&self) -> String {
        format!("kinofleet/{}/executor/status", self.prefix)
    }

    /// The executor's operator commands (pause, resume).
    pub fn executor_command(&self) -> String {
        format!("kinofleet/{}/executor/command", self.prefix)
    }
}
