//! The JSON documents of `shared/FORMATS.md`: the scenario a user gives and the schedule the planner
//! answers. These are plain serde types with `deny_unknown_fields`; a parsed document is not yet
//! trusted: [`crate::fleet::Fleet::from_scenario`] validates a scenario, and
//! [`crate::profile::Profile::new`] validates phases.

mod scenario;
mod schedule;
mod trace;

pub use scenario::{
    CarSpec, LimitsSpec, MovingObstacleSpec, PathPrimitive, PathSpec, RobotSpec, SCENARIO_FORMAT,
    ScenarioDoc,
};
pub use schedule::{Phase, RobotScheduleDoc, SCHEDULE_FORMAT, ScheduleDoc};
pub use trace::{
    LatencyDoc, RobotTraceDoc, SetpointRecord, TRACE_FORMAT, TRACE_FORMAT_V1, TRACE_FORMAT_V2,
    TakeoverDoc, TraceDoc, TraceEnd, TraceReadError, TraceSample, TraceWriter,
};
