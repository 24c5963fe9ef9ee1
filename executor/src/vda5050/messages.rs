//! The VDA 5050 2.1.0 messages the master control sends, as the official JSON schemas define
//! them (`executor/vda5050/2.1.0/*.schema`; the tests validate every message built against
//! them). Field names are the spec's (camelCase on the wire).

use serde::{Deserialize, Serialize};

/// The protocol version this master control speaks.
pub const PROTOCOL_VERSION: &str = "2.1.0";

/// The header every VDA 5050 message starts with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Header {
    /// Per topic and vehicle, incremented with every message sent.
    pub header_id: u32,
    /// ISO 8601 UTC, `YYYY-MM-DDTHH:mm:ss.sssZ`.
    pub timestamp: String,
    /// [`PROTOCOL_VERSION`].
    pub version: String,
    /// The vehicle's manufacturer.
    pub manufacturer: String,
    /// The vehicle's serial number.
    pub serial_number: String,
}

/// An `order`: the nodes and edges a vehicle drives, its base released.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Order {
    /// The header.
    #[serde(flatten)]
    pub header: Header,
    /// Stays the same over the updates of one order.
    pub order_id: String,
    /// 0 for a new order, incremented by each update.
    pub order_update_id: u32,
    /// Nodes in driving order.
    pub nodes: Vec<Node>,
    /// Edges in driving order, one fewer than nodes.
    pub edges: Vec<Edge>,
}

/// A node of an order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Node {
    /// Unique within the order.
    pub node_id: String,
    /// Its place in the order: nodes take the even numbers from 0, edges the odd ones.
    pub sequence_id: u32,
    /// Whether it is part of the base (the vehicle may drive to it).
    pub released: bool,
    /// Where it is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub node_position: Option<NodePosition>,
    /// Actions at the node (none are sent yet).
    pub actions: Vec<Action>,
}

/// Where a node is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct NodePosition {
    /// m.
    pub x: f64,
    /// m.
    pub y: f64,
    /// Heading in `[-pi, pi]`, rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theta: Option<f64>,
    /// How far from the node the vehicle may be and still count as on it, m.
    #[serde(rename = "allowedDeviationXY", skip_serializing_if = "Option::is_none")]
    pub allowed_deviation_xy: Option<f64>,
    /// The same for its heading, rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub allowed_deviation_theta: Option<f64>,
    /// The map the coordinates refer to.
    pub map_id: String,
}

/// An edge of an order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Edge {
    /// Unique within the order.
    pub edge_id: String,
    /// Its place in the order (odd).
    pub sequence_id: u32,
    /// Whether it is part of the base.
    pub released: bool,
    /// The node it starts at.
    pub start_node_id: String,
    /// The node it ends at.
    pub end_node_id: String,
    /// Highest speed on it, m/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_speed: Option<f64>,
    /// Its length, m.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub length: Option<f64>,
    /// The exact path to follow.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trajectory: Option<Trajectory>,
    /// Actions on the edge (none are sent yet).
    pub actions: Vec<Action>,
}

/// An edge's path as a NURBS.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Trajectory {
    /// Degree.
    pub degree: u32,
    /// Knots in `[0, 1]`.
    pub knot_vector: Vec<f64>,
    /// Control points.
    pub control_points: Vec<ControlPoint>,
}

/// A NURBS control point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControlPoint {
    /// m.
    pub x: f64,
    /// m.
    pub y: f64,
    /// Weight (1 if omitted).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weight: Option<f64>,
}

/// An action (of an order's node or edge, or an instant action).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Action {
    /// For example `startPause`.
    pub action_type: String,
    /// Unique per action.
    pub action_id: String,
    /// `NONE`, `SOFT` or `HARD`.
    pub blocking_type: String,
}

/// `instantActions`: actions a vehicle executes as soon as they arrive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct InstantActions {
    /// The header.
    #[serde(flatten)]
    pub header: Header,
    /// The actions.
    pub actions: Vec<Action>,
}

/// Instant action: stop driving and hold (the vehicle brakes within its own limits).
pub const START_PAUSE: &str = "startPause";
/// Instant action: carry on after [`START_PAUSE`].
pub const STOP_PAUSE: &str = "stopPause";
/// Instant action: drop the order (the vehicle stops at its next node, or where it is).
pub const CANCEL_ORDER: &str = "cancelOrder";
/// Instant action: publish the factsheet.
pub const FACTSHEET_REQUEST: &str = "factsheetRequest";

/// `connection`: whether a vehicle is connected to the broker (QoS 1, retained; the
/// vehicle's MQTT last will says `CONNECTIONBROKEN`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Connection {
    /// The header.
    #[serde(flatten)]
    pub header: Header,
    /// `ONLINE`, `OFFLINE` or `CONNECTIONBROKEN`.
    pub connection_state: ConnectionState,
}

/// [`Connection::connection_state`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum ConnectionState {
    /// Connected.
    Online,
    /// Disconnected in a coordinated way.
    Offline,
    /// The connection ended unexpectedly (the broker sent the last will).
    Connectionbroken,
}

/// ISO 8601 UTC of `unix_ms` milliseconds since 1970, `YYYY-MM-DDTHH:mm:ss.sssZ`.
pub fn iso8601(unix_ms: u64) -> String {
    let (days, ms) = (unix_ms / 86_400_000, unix_ms % 86_400_000);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{:03}Z",
        ms / 3_600_000,
        ms / 60_000 % 60,
        ms / 1000 % 60,
        ms % 1000
    )
}
