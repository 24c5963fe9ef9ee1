//! Hot replanning messages: a path change request to the planner and its answer
//! (request-response on `kinofleet/<prefix>/planner/replan`).

use super::messages::MESSAGE_VERSION;
use iceoryx2::prelude::ZeroCopySend;

/// Most robots one replan request changes.
pub const MAX_CHANGES: usize = 16;
/// Most bytes of one new path, as `shared/FORMATS.md` JSON (a robot's `path` object).
pub const MAX_PATH_JSON: usize = 16 * 1024;
/// Most bytes of a refusal reason.
pub const MAX_REASON: usize = 480;

/// One robot's new path.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
pub struct PathChangeMsg {
    /// Robot id bytes (UTF-8), `id_len` used.
    pub id: [u8; 32],
    /// Used bytes of `id`.
    pub id_len: u32,
    /// Used bytes of `path_json`.
    pub path_json_len: u32,
    /// The new path from the robot's current position onward: a `shared/FORMATS.md` `path` object.
    pub path_json: [u8; MAX_PATH_JSON],
}

/// A request to change robots' paths while the fleet moves.
#[derive(Debug, ZeroCopySend)]
#[type_name("kinofleet::ReplanRequestV2")]
#[repr(C)]
pub struct ReplanRequestMsg {
    /// [`MESSAGE_VERSION`].
    pub version: u32,
    /// Used entries of `changes`.
    pub change_count: u32,
    /// The requester's id for this request (echoed in the answer).
    pub request_id: u64,
    /// The changes.
    pub changes: [PathChangeMsg; MAX_CHANGES],
}

/// [`ReplanResponseMsg::outcome`]: the new schedule is published and takes over at `switch_ns`.
pub const REPLAN_ACCEPTED: u32 = 1;
/// [`ReplanResponseMsg::outcome`]: refused (see `reason`); the running schedule continues.
pub const REPLAN_REFUSED: u32 = 2;

/// Stage times of a replan, ns: indices into [`ReplanResponseMsg::stage_ns`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(usize)]
pub enum ReplanStage {
    /// Predicting states at the switch, cutting and joining paths.
    Prepare = 0,
    /// Zones of pairs involving changed robots (the others are reused).
    Zones = 1,
    /// Choosing the crossing order: the precedence search keeping the running order, then the
    /// critical-path local search.
    Order = 2,
    /// Profile synthesis.
    Synthesis = 3,
    /// Independent check of the joined schedule from the switch on.
    Check = 4,
    /// Encoding and publishing.
    Publish = 5,
    /// From request receipt to publication.
    Total = 6,
}

/// The answer to a [`ReplanRequestMsg`].
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("kinofleet::ReplanResponseV2")]
#[repr(C)]
pub struct ReplanResponseMsg {
    /// [`MESSAGE_VERSION`].
    pub version: u32,
    /// [`REPLAN_ACCEPTED`] or [`REPLAN_REFUSED`].
    pub outcome: u32,
    /// The request's `request_id`.
    pub request_id: u64,
    /// The new schedule's id (0 when refused).
    pub schedule_id: u64,
    /// CLOCK_MONOTONIC time at which it takes over, ns (0 when refused).
    pub switch_ns: u64,
    /// Schedule time of the switch, s.
    pub switch_time: f64,
    /// Makespan of the new schedule, s (of the running one when refused).
    pub makespan: f64,
    /// Stage times, ns, indexed by [`ReplanStage`].
    pub stage_ns: [u64; 8],
    /// Zones reused from the running schedule and zones recomputed.
    pub zones_reused: u32,
    /// Zones recomputed (pairs involving a changed robot).
    pub zones_recomputed: u32,
    /// Requests merged into this replan (1 when alone).
    pub merged: u32,
    /// Used bytes of `reason`.
    pub reason_len: u32,
    /// Why it was refused (UTF-8); on an accepted replan a note for the operator (robots
    /// planned ready to stop), or empty.
    pub reason: [u8; MAX_REASON],
}

impl ReplanResponseMsg {
    /// A refusal of `request_id` for `reason` (cut at [`MAX_REASON`] bytes on a char boundary).
    pub fn refused(request_id: u64, makespan: f64, reason: &str) -> ReplanResponseMsg {
        ReplanResponseMsg {
            version: MESSAGE_VERSION,
            outcome: REPLAN_REFUSED,
            request_id,
            schedule_id: 0,
            switch_ns: 0,
            switch_time: 0.0,
            makespan,
            stage_ns: [0; 8],
            zones_reused: 0,
            zones_recomputed: 0,
            merged: 1,
            reason_len: 0,
            reason: [0; MAX_REASON],
        }
        .with_reason(reason)
    }

    /// This answer with `reason` as its text (cut at [`MAX_REASON`] bytes on a char boundary).
    pub fn with_reason(mut self, reason: &str) -> ReplanResponseMsg {
        let mut end = reason.len().min(MAX_REASON);
        while !reason.is_char_boundary(end) {
            end -= 1;
        }
        self.reason = [0; MAX_REASON];
        self.reason[..end].copy_from_slice(&reason.as_bytes()[..end]);
        self.reason_len = end as u32;
        self
    }

    /// The refusal reason as text.
    pub fn reason(&self) -> &str {
        let len = (self.reason_len as usize).min(MAX_REASON);
        std::str::from_utf8(&self.reason[..len]).unwrap_or("(reason not UTF-8)")
    }
}

/// A change as received: robot id and path JSON.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedChange {
    /// Robot id.
    pub robot: String,
    /// The path object, JSON.
    pub path_json: String,
}

/// Why a replan request is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplanDecodeError {
    /// Another message version.
    #[error("replan request version {found}, expected {MESSAGE_VERSION}")]
    Version {
        /// Version found.
        found: u32,
    },
    /// No change, or more than [`MAX_CHANGES`].
    #[error("replan request holds {count} changes; 1 to {MAX_CHANGES} are allowed")]
    Count {
        /// Count found.
        count: u32,
    },
    /// A change's id or path is not UTF-8 or overflows its field.
    #[error("changes[{index}]: {field} is not valid UTF-8 within its capacity")]
    Text {
        /// Change index.
        index: usize,
        /// `id` or `path_json`.
        field: &'static str,
    },
}

/// Validates a request's framing (the paths themselves are validated by the planner).
pub fn decode_replan(msg: &ReplanRequestMsg) -> Result<Vec<DecodedChange>, ReplanDecodeError> {
    if msg.version != MESSAGE_VERSION {
        return Err(ReplanDecodeError::Version { found: msg.version });
    }
    let count = msg.change_count as usize;
    if count == 0 || count > MAX_CHANGES {
        return Err(ReplanDecodeError::Count {
            count: msg.change_count,
        });
    }
    let text = |bytes: &[u8], len: u32, index: usize, field: &'static str| {
        bytes
            .get(..len as usize)
            .and_then(|b| std::str::from_utf8(b).ok())
            .filter(|s| !s.is_empty())
            .map(str::to_string)
            .ok_or(ReplanDecodeError::Text { index, field })
    };
    msg.changes[..count]
        .iter()
        .enumerate()
        .map(|(index, c)| {
            Ok(DecodedChange {
                robot: text(&c.id, c.id_len, index, "id")?,
                path_json: text(&c.path_json, c.path_json_len, index, "path_json")?,
            })
        })
        .collect()
}

/// Why a request could not be written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplanEncodeError {
    /// No change, or more than [`MAX_CHANGES`].
    #[error("{count} changes; 1 to {MAX_CHANGES} are allowed")]
    Count {
        /// Count given.
        count: usize,
    },
    /// A robot id longer than 31 bytes.
    #[error("robot id {0:?} is longer than 31 bytes")]
    Id(String),
    /// A path longer than [`MAX_PATH_JSON`] bytes of JSON.
    #[error("the path of robot {robot:?} is {bytes} bytes of JSON; at most {MAX_PATH_JSON} fit")]
    PathTooLong {
        /// Robot id.
        robot: String,
        /// Its size.
        bytes: usize,
    },
}

/// Writes `changes` into a zeroed request.
pub fn encode_replan(
    msg: &mut ReplanRequestMsg,
    request_id: u64,
    changes: &[DecodedChange],
) -> Result<(), ReplanEncodeError> {
    if changes.is_empty() || changes.len() > MAX_CHANGES {
        return Err(ReplanEncodeError::Count {
            count: changes.len(),
        });
    }
    msg.version = MESSAGE_VERSION;
    msg.request_id = request_id;
    msg.change_count = changes.len() as u32;
    for (slot, change) in msg.changes.iter_mut().zip(changes) {
        let id = change.robot.as_bytes();
        if id.len() > 31 {
            return Err(ReplanEncodeError::Id(change.robot.clone()));
        }
        let json = change.path_json.as_bytes();
        if json.len() > MAX_PATH_JSON {
            return Err(ReplanEncodeError::PathTooLong {
                robot: change.robot.clone(),
                bytes: json.len(),
            });
        }
        slot.id[..id.len()].copy_from_slice(id);
        slot.id_len = id.len() as u32;
        slot.path_json[..json.len()].copy_from_slice(json);
        slot.path_json_len = json.len() as u32;
    }
    Ok(())
}
