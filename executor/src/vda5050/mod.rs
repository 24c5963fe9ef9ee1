//! VDA 5050 2.1.0 master control: kinofleet's schedules as orders for vehicles that speak
//! VDA 5050 instead of kinofleet's setpoint protocol.
//!
//! - [`messages`]: the messages sent, as the official schemas define them.
//! - [`nurbs`]: an edge's exact path as a NURBS trajectory.
//! - [`order`]: a robot's route as orders whose base ends at the first gate not yet released.
//! - [`state`], [`factsheet`]: what a vehicle says of its progress and its abilities, read
//!   defensively.
//! - [`master`]: the master control itself, pure (time is passed in): states in, order
//!   updates and instant actions out, gated by the executor's own [`crate::gating::GateBook`].
//! - [`topics`], [`mqtt`]: the wire: VDA 5050 topics, an MQTT client and an embedded broker.

pub mod bridge;
pub mod factsheet;
pub mod master;
pub mod messages;
pub mod mqtt;
pub mod nurbs;
pub mod order;
pub mod state;
pub mod topics;
