//! Closed-loop execution: every robot's commanded motion is gated on the other robots' real
//! progress and follows the schedule through its own, warped, schedule clock.
//!
//! - [`envelope`]: one tick of a commanded double integrator that can always stop before its
//!   next unreleased stop line with its braking limit (the braking envelope).
//! - [`GateBook`]: which of a plan's [`Gate`]s are released, from measured states (robots)
//!   and the schedule clock (moving obstacles).
//! - [`Governor`]: one robot's command. *Locked* it is the schedule's state at the robot's
//!   own clock `tau`, exactly, and `tau` runs with the fleet's; when a stop line, a lagging
//!   or lost robot, or a pause binds, it is *governed*: it brakes within the envelope, `tau`
//!   slows (to a halt when the command trails the schedule by [`WARP_DISTANCE`]), and once
//!   free it rejoins the schedule at up to its limits and locks again. A robot behind the
//!   fleet's clock skips ahead through the schedule's planned waits (a rest can be shortened
//!   without any change of motion).
//!
//! Invariant, whatever the timing: no command passes a stop line before its gate is released,
//! and every command can stop before its next unreleased stop line with `d_max`
//! (`planner/METHOD.md`, section 7, shows this cannot deadlock).
//!
//! All of it is allocation-free per tick; memory is sized when a plan is prepared.

pub use kinofleet_shared::gating::envelope;
pub use kinofleet_shared::gating::rejoin::{REJOIN_GAIN, WARP_DISTANCE};

use crate::plan::ActivePlan;
use envelope::{Command, stopping_point};
use kinofleet_shared::gating::rejoin::{RejoinBounds, rejoin_step};
use kinofleet_shared::gating::{MAX_GATES, Release};
use kinofleet_shared::ipc::MAX_ROBOTS;
use kinofleet_shared::ipc::{STATE_FAULT, StateMsg};
use kinofleet_shared::profile::MotionState;

/// Default age after which a robot's state is stale and the robot is lost, ns.
pub const DEFAULT_STATE_TIMEOUT_NS: u64 = 200_000_000;
/// Default farthest a command may run ahead of the robot's measured (and extrapolated)
/// position, m: well inside the planner's default 5 cm tracking margin.
pub const DEFAULT_LEAD_LIMIT: f64 = 0.03;
/// How fast the command may pull away from a robot that is behind it, 1/s: the speed cap is
/// the robot's speed plus this times the lead still allowed.
pub const LEAD_GAIN: f64 = 10.0;
/// A governed command within this distance (m) and a tenth of it in speed (m/s) of its
/// schedule locks onto it again.
pub const LOCK_TOLERANCE: f64 = 1e-3;
/// Rounding allowed on the envelope and speed checks of a locked command.
const ROUNDING: f64 = 1e-9;

/// Settings of closed-loop execution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GatingConfig {
    /// A robot whose latest state is older than this is lost: its command brakes and holds,
    /// and it counts as standing where it last reported, ns.
    pub state_timeout_ns: u64,
    /// Farthest a command may run ahead of its robot, m.
    pub lead_limit: f64,
    /// Take the commands as the robots' states (no robot reports): for benchmarks and
    /// latency measurement without endpoints only; a real fleet must run closed loop.
    pub open_loop: bool,
}

impl Default for GatingConfig {
    fn default() -> Self {
        GatingConfig {
            state_timeout_ns: DEFAULT_STATE_TIMEOUT_NS,
            lead_limit: DEFAULT_LEAD_LIMIT,
            open_loop: false,
        }
    }
}

/// A robot's latest reported state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Report {
    /// Arc length along its path, m.
    pub s: f64,
    /// Speed, m/s.
    pub v: f64,
    /// The motion it follows now: arc length (m) and speed (m/s) of its last setpoint
    /// extrapolated to the stamp ([`StateMsg::following_s`]).
    pub following: (f64, f64),
    /// CLOCK_MONOTONIC time of the measurement, ns.
    pub stamp_ns: u64,
    /// [`StateMsg::flags`].
    pub flags: u32,
}

impl Report {
    /// The report in a state message.
    pub fn from_state(state: &StateMsg) -> Report {
        Report {
            s: state.s,
            v: state.v,
            following: (state.following_s, state.following_v),
            stamp_ns: state.stamp_ns,
            flags: state.flags,
        }
    }

    /// A robot exactly on its command: at `s` with speed `v`, following that same motion, no
    /// fault, measured at `stamp_ns`. When to use: simulated robots that track perfectly
    /// (tests, benchmarks).
    pub fn on_track(s: f64, v: f64, stamp_ns: u64) -> Report {
        Report {
            s,
            v,
            following: (s, v),
            stamp_ns,
            flags: 0,
        }
    }

    /// Whether it is usable at `now_ns`: finite, fresh, and without a fault.
    pub fn healthy(&self, now_ns: u64, config: &GatingConfig) -> bool {
        self.s.is_finite()
            && self.v.is_finite()
            && self.following.0.is_finite()
            && self.following.1.is_finite()
            && now_ns.saturating_sub(self.stamp_ns) <= config.state_timeout_ns
            && self.flags & STATE_FAULT == 0
    }
}

/// Where each gate of a plan stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum GateState {
    /// Not released.
    Closed,
    /// Against a moving obstacle: the robot could not clear the zone before the obstacle
    /// enters, so it waits until the obstacle has left.
    Yielding,
    /// Against a moving obstacle: the robot crosses before it. Does not bind; while the
    /// command is still before the stop line the decision is checked again every tick (a
    /// robot that stops short, say for a person, then yields after all).
    Crossing,
    /// Released: no longer binds.
    Released,
}

impl GateState {
    /// Whether the gate holds its robot at its stop line.
    fn binds(self) -> bool {
        matches!(self, GateState::Closed | GateState::Yielding)
    }
}

/// Which gates of the running plan are released. Releases are latched: measured progress is
/// monotone, and a gate once open stays open.
///
/// Each tick costs what changes, not the number of gates: gates are released through a
/// cursor per releasing robot over the gates it releases (by release point), and each
/// robot's gates are scanned from the first one not yet released (by stop line). Lanes cut
/// into staircases give thousands of gates (warehouse60: 3731).
#[derive(Debug, Default)]
pub struct GateBook {
    states: heapless::Vec<GateState, MAX_GATES>,
    /// Per releasing robot: how many of its [`ActivePlan::released_by`] gates its progress
    /// has released.
    release_cursor: heapless::Vec<usize, MAX_ROBOTS>,
    /// How many of [`ActivePlan::obstacle_gates`] their obstacles have released.
    obstacle_cursor: usize,
    /// Per robot: how many gates at the front of its [`ActivePlan::robot_gates`] are
    /// released.
    front: heapless::Vec<usize, MAX_ROBOTS>,
}

impl GateBook {
    /// Closes every gate of `plan`. Allocation-free.
    pub fn reset(&mut self, plan: &ActivePlan) {
        self.states.clear();
        for _ in plan.gates.iter().take(MAX_GATES) {
            let _ = self.states.push(GateState::Closed);
        }
        self.release_cursor.clear();
        self.front.clear();
        for _ in plan.robots.iter().take(MAX_ROBOTS) {
            let _ = self.release_cursor.push(0);
            let _ = self.front.push(0);
        }
        self.obstacle_cursor = 0;
    }

    /// Releases every robot gate whose first robot is measured (`positions`, in plan order)
    /// past the zone, and every obstacle gate whose obstacle has left by schedule time `t`.
    pub fn release(&mut self, plan: &ActivePlan, positions: &[f64], t: f64) {
        for ((list, cursor), s) in plan
            .released_by
            .iter()
            .zip(self.release_cursor.iter_mut())
            .zip(positions)
        {
            while let Some(&g) = list.get(*cursor) {
                match plan.gates[g].release {
                    Release::Robot { past_s, .. } if *s >= past_s => {
                        if let Some(state) = self.states.get_mut(g) {
                            *state = GateState::Released;
                        }
                        *cursor += 1;
                    }
                    _ => break,
                }
            }
        }
        while let Some(&g) = plan.obstacle_gates.get(self.obstacle_cursor) {
            match plan.gates[g].release {
                Release::Obstacle { leaves, .. } if t >= leaves => {
                    if let Some(state) = self.states.get_mut(g) {
                        *state = GateState::Released;
                    }
                    self.obstacle_cursor += 1;
                }
                _ => break,
            }
        }
        self.settle_fronts(plan);
    }

    /// Moves every robot's front past the gates released at the front of its list.
    fn settle_fronts(&mut self, plan: &ActivePlan) {
        for i in 0..plan.robot_gates.len() {
            self.settle_front(plan, i);
        }
    }

    /// Moves robot `i`'s front past the gates released at the front of its list.
    fn settle_front(&mut self, plan: &ActivePlan, i: usize) {
        let (Some(list), Some(front)) = (plan.robot_gates.get(i), self.front.get_mut(i)) else {
            return;
        };
        while list
            .get(*front)
            .is_some_and(|&g| self.states.get(g) == Some(&GateState::Released))
        {
            *front += 1;
        }
    }

    /// Robot `i`'s gates not known to be released, nearest stop line first.
    pub fn ahead<'p>(&self, plan: &'p ActivePlan, i: usize) -> &'p [usize] {
        let list = plan.robot_gates.get(i).map_or(&[][..], Vec::as_slice);
        let front = self.front.get(i).copied().unwrap_or(0).min(list.len());
        &list[front..]
    }

    /// Releases every gate of robot `i` whose zone ends at or behind arc length `s` (a zone
    /// behind a robot binds nothing).
    pub(crate) fn pass_behind(&mut self, plan: &ActivePlan, i: usize, s: f64) {
        for &g in self.ahead(plan, i) {
            let gate = &plan.gates[g];
            if gate.stop_s > s {
                break;
            }
            if gate.clear_s <= s
                && let Some(state) = self.states.get_mut(g)
            {
                *state = GateState::Released;
            }
        }
        self.settle_front(plan, i);
    }

    /// Decides the open obstacle gates of robot `i` whose stop line its command is about to
    /// need: cross first if, following the schedule from `tau` at full rate, it leaves the
    /// zone by the time the obstacle enters; else yield. A decision to cross is taken back
    /// while the command can still stop before the line.
    pub(crate) fn decide_obstacles(
        &mut self,
        plan: &ActivePlan,
        i: usize,
        governor: &Governor,
        t: f64,
    ) {
        let track = &plan.robots[i];
        for &g in &plan.robot_obstacle_gates[i] {
            let gate = &plan.gates[g];
            let Release::Obstacle { enters, .. } = gate.release else {
                continue;
            };
            let state = self.states[g];
            let stops_short = stopping_point(&governor.command, track.limits.d_max);
            let undecided = state == GateState::Closed
                && stops_short + governor.command.v * DECISION_LOOKAHEAD >= gate.stop_s;
            let reconsider = state == GateState::Crossing && stops_short <= gate.stop_s;
            if !(undecided || reconsider) {
                continue;
            }
            let clears_at = t + (track.profile.time_leaving(gate.clear_s) - governor.tau);
            let crosses = governor.locked && clears_at <= enters;
            self.states[g] = if crosses {
                GateState::Crossing
            } else {
                GateState::Yielding
            };
        }
    }

    /// The nearest stop line of robot `i` whose gate is not released (the path's end if
    /// none).
    pub fn next_stop(&self, plan: &ActivePlan, i: usize) -> f64 {
        // By stop line: the first gate that binds is the nearest.
        self.ahead(plan, i)
            .iter()
            .find(|&&g| self.states.get(g).is_some_and(|s| s.binds()))
            .map_or(plan.robots[i].path.length(), |&g| {
                plan.gates[g].stop_s.min(plan.robots[i].path.length())
            })
    }

    /// Whether gate `g` holds its robot at its stop line.
    pub fn is_closed(&self, g: usize) -> bool {
        self.states.get(g).is_some_and(|s| s.binds())
    }

    /// Whether obstacle gate `g` has its robot crossing before the obstacle.
    pub fn is_crossing(&self, g: usize) -> bool {
        self.states.get(g) == Some(&GateState::Crossing)
    }
}

/// Schedule time ahead (s) at which a closed obstacle gate is decided: a few ticks before
/// the command would have to start braking for it.
const DECISION_LOOKAHEAD: f64 = 0.1;

/// One robot's command and schedule clock.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Governor {
    /// The commanded state.
    pub command: Command,
    /// The robot's own schedule time, s: the schedule's state at `tau` is what it follows.
    pub tau: f64,
    /// Whether the command is exactly the schedule's state at `tau`.
    pub locked: bool,
    /// Whether the command has been set (from the plan's start or the robot's report).
    pub known: bool,
    /// Whether an unreleased gate binds the command now.
    pub held: bool,
    /// Whether something besides its schedule holds the command back now: a stop line, its
    /// robot lagging behind it (the lead limit), a pause or a lost robot (the speed bound),
    /// or late robots ahead of it in the order (anticipation). A command off its schedule
    /// that is not held back rejoins it by the law alone
    /// ([`kinofleet_shared::gating::rejoin`]), which the planner can run ahead.
    pub held_back: bool,
    /// Times a gate has started to bind.
    pub holds: u32,
    /// Whether the robot is lost or faulty now.
    pub lost: bool,
    /// Fleet schedule time at which a command taken over from a report holds (the report's
    /// stamp), until its first step: that step runs from there, not from the tick before, so
    /// the followed motion goes on within the limits whenever the report was measured.
    pub taken_at: Option<f64>,
    /// Whether a report stamped after its tick's instant was put off to the next tick while
    /// the command was not yet known: a second such report in a row comes from a robot whose
    /// clock runs ahead of the executor's, and is taken as measured at its tick.
    pub deferred: bool,
}

impl Governor {
    /// A command at the schedule's state at `tau`, locked.
    pub fn at_schedule(state: MotionState, tau: f64) -> Governor {
        Governor {
            command: Command {
                s: state.s,
                v: state.v,
                a: state.a,
            },
            tau,
            locked: true,
            known: true,
            ..Governor::default()
        }
    }

    /// A command taken over from where the robot reports it is (an executor that starts
    /// while the fleet is mid-path): the motion the robot follows at `at`, the fleet schedule
    /// time of the report's stamp, its clock at the schedule's first time there, governed
    /// until it meets the schedule. Its first step runs from `at` ([`Governor::taken_at`]).
    pub fn from_report(report: &Report, plan: &ActivePlan, i: usize, at: f64) -> Governor {
        let profile = &plan.robots[i].profile;
        let length = plan.robots[i].path.length();
        // Continue the motion the robot follows (what the executor before commanded), not its
        // measured state: the setpoints then carry on without a jump, and the lead limit
        // reins the command in if the robot is behind it.
        let (s, v) = report.following;
        let s = s.clamp(0.0, length);
        let tau = profile.time_reaching(s).min(at).max(at.min(0.0));
        Governor {
            command: Command {
                s,
                v: v.max(0.0).min(plan.robots[i].limits.v_max),
                a: 0.0,
            },
            tau,
            locked: false,
            known: true,
            taken_at: Some(at),
            ..Governor::default()
        }
    }

    /// The length of this tick's step, s: `dt`, or from the report a command was just taken
    /// over from to the tick's time `t`. Clears [`Governor::taken_at`].
    pub fn step_length(&mut self, t: f64, dt: f64) -> f64 {
        self.taken_at.take().map_or(dt, |at| (t - at).max(0.0))
    }

    /// One tick of `dt` schedule seconds ending at fleet schedule time `t`: the command never
    /// passes what lets it stop at `limit`, nor exceeds `v_cap`. Returns what bound it.
    pub fn advance(&mut self, plan: &ActivePlan, i: usize, t: f64, dt: f64, cap: Cap) -> bool {
        let track = &plan.robots[i];
        let d_max = track.limits.d_max;
        // A robot that must take on delay leaves its schedule (and rejoins it later).
        self.locked &= cap.behind <= ANTICIPATION_SLACK;
        if self.locked {
            let tau = self.catch_up(plan, i, t, dt);
            let next = track.profile.state_at(tau);
            // Within its limits from the command before, too: across a take-over the new
            // plan's speed may differ from the command by the lock tolerance.
            let change = next.v - self.command.v;
            let fits = next.v <= cap.speed + ROUNDING
                && next.s + next.v * next.v / (2.0 * d_max) <= cap.limit + ROUNDING
                && change <= track.limits.a_max * dt + ROUNDING
                && -change <= d_max * dt + ROUNDING;
            if fits {
                *self = Governor {
                    command: Command {
                        s: next.s,
                        v: next.v,
                        a: next.a,
                    },
                    tau,
                    held_back: false,
                    ..*self
                };
                return false;
            }
            self.locked = false;
        }
        // Never slower than ANTICIPATION_FLOOR: a robot stops only at stop lines, where it
        // blocks nobody (slowed to a halt it could stand inside a zone it holds).
        let anticipation = (1.0 - cap.behind.max(0.0) / ANTICIPATION_TIME).max(ANTICIPATION_FLOOR);
        let bounds = RejoinBounds {
            limit: cap.limit,
            speed: cap.speed,
            rate: anticipation,
        };
        let from_v = self.command.v;
        let step = rejoin_step(
            &self.command,
            self.tau,
            &track.profile,
            &track.limits,
            bounds,
            t,
            dt,
        );
        let (next, bound, reference) = (step.command, step.bound, step.reference);
        self.command = next;
        self.tau = step.tau;
        self.held_back = bound || step.capped || cap.behind > ANTICIPATION_SLACK;
        // Locking moves the command onto the schedule: only forwards, never back.
        let close = (0.0..=LOCK_TOLERANCE).contains(&(reference.s - next.s))
            && (reference.v - next.v).abs() <= LOCK_TOLERANCE / 10.0;
        let change = (reference.v - from_v) / dt;
        let admissible = reference.v <= cap.speed
            && change <= track.limits.a_max
            && change >= -track.limits.d_max
            && reference.s + reference.v * reference.v / (2.0 * d_max) <= cap.limit;
        if !bound && close && admissible && cap.behind <= ANTICIPATION_SLACK {
            self.command = Command {
                s: reference.s,
                v: reference.v,
                a: reference.a,
            };
            self.locked = true;
        }
        bound
    }

    /// The locked clock's next value: `dt` on, and further, up to the fleet's time `t`,
    /// through a planned rest (a robot behind the fleet shortens its waits).
    fn catch_up(&self, plan: &ActivePlan, i: usize, t: f64, dt: f64) -> f64 {
        plan.robots[i].profile.late_clock(self.tau, t - dt, t)
    }
}

/// What bounds a command this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cap {
    /// The point it must be able to stop at, m.
    pub limit: f64,
    /// Its largest speed, m/s.
    pub speed: f64,
    /// Delay the robot should still take on, s: robots ordered before it at a gate ahead
    /// are later than the schedule's slack there, so it slows now instead of braking at the
    /// stop line (0: none).
    pub behind: f64,
}

/// Delay (s) a robot may lack before it slows for the robots ahead of it in the order.
pub const ANTICIPATION_SLACK: f64 = 0.05;
/// Time over which a robot takes on the delay it lacks, s: its clock runs at
/// `1 - behind / ANTICIPATION_TIME`.
pub const ANTICIPATION_TIME: f64 = 2.0;
/// Slowest clock rate anticipation sets.
pub const ANTICIPATION_FLOOR: f64 = 0.5;
