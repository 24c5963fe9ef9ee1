//! Double-integrator timing of path segments (`planner/METHOD.md` section 2), with separate
//! acceleration and braking limits.
//!
//! - [`bounds`]: minimum and maximum traversal time of a segment for given boundary speeds.
//! - [`speeds`]: the largest feasible boundary speeds of a cut path (forward/backward passes)
//!   and the single-robot speed ceiling's traversal time (the tighter lower-bound model).
//! - [`synthesis`]: a bang-off-bang (or stop-and-wait) profile hitting any feasible duration,
//!   re-integrated and checked before it is returned.

pub mod bounds;
pub mod speeds;
pub mod synthesis;

pub use bounds::{MaxTime, TimingError, TraversalTimes, max_time, min_time, traversal_times};
pub use kinofleet_shared::dynamics::Limits;
pub use speeds::{ceiling_time, max_boundary_speeds, ready_to_stop_speeds};
pub use synthesis::{CheckError, SegmentProfile, SynthesisError, check_profile, synthesize};

/// Relative tolerance of feasibility tests and profile checks.
pub const TIMING_TOLERANCE: f64 = 1e-9;
