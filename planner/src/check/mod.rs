//! An independent validator of schedule documents (`kinofleet-planner check`).
//!
//! It shares no code with the zone, segment, timing or MILP modules: its job is to catch their
//! bugs. It checks the document against `shared/FORMATS.md` (ids, lengths, phase rules, limits,
//! continuity, arrival, makespan) and then samples time at a fixed step (1 ms by default),
//! placing every robot and moving obstacle from its own phases and testing every pair of
//! footprints for positive-area overlap with parry (broad phase by bounding boxes). A pair
//! whose bounding circles are apart is not tested again until its reference points could
//! have closed the gap at their top speeds, which gives the same verdict as testing every
//! sample.
//! Static obstacles are covered by scenario validation: paths are fixed, and every path is
//! swept against every static obstacle exactly when the scenario loads.

use kinofleet_shared::Fleet;
use kinofleet_shared::document::{SCHEDULE_FORMAT, ScheduleDoc};
use kinofleet_shared::geometry::{Footprint, Placement};
use kinofleet_shared::profile::{Profile, ProfileError};
use std::collections::{BTreeMap, HashMap};
use std::fmt;

pub mod trace;

/// Default time step of the overlap sweep, seconds.
pub const DEFAULT_TIME_STEP: f64 = 1e-3;
/// Tolerance on stated makespan and path lengths.
const DOC_TOLERANCE: f64 = 1e-6;
/// Most overlap episodes reported.
const MAX_EPISODES: usize = 20;

/// One way a schedule breaks `shared/FORMATS.md`.
#[derive(Debug, Clone, PartialEq)]
pub enum Violation {
    /// Wrong `format`.
    Format(String),
    /// The schedule names another scenario.
    ScenarioName {
        /// Name in the schedule.
        schedule: String,
        /// Name in the scenario.
        scenario: String,
    },
    /// A scenario robot has no entry.
    MissingRobot(String),
    /// An entry names no scenario robot, or a robot twice.
    UnknownOrDuplicateRobot(String),
    /// `length` differs from the path's length.
    Length {
        /// Robot id.
        id: String,
        /// Path length.
        expected: f64,
        /// Stated length.
        got: f64,
    },
    /// The phases break a rule (continuity, limits, arrival, ...).
    Phases {
        /// Robot id.
        id: String,
        /// The broken rule.
        error: ProfileError,
    },
    /// `makespan` is not the largest arrival time.
    Makespan {
        /// Stated value.
        stated: f64,
        /// Largest arrival.
        actual: f64,
    },
    /// `lower_bound` exceeds `makespan`.
    LowerBound {
        /// Stated bound.
        lower_bound: f64,
        /// Makespan.
        makespan: f64,
    },
    /// Two footprints overlap with positive area.
    Overlap {
        /// First body.
        a: String,
        /// Second body.
        b: String,
        /// First sampled time of the overlap, s.
        from: f64,
        /// Last sampled time of the overlap, s.
        until: f64,
        /// Largest penetration depth seen, m.
        depth: f64,
        /// Arc lengths of both at the deepest sample.
        at: (f64, f64),
    },
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Violation::Format(found) => {
                write!(f, "`format` must be {SCHEDULE_FORMAT:?}, got {found:?}")
            }
            Violation::ScenarioName { schedule, scenario } => {
                write!(f, "schedule is for scenario {schedule:?}, not {scenario:?}")
            }
            Violation::MissingRobot(id) => write!(f, "robot {id:?} has no entry in `robots`"),
            Violation::UnknownOrDuplicateRobot(id) => {
                write!(f, "`robots` entry {id:?} is unknown or repeated")
            }
            Violation::Length { id, expected, got } => {
                write!(
                    f,
                    "robot {id:?}: `length` is {got} but its path is {expected} m long"
                )
            }
            Violation::Phases { id, error } => write!(f, "robot {id:?}: {error}"),
            Violation::Makespan { stated, actual } => {
                write!(
                    f,
                    "`makespan` is {stated} but the last robot arrives at {actual}"
                )
            }
            Violation::LowerBound {
                lower_bound,
                makespan,
            } => {
                write!(
                    f,
                    "`lower_bound` {lower_bound} exceeds `makespan` {makespan}"
                )
            }
            Violation::Overlap {
                a,
                b,
                from,
                until,
                depth,
                at,
            } => write!(
                f,
                "{a} and {b} overlap from t = {from:.3} s to t = {until:.3} s, up to {depth:.4} m deep (at s = {:.3} m and s = {:.3} m)",
                at.0, at.1
            ),
        }
    }
}

/// What `check` found.
#[derive(Debug, Clone)]
pub struct CheckReport {
    /// Every violation found (overlaps: at most 20 episodes).
    pub violations: Vec<Violation>,
    /// Time steps sampled.
    pub steps: usize,
    /// End of the sampled interval, s.
    pub until: f64,
}

impl CheckReport {
    /// Whether the schedule is valid.
    pub fn is_valid(&self) -> bool {
        self.violations.is_empty()
    }

    /// The first `n` violations, for an error message.
    pub fn first_violations(&self, n: usize) -> String {
        let first: Vec<String> = self
            .violations
            .iter()
            .take(n)
            .map(ToString::to_string)
            .collect();
        first.join("; ")
    }
}

struct Mover<'a> {
    name: String,
    is_robot: bool,
    footprint: &'a Footprint,
    motion: Motion<'a>,
}

/// How a mover moves: by planned phases along its path, or as recorded by its endpoint.
enum Motion<'a> {
    Planned {
        path: &'a kinofleet_shared::path::Path,
        profile: Profile,
    },
    Recorded(&'a [kinofleet_shared::document::TraceSample]),
}

impl Motion<'_> {
    /// Pose at time `t` and a label for reports (arc length, or recorded speed).
    fn place(&self, t: f64) -> (kinofleet_shared::path::Pose, f64) {
        match self {
            Motion::Planned { path, profile } => {
                let s = profile.state_at(t).s;
                (path.pose_at(s), s)
            }
            Motion::Recorded(samples) => trace::interpolate(samples, t),
        }
    }

    /// A bound on the speed of the body's reference point.
    fn max_speed(&self) -> f64 {
        match self {
            Motion::Planned { profile, .. } => {
                let phases = profile.phases();
                phases
                    .iter()
                    .zip(phases.iter().skip(1))
                    .map(|(p, next)| (p.v + p.a * (next.t - p.t)).abs())
                    .chain(phases.iter().map(|p| p.v.abs()))
                    .fold(0.0, f64::max)
            }
            Motion::Recorded(samples) => samples
                .windows(2)
                .map(|w| {
                    let d = (w[1].pose[0] - w[0].pose[0]).hypot(w[1].pose[1] - w[0].pose[1]);
                    let dt = w[1].t - w[0].t;
                    if dt > 0.0 {
                        d / dt
                    } else if d > 0.0 {
                        f64::INFINITY
                    } else {
                        0.0
                    }
                })
                .fold(0.0, f64::max),
        }
    }

    fn ends(&self) -> f64 {
        match self {
            Motion::Planned { profile, .. } => profile.arrival_time(),
            Motion::Recorded(samples) => samples.last().map_or(0.0, |s| s.t),
        }
    }
}

/// Checks `doc` against `fleet`, sampling overlaps every `time_step` seconds.
pub fn check(fleet: &Fleet, doc: &ScheduleDoc, time_step: f64) -> CheckReport {
    check_from(fleet, doc, time_step, 0.0)
}

/// Like [`check`], sampling overlaps only from time `from` on (every document rule is still
/// checked in full). When to use: a replanned schedule whose past was checked before.
pub fn check_from(fleet: &Fleet, doc: &ScheduleDoc, time_step: f64, from: f64) -> CheckReport {
    let mut violations = Vec::new();
    if doc.format != SCHEDULE_FORMAT {
        violations.push(Violation::Format(doc.format.clone()));
    }
    if doc.scenario != fleet.name {
        violations.push(Violation::ScenarioName {
            schedule: doc.scenario.clone(),
            scenario: fleet.name.clone(),
        });
    }
    let mut entries: HashMap<&str, &kinofleet_shared::document::RobotScheduleDoc> = HashMap::new();
    for entry in &doc.robots {
        let known = fleet.robots.iter().any(|r| r.body.id == entry.id);
        if !known || entries.insert(entry.id.as_str(), entry).is_some() {
            violations.push(Violation::UnknownOrDuplicateRobot(entry.id.clone()));
        }
    }
    let mut movers = Vec::new();
    let mut latest_arrival: f64 = 0.0;
    let mut all_profiles_valid = true;
    for robot in &fleet.robots {
        let id = &robot.body.id;
        let Some(entry) = entries.get(id.as_str()) else {
            violations.push(Violation::MissingRobot(id.clone()));
            all_profiles_valid = false;
            continue;
        };
        let length = robot.body.path.length();
        if (entry.length - length).abs() > DOC_TOLERANCE * (1.0 + length) {
            violations.push(Violation::Length {
                id: id.clone(),
                expected: length,
                got: entry.length,
            });
        }
        match Profile::starting_at_speed(
            entry.phases.clone(),
            length,
            Some(&robot.dynamics.limits),
            robot.start_speed,
        ) {
            Ok(profile) => {
                latest_arrival = latest_arrival.max(profile.arrival_time());
                movers.push(Mover {
                    name: format!("robot {id:?}"),
                    is_robot: true,
                    footprint: &robot.body.footprint,
                    motion: Motion::Planned {
                        path: &robot.body.path,
                        profile,
                    },
                });
            }
            Err(error) => {
                all_profiles_valid = false;
                violations.push(Violation::Phases {
                    id: id.clone(),
                    error,
                });
            }
        }
    }
    if all_profiles_valid
        && (doc.makespan - latest_arrival).abs() > DOC_TOLERANCE * (1.0 + latest_arrival)
    {
        violations.push(Violation::Makespan {
            stated: doc.makespan,
            actual: latest_arrival,
        });
    }
    if let Some(lb) = doc.lower_bound
        && lb > doc.makespan + DOC_TOLERANCE
    {
        violations.push(Violation::LowerBound {
            lower_bound: lb,
            makespan: doc.makespan,
        });
    }
    push_moving_obstacles(fleet, &mut movers);
    let (overlaps, steps, until) = sweep(&movers, time_step, from);
    violations.extend(overlaps);
    CheckReport {
        violations,
        steps,
        until,
    }
}

fn push_moving_obstacles<'a>(fleet: &'a Fleet, movers: &mut Vec<Mover<'a>>) {
    for o in &fleet.moving_obstacles {
        movers.push(Mover {
            name: format!("moving obstacle {:?}", o.body.id),
            is_robot: false,
            footprint: &o.body.footprint,
            motion: Motion::Planned {
                path: &o.body.path,
                profile: o.profile.clone(),
            },
        });
    }
}

/// A mover placed at one sample: placement, world bounding box, report label, position.
type Placed = (Placement, [f64; 4], f64, [f64; 2]);

/// Samples `[from, end]` every `time_step` until the last mover stops and returns the overlap
/// episodes of every pair with a robot (at most [`MAX_EPISODES`], by start, then pair), the
/// number of steps and the end of the sampled interval. The pairs are shared out between the
/// cores; the report does not depend on how many there are.
///
/// A pair is only tested where it can touch: while their bounding circles (radius around
/// each reference point) are `gap` apart, the pair cannot meet for `gap / (v_a + v_b)` (the
/// speed bounds of their reference points), so samples in that window are skipped; the
/// result is the same as testing every sample. Each pair waits in the calendar bucket of the
/// first sample it must be tested at, so a sample costs the pairs due then, not every pair.
fn sweep(movers: &[Mover<'_>], time_step: f64, from: f64) -> (Vec<Violation>, usize, f64) {
    let until = movers.iter().map(|m| m.motion.ends()).fold(0.0, f64::max);
    let from = from.clamp(0.0, until);
    let steps = ((until - from) / time_step).ceil() as usize + 1;
    let calendar = Calendar {
        from,
        until,
        time_step,
        steps,
    };
    let n = movers.len();
    // Obstacles' fixed motions are the scenario's business, not the schedule's.
    let pairs: Vec<(usize, usize)> = (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .filter(|&(i, j)| movers[i].is_robot || movers[j].is_robot)
        .collect();
    // Pairs are independent: each core sweeps every `cores`-th of them.
    let cores = crate::parallel::cores().min(pairs.len()).max(1);
    let shares: Vec<Vec<(usize, usize)>> = (0..cores)
        .map(|c| pairs.iter().copied().skip(c).step_by(cores).collect())
        .collect();
    let found = crate::parallel::map_on_threads(&shares, cores, 2, |share| {
        sweep_pairs(movers, &calendar, share)
    });
    let mut episodes: Vec<Violation> = found.into_iter().flatten().collect();
    // By start, then by the pair: the same report whatever the cores.
    episodes.sort_by(|x, y| match (x, y) {
        (
            Violation::Overlap {
                from: f1,
                a: a1,
                b: b1,
                ..
            },
            Violation::Overlap {
                from: f2,
                a: a2,
                b: b2,
                ..
            },
        ) => f1.total_cmp(f2).then_with(|| (a1, b1).cmp(&(a2, b2))),
        _ => std::cmp::Ordering::Equal,
    });
    episodes.truncate(MAX_EPISODES);
    (episodes, steps, until)
}

/// The overlap episodes of `pairs` over the samples of `calendar` (see [`sweep`]).
fn sweep_pairs(
    movers: &[Mover<'_>],
    calendar: &Calendar,
    pairs: &[(usize, usize)],
) -> Vec<Violation> {
    let n = movers.len();
    let steps = calendar.steps;
    let speeds: Vec<f64> = movers.iter().map(|m| m.motion.max_speed()).collect();
    // Open overlap episodes by pair (ordered: the report is the same on every run).
    let mut open: BTreeMap<(usize, usize), Violation> = BTreeMap::new();
    let mut due: Vec<Vec<(usize, usize)>> = vec![Vec::new(); steps];
    due[0] = pairs.to_vec();
    let mut episodes = Vec::new();
    // Each mover's placement at the sample it was last placed at: a sample places only the
    // movers of the pairs due then.
    let mut placed: Vec<Option<(usize, Placed)>> = vec![None; n];
    for step in 0..steps {
        let t = calendar.time(step);
        for (i, j) in std::mem::take(&mut due[step]) {
            let mut place = |k: usize| match placed[k] {
                Some((at, p)) if at == step => p,
                _ => {
                    let (pose, s) = movers[k].motion.place(t);
                    let aabb = movers[k].footprint.world_aabb(&pose);
                    let p = (Placement::at(&pose), aabb, s, [pose.x, pose.y]);
                    placed[k] = Some((step, p));
                    p
                }
            };
            let (pa, ba, sa, ca) = place(i);
            let (pb, bb, sb, cb) = place(j);
            let gap = (ca[0] - cb[0]).hypot(ca[1] - cb[1])
                - movers[i].footprint.radius()
                - movers[j].footprint.radius();
            let wake = if gap > 0.0 {
                t + gap / (speeds[i] + speeds[j])
            } else {
                t
            };
            if let Some(next) = calendar.first_step_at(wake, step + 1) {
                due[next].push((i, j));
            }
            let boxes_meet = ba[0] < bb[2] && bb[0] < ba[2] && ba[1] < bb[3] && bb[1] < ba[3];
            let overlapping = gap <= 0.0
                && boxes_meet
                && Footprint::overlaps(movers[i].footprint, &pa, movers[j].footprint, &pb);
            if overlapping {
                let depth =
                    -Footprint::separation(movers[i].footprint, &pa, movers[j].footprint, &pb);
                let entry = open.entry((i, j)).or_insert_with(|| Violation::Overlap {
                    a: movers[i].name.clone(),
                    b: movers[j].name.clone(),
                    from: t,
                    until: t,
                    depth,
                    at: (sa, sb),
                });
                if let Violation::Overlap {
                    until,
                    depth: d,
                    at,
                    ..
                } = entry
                {
                    *until = t;
                    if depth > *d {
                        *d = depth;
                        *at = (sa, sb);
                    }
                }
            } else if let Some(done) = open.remove(&(i, j)) {
                episodes.push(done);
            }
        }
    }
    episodes.extend(open.into_values());
    episodes
}

/// The sample times of a sweep: `from + k time_step`, the last one clamped to `until`.
struct Calendar {
    from: f64,
    until: f64,
    time_step: f64,
    steps: usize,
}

impl Calendar {
    /// The time of sample `step`.
    fn time(&self, step: usize) -> f64 {
        (self.from + step as f64 * self.time_step).min(self.until)
    }

    /// The first sample from `earliest` on whose time is at least `wake`, if any.
    fn first_step_at(&self, wake: f64, earliest: usize) -> Option<usize> {
        if wake.is_nan() || wake > self.until {
            return None;
        }
        // The division's rounding is off by a sample at most; the loops settle it.
        let guess = ((wake - self.from) / self.time_step).ceil().max(0.0) as usize;
        let mut step = guess.clamp(earliest, self.steps);
        while step < self.steps && self.time(step) < wake {
            step += 1;
        }
        while step > earliest && self.time(step - 1) >= wake {
            step -= 1;
        }
        (step < self.steps).then_some(step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every pair with a robot at every sample, no skipping, no broad phase and one thread:
    /// the overlap episodes as `(a, b, from, until)`, by start, then pair.
    fn every_sample(movers: &[Mover<'_>], calendar: &Calendar) -> Vec<(String, String, f64, f64)> {
        let mut open: BTreeMap<(usize, usize), (f64, f64)> = BTreeMap::new();
        let mut episodes = Vec::new();
        for step in 0..calendar.steps {
            let t = calendar.time(step);
            let placed: Vec<Placement> = movers
                .iter()
                .map(|m| Placement::at(&m.motion.place(t).0))
                .collect();
            for i in 0..movers.len() {
                for j in i + 1..movers.len() {
                    let (a, b) = (&movers[i], &movers[j]);
                    if !a.is_robot && !b.is_robot {
                        continue;
                    }
                    if Footprint::overlaps(a.footprint, &placed[i], b.footprint, &placed[j]) {
                        open.entry((i, j)).or_insert((t, t)).1 = t;
                    } else if let Some((from, until)) = open.remove(&(i, j)) {
                        episodes.push((i, j, from, until));
                    }
                }
            }
        }
        episodes.extend(open.into_iter().map(|((i, j), (f, u))| (i, j, f, u)));
        let mut named: Vec<(String, String, f64, f64)> = episodes
            .into_iter()
            .map(|(i, j, f, u)| (movers[i].name.clone(), movers[j].name.clone(), f, u))
            .collect();
        named.sort_by(|x, y| {
            x.2.total_cmp(&y.2)
                .then_with(|| (&x.0, &x.1).cmp(&(&y.0, &y.1)))
        });
        named
    }

    /// Robots of bundled bottleneck scenarios released at once at random fractions of their
    /// top speed collide in many episodes; skipping the samples where a pair cannot touch,
    /// through the calendar, finds exactly the episodes of testing every pair at every sample.
    #[test]
    fn skipping_pairs_that_cannot_touch_finds_every_overlap_episode() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenarios");
        let mut rng = crate::test_support::Uniform(0x2545_f491_4f6c_dd1d);
        let mut compared = 0;
        for name in ["cross5", "radial8", "hub12"] {
            let fleet = Fleet::load(dir.join(format!("{name}.json"))).expect("bundled scenario");
            for _ in 0..4 {
                let movers: Vec<Mover<'_>> = fleet
                    .robots
                    .iter()
                    .map(|r| {
                        let limits = kinofleet_shared::dynamics::Limits {
                            v_max: r.dynamics.limits.v_max * rng.next(0.3, 1.0),
                            ..r.dynamics.limits
                        };
                        Mover {
                            name: r.body.id.clone(),
                            is_robot: true,
                            footprint: &r.body.footprint,
                            motion: Motion::Planned {
                                path: &r.body.path,
                                profile: Profile::fastest_alone(r.body.path.length(), &limits),
                            },
                        }
                    })
                    .collect();
                let (found, steps, until) = sweep(&movers, 0.01, 0.0);
                let calendar = Calendar {
                    from: 0.0,
                    until,
                    time_step: 0.01,
                    steps,
                };
                let mut expected = every_sample(&movers, &calendar);
                expected.truncate(MAX_EPISODES);
                let found: Vec<(String, String, f64, f64)> = found
                    .into_iter()
                    .map(|v| match v {
                        Violation::Overlap {
                            a, b, from, until, ..
                        } => (a, b, from, until),
                        other => panic!("{name}: not an overlap: {other}"),
                    })
                    .collect();
                assert_eq!(found, expected, "{name}");
                compared += found.len();
            }
        }
        println!("{compared} episodes compared");
        assert!(compared > 12, "only {compared} episodes compared");
    }
}
