//! VDA 5050 2.1.0 master control: kinofleet's schedules as orders for vehicles that speak
//! VDA 5050 instead of kinofleet's setpoint protocol.
//!
//! This is its first part, pure and tested: the messages ([`messages`]), an edge's exact
//! path as a NURBS trajectory ([`nurbs`]), a robot's route as orders whose base ends at the
//! first gate not yet released ([`order`]) and a vehicle's progress read from its `state`
//! messages ([`state`]). The MQTT bridge process and the simulated VDA 5050 vehicle are not
//! built yet (README, "VDA 5050").

pub mod messages;
pub mod nurbs;
pub mod order;
pub mod state;
