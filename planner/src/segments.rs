//! Paths cut into segments at every zone end (`planner/METHOD.md` section 1), with each zone's run of
//! whole segments on both its parties and the start/goal occupancy rules.
//!
//! When to use: after [`crate::zones::compute_zones`], to build the MILP's time variables
//! (one per segment boundary) and its ordering constraints (one binary per zone).

use crate::index_hash::IndexMap;
use crate::zones::{Interval, Other, Zone, ZoneSet};
use kinofleet_shared::Fleet;

/// Cut points closer than this (metres) are one cut.
pub const CUT_TOLERANCE: f64 = 1e-9;

/// A robot's path cut into segments: segment `k` is `[cuts[k], cuts[k + 1]]`.
#[derive(Debug, Clone, PartialEq)]
pub struct PathSegments {
    cuts: Vec<f64>,
}

/// An inclusive run `first..=last` of segment indices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SegmentRange {
    /// First segment.
    pub first: usize,
    /// Last segment.
    pub last: usize,
}

impl PathSegments {
    /// Cuts a path of `length` at the given points (clamped, sorted, merged).
    pub fn new(length: f64, points: impl IntoIterator<Item = f64>) -> PathSegments {
        let mut cuts: Vec<f64> = points
            .into_iter()
            .map(|s| s.clamp(0.0, length))
            .chain([0.0, length])
            .collect();
        cuts.sort_by(f64::total_cmp);
        cuts.dedup_by(|b, a| (*b - *a).abs() <= CUT_TOLERANCE);
        // Merging may have replaced the exact end by a point within tolerance of it.
        if let Some(last) = cuts.last_mut() {
            *last = length;
        }
        PathSegments { cuts }
    }

    /// Segment boundaries, from 0 to the path length.
    pub fn cuts(&self) -> &[f64] {
        &self.cuts
    }

    /// Number of segments.
    pub fn count(&self) -> usize {
        self.cuts.len() - 1
    }

    /// Length of segment `k`.
    pub fn length(&self, k: usize) -> f64 {
        self.cuts[k + 1] - self.cuts[k]
    }

    fn cut_index(&self, s: f64) -> usize {
        let i = self.cuts.partition_point(|c| *c < s - CUT_TOLERANCE);
        i.min(self.cuts.len() - 1)
    }

    /// The segments an interval spans; its ends must be cuts of this path.
    pub fn range_of(&self, interval: &Interval) -> SegmentRange {
        let first = self.cut_index(interval.start).min(self.count() - 1);
        let last = self.cut_index(interval.end).saturating_sub(1).max(first);
        SegmentRange { first, last }
    }
}

/// Which party of a zone must pass through it first, from the start/goal rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ForcedOrder {
    /// No rule applies; the schedule chooses.
    Free,
    /// The zone's robot must leave before the other enters.
    RobotFirst,
    /// The other must leave before the zone's robot enters.
    OtherFirst,
    /// Both rules apply: no schedule exists.
    Contradictory,
}

/// A zone expressed in segments.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZoneSpan {
    /// The zone.
    pub zone: Zone,
    /// Segments of the zone's robot inside it.
    pub on_robot: SegmentRange,
    /// Segments of the other robot inside it (`None` for a moving obstacle, whose timing is
    /// fixed and needs no segments).
    pub on_other: Option<SegmentRange>,
    /// The start/goal occupancy rule of `planner/METHOD.md` for this zone.
    pub order: ForcedOrder,
}

/// The fleet's paths cut at all zone ends.
#[derive(Debug, Clone)]
pub struct Segmentation {
    /// Per robot, its segments.
    pub robots: Vec<PathSegments>,
    /// Per zone (same order as the zone set), its spans.
    pub spans: Vec<ZoneSpan>,
}

impl Segmentation {
    /// Cuts every robot path at all its zone ends.
    pub fn new(fleet: &Fleet, zones: &ZoneSet) -> Segmentation {
        Segmentation::committed(fleet, zones, &[])
    }

    /// Like [`Segmentation::new`], where robot `i` will pass arc length `committed[i]`
    /// whatever the schedule says (missing: 0). Through a region it enters before that point
    /// it goes first, unless a start or goal rule decides the region or the other party is
    /// committed into it too (then the schedule chooses, as the running one did).
    ///
    /// When to use: replanning a fleet whose robots cannot stop before some point, such as
    /// VDA 5050 vehicles with a released base (an order cannot be taken back).
    pub fn committed(fleet: &Fleet, zones: &ZoneSet, committed: &[f64]) -> Segmentation {
        let mut ends: Vec<Vec<f64>> = vec![Vec::new(); fleet.robots.len()];
        for z in &zones.zones {
            ends[z.robot].extend([z.on_robot.start, z.on_robot.end]);
            if let Other::Robot(j) = z.other {
                ends[j].extend([z.on_other.start, z.on_other.end]);
            }
        }
        let robots: Vec<PathSegments> = fleet
            .robots
            .iter()
            .zip(ends)
            .map(|(robot, ends)| PathSegments::new(robot.body.path.length(), ends))
            .collect();
        let spans = zones
            .zones
            .iter()
            .map(|zone| {
                let robot_len = fleet.robots[zone.robot].body.path.length();
                let (on_other, other_len) = match zone.other {
                    Other::Robot(j) => (
                        Some(robots[j].range_of(&zone.on_other)),
                        fleet.robots[j].body.path.length(),
                    ),
                    Other::Obstacle(k) => (None, fleet.moving_obstacles[k].body.path.length()),
                };
                ZoneSpan {
                    zone: *zone,
                    on_robot: robots[zone.robot].range_of(&zone.on_robot),
                    on_other,
                    order: forced_order(zone, robot_len, other_len),
                }
            })
            .collect();
        Segmentation {
            robots,
            spans: with_region_orders(spans, committed),
        }
    }

    /// Total segment count over all robots.
    pub fn segment_count(&self) -> usize {
        self.robots.iter().map(PathSegments::count).sum()
    }
}

/// The pieces of one region are passed in one order, so a rule forcing one piece forces the
/// whole region (and rules forcing opposite orders on two pieces contradict each other).
/// A region no rule decides goes to the one party committed into it
/// ([`Segmentation::committed`]).
fn with_region_orders(mut spans: Vec<ZoneSpan>, committed: &[f64]) -> Vec<ZoneSpan> {
    let mut by_region: IndexMap<(usize, Other, u32), ForcedOrder> = IndexMap::default();
    for span in &spans {
        let z = &span.zone;
        let order = by_region
            .entry((z.robot, z.other, z.region))
            .or_insert(ForcedOrder::Free);
        *order = match (*order, span.order) {
            (o, ForcedOrder::Free) => o,
            (ForcedOrder::Free, o) => o,
            (a, b) if a == b => a,
            _ => ForcedOrder::Contradictory,
        };
    }
    let of = |i: usize| committed.get(i).copied().unwrap_or(0.0);
    let mut commitments: IndexMap<(usize, Other, u32), (bool, bool)> = IndexMap::default();
    for span in &spans {
        // A moving obstacle's timing is fixed: its zones keep the schedule's choice.
        let z = &span.zone;
        let Other::Robot(j) = z.other else { continue };
        let entry = commitments
            .entry((z.robot, z.other, z.region))
            .or_insert((false, false));
        entry.0 |= z.on_robot.start < of(z.robot);
        entry.1 |= z.on_other.start < of(j);
    }
    for span in &mut spans {
        let z = &span.zone;
        let key = (z.robot, z.other, z.region);
        span.order = match (by_region[&key], commitments.get(&key).copied()) {
            (ForcedOrder::Free, Some((true, false))) => ForcedOrder::RobotFirst,
            (ForcedOrder::Free, Some((false, true))) => ForcedOrder::OtherFirst,
            (order, _) => order,
        };
    }
    spans
}

/// `planner/METHOD.md`: a body waits at s = 0 before it departs and stays at L after it arrives. A zone
/// holding the robot's start (or the other's goal) makes the robot go first; one holding the
/// other's start (or the robot's goal) makes the other go first.
fn forced_order(zone: &Zone, robot_len: f64, other_len: f64) -> ForcedOrder {
    let robot_first = zone.on_robot.contains(0.0) || zone.on_other.contains(other_len);
    let other_first = zone.on_other.contains(0.0) || zone.on_robot.contains(robot_len);
    match (robot_first, other_first) {
        (false, false) => ForcedOrder::Free,
        (true, false) => ForcedOrder::RobotFirst,
        (false, true) => ForcedOrder::OtherFirst,
        (true, true) => ForcedOrder::Contradictory,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zone(a: (f64, f64), b: (f64, f64), region: u32) -> Zone {
        Zone {
            robot: 0,
            other: Other::Robot(1),
            on_robot: Interval {
                start: a.0,
                end: a.1,
            },
            on_other: Interval {
                start: b.0,
                end: b.1,
            },
            region,
        }
    }

    /// The orders [`with_region_orders`] gives `zones` with `committed`.
    fn committed_orders(zones: &[Zone], committed: [f64; 2]) -> Vec<ForcedOrder> {
        let spans = zones
            .iter()
            .map(|z| ZoneSpan {
                zone: *z,
                on_robot: SegmentRange { first: 0, last: 0 },
                on_other: Some(SegmentRange { first: 0, last: 0 }),
                order: forced_order(z, 10.0, 10.0),
            })
            .collect();
        with_region_orders(spans, &committed)
            .iter()
            .map(|s| s.order)
            .collect()
    }

    #[test]
    fn a_party_committed_into_a_free_region_goes_first_through_all_its_pieces() {
        let free = zone((3.0, 4.0), (4.0, 5.0), 0);
        use ForcedOrder::*;
        assert_eq!(committed_orders(&[free], [0.0, 0.0]), [Free]);
        assert_eq!(
            committed_orders(&[free], [2.9, 3.9]),
            [Free],
            "short of both"
        );
        assert_eq!(committed_orders(&[free], [3.5, 0.0]), [RobotFirst]);
        assert_eq!(committed_orders(&[free], [0.0, 4.5]), [OtherFirst]);
        assert_eq!(
            committed_orders(&[free], [3.5, 4.5]),
            [Free],
            "both: unchanged"
        );
        // The other starts inside: it leaves first whatever the robot is committed to.
        let other_inside = zone((3.0, 4.0), (0.0, 1.0), 0);
        assert_eq!(committed_orders(&[other_inside], [9.0, 0.0]), [OtherFirst]);
        // A commitment into one piece decides the region's other pieces too.
        let pieces = [
            zone((3.0, 4.0), (6.0, 7.0), 2),
            zone((5.0, 6.0), (4.0, 5.0), 2),
        ];
        assert_eq!(
            committed_orders(&pieces, [3.5, 0.0]),
            [RobotFirst, RobotFirst]
        );
        let apart = [
            zone((3.0, 4.0), (6.0, 7.0), 2),
            zone((5.0, 6.0), (4.0, 5.0), 3),
        ];
        assert_eq!(committed_orders(&apart, [3.5, 0.0]), [RobotFirst, Free]);
    }

    #[test]
    fn cuts_merge_and_ranges_cover_whole_segments() {
        let segs = PathSegments::new(10.0, [2.0, 5.0, 2.0 + 1e-12, 7.5, -1.0, 12.0]);
        assert_eq!(segs.cuts(), &[0.0, 2.0, 5.0, 7.5, 10.0]);
        assert_eq!(
            segs.range_of(&Interval {
                start: 2.0,
                end: 7.5
            }),
            SegmentRange { first: 1, last: 2 }
        );
        assert_eq!(
            segs.range_of(&Interval {
                start: 0.0,
                end: 10.0
            }),
            SegmentRange { first: 0, last: 3 }
        );
    }

    #[test]
    fn start_inside_zone_forces_robot_first_and_goal_inside_forces_it_last() {
        let zone = |a: (f64, f64), b: (f64, f64)| zone(a, b, 0);
        assert_eq!(
            forced_order(&zone((0.0, 1.0), (4.0, 5.0)), 10.0, 10.0),
            ForcedOrder::RobotFirst
        );
        assert_eq!(
            forced_order(&zone((9.0, 10.0), (4.0, 5.0)), 10.0, 10.0),
            ForcedOrder::OtherFirst
        );
        assert_eq!(
            forced_order(&zone((3.0, 4.0), (4.0, 5.0)), 10.0, 10.0),
            ForcedOrder::Free
        );
        assert_eq!(
            forced_order(&zone((0.0, 1.0), (9.0, 10.0)), 10.0, 10.0),
            ForcedOrder::RobotFirst
        );
        assert_eq!(
            forced_order(&zone((0.0, 1.0), (0.0, 1.0)), 10.0, 10.0),
            ForcedOrder::Contradictory
        );
    }
}
