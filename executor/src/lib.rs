//! The kinofleet executor: at a fixed rate, computes every robot's setpoint (s, v, a, pose,
//! curvature) from the running schedule and hands it to the robots' endpoints.
//!
//! Real-time structure:
//! - [`clock`]: time is injected through [`clock::Clock`], so tests run in simulated time;
//!   the production clock is CLOCK_MONOTONIC with absolute-deadline sleeps (no drift).
//! - [`plan`]: schedules are validated and turned into [`plan::ActivePlan`]s off the loop
//!   path, and cross to the loop through lock-free fixed-capacity queues; retired plans go back
//!   the same way, so the loop never allocates or frees.
//! - [`executor`]: the executor state and one tick: take over a pending plan at exactly its switch time, compute every
//!   setpoint into a fixed buffer.
//! - [`gating`]: closed-loop execution: gates on the robots' real progress, the braking
//!   envelope and each robot's warped schedule clock.
//! - [`stats`]: loop jitter and compute time in pre-allocated histograms.
//! - [`run`]: the loop itself, generic over clock and setpoint sink.
//! - [`receiver`]: the receiver thread that validates schedules into plans off the loop.
//! - [`sink`]: setpoints and statuses to iceoryx2.
//! - [`realtime`]: SCHED_FIFO, locked memory, prefaulted stack, CPU affinity.
//! - [`latency`]: `kinofleet-executor latency`, the loop measured as cyclictest measures a
//!   machine, beside a reference thread.
//! - [`vda5050`]: VDA 5050 orders from a schedule (messages, NURBS trajectories, the base
//!   released up to the first closed gate).
#![forbid(unsafe_code)]

pub mod clock;
pub mod executor;
pub mod gating;
pub mod latency;
pub mod plan;
pub mod realtime;
pub mod receiver;
pub mod run;
pub mod sink;
pub mod stats;
pub mod vda5050;
