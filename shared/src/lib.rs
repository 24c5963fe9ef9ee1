//! Types both kinofleet processes use: the scenario and schedule documents of `shared/FORMATS.md`, their
//! validation, path geometry, footprint geometry and motion profiles.
//!
//! Module map:
//! - [`document`]: serde types of the two JSON documents.
//! - [`fleet`]: a validated scenario ([`Fleet`]) and the errors naming the culprit.
//! - [`path`]: arc-length parameterised paths (lines, arcs, clothoids, poses, waypoints).
//! - [`geometry`]: footprints, obstacles and overlap queries (the only parry2d user).
//! - [`dynamics`]: constant double-integrator limits and the car-model reduction.
//! - [`profile`]: validated phase lists and their evaluation.
//! - [`gating`]: a schedule's crossing order as gates on the robots' real progress.
//! - [`ipc`]: the iceoryx2 message types shared by planner, executor and robot endpoints.
//! - [`time`]: monotonic instants and the schedule clock every process converts through.
// Unsafe code is denied everywhere but `ipc::zeroed`, the one place that initialises
// shared-memory messages in place.
#![deny(unsafe_code)]

pub mod cli;
pub mod document;
pub mod dynamics;
pub mod fleet;
pub mod gating;
pub mod geometry;
pub mod ipc;
pub mod path;
pub mod profile;
pub mod time;

pub use fleet::{Fleet, ScenarioError, ScenarioLoadError};
