//! Free boundary speeds: a schedule for a fixed crossing order in which a robot may ease off
//! well before a zone, instead of passing every segment boundary at its largest feasible
//! speed as the setpoint model does (`planner/METHOD.md` section 3.1).
//!
//! A motion is described by every robot's speed at every sample of the kinodynamic program
//! (every 0.5 m and every zone end). With the speeds fixed, each pair of neighbouring samples
//! has the window of traversal times of a double integrator between them
//! ([`traversal_times`]: at least the fastest, at most the slowest that does not come to rest,
//! unbounded where there is room to stop); with the order's "leaves before enters" at the zone
//! ends this is a system of difference constraints, whose earliest solution (longest paths)
//! times every sample exactly ([`timed_phases`]). Each pair is then synthesised
//! ([`synthesize`]: closed-form candidates, re-integrated and checked) and the pairs are
//! joined into each robot's profile.
//!
//! The speeds come from sequential linear programming ([`improve`]): the kinodynamic program
//! with the order fixed, its squared speeds held within a trust region of the current
//! motion's, where its `T_min` tangents and a linearised slowest traversal are close to the
//! truth ([`kinodynamic::improving_motion`]); each step's speeds are timed exactly and kept
//! only if the makespan drops. The first step keeps the speeds of the starting schedule, so
//! the result is never longer than it.
//!
//! When to use: after the order is chosen, to shorten a schedule where the setpoint model
//! makes a yielding robot brake late (`plan --free-speeds`). The result is a candidate: its
//! caller checks it with the independent validator and keeps the setpoint schedule unless this
//! one is valid and shorter. It does not change the order, so it cannot close a gap that lies
//! in the order or in the lower bound.

use super::kinodynamic::{self, KinodynamicConfig, Sample};
use super::longest_path::WorkList;
use super::lp::SolveSettings;
use crate::timing::{SynthesisError, TimingError, synthesize, traversal_times};
use crate::zones::{Other, Zone};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::Phase;
use kinofleet_shared::dynamics::Limits;
use kinofleet_shared::profile::Profile;
use std::time::Instant;

/// Why no free-speed schedule came out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FreeSpeedError {
    /// The kinodynamic program failed.
    #[error("kinodynamic program: {0}")]
    Program(#[from] kinodynamic::KinodynamicError),
    /// The program gave no motion (no round was solved).
    #[error("the kinodynamic program gave no motion")]
    NoMotion,
    /// A pair of samples admits no motion with the program's speeds.
    #[error("robot {robot:?} at {s:.3} m: {error}")]
    Window {
        /// Robot id.
        robot: String,
        /// Arc length of the pair's first sample, m.
        s: f64,
        /// Why.
        error: TimingError,
    },
    /// The traversal windows and the order admit no timing (a positive cycle).
    #[error("the order admits no timing with these speeds")]
    NoTiming,
    /// The joined phases are not a valid profile.
    #[error("robot {robot:?}: {error}")]
    Profile {
        /// Robot id.
        robot: String,
        /// Why.
        error: kinofleet_shared::profile::ProfileError,
    },
    /// A pair's motion could not be synthesised.
    #[error("robot {robot:?} at {s:.3} m: {error}")]
    Synthesis {
        /// Robot id.
        robot: String,
        /// Arc length of the pair's first sample, m.
        s: f64,
        /// Why.
        error: SynthesisError,
    },
}

/// The result of [`improve`].
#[derive(Debug, Clone, PartialEq)]
pub struct FreeSpeedSchedule {
    /// Each robot's phases (fleet order), closed by its arrival at rest.
    pub phases: Vec<Vec<Phase>>,
    /// Its makespan, s.
    pub makespan: f64,
}

/// How [`improve`] went.
#[derive(Debug, Clone, PartialEq)]
pub struct Improvement {
    /// The shortest schedule found, if shorter than the start by more than [`MIN_GAIN`].
    pub best: Option<FreeSpeedSchedule>,
    /// Steps solved.
    pub steps: usize,
    /// Steps whose schedule was shorter and taken.
    pub taken: usize,
    /// Why the last step that failed did (its program, timing or joining).
    pub failed: Option<String>,
}

/// A step must shorten the makespan by more than this to be taken, s.
pub const MIN_GAIN: f64 = 1e-6;

/// The first trust region of [`improve`], as a share of `v_max^2`.
const INITIAL_TRUST: f64 = 0.1;

/// How much a trust region grows after a step that was taken; it shrinks by the square of
/// this after one that was not.
const TRUST_GROWTH: f64 = 1.5;

/// The shortest free-speed schedule for the crossing order `given` (per zone: `true` if the
/// zone's robot passes first) found in `steps` steps of sequential linear programming from
/// `start`, a valid schedule keeping that order, before `deadline`.
///
/// Each step solves [`kinodynamic::improving_motion`] within the trust region, times its
/// speeds exactly ([`timed_phases`]) and takes the result if it is a valid profile for every
/// robot and shorter; the region then grows, else it shrinks. The first step keeps `start`'s
/// speeds (an empty region) and only re-times it.
pub fn improve(
    fleet: &Fleet,
    zones: &[Zone],
    start: &[Profile],
    given: &[bool],
    config: &KinodynamicConfig,
    steps: usize,
    deadline: Instant,
) -> Improvement {
    let makespan_of = |p: &[Profile]| p.iter().map(Profile::arrival_time).fold(0.0, f64::max);
    let mut current = start.to_vec();
    let mut out = Improvement {
        best: None,
        steps: 0,
        taken: 0,
        failed: None,
    };
    let mut trust = 0.0;
    while out.steps < steps && Instant::now() < deadline {
        let settings = KinodynamicConfig {
            solve: SolveSettings {
                time_limit: deadline.saturating_duration_since(Instant::now()),
                ..config.solve.clone()
            },
            ..config.clone()
        };
        out.steps += 1;
        // A step whose program fails (its local model can be infeasible where the motion
        // touches a limit) or whose speeds do not time or join is a step without gain: the
        // current motion stands.
        let candidate =
            kinodynamic::improving_motion(fleet, zones, &current, given, trust, &settings)
                .map_err(FreeSpeedError::from)
                .and_then(|motion| timed_phases(fleet, zones, &motion, given))
                .and_then(|phases| Ok((profiles_of(fleet, &phases)?, phases)));
        let shorter = match candidate {
            Ok(c) => Some(c),
            Err(e) => {
                out.failed = Some(e.to_string());
                None
            }
        }
        .filter(|(profiles, _)| makespan_of(profiles) < makespan_of(&current) - MIN_GAIN);
        trust = match shorter {
            Some((profiles, phases)) => {
                out.best = Some(FreeSpeedSchedule {
                    makespan: makespan_of(&profiles),
                    phases,
                });
                out.taken += 1;
                current = profiles;
                if trust == 0.0 {
                    INITIAL_TRUST
                } else {
                    trust * TRUST_GROWTH
                }
            }
            None if trust == 0.0 => INITIAL_TRUST,
            None => trust / TRUST_GROWTH / TRUST_GROWTH,
        };
    }
    out
}

/// Each robot's phases as a validated profile.
fn profiles_of(fleet: &Fleet, phases: &[Vec<Phase>]) -> Result<Vec<Profile>, FreeSpeedError> {
    fleet
        .robots
        .iter()
        .zip(phases)
        .map(|(robot, phases)| {
            robot
                .profile(phases.clone())
                .map_err(|error| FreeSpeedError::Profile {
                    robot: robot.body.id.clone(),
                    error,
                })
        })
        .collect()
}

/// Each robot's phases (fleet order, closed by its arrival at rest) of the fastest schedule
/// keeping `given` at the speeds of `motion` (each robot's samples).
pub fn timed_phases(
    fleet: &Fleet,
    zones: &[Zone],
    motion: &[Vec<Sample>],
    given: &[bool],
) -> Result<Vec<Vec<Phase>>, FreeSpeedError> {
    if motion.len() != fleet.robots.len() {
        return Err(FreeSpeedError::NoMotion);
    }
    let speeds: Vec<Vec<Sample>> = motion
        .iter()
        .zip(&fleet.robots)
        .map(|(samples, robot)| consistent_speeds(samples, &robot.dynamics.limits))
        .collect();
    let graph = TimingGraph::new(fleet, zones, &speeds, given)?;
    let times = graph.earliest().ok_or(FreeSpeedError::NoTiming)?;
    speeds
        .iter()
        .enumerate()
        .map(|(i, samples)| robot_phases(fleet, i, samples, &times[graph.first[i]..]))
        .collect()
}

/// `samples` with speeds lowered where needed so that each neighbour is reachable within the
/// limits (a forward pass for acceleration, a backward one for braking; lowering a speed never
/// breaks the pass before it), the start and goal speeds kept.
fn consistent_speeds(samples: &[Sample], l: &Limits) -> Vec<Sample> {
    let mut out = samples.to_vec();
    let n = out.len();
    for s in out.iter_mut() {
        s.v = s.v.clamp(0.0, l.v_max);
    }
    for k in 1..n {
        let ds = out[k].s - out[k - 1].s;
        let reach = (out[k - 1].v.powi(2) + 2.0 * l.a_max * ds).sqrt();
        out[k].v = out[k].v.min(reach);
    }
    for k in (0..n.saturating_sub(1)).rev() {
        let ds = out[k + 1].s - out[k].s;
        let reach = (out[k + 1].v.powi(2) + 2.0 * l.d_max * ds).sqrt();
        out[k].v = out[k].v.min(reach);
    }
    out
}

/// `t[to] >= t[from] + weight`.
#[derive(Debug, Clone, Copy)]
struct Edge {
    to: usize,
    weight: f64,
}

/// The difference constraints on the sample times: node 0 is the origin (time 0), then each
/// robot's samples in turn.
struct TimingGraph {
    /// Node of each robot's first sample.
    first: Vec<usize>,
    nodes: usize,
    /// Edges leaving each node.
    out: Vec<Vec<Edge>>,
}

impl TimingGraph {
    /// Traversal windows between neighbouring samples, departures at time 0, and the order's
    /// constraints at the zone ends.
    fn new(
        fleet: &Fleet,
        zones: &[Zone],
        speeds: &[Vec<Sample>],
        given: &[bool],
    ) -> Result<TimingGraph, FreeSpeedError> {
        let mut first = Vec::with_capacity(speeds.len());
        let mut nodes = 1;
        for samples in speeds {
            first.push(nodes);
            nodes += samples.len();
        }
        let mut graph = TimingGraph {
            first,
            nodes,
            out: vec![Vec::new(); nodes],
        };
        for (i, samples) in speeds.iter().enumerate() {
            graph.add_robot(fleet, i, samples)?;
        }
        for (z, first_passes) in zones.iter().zip(given) {
            graph.add_zone(fleet, speeds, z, *first_passes);
        }
        Ok(graph)
    }

    fn add(&mut self, from: usize, to: usize, weight: f64) {
        self.out[from].push(Edge { to, weight });
    }

    /// Robot `i` leaves at time 0 and crosses each pair within its traversal window.
    fn add_robot(
        &mut self,
        fleet: &Fleet,
        i: usize,
        samples: &[Sample],
    ) -> Result<(), FreeSpeedError> {
        let robot = &fleet.robots[i];
        let start = self.first[i];
        self.add(0, start, 0.0);
        self.add(start, 0, 0.0);
        for (k, pair) in samples.windows(2).enumerate() {
            let window = traversal_times(
                pair[1].s - pair[0].s,
                pair[0].v,
                pair[1].v,
                &robot.dynamics.limits,
            )
            .map_err(|error| FreeSpeedError::Window {
                robot: robot.body.id.clone(),
                s: pair[0].s,
                error,
            })?;
            let (u, v) = (start + k, start + k + 1);
            self.add(u, v, window.min);
            let max = window.max.as_f64();
            if max.is_finite() {
                self.add(v, u, -max);
            }
        }
        Ok(())
    }

    /// The node of robot `i`'s sample at arc length `s` (a sample by construction).
    fn node_at(&self, speeds: &[Vec<Sample>], i: usize, s: f64) -> usize {
        let k = speeds[i]
            .partition_point(|x| x.s < s - 1e-6)
            .min(speeds[i].len() - 1);
        self.first[i] + k
    }

    /// Zone `z` passed by its robot first (`first_passes`) or by the other party first.
    fn add_zone(&mut self, fleet: &Fleet, speeds: &[Vec<Sample>], z: &Zone, first_passes: bool) {
        let robot_in = self.node_at(speeds, z.robot, z.on_robot.start);
        let robot_out = self.node_at(speeds, z.robot, z.on_robot.end);
        match z.other {
            Other::Robot(j) => {
                let other_in = self.node_at(speeds, j, z.on_other.start);
                let other_out = self.node_at(speeds, j, z.on_other.end);
                if first_passes {
                    self.add(robot_out, other_in, 0.0);
                } else {
                    self.add(other_out, robot_in, 0.0);
                }
            }
            Other::Obstacle(o) => {
                let motion = &fleet.moving_obstacles[o].profile;
                if first_passes {
                    // t_out <= enters: 0 >= t_out - enters.
                    let enters = motion.time_reaching(z.on_other.start);
                    self.add(robot_out, 0, -enters);
                } else {
                    self.add(0, robot_in, motion.time_leaving(z.on_other.end));
                }
            }
        }
    }

    /// The earliest time of every node (longest paths from the origin, a work list), `None`
    /// on a positive cycle or if the origin is pushed off time 0.
    fn earliest(&self) -> Option<Vec<f64>> {
        let mut times = vec![0.0; self.nodes];
        let leaving = |u: usize| self.out[u].iter().map(|e| (e.to, e.weight));
        WorkList::default()
            .propagate(leaving, 0..self.nodes, &mut times, f64::INFINITY)
            .then_some(times)
    }
}

/// Robot `i`'s phases through its samples at the times `times` (its own, from its first
/// sample on), each pair synthesised exactly, closed by its arrival at rest.
fn robot_phases(
    fleet: &Fleet,
    i: usize,
    samples: &[Sample],
    times: &[f64],
) -> Result<Vec<Phase>, FreeSpeedError> {
    let robot = &fleet.robots[i];
    let l = &robot.dynamics.limits;
    let mut phases: Vec<Phase> = Vec::new();
    for (k, pair) in samples.windows(2).enumerate() {
        let duration = times[k + 1] - times[k];
        let profile = synthesize(pair[1].s - pair[0].s, pair[0].v, pair[1].v, duration, l)
            .map_err(|error| FreeSpeedError::Synthesis {
                robot: robot.body.id.clone(),
                s: pair[0].s,
                error,
            })?;
        profile.append_to(&mut phases, times[k], pair[0].s);
    }
    let last = samples.len() - 1;
    phases.push(Phase {
        t: times[last],
        s: samples[last].s,
        v: 0.0,
        a: 0.0,
    });
    Ok(phases)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ruckig-style: on random samples, speeds and limits, the passes never raise a speed,
    /// keep the first and last, and leave every neighbour reachable within the limits.
    #[test]
    fn consistent_speeds_never_raise_a_speed_and_leave_every_neighbour_reachable() {
        let mut rng = crate::test_support::Uniform(0x9e37_79b9_7f4a_7c15);
        for case in 0..20_000 {
            let l = Limits {
                v_max: rng.next(0.3, 3.0),
                a_max: rng.next(0.1, 2.0),
                d_max: rng.next(0.1, 2.0),
            };
            let n = 2 + (rng.next(0.0, 10.0) as usize);
            let mut s = 0.0;
            let samples: Vec<Sample> = (0..n)
                .map(|k| {
                    if k > 0 {
                        s += rng.next(0.01, 1.0);
                    }
                    let v = if k == n - 1 {
                        0.0
                    } else {
                        rng.next(0.0, 1.2 * l.v_max)
                    };
                    Sample { s, t: 0.0, v }
                })
                .collect();
            let out = consistent_speeds(&samples, &l);
            for (k, (o, i)) in out.iter().zip(&samples).enumerate() {
                assert!(o.v <= i.v.min(l.v_max) + 1e-12, "case {case} sample {k}");
                assert!(o.v >= 0.0);
            }
            assert_eq!(out[n - 1].v, 0.0);
            for w in out.windows(2) {
                let ds = w[1].s - w[0].s;
                let (e0, e1) = (w[0].v * w[0].v, w[1].v * w[1].v);
                assert!(
                    e1 - e0 <= 2.0 * l.a_max * ds * (1.0 + 1e-9) + 1e-12,
                    "case {case}"
                );
                assert!(
                    e0 - e1 <= 2.0 * l.d_max * ds * (1.0 + 1e-9) + 1e-12,
                    "case {case}"
                );
            }
        }
    }
}
