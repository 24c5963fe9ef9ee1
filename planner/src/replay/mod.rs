//! A replay of a schedule or of a recorded trace as one self-contained HTML page
//! (`kinofleet-planner replay`): the floor with its obstacles, every path and collision zone,
//! and every robot's footprint moving over time, with play/pause, speed, a timeline and a
//! per-robot panel (velocity, the zones it waits for and who holds them, tracking error).
//!
//! The page carries its data inline ([`ReplayDoc`], sampled every [`ReplayConfig::step`]) and
//! its script inline: no network, so it opens from a USB stick on a fleet computer.
//!
//! When to use: [`from_schedule`] on a planned schedule, [`from_trace`] on what the robots
//! actually did (a trace shows the setpoint pose beside the real one), then [`ReplayDoc::html`].

mod holds;
mod sampling;

use crate::zones::{Other, ZoneConfig, ZoneSet, compute_zones};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{ScheduleDoc, TraceDoc};
use kinofleet_shared::profile::Profile;
use sampling::{Commanded, TraceTrack, Track, round};
use serde::Serialize;

/// The `format` of the data embedded in a replay page.
pub const REPLAY_FORMAT: &str = "kinofleet-replay/1";

/// Default time between replay samples, s (the page interpolates between them).
pub const DEFAULT_STEP: f64 = 0.05;

/// Distance from its goal within which a traced robot counts as arrived, m.
const ARRIVED_WITHIN: f64 = 0.05;

/// The page: markup, style and script; the data goes where [`DATA_MARK`] stands.
const PAGE: &str = include_str!("page.html");
/// Placeholder of the embedded data in [`PAGE`].
const DATA_MARK: &str = "/*REPLAY_DATA*/null";

/// Settings of a replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayConfig {
    /// Time between samples, s.
    pub step: f64,
    /// Zones drawn and used to explain waits (computed on footprints grown by
    /// `tracking_margin`, as the plan was).
    pub zones: ZoneConfig,
    /// Tracking-error budget the plan used, m.
    pub tracking_margin: f64,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        ReplayConfig {
            step: DEFAULT_STEP,
            zones: ZoneConfig::default(),
            tracking_margin: 0.0,
        }
    }
}

/// Why a replay cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// The step is not a positive number.
    #[error("the replay step must be a positive number of seconds, got {0}")]
    Step(f64),
    /// The document names another scenario.
    #[error("the {what} is for scenario {found:?}, not {expected:?}")]
    ScenarioName {
        /// "schedule" or "trace".
        what: &'static str,
        /// The scenario's name.
        expected: String,
        /// The document's.
        found: String,
    },
    /// A robot of the scenario has no entry in the schedule.
    #[error("robot {0:?} of the scenario has no entry in the schedule")]
    MissingRobot(String),
    /// A robot of the trace is not in the scenario.
    #[error("robot {0:?} of the trace is not in the scenario")]
    UnknownRobot(String),
    /// A robot's schedule entry is not a usable profile.
    #[error("robot {robot:?}: {reason}")]
    BadProfile {
        /// The robot's id.
        robot: String,
        /// What is wrong.
        reason: String,
    },
    /// The trace holds no sample at all.
    #[error("the trace has no samples")]
    EmptyTrace,
    /// The footprints cannot be grown by the margin.
    #[error("cannot grow the footprints by the tracking margin: {0}")]
    Margin(String),
}

/// Everything a replay page shows, as embedded in it (format [`REPLAY_FORMAT`]).
#[derive(Debug, Clone, Serialize)]
pub struct ReplayDoc {
    /// [`REPLAY_FORMAT`].
    pub format: &'static str,
    /// Headline: scenario, source and makespan.
    pub title: String,
    /// "schedule" or "trace".
    pub source: &'static str,
    /// Time of the first sample, s.
    pub start: f64,
    /// Time between samples, s.
    pub step: f64,
    /// Time of the last sample, s.
    pub end: f64,
    /// Floor box `[x0, y0, x1, y1]`, m.
    pub bounds: [f64; 4],
    /// Static obstacle polygons.
    pub obstacles: Vec<Vec<[f64; 2]>>,
    /// Robots, in scenario order.
    pub robots: Vec<RobotView>,
    /// Moving obstacles, in scenario order.
    pub moving: Vec<MovingView>,
}

/// One robot on the page.
#[derive(Debug, Clone, Serialize)]
pub struct RobotView {
    /// Its id.
    pub id: String,
    /// Footprint vertices in its body frame.
    pub footprint: Vec<[f64; 2]>,
    /// Its scenario path as a polyline.
    pub path: Vec<[f64; 2]>,
    /// Its speed limit, m/s.
    pub v_max: f64,
    /// Where it is (for a trace: where it really was).
    pub track: Track,
    /// Where its setpoints put it (traces of version 3 only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub setpoint: Option<Track>,
    /// Tracking error per sample, m (traces only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<Vec<f64>>,
    /// Time it arrives, s (`None`: it never does within the replay).
    pub finish: Option<f64>,
    /// Every collision zone on its path.
    pub zones: Vec<ZoneView>,
    /// Intervals it stands still short of its goal, with who holds it.
    pub waits: Vec<WaitView>,
}

/// A collision zone as seen from one robot.
#[derive(Debug, Clone, Serialize)]
pub struct ZoneView {
    /// The other party: a robot's or a moving obstacle's id.
    pub other: String,
    /// Interval on this robot's path, m.
    pub s: [f64; 2],
    /// Interval on the other's path, m.
    pub other_s: [f64; 2],
    /// The interval on this robot's path as a polyline.
    pub points: Vec<[f64; 2]>,
}

/// Why a robot stands still.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum WaitKind {
    /// Its schedule waits there (its own clock runs on): for another robot.
    Planned,
    /// A gate holds it beyond its schedule (its setpoints say so): another robot is late.
    Held,
    /// Neither: it stopped on its own (a stall, a fault, a lost robot) and its clock stood
    /// still with it.
    Stopped,
}

/// A wait: the robot stands still short of its goal.
#[derive(Debug, Clone, Serialize)]
pub struct WaitView {
    /// Why.
    pub kind: WaitKind,
    /// Start, s.
    pub from: f64,
    /// End, s.
    pub to: f64,
    /// Where it stands, m along its path.
    pub s: f64,
    /// The zone it waits before (index in its `zones`), if any.
    pub zone: Option<usize>,
    /// Who holds it there: the other party of that zone (`holds` says how it is found).
    pub by: Option<String>,
}

/// A moving obstacle on the page.
#[derive(Debug, Clone, Serialize)]
pub struct MovingView {
    /// Its id.
    pub id: String,
    /// Footprint vertices in its body frame.
    pub footprint: Vec<[f64; 2]>,
    /// Its path as a polyline.
    pub path: Vec<[f64; 2]>,
    /// Where it is.
    pub track: Track,
}

impl ReplayDoc {
    /// The self-contained HTML page.
    pub fn html(&self) -> String {
        // Inside a script element `</script` or `<!--` would end or confuse it; in JSON a `<`
        // only occurs inside strings, where `\u003c` means the same.
        let data = serde_json::to_string(self)
            .unwrap_or_else(|_| "null".to_string())
            .replace('<', "\\u003c");
        PAGE.replacen(DATA_MARK, &data, 1)
    }
}

/// A replay of `schedule`, planned for `fleet`.
pub fn from_schedule(
    fleet: &Fleet,
    schedule: &ScheduleDoc,
    config: &ReplayConfig,
) -> Result<ReplayDoc, ReplayError> {
    check_step(config.step)?;
    check_name("schedule", fleet, &schedule.scenario)?;
    let mut profiles = Vec::with_capacity(fleet.robots.len());
    for robot in &fleet.robots {
        let id = &robot.body.id;
        let entry = schedule
            .entry(id)
            .ok_or_else(|| ReplayError::MissingRobot(id.clone()))?;
        let profile = Profile::new(
            entry.phases.clone(),
            robot.body.path.length(),
            Some(&robot.dynamics.limits),
        )
        .map_err(|e| ReplayError::BadProfile {
            robot: id.clone(),
            reason: e.to_string(),
        })?;
        profiles.push(profile);
    }
    let end = schedule.makespan.max(config.step);
    let times = sampling::times(0.0, end, config.step);
    let tracks: Vec<Track> = fleet
        .robots
        .iter()
        .zip(&profiles)
        .map(|(r, p)| Track::of_profile(&r.body, p, &times))
        .collect();
    let finishes: Vec<Option<f64>> = profiles
        .iter()
        .zip(&fleet.robots)
        .map(|(p, r)| Some(p.time_reaching(r.body.path.length())))
        .collect();
    let zones = compute_zones(&grown(fleet, config)?, &config.zones);
    let title = format!(
        "{}: schedule, makespan {:.3} s{}",
        fleet.name,
        schedule.makespan,
        schedule
            .lower_bound
            .map_or(String::new(), |b| format!(", lower bound {b:.3} s"))
    );
    Ok(assemble(
        fleet,
        Assembly {
            title,
            source: "schedule",
            times: &times,
            tracks,
            setpoints: None,
            errors: None,
            commanded: None,
            finishes,
            zones: &zones,
            tracking_margin: config.tracking_margin,
            stopped: &|i, k, track| {
                track.v[k] <= 1e-6 && track.s[k] < fleet.robots[i].body.path.length() - 1e-3
            },
        },
    ))
}

/// A replay of `trace`, recorded while `fleet` ran.
pub fn from_trace(
    fleet: &Fleet,
    trace: &TraceDoc,
    config: &ReplayConfig,
) -> Result<ReplayDoc, ReplayError> {
    check_step(config.step)?;
    check_name("trace", fleet, &trace.scenario)?;
    if let Some(r) = trace
        .robots
        .iter()
        .find(|r| fleet.robots.iter().all(|f| f.body.id != r.id))
    {
        return Err(ReplayError::UnknownRobot(r.id.clone()));
    }
    let recorded: Vec<Option<TraceTrack<'_>>> = fleet
        .robots
        .iter()
        .map(|f| {
            trace
                .robots
                .iter()
                .find(|r| r.id == f.body.id && !r.samples.is_empty())
                .map(TraceTrack::new)
        })
        .collect();
    let spans = recorded.iter().flatten().map(TraceTrack::span);
    let (start, end) = spans.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (s, e)| {
        (a.min(s), b.max(e))
    });
    if !start.is_finite() {
        return Err(ReplayError::EmptyTrace);
    }
    let times = sampling::times(start, end.max(start + config.step), config.step);
    let mut tracks = Vec::new();
    let mut setpoints = Vec::new();
    let mut errors = Vec::new();
    let mut finishes = Vec::new();
    let mut commanded = Vec::new();
    for (robot, rec) in fleet.robots.iter().zip(&recorded) {
        commanded.push(rec.as_ref().and_then(|r| r.commanded(&times)));
        match rec {
            Some(rec) => {
                tracks.push(rec.track(&times));
                setpoints.push(rec.setpoint_track(&times));
                errors.push(Some(rec.errors(&times)));
                finishes.push(rec.arrival(ARRIVED_WITHIN));
            }
            None => {
                // Not recorded: it stands at its start pose all along.
                tracks.push(Track::standing(&robot.body, times.len()));
                setpoints.push(None);
                errors.push(None);
                finishes.push(None);
            }
        }
    }
    let zones = compute_zones(&grown(fleet, config)?, &config.zones);
    let goals: Vec<Option<[f64; 3]>> = recorded
        .iter()
        .map(|r| r.as_ref().map(|r| r.goal()))
        .collect();
    let title = format!(
        "{}: trace, {} of {} robots arrived{}{}",
        fleet.name,
        finishes.iter().flatten().count(),
        fleet.robots.len(),
        finishes
            .iter()
            .flatten()
            .copied()
            .reduce(f64::max)
            .map_or(String::new(), |t| format!(" by {t:.3} s")),
        trace
            .planned_makespan
            .map_or(String::new(), |p| format!(" (planned {p:.3} s)"))
    );
    Ok(assemble(
        fleet,
        Assembly {
            title,
            source: "trace",
            times: &times,
            tracks,
            setpoints: Some(setpoints),
            errors: Some(errors),
            commanded: Some(commanded),
            finishes,
            zones: &zones,
            tracking_margin: config.tracking_margin,
            // Standing before the schedule's start is not waiting.
            stopped: &|i, k, track| {
                let Some(goal) = goals[i] else { return false };
                if times[k] < 0.0 {
                    return false;
                }
                let far = (track.x[k] - goal[0]).hypot(track.y[k] - goal[1]) > ARRIVED_WITHIN;
                track.v[k] < 0.01 && far
            },
        },
    ))
}

/// What [`assemble`] puts together.
struct Assembly<'a> {
    title: String,
    source: &'static str,
    times: &'a [f64],
    tracks: Vec<Track>,
    setpoints: Option<Vec<Option<Track>>>,
    errors: Option<Vec<Option<Vec<f64>>>>,
    finishes: Vec<Option<f64>>,
    zones: &'a ZoneSet,
    /// Per robot, what its setpoints said (traces; `None`: a schedule, which waits only for
    /// others).
    commanded: Option<Vec<Option<Commanded>>>,
    /// The tracking margin, m.
    tracking_margin: f64,
    /// Whether robot `i` stands still short of its goal at sample `k`.
    stopped: &'a dyn Fn(usize, usize, &Track) -> bool,
}

fn assemble(fleet: &Fleet, a: Assembly<'_>) -> ReplayDoc {
    let zone_views = zone_views(fleet, a.zones);
    let moving: Vec<MovingView> = fleet
        .moving_obstacles
        .iter()
        .map(|o| MovingView {
            id: o.body.id.clone(),
            footprint: o.body.footprint.vertices().to_vec(),
            path: sampling::polyline(&o.body, 0.0, o.body.path.length()),
            track: Track::of_profile(&o.body, &o.profile, a.times),
        })
        .collect();
    let track_of = |id: &str| {
        let robot = fleet.robots.iter().position(|r| r.body.id == id);
        robot
            .map(|i| &a.tracks[i])
            .or_else(|| moving.iter().find(|m| m.id == id).map(|m| &m.track))
    };
    let robots = fleet
        .robots
        .iter()
        .enumerate()
        .map(|(i, robot)| {
            let waits = holds::waits(
                a.times,
                &a.tracks[i],
                &zone_views[i],
                &track_of,
                &|k, track| (a.stopped)(i, k, track),
                a.commanded.as_ref().map(|c| c[i].as_ref()),
                a.tracking_margin,
            );
            RobotView {
                id: robot.body.id.clone(),
                footprint: robot.body.footprint.vertices().to_vec(),
                path: sampling::polyline(&robot.body, 0.0, robot.body.path.length()),
                v_max: robot.dynamics.limits.v_max,
                track: a.tracks[i].clone(),
                setpoint: a.setpoints.as_ref().and_then(|s| s[i].clone()),
                error: a.errors.as_ref().and_then(|e| e[i].clone()),
                finish: a.finishes[i].map(round),
                zones: zone_views[i].clone(),
                waits,
            }
        })
        .collect();
    ReplayDoc {
        format: REPLAY_FORMAT,
        title: a.title,
        source: a.source,
        start: a.times[0],
        step: a.times.get(1).map_or(DEFAULT_STEP, |t1| t1 - a.times[0]),
        end: a.times[a.times.len() - 1],
        bounds: sampling::floor_box(fleet),
        obstacles: fleet
            .static_obstacles
            .iter()
            .map(|p| p.vertices().to_vec())
            .collect(),
        robots,
        moving,
    }
}

/// Every zone, seen from each of its two parties (robots only on the other side).
fn zone_views(fleet: &Fleet, zones: &ZoneSet) -> Vec<Vec<ZoneView>> {
    let mut views: Vec<Vec<ZoneView>> = vec![Vec::new(); fleet.robots.len()];
    for z in &zones.zones {
        let (a, b) = (z.on_robot, z.on_other);
        let other = match z.other {
            Other::Robot(j) => {
                views[j].push(ZoneView {
                    other: fleet.robots[z.robot].body.id.clone(),
                    s: [round(b.start), round(b.end)],
                    other_s: [round(a.start), round(a.end)],
                    points: sampling::polyline(&fleet.robots[j].body, b.start, b.end),
                });
                fleet.robots[j].body.id.clone()
            }
            Other::Obstacle(k) => fleet.moving_obstacles[k].body.id.clone(),
        };
        views[z.robot].push(ZoneView {
            other,
            s: [round(a.start), round(a.end)],
            other_s: [round(b.start), round(b.end)],
            points: sampling::polyline(&fleet.robots[z.robot].body, a.start, a.end),
        });
    }
    for v in &mut views {
        v.sort_by(|p, q| p.s[0].total_cmp(&q.s[0]));
    }
    views
}

fn grown(fleet: &Fleet, config: &ReplayConfig) -> Result<Fleet, ReplayError> {
    fleet
        .with_tracking_margin(config.tracking_margin)
        .map_err(|e| ReplayError::Margin(e.to_string()))
}

fn check_step(step: f64) -> Result<(), ReplayError> {
    if step.is_finite() && step > 0.0 {
        Ok(())
    } else {
        Err(ReplayError::Step(step))
    }
}

fn check_name(what: &'static str, fleet: &Fleet, found: &str) -> Result<(), ReplayError> {
    if found == fleet.name {
        Ok(())
    } else {
        Err(ReplayError::ScenarioName {
            what,
            expected: fleet.name.clone(),
            found: found.to_string(),
        })
    }
}
