//! The crossing order of a planned schedule as [`Gate`]s for the executor: for every collision
//! zone, the robot that crosses later may not pass the zone's start on its path before the
//! earlier one has measurably left the zone's end on its own (or, against a moving obstacle,
//! before the obstacle has passed unless it clears the zone in time).
//!
//! The order is read off the synthesised profiles, not the solver's variables: whichever side
//! leaves the zone before the other enters in the schedule is first. So the gates state
//! exactly the order the published motion realises. Every piece of a region (a staircase,
//! `zones::pieces`) is a gate of its own, all in the region's one order: a follower's stop
//! line moves forward piece by piece as its leader advances.
//!
//! When to use: [`gates`] on the fleet, the zones the schedule was planned on (footprints grown
//! by the tracking margin) and the schedule, before publishing it.

use crate::zones::{Other, ZoneSet};
use kinofleet_shared::Fleet;
use kinofleet_shared::document::ScheduleDoc;
use kinofleet_shared::gating::{Gate, Release};
use kinofleet_shared::profile::Profile;

/// Slack when comparing a zone's exit and entry times, s (profiles are exact to 1e-6).
const ORDER_SLACK: f64 = 1e-6;

/// Every zone of `zones` as a gate on the robot that crosses it later in `schedule`.
/// Robot indices are positions in `schedule.robots`. Zones of robots the schedule does not
/// drive are skipped.
pub fn gates(fleet: &Fleet, zones: &ZoneSet, schedule: &ScheduleDoc) -> Vec<Gate> {
    let index: Vec<Option<usize>> = fleet
        .robots
        .iter()
        .map(|r| schedule.robots.iter().position(|e| e.id == r.body.id))
        .collect();
    let profiles: Vec<Option<Profile>> = schedule
        .robots
        .iter()
        .map(|e| Profile::new(e.phases.clone(), e.length, None).ok())
        .collect();
    let profile = |i: usize| index[i].and_then(|q| profiles[q].as_ref().map(|p| (q, p)));
    // The order of each region, decided on its first piece the schedule clearly orders (the
    // pieces of a region overlap, so a valid schedule passes them all on one side).
    let mut region_order: std::collections::HashMap<(usize, Other, u32), bool> =
        std::collections::HashMap::new();
    for zone in &zones.zones {
        let (Other::Robot(j), Some((_, pa))) = (zone.other, profile(zone.robot)) else {
            continue;
        };
        let Some((_, pb)) = profile(j) else { continue };
        let (za, zb) = (zone.on_robot, zone.on_other);
        let a_first = pa.time_leaving(za.end) <= pb.time_reaching(zb.start) + ORDER_SLACK;
        let b_first = pb.time_leaving(zb.end) <= pa.time_reaching(za.start) + ORDER_SLACK;
        let key = (zone.robot, zone.other, zone.region);
        if a_first != b_first {
            region_order.entry(key).or_insert(a_first);
        }
    }
    let mut out = Vec::new();
    for zone in &zones.zones {
        let Some((a, pa)) = profile(zone.robot) else {
            continue;
        };
        let (za, zb) = (zone.on_robot, zone.on_other);
        match zone.other {
            Other::Robot(j) => {
                let Some((b, pb)) = profile(j) else { continue };
                // A valid schedule realises one of the two orders; should it (within its
                // tolerance) realise neither on every piece, the robot that enters the first
                // piece first is taken as first.
                let a_first = *region_order
                    .entry((zone.robot, zone.other, zone.region))
                    .or_insert_with(|| pa.time_reaching(za.start) <= pb.time_reaching(zb.start));
                let (held, hz, first, fz) = if a_first {
                    (b, zb, a, za)
                } else {
                    (a, za, b, zb)
                };
                out.push(Gate {
                    robot: held,
                    stop_s: hz.start,
                    clear_s: hz.end,
                    release: Release::Robot {
                        robot: first,
                        past_s: fz.end,
                    },
                });
            }
            Other::Obstacle(k) => {
                let motion = &fleet.moving_obstacles[k].profile;
                out.push(Gate {
                    robot: a,
                    stop_s: za.start,
                    clear_s: za.end,
                    release: Release::Obstacle {
                        enters: motion.time_reaching(zb.start),
                        leaves: motion.time_leaving(zb.end).min(f64::MAX),
                    },
                });
            }
        }
    }
    out
}
