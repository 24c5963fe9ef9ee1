//! A robot's schedule as VDA 5050 orders: nodes at its start (or where it stands, after a
//! cancelled order), at every stop line its gates put on its path, at its goal, and between
//! them at most [`Route::node_spacing`] apart; edges between them carrying the exact path
//! ([`super::nurbs`]) and the schedule's top speed on them. The base (released nodes and
//! edges) ends at the decision point, at the latest the node at the first stop line whose
//! gate has not released, which the vehicle's own braking stops it at, the same rule as the
//! executor's gating (the master control may end it sooner). An update (`orderUpdateId` + 1)
//! starts at the old decision point (the stitching node, unchanged) and releases up to the
//! next one.
//!
//! Sequence ids as the spec defines them: node `k` of the route is `2 k`, the edge after it
//! `2 k + 1`, fixed over every update; a new order's route starts again at node 0.

use super::messages::{
    ControlPoint, Edge, Header, Node, NodePosition, Order, PROTOCOL_VERSION, Trajectory,
};
use super::nurbs::{CLOTHOID_TOLERANCE, trajectory};
use kinofleet_shared::path::{Path, wrap_angle};
use kinofleet_shared::profile::Profile;

/// Stop lines closer than this to each other, or to the start or goal, share one node, m.
pub const NODE_MERGE: f64 = 0.01;

/// Samples of the schedule's speed per edge when its top speed is taken.
const SPEED_SAMPLES: usize = 64;

/// What a vehicle's orders are built from: one robot of a running schedule.
#[derive(Debug, Clone, Copy)]
pub struct Route<'a> {
    /// The robot's id (node and edge ids start with it).
    pub id: &'a str,
    /// Its path.
    pub path: &'a Path,
    /// Its motion in the schedule.
    pub profile: &'a Profile,
    /// Where the route starts along the path, m: 0, or where the vehicle stands when it gets
    /// a new order after a cancelled one (the first node is then a temporary node there).
    pub start_s: f64,
    /// The stop lines of its gates, m along its path, in any order.
    pub stop_lines: &'a [f64],
    /// Nodes between the stop lines at most this far apart, m (infinite: nodes only at the
    /// start, the stop lines and the goal), so a base can end short of the next stop line.
    pub node_spacing: f64,
    /// How far from a node it may be and still count as on it, m (its tracking margin).
    pub allowed_deviation: f64,
    /// The map the coordinates refer to.
    pub map_id: &'a str,
}

/// Every node and edge of a route, unreleased ([`Route::elements`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RouteElements {
    nodes: Vec<Node>,
    edges: Vec<Edge>,
}

impl RouteElements {
    /// The order message from node `first` on (0: a new order; otherwise the previous
    /// decision point, the stitching node), released up to node `decision`.
    pub fn order(&self, ids: &OrderIds, first: usize, decision: usize) -> Order {
        let last = self.nodes.len() - 1;
        let first = first.min(last);
        let nodes = (first..=last)
            .map(|k| Node {
                released: k <= decision,
                ..self.nodes[k].clone()
            })
            .collect();
        let edges = (first..last)
            .map(|k| Edge {
                released: k < decision,
                ..self.edges[k].clone()
            })
            .collect();
        Order {
            header: Header {
                header_id: ids.header_id,
                timestamp: ids.timestamp.clone(),
                version: PROTOCOL_VERSION.to_string(),
                manufacturer: ids.manufacturer.clone(),
                serial_number: ids.serial_number.clone(),
            },
            order_id: ids.order_id.clone(),
            order_update_id: ids.order_update_id,
            nodes,
            edges,
        }
    }
}

/// The identity of one order message.
#[derive(Debug, Clone, PartialEq)]
pub struct OrderIds {
    /// The message header (its `version` is set to [`PROTOCOL_VERSION`]).
    pub header_id: u32,
    /// ISO 8601 UTC.
    pub timestamp: String,
    /// The vehicle's manufacturer.
    pub manufacturer: String,
    /// The vehicle's serial number.
    pub serial_number: String,
    /// The order's id.
    pub order_id: String,
    /// 0 for a new order, then + 1 per update.
    pub order_update_id: u32,
}

impl Route<'_> {
    /// Arc lengths of the route's nodes: its start, each stop line strictly between it and
    /// the path's end (merged within [`NODE_MERGE`]), and the path's length.
    pub fn node_positions(&self) -> Vec<f64> {
        let length = self.path.length();
        let start = self.start_s.clamp(0.0, length);
        let mut lines: Vec<f64> = self
            .stop_lines
            .iter()
            .copied()
            .filter(|s| s.is_finite() && *s > start + NODE_MERGE && *s < length - NODE_MERGE)
            .collect();
        lines.sort_by(f64::total_cmp);
        let mut nodes = vec![start];
        for s in lines {
            if s - nodes[nodes.len() - 1] > NODE_MERGE {
                nodes.push(s);
            }
        }
        // A vehicle standing at its goal gets a route of that one node.
        if length - start > NODE_MERGE {
            nodes.push(length);
        }
        self.with_spacing(nodes)
    }

    /// `keys` (increasing) with nodes spread evenly between each two that are more than
    /// [`Route::node_spacing`] apart.
    fn with_spacing(&self, keys: Vec<f64>) -> Vec<f64> {
        if !(self.node_spacing.is_finite() && self.node_spacing > NODE_MERGE) {
            return keys;
        }
        let mut nodes = Vec::with_capacity(keys.len());
        for pair in keys.windows(2) {
            let (a, b) = (pair[0], pair[1]);
            let parts = ((b - a) / self.node_spacing).ceil().max(1.0) as usize;
            nodes.extend((0..parts).map(|k| a + (b - a) * k as f64 / parts as f64));
        }
        nodes.extend(keys.last());
        nodes
    }

    /// The route's node ids and arc lengths, by node index (what [`super::state::Progress`]
    /// reads states against).
    pub fn nodes(&self) -> Vec<(String, f64)> {
        self.node_positions()
            .into_iter()
            .enumerate()
            .map(|(k, s)| (self.node_id(k), s))
            .collect()
    }

    /// The decision point (a node index) when the gates whose stop lines are `stop_lines[g]`
    /// have released as `released[g]` says: the node at the nearest unreleased stop line,
    /// or the goal when every gate has released.
    pub fn decision_point(&self, released: &[bool]) -> usize {
        let nodes = self.node_positions();
        let first_closed = self
            .stop_lines
            .iter()
            .zip(released)
            .filter(|(_, r)| !**r)
            .map(|(s, _)| *s)
            .fold(f64::INFINITY, f64::min);
        Route::node_at_or_before(&nodes, first_closed)
    }

    /// The last of `nodes` (arc lengths, as [`Route::node_positions`] gives them) at or
    /// before arc length `s`, within [`NODE_MERGE`]: where a vehicle whose base may not pass
    /// `s` stops (a stop line may have merged into the start).
    pub fn node_at_or_before(nodes: &[f64], s: f64) -> usize {
        nodes
            .iter()
            .rposition(|&n| n <= s + NODE_MERGE)
            .unwrap_or(0)
    }

    /// The order message from node `first` on (0: a new order; otherwise the previous
    /// decision point, the stitching node), released up to node `decision`.
    pub fn order(&self, ids: &OrderIds, first: usize, decision: usize) -> Order {
        self.elements().order(ids, first, decision)
    }

    /// Every node and edge of the route, unreleased: built once per route (the edges' NURBS
    /// and top speeds are the costly part), then each order takes its part
    /// ([`RouteElements::order`]).
    pub fn elements(&self) -> RouteElements {
        let positions = self.node_positions();
        let last = positions.len() - 1;
        RouteElements {
            nodes: (0..=last)
                .map(|k| self.node(k, positions[k], false))
                .collect(),
            edges: (0..last)
                .map(|k| self.edge(k, positions[k], positions[k + 1], false))
                .collect(),
        }
    }

    fn node_id(&self, k: usize) -> String {
        format!("{}-n{k}", self.id)
    }

    fn node(&self, k: usize, s: f64, released: bool) -> Node {
        let pose = self.path.pose_at(s);
        Node {
            node_id: self.node_id(k),
            sequence_id: 2 * k as u32,
            released,
            node_position: Some(NodePosition {
                x: pose.x,
                y: pose.y,
                theta: Some(wrap_angle(pose.theta)),
                allowed_deviation_xy: Some(self.allowed_deviation),
                allowed_deviation_theta: None,
                map_id: self.map_id.to_string(),
            }),
            actions: Vec::new(),
        }
    }

    fn edge(&self, k: usize, from: f64, to: f64, released: bool) -> Edge {
        let nurbs = trajectory(self.path, from, to, CLOTHOID_TOLERANCE);
        Edge {
            edge_id: format!("{}-e{k}", self.id),
            sequence_id: 2 * k as u32 + 1,
            released,
            start_node_id: self.node_id(k),
            end_node_id: self.node_id(k + 1),
            max_speed: Some(self.top_speed(from, to)),
            length: Some(to - from),
            trajectory: Some(Trajectory {
                degree: nurbs.degree,
                knot_vector: nurbs.knots,
                control_points: nurbs
                    .control_points
                    .iter()
                    .map(|p| ControlPoint {
                        x: p[0],
                        y: p[1],
                        weight: Some(p[2]),
                    })
                    .collect(),
            }),
            actions: Vec::new(),
        }
    }

    /// The schedule's highest speed between arc lengths `from` and `to`, m/s; never 0 on an
    /// edge the robot drives (a vehicle would stand on it for good): where the schedule gives
    /// no speed, its top speed anywhere.
    fn top_speed(&self, from: f64, to: f64) -> f64 {
        // The profile ends where the path does, to rounding: a replanned robot's joined path
        // may be a few nanometres longer, and nothing would reach beyond the profile's end.
        let end = self.profile.phases().last().map_or(0.0, |p| p.s);
        let (from, to) = (from.min(end), to.min(end));
        // From reaching the edge's start to reaching its end (a goal is never left).
        let (t0, t1) = (
            self.profile.time_reaching(from),
            self.profile.time_reaching(to),
        );
        let top = (0..=SPEED_SAMPLES)
            .map(|k| {
                let t = t0 + (t1 - t0) * k as f64 / SPEED_SAMPLES as f64;
                self.profile.state_at(t).v
            })
            .chain(
                self.profile
                    .phases()
                    .iter()
                    .filter(|p| p.s >= from && p.s <= to)
                    .map(|p| p.v),
            )
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max);
        if top > 0.0 {
            return top;
        }
        self.profile
            .phases()
            .iter()
            .map(|p| p.v)
            .fold(0.0, f64::max)
    }
}
