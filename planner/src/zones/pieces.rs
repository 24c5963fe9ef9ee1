//! Staircases: a region of colliding cells covered by a few boxes instead of its bounding box
//! (`planner/METHOD.md` section 1.3).
//!
//! Two robots driving the same lane in the same direction collide along a long diagonal band
//! of (s_i, s_j). Its bounding box covers the whole stretch for both, so the box model makes
//! the follower wait until the leader has left the lane. A staircase cuts the region into
//! strips of about [`PIECE_LENGTH`] along one path and bounds each strip on its own: the
//! follower then only has to stay a footprint plus a strip behind, strip by strip, and its
//! stop line moves forward with its leader (Siméon, Leroy and Laumond, IEEE T-RA 2002: the
//! coordination-diagram obstacles as unions of boxes).
//!
//! Every piece is the bound of colliding cells, so the pieces together cover every colliding
//! cell the region has (conservative like the box). Consecutive strips share one column of
//! cells, so consecutive pieces overlap in a rectangle of positive size: no schedule passes
//! them on different sides, and one crossing decision per region ([`super::Zone::region`])
//! loses nothing.
//!
//! When to use: always, through [`super::compute_zones`]; a region whose staircase is not at
//! most [`super::ZoneConfig::split_fill`] of its box (a crossing at an angle) keeps its box.

use super::regions::{CellRect, Region, RegionCells};

/// Length of a strip along the path it is cut on, metres. Followers keep this much more than
/// their footprints apart; shorter strips cost more segments and crossing constraints.
pub const PIECE_LENGTH: f64 = 0.5;

/// The default of [`super::ZoneConfig::split_fill`]: a staircase replaces the bounding box
/// only when its area is at most this fraction of the box's. Lanes and aisles (well under
/// 0.25 at every step) are cut; crossings, even shallow ones (0.3 to 0.6), keep their box.
/// The value sits in the widest gap between the bundled scenarios' fills at steps 0.05, 0.025
/// and 0.0125 m, so the choice does not flip with the step. Cutting every climbing region
/// (`plan --split-fill 1.0`) shortens 12 of the 16 bundled scenarios (cross10 from 36.53 to
/// 32.98 s, hub12 from 42.35 to 40.15 s), each proven optimal, but the fills of crossings move
/// with the step by 5-15 %, so no threshold above 0.41 is stable (README, "What the boxes of
/// crossings cost").
pub const SPLIT_FILL: f64 = 0.285;

/// How much longer the other body's side of a region must be for the staircase to be cut
/// along it instead of along the zone's robot's path.
const AXIS_PREFERENCE: f64 = 1.25;

/// Which path a staircase cuts into strips.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Axis {
    A,
    B,
}

/// The pieces covering `region`, cell index ranges on both bodies (`step_a`, `step_b`: the
/// bodies' sample steps): its staircase along its longer side, or its bounding box unless
/// that staircase climbs and is at most `split_fill` of it.
pub fn staircase(region: &RegionCells, step_a: f64, step_b: f64, split_fill: f64) -> Vec<Region> {
    let bounds = region.bounds;
    let length = |(first, last): (usize, usize), step: f64| (last - first + 1) as f64 * step;
    // Cutting along the longer side gives the smaller staircase (a band climbing with slope m
    // costs a strip's width times m per metre when cut along the other side). Near a slope
    // of 1 both are about as small: the robot's own path is preferred unless the other's
    // side is clearly longer, so the choice does not flip with the sample step.
    let (a_len, b_len) = (length(bounds.a, step_a), length(bounds.b, step_b));
    let pieces = if b_len > AXIS_PREFERENCE * a_len {
        strips(region, Axis::B, step_b)
    } else {
        strips(region, Axis::A, step_a)
    };
    let small = pieces.iter().map(area).sum::<usize>() as f64 <= split_fill * area(&bounds) as f64;
    if pieces.len() > 1 && rising(&pieces) && small {
        pieces
    } else {
        vec![bounds]
    }
}

/// Whether the staircase climbs from its first piece to its last: both parties advance
/// together through the region (one follows the other). A falling staircase (a head-on
/// corridor: one advances while the other comes back) constrains exactly what its bounding
/// box does, since the first party to pass must clear its last piece before the other enters
/// that piece's low end, the box's corner; it would only add segments and constraints.
fn rising(pieces: &[Region]) -> bool {
    match (pieces.first(), pieces.last()) {
        (Some(p), Some(q)) => q.a.0 > p.a.0 && q.b.0 > p.b.0 && q.a.1 > p.a.1 && q.b.1 > p.b.1,
        _ => false,
    }
}

/// Cells in a rectangle.
fn area(r: &Region) -> usize {
    (r.a.1 - r.a.0 + 1) * (r.b.1 - r.b.0 + 1)
}

/// The region cut along `axis` (sample step `step` on that path) into strips ending at the
/// samples next below the multiples of [`PIECE_LENGTH`] (so the cuts sit at the same arc
/// lengths whatever the region and the step), each strip also holding the first column of the
/// next; each strip bounded by the rectangles it meets. Each rectangle is looked at once,
/// with the strips it spans (found by bisection): a long lane region has many of both.
fn strips(region: &RegionCells, axis: Axis, step: f64) -> Vec<Region> {
    let along = |r: &CellRect| match axis {
        Axis::A => r.a,
        Axis::B => r.b,
    };
    let across = |r: &CellRect| match axis {
        Axis::A => r.b,
        Axis::B => r.a,
    };
    let spans = strip_spans(along(&region.bounds), step);
    let mut extents: Vec<Option<(usize, usize)>> = vec![None; spans.len()];
    for r in &region.rects {
        let (r0, r1) = along(r);
        let (c0, c1) = across(r);
        // Both ends of the spans grow, so those meeting [r0, r1] are consecutive.
        let first = spans.partition_point(|&(_, hi)| hi < r0);
        for (span, extent) in spans[first..].iter().zip(&mut extents[first..]) {
            if span.0 > r1 {
                break;
            }
            let e = extent.get_or_insert((c0, c1));
            *e = (e.0.min(c0), e.1.max(c1));
        }
    }
    spans
        .into_iter()
        .zip(extents)
        .filter_map(|((lo, hi), extent)| {
            let cross = extent?;
            Some(match axis {
                Axis::A => Region {
                    a: (lo, hi),
                    b: cross,
                },
                Axis::B => Region {
                    a: cross,
                    b: (lo, hi),
                },
            })
        })
        .collect()
}

/// The cell ranges of [`strips`] along `(first, last)`: each ends at the sample next below a
/// multiple of [`PIECE_LENGTH`] (at least one cell on) and the next starts where it ends.
fn strip_spans((first, last): (usize, usize), step: f64) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut lo = first;
    while lo <= last {
        let cut = ((lo as f64 * step / PIECE_LENGTH + 1e-9).floor() + 1.0) * PIECE_LENGTH;
        let hi = ((cut / step + 1e-9).floor() as usize).max(lo + 1).min(last);
        spans.push((lo, hi));
        if hi == last {
            break;
        }
        lo = hi;
    }
    spans
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::zones::regions::connected_region_cells;

    /// The region of the cells `(k, l)` for `k` in `0..len` and `l` in `column(k)`.
    fn region_of(
        len: usize,
        column: impl Fn(usize) -> std::ops::RangeInclusive<usize>,
    ) -> RegionCells {
        let cells = (0..len)
            .flat_map(|k| {
                column(k).map(move |l| Region {
                    a: (k, k),
                    b: (l, l),
                })
            })
            .collect();
        connected_region_cells(cells).remove(0)
    }

    fn band(len: usize, half_width: usize) -> RegionCells {
        region_of(len, |k| k.saturating_sub(half_width)..=k + half_width)
    }

    fn keeps_its_box(region: &RegionCells) {
        assert_eq!(
            staircase(region, 0.05, 0.05, SPLIT_FILL),
            vec![region.bounds]
        );
    }

    fn covers(pieces: &[Region], region: &RegionCells) -> bool {
        region.rects.iter().all(|r| {
            (r.a.0..=r.a.1).all(|k| {
                (r.b.0..=r.b.1).all(|l| {
                    pieces
                        .iter()
                        .any(|p| p.a.0 <= k && k <= p.a.1 && p.b.0 <= l && l <= p.b.1)
                })
            })
        })
    }

    #[test]
    fn a_diagonal_band_becomes_overlapping_steps_that_cover_every_cell() {
        let region = band(200, 10);
        let pieces = staircase(&region, 0.05, 0.05, SPLIT_FILL);
        assert!(pieces.len() >= 19, "{}", pieces.len());
        assert!(covers(&pieces, &region));
        for w in pieces.windows(2) {
            assert!(
                w[0].a.1 >= w[1].a.0 && w[0].b.1 >= w[1].b.0,
                "{w:?} do not overlap"
            );
        }
        let total: usize = pieces.iter().map(area).sum();
        assert!(total < area(&region.bounds) / 4);
    }

    #[test]
    fn a_compact_crossing_region_keeps_its_box() {
        keeps_its_box(&region_of(30, |k| k / 3..=24 + k / 3));
    }

    #[test]
    fn a_head_on_corridor_keeps_its_box() {
        keeps_its_box(&region_of(200, |k| {
            199usize.saturating_sub(k + 10)..=(209 - k).min(199)
        }));
    }

    #[test]
    fn strip_cuts_sit_at_the_same_cells_wherever_the_region_starts() {
        let region = band(200, 10);
        let pieces = strips(&region, Axis::A, 0.05);
        assert!(pieces.iter().skip(1).all(|p| p.a.0 % 10 == 0), "{pieces:?}");
    }
}
