//! A simulated VDA 5050 vehicle: it drives the released base of its order along the edges'
//! NURBS trajectories with its own acceleration and braking limits (no kinofleet setpoint:
//! only what the order says), stops at the base's end, takes order updates stitched at that
//! end, pauses and resumes on `startPause`/`stopPause`, reports its `state`, and on
//! `cancelOrder` stops at its next node (or where it stands), then deletes its order
//! (`RUNNING` until it stands, then `FINISHED`; VDA 5050 6.6.3).
//!
//! When to use: [`VdaVehicle`] is the pure model (tests step it); `kinofleet-vda-sim` runs
//! vehicles over MQTT.

use kinofleet_executor::vda5050::messages::{
    CANCEL_ORDER, InstantActions, Order, PROTOCOL_VERSION, START_PAUSE, STOP_PAUSE, iso8601,
};
use kinofleet_executor::vda5050::nurbs::Nurbs;
use kinofleet_shared::document::TraceSample;
use kinofleet_shared::dynamics::Limits;
use serde_json::{Value, json};

/// Points per edge when its NURBS is followed (chords of a degree-2 curve this fine are within
/// a few micrometres of it on the bundled paths).
const EDGE_POINTS: usize = 400;
/// How `kinofleet-vda-sim`'s last stdout line starts: the orders its vehicles refused.
pub const VEHICLES_REPORT: &str = "vehicles: ";
/// Below this speed a vehicle counts as standing, m/s.
const STANDING: f64 = 1e-6;
/// Rounding allowed beyond a node's deviation range when a new order's first node is
/// checked against the vehicle's pose, m.
const REACH_ROUNDING: f64 = 1e-6;

/// One node of the order the vehicle holds.
#[derive(Debug, Clone, PartialEq)]
struct NodeOnRoute {
    id: String,
    sequence_id: u32,
    released: bool,
    /// Distance from the order's first node along the edges, m.
    s: f64,
}

/// One edge: its id, sequence id, speed limit and the polyline of its trajectory.
#[derive(Debug, Clone, PartialEq)]
struct EdgeOnRoute {
    id: String,
    sequence_id: u32,
    released: bool,
    max_speed: f64,
    /// Points `[x, y]` and their distance from the order's first node.
    points: Vec<([f64; 2], f64)>,
}

/// Why an order was not taken.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OrderRefusal {
    /// An update that does not start at the end of the current base.
    #[error("update {update} of order {order} does not start at the base's end node {node}")]
    NotStitched {
        /// The order id.
        order: String,
        /// Its update id.
        update: u32,
        /// The node it should start at.
        node: String,
    },
    /// Nodes and edges do not alternate, or an edge has no trajectory.
    #[error("order {0} is malformed: {1}")]
    Malformed(String, String),
    /// A new order (an order id the vehicle does not hold) whose first node is beyond its
    /// deviation range of where the vehicle stands (VDA 5050 6.6.4, figure 8 step 4): say an
    /// update of an order it forgot in a restart.
    #[error(
        "order {order} (update {update}) starts at node {node}, {distance:.3} m from where the vehicle stands (allowed {allowed:.3} m)"
    )]
    StartOutOfReach {
        /// The order id.
        order: String,
        /// Its update id.
        update: u32,
        /// Its first node.
        node: String,
        /// How far that node is from the vehicle, m.
        distance: f64,
        /// The node's deviation range, m.
        allowed: f64,
    },
}

impl OrderRefusal {
    /// The state's `errors` entry for it (level WARNING): `validationError` for a malformed
    /// order, `orderUpdateError` for an update that does not continue the base,
    /// `noRouteError` for a new order that does not start where the vehicle stands.
    fn warning(&self, order: &Order) -> Value {
        let error_type = match self {
            OrderRefusal::Malformed(..) => "validationError",
            OrderRefusal::NotStitched { .. } => "orderUpdateError",
            OrderRefusal::StartOutOfReach { .. } => "noRouteError",
        };
        json!({
            "errorType": error_type,
            "errorLevel": "WARNING",
            "errorDescription": self.to_string(),
            "errorReferences": [
                {"referenceKey": "orderId", "referenceValue": order.order_id},
                {"referenceKey": "orderUpdateId", "referenceValue": order.order_update_id.to_string()},
            ],
        })
    }
}

/// A simulated VDA 5050 vehicle.
#[derive(Debug, Clone)]
pub struct VdaVehicle {
    /// Its manufacturer.
    pub manufacturer: String,
    /// Its serial number (the robot id).
    pub serial: String,
    /// Its own limits.
    pub limits: Limits,
    /// The map of its positions.
    pub map_id: String,
    order_id: String,
    order_update_id: u32,
    nodes: Vec<NodeOnRoute>,
    edges: Vec<EdgeOnRoute>,
    /// Index of the last node passed.
    last_node: usize,
    /// Distance from the order's first node, m.
    pub s: f64,
    /// Speed, m/s.
    pub v: f64,
    pose: [f64; 3],
    paused: bool,
    /// Held still by a fault of its own (a stall), s of vehicle time left.
    stalled_for: f64,
    /// Held still by an emergency stop it reports (`eStop`), s of vehicle time left.
    e_stopped_for: f64,
    /// The `cancelOrder` being carried out: its index in `action_states`.
    cancelling: Option<usize>,
    /// Its order was cancelled and it stopped: it drives no more until a new order.
    order_deleted: bool,
    header_id: u32,
    action_states: Vec<Value>,
    /// Messages refused.
    pub refused: u64,
    /// The warning of the last refused order, reported in every state until an order is
    /// taken (VDA 5050 6.6.4).
    order_warning: Option<Value>,
}

impl VdaVehicle {
    /// A vehicle standing at `pose` with no order.
    pub fn new(manufacturer: &str, serial: &str, limits: Limits, pose: [f64; 3]) -> VdaVehicle {
        VdaVehicle {
            manufacturer: manufacturer.to_string(),
            serial: serial.to_string(),
            limits,
            map_id: "floor".to_string(),
            order_id: String::new(),
            order_update_id: 0,
            nodes: Vec::new(),
            edges: Vec::new(),
            last_node: 0,
            s: 0.0,
            v: 0.0,
            pose,
            paused: false,
            stalled_for: 0.0,
            e_stopped_for: 0.0,
            cancelling: None,
            order_deleted: false,
            header_id: 0,
            action_states: Vec::new(),
            refused: 0,
            order_warning: None,
        }
    }

    /// Takes an order or an update of the one it holds (a repeat of the update it holds is
    /// ignored, as the spec says).
    pub fn on_order(&mut self, order: &Order) -> Result<(), OrderRefusal> {
        let taken =
            if order.order_id != self.order_id || self.nodes.is_empty() || self.order_deleted {
                self.take_new(order)
            } else if order.order_update_id <= self.order_update_id {
                Ok(())
            } else {
                self.take_update(order)
            };
        match &taken {
            Ok(()) => self.order_warning = None,
            Err(refusal) => {
                self.refused += 1;
                self.order_warning = Some(refusal.warning(order));
            }
        }
        taken
    }

    fn take_new(&mut self, order: &Order) -> Result<(), OrderRefusal> {
        let (nodes, edges) = route_of(order, 0.0)?;
        self.check_reach(order)?;
        self.order_id = order.order_id.clone();
        self.order_update_id = order.order_update_id;
        self.nodes = nodes;
        self.edges = edges;
        self.last_node = 0;
        self.s = 0.0;
        self.order_deleted = false;
        Ok(())
    }

    /// A new order must start where the vehicle stands: its first node, where it has a
    /// position, within that node's deviation range (0 when the order gives none, to
    /// [`REACH_ROUNDING`]).
    fn check_reach(&self, order: &Order) -> Result<(), OrderRefusal> {
        let Some(first) = order.nodes.first() else {
            return Ok(());
        };
        let Some(at) = &first.node_position else {
            return Ok(());
        };
        let distance = (at.x - self.pose[0]).hypot(at.y - self.pose[1]);
        let allowed = at.allowed_deviation_xy.unwrap_or(0.0).max(0.0);
        if distance <= allowed + REACH_ROUNDING {
            return Ok(());
        }
        Err(OrderRefusal::StartOutOfReach {
            order: order.order_id.clone(),
            update: order.order_update_id,
            node: first.node_id.clone(),
            distance,
            allowed,
        })
    }

    fn take_update(&mut self, order: &Order) -> Result<(), OrderRefusal> {
        let end = self.base_end();
        let stitch = self.nodes[end].clone();
        let starts_at_end = order
            .nodes
            .first()
            .is_some_and(|n| n.node_id == stitch.id && n.sequence_id == stitch.sequence_id);
        if !starts_at_end {
            return Err(OrderRefusal::NotStitched {
                order: order.order_id.clone(),
                update: order.order_update_id,
                node: stitch.id.clone(),
            });
        }
        let (nodes, edges) = route_of(order, stitch.s)?;
        // Keep the route up to the stitching node, then the update's horizon after it.
        self.nodes.truncate(end);
        self.nodes.extend(nodes);
        self.edges.retain(|e| e.sequence_id < stitch.sequence_id);
        self.edges.extend(edges);
        self.order_update_id = order.order_update_id;
        Ok(())
    }

    /// Takes instant actions: pause, resume, cancel (others are reported as failed).
    pub fn on_instant_actions(&mut self, actions: &InstantActions) {
        for action in &actions.actions {
            let status = match action.action_type.as_str() {
                START_PAUSE => {
                    self.paused = true;
                    "FINISHED"
                }
                STOP_PAUSE => {
                    self.paused = false;
                    "FINISHED"
                }
                CANCEL_ORDER if self.nodes.is_empty() || self.order_deleted => "FAILED",
                CANCEL_ORDER => {
                    self.cancel();
                    self.cancelling = Some(self.action_states.len());
                    "RUNNING"
                }
                "factsheetRequest" => "FINISHED",
                _ => "FAILED",
            };
            self.action_states.push(json!({
                "actionId": action.action_id,
                "actionType": action.action_type,
                "actionStatus": status,
            }));
        }
    }

    /// Drops the order's unreached part beyond the next node it can brake for (it stops
    /// there; never past its base's end, which it always can brake for).
    fn cancel(&mut self) {
        let stops_at = self.s + self.v * self.v / (2.0 * self.limits.d_max);
        let next = (self.last_node + 1..self.nodes.len())
            .find(|&k| self.nodes[k].s >= stops_at - 1e-9)
            .unwrap_or(self.nodes.len().saturating_sub(1))
            .min(self.base_end());
        for node in self.nodes.iter_mut().skip(next + 1) {
            node.released = false;
        }
        for edge in &mut self.edges {
            if edge.sequence_id > 2 * next as u32 {
                edge.released = false;
            }
        }
    }

    /// Holds the vehicle still for `seconds` of its time from now (it brakes first).
    pub fn stall(&mut self, seconds: f64) {
        self.stalled_for = seconds;
    }

    /// A restart of the vehicle's software while it stands: it forgets its order, its
    /// actions and its header ids, and keeps its pose.
    pub fn restart(&mut self) {
        *self = VdaVehicle {
            pose: self.pose,
            ..VdaVehicle::new(&self.manufacturer, &self.serial, self.limits, self.pose)
        };
    }

    /// Whether it stands still.
    pub fn standing(&self) -> bool {
        self.v <= STANDING
    }

    /// An emergency stop for `seconds` of its time from now: it brakes and reports `eStop`
    /// `AUTOACK` until it is released.
    pub fn emergency_stop(&mut self, seconds: f64) {
        self.e_stopped_for = seconds;
    }

    /// Index of the base's last node (the last released node).
    fn base_end(&self) -> usize {
        self.nodes.iter().rposition(|n| n.released).unwrap_or(0)
    }

    /// Whether the vehicle stands at the last node of an order released to its end.
    pub fn arrived(&self) -> bool {
        !self.nodes.is_empty()
            && self.nodes.iter().all(|n| n.released)
            && self.last_node == self.nodes.len() - 1
            && self.v <= STANDING
    }

    /// The id of the last node it passed (empty before its first order).
    pub fn state_node(&self) -> String {
        self.nodes
            .get(self.last_node)
            .map_or_else(String::new, |n| n.id.clone())
    }

    /// Its trace sample at schedule time `t` (it follows no setpoint: the setpoint fields
    /// repeat its own motion, with no tracking error).
    pub fn trace_sample(&self, t: f64) -> TraceSample {
        TraceSample {
            t,
            pose: self.pose,
            s: self.s,
            v: self.v,
            setpoint_t: t,
            setpoint_v: self.v,
            error: 0.0,
            setpoint: None,
        }
    }

    /// Its pose `[x, y, heading]`.
    pub fn pose(&self) -> [f64; 3] {
        self.pose
    }

    /// Advances `dt` seconds of vehicle time: towards the base's end at up to each edge's
    /// speed, braking in time for the next lower limit and for the end.
    pub fn step(&mut self, dt: f64) {
        if self.nodes.is_empty() {
            return;
        }
        let d = self.limits.d_max;
        let end_s = self.nodes[self.base_end()].s;
        let mut target = self.limits.v_max.min(self.edge_speed(self.s));
        if self.paused || self.stalled_for > 0.0 || self.e_stopped_for > 0.0 || self.order_deleted {
            target = 0.0;
        }
        // Braking for the base's end and for every lower edge limit ahead within it.
        target = target.min(brake_to(self.v, end_s - self.s, 0.0, d, dt));
        for edge in &self.edges {
            let start = edge.points[0].1;
            if edge.released && start > self.s && start < end_s {
                target = target.min(brake_to(self.v, start - self.s, edge.max_speed, d, dt));
            }
        }
        let v_next = (self.v + self.limits.a_max * dt)
            .min(target)
            .max(self.v - d * dt)
            .max(0.0);
        self.s = (self.s + 0.5 * (self.v + v_next) * dt).min(end_s);
        self.v = if self.s >= end_s { 0.0 } else { v_next };
        self.stalled_for = (self.stalled_for - dt).max(0.0);
        self.e_stopped_for = (self.e_stopped_for - dt).max(0.0);
        if self.v <= STANDING
            && let Some(k) = self.cancelling.take()
        {
            // Stopped: the order is deleted (its id and update id are kept).
            self.order_deleted = true;
            self.action_states[k]["actionStatus"] = json!("FINISHED");
        }
        while self.last_node + 1 < self.nodes.len()
            && self.nodes[self.last_node + 1].s <= self.s + 1e-9
        {
            self.last_node += 1;
        }
        self.pose = self.pose_at(self.s).unwrap_or(self.pose);
    }

    /// The speed limit of the edge at distance `s` (the vehicle's own at a node).
    fn edge_speed(&self, s: f64) -> f64 {
        self.edges
            .iter()
            .find(|e| e.points[0].1 <= s && s < e.points[e.points.len() - 1].1)
            .map_or(self.limits.v_max, |e| e.max_speed)
    }

    /// The pose at distance `s` along the order's edges.
    fn pose_at(&self, s: f64) -> Option<[f64; 3]> {
        let edge = self
            .edges
            .iter()
            .find(|e| s <= e.points[e.points.len() - 1].1 + 1e-12)
            .or(self.edges.last())?;
        let k = edge
            .points
            .windows(2)
            .position(|w| s <= w[1].1)
            .unwrap_or(edge.points.len() - 2);
        let ((a, sa), (b, sb)) = (edge.points[k], edge.points[k + 1]);
        let f = if sb > sa {
            ((s - sa) / (sb - sa)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let heading = (b[1] - a[1]).atan2(b[0] - a[0]);
        Some([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), heading])
    }

    /// The vehicle's `state` message now (`unix_ms` stamps it), as the 2.1.0 schema has it.
    pub fn state(&mut self, unix_ms: u64) -> Value {
        self.header_id += 1;
        let (last_id, last_seq, since) = match self.nodes.get(self.last_node) {
            Some(n) => (n.id.clone(), n.sequence_id, self.s - n.s),
            None => (String::new(), 0, 0.0),
        };
        // A deleted order has no node or edge left to report.
        let left = if self.order_deleted { 0 } else { usize::MAX };
        let node_states: Vec<Value> = self
            .nodes
            .iter()
            .skip(self.last_node + 1)
            .take(left)
            .map(|n| json!({"nodeId": n.id, "sequenceId": n.sequence_id, "released": n.released}))
            .collect();
        let edge_states: Vec<Value> = self
            .edges
            .iter()
            .filter(|e| e.sequence_id > last_seq)
            .take(left)
            .map(|e| json!({"edgeId": e.id, "sequenceId": e.sequence_id, "released": e.released}))
            .collect();
        let [x, y, theta] = self.pose;
        json!({
            "headerId": self.header_id,
            "timestamp": iso8601(unix_ms),
            "version": PROTOCOL_VERSION,
            "manufacturer": self.manufacturer,
            "serialNumber": self.serial,
            "orderId": self.order_id,
            "orderUpdateId": self.order_update_id,
            "lastNodeId": last_id,
            "lastNodeSequenceId": last_seq,
            "nodeStates": node_states,
            "edgeStates": edge_states,
            "driving": self.v > STANDING,
            "paused": self.paused,
            "distanceSinceLastNode": since.max(0.0),
            "agvPosition": {
                "x": x, "y": y, "theta": theta, "mapId": self.map_id, "positionInitialized": true
            },
            "velocity": {"vx": self.v * theta.cos(), "vy": self.v * theta.sin(), "omega": 0.0},
            "actionStates": self.action_states,
            "batteryState": {"batteryCharge": 100.0, "charging": false},
            "operatingMode": "AUTOMATIC",
            "errors": self.order_warning.iter().collect::<Vec<_>>(),
            "information": [],
            "safetyState": {
                "eStop": if self.e_stopped_for > 0.0 { "AUTOACK" } else { "NONE" },
                "fieldViolation": false
            },
            "loads": [],
        })
    }

    /// Its `factsheet` (2.1.0), with its own limits and `minOrderInterval` (s).
    pub fn factsheet(&self, min_order_interval: f64, unix_ms: u64) -> Value {
        let action = |t: &str| json!({"actionType": t, "actionScopes": ["INSTANT"]});
        json!({
            "headerId": 1,
            "timestamp": iso8601(unix_ms),
            "version": PROTOCOL_VERSION,
            "manufacturer": self.manufacturer,
            "serialNumber": self.serial,
            "typeSpecification": {
                "seriesName": "kinofleet-vda-sim",
                "agvKinematic": "DIFF",
                "agvClass": "CARRIER",
                "maxLoadMass": 0.0,
                "localizationTypes": ["NATURAL"],
                "navigationTypes": ["VIRTUAL_LINE_GUIDED"]
            },
            "physicalParameters": {
                "speedMin": 0.0,
                "speedMax": self.limits.v_max,
                "accelerationMax": self.limits.a_max,
                "decelerationMax": self.limits.d_max,
                "heightMax": 1.0,
                "width": 1.0,
                "length": 1.0
            },
            "protocolLimits": {
                "maxStringLens": {},
                "maxArrayLens": {},
                "timing": {"minOrderInterval": min_order_interval, "minStateInterval": 0.0}
            },
            "protocolFeatures": {
                "optionalParameters": [],
                "agvActions": [
                    action(START_PAUSE), action(STOP_PAUSE), action(CANCEL_ORDER),
                    action("factsheetRequest")
                ]
            },
            "agvGeometry": {},
            "loadSpecification": {}
        })
    }
}

/// The speed now from which a vehicle at speed `v` brakes with `d` to `v_end` within `gap`,
/// stepping `dt` (the trapezoidal step this model integrates with): the largest `w` with
/// `(v + w) dt / 2 + (w^2 - v_end^2) / (2 d) <= gap`.
fn brake_to(v: f64, gap: f64, v_end: f64, d: f64, dt: f64) -> f64 {
    let room = v_end * v_end + 2.0 * d * (gap - 0.5 * v * dt);
    if room <= 0.0 {
        return 0.0;
    }
    (-0.5 * d * dt + (0.25 * d * d * dt * dt + room).sqrt()).max(0.0)
}

/// An order's nodes and edges as a route whose first node is at distance `s0`.
fn route_of(order: &Order, s0: f64) -> Result<(Vec<NodeOnRoute>, Vec<EdgeOnRoute>), OrderRefusal> {
    let bad = |why: &str| OrderRefusal::Malformed(order.order_id.clone(), why.to_string());
    if order.nodes.is_empty() || order.edges.len() + 1 != order.nodes.len() {
        return Err(bad("it needs one edge fewer than nodes"));
    }
    let mut nodes = vec![NodeOnRoute {
        id: order.nodes[0].node_id.clone(),
        sequence_id: order.nodes[0].sequence_id,
        released: order.nodes[0].released,
        s: s0,
    }];
    let mut edges = Vec::new();
    let mut s = s0;
    for (edge, node) in order.edges.iter().zip(&order.nodes[1..]) {
        let trajectory = edge
            .trajectory
            .as_ref()
            .ok_or_else(|| bad("an edge has no trajectory"))?;
        let nurbs = Nurbs {
            degree: trajectory.degree,
            knots: trajectory.knot_vector.clone(),
            control_points: trajectory
                .control_points
                .iter()
                .map(|p| [p.x, p.y, p.weight.unwrap_or(1.0)])
                .collect(),
        };
        if nurbs.control_points.len() < 3 {
            return Err(bad("a trajectory has fewer than 3 control points"));
        }
        let mut points = Vec::with_capacity(EDGE_POINTS + 1);
        let mut previous = nurbs.point_at(0.0);
        for k in 0..=EDGE_POINTS {
            let p = nurbs.point_at(k as f64 / EDGE_POINTS as f64);
            s += (p[0] - previous[0]).hypot(p[1] - previous[1]);
            points.push((p, s));
            previous = p;
        }
        edges.push(EdgeOnRoute {
            id: edge.edge_id.clone(),
            sequence_id: edge.sequence_id,
            released: edge.released,
            max_speed: edge.max_speed.unwrap_or(f64::INFINITY),
            points,
        });
        nodes.push(NodeOnRoute {
            id: node.node_id.clone(),
            sequence_id: node.sequence_id,
            released: node.released,
            s,
        });
    }
    Ok((nodes, edges))
}
