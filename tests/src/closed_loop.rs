//! Closed-loop runs in simulated time, with faults: the executor library drives simulated
//! vehicles (the [`VehicleModel`] of `kinofleet-sim`) through a planned schedule and its
//! gates, tick by tick, while robots stall, crawl, stop reporting and the fleet pauses. Each
//! run is judged by checks that share nothing with the executor's gating or the planner's
//! zones:
//!
//! - an overlap sweep of the real footprints at every tick, each grown by how far its
//!   vertices move during the tick (so no contact between ticks is missed), against every
//!   other robot and moving obstacle;
//! - every setpoint within `v_max`, its speed change within the acceleration limits, its arc
//!   length and clock never backwards, and never past a stop line before the gate's earlier
//!   robot was reported past the zone;
//! - no deadlock: every robot arrives unless it waits, directly or through others, for a
//!   robot that stopped reporting.
//!
//! When to use: the randomized fault suite (`tests/tests/closed_loop.rs`) and the figures of
//! `kinofleet-demo --bench-faults`.

use crate::overlap::{WorldPolygon, separation};
use crate::sim::{reference, with_accel_headroom};
use crate::vehicle::{Reference, Vehicle, VehicleModel, footprint_displacement};
use kinofleet_executor::executor::{DEFAULT_SETPOINT_HORIZON_NS, Executor};
use kinofleet_executor::gating::{GatingConfig, Report};
use kinofleet_executor::plan::ActivePlan;
use kinofleet_planner::gates::gates;
use kinofleet_planner::replan::RunningPlan;
use kinofleet_planner::schedule::{PlanConfig, plan};
use kinofleet_shared::Fleet;
use kinofleet_shared::dynamics::Limits;
use kinofleet_shared::gating::{Gate, Release};
use kinofleet_shared::geometry::Footprint;
use kinofleet_shared::ipc::zeroed::zeroed_in_place;
use kinofleet_shared::ipc::{MAX_ROBOTS, ScheduleMsg, SetpointMsg, encode_gates, encode_schedule};
use kinofleet_shared::path::Pose;
use std::sync::Arc;

/// Monotonic instant of schedule time 0 in every simulated run, ns.
pub const START_NS: u64 = 1_000_000_000_000;
/// Schedule time the simulated loop starts at, s (robots rest before the start).
const LEAD_IN: f64 = 0.5;
/// Distance and speed within which a robot at its goal counts as arrived.
const ARRIVED: f64 = 0.02;

/// A fault injected into a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// Robot `robot` brakes with its braking limit at schedule time `at` and stands for
    /// `seconds` (a person in its scanner field), not following its setpoints.
    Stall {
        /// Robot index.
        robot: usize,
        /// Start, schedule s.
        at: f64,
        /// Duration, s.
        seconds: f64,
    },
    /// Robot `robot` cannot exceed `factor` times its `v_max` (a weak battery).
    Slow {
        /// Robot index.
        robot: usize,
        /// Fraction of `v_max`, in (0, 1].
        factor: f64,
    },
    /// Robot `robot` stops reporting its state at `at` (and keeps obeying its setpoints).
    Drop {
        /// Robot index.
        robot: usize,
        /// Schedule s.
        at: f64,
    },
    /// The operator pauses the fleet at `at` and resumes after `seconds`.
    Pause {
        /// Schedule s.
        at: f64,
        /// Duration, s.
        seconds: f64,
    },
}

/// A scenario planned for closed-loop runs: its schedule with gates, as the executor gets it.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The scenario (real footprints).
    pub fleet: Fleet,
    /// The plan, validated from its message.
    pub plan: Arc<ActivePlan>,
    /// Planned makespan, s.
    pub makespan: f64,
    /// The same plan as the planner keeps it running (what a replan continues, and predicts
    /// the robots from).
    pub running: RunningPlan,
}

/// Plans `fleet` with footprints grown by `margin` and builds the executor's plan from the
/// encoded message, gates included (what `kinofleet-planner serve` publishes).
pub fn prepare(fleet: &Fleet, margin: f64) -> Result<Prepared, String> {
    let config = PlanConfig {
        tracking_margin: margin,
        ..PlanConfig::default()
    };
    let planned = plan(fleet, &config, &|_| {}).map_err(|e| e.to_string())?;
    let gate_list = gates(fleet, &planned.zones, &planned.schedule);
    let mut slot = Box::<ScheduleMsg>::new_uninit();
    let msg = zeroed_in_place(&mut slot);
    encode_schedule(msg, fleet, &planned.schedule, 1, START_NS, 0).map_err(|e| e.to_string())?;
    encode_gates(msg, &gate_list).map_err(|e| e.to_string())?;
    let plan = ActivePlan::from_message(msg, 1.0).map_err(|e| e.to_string())?;
    Ok(Prepared {
        fleet: fleet.clone(),
        plan,
        makespan: planned.schedule.makespan,
        running: RunningPlan::new(fleet.clone(), &planned, config),
    })
}

/// The tracking margin of the bundled scenarios' plans here, m (`serve`'s default).
pub const BUNDLED_MARGIN: f64 = 0.05;

/// Bundled scenarios (`tests/scenarios/`) of the randomized runs: crossings, bottlenecks,
/// car-like robots, pose and waypoint paths, moving obstacles, a lane of followers (gated
/// piece by piece along their staircases) and an aisle-grid warehouse.
pub const FAULT_SCENARIOS: [&str; 11] = [
    "cross5",
    "cross8",
    "cross12",
    "radial8",
    "radial12",
    "scc12",
    "poses4",
    "waypoints6",
    "obstacles4",
    "lane4",
    "warehouse24",
];

/// The scenarios of the first randomized series (before lane4 and warehouse24 joined): the
/// series the regression runs pinned by seed come from. A run is drawn from the list it was
/// found in, so these stay as they were: the first nine of [`FAULT_SCENARIOS`].
pub const FIRST_SERIES_SCENARIOS: &[&str] = FAULT_SCENARIOS.as_slice().split_at(9).0;

/// The bundled scenario `name`, planned with [`BUNDLED_MARGIN`].
pub fn prepare_bundled(name: &str) -> Result<Prepared, String> {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("scenarios/{name}.json"));
    let fleet = Fleet::load(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    prepare(&fleet, BUNDLED_MARGIN).map_err(|e| format!("{name}: {e}"))
}

/// Settings of one run.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// Executor period, s.
    pub period: f64,
    /// Vehicle tracking behaviour (its seed varies per robot).
    pub model: VehicleModel,
    /// Faults.
    pub faults: Vec<Fault>,
    /// The executor's closed-loop settings.
    pub gating: GatingConfig,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            period: 0.02,
            model: VehicleModel::default(),
            faults: Vec::new(),
            gating: GatingConfig::default(),
        }
    }
}

/// Two bodies that touched.
#[derive(Debug, Clone, PartialEq)]
pub struct Contact {
    /// One body.
    pub a: String,
    /// The other.
    pub b: String,
    /// Schedule time, s.
    pub t: f64,
    /// Their separation, m (at most the allowance of the tick's motion).
    pub separation: f64,
}

/// What a run did and what its judges found.
#[derive(Debug, Clone, Default)]
pub struct Outcome {
    /// Per robot, when it arrived (schedule s).
    pub arrivals: Vec<Option<f64>>,
    /// First contact of each pair of bodies.
    pub contacts: Vec<Contact>,
    /// Contacts with a moving obstacle (which does not wait) of a robot that a fault (stall,
    /// slow drive, lost state, pause) had hit after it entered the obstacle's zone: no
    /// controller could have avoided them. Reported, not counted as failures.
    pub unavoidable: Vec<Contact>,
    /// Setpoints that broke a limit or a gate, described.
    pub breaches: Vec<String>,
    /// Robots that did not arrive though nothing lost holds them (a deadlock or a stall).
    pub stranded: Vec<String>,
    /// Per robot, times a gate held it.
    pub holds: Vec<u32>,
    /// Schedule time the run ended, s.
    pub ended: f64,
    /// Largest distance by which a vehicle was ahead of its setpoint (overshoot), m.
    pub worst_overshoot: f64,
    /// For every gate released while its robot stood commanded at its stop line: ticks from
    /// the tick whose states show the release to the first setpoint moving again.
    pub release_latency_ticks: Vec<u64>,
}

impl Outcome {
    /// When every robot had arrived (`None` if one did not).
    pub fn makespan(&self) -> Option<f64> {
        self.arrivals
            .iter()
            .try_fold(0.0_f64, |m, a| a.map(|t| m.max(t)))
    }

    /// Whether the judges found nothing.
    pub fn clean(&self) -> bool {
        self.contacts.is_empty() && self.breaches.is_empty() && self.stranded.is_empty()
    }
}

/// One simulated robot.
struct Sim {
    vehicle: Vehicle,
    last: Option<SetpointMsg>,
    limits: Limits,
    length: f64,
}

/// Runs `prepared` under `config` until every robot has arrived, or the fleet has stood
/// still for a while after every fault is over, and judges it.
pub fn run(prepared: &Prepared, config: &RunConfig) -> Outcome {
    let plan = &prepared.plan;
    let fleet = &prepared.fleet;
    let n = plan.robots.len().min(MAX_ROBOTS);
    let mut executor = Executor::with_config(DEFAULT_SETPOINT_HORIZON_NS, config.gating);
    executor.offer(plan.clone());
    let mut sims: Vec<Sim> = plan
        .robots
        .iter()
        .enumerate()
        .map(|(i, r)| Sim {
            vehicle: Vehicle::at_rest(0.0, config.model.seed.wrapping_add(i as u64)),
            last: None,
            limits: slowed(&r.limits, &config.faults, i),
            length: r.path.length(),
        })
        .collect();
    let footprints = robot_footprints(prepared);
    let mut judge = Judge::new(prepared);
    let period_ns = (config.period * 1e9).round() as u64;
    let faults_end = config.faults.iter().map(fault_end).fold(0.0, f64::max);
    let mut still_since: Option<f64> = None;
    let mut reports = [None; MAX_ROBOTS];
    let mut k = 0u64;
    loop {
        let now = START_NS - (LEAD_IN * 1e9) as u64 + k * period_ns;
        let t = (now as f64 - START_NS as f64) / 1e9;
        k += 1;
        executor.set_paused(paused_at(&config.faults, t));
        let _ = executor.take_over(now);
        for (i, slot) in reports.iter_mut().enumerate().take(n) {
            let following = sims[i].last.map_or((0.0, 0.0), |sp| {
                let r = reference(&sp, now, 1.0, sims[i].length);
                (r.s, r.v)
            });
            *slot = (!dropped_at(&config.faults, i, t)).then_some(Report {
                s: sims[i].vehicle.s,
                v: sims[i].vehicle.v,
                following,
                stamp_ns: now,
                flags: 0,
            });
        }
        let setpoints = executor.tick(now, &reports[..n]);
        judge.setpoints(setpoints, &reports[..n], config.period, t);
        for sp in setpoints {
            sims[sp.robot as usize].last = Some(*sp);
        }
        let before: Vec<Pose> = sims
            .iter()
            .zip(&plan.robots)
            .map(|(s, r)| r.path.pose_at(s.vehicle.s))
            .collect();
        for (i, sim) in sims.iter_mut().enumerate() {
            drive(
                sim,
                &config.model,
                stalled_at(&config.faults, i, t),
                now + period_ns,
                config.period,
            );
            if let Some(sp) = sim.last {
                let ahead = sim.vehicle.s - reference(&sp, now + period_ns, 1.0, sim.length).s;
                judge.worst_overshoot = judge.worst_overshoot.max(ahead);
            }
        }
        let t_next = t + config.period;
        judge.sweep(prepared, &footprints, &before, &sims, t, t_next);
        judge.excuse_obstacle_contacts(prepared, &sims, &config.faults);
        judge.arrivals(&sims, t_next);
        let moving = sims.iter().any(|s| s.vehicle.v > 0.0)
            || executor.governors().iter().any(|g| g.command.v > 0.0);
        let all_arrived = judge.arrivals.iter().all(Option::is_some);
        still_since = if moving || t_next < faults_end.max(prepared.makespan) {
            None
        } else {
            still_since.or(Some(t_next))
        };
        let stuck = still_since.is_some_and(|since| t_next - since > STILL_FOR);
        if all_arrived || stuck || t_next > give_up(prepared, &config.faults, faults_end) {
            let holds = executor.governors().iter().map(|g| g.holds).collect();
            return judge.finish(prepared, &sims, &config.faults, fleet, holds, t_next);
        }
    }
}

/// How long the whole fleet must stand still (after every fault) to count as stuck, s.
const STILL_FOR: f64 = 5.0;

/// When a run is abandoned, s: long after the plan, slowed by the slowest robot, and every
/// fault.
fn give_up(prepared: &Prepared, faults: &[Fault], faults_end: f64) -> f64 {
    let slowest = faults
        .iter()
        .filter_map(|f| match *f {
            Fault::Slow { factor, .. } => Some(factor),
            _ => None,
        })
        .fold(1.0, f64::min);
    2.0 * prepared.makespan / slowest + faults_end + 30.0
}

fn fault_end(f: &Fault) -> f64 {
    match *f {
        Fault::Stall { at, seconds, .. } | Fault::Pause { at, seconds } => at + seconds,
        Fault::Drop { at, .. } => at,
        Fault::Slow { .. } => 0.0,
    }
}

fn slowed(limits: &Limits, faults: &[Fault], i: usize) -> Limits {
    let factor = faults
        .iter()
        .filter_map(|f| match *f {
            Fault::Slow { robot, factor } if robot == i => Some(factor),
            _ => None,
        })
        .fold(1.0, f64::min);
    Limits {
        v_max: limits.v_max * factor,
        ..*limits
    }
}

fn paused_at(faults: &[Fault], t: f64) -> bool {
    faults
        .iter()
        .any(|f| matches!(*f, Fault::Pause { at, seconds } if t >= at && t < at + seconds))
}

fn stalled_at(faults: &[Fault], i: usize, t: f64) -> bool {
    faults.iter().any(|f| {
        matches!(*f, Fault::Stall { robot, at, seconds } if robot == i && t >= at && t < at + seconds)
    })
}

fn dropped_at(faults: &[Fault], i: usize, t: f64) -> bool {
    faults
        .iter()
        .any(|f| matches!(*f, Fault::Drop { robot, at } if robot == i && t >= at))
}

/// Advances one simulated vehicle by `dt` towards its setpoint extrapolated to `until_ns`
/// (as `kinofleet-sim` does), or braking and standing while stalled.
fn drive(sim: &mut Sim, model: &VehicleModel, stalled: bool, until_ns: u64, dt: f64) {
    let Some(sp) = sim.last else { return };
    if stalled {
        if sim.vehicle.v > 0.0 {
            let stop = Reference {
                s: sim.vehicle.s,
                v: 0.0,
            };
            sim.vehicle.step(model, &sim.limits, stop, dt, sim.length);
        }
        return;
    }
    // As kinofleet-sim: small steps, each tracking the setpoint extrapolated to its end.
    let h = dt / DRIVE_SUBSTEPS as f64;
    for k in 0..DRIVE_SUBSTEPS {
        let at = until_ns - ((DRIVE_SUBSTEPS - 1 - k) as f64 * h * 1e9) as u64;
        let target = if at > sp.valid_until_ns {
            Reference {
                s: sim.vehicle.s,
                v: 0.0,
            }
        } else {
            reference(&sp, at, 1.0, sim.length)
        };
        sim.vehicle.step(
            model,
            &with_accel_headroom(&sim.limits),
            target,
            h,
            sim.length,
        );
    }
}

/// Integration steps of a vehicle per executor tick.
const DRIVE_SUBSTEPS: u64 = 5;

/// Each robot's real footprint.
fn robot_footprints(prepared: &Prepared) -> Vec<&Footprint> {
    prepared
        .plan
        .robots
        .iter()
        .map(|r| {
            let robot = prepared.fleet.robots.iter().find(|f| f.body.id == r.id);
            robot.map_or_else(
                || &prepared.fleet.robots[0].body.footprint,
                |f| &f.body.footprint,
            )
        })
        .collect()
}

fn placed(footprint: &Footprint, pose: &Pose) -> WorldPolygon {
    WorldPolygon {
        vertices: footprint
            .vertices()
            .iter()
            .map(|v| pose.transform_point(*v))
            .collect(),
    }
}

/// The run's judges, independent of the executor's gating and the planner's zones.
struct Judge {
    ids: Vec<String>,
    arrivals: Vec<Option<f64>>,
    contacts: Vec<Contact>,
    breaches: Vec<String>,
    /// Per robot: last setpoint's speed, arc length and clock.
    previous: Vec<Option<(f64, f64, f64)>>,
    /// Per gate, whether the harness has seen its earlier robot's report past the zone.
    released: Vec<bool>,
    gates: Vec<Gate>,
    /// Robots' arc lengths as last reported to the executor.
    reported: Vec<f64>,
    /// Largest overshoot of a vehicle over its setpoint, m.
    worst_overshoot: f64,
    /// Contacts with moving obstacles no controller could have avoided.
    unavoidable: Vec<Contact>,
    /// Contacts already looked at for that.
    checked: usize,
    /// Ticks judged so far.
    tick: u64,
    /// Robots standing at a stop line whose gate was just released: (robot, release tick).
    releasing: Vec<(usize, u64)>,
    /// Measured release latencies, ticks.
    release_latency: Vec<u64>,
    /// Per robot, when its command last committed to a moving obstacle's zone (could no
    /// longer stop before its line), schedule s.
    committed_to_obstacle_zone: Vec<Option<f64>>,
}

/// Whether fault `f` affected robot `i` between schedule times `from` and `to`.
fn hits(f: &Fault, i: usize, from: f64, to: f64) -> bool {
    let overlaps = |at: f64, until: f64| at <= to && until >= from;
    match *f {
        Fault::Stall { robot, at, seconds } => robot == i && overlaps(at, at + seconds),
        Fault::Drop { robot, at } => robot == i && at <= to,
        Fault::Slow { robot, .. } => robot == i,
        Fault::Pause { at, seconds } => overlaps(at, at + seconds),
    }
}

impl Judge {
    fn new(prepared: &Prepared) -> Judge {
        let n = prepared.plan.robots.len();
        Judge {
            ids: prepared.plan.robots.iter().map(|r| r.id.clone()).collect(),
            arrivals: vec![None; n],
            contacts: Vec::new(),
            breaches: Vec::new(),
            previous: vec![None; n],
            released: vec![false; prepared.plan.gates.len()],
            gates: prepared.plan.gates.clone(),
            reported: vec![0.0; n],
            worst_overshoot: 0.0,
            unavoidable: Vec::new(),
            checked: 0,
            tick: 0,
            releasing: Vec::new(),
            release_latency: Vec::new(),
            committed_to_obstacle_zone: vec![None; n],
        }
    }

    /// Limits, monotonicity and stop lines of one tick's setpoints.
    fn setpoints(
        &mut self,
        setpoints: &[SetpointMsg],
        reports: &[Option<Report>],
        dt: f64,
        t: f64,
    ) {
        for (slot, report) in self.reported.iter_mut().zip(reports) {
            if let Some(r) = report {
                *slot = r.s;
            }
        }
        self.tick += 1;
        for g in 0..self.gates.len() {
            let gate = self.gates[g];
            if let Release::Robot { robot, past_s } = gate.release
                && !self.released[g]
                && self.reported[robot] >= past_s
            {
                self.released[g] = true;
                if self.standing_at(gate.robot, gate.stop_s) {
                    self.releasing.push((gate.robot, self.tick));
                }
            }
        }
        self.moving_again(setpoints);
        for sp in setpoints {
            let i = sp.robot as usize;
            let id = &self.ids[i];
            if !(sp.v >= 0.0 && sp.v <= sp.v_max + 1e-9) {
                self.breaches
                    .push(format!("{id}: speed {} at t = {t:.3}", sp.v));
            }
            if let Some((v, s, tau)) = self.previous[i] {
                let dv = (sp.v - v) / dt;
                if dv > sp.a_max + 1e-6 || dv < -sp.d_max - 1e-6 {
                    self.breaches
                        .push(format!("{id}: acceleration {dv:.3} at t = {t:.3}"));
                }
                if sp.s < s - 1e-12 || sp.t < tau - 1e-12 {
                    self.breaches
                        .push(format!("{id}: arc length or clock backwards at t = {t:.3}"));
                }
            }
            // Committed to an obstacle's zone: the command can no longer stop before its
            // line (it enters, or would, braking at its limit).
            let stopping = |v: f64, s: f64| s + v * v / (2.0 * sp.d_max);
            let before = self.previous[i].map_or(0.0, |(v, s, _)| stopping(v, s));
            let commits = self.gates.iter().any(|g| {
                g.robot == i
                    && matches!(g.release, Release::Obstacle { .. })
                    && before < g.stop_s
                    && stopping(sp.v, sp.s) >= g.stop_s
            });
            if commits {
                self.committed_to_obstacle_zone[i] = Some(t);
            }
            self.previous[i] = Some((sp.v, sp.s, sp.t));
            for (g, gate) in self.gates.iter().enumerate() {
                let robot_gate = matches!(gate.release, Release::Robot { .. });
                if gate.robot == i && robot_gate && !self.released[g] && sp.s > gate.stop_s + 1e-9 {
                    self.breaches.push(format!(
                        "{id}: commanded to s = {:.3} past the stop line {:.3} of gate {g} before its release, t = {t:.3}",
                        sp.s, gate.stop_s
                    ));
                    self.released[g] = true; // report each gate once
                }
            }
        }
    }

    /// Whether robot `i` was last commanded at rest at `stop_s` and no other closed gate of
    /// it stops it there too (so a release there is what lets it go).
    fn standing_at(&self, i: usize, stop_s: f64) -> bool {
        let at_line =
            self.previous[i].is_some_and(|(v, s, _)| v == 0.0 && (s - stop_s).abs() <= 1e-3);
        let other_closed = self.gates.iter().enumerate().any(|(g, other)| {
            other.robot == i
                && !self.released[g]
                && matches!(other.release, Release::Robot { .. })
                && other.stop_s <= stop_s + 1e-3
        });
        at_line && !other_closed
    }

    /// Records the latency of every released robot whose setpoint moves again this tick.
    fn moving_again(&mut self, setpoints: &[SetpointMsg]) {
        let tick = self.tick;
        let mut latency = Vec::new();
        self.releasing.retain(|&(i, since)| {
            let moving = setpoints
                .iter()
                .any(|sp| sp.robot as usize == i && sp.v > 0.0);
            if moving {
                latency.push(tick - since);
            }
            !moving && tick - since < 1000
        });
        self.release_latency.extend(latency);
    }

    /// Overlaps of the real footprints over the tick from `t0` to `t1`.
    fn sweep(
        &mut self,
        prepared: &Prepared,
        footprints: &[&Footprint],
        before: &[Pose],
        sims: &[Sim],
        t0: f64,
        t1: f64,
    ) {
        let plan = &prepared.plan;
        let mut bodies: Vec<(String, WorldPolygon, f64)> = Vec::with_capacity(sims.len());
        for (i, (sim, robot)) in sims.iter().zip(&plan.robots).enumerate() {
            let after = robot.path.pose_at(sim.vehicle.s);
            let moved = footprint_displacement(footprints[i], &before[i], &after);
            bodies.push((
                self.ids[i].clone(),
                placed(footprints[i], &before[i]),
                moved,
            ));
        }
        for obstacle in &prepared.fleet.moving_obstacles {
            let (s0, s1) = (
                obstacle.profile.state_at(t0).s,
                obstacle.profile.state_at(t1).s,
            );
            let (p0, p1) = (obstacle.body.pose_at(s0), obstacle.body.pose_at(s1));
            let moved = footprint_displacement(&obstacle.body.footprint, &p0, &p1);
            bodies.push((
                obstacle.body.id.clone(),
                placed(&obstacle.body.footprint, &p0),
                moved,
            ));
        }
        let bounds: Vec<[f64; 4]> = bodies.iter().map(|b| b.1.bounds()).collect();
        for a in 0..sims.len() {
            for b in a + 1..bodies.len() {
                let allowance = bodies[a].2 + bodies[b].2;
                let (ba, bb) = (bounds[a], bounds[b]);
                let apart = ba[0] > bb[2] + allowance
                    || bb[0] > ba[2] + allowance
                    || ba[1] > bb[3] + allowance
                    || bb[1] > ba[3] + allowance;
                if apart {
                    continue;
                }
                let gap = separation(&bodies[a].1, &bodies[b].1);
                let first = !self
                    .contacts
                    .iter()
                    .chain(&self.unavoidable)
                    .any(|c| c.a == bodies[a].0 && c.b == bodies[b].0);
                if gap <= allowance && first {
                    self.contacts.push(Contact {
                        a: bodies[a].0.clone(),
                        b: bodies[b].0.clone(),
                        t: t0,
                        separation: gap,
                    });
                }
            }
        }
    }

    /// Moves this tick's new contacts with moving obstacles to the unavoidable ones when the
    /// robot stands inside an obstacle gate's zone and a fault hit it after its command
    /// committed to that zone (could no longer stop before the line).
    fn excuse_obstacle_contacts(&mut self, prepared: &Prepared, sims: &[Sim], faults: &[Fault]) {
        let obstacles: Vec<&str> = prepared
            .fleet
            .moving_obstacles
            .iter()
            .map(|o| o.body.id.as_str())
            .collect();
        let mut k = self.checked;
        while k < self.contacts.len() {
            let c = &self.contacts[k];
            let robot = self.ids.iter().position(|id| *id == c.a);
            let unavoidable = obstacles.contains(&c.b.as_str())
                && robot.is_some_and(|i| {
                    let s = sims[i].vehicle.s;
                    let inside = prepared.plan.gates.iter().any(|g| {
                        g.robot == i
                            && matches!(g.release, Release::Obstacle { .. })
                            && g.stop_s <= s + ARRIVED
                            && s <= g.clear_s
                    });
                    // ... and a fault hit it after its command committed to that zone (a
                    // vehicle that stalls once it can no longer stop short ends up inside).
                    let committed = self.committed_to_obstacle_zone[i].unwrap_or(f64::INFINITY);
                    inside && faults.iter().any(|f| hits(f, i, committed, c.t))
                });
            if unavoidable {
                let c = self.contacts.remove(k);
                self.unavoidable.push(c);
            } else {
                k += 1;
            }
        }
        self.checked = self.contacts.len();
    }

    fn arrivals(&mut self, sims: &[Sim], t: f64) {
        for (arrival, sim) in self.arrivals.iter_mut().zip(sims) {
            if arrival.is_none()
                && sim.vehicle.s >= sim.length - ARRIVED
                && sim.vehicle.v <= ARRIVED
                && sim
                    .last
                    .is_some_and(|sp| sp.s >= sim.length - 1e-9 && sp.v == 0.0)
            {
                *arrival = Some(t);
            }
        }
    }

    /// The outcome; robots that did not arrive are excused only if they are commanded to wait,
    /// directly or through others, at a stop line whose earlier robot stopped reporting short
    /// of the zone's end.
    fn finish(
        self,
        prepared: &Prepared,
        sims: &[Sim],
        faults: &[Fault],
        _fleet: &Fleet,
        holds: Vec<u32>,
        ended: f64,
    ) -> Outcome {
        let n = sims.len();
        let mut excused: Vec<bool> = (0..n)
            .map(|i| {
                faults
                    .iter()
                    .any(|f| matches!(*f, Fault::Drop { robot, .. } if robot == i))
            })
            .collect();
        loop {
            let mut changed = false;
            for gate in &prepared.plan.gates {
                let Release::Robot { robot, past_s } = gate.release else {
                    continue;
                };
                let i = gate.robot;
                // The earlier robot is known only as far as it last reported.
                let commanded = sims[i].last.map_or(0.0, |sp| sp.s);
                let waits = commanded <= gate.stop_s + 1e-9
                    && excused[robot]
                    && self.reported[robot] < past_s;
                if waits && !excused[i] && self.arrivals[i].is_none() {
                    excused[i] = true;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        let stranded = (0..n)
            .filter(|&i| self.arrivals[i].is_none() && !excused[i])
            .map(|i| self.ids[i].clone())
            .collect();
        Outcome {
            arrivals: self.arrivals,
            contacts: self.contacts,
            unavoidable: self.unavoidable,
            breaches: self.breaches,
            stranded,
            holds,
            ended,
            worst_overshoot: self.worst_overshoot,
            release_latency_ticks: self.release_latency,
        }
    }
}

/// A small deterministic generator (xorshift), so every randomized run is reproducible from
/// its seed.
#[derive(Debug, Clone)]
pub struct FaultRng(u64);

impl FaultRng {
    /// A generator from `seed` (any value).
    pub fn new(seed: u64) -> FaultRng {
        FaultRng(seed | 1)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in 0..n (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.uniform() * n as f64) as usize).min(n.saturating_sub(1))
    }
}

/// Random faults for a run of `prepared`: up to three stalls of random robots at random
/// times for 0.2 to 8.2 s, sometimes a slow robot (30 to 90 % of `v_max`), a robot that stops
/// reporting, an operator pause of 0.5 to 4.5 s.
pub fn random_faults(rng: &mut FaultRng, prepared: &Prepared) -> Vec<Fault> {
    let n = prepared.plan.robots.len();
    let span = prepared.makespan;
    let mut faults = Vec::new();
    for _ in 0..rng.below(4) {
        faults.push(Fault::Stall {
            robot: rng.below(n),
            at: rng.uniform() * span,
            seconds: 0.2 + 8.0 * rng.uniform(),
        });
    }
    if rng.uniform() < 0.3 {
        faults.push(Fault::Slow {
            robot: rng.below(n),
            factor: 0.3 + 0.6 * rng.uniform(),
        });
    }
    if rng.uniform() < 0.15 {
        faults.push(Fault::Drop {
            robot: rng.below(n),
            at: rng.uniform() * span,
        });
    }
    if rng.uniform() < 0.2 {
        faults.push(Fault::Pause {
            at: rng.uniform() * span,
            seconds: 0.5 + 4.0 * rng.uniform(),
        });
    }
    faults
}

/// Run `k` of a randomized series from `seed0`: a scenario of `plans` and random faults drawn
/// from the run's own seed, run and judged. Returns the scenario, the faults and the outcome.
pub fn randomized_run(plans: &[Prepared], seed0: u64, k: u64) -> (&Prepared, Vec<Fault>, Outcome) {
    let seed = seed0.wrapping_add(k).wrapping_mul(0x2545_F491_4F6C_DD1D) | 1;
    let mut rng = FaultRng::new(seed);
    let p = &plans[rng.below(plans.len())];
    let faults = random_faults(&mut rng, p);
    let mut config = RunConfig {
        faults: faults.clone(),
        ..RunConfig::default()
    };
    config.model.seed = seed;
    let outcome = run(p, &config);
    (p, faults, outcome)
}

impl Outcome {
    /// What the judges found, for a failure message.
    pub fn findings(&self) -> String {
        format!(
            "contacts {:?}, breaches {:?}, stranded {:?}",
            self.contacts,
            &self.breaches[..self.breaches.len().min(3)],
            self.stranded
        )
    }
}
