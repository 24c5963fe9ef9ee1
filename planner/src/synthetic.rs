//! Synthetic scenarios for benchmarks and scaling tests.
//!
//! When to use: measuring how the planner scales past the bundled scenarios. The fleets are
//! deterministic for a given seed.

use kinofleet_shared::document::{
    LimitsSpec, PathPrimitive, PathSpec, RobotSpec, SCENARIO_FORMAT, ScenarioDoc,
};
use std::f64::consts::{PI, TAU};

/// `n` robots crossing a disc: robot `i` starts on the rim at angle `2 pi i / n` and drives a
/// straight chord to a rim point roughly opposite, offset at random so chords cross at many
/// angles instead of all through the centre. Starts and goals interleave on the rim, so no two
/// rest poses overlap. The disc grows with `n` to keep rim spacing at 1.5 m or more.
pub fn crossing_fleet(n: usize, seed: u64) -> ScenarioDoc {
    let radius = (1.5 * 2.0 * n as f64 / TAU).max(12.0);
    let mut state = seed;
    let mut next = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    // Goal slots sit half-way between start slots. Start from "straight across" and swap the
    // goals of random robots less than a quarter turn apart: still one goal per robot, each
    // within a quarter turn of the opposite side.
    let half = n / 2;
    let mut goal_slot: Vec<usize> = (0..n).map(|i| (i + half) % n).collect();
    let reach = (n / 4).max(1);
    for _ in 0..n {
        let i = ((next() * n as f64) as usize).min(n - 1);
        let k = (i + 1 + ((next() * reach as f64) as usize).min(reach - 1)) % n;
        goal_slot.swap(i, k);
    }
    let robots = (0..n)
        .map(|i| {
            let from = TAU * i as f64 / n as f64;
            let to = TAU * (goal_slot[i] as f64 + 0.5) / n as f64;
            let (x0, y0) = (radius * from.cos(), radius * from.sin());
            let (x1, y1) = (radius * to.cos(), radius * to.sin());
            let heading = (y1 - y0).atan2(x1 - x0);
            let length = (x1 - x0).hypot(y1 - y0);
            RobotSpec {
                id: format!("s{i:03}"),
                footprint: vec![[-0.2, -0.3], [0.8, -0.3], [0.8, 0.3], [-0.2, 0.3]],
                limits: Some(LimitsSpec {
                    v_max: 1.0,
                    a_max: 0.5,
                    d_max: None,
                }),
                car: None,
                path: PathSpec {
                    start: Some([x0, y0, heading]),
                    segments: Some(vec![PathPrimitive::Line(length.max(PI))]),
                    ..PathSpec::default()
                },
            }
        })
        .collect();
    ScenarioDoc {
        format: SCENARIO_FORMAT.to_string(),
        name: format!("crossing{n}"),
        robots,
        moving_obstacles: Vec::new(),
        static_obstacles: Vec::new(),
    }
}

/// A re-route for replanning demos and tests: `path` from arc length `s_from` (so it passes
/// through wherever the robot is at the switch), after `ahead` metres a sideways detour (an
/// arc turning `angle` and one turning back, `straight` metres parallel, and the mirror
/// image back, all arcs of `radius`), then the rest of `path` to its goal. With `angle = 0`
/// it is just the rest of `path`. `None` for pose paths (no primitive form), when nothing of
/// the path lies ahead, or when the path is not straight where the detour goes.
pub fn detour_path(
    path: &kinofleet_shared::path::Path,
    s_from: f64,
    ahead: f64,
    angle: f64,
    radius: f64,
    straight: f64,
) -> Option<PathSpec> {
    use kinofleet_shared::path::{Path, PieceSpec};
    let primitives = |pieces: Vec<PieceSpec>| -> Option<Vec<PathPrimitive>> {
        pieces
            .into_iter()
            .map(|piece| match piece {
                PieceSpec::Line { length, .. } => Some(PathPrimitive::Line(length)),
                PieceSpec::Arc { kappa, length, .. } if kappa != 0.0 => Some(PathPrimitive::Arc {
                    radius: 1.0 / kappa.abs(),
                    angle: kappa * length,
                }),
                PieceSpec::Arc { length, .. } => Some(PathPrimitive::Line(length)),
                PieceSpec::Clothoid { k0, k1, length, .. } => {
                    Some(PathPrimitive::Clothoid { length, k0, k1 })
                }
                PieceSpec::PoseLerp { .. } => None,
            })
            .collect()
    };
    let tail = Path::from_pieces(&path.split_at(s_from).1).ok()?;
    let start = tail.pose_at(0.0);
    if angle == 0.0 {
        return Some(primitive_path(start, primitives(tail.to_pieces())?));
    }
    let span = 4.0 * radius * angle.abs().sin() + straight;
    if !(ahead + span < tail.length()) || tail.max_abs_curvature(ahead, ahead + span) > 0.0 {
        return None;
    }
    let (lead, _) = tail.split_at(ahead);
    let (_, rest) = tail.split_at(ahead + span);
    let mut segments = primitives(lead)?;
    for turn in [angle, -angle] {
        segments.push(PathPrimitive::Arc {
            radius,
            angle: turn,
        });
    }
    if straight > 0.0 {
        segments.push(PathPrimitive::Line(straight));
    }
    for turn in [-angle, angle] {
        segments.push(PathPrimitive::Arc {
            radius,
            angle: turn,
        });
    }
    segments.extend(primitives(rest)?);
    Some(primitive_path(start, segments))
}

fn primitive_path(start: kinofleet_shared::path::Pose, segments: Vec<PathPrimitive>) -> PathSpec {
    PathSpec {
        start: Some([start.x, start.y, start.theta]),
        segments: Some(segments),
        poses: None,
        waypoints: None,
        kappa_max: None,
        sigma_max: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kinofleet_shared::Fleet;

    #[test]
    fn synthetic_fleets_are_valid_scenarios() {
        for n in [2, 12, 50, 100] {
            let doc = crossing_fleet(n, 7);
            let fleet = Fleet::from_scenario(&doc).unwrap_or_else(|e| panic!("n = {n}: {e}"));
            assert_eq!(fleet.robots.len(), n);
        }
    }
}
