//! Conservative sampling of a body along its path by swept hulls.
//!
//! Sample `k` sits at `s_k` and stands for the cell `[s_k - h/2, s_k + h/2]`. The cell's
//! swept set is covered by `H_k ⊕ disk(sag_k)`: `H_k` is the convex hull of the footprint at
//! the cell's ends and at any path junction inside it, and `sag_k = d^2/8 * max|p''|` bounds
//! how far any footprint point's trajectory bows away from its chord over a junction-free
//! stretch of length `d` ([`kinofleet_shared::path::Path::second_derivative_bound`]). On a
//! straight line `sag_k = 0`: no lateral margin at all, so zones stay tight.
//!
//! Two cells may collide only if `dist(H_k, H_l) <= sag_k + sag_l`; cells failing that test
//! cannot touch anywhere inside them.

use kinofleet_shared::fleet::Body;
use kinofleet_shared::geometry::{PlacedFaces, WorldPolygon};

/// Axis-aligned box `[min_x, min_y, max_x, max_y]`.
pub type Aabb = [f64; 4];

/// Whether two boxes intersect (touching counts).
#[inline]
pub fn aabbs_intersect(a: &Aabb, b: &Aabb) -> bool {
    a[0] <= b[2] && b[0] <= a[2] && a[1] <= b[3] && b[1] <= a[3]
}

fn union(a: &Aabb, b: &Aabb) -> Aabb {
    [
        a[0].min(b[0]),
        a[1].min(b[1]),
        a[2].max(b[2]),
        a[3].max(b[3]),
    ]
}

/// A body sampled along its path every `step` metres from its start, and at its end.
#[derive(Debug, Clone)]
pub struct SampledBody<'a> {
    /// The body.
    pub body: &'a Body,
    /// Sample step (the last two samples may be closer).
    pub step: f64,
    /// Swept hull of each cell off the straight pieces ([`SampledBody::hull`] gives any).
    hulls: Vec<Option<Box<WorldPolygon>>>,
    /// Sagitta margin of each cell's hull.
    pub sag: Vec<f64>,
    /// Box of each cell's hull plus its margin.
    pub aabbs: Vec<Aabb>,
    /// Box of the whole swept path.
    pub aabb: Aabb,
    /// Largest sagitta margin of any cell.
    pub max_sag: f64,
    /// World-frame footprint centroid at each sample.
    pub centres: Vec<[f64; 2]>,
    /// Vertices per footprint.
    faces_per_sample: usize,
    /// World-frame footprint vertices at each sample, `faces_per_sample` per sample.
    vertices: Vec<[f64; 2]>,
    /// World-frame face normals, `faces_per_sample` per sample.
    normals: Vec<[f64; 2]>,
    /// Face offsets, `faces_per_sample` per sample.
    offsets: Vec<f64>,
    /// Range-maximum table of each cell's speed factor `1 + kappa_max(cell) * radius`.
    speed_factor: RangeMax,
    /// The cells in consecutive runs, straight or not, in order.
    pub runs: Vec<CellRun>,
}

/// Consecutive cells `first..=last` of a [`SampledBody`]: all on one straight piece of the
/// path, or (`straight: None`) all elsewhere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellRun {
    /// First cell.
    pub first: usize,
    /// Last cell.
    pub last: usize,
    /// Box of the run's cell hulls.
    pub aabb: Aabb,
    /// How the footprint moves along a straight run.
    pub straight: Option<Straight>,
}

/// How the footprint moves over a straight run: at arc length `s` it is the footprint of
/// sample `reference` moved by `(s - s_reference) * direction`, at the same heading. So a cell's
/// swept hull is exactly the footprint swept over its span, without a sagitta margin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Straight {
    /// The sample whose footprint the run's positions are measured from.
    pub reference: usize,
    /// Unit direction of travel.
    pub direction: [f64; 2],
}

/// See [`SampledBody::range_motion`].
#[derive(Debug, Clone, Copy)]
pub struct RangeMotion {
    /// The centre sample.
    pub centre: usize,
    /// How far any point of any cell hull in the range can be from the centre footprint.
    pub cell_reach: f64,
    /// How far any footprint point at any sample in the range can be from where it is at the
    /// centre sample.
    pub sample_reach: f64,
}

impl<'a> SampledBody<'a> {
    /// Samples `body` at the uniform step `L / N` of at most `max_step` metres.
    pub fn new(body: &'a Body, max_step: f64) -> SampledBody<'a> {
        SampledBody::on_grid(body, uniform_step(body.path.length(), max_step))
    }

    /// Samples `body` every `step` metres from its start, and at its end (the last cell is
    /// the shorter one).
    ///
    /// When to use: a replanned robot's joined path (its running path, then a detour) with
    /// its running path's step. The grid is fixed from the start, so the part it keeps gets
    /// the samples, and the zones, it had: its stop lines do not move under a vehicle
    /// released up to one.
    pub fn on_grid(body: &'a Body, step: f64) -> SampledBody<'a> {
        let path = &body.path;
        let length = path.length();
        let n = ((length / step - 1e-9).ceil() as usize).max(1);
        let radius = body.footprint.radius();
        let m = body.footprint.vertex_count();
        let mut out = SampledBody {
            body,
            step,
            hulls: Vec::with_capacity(n + 1),
            sag: Vec::with_capacity(n + 1),
            aabbs: Vec::with_capacity(n + 1),
            aabb: [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
            max_sag: 0.0,
            centres: Vec::with_capacity(n + 1),
            faces_per_sample: m,
            vertices: Vec::with_capacity(m * (n + 1)),
            normals: Vec::with_capacity(m * (n + 1)),
            offsets: Vec::with_capacity(m * (n + 1)),
            speed_factor: RangeMax::new(Vec::new()),
            runs: Vec::new(),
        };
        let mut straight_pieces = Vec::with_capacity(n + 1);
        let mut factors = Vec::with_capacity(n + 1);
        let mut points = Vec::with_capacity(4 * m);
        let mut stops = Vec::with_capacity(4);
        for k in 0..=n {
            let s = sample_s(k, n, length, step);
            let pose = path.pose_at(s);
            body.footprint.place_faces(
                &pose,
                &mut out.vertices,
                &mut out.normals,
                &mut out.offsets,
            );
            out.centres
                .push(pose.transform_point(body.footprint.centroid()));
            let (lo, hi) = ((s - 0.5 * step).max(0.0), (s + 0.5 * step).min(length));
            factors.push(1.0 + path.max_abs_curvature(lo, hi) * radius);
            let sag = cell_stops(body, lo, hi, &mut stops);
            let straight = if sag == 0.0 {
                path.straight_piece_holding(lo, hi)
            } else {
                None
            };
            let b = match straight {
                // The footprint at `s` swept from `lo` to `hi`; its hull is only needed
                // where a quadtree leaf meets it, and made then.
                Some(_) => {
                    out.hulls.push(None);
                    let placed = &out.vertices[out.vertices.len() - m..];
                    swept_box(placed, path.tangent_at(s), lo - s, hi - s)
                }
                None => {
                    swept_points(body, &stops, &mut points);
                    out.hulls.push(Some(Box::new(hull_of(body, &points))));
                    points_aabb(&points)
                }
            };
            let b = [b[0] - sag, b[1] - sag, b[2] + sag, b[3] + sag];
            out.aabb = union(&out.aabb, &b);
            out.aabbs.push(b);
            out.sag.push(sag);
            out.max_sag = out.max_sag.max(sag);
            straight_pieces.push(straight);
        }
        out.speed_factor = RangeMax::new(factors);
        out.runs = out.runs_of(&straight_pieces);
        out
    }

    /// Groups the cells into runs of one straight piece each (`pieces[k]`: the straight
    /// piece cell `k` lies on) and runs of the others.
    fn runs_of(&self, pieces: &[Option<usize>]) -> Vec<CellRun> {
        let mut runs: Vec<CellRun> = Vec::new();
        let mut first = 0;
        for k in 0..pieces.len() {
            if k + 1 < pieces.len() && pieces[k + 1] == pieces[k] {
                continue;
            }
            let aabb = self.aabbs[first..=k]
                .iter()
                .fold(self.aabbs[first], |b, c| union(&b, c));
            let straight = pieces[k].map(|_| Straight {
                reference: first,
                direction: self.body.path.tangent_at(self.s(first)),
            });
            runs.push(CellRun {
                first,
                last: k,
                aabb,
                straight,
            });
            first = k + 1;
        }
        runs
    }

    /// The swept hull of cell `k` (made on the spot for a cell on a straight piece).
    pub fn hull(&self, k: usize) -> std::borrow::Cow<'_, WorldPolygon> {
        match &self.hulls[k] {
            Some(hull) => std::borrow::Cow::Borrowed(hull),
            None => {
                let (lo, hi) = self.cell_span(k, k);
                let (mut stops, mut points) = (Vec::new(), Vec::new());
                cell_stops(self.body, lo, hi, &mut stops);
                swept_points(self.body, &stops, &mut points);
                std::borrow::Cow::Owned(hull_of(self.body, &points))
            }
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.hulls.len()
    }

    /// Whether there are no samples (never true for a built path).
    pub fn is_empty(&self) -> bool {
        self.hulls.is_empty()
    }

    /// Arc length of sample `k`.
    pub fn s(&self, k: usize) -> f64 {
        sample_s(k, self.len() - 1, self.body.path.length(), self.step)
    }

    /// The arc-length interval covered by the cells `first..=last`.
    pub fn cell_span(&self, first: usize, last: usize) -> (f64, f64) {
        let length = self.body.path.length();
        (
            (self.s(first) - 0.5 * self.step).max(0.0),
            (self.s(last) + 0.5 * self.step).min(length),
        )
    }

    /// Motion bounds of the samples `first..=last` relative to their centre sample. No
    /// footprint point moves faster than the speed factor per metre of arc length.
    pub fn range_motion(&self, first: usize, last: usize) -> RangeMotion {
        let centre = (first + last) / 2;
        let s = self.s(centre);
        let factor = self.speed_factor.max(first, last);
        let (lo, hi) = self.cell_span(first, last);
        RangeMotion {
            centre,
            cell_reach: (s - lo).max(hi - s) * factor,
            sample_reach: (s - self.s(first)).max(self.s(last) - s) * factor,
        }
    }

    /// World-frame footprint faces at sample `k`.
    pub fn faces(&self, k: usize) -> PlacedFaces<'_> {
        let r = k * self.faces_per_sample..(k + 1) * self.faces_per_sample;
        PlacedFaces {
            vertices: &self.vertices[r.clone()],
            normals: &self.normals[r.clone()],
            offsets: &self.offsets[r],
        }
    }

    /// Whether cell `k` of `self` and cell `l` of `other` may collide:
    /// `dist(H_k, H_l) <= sag_k + sag_l`. The separating-axis value settles most pairs
    /// exactly; parry's exact distance decides the rest.
    #[inline]
    pub fn cells_may_collide(&self, k: usize, other: &SampledBody<'_>, l: usize) -> bool {
        if !aabbs_intersect(&self.aabbs[k], &other.aabbs[l]) {
            return false;
        }
        let margin = self.sag[k] + other.sag[l];
        let (hull_k, hull_l) = (self.hull(k), other.hull(l));
        let sep = hull_k.sat_separation(&hull_l);
        if sep <= 0.0 {
            return true;
        }
        if sep > margin {
            return false;
        }
        hull_k.distance(&hull_l) <= margin
    }
}

/// Fills `stops` with the ends of cell `[lo, hi]` and the path junctions inside it, and
/// returns the cell's sagitta margin: the largest bow of any footprint point from its chord
/// over the junction-free stretches between consecutive stops.
fn cell_stops(body: &Body, lo: f64, hi: f64, stops: &mut Vec<f64>) -> f64 {
    let path = &body.path;
    let radius = body.footprint.radius();
    stops.clear();
    stops.push(lo);
    stops.extend(path.junctions_between(lo, hi));
    stops.push(hi);
    stops
        .windows(2)
        .map(|w| {
            let d = w[1] - w[0];
            d * d / 8.0 * path.second_derivative_bound(w[0], w[1], radius)
        })
        .fold(0.0, f64::max)
}

/// Fills `points` with the footprint's world vertices at every stop.
fn swept_points(body: &Body, stops: &[f64], points: &mut Vec<[f64; 2]>) {
    points.clear();
    for &u in stops {
        body.footprint
            .extend_world_vertices(&body.path.pose_at(u), points);
    }
}

/// The box of `points`, which is that of their convex hull.
fn points_aabb(points: &[[f64; 2]]) -> Aabb {
    points.iter().fold(
        [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ],
        |b, p| {
            [
                b[0].min(p[0]),
                b[1].min(p[1]),
                b[2].max(p[0]),
                b[3].max(p[1]),
            ]
        },
    )
}

/// The box of the polygon `placed` translated by `t * direction` for every `t` in
/// `[back, ahead]`, grown by [`super::straight::TOUCH_TOLERANCE`] against rounding (it only
/// prunes: a box that is slightly too large costs a test, never a cell).
fn swept_box(placed: &[[f64; 2]], direction: [f64; 2], back: f64, ahead: f64) -> Aabb {
    let b = points_aabb(placed);
    let (dx0, dx1) = minmax(back * direction[0], ahead * direction[0]);
    let (dy0, dy1) = minmax(back * direction[1], ahead * direction[1]);
    let grow = super::straight::TOUCH_TOLERANCE;
    [
        b[0] + dx0 - grow,
        b[1] + dy0 - grow,
        b[2] + dx1 + grow,
        b[3] + dy1 + grow,
    ]
}

fn minmax(a: f64, b: f64) -> (f64, f64) {
    (a.min(b), a.max(b))
}

/// The convex hull of a cell's swept footprint points. A footprint always has area, so the
/// hull does too; the fallback keeps the function total for the type system.
fn hull_of(body: &Body, points: &[[f64; 2]]) -> WorldPolygon {
    WorldPolygon::hull(points).unwrap_or_else(|| {
        let p = points.first().copied().unwrap_or([0.0, 0.0]);
        WorldPolygon::hull(&[
            [p[0] - 1e-6, p[1] - 1e-6],
            [p[0] + 1e-6, p[1] - 1e-6],
            [p[0], p[1] + 1e-6],
        ])
        .unwrap_or_else(|| unreachable!("a non-degenerate triangle has a hull: {}", body.id))
    })
}

/// Cells per block of [`RangeMax`].
const RANGE_BLOCK: usize = 16;

/// Range-maximum queries in O(1) plus a scan of at most two blocks, in about 1.5 values of
/// memory per value: a sparse table over the maxima of blocks of [`RANGE_BLOCK`] values (a
/// sparse table over the values themselves would take 8 bytes per value and level, 3 GB for
/// the 25 million cells of a 1000-robot warehouse).
#[derive(Debug, Clone)]
struct RangeMax {
    values: Vec<f64>,
    /// `blocks[j][i]` = max of blocks `i .. i + 2^j`.
    blocks: Vec<Vec<f64>>,
}

impl RangeMax {
    fn new(values: Vec<f64>) -> RangeMax {
        let maxima: Vec<f64> = values
            .chunks(RANGE_BLOCK)
            .map(|c| c.iter().copied().fold(f64::NEG_INFINITY, f64::max))
            .collect();
        let mut blocks = vec![maxima];
        let mut width = 1;
        while 2 * width <= blocks[0].len() {
            let prev = &blocks[blocks.len() - 1];
            let next = (0..prev.len() - width)
                .map(|i| prev[i].max(prev[i + width]))
                .collect();
            blocks.push(next);
            width *= 2;
        }
        RangeMax { values, blocks }
    }

    /// Largest value in `first..=last`.
    fn max(&self, first: usize, last: usize) -> f64 {
        let scan = |from: usize, to: usize| {
            self.values[from..=to]
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let (b0, b1) = (first / RANGE_BLOCK, last / RANGE_BLOCK);
        if b1 <= b0 + 1 {
            return scan(first, last);
        }
        let ends = scan(first, (b0 + 1) * RANGE_BLOCK - 1).max(scan(b1 * RANGE_BLOCK, last));
        let (lo, hi) = (b0 + 1, b1 - 1);
        let level = (usize::BITS - 1 - (hi - lo + 1).leading_zeros()) as usize;
        let row = &self.blocks[level];
        ends.max(row[lo]).max(row[hi + 1 - (1 << level)])
    }
}

/// The uniform step `L / N` of at most `max_step` over `length`.
pub fn uniform_step(length: f64, max_step: f64) -> f64 {
    let n = ((length / max_step).ceil() as usize).max(1);
    length / n as f64
}

/// Arc length of sample `k` of `n` over `length`: `k` steps from the start, the last at the
/// end.
fn sample_s(k: usize, n: usize, length: f64, step: f64) -> f64 {
    if k >= n {
        length
    } else {
        (k as f64 * step).min(length)
    }
}

#[cfg(test)]
mod tests {
    use super::RangeMax;

    #[test]
    fn range_max_matches_a_scan() {
        let values: Vec<f64> = (0..150).map(|i| ((i * 7919) % 31) as f64).collect();
        let table = RangeMax::new(values.clone());
        for first in 0..values.len() {
            for last in first..values.len() {
                let scan = values[first..=last]
                    .iter()
                    .copied()
                    .fold(f64::MIN, f64::max);
                assert_eq!(table.max(first, last), scan, "{first}..={last}");
            }
        }
    }
}
