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
///
/// Only the cells off the straight pieces keep their placed footprint, hull and box; a cell
/// on a straight piece is the run's footprint moved along the run ([`Straight`]), placed on
/// demand. A 1000-robot warehouse has 25 million cells, nearly all on straight aisles.
#[derive(Debug, Clone)]
pub struct SampledBody<'a> {
    /// The body.
    pub body: &'a Body,
    /// Sample step (the last two samples may be closer).
    pub step: f64,
    /// Number of samples.
    samples: usize,
    /// Box of the whole swept path.
    pub aabb: Aabb,
    /// Largest sagitta margin of any cell.
    pub max_sag: f64,
    /// The cells in consecutive runs, straight or not, in order.
    pub runs: Vec<CellRun>,
    /// The cells of the runs that are not straight, a run's from its `slot`.
    curved: CurvedCells,
    /// The reference footprint of each straight run, at the run's `slot`.
    references: PlacedSamples,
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
    /// Where a curved run's cells start in [`CurvedCells`], or where a straight run's
    /// reference footprint is in [`SampledBody::references`].
    slot: usize,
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
    /// The largest speed factor of the run's cells (their curvature bound, 1 on a line).
    pub speed_factor: f64,
}

/// What is kept of each cell off the straight pieces, by slot.
#[derive(Debug, Clone, Default)]
struct CurvedCells {
    /// Swept hull of each cell.
    hulls: Vec<WorldPolygon>,
    /// Sagitta margin of each cell's hull.
    sag: Vec<f64>,
    /// Box of each cell's hull plus its margin.
    aabbs: Vec<Aabb>,
    /// The footprint placed at each sample.
    placed: PlacedSamples,
    /// Range-maximum table of each cell's speed factor `1 + kappa_max(cell) * radius`.
    speed_factor: RangeMax,
}

/// World-frame footprints at a sequence of samples: faces and centroid of each.
#[derive(Debug, Clone, Default)]
pub struct PlacedSamples {
    /// Vertices per footprint.
    faces_per_sample: usize,
    /// Footprint vertices, `faces_per_sample` per sample.
    vertices: Vec<[f64; 2]>,
    /// Face normals, `faces_per_sample` per sample.
    normals: Vec<[f64; 2]>,
    /// Face offsets, `faces_per_sample` per sample.
    offsets: Vec<f64>,
    /// Footprint centroid of each sample.
    centres: Vec<[f64; 2]>,
}

impl PlacedSamples {
    /// Places `body`'s footprint at arc length `s` after the samples already held.
    fn push(&mut self, body: &Body, s: f64) {
        let pose = body.path.pose_at(s);
        self.faces_per_sample = body.footprint.vertex_count();
        body.footprint.place_faces(
            &pose,
            &mut self.vertices,
            &mut self.normals,
            &mut self.offsets,
        );
        self.centres
            .push(pose.transform_point(body.footprint.centroid()));
    }

    /// Forgets every sample (keeping the memory).
    fn clear(&mut self) {
        self.vertices.clear();
        self.normals.clear();
        self.offsets.clear();
        self.centres.clear();
    }

    /// Makes sample `i` of `from`, moved by `shift`, this one's only sample.
    fn copy_moved(&mut self, from: &PlacedSamples, i: usize, shift: [f64; 2]) {
        self.clear();
        self.faces_per_sample = from.faces_per_sample;
        let faces = from.faces(i);
        let moved = |p: &[f64; 2]| [p[0] + shift[0], p[1] + shift[1]];
        self.vertices.extend(faces.vertices.iter().map(moved));
        self.normals.extend_from_slice(faces.normals);
        let along = |n: &[f64; 2]| n[0] * shift[0] + n[1] * shift[1];
        let offsets = faces.offsets.iter().zip(faces.normals);
        self.offsets.extend(offsets.map(|(o, n)| o + along(n)));
        self.centres.push(moved(&from.centre(i)));
    }

    /// Faces of sample `i`.
    pub fn faces(&self, i: usize) -> PlacedFaces<'_> {
        let r = i * self.faces_per_sample..(i + 1) * self.faces_per_sample;
        PlacedFaces {
            vertices: &self.vertices[r.clone()],
            normals: &self.normals[r.clone()],
            offsets: &self.offsets[r],
        }
    }

    /// Footprint centroid of sample `i`.
    pub fn centre(&self, i: usize) -> [f64; 2] {
        self.centres[i]
    }

    /// The vertices of sample `i`.
    fn vertices(&self, i: usize) -> &[[f64; 2]] {
        self.faces(i).vertices
    }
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
        let n = ((body.path.length() / step - 1e-9).ceil() as usize).max(1);
        let mut out = SampledBody {
            body,
            step,
            samples: n + 1,
            aabb: [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
            max_sag: 0.0,
            runs: Vec::new(),
            curved: CurvedCells::default(),
            references: PlacedSamples::default(),
        };
        let mut factors = Vec::new();
        let mut cell = CellScratch::default();
        let mut k = 0;
        while k <= n {
            let (lo, hi) = out.cell_span(k, k);
            let sag = cell_stops(body, lo, hi, &mut cell.stops);
            let piece = if sag == 0.0 {
                body.path.straight_piece_holding(lo, hi)
            } else {
                None
            };
            k = match piece {
                Some(piece) => out.push_straight_run(k, piece),
                None => {
                    out.push_curved_cell(k, sag, &mut cell, &mut factors);
                    k + 1
                }
            };
        }
        out.curved.speed_factor = RangeMax::new(factors);
        out
    }

    /// Appends the run of the cells from `first` on the straight piece `piece`; returns the
    /// cell after it. Every cell from `first` whose span ends short of the piece's end junction
    /// lies on it.
    fn push_straight_run(&mut self, first: usize, piece: usize) -> usize {
        let path = &self.body.path;
        let on_piece = |k: usize| {
            let (lo, hi) = self.cell_span(k, k);
            path.straight_piece_holding(lo, hi) == Some(piece)
        };
        let last = first + partition(first..self.samples, on_piece) - 1;
        let s = self.s(first);
        let (lo, hi) = self.cell_span(first, last);
        let direction = path.tangent_at(s);
        let slot = self.references.centres.len();
        self.references.push(self.body, s);
        let aabb = swept_box(self.references.vertices(slot), direction, lo - s, hi - s);
        let radius = self.body.footprint.radius();
        self.push_run(CellRun {
            first,
            last,
            aabb,
            straight: Some(Straight {
                reference: first,
                direction,
                speed_factor: 1.0 + path.max_abs_curvature(lo, hi) * radius,
            }),
            slot,
        });
        last + 1
    }

    /// Samples cell `k` off the straight pieces (`cell.stops` holds its stops, `sag` its
    /// margin), appending it to the curved run before it or starting one.
    fn push_curved_cell(
        &mut self,
        k: usize,
        sag: f64,
        cell: &mut CellScratch,
        factors: &mut Vec<f64>,
    ) {
        let (body, path) = (self.body, &self.body.path);
        let (lo, hi) = self.cell_span(k, k);
        factors.push(1.0 + path.max_abs_curvature(lo, hi) * body.footprint.radius());
        self.curved.placed.push(body, self.s(k));
        swept_points(body, &cell.stops, &mut cell.points);
        self.curved.hulls.push(hull_of(body, &cell.points));
        let b = points_aabb(&cell.points);
        let b = [b[0] - sag, b[1] - sag, b[2] + sag, b[3] + sag];
        self.curved.aabbs.push(b);
        self.curved.sag.push(sag);
        self.max_sag = self.max_sag.max(sag);
        match self.runs.last_mut() {
            Some(run) if run.straight.is_none() => {
                run.last = k;
                run.aabb = union(&run.aabb, &b);
                self.aabb = union(&self.aabb, &b);
            }
            _ => self.push_run(CellRun {
                first: k,
                last: k,
                aabb: b,
                straight: None,
                slot: self.curved.sag.len() - 1,
            }),
        }
    }

    fn push_run(&mut self, run: CellRun) {
        self.aabb = union(&self.aabb, &run.aabb);
        self.runs.push(run);
    }

    /// The run holding cell `k`.
    pub fn run_of(&self, k: usize) -> &CellRun {
        let i = self.runs.partition_point(|r| r.last < k);
        &self.runs[i.min(self.runs.len() - 1)]
    }

    /// Where cell `k` of the curved run `run` is kept.
    fn curved_slot(run: &CellRun, k: usize) -> usize {
        run.slot + (k - run.first)
    }

    /// The swept hull of cell `k` (made on the spot for a cell on a straight piece).
    pub fn hull(&self, k: usize) -> std::borrow::Cow<'_, WorldPolygon> {
        let run = self.run_of(k);
        if run.straight.is_none() {
            return std::borrow::Cow::Borrowed(&self.curved.hulls[Self::curved_slot(run, k)]);
        }
        let (lo, hi) = self.cell_span(k, k);
        let (mut stops, mut points) = (Vec::new(), Vec::new());
        cell_stops(self.body, lo, hi, &mut stops);
        swept_points(self.body, &stops, &mut points);
        std::borrow::Cow::Owned(hull_of(self.body, &points))
    }

    /// Sagitta margin of cell `k`'s hull (0 on a straight piece).
    pub fn sag(&self, k: usize) -> f64 {
        let run = self.run_of(k);
        match run.straight {
            Some(_) => 0.0,
            None => self.curved.sag[Self::curved_slot(run, k)],
        }
    }

    /// Box of cell `k`'s hull plus its margin.
    pub fn cell_aabb(&self, k: usize) -> Aabb {
        let run = self.run_of(k);
        match run.straight {
            Some(line) => {
                let s = self.s(line.reference);
                let (lo, hi) = self.cell_span(k, k);
                swept_box(
                    self.references.vertices(run.slot),
                    line.direction,
                    lo - s,
                    hi - s,
                )
            }
            None => self.curved.aabbs[Self::curved_slot(run, k)],
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples
    }

    /// Whether there are no samples (never true for a built path).
    pub fn is_empty(&self) -> bool {
        self.samples == 0
    }

    /// Arc length of sample `k`.
    pub fn s(&self, k: usize) -> f64 {
        sample_s(k, self.samples - 1, self.body.path.length(), self.step)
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
        let factor = self.speed_factor(first, last);
        let (lo, hi) = self.cell_span(first, last);
        RangeMotion {
            centre,
            cell_reach: (s - lo).max(hi - s) * factor,
            sample_reach: (s - self.s(first)).max(self.s(last) - s) * factor,
        }
    }

    /// Largest speed factor of the cells `first..=last`, over every run they span.
    fn speed_factor(&self, first: usize, last: usize) -> f64 {
        let from = self.runs.partition_point(|r| r.last < first);
        self.runs[from..]
            .iter()
            .take_while(|r| r.first <= last)
            .map(|run| match run.straight {
                Some(line) => line.speed_factor,
                None => self.curved.speed_factor.max(
                    Self::curved_slot(run, first.max(run.first)),
                    Self::curved_slot(run, last.min(run.last)),
                ),
            })
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The footprint at the reference sample of the straight run `run`.
    pub fn reference_faces(&self, run: &CellRun) -> PlacedFaces<'_> {
        self.references.faces(run.slot)
    }

    /// The footprint's faces at sample `k`: a kept one's, or (on a straight piece) its run's
    /// reference footprint moved along the run, written to `scratch`.
    pub fn faces_at<'s>(&'s self, k: usize, scratch: &'s mut PlacedSamples) -> PlacedFaces<'s> {
        let run = self.run_of(k);
        match run.straight {
            Some(line) => {
                scratch.copy_moved(&self.references, run.slot, self.shift(line, k));
                scratch.faces(0)
            }
            None => self.curved.placed.faces(Self::curved_slot(run, k)),
        }
    }

    /// The footprint centroid at sample `k`.
    pub fn centre(&self, k: usize) -> [f64; 2] {
        let run = self.run_of(k);
        match run.straight {
            Some(line) => {
                let (c, shift) = (self.references.centre(run.slot), self.shift(line, k));
                [c[0] + shift[0], c[1] + shift[1]]
            }
            None => self.curved.placed.centre(Self::curved_slot(run, k)),
        }
    }

    /// How far the footprint at sample `k` of the straight run `line` is from its reference.
    fn shift(&self, line: Straight, k: usize) -> [f64; 2] {
        let t = self.s(k) - self.s(line.reference);
        [t * line.direction[0], t * line.direction[1]]
    }

    /// Whether cell `k` of `self` and cell `l` of `other` may collide:
    /// `dist(H_k, H_l) <= sag_k + sag_l`. The separating-axis value settles most pairs
    /// exactly; parry's exact distance decides the rest.
    #[inline]
    pub fn cells_may_collide(&self, k: usize, other: &SampledBody<'_>, l: usize) -> bool {
        if !aabbs_intersect(&self.cell_aabb(k), &other.cell_aabb(l)) {
            return false;
        }
        let margin = self.sag(k) + other.sag(l);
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

/// Buffers reused from cell to cell while sampling.
#[derive(Default)]
struct CellScratch {
    stops: Vec<f64>,
    points: Vec<[f64; 2]>,
}

/// How many indices at the front of `range` satisfy `below` (which holds on a prefix).
pub fn partition(range: std::ops::Range<usize>, below: impl Fn(usize) -> bool) -> usize {
    let (mut lo, mut hi) = (range.start, range.end);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if below(mid) {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    lo - range.start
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
#[derive(Debug, Clone, Default)]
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
    use super::{RangeMax, SampledBody, cell_stops};
    use kinofleet_shared::Fleet;

    /// The runs skip the test of each inner cell of a straight piece. Testing every cell
    /// alone (no sagitta margin, and on a straight piece short of its end junction) puts
    /// each in the run it is in: curved runs hold exactly the cells failing it, a straight
    /// run's cells all lie on one piece, and neighbouring runs differ.
    #[test]
    fn runs_hold_the_cells_testing_each_cell_alone_finds() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenarios");
        let mut straight_cells = 0;
        for entry in std::fs::read_dir(dir).expect("bundled scenarios") {
            let path = entry.expect("entry").path();
            let fleet = Fleet::load(&path).expect("bundled scenario");
            for (_, body) in fleet.bodies() {
                let sampled = SampledBody::new(body, 0.05);
                let mut stops = Vec::new();
                let alone = |k: usize, stops: &mut Vec<f64>| {
                    let (lo, hi) = sampled.cell_span(k, k);
                    let sag = cell_stops(body, lo, hi, stops);
                    (sag == 0.0)
                        .then(|| body.path.straight_piece_holding(lo, hi))
                        .flatten()
                };
                let mut next = 0;
                for (i, run) in sampled.runs.iter().enumerate() {
                    assert_eq!(run.first, next, "{}: runs cover the cells", path.display());
                    let pieces: Vec<Option<usize>> = (run.first..=run.last)
                        .map(|k| alone(k, &mut stops))
                        .collect();
                    assert!(pieces.iter().all(|p| *p == pieces[0]), "{}", path.display());
                    assert_eq!(pieces[0].is_some(), run.straight.is_some());
                    if i > 0 {
                        assert_ne!(alone(run.first - 1, &mut stops), pieces[0]);
                    }
                    straight_cells += pieces.iter().filter(|p| p.is_some()).count();
                    next = run.last + 1;
                }
                assert_eq!(next, sampled.len(), "{}", path.display());
            }
        }
        assert!(straight_cells > 100_000, "{straight_cells}");
    }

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
