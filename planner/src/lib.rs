//! The kinofleet planner: collision zones between robots driving fixed paths, the segments they
//! cut the paths into, and double-integrator timing of those segments.
//!
//! Module map:
//! - [`zones`]: conservative collision zones from sampled footprint checks.
//! - [`segments`]: paths cut at zone ends, with each zone's segment range.
//! - [`timing`]: traversal-time bounds, boundary-speed passes and profile synthesis.
//! - [`coordination`]: the crossing-order problem and its solvers (precedence search, MILP,
//!   heuristic, solver backends).
//! - [`gates`]: a schedule's crossing order as gates on the robots' real progress.
//! - [`schedule`]: planning end to end into a schedule document.
//! - [`check`]: the independent schedule validator.
//! - [`replay`]: a schedule or a trace as a self-contained, animated HTML page.
//! - [`parallel`]: work shared out between the cores; [`index_hash`]: fast maps over indices.
//! - [`svg`], [`report`], [`bench`](mod@bench), [`synthetic`]: pictures, reports, benchmarks, test fleets.
#![forbid(unsafe_code)]

pub mod bench;
pub mod check;
pub mod coordination;
pub mod gates;
pub mod index_hash;
pub mod parallel;
pub mod replan;
pub mod replay;
pub mod report;
pub mod schedule;
pub mod segments;
pub mod serve;
pub mod svg;
pub mod synthetic;
#[cfg(test)]
mod test_support;
pub mod timing;
pub mod zones;
