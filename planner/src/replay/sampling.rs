//! Uniform samples of every body's motion, from a profile or from a recorded trace.

use kinofleet_shared::Fleet;
use kinofleet_shared::document::{RobotTraceDoc, TraceSample};
use kinofleet_shared::fleet::Body;
use kinofleet_shared::profile::Profile;
use serde::Serialize;

/// Spacing of drawn path polylines, m.
const POLYLINE_STEP: f64 = 0.1;

/// Margin around everything on the floor, m.
const FLOOR_MARGIN: f64 = 1.0;

/// `x` rounded to 0.1 mm (or 0.1 ms, 1e-4 rad): the page needs no more, and it stays small.
pub(super) fn round(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

/// `x` rounded to 1 mm (or 1 mm/s): what the page draws, at a fraction of a pixel.
fn round_mm(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}

/// Sample times from `start` to `end` (inclusive, the last one clamped to `end`).
pub(super) fn times(start: f64, end: f64, step: f64) -> Vec<f64> {
    let n = ((end - start) / step).ceil().max(1.0) as usize;
    (0..=n)
        .map(|k| (start + k as f64 * step).min(end))
        .collect()
}

/// A body's motion at uniform sample times: pose, arc length and speed.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Track {
    /// x per sample, m.
    pub x: Vec<f64>,
    /// y per sample, m.
    pub y: Vec<f64>,
    /// Heading per sample, rad.
    pub th: Vec<f64>,
    /// Arc length along its path per sample, m.
    pub s: Vec<f64>,
    /// Speed per sample, m/s.
    pub v: Vec<f64>,
}

impl Track {
    fn push(&mut self, pose: [f64; 3], s: f64, v: f64) {
        self.x.push(round_mm(pose[0]));
        self.y.push(round_mm(pose[1]));
        self.th.push(round(pose[2]));
        self.s.push(round_mm(s));
        self.v.push(round_mm(v));
    }

    /// `body` driving `profile`, sampled at `times`.
    pub(super) fn of_profile(body: &Body, profile: &Profile, times: &[f64]) -> Track {
        let mut track = Track::default();
        for &t in times {
            let state = profile.state_at(t);
            let p = body.pose_at(state.s);
            track.push([p.x, p.y, p.theta], state.s, state.v);
        }
        track
    }

    /// `body` standing at its start for `n` samples.
    pub(super) fn standing(body: &Body, n: usize) -> Track {
        let p = body.pose_at(0.0);
        let mut track = Track::default();
        for _ in 0..n {
            track.push([p.x, p.y, p.theta], 0.0, 0.0);
        }
        track
    }
}

/// What a robot's setpoints said, per sample.
#[derive(Debug, Clone, Default)]
pub(super) struct Commanded {
    /// Whether a gate held it.
    pub held: Vec<bool>,
    /// Its own schedule clock, s.
    pub clock: Vec<f64>,
}

/// One robot's recorded samples, interpolated at any time (held at the first and last sample
/// outside the recording).
pub(super) struct TraceTrack<'a> {
    robot: &'a RobotTraceDoc,
}

/// Linear interpolation of an angle, the short way round.
fn lerp_angle(a: f64, b: f64, w: f64) -> f64 {
    let d = (b - a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    a + w * d
}

fn lerp(a: f64, b: f64, w: f64) -> f64 {
    a + w * (b - a)
}

impl<'a> TraceTrack<'a> {
    /// The recording of `robot` (at least one sample).
    pub(super) fn new(robot: &'a RobotTraceDoc) -> TraceTrack<'a> {
        TraceTrack { robot }
    }

    /// First and last sample time, s.
    pub(super) fn span(&self) -> (f64, f64) {
        let s = &self.robot.samples;
        (s[0].t, s[s.len() - 1].t)
    }

    /// The goal it was last given.
    pub(super) fn goal(&self) -> [f64; 3] {
        self.robot.goal
    }

    /// The two samples around `t` and the weight of the second.
    fn around(&self, t: f64) -> (&TraceSample, &TraceSample, f64) {
        let s = &self.robot.samples;
        let k = s.partition_point(|x| x.t <= t);
        if k == 0 {
            return (&s[0], &s[0], 0.0);
        }
        if k == s.len() {
            return (&s[k - 1], &s[k - 1], 0.0);
        }
        let (a, b) = (&s[k - 1], &s[k]);
        let w = if b.t > a.t {
            (t - a.t) / (b.t - a.t)
        } else {
            0.0
        };
        (a, b, w)
    }

    /// The real motion at `times`.
    pub(super) fn track(&self, times: &[f64]) -> Track {
        let mut track = Track::default();
        for &t in times {
            let (a, b, w) = self.around(t);
            track.push(
                [
                    lerp(a.pose[0], b.pose[0], w),
                    lerp(a.pose[1], b.pose[1], w),
                    lerp_angle(a.pose[2], b.pose[2], w),
                ],
                lerp(a.s, b.s, w),
                lerp(a.v, b.v, w),
            );
        }
        track
    }

    /// The commanded motion at `times` (setpoint pose and speed), if the trace recorded it.
    pub(super) fn setpoint_track(&self, times: &[f64]) -> Option<Track> {
        if self.robot.samples.iter().any(|s| s.setpoint.is_none()) {
            return None;
        }
        let mut track = Track::default();
        for &t in times {
            let (a, b, w) = self.around(t);
            let (pa, pb) = (a.setpoint?.pose, b.setpoint?.pose);
            track.push(
                [
                    lerp(pa[0], pb[0], w),
                    lerp(pa[1], pb[1], w),
                    lerp_angle(pa[2], pb[2], w),
                ],
                // The setpoint's arc length is not recorded; the real one stands in.
                lerp(a.s, b.s, w),
                lerp(a.setpoint_v, b.setpoint_v, w),
            );
        }
        Some(track)
    }

    /// The tracking error at `times`: the larger of the two samples around each (an error
    /// is never smoothed away).
    pub(super) fn errors(&self, times: &[f64]) -> Vec<f64> {
        times
            .iter()
            .map(|&t| {
                let (a, b, _) = self.around(t);
                round(a.error.max(b.error))
            })
            .collect()
    }

    /// What its setpoints said at `times` (version-3 traces): whether a gate held it (at
    /// either sample around each) and its own schedule clock.
    pub(super) fn commanded(&self, times: &[f64]) -> Option<Commanded> {
        let mut out = Commanded::default();
        for &t in times {
            let (a, b, w) = self.around(t);
            let (ra, rb) = (a.setpoint?, b.setpoint?);
            out.held.push(ra.held || rb.held);
            out.clock.push(lerp(ra.clock, rb.clock, w));
        }
        Some(out)
    }

    /// When it arrived: the first sample from which on it stays within `within` of its goal.
    pub(super) fn arrival(&self, within: f64) -> Option<f64> {
        let g = self.robot.goal;
        let near = |s: &TraceSample| (s.pose[0] - g[0]).hypot(s.pose[1] - g[1]) <= within;
        let samples = &self.robot.samples;
        let last_far = samples.iter().rposition(|s| !near(s));
        match last_far {
            None => Some(samples[0].t),
            Some(k) => samples.get(k + 1).map(|s| s.t),
        }
    }
}

/// `body`'s path from `from` to `to` as a polyline.
pub(super) fn polyline(body: &Body, from: f64, to: f64) -> Vec<[f64; 2]> {
    let n = (((to - from) / POLYLINE_STEP).ceil() as usize).max(1);
    (0..=n)
        .map(|k| {
            let p = body.pose_at(from + (to - from) * k as f64 / n as f64);
            [round_mm(p.x), round_mm(p.y)]
        })
        .collect()
}

/// A box around every path, footprint and obstacle, `[x0, y0, x1, y1]`.
pub(super) fn floor_box(fleet: &Fleet) -> [f64; 4] {
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    let mut add = |x: f64, y: f64| {
        b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
    };
    for (_, body) in fleet.bodies() {
        for p in polyline(body, 0.0, body.path.length()) {
            add(p[0], p[1]);
        }
        for s in [0.0, body.path.length()] {
            for v in body.footprint.world_vertices(&body.pose_at(s)) {
                add(v[0], v[1]);
            }
        }
    }
    for poly in &fleet.static_obstacles {
        for v in poly.vertices() {
            add(v[0], v[1]);
        }
    }
    [
        b[0] - FLOOR_MARGIN,
        b[1] - FLOOR_MARGIN,
        b[2] + FLOOR_MARGIN,
        b[3] + FLOOR_MARGIN,
    ]
}
