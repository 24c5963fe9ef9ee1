//! What a vehicle's `state` message says of its progress, read defensively: a message that is
//! malformed, from another vehicle or order, out of order (its `headerId` not newer than the
//! newest taken) or naming a node the route does not have is rejected with a typed reason for
//! the caller to log and count, never acted on.
//!
//! When to use: one [`Progress`] per vehicle and order; [`Progress::accept`] on every message
//! of its `state` topic; [`VehicleState::is_faulted`] says when its dependents must be held as
//! behind a lost robot.

use serde::Deserialize;

/// The part of a VDA 5050 `state` message the master control acts on (the rest is ignored).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct VehicleState {
    /// Incremented with every state message.
    pub header_id: u32,
    /// The vehicle's manufacturer.
    pub manufacturer: String,
    /// Its serial number.
    pub serial_number: String,
    /// The order it executes (empty when it has none).
    pub order_id: String,
    /// The update of that order it holds.
    pub order_update_id: u32,
    /// The last node it reached.
    pub last_node_id: String,
    /// That node's sequence id.
    pub last_node_sequence_id: u32,
    /// Whether it is driving.
    pub driving: bool,
    /// Distance driven since the last node, m.
    #[serde(default)]
    pub distance_since_last_node: Option<f64>,
    /// Whether it is paused (an instant action or a button).
    #[serde(default)]
    pub paused: Option<bool>,
    /// `AUTOMATIC`, `SEMIAUTOMATIC`, `MANUAL`, `SERVICE` or `TEACHIN`.
    pub operating_mode: String,
    /// Emergency stop and protective fields.
    pub safety_state: SafetyState,
    /// Its errors.
    pub errors: Vec<VehicleError>,
    /// The states of its actions (instant actions among them).
    #[serde(default)]
    pub action_states: Vec<ActionState>,
    /// Where it is on the map, when it knows.
    #[serde(default)]
    pub agv_position: Option<AgvPosition>,
}

/// A vehicle's position on the map.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct AgvPosition {
    /// m.
    pub x: f64,
    /// m.
    pub y: f64,
}

/// The state of one action a vehicle reports.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct ActionState {
    /// The action's id.
    pub action_id: String,
    /// `WAITING`, `INITIALIZING`, `RUNNING`, `PAUSED`, `FINISHED` or `FAILED`.
    pub action_status: String,
}

/// A vehicle's safety state.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct SafetyState {
    /// `AUTOACK`, `MANUAL`, `REMOTE` or `NONE`.
    pub e_stop: String,
    /// Whether a protective field is violated.
    pub field_violation: bool,
}

/// One error a vehicle reports.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct VehicleError {
    /// Its type.
    pub error_type: String,
    /// `WARNING` or `FATAL`.
    pub error_level: String,
}

impl VehicleState {
    /// Whether the vehicle does not follow its order on its own now: an emergency stop, a
    /// violated protective field, a fatal error, or a mode the master control does not drive.
    pub fn is_faulted(&self) -> bool {
        self.safety_state.e_stop != "NONE"
            || self.safety_state.field_violation
            || self.errors.iter().any(|e| e.error_level == "FATAL")
            || !matches!(self.operating_mode.as_str(), "AUTOMATIC" | "SEMIAUTOMATIC")
    }
}

/// Why a state message was not acted on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StateRejection {
    /// Not JSON, or a required field missing or of the wrong type.
    #[error("malformed state: {0}")]
    Malformed(String),
    /// From another vehicle than the topic's.
    #[error("state of {manufacturer}/{serial_number} on another vehicle's topic")]
    OtherVehicle {
        /// Its manufacturer.
        manufacturer: String,
        /// Its serial number.
        serial_number: String,
    },
    /// About another order than the one sent.
    #[error("state about order {0:?}, not the current one")]
    OtherOrder(String),
    /// Not newer than the newest taken.
    #[error("out of order: headerId {header_id} after {newest}")]
    Stale {
        /// Its header id.
        header_id: u32,
        /// The newest taken.
        newest: u32,
    },
    /// A node the route does not have (or an odd sequence id: those are edges).
    #[error("node {node_id:?} with sequence id {sequence_id} is not on the route")]
    UnknownNode {
        /// The node id.
        node_id: String,
        /// Its sequence id.
        sequence_id: u32,
    },
    /// A negative or non-finite distance since the last node.
    #[error("distanceSinceLastNode {0} is not a distance")]
    BadDistance(f64),
}

/// A vehicle's progress along its route, from its state messages.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    manufacturer: String,
    serial_number: String,
    order_id: String,
    /// Node ids and arc lengths of the route, by node index.
    nodes: Vec<(String, f64)>,
    newest: Option<u32>,
    /// Arc length of the newest accepted state, m.
    pub s: f64,
    /// Messages rejected so far.
    pub rejected: u64,
}

impl Progress {
    /// The progress of vehicle `manufacturer`/`serial_number` on order `order_id`, whose
    /// nodes are `nodes` (ids and arc lengths, in route order), starting at its first node.
    pub fn new(
        manufacturer: &str,
        serial_number: &str,
        order_id: &str,
        nodes: Vec<(String, f64)>,
    ) -> Progress {
        Progress {
            manufacturer: manufacturer.to_string(),
            serial_number: serial_number.to_string(),
            order_id: order_id.to_string(),
            s: nodes.first().map_or(0.0, |n| n.1),
            nodes,
            newest: None,
            rejected: 0,
        }
    }

    /// Takes a changed route (a replanned schedule took over): the nodes up to the
    /// vehicle's base are unchanged, those after it are new. The newest header and arc length
    /// carry over.
    pub fn reroute(&mut self, nodes: Vec<(String, f64)>) {
        self.nodes = nodes;
    }

    /// Takes a new order `order_id` on `nodes` (after a cancelled or lost one): states of the
    /// old order are another order's from now on, so header ids count anew (a restarted
    /// vehicle starts them again). The arc length carries over.
    pub fn renew(&mut self, order_id: &str, nodes: Vec<(String, f64)>) {
        self.order_id = order_id.to_string();
        self.nodes = nodes;
        self.newest = None;
    }

    /// Reads one message of the vehicle's `state` topic: the state and the arc length it
    /// puts the vehicle at, or why it was rejected (counted in [`Progress::rejected`]).
    pub fn accept(&mut self, text: &str) -> Result<(VehicleState, f64), StateRejection> {
        let taken = self.check(text);
        match &taken {
            Ok((state, s)) => {
                self.newest = Some(state.header_id);
                self.s = *s;
            }
            Err(_) => self.rejected += 1,
        }
        taken
    }

    fn check(&self, text: &str) -> Result<(VehicleState, f64), StateRejection> {
        let state: VehicleState =
            serde_json::from_str(text).map_err(|e| StateRejection::Malformed(e.to_string()))?;
        if state.manufacturer != self.manufacturer || state.serial_number != self.serial_number {
            return Err(StateRejection::OtherVehicle {
                manufacturer: state.manufacturer,
                serial_number: state.serial_number,
            });
        }
        if state.order_id != self.order_id {
            return Err(StateRejection::OtherOrder(state.order_id));
        }
        if let Some(newest) = self.newest
            && state.header_id <= newest
        {
            return Err(StateRejection::Stale {
                header_id: state.header_id,
                newest,
            });
        }
        let k = state.last_node_sequence_id as usize / 2;
        let known = state.last_node_sequence_id.is_multiple_of(2)
            && self
                .nodes
                .get(k)
                .is_some_and(|(id, _)| *id == state.last_node_id);
        if !known {
            return Err(StateRejection::UnknownNode {
                node_id: state.last_node_id,
                sequence_id: state.last_node_sequence_id,
            });
        }
        let driven = state.distance_since_last_node.unwrap_or(0.0);
        if !(driven.is_finite() && driven >= 0.0) {
            return Err(StateRejection::BadDistance(driven));
        }
        // Never past the next node: it would have reported that node.
        let next = self.nodes.get(k + 1).map_or(self.nodes[k].1, |n| n.1);
        let s = (self.nodes[k].1 + driven).min(next);
        Ok((state, s))
    }
}
