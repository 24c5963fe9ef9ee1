//! Message layouts. All `#[repr(C)]`, fixed capacity, zero-initialisable.

use iceoryx2::prelude::ZeroCopySend;

/// Version carried in every message header; bump with any layout change (and the type names).
pub const MESSAGE_VERSION: u32 = 3;
/// Most robots in one schedule.
pub const MAX_ROBOTS: usize = 64;
/// Most phases per robot.
pub const MAX_PHASES: usize = 256;
/// Most path pieces per robot.
pub const MAX_PIECES: usize = 96;

/// One phase of piecewise-constant acceleration (`shared/FORMATS.md`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct PhaseMsg {
    /// Start time, s (schedule time).
    pub t: f64,
    /// Arc length at `t`, m.
    pub s: f64,
    /// Speed at `t`, m/s.
    pub v: f64,
    /// Acceleration during the phase, m/s^2.
    pub a: f64,
}

/// Kind codes of [`PieceMsg::kind`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum PieceKind {
    /// Straight line: start pose, length.
    Line = 1,
    /// Arc: start pose, length, curvature `k0`.
    Arc = 2,
    /// Clothoid: start pose, length, curvatures `k0` to `k1`.
    Clothoid = 3,
    /// Pose polyline piece: start pose, end pose, heading change `dtheta`.
    PoseLerp = 4,
}

/// One path piece with its own start pose, so evaluation needs no other piece.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct PieceMsg {
    /// A [`PieceKind`] code (0 is invalid).
    pub kind: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Start pose `[x, y, theta]`.
    pub start: [f64; 3],
    /// Length, m (lines, arcs, clothoids).
    pub length: f64,
    /// Curvature (arcs) or start curvature (clothoids), 1/m.
    pub k0: f64,
    /// End curvature (clothoids), 1/m.
    pub k1: f64,
    /// End pose `[x, y, theta]` (pose pieces).
    pub end: [f64; 3],
    /// Heading change (pose pieces), rad.
    pub dtheta: f64,
}

/// [`GateMsg::kind`] of a gate released by another robot's progress.
pub const GATE_ROBOT: u32 = 1;
/// [`GateMsg::kind`] of a gate released by a moving obstacle's timing.
pub const GATE_OBSTACLE: u32 = 2;

/// One gate of a schedule (`kinofleet_shared::gating::Gate`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct GateMsg {
    /// [`GATE_ROBOT`] or [`GATE_OBSTACLE`] (0 is invalid).
    pub kind: u32,
    /// The robot held (index in the schedule).
    pub robot: u32,
    /// The robot that releases it ([`GATE_ROBOT`]).
    pub other: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Stop line on the held robot's path, m.
    pub stop_s: f64,
    /// The zone's end on the held robot's path, m.
    pub clear_s: f64,
    /// The zone's end on the releasing robot's path, m ([`GATE_ROBOT`]).
    pub past_s: f64,
    /// Schedule time the obstacle enters, s ([`GATE_OBSTACLE`]).
    pub enters: f64,
    /// Schedule time it has left, s ([`GATE_OBSTACLE`]).
    pub leaves: f64,
}

/// [`ScheduleMsg::flags`] bit: the schedule was planned from where the robots really are (their
/// delays measured by the executor), its past is their motion as it went, and at its take-over
/// every robot's own clock restarts at the fleet's.
pub const SCHEDULE_RESETS_CLOCKS: u32 = 1;

/// One robot's part of a schedule.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
pub struct RobotPlanMsg {
    /// Id bytes (UTF-8), `id_len` used.
    pub id: [u8; 32],
    /// Used bytes of `id`.
    pub id_len: u32,
    /// Used entries of `phases`.
    pub phase_count: u32,
    /// Used entries of `pieces`.
    pub piece_count: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Path length, m.
    pub length: f64,
    /// Limits `[v_max, a_max, d_max]` the phases respect.
    pub limits: [f64; 3],
    /// The motion.
    pub phases: [PhaseMsg; MAX_PHASES],
    /// The path.
    pub pieces: [PieceMsg; MAX_PIECES],
}

/// A schedule for the whole fleet, starting at `start_ns` on the shared monotonic clock.
#[derive(Debug, ZeroCopySend)]
#[type_name("kinofleet::ScheduleV3")]
#[repr(C)]
pub struct ScheduleMsg {
    /// [`MESSAGE_VERSION`].
    pub version: u32,
    /// Used entries of `robots`.
    pub robot_count: u32,
    /// Unique id of this schedule (increasing per planner).
    pub schedule_id: u64,
    /// CLOCK_MONOTONIC time (ns) at which schedule time 0 is.
    pub start_ns: u64,
    /// CLOCK_MONOTONIC time (ns) from which this schedule replaces the running one (0: from
    /// `start_ns`). Replanning sends a schedule that takes over at a stated tick.
    pub switch_ns: u64,
    /// Largest arrival time, s.
    pub makespan: f64,
    /// Used entries of `gates`.
    pub gate_count: u32,
    /// [`SCHEDULE_RESETS_CLOCKS`].
    pub flags: u32,
    /// The robots.
    pub robots: [RobotPlanMsg; MAX_ROBOTS],
    /// The crossing order as gates on the robots' real progress.
    pub gates: [GateMsg; crate::gating::MAX_GATES],
}

/// The setpoint of one robot at one executor tick.
///
/// It carries what an endpoint needs to act safely on its own (the endpoint contract, see
/// the README): it may extrapolate the setpoint with its acceleration, but never past
/// `valid_until_ns` and never above `v_max`; with no fresh setpoint by then it brakes to a
/// stop with at most `d_max` and holds. Catching up after a gap stays within `v_max` and
/// `a_max`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("kinofleet::SetpointV5")]
#[repr(C)]
pub struct SetpointMsg {
    /// [`MESSAGE_VERSION`].
    pub version: u32,
    /// The robot's index in its schedule.
    pub robot: u32,
    /// [`SETPOINT_HELD`] when an unreleased gate binds this command.
    pub flags: u32,
    /// Schedule the setpoint comes from.
    pub schedule_id: u64,
    /// Tick counter of the executor.
    pub tick: u64,
    /// CLOCK_MONOTONIC time (ns) the setpoint is for.
    pub stamp_ns: u64,
    /// CLOCK_MONOTONIC time (ns) at which the executor published it (for latency measurement).
    pub sent_ns: u64,
    /// The robot's own schedule time, s: the schedule's state at `t` is what it follows (it
    /// runs behind the fleet's clock while the robot is held or lags).
    pub t: f64,
    /// Arc length, m.
    pub s: f64,
    /// Speed, m/s.
    pub v: f64,
    /// Acceleration, m/s^2.
    pub a: f64,
    /// Pose `[x, y, heading]`.
    pub pose: [f64; 3],
    /// Path curvature at `s`, 1/m (a differential drive takes `omega = v * kappa`).
    pub curvature: f64,
    /// CLOCK_MONOTONIC time (ns) after which the endpoint must not extrapolate this setpoint:
    /// without a newer one it brakes to a stop and holds (the watchdog).
    pub valid_until_ns: u64,
    /// The robot's speed limit, m/s.
    pub v_max: f64,
    /// Its acceleration limit, m/s^2.
    pub a_max: f64,
    /// Its braking limit, m/s^2.
    pub d_max: f64,
}

/// The executor's status, published a few times per second.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("kinofleet::ExecutorStatusV8")]
#[repr(C)]
pub struct ExecutorStatusMsg {
    /// [`MESSAGE_VERSION`].
    pub version: u32,
    /// Used entries of `progress`.
    pub robot_count: u32,
    /// Running schedule (0: none).
    pub schedule_id: u64,
    /// Ticks so far.
    pub ticks: u64,
    /// CLOCK_MONOTONIC time of this status, ns.
    pub stamp_ns: u64,
    /// Per robot of the running plan: arc length reached over path length, 0 to 1.
    pub progress: [f32; MAX_ROBOTS],
    /// Loop jitter `[p50, p99, p99.9, max]`, ns.
    pub jitter_ns: [u64; 4],
    /// Compute time per tick `[p50, p99, p99.9, max]`, ns.
    pub compute_ns: [u64; 4],
    /// Ticks that overran their period.
    pub overruns: u64,
    /// Deadlines skipped after overruns: every period boundary since the loop started is
    /// either a tick or a skipped deadline.
    pub skipped: u64,
    /// The loop period, ns.
    pub period_ns: u64,
    /// Schedules the executor rejected (malformed, never executed).
    pub rejected_schedules: u64,
    /// Setpoints that could not be sent.
    pub unsent_setpoints: u64,
    /// New schedules refused at their take-over tick because they were not continuous with
    /// what the executor was commanding (position or speed would have jumped).
    pub refused_takeovers: u64,
    /// The last schedule so refused (0: none).
    pub last_refused_schedule: u64,
    /// Why it was refused: one of the `REFUSED_*` codes (0: none).
    pub last_refusal: u32,
    /// The robot (index in the refused schedule) whose command could not continue on it.
    pub last_refusal_robot: u32,
    /// The refusal's figure: how far off the new path or plan, or past the stop line, m;
    /// the speed difference for [`REFUSED_OFF_PLAN_SPEED`], m/s.
    pub last_refusal_by: f64,
    /// [`EXECUTOR_FINAL`], [`EXECUTOR_PAUSED`].
    pub flags: u64,
    /// Per robot: how far its own schedule clock is behind the fleet's, schedule s.
    pub delay: [f32; MAX_ROBOTS],
    /// Per robot: times a gate has held it (its command braked for an unreleased gate).
    pub holds: [u32; MAX_ROBOTS],
    /// Bit `i`: robot `i` is held at a gate now.
    pub held_mask: u64,
    /// Bit `i`: robot `i` is lost (no fresh state) or reports a fault.
    pub lost_mask: u64,
    /// Per robot: where its command comes to rest if no gate releases, m: its stopping point
    /// at its braking limit, at most its nearest unreleased stop line (a held robot's rest,
    /// what a replan from the robots' states starts a standing robot from).
    pub rest_s: [f32; MAX_ROBOTS],
    /// Bit `i`: robot `i`'s command is off its schedule at its own clock (slowed for a late
    /// robot ahead, braking for an unreleased gate, rejoining after a hold or a take-over):
    /// its delay alone does not say where it will be.
    pub off_schedule_mask: u64,
    /// Bit `i`: robot `i`'s command is off its schedule and something besides the schedule
    /// holds it back now (a stop line, its robot lagging behind it, a pause, late robots
    /// ahead of it): `progress` and `rest_s` say where it is. A command off its schedule and
    /// not held back rejoins it by [`crate::gating::rejoin`] alone, from `progress`, the
    /// speed `rest_s` implies, and its clock (`delay`).
    pub held_back_mask: u64,
}

/// Farthest a command off its schedule ([`ExecutorStatusMsg::off_schedule_mask`]) may trail a
/// new plan at the robot's clock when the plan takes over, m: it rejoins from behind within
/// its limits, its clock slowed meanwhile (a replan may start it from where it comes to rest).
pub const TAKEOVER_TRAIL: f64 = 0.5;

/// [`ExecutorStatusMsg::last_refusal`]: the robot's command is not on its new path.
pub const REFUSED_OFF_PATH: u32 = 1;
/// [`ExecutorStatusMsg::last_refusal`]: the command is too far from the new plan's position
/// at the robot's clock (ahead of it, or behind by more than a governed robot may rejoin).
pub const REFUSED_OFF_PLAN_POSITION: u32 = 2;
/// [`ExecutorStatusMsg::last_refusal`]: the command's speed is too far from the new plan's.
pub const REFUSED_OFF_PLAN_SPEED: u32 = 3;
/// [`ExecutorStatusMsg::last_refusal`]: the command cannot stop before a stop line of the
/// new plan whose gate is not released.
pub const REFUSED_CANNOT_STOP: u32 = 4;

/// What a [`ExecutorStatusMsg::last_refusal`] code means, for logs.
pub fn refusal_reason(code: u32) -> &'static str {
    match code {
        REFUSED_OFF_PATH => "its command is off the new path",
        REFUSED_OFF_PLAN_POSITION => "its command is too far from the new plan's position",
        REFUSED_OFF_PLAN_SPEED => "its command's speed is too far from the new plan's",
        REFUSED_CANNOT_STOP => {
            "its command cannot stop before an unreleased stop line of the new plan"
        }
        _ => "no reason recorded",
    }
}

/// [`ExecutorStatusMsg::flags`] bit: the loop has ended; this is its last status.
pub const EXECUTOR_FINAL: u64 = 1;
/// [`ExecutorStatusMsg::flags`] bit: the fleet is paused by an operator.
pub const EXECUTOR_PAUSED: u64 = 2;

/// How many take-over refusals a [`PlannerStatusMsg`] keeps, newest last.
pub const MAX_TAKEOVER_REFUSALS: usize = 8;

/// [`TakeoverRefusalMsg::outcome`]: its path changes are being planned again.
pub const REFUSAL_REPLANNING: u32 = 1;
/// [`TakeoverRefusalMsg::outcome`]: its path changes are in the schedule
/// [`TakeoverRefusalMsg::replanned_as`] names.
pub const REFUSAL_REPLANNED: u32 = 2;
/// [`TakeoverRefusalMsg::outcome`]: its path changes were given up; the schedule the executor
/// kept continues without them.
pub const REFUSAL_GIVEN_UP: u32 = 3;
/// [`TakeoverRefusalMsg::outcome`]: it changed no path (a re-timing); the schedule the
/// executor kept continues.
pub const REFUSAL_NOTHING_TO_REDO: u32 = 4;

/// A published schedule the executor refused at its take-over, and what the planner did with
/// its path changes: what tells the operator whose request was answered "accepted" that the
/// change did not happen as answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("kinofleet::TakeoverRefusalV1")]
#[repr(C)]
pub struct TakeoverRefusalMsg {
    /// The refused schedule (0: an unused slot).
    pub schedule_id: u64,
    /// The schedule that carries its path changes again ([`REFUSAL_REPLANNED`]; 0 otherwise).
    pub replanned_as: u64,
    /// One of the `REFUSAL_*` codes.
    pub outcome: u32,
    /// Zero.
    pub reserved: u32,
}

/// The answer to a planner status request.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("kinofleet::PlannerStatusV3")]
#[repr(C)]
pub struct PlannerStatusMsg {
    /// [`MESSAGE_VERSION`].
    pub version: u32,
    /// Robots in the published schedule.
    pub robot_count: u32,
    /// Id of the published schedule (0: none yet).
    pub schedule_id: u64,
    /// Its start time on CLOCK_MONOTONIC, ns.
    pub start_ns: u64,
    /// Its makespan, s.
    pub makespan: f64,
    /// Its proven lower bound, s.
    pub lower_bound: f64,
    /// Schedules the executor refused at their take-overs since the planner started.
    pub takeover_refusals: u64,
    /// The latest of them, oldest first (unused slots zero).
    pub refusals: [TakeoverRefusalMsg; MAX_TAKEOVER_REFUSALS],
}

impl PlannerStatusMsg {
    /// A status for a published schedule, with no take-over refused.
    pub fn new(
        schedule_id: u64,
        robot_count: usize,
        start_ns: u64,
        makespan: f64,
        lower_bound: f64,
    ) -> PlannerStatusMsg {
        PlannerStatusMsg {
            version: MESSAGE_VERSION,
            robot_count: robot_count as u32,
            schedule_id,
            start_ns,
            makespan,
            lower_bound,
            takeover_refusals: 0,
            refusals: [TakeoverRefusalMsg::default(); MAX_TAKEOVER_REFUSALS],
        }
    }

    /// What the planner reports about schedule `id`'s refusal at its take-over (`None`: it
    /// reports none, or has forgotten it).
    pub fn refusal_of(&self, id: u64) -> Option<TakeoverRefusalMsg> {
        (id != 0)
            .then(|| self.refusals.iter().rev().find(|r| r.schedule_id == id))
            .flatten()
            .copied()
    }
}

/// [`SetpointMsg::flags`] bit: an unreleased gate binds this command: the robot is braking
/// for, or standing at, a stop line until the robot before it has left the zone (a hold, not
/// a lag or a fault).
pub const SETPOINT_HELD: u32 = 1;

/// [`StateMsg::flags`] bit: the robot has reached its goal and stopped.
pub const STATE_ARRIVED: u32 = 1;
/// [`StateMsg::flags`] bit: the vehicle has stopped on its own (a safety field, an emergency
/// stop, a drive fault) and does not follow its setpoints.
pub const STATE_FAULT: u32 = 2;

/// The state a robot endpoint reports.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("kinofleet::StateV3")]
#[repr(C)]
pub struct StateMsg {
    /// [`MESSAGE_VERSION`].
    pub version: u32,
    /// Bit set of [`STATE_ARRIVED`], [`STATE_FAULT`].
    pub flags: u32,
    /// CLOCK_MONOTONIC time (ns) of the measurement.
    pub stamp_ns: u64,
    /// Schedule of the setpoint the robot tracks (0: none yet).
    pub schedule_id: u64,
    /// Arc length along that schedule's path, m.
    pub s: f64,
    /// Speed, m/s.
    pub v: f64,
    /// Pose `[x, y, heading]`.
    pub pose: [f64; 3],
    /// Distance from the setpoint: the largest displacement of any footprint vertex between
    /// the measured pose and the setpoint pose for the same instant, when the robot is ahead
    /// of its setpoint or off its path (trailing along the path is no error under gating), m.
    pub tracking_error: f64,
    /// Arc length of the motion the robot follows now (its last setpoint extrapolated to
    /// `stamp_ns`; its own position while it brakes on its own), m: a restarted executor
    /// continues from it, so its first setpoints do not jump.
    pub following_s: f64,
    /// Speed of that motion, m/s.
    pub following_v: f64,
}

/// An operator command to the executor (request-response on
/// `kinofleet/<prefix>/executor/command`); the answer is the executor's
/// [`ExecutorStatusMsg::flags`] once the command is taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("kinofleet::ExecutorCommandV1")]
#[repr(C)]
pub struct ExecutorCommandMsg {
    /// [`MESSAGE_VERSION`].
    pub version: u32,
    /// [`COMMAND_PAUSE`] or [`COMMAND_RESUME`].
    pub command: u32,
}

/// [`ExecutorCommandMsg::command`]: every robot brakes within its limits and holds.
pub const COMMAND_PAUSE: u32 = 1;
/// [`ExecutorCommandMsg::command`]: the fleet continues the same schedule.
pub const COMMAND_RESUME: u32 = 2;
