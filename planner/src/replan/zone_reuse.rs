//! Stage 3 of a replan: zones on the joined full paths, sampled from each path's start on the
//! running plan's grid (so unchanged geometry gives identical zones): pairs of unchanged bodies
//! are taken over, pairs involving a changed robot computed; then all are cut at the switch,
//! each with the running schedule's order where it still applies.

use super::remainder::Remainder;
use super::{ARRIVED, PathChange, RunningPlan};
use crate::schedule::PlanError;
use crate::zones::{Interval, Other, Zone, ZoneSet, compute_zones_reusing};
use kinofleet_shared::Fleet;
use kinofleet_shared::profile::Profile;
use std::collections::HashMap;

/// The zones of a replan.
pub(super) struct ReplanZones {
    /// Zones on the joined full paths (the next replan reuses them).
    pub full: ZoneSet,
    /// The joined fleet grown by the tracking margin (the check's fleet).
    pub padded_full: Fleet,
    /// The zones cut at the switch, on the remainder fleet.
    pub remainder: ZoneSet,
    /// Per remainder zone, the running schedule's order (`None`: a changed robot takes part,
    /// or the running schedule did not order it).
    pub keep: Vec<Option<bool>>,
    /// Zones taken over from the running plan.
    pub reused: usize,
}

/// Computes the zones of `remainder`, reusing the running plan's where no changed robot takes
/// part.
pub(super) fn reuse_zones(
    running: &RunningPlan,
    changed: &HashMap<&str, &PathChange>,
    remainder: &Remainder,
) -> Result<ReplanZones, PlanError> {
    let fleet = &running.fleet;
    let margin = running.config.tracking_margin;
    let padded_full = if margin > 0.0 {
        remainder
            .joined_fleet
            .with_tracking_margin(margin)
            .map_err(|error| PlanError::TrackingMargin { margin, error })?
    } else {
        remainder.joined_fleet.clone()
    };
    let mut old: HashMap<(usize, Other), Vec<Zone>> = HashMap::new();
    for z in &running.zones.zones {
        old.entry((z.robot, z.other)).or_default().push(*z);
    }
    let is_changed = |i: usize| changed.contains_key(fleet.robots[i].body.id.as_str());
    let reuse = |i: usize, other: Other| -> Option<Vec<Zone>> {
        let other_gone = match other {
            Other::Robot(q) => remainder.robot(q).is_none(),
            Other::Obstacle(k) => remainder.obstacle(k).is_none(),
        };
        if remainder.robot(i).is_none() || other_gone {
            // Whoever has stopped for good is a static obstacle of the remainder.
            return Some(Vec::new());
        }
        let other_changed = matches!(other, Other::Robot(q) if is_changed(q));
        if is_changed(i) || other_changed {
            return None;
        }
        Some(old.get(&(i, other)).cloned().unwrap_or_default())
    };
    // A changed robot keeps its running path's sample grid: on the part of its path it
    // keeps, its zones (and stop lines) stay where they were.
    let (full, reused) = compute_zones_reusing(
        &padded_full,
        &running.config.zones,
        &reuse,
        &running.zones.robot_steps,
    );
    // The running order of every zone between unchanged bodies: the remainder keeps it
    // unless the order search finds better within its budget.
    let profiles: Vec<Option<Profile>> = (0..fleet.robots.len())
        .map(|i| running.profile(i).filter(|_| !is_changed(i)))
        .collect();
    let running_order = |z: &Zone| -> Option<bool> {
        let mine = profiles[z.robot].as_ref()?;
        match z.other {
            Other::Robot(q) => order_in(z, mine, profiles[q].as_ref()?),
            Other::Obstacle(k) => order_in(z, mine, &fleet.moving_obstacles[k].profile),
        }
    };
    let (cut_zones, keep): (Vec<Zone>, Vec<Option<bool>>) = full
        .zones
        .iter()
        .filter_map(|z| Some((cut_zone(z, remainder)?, running_order(z))))
        .unzip();
    let remainder_zones = ZoneSet {
        zones: cut_zones,
        robot_steps: remainder
            .robot_index
            .iter()
            .map(|&i| full.robot_steps[i])
            .collect(),
        obstacle_steps: remainder
            .obstacle_index
            .iter()
            .map(|&k| full.obstacle_steps[k])
            .collect(),
        narrow_tests: full.narrow_tests,
        elapsed: full.elapsed,
    };
    Ok(ReplanZones {
        full,
        padded_full,
        remainder: remainder_zones,
        keep,
        reused,
    })
}

/// Zone `z` of the full paths as a zone of the remainder (`None` if a party has stopped for
/// good or the zone lies behind the switch).
fn cut_zone(z: &Zone, remainder: &Remainder) -> Option<Zone> {
    let r = remainder.robot(z.robot)?;
    let (other, other_cut, other_length) = match z.other {
        Other::Robot(q) => {
            let rq = remainder.robot(q)?;
            (
                Other::Robot(rq),
                remainder.robot_cut[rq],
                remainder.fleet.robots[rq].body.path.length(),
            )
        }
        Other::Obstacle(k) => {
            let rk = remainder.obstacle(k)?;
            (
                Other::Obstacle(rk),
                remainder.obstacle_cut[rk],
                remainder.fleet.moving_obstacles[rk].body.path.length(),
            )
        }
    };
    let length = remainder.fleet.robots[r].body.path.length();
    Some(Zone {
        robot: r,
        other,
        on_robot: cut_interval(&z.on_robot, remainder.robot_cut[r], length)?,
        on_other: cut_interval(&z.on_other, other_cut, other_length)?,
        region: z.region,
    })
}

/// Who passes zone `z` first in the running schedule (`true`: the zone's robot), judged from
/// the bodies' motions (`mine`, `other`); `None` if neither clears it before the other enters.
fn order_in(z: &Zone, mine: &Profile, other: &Profile) -> Option<bool> {
    const TIME_TOLERANCE: f64 = 1e-6;
    let (enter, leave) = (
        mine.time_reaching(z.on_robot.start),
        mine.time_leaving(z.on_robot.end),
    );
    let (other_enter, other_leave) = (
        other.time_reaching(z.on_other.start),
        other.time_leaving(z.on_other.end),
    );
    if leave <= other_enter + TIME_TOLERANCE {
        Some(true)
    } else if other_leave <= enter + TIME_TOLERANCE {
        Some(false)
    } else {
        None
    }
}

/// How far past a zone's start a body may stand and still count as waiting before it: the
/// executor holds a robot with its command at the stop line, and its reported progress is
/// rounded (f32), so a held robot is found up to a rounding error either side of the line.
pub(super) const AT_STOP_LINE: f64 = 1e-3;

/// Interval `i` of a full path as an interval of the remainder cut at `cut`. A body standing
/// at the interval's start (within [`AT_STOP_LINE`]) has not entered it: the cut interval then
/// starts [`AT_STOP_LINE`] ahead, not at 0, where it would count as holding the body's start
/// pose (and two robots held at each other's lines would look contradictory).
fn cut_interval(i: &Interval, cut: f64, length: f64) -> Option<Interval> {
    let waiting_before = i.start > cut - AT_STOP_LINE;
    let start = if waiting_before {
        (i.start - cut).max(AT_STOP_LINE)
    } else {
        0.0
    };
    let end = (i.end - cut).min(length);
    (end > ARRIVED && start <= end).then_some(Interval { start, end })
}
