//! Exact colliding cells of two straight runs, without testing cell pairs.
//!
//! On a straight run ([`CellRun::straight`]) a body translates at a constant heading: its
//! footprint at arc length `s_a` is `P_a + x u_a` with `x = s_a - s_ref`. Two convex
//! footprints meet exactly when their projections overlap on every face normal of either
//! (the separating-axis theorem), and each such condition is linear in `(x, y)`. So the
//! colliding configurations of the two runs form one convex polygon of the `(x, y)` plane.
//! A cell's swept hull on a straight run is exactly the footprint swept over the cell's span
//! (a convex set translated along a segment), so cells `k` and `l` collide exactly when the
//! rectangle `span_k x span_l` meets that polygon: the sampled test of [`super::sampling`]
//! answered row by row.
//!
//! When to use: through [`super::compute_zones`], on every pair of straight runs. A
//! crossing of two straight aisles costs a few dozen rows instead of the hundreds of
//! quadtree nodes that trace its boundary cell by cell.

use super::regions::CellRect;
use super::sampling::{CellRun, SampledBody, Straight, partition};

/// How far inside a separating axis two footprints may still count as colliding, metres.
/// Rounding differs between this polygon and the sampled hulls; the tolerance keeps this side
/// conservative, so a pair of cells that exactly touch is never lost to it.
pub const TOUCH_TOLERANCE: f64 = 1e-9;

/// A closed half-plane `c[0] x + c[1] y <= c[2]` of the `(x, y)` plane.
type HalfPlane = [f64; 3];

/// Appends the colliding cells of the straight runs `ra` of `a` and `rb` of `b` to `out`,
/// one rectangle per row of `a`'s cells (consecutive rows with the same cells of `b` merged).
pub fn colliding_rows(
    a: &SampledBody<'_>,
    ra: &CellRun,
    la: &Straight,
    b: &SampledBody<'_>,
    rb: &CellRun,
    lb: &Straight,
    out: &mut Vec<CellRect>,
) {
    let (sa, sb) = (a.s(la.reference), b.s(lb.reference));
    let (xa0, xa1) = a.cell_span(ra.first, ra.last);
    let (yb0, yb1) = b.cell_span(rb.first, rb.last);
    let mut polygon = vec![
        [xa0 - sa, yb0 - sb],
        [xa1 - sa, yb0 - sb],
        [xa1 - sa, yb1 - sb],
        [xa0 - sa, yb1 - sb],
    ];
    let mut clipped = Vec::with_capacity(polygon.len() + 2);
    for plane in half_planes(a, ra, la, b, rb, lb) {
        clip(&polygon, &plane, &mut clipped);
        std::mem::swap(&mut polygon, &mut clipped);
        if polygon.is_empty() {
            return;
        }
    }
    let (x_min, x_max) = polygon
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p[0]), hi.max(p[0]))
        });
    let Some((k0, k1)) = cells_meeting(a, (ra.first, ra.last), x_min + sa, x_max + sa) else {
        return;
    };
    let mut previous: Option<CellRect> = None;
    for k in k0..=k1 {
        let (lo, hi) = a.cell_span(k, k);
        let Some((y_min, y_max)) = y_range_over(&polygon, lo - sa, hi - sa) else {
            continue;
        };
        let Some((l0, l1)) = cells_meeting(b, (rb.first, rb.last), y_min + sb, y_max + sb) else {
            continue;
        };
        match &mut previous {
            Some(p) if p.b == (l0, l1) && p.a.1 + 1 == k => p.a.1 = k,
            _ => {
                out.extend(previous.take());
                previous = Some(CellRect {
                    a: (k, k),
                    b: (l0, l1),
                });
            }
        }
    }
    out.extend(previous);
}

/// The separating-axis conditions of the two runs' footprints, two per face normal: on
/// normal `n`, `[min_a + x (n.u_a), max_a + x (n.u_a)]` must overlap
/// `[min_b + y (n.u_b), max_b + y (n.u_b)]`.
fn half_planes(
    a: &SampledBody<'_>,
    ra: &CellRun,
    la: &Straight,
    b: &SampledBody<'_>,
    rb: &CellRun,
    lb: &Straight,
) -> Vec<HalfPlane> {
    let (fa, fb) = (a.reference_faces(ra), b.reference_faces(rb));
    let project = |vertices: &[[f64; 2]], n: &[f64; 2]| {
        vertices
            .iter()
            .map(|v| n[0] * v[0] + n[1] * v[1])
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p), hi.max(p))
            })
    };
    let dot = |p: &[f64; 2], q: &[f64; 2]| p[0] * q[0] + p[1] * q[1];
    fa.normals
        .iter()
        .chain(fb.normals)
        .flat_map(|n| {
            let (min_a, max_a) = project(fa.vertices, n);
            let (min_b, max_b) = project(fb.vertices, n);
            let (ua, ub) = (dot(n, &la.direction), dot(n, &lb.direction));
            [
                [ua, -ub, max_b - min_a + TOUCH_TOLERANCE],
                [-ua, ub, max_a - min_b + TOUCH_TOLERANCE],
            ]
        })
        .collect()
}

/// Writes to `out` the part of the convex polygon `polygon` inside `plane`
/// (Sutherland-Hodgman; points on the boundary are kept, so a polygon touching the plane
/// keeps its touching point).
fn clip(polygon: &[[f64; 2]], plane: &HalfPlane, out: &mut Vec<[f64; 2]>) {
    let value = |p: &[f64; 2]| plane[0] * p[0] + plane[1] * p[1] - plane[2];
    out.clear();
    for (i, p) in polygon.iter().enumerate() {
        let q = &polygon[(i + 1) % polygon.len()];
        let (fp, fq) = (value(p), value(q));
        if fp <= 0.0 {
            out.push(*p);
        }
        if (fp <= 0.0) != (fq <= 0.0) {
            let t = fp / (fp - fq);
            out.push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]);
        }
    }
}

/// The range of `y` over the part of the convex polygon with `x0 <= x <= x1`, if any:
/// from its vertices inside the strip and its edges' crossings of the strip's sides.
fn y_range_over(polygon: &[[f64; 2]], x0: f64, x1: f64) -> Option<(f64, f64)> {
    let mut range: Option<(f64, f64)> = None;
    let mut take = |y: f64| {
        let r = range.get_or_insert((y, y));
        *r = (r.0.min(y), r.1.max(y));
    };
    for (i, p) in polygon.iter().enumerate() {
        if x0 <= p[0] && p[0] <= x1 {
            take(p[1]);
        }
        let q = &polygon[(i + 1) % polygon.len()];
        for side in [x0, x1] {
            if (p[0] - side) * (q[0] - side) < 0.0 {
                take(p[1] + (side - p[0]) / (q[0] - p[0]) * (q[1] - p[1]));
            }
        }
    }
    range
}

/// The cells of `body` in `first..=last` whose spans meet `[lo, hi]`, if any. Both ends of
/// the spans grow with the index, so they are found by bisection.
fn cells_meeting(
    body: &SampledBody<'_>,
    (first, last): (usize, usize),
    lo: f64,
    hi: f64,
) -> Option<(usize, usize)> {
    let cells = first..last + 1;
    let start = first + partition(cells.clone(), |k| body.cell_span(k, k).1 < lo);
    let end = first + partition(cells, |k| body.cell_span(k, k).0 <= hi);
    (start < end).then(|| (start, end - 1))
}
