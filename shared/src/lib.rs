//! Types both kinofleet processes use: the scenario and schedule documents of formats.md, their
//! validation, path geometry, footprint geometry and motion profiles.
//!
//! Module map:
//! - [`document`]: serde types of the two JSON documents.
//! - [`fleet`]: a validated scenario ([`Fleet`]) and the errors naming the culprit.
//! - [`path`]: arc-length parameterised paths (lines, arcs, clothoids, poses, waypoints).
//! - [`geometry`]: footprints, obstacles and overlap queries (the only parry2d user).
//! - [`dynamics`]: constant double-integrator limits and the car-model reduction.
//! - [`profile`]: validated phase lists and their evaluation.
#![forbid(unsafe_code)]

pub mod document;
pub mod dynamics;
pub mod fleet;
pub mod geometry;
pub mod path;
pub mod profile;

pub use fleet::{Fleet, ScenarioError, ScenarioLoadError};
