//! The VDA 5050 master control: one running schedule, its vehicles' messages in, orders and
//! instant actions out. Pure: the caller passes the time and carries the messages (MQTT in
//! `kinofleet-executor vda5050`, plain calls in tests).
//!
//! Each vehicle's base ends at the node of its nearest stop line whose gate has not released,
//! released by the same [`GateBook`] as the executor's, fed with the vehicles' reported
//! progress instead of iceoryx2 states. A vehicle brakes to a stop at the end of its base on
//! its own, so whatever the timing no vehicle passes a stop line before its gate releases. A
//! vehicle that is lost (no fresh state, its connection broken or off, or it reports a fault)
//! counts as standing where it last reported, so the vehicles ordered after it wait at their
//! gates before its zones, as in the executor.
//!
//! Order updates follow the spec: each starts at the previous base's end (the stitching
//! node), carries `orderUpdateId` + 1, goes out only once the vehicle's state shows it holds
//! the previous update, and never sooner than the factsheet's `minOrderInterval` after the
//! previous order. An order the vehicle does not acknowledge is sent again.

use super::factsheet::{Factsheet, FactsheetRejection};
use super::messages::{
    Action, CANCEL_ORDER, Connection, ConnectionState, FACTSHEET_REQUEST, Header, InstantActions,
    PROTOCOL_VERSION, START_PAUSE, STOP_PAUSE, iso8601,
};
use super::mqtt::{Incoming, Outgoing};
use super::order::{OrderIds, Route, RouteElements};
use super::state::{Progress, StateRejection, VehicleState};
use super::topics::Topic;
use crate::gating::GateBook;
use crate::plan::{ActivePlan, RobotTrack, holds_schedule};
use std::sync::Arc;

/// Default time a vehicle may be silent before it counts as lost, ns (VDA 5050 vehicles
/// report at 1 Hz or faster while idle; kinofleet's simulated ones at 10 Hz or more).
pub const DEFAULT_STATE_TIMEOUT_NS: u64 = 2_000_000_000;
/// Default wait for an order's acknowledgement before it is sent again, ns.
pub const DEFAULT_RESEND_NS: u64 = 1_000_000_000;
/// Default wait for a factsheet after a vehicle comes online, ns: a 2.0 vehicle may have
/// none, and then gets its orders without the check.
pub const DEFAULT_FACTSHEET_WAIT_NS: u64 = 2_000_000_000;
/// Default largest distance between two nodes of a route, m.
pub const DEFAULT_NODE_SPACING: f64 = 1.0;
/// Default time a base's lookahead leaves for an update to reach its vehicle, s.
pub const DEFAULT_BASE_LOOKAHEAD_S: f64 = 1.0;

/// What [`MasterControl::offer`] did with a schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[must_use]
pub enum Offered {
    /// It waits for its switch time to take over.
    Pending,
    /// It is the running or the pending schedule already (received again): nothing changed.
    AlreadyHad,
}

/// Settings of the master control.
#[derive(Debug, Clone, PartialEq)]
pub struct MasterConfig {
    /// The vehicles' manufacturer (the topic level; serial numbers are robot ids).
    pub manufacturer: String,
    /// The map every node position refers to.
    pub map_id: String,
    /// How far from a node a vehicle may be and still count as on it, m (the plan's
    /// tracking margin).
    pub allowed_deviation: f64,
    /// A vehicle silent this long is lost, ns.
    pub state_timeout_ns: u64,
    /// An order not acknowledged this long is sent again, ns.
    pub resend_ns: u64,
    /// How long to wait for a factsheet, ns.
    pub factsheet_wait_ns: u64,
    /// Cancel a faulted vehicle's order (`cancelOrder`) and give it a new one from where it
    /// stands once the fault has cleared.
    pub cancel_on_fault: bool,
    /// Nodes between the stop lines at most this far apart, m ([`Route::node_spacing`]).
    pub node_spacing: f64,
    /// A base reaches no further ahead of its vehicle than its braking distance, plus what it
    /// drives at top speed in its factsheet's `minOrderInterval` and this many seconds (an
    /// update's round trip, with room), plus [`MasterConfig::node_spacing`]; infinite
    /// (`None`): every base to the next stop line whose gate has not released. Short bases
    /// keep a vehicle's route open to changes close ahead of it.
    pub base_lookahead_s: Option<f64>,
}

impl MasterConfig {
    /// Defaults for vehicles of `manufacturer`.
    pub fn new(manufacturer: &str) -> MasterConfig {
        MasterConfig {
            manufacturer: manufacturer.to_string(),
            map_id: "floor".to_string(),
            allowed_deviation: 0.05,
            state_timeout_ns: DEFAULT_STATE_TIMEOUT_NS,
            resend_ns: DEFAULT_RESEND_NS,
            factsheet_wait_ns: DEFAULT_FACTSHEET_WAIT_NS,
            cancel_on_fault: true,
            node_spacing: DEFAULT_NODE_SPACING,
            base_lookahead_s: Some(DEFAULT_BASE_LOOKAHEAD_S),
        }
    }

    /// The topic filters the master control subscribes to, with their QoS.
    pub fn subscriptions(&self) -> Vec<(String, u8)> {
        [Topic::State, Topic::Connection, Topic::Factsheet]
            .into_iter()
            .map(|t| (t.of_every_vehicle(&self.manufacturer), t.qos()))
            .collect()
    }
}

/// What the factsheet check says of a vehicle.
#[derive(Debug, Clone, PartialEq)]
pub enum FactsheetStatus {
    /// None received yet.
    Awaited,
    /// Accepted, with its `minOrderInterval`, ns.
    Accepted(u64),
    /// It cannot drive the schedule: it gets no order.
    Rejected(FactsheetRejection),
    /// None came within [`MasterConfig::factsheet_wait_ns`]: orders go out unchecked, at
    /// most one per second.
    Absent,
}

/// The order last sent to a vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SentOrder {
    update_id: u32,
    /// Its first node (the stitching node of an update).
    first: usize,
    /// Its base's last node.
    decision: usize,
    /// Monotonic time it was (last) sent, ns.
    at_ns: u64,
}

/// A `cancelOrder` sent to a vehicle.
#[derive(Debug, Clone, PartialEq)]
struct Cancel {
    action_id: String,
    /// The vehicle reports it done (`FINISHED`, or `FAILED`: it held no order any more).
    done: bool,
}

/// A vehicle that held an order of this master control reports none (it restarted).
#[derive(Debug, Clone, PartialEq)]
struct OrderLost {
    /// Its latest `agvPosition`.
    at: Option<[f64; 2]>,
    /// Whether the operator was told it stands off its path.
    noticed: bool,
}

/// One vehicle: a robot of the running schedule.
#[derive(Debug, Clone)]
struct Vehicle {
    serial: String,
    order_id: String,
    /// Where its route starts, m (0; after a cancelled order, where it stood).
    start_s: f64,
    stop_lines: Vec<f64>,
    node_s: Vec<f64>,
    progress: Progress,
    connection: Option<ConnectionState>,
    /// Monotonic time it came online (its connection said `ONLINE`), ns.
    online_since_ns: Option<u64>,
    last_state_ns: Option<u64>,
    faulted: bool,
    /// A replanned schedule changed its route after its base: an update is due even if the
    /// base does not grow.
    horizon_stale: bool,
    /// Its route's nodes and edges, built at its first order (and again when the route
    /// changes).
    elements: Option<RouteElements>,
    /// Its order was cancelled by an operator: it gets no further one.
    cancelled: bool,
    /// Its order was cancelled for a fault: a new one follows once the fault has cleared.
    cancel: Option<Cancel>,
    /// It lost the order it held (it restarted): a new one follows once it stands on its
    /// path.
    order_lost: Option<OrderLost>,
    /// It came back online after holding an order and has not yet reported that order: a
    /// state with no order then means it restarted (without the reconnection, such a state
    /// is another process's and is rejected). Until its first state of the new session says
    /// whether it still holds the order, it gets no order message: an update of an order it
    /// forgot would be a new order to it, starting wherever that order's base ended.
    new_session: bool,
    /// New orders it got after cancelled or lost ones.
    reorders: u32,
    driving: bool,
    /// The header id of its newest state taken before it held its order.
    idle_header: Option<u32>,
    /// The update its newest state says it holds.
    holds_update: Option<u32>,
    /// Index of the last node it reported.
    last_node: usize,
    factsheet: FactsheetStatus,
    factsheet_requested: bool,
    sent: Option<SentOrder>,
    order_header: u32,
    actions_header: u32,
}

/// Counts of what the master control did and refused.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MasterCounters {
    /// State messages acted on.
    pub states: u64,
    /// State messages rejected (malformed, stale, another vehicle's or order's, an unknown
    /// node, a bad distance): logged and never acted on.
    pub rejected_states: u64,
    /// Messages on topics of no vehicle of the schedule, or unreadable connection messages.
    pub foreign: u64,
    /// New orders sent.
    pub orders: u64,
    /// Order updates sent (`orderUpdateId` > 0).
    pub updates: u64,
    /// Orders sent again, unacknowledged.
    pub resent: u64,
    /// Replanned schedules that took over.
    pub takeovers: u64,
    /// Replanned schedules refused at their take-over ([`MasterControl::last_refusal`]).
    pub refused_takeovers: u64,
    /// Instant action messages sent.
    pub instant_actions: u64,
    /// Orders cancelled because their vehicle reported a fault.
    pub cancels: u64,
    /// Vehicles that reported no order after holding one (they restarted).
    pub restarts: u64,
    /// New orders from where a vehicle stood after its order was cancelled or lost.
    pub reorders: u64,
}

/// What one incoming message did.
#[derive(Debug, Clone, PartialEq)]
pub enum MasterEvent {
    /// A vehicle's state was taken: it is at arc length `s`.
    State {
        /// The robot.
        robot: String,
        /// Its progress, m.
        s: f64,
    },
    /// A vehicle's state before it holds its order (it is idle or on another order).
    Idle {
        /// The robot.
        robot: String,
    },
    /// A state message was rejected.
    Rejected {
        /// The robot whose topic it came on.
        robot: String,
        /// Why.
        reason: StateRejection,
    },
    /// A vehicle's connection changed.
    Connection {
        /// The robot.
        robot: String,
        /// What it says now.
        state: ConnectionState,
    },
    /// A vehicle's factsheet was read.
    Factsheet {
        /// The robot.
        robot: String,
        /// The check's outcome.
        status: FactsheetStatus,
    },
    /// Not a message of a vehicle of this schedule, or unreadable.
    Foreign {
        /// Its topic.
        topic: String,
    },
}

/// A vehicle's condition, for status displays and the executor status message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleStatus {
    /// Arc length reported, m.
    pub s: f64,
    /// Its path's length, m.
    pub length: f64,
    /// At the end of its base before a gate that has not released.
    pub held: bool,
    /// Lost (silent, disconnected or faulted).
    pub lost: bool,
    /// At its goal and standing.
    pub arrived: bool,
    /// Order updates it was sent (including the first order).
    pub orders: u32,
    /// The end of its released base, m: where it comes to rest if nothing more is released
    /// (0 before its first order).
    pub base_end: f64,
}

/// The master control of one running schedule.
#[derive(Debug)]
pub struct MasterControl {
    plan: Arc<ActivePlan>,
    book: GateBook,
    config: MasterConfig,
    vehicles: Vec<Vehicle>,
    positions: Vec<f64>,
    paused: bool,
    /// A replanned schedule waiting for its take-over.
    pending: Option<Arc<ActivePlan>>,
    /// Per vehicle, while a replanned schedule waits: where its path leaves the running
    /// one, m (infinite where it does not). A base never grows past it, so the re-route can
    /// still be sent as an update at the switch.
    divergence: Vec<f64>,
    /// The last replanned schedule refused at its take-over, and why.
    pub last_refusal: Option<(u64, TakeoverRefusal)>,
    /// What it did so far.
    pub counters: MasterCounters,
    /// What an operator should hear of since the last [`MasterControl::take_notices`].
    notices: Vec<String>,
}

/// Why a replanned schedule cannot take over a running VDA 5050 fleet. A vehicle's released
/// base cannot be taken back by an order update, so a new schedule must leave every base
/// as it is; one that would not is refused and the running schedule goes on (as the
/// executor refuses a take-over its commands cannot continue on).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TakeoverRefusal {
    /// The new schedule has other robots.
    #[error("the new schedule's robots are not the running fleet's")]
    OtherRobots,
    /// A robot's new path leaves its old one within its released base.
    #[error(
        "robot {robot}: its new path leaves the old one at {s:.3} m, inside its released base (to {base_end:.3} m)"
    )]
    PathChangedInBase {
        /// The robot.
        robot: String,
        /// Where the paths differ, m.
        s: f64,
        /// Its base's end, m.
        base_end: f64,
    },
    /// A robot's released base runs past a stop line the new schedule holds it at.
    #[error(
        "robot {robot}: its released base (to {base_end:.3} m) runs past the new stop line at {stop_s:.3} m"
    )]
    BaseBeyondStopLine {
        /// The robot.
        robot: String,
        /// The new stop line, m.
        stop_s: f64,
        /// Its base's end, m.
        base_end: f64,
    },
}

impl TakeoverRefusal {
    /// The refused robot and the refusal as the executor status reports it
    /// ([`ExecutorStatusMsg::last_refusal`](kinofleet_shared::ipc::ExecutorStatusMsg)): its
    /// reason code and by how much, m (`None` for [`TakeoverRefusal::OtherRobots`]).
    pub fn status_code(&self) -> Option<(&str, u32, f64)> {
        use kinofleet_shared::ipc::{REFUSED_CANNOT_STOP, REFUSED_OFF_PATH};
        match self {
            TakeoverRefusal::OtherRobots => None,
            TakeoverRefusal::PathChangedInBase { robot, s, base_end } => {
                Some((robot, REFUSED_OFF_PATH, base_end - s))
            }
            TakeoverRefusal::BaseBeyondStopLine {
                robot,
                stop_s,
                base_end,
            } => Some((robot, REFUSED_CANNOT_STOP, base_end - stop_s)),
        }
    }
}

/// Samples per metre at which an old and a new path are compared over a released base.
const PATH_CHECK_PER_M: f64 = 20.0;
/// How far apart an old and a new path may be over a released base, m.
const PATH_CHECK_TOLERANCE: f64 = 1e-3;

impl MasterControl {
    /// The master control of `plan`: every robot is a vehicle whose serial number is its id.
    pub fn new(plan: Arc<ActivePlan>, config: MasterConfig) -> MasterControl {
        let mut book = GateBook::default();
        book.reset(&plan);
        let vehicles = (0..plan.robots.len())
            .map(|i| vehicle(&plan, i, &config))
            .collect();
        MasterControl {
            positions: vec![0.0; plan.robots.len()],
            book,
            plan,
            config,
            vehicles,
            paused: false,
            pending: None,
            divergence: Vec::new(),
            last_refusal: None,
            counters: MasterCounters::default(),
            notices: Vec::new(),
        }
    }

    /// Takes the operator notices (cancelled orders, new orders after them) gathered since
    /// the last call, for the log.
    pub fn take_notices(&mut self) -> Vec<String> {
        std::mem::take(&mut self.notices)
    }

    /// The schedule it runs.
    pub fn plan(&self) -> &Arc<ActivePlan> {
        &self.plan
    }

    /// Takes one message of a subscribed topic, received at monotonic time `now_ns`.
    pub fn on_message(&mut self, message: &Incoming, now_ns: u64) -> MasterEvent {
        let foreign = MasterEvent::Foreign {
            topic: message.topic.clone(),
        };
        let Some((manufacturer, serial, topic)) = Topic::parse(&message.topic) else {
            self.counters.foreign += 1;
            return foreign;
        };
        let Some(i) = self.vehicles.iter().position(|v| v.serial == serial) else {
            self.counters.foreign += 1;
            return foreign;
        };
        if manufacturer != self.config.manufacturer {
            self.counters.foreign += 1;
            return foreign;
        }
        let Ok(text) = std::str::from_utf8(&message.payload) else {
            self.counters.foreign += 1;
            return foreign;
        };
        match topic {
            Topic::State => self.on_state(i, text, now_ns),
            Topic::Connection => self.on_connection(i, text, now_ns).unwrap_or_else(|| {
                self.counters.foreign += 1;
                foreign
            }),
            Topic::Factsheet => self.on_factsheet(i, text),
            _ => {
                self.counters.foreign += 1;
                foreign
            }
        }
    }

    fn on_state(&mut self, i: usize, text: &str, now_ns: u64) -> MasterEvent {
        let robot = self.vehicles[i].serial.clone();
        let vehicle = &mut self.vehicles[i];
        match vehicle.progress.accept(text) {
            Ok((state, s)) => {
                self.counters.states += 1;
                vehicle.take(&state, now_ns);
                if let Some(cancel) = vehicle.cancel.as_mut() {
                    cancel.done |= state.action_states.iter().any(|a| {
                        a.action_id == cancel.action_id
                            && matches!(a.action_status.as_str(), "FINISHED" | "FAILED")
                    });
                }
                vehicle.holds_update = Some(state.order_update_id);
                vehicle.new_session = false;
                vehicle.last_node = state.last_node_sequence_id as usize / 2;
                MasterEvent::State { robot, s }
            }
            // Before it holds its order a vehicle reports none (or an old one): it is alive.
            Err(StateRejection::OtherOrder(_)) if vehicle.holds_update.is_none() => {
                match serde_json::from_str::<VehicleState>(text) {
                    Ok(state) if vehicle.idle_header.is_some_and(|h| state.header_id <= h) => {
                        let reason = StateRejection::Stale {
                            header_id: state.header_id,
                            newest: vehicle.idle_header.unwrap_or(0),
                        };
                        rejected(&mut self.counters, robot, reason)
                    }
                    Ok(state) => {
                        self.counters.states += 1;
                        vehicle.idle_header = Some(state.header_id);
                        vehicle.take(&state, now_ns);
                        MasterEvent::Idle { robot }
                    }
                    Err(e) => rejected(
                        &mut self.counters,
                        robot,
                        StateRejection::Malformed(e.to_string()),
                    ),
                }
            }
            // It held our order and, cancelled or back in a new session, reports none: the
            // cancel deleted it, or it restarted.
            Err(StateRejection::OtherOrder(id))
                if id.is_empty()
                    && (vehicle.cancel.is_some()
                        || vehicle.order_lost.is_some()
                        || vehicle.new_session) =>
            {
                match serde_json::from_str::<VehicleState>(text) {
                    Ok(state) => {
                        self.counters.states += 1;
                        vehicle.take(&state, now_ns);
                        let at = state.agv_position.map(|p| [p.x, p.y]);
                        if let Some(cancel) = vehicle.cancel.as_mut() {
                            cancel.done = true;
                        } else if let Some(lost) = vehicle.order_lost.as_mut() {
                            lost.at = at;
                        } else {
                            self.counters.restarts += 1;
                            self.notices.push(format!(
                                "{robot}: reports no order (it restarted): a new one follows once it stands on its path"
                            ));
                            vehicle.order_lost = Some(OrderLost { at, noticed: false });
                        }
                        vehicle.new_session = false;
                        MasterEvent::Idle { robot }
                    }
                    Err(e) => rejected(
                        &mut self.counters,
                        robot,
                        StateRejection::Malformed(e.to_string()),
                    ),
                }
            }
            Err(reason) => rejected(&mut self.counters, robot, reason),
        }
    }

    fn on_connection(&mut self, i: usize, text: &str, now_ns: u64) -> Option<MasterEvent> {
        let message: Connection = serde_json::from_str(text).ok()?;
        let vehicle = &mut self.vehicles[i];
        if message.header.serial_number != vehicle.serial {
            return None;
        }
        let state = message.connection_state;
        if state == ConnectionState::Online {
            if vehicle.connection != Some(ConnectionState::Online) {
                vehicle.online_since_ns = Some(now_ns);
                vehicle.factsheet_requested = false;
                vehicle.new_session = vehicle.holds_update.is_some();
            }
        } else {
            vehicle.online_since_ns = None;
        }
        vehicle.connection = Some(state);
        Some(MasterEvent::Connection {
            robot: vehicle.serial.clone(),
            state,
        })
    }

    fn on_factsheet(&mut self, i: usize, text: &str) -> MasterEvent {
        let limits = self.plan.robots[i].limits;
        let status = match Factsheet::check(text, &limits) {
            Ok(interval) => FactsheetStatus::Accepted((interval * 1e9).round() as u64),
            Err(e) => FactsheetStatus::Rejected(e),
        };
        let vehicle = &mut self.vehicles[i];
        vehicle.factsheet = status.clone();
        MasterEvent::Factsheet {
            robot: vehicle.serial.clone(),
            status,
        }
    }

    /// Releases the gates the vehicles' progress has cleared and returns the messages due
    /// at monotonic time `now_ns` (`unix_ms` stamps them): factsheet requests, new orders,
    /// order updates and orders sent again.
    pub fn poll(&mut self, now_ns: u64, unix_ms: u64) -> Vec<Outgoing> {
        if self
            .pending
            .as_ref()
            .is_some_and(|p| now_ns >= p.takes_over_ns)
            && let Some(next) = self.pending.take()
        {
            match self.take_over(&next, now_ns) {
                Ok(()) => self.counters.takeovers += 1,
                Err(refusal) => {
                    self.counters.refused_takeovers += 1;
                    self.last_refusal = Some((next.schedule_id, refusal));
                }
            }
        }
        for (p, v) in self.positions.iter_mut().zip(&self.vehicles) {
            *p = v.progress.s;
        }
        let t = self.plan.schedule_time(now_ns);
        self.book.release(&self.plan, &self.positions, t);
        let caps = self.pending_caps(now_ns);
        let mut out = Vec::new();
        for (i, cap) in caps.into_iter().enumerate() {
            self.book.pass_behind(&self.plan, i, self.positions[i]);
            if let Some(m) = self.factsheet_request(i, now_ns, unix_ms) {
                out.push(m);
            }
            if let Some(m) = self.cancel_due(i, unix_ms) {
                out.push(m);
            }
            self.reorder_when_ready(i, now_ns);
            if let Some(m) = self.order_due(i, cap, now_ns, unix_ms) {
                out.push(m);
            }
        }
        out
    }

    /// A factsheet request for a vehicle just online that has sent none.
    fn factsheet_request(&mut self, i: usize, now_ns: u64, unix_ms: u64) -> Option<Outgoing> {
        let v = &mut self.vehicles[i];
        let since = v.online_since_ns?;
        if v.factsheet != FactsheetStatus::Awaited || v.factsheet_requested {
            return None;
        }
        if now_ns.saturating_sub(since) >= self.config.factsheet_wait_ns {
            v.factsheet = FactsheetStatus::Absent;
            return None;
        }
        v.factsheet_requested = true;
        Some(self.instant_action(i, FACTSHEET_REQUEST, unix_ms))
    }

    /// A `cancelOrder` for a vehicle that reports a fault while it holds an order
    /// ([`MasterConfig::cancel_on_fault`]).
    fn cancel_due(&mut self, i: usize, unix_ms: u64) -> Option<Outgoing> {
        let v = &self.vehicles[i];
        let last = v.node_s.len() - 1;
        let under_way = v.sent.is_some() && (v.last_node != last || v.driving);
        if !self.config.cancel_on_fault || !v.faulted || !under_way || v.cancel.is_some() {
            return None;
        }
        let message = self.instant_action(i, CANCEL_ORDER, unix_ms);
        let v = &mut self.vehicles[i];
        v.cancel = Some(Cancel {
            action_id: action_id(&v.serial, CANCEL_ORDER, v.actions_header),
            done: false,
        });
        self.counters.cancels += 1;
        self.notices.push(format!(
            "{}: reports a fault at {:.3} m: its order is cancelled",
            v.serial, v.progress.s
        ));
        Some(message)
    }

    /// Once a cancelled vehicle reports the cancel done, or a restarted one stands on its
    /// path, with no fault: a new order (a new `orderId`) whose first node is a temporary
    /// node where it stands (VDA 5050 6.6.3.1), on the route and stop lines of the running
    /// schedule.
    fn reorder_when_ready(&mut self, i: usize, now_ns: u64) {
        let fresh = self.fresh(i, now_ns);
        let v = &self.vehicles[i];
        if v.faulted || v.driving || !fresh {
            return;
        }
        let start_s = if v.cancel.as_ref().is_some_and(|c| c.done) {
            v.progress.s
        } else if let Some(lost) = &v.order_lost {
            match self.where_on_path(i, lost.at) {
                Ok(s) => s,
                Err(off) => {
                    if let Some(lost) = self.vehicles[i].order_lost.as_mut()
                        && !lost.noticed
                    {
                        lost.noticed = true;
                        self.notices.push(format!(
                            "{}: restarted {off:.3} m from its path: no new order",
                            self.vehicles[i].serial
                        ));
                    }
                    return;
                }
            }
        } else {
            return;
        };
        let v = &mut self.vehicles[i];
        v.reorders += 1;
        v.start_s = start_s;
        v.order_id = format!("{}-s{}-c{}", v.serial, self.plan.schedule_id, v.reorders);
        let nodes = route(&self.plan.robots[i], &v.stop_lines, v.start_s, &self.config).nodes();
        v.node_s = nodes.iter().map(|n| n.1).collect();
        v.elements = None;
        v.progress.renew(&v.order_id, nodes);
        v.sent = None;
        v.holds_update = None;
        v.idle_header = None;
        v.last_node = 0;
        v.horizon_stale = false;
        v.cancel = None;
        v.order_lost = None;
        self.counters.reorders += 1;
        self.notices.push(format!(
            "{}: new order {} from {:.3} m, where it stands",
            v.serial, v.order_id, v.start_s
        ));
    }

    /// The arc length of vehicle `i`'s path nearest to `at` (its reported position), between
    /// its last known progress and its base's end, or how far off it is when that is more
    /// than the allowed deviation (infinite with no position).
    fn where_on_path(&self, i: usize, at: Option<[f64; 2]>) -> Result<f64, f64> {
        const SEARCH_STEP: f64 = 0.005;
        const SEARCH_BACK: f64 = 0.5;
        let Some([x, y]) = at else {
            return Err(f64::INFINITY);
        };
        let v = &self.vehicles[i];
        let path = &self.plan.robots[i].path;
        let lo = (v.progress.s - SEARCH_BACK).max(0.0);
        let hi = (v.base_end() + SEARCH_STEP).min(path.length()).max(lo);
        let steps = ((hi - lo) / SEARCH_STEP).ceil() as usize;
        let (s, off) = (0..=steps)
            .map(|k| {
                let s = (lo + k as f64 * SEARCH_STEP).min(hi);
                let p = path.pose_at(s);
                (s, (p.x - x).hypot(p.y - y))
            })
            .fold(
                (lo, f64::INFINITY),
                |best, c| if c.1 < best.1 { c } else { best },
            );
        if off <= self.config.allowed_deviation {
            Ok(s)
        } else {
            Err(off)
        }
    }

    /// Whether vehicle `i` reported a state within [`MasterConfig::state_timeout_ns`].
    fn fresh(&self, i: usize, now_ns: u64) -> bool {
        self.vehicles[i]
            .last_state_ns
            .is_some_and(|t| now_ns.saturating_sub(t) <= self.config.state_timeout_ns)
    }

    /// Whether vehicle `i` can take an order now.
    fn reachable(&self, i: usize, now_ns: u64) -> bool {
        let fresh = self.fresh(i, now_ns);
        let v = &self.vehicles[i];
        let checked = matches!(
            v.factsheet,
            FactsheetStatus::Accepted(_) | FactsheetStatus::Absent
        );
        v.connection == Some(ConnectionState::Online)
            && fresh
            && !v.new_session
            && !v.faulted
            && !v.cancelled
            && v.cancel.is_none()
            && v.order_lost.is_none()
            && checked
    }

    /// The order message due for vehicle `i`, if any, its base reaching no further than
    /// `cap` ([`Self::pending_caps`]).
    fn order_due(&mut self, i: usize, cap: f64, now_ns: u64, unix_ms: u64) -> Option<Outgoing> {
        if now_ns < self.plan.takes_over_ns || !self.reachable(i, now_ns) {
            return None;
        }
        let next_stop = self
            .book
            .next_stop(&self.plan, i)
            .min(cap)
            .min(self.lookahead_end(i));
        let v = &self.vehicles[i];
        let decision = Route::node_at_or_before(&v.node_s, next_stop);
        let interval = match v.factsheet {
            FactsheetStatus::Accepted(ns) => ns,
            _ => 1_000_000_000,
        };
        let next = match v.sent {
            None => SentOrder {
                update_id: 0,
                first: 0,
                decision,
                at_ns: now_ns,
            },
            Some(sent) if v.holds_update != Some(sent.update_id) => {
                if now_ns.saturating_sub(sent.at_ns) < self.config.resend_ns {
                    return None;
                }
                self.counters.resent += 1;
                SentOrder {
                    at_ns: now_ns,
                    ..sent
                }
            }
            Some(sent) => {
                let grows = decision > sent.decision || v.horizon_stale;
                if !grows || now_ns.saturating_sub(sent.at_ns) < interval {
                    return None;
                }
                SentOrder {
                    update_id: sent.update_id + 1,
                    first: sent.decision,
                    decision: decision.max(sent.decision),
                    at_ns: now_ns,
                }
            }
        };
        if v.sent.map(|s| s.update_id) != Some(next.update_id) {
            if next.update_id == 0 {
                self.counters.orders += 1;
            } else {
                self.counters.updates += 1;
            }
        }
        Some(self.order_message(i, next, unix_ms))
    }

    fn order_message(&mut self, i: usize, order: SentOrder, unix_ms: u64) -> Outgoing {
        let track = &self.plan.robots[i];
        let v = &mut self.vehicles[i];
        v.sent = Some(order);
        v.horizon_stale = false;
        v.order_header += 1;
        let ids = OrderIds {
            header_id: v.order_header,
            timestamp: iso8601(unix_ms),
            manufacturer: self.config.manufacturer.clone(),
            serial_number: v.serial.clone(),
            order_id: v.order_id.clone(),
            order_update_id: order.update_id,
        };
        let elements = v
            .elements
            .get_or_insert_with(|| route(track, &v.stop_lines, v.start_s, &self.config).elements());
        let message = elements.order(&ids, order.first, order.decision);
        Outgoing {
            topic: Topic::Order.of(&self.config.manufacturer, &v.serial),
            payload: serde_json::to_vec(&message).unwrap_or_default(),
            qos: Topic::Order.qos(),
            retain: false,
        }
    }

    /// How far ahead vehicle `i`'s base may reach now ([`MasterConfig::base_lookahead_s`]).
    fn lookahead_end(&self, i: usize) -> f64 {
        let Some(margin) = self.config.base_lookahead_s else {
            return f64::INFINITY;
        };
        let v = &self.vehicles[i];
        let limits = &self.plan.robots[i].limits;
        let interval = match v.factsheet {
            FactsheetStatus::Accepted(ns) => ns as f64 * 1e-9,
            _ => 1.0,
        };
        let braking = limits.v_max * limits.v_max / (2.0 * limits.d_max);
        v.progress.s + braking + limits.v_max * (interval + margin) + self.config.node_spacing
    }

    /// Takes a replanned schedule: it takes over at its switch time (a later one offered
    /// before then replaces it), if every vehicle's released base fits it
    /// ([`TakeoverRefusal`]); its updates then stitch at the bases' ends. A schedule it
    /// already has (the same id, published again for late subscribers) changes nothing.
    pub fn offer(&mut self, plan: Arc<ActivePlan>) -> Offered {
        let id = plan.schedule_id;
        if holds_schedule(std::iter::once(&self.plan).chain(&self.pending), id) {
            return Offered::AlreadyHad;
        }
        self.divergence = self
            .plan
            .robots
            .iter()
            .map(|old| {
                plan.robots
                    .iter()
                    .find(|r| r.id == old.id)
                    .map_or(f64::INFINITY, |new| divergence(old, new))
            })
            .collect();
        self.pending = Some(plan);
        Offered::Pending
    }

    /// Per vehicle, how far its base may reach while a replanned schedule waits for its
    /// take-over: before its new path leaves the old one, and before the new schedule's
    /// nearest unreleased stop line (infinite with nothing pending).
    fn pending_caps(&self, now_ns: u64) -> Vec<f64> {
        let Some(next) = &self.pending else {
            return vec![f64::INFINITY; self.vehicles.len()];
        };
        let positions: Vec<f64> = next
            .robots
            .iter()
            .map(|r| {
                self.vehicles
                    .iter()
                    .find(|v| v.serial == r.id)
                    .map_or(0.0, |v| v.progress.s)
            })
            .collect();
        let mut book = GateBook::default();
        book.reset(next);
        book.release(next, &positions, next.schedule_time(now_ns));
        (0..self.vehicles.len())
            .map(|i| {
                let diverges = self.divergence.get(i).copied().unwrap_or(f64::INFINITY);
                let serial = &self.vehicles[i].serial;
                match next.robots.iter().position(|r| &r.id == serial) {
                    Some(j) => {
                        book.pass_behind(next, j, positions[j]);
                        diverges.min(book.next_stop(next, j))
                    }
                    None => diverges,
                }
            })
            .collect()
    }

    /// Makes `next` the running schedule, or says why it cannot be.
    fn take_over(&mut self, next: &Arc<ActivePlan>, now_ns: u64) -> Result<(), TakeoverRefusal> {
        let order: Vec<usize> = next
            .robots
            .iter()
            .map(|r| self.vehicles.iter().position(|v| v.serial == r.id))
            .collect::<Option<Vec<usize>>>()
            .filter(|o| o.len() == self.vehicles.len())
            .ok_or(TakeoverRefusal::OtherRobots)?;
        let base_ends: Vec<f64> = order.iter().map(|&k| self.vehicles[k].base_end()).collect();
        for (i, &k) in order.iter().enumerate() {
            same_path_to(&self.plan.robots[k], &next.robots[i], base_ends[i])?;
        }
        let positions: Vec<f64> = order.iter().map(|&k| self.vehicles[k].progress.s).collect();
        let mut book = GateBook::default();
        book.reset(next);
        book.release(next, &positions, next.schedule_time(now_ns));
        for (i, s) in positions.iter().enumerate() {
            book.pass_behind(next, i, *s);
            let stop_s = book.next_stop(next, i);
            if stop_s < base_ends[i] - super::order::NODE_MERGE {
                return Err(TakeoverRefusal::BaseBeyondStopLine {
                    robot: next.robots[i].id.clone(),
                    stop_s,
                    base_end: base_ends[i],
                });
            }
        }
        let mut vehicles: Vec<Vehicle> = order.iter().map(|&k| self.vehicles[k].clone()).collect();
        for (i, v) in vehicles.iter_mut().enumerate() {
            v.reroute(next, i, base_ends[i], &self.config);
        }
        self.vehicles = vehicles;
        self.positions = positions;
        self.book = book;
        self.plan = next.clone();
        Ok(())
    }

    /// Pauses (`true`) or resumes every vehicle: `startPause` or `stopPause` to each.
    pub fn set_paused(&mut self, paused: bool, unix_ms: u64) -> Vec<Outgoing> {
        self.paused = paused;
        let action = if paused { START_PAUSE } else { STOP_PAUSE };
        (0..self.vehicles.len())
            .map(|i| self.instant_action(i, action, unix_ms))
            .collect()
    }

    /// Whether the fleet is paused.
    pub fn paused(&self) -> bool {
        self.paused
    }

    /// Cancels robot `id`'s order (`cancelOrder`): it stops at its next node or where it
    /// stands, and counts as standing there for the gates it blocks. `None`: no such robot.
    pub fn cancel(&mut self, id: &str, unix_ms: u64) -> Option<Outgoing> {
        let i = self.vehicles.iter().position(|v| v.serial == id)?;
        // No further order: it stands where it stops, and blocks the gates behind it.
        self.vehicles[i].cancelled = true;
        Some(self.instant_action(i, CANCEL_ORDER, unix_ms))
    }

    fn instant_action(&mut self, i: usize, action_type: &str, unix_ms: u64) -> Outgoing {
        let v = &mut self.vehicles[i];
        v.actions_header += 1;
        let message = InstantActions {
            header: Header {
                header_id: v.actions_header,
                timestamp: iso8601(unix_ms),
                version: PROTOCOL_VERSION.to_string(),
                manufacturer: self.config.manufacturer.clone(),
                serial_number: v.serial.clone(),
            },
            actions: vec![Action {
                action_type: action_type.to_string(),
                action_id: action_id(&v.serial, action_type, v.actions_header),
                blocking_type: "HARD".to_string(),
            }],
        };
        self.counters.instant_actions += 1;
        Outgoing {
            topic: Topic::InstantActions.of(&self.config.manufacturer, &v.serial),
            payload: serde_json::to_vec(&message).unwrap_or_default(),
            qos: Topic::InstantActions.qos(),
            retain: false,
        }
    }

    /// Every vehicle's condition at monotonic time `now_ns`, in plan order.
    pub fn vehicles(&self, now_ns: u64) -> Vec<VehicleStatus> {
        (0..self.vehicles.len())
            .map(|i| self.vehicle_status(i, now_ns))
            .collect()
    }

    fn vehicle_status(&self, i: usize, now_ns: u64) -> VehicleStatus {
        let v = &self.vehicles[i];
        let last = v.node_s.len() - 1;
        // Held: standing at the end of its base, which is a gate's stop line (not the end of
        // its lookahead, where it waits only for an update).
        let at_gate = v.base_end() >= self.book.next_stop(&self.plan, i) - super::order::NODE_MERGE;
        let at_base_end = v
            .sent
            .is_some_and(|s| s.decision < last && v.last_node == s.decision && at_gate);
        VehicleStatus {
            s: v.progress.s,
            length: self.plan.robots[i].path.length(),
            held: at_base_end && !v.driving,
            lost: !self.reachable(i, now_ns) && v.sent.is_some(),
            arrived: v.last_node == last && !v.driving && v.holds_update.is_some(),
            orders: v.sent.map_or(0, |s| s.update_id + 1),
            base_end: v.base_end(),
        }
    }

    /// Whether every vehicle stands at its goal.
    pub fn finished(&self, now_ns: u64) -> bool {
        (0..self.vehicles.len()).all(|i| self.vehicle_status(i, now_ns).arrived)
    }

    /// Robot ids and why each vehicle cannot get orders, for those whose factsheet was
    /// rejected.
    pub fn rejected_vehicles(&self) -> Vec<(String, FactsheetRejection)> {
        self.vehicles
            .iter()
            .filter_map(|v| match &v.factsheet {
                FactsheetStatus::Rejected(e) => Some((v.serial.clone(), e.clone())),
                _ => None,
            })
            .collect()
    }
}

/// Counts a rejected state message of `robot` and says why.
fn rejected(counters: &mut MasterCounters, robot: String, reason: StateRejection) -> MasterEvent {
    counters.rejected_states += 1;
    MasterEvent::Rejected { robot, reason }
}

/// Vehicle `i` of `plan`, before any message.
fn vehicle(plan: &ActivePlan, i: usize, config: &MasterConfig) -> Vehicle {
    let track = &plan.robots[i];
    let stop_lines: Vec<f64> = plan.robot_gates[i]
        .iter()
        .map(|&g| plan.gates[g].stop_s)
        .collect();
    let route = route(track, &stop_lines, 0.0, config);
    let order_id = format!("{}-s{}", track.id, plan.schedule_id);
    let nodes = route.nodes();
    Vehicle {
        progress: Progress::new(&config.manufacturer, &track.id, &order_id, nodes.clone()),
        node_s: nodes.iter().map(|n| n.1).collect(),
        serial: track.id.clone(),
        order_id,
        start_s: 0.0,
        stop_lines,
        connection: None,
        online_since_ns: None,
        last_state_ns: None,
        faulted: false,
        horizon_stale: false,
        elements: None,
        cancelled: false,
        cancel: None,
        order_lost: None,
        new_session: false,
        reorders: 0,
        driving: false,
        idle_header: None,
        holds_update: None,
        last_node: 0,
        factsheet: FactsheetStatus::Awaited,
        factsheet_requested: false,
        sent: None,
        order_header: 0,
        actions_header: 0,
    }
}

/// Robot `track`'s route from arc length `start_s` with its gates' `stop_lines`.
fn route<'a>(
    track: &'a RobotTrack,
    stop_lines: &'a [f64],
    start_s: f64,
    config: &'a MasterConfig,
) -> Route<'a> {
    Route {
        id: &track.id,
        path: &track.path,
        profile: &track.profile,
        start_s,
        stop_lines,
        node_spacing: config.node_spacing,
        allowed_deviation: config.allowed_deviation,
        map_id: &config.map_id,
    }
}

/// The id of a vehicle's instant action: unique per vehicle by its message's header id.
fn action_id(serial: &str, action_type: &str, header_id: u32) -> String {
    format!("{serial}-{action_type}-{header_id}")
}

/// Where `new`'s path first leaves `old`'s, m (checked every 1 / [`PATH_CHECK_PER_M`] m,
/// the last sample where they agree; infinite if `new` continues all of `old`).
fn divergence(old: &RobotTrack, new: &RobotTrack) -> f64 {
    let length = old.path.length();
    let samples = (length * PATH_CHECK_PER_M).ceil().max(1.0) as usize;
    let mut agreed = 0.0;
    for k in 0..=samples {
        let s = length * k as f64 / samples as f64;
        let (a, b) = (old.path.pose_at(s), new.path.pose_at(s));
        if (a.x - b.x).hypot(a.y - b.y) > PATH_CHECK_TOLERANCE || s > new.path.length() + 1e-9 {
            return agreed;
        }
        agreed = s;
    }
    f64::INFINITY
}

/// Whether `new`'s path is `old`'s up to arc length `to` (by [`divergence`]'s samples: the
/// last one where they agree must not lie before `to`).
fn same_path_to(old: &RobotTrack, new: &RobotTrack, to: f64) -> Result<(), TakeoverRefusal> {
    let s = divergence(old, new);
    if s < to {
        return Err(TakeoverRefusal::PathChangedInBase {
            robot: new.id.clone(),
            s,
            base_end: to,
        });
    }
    Ok(())
}

impl Vehicle {
    /// Arc length of the end of its released base (0 before its first order).
    fn base_end(&self) -> f64 {
        self.sent.map_or(0.0, |s| self.node_s[s.decision])
    }

    /// Moves the vehicle onto robot `i` of `plan`: its nodes up to `base_end` stay, those
    /// after it are the new schedule's stop lines; an update is due.
    fn reroute(&mut self, plan: &ActivePlan, i: usize, base_end: f64, config: &MasterConfig) {
        let track = &plan.robots[i];
        let kept = self.node_s.iter().copied().filter(|&s| s <= base_end);
        let new = plan.robot_gates[i]
            .iter()
            .map(|&g| plan.gates[g].stop_s)
            .filter(|&s| s > base_end + super::order::NODE_MERGE);
        self.stop_lines = kept.chain(new).collect();
        let route = route(track, &self.stop_lines, self.start_s, config);
        let nodes = route.nodes();
        self.node_s = nodes.iter().map(|n| n.1).collect();
        self.elements = None;
        self.progress.reroute(nodes);
        self.horizon_stale = self.sent.is_some();
    }

    /// Takes what every accepted state says of the vehicle's health.
    fn take(&mut self, state: &VehicleState, now_ns: u64) {
        self.last_state_ns = Some(now_ns);
        self.faulted = state.is_faulted();
        self.driving = state.driving;
    }
}
