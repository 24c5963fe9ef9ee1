//! Footprints, obstacle polygons and overlap queries. This is the only module that touches
//! parry2d; everything else talks in [`Pose`]s and plain vertex lists, so a parry upgrade (or a
//! move to its glam-based line) stays local to this file.
//!
//! When to use: [`Footprint::distance`] for clearance (zero when touching or overlapping),
//! [`Footprint::overlaps`] for `shared/FORMATS.md`'s "overlap with positive area", and
//! [`ObstaclePolygon::touches`] for static obstacles, where touching already counts.

mod polygon;

pub use polygon::{ObstacleError, ObstaclePolygon};

use crate::path::Pose;
use parry2d_f64::math::{Isometry, Point, Vector};
use parry2d_f64::query;
use parry2d_f64::shape::ConvexPolygon;

/// Penetration depth (metres) below which two shapes count as touching, not overlapping.
pub const OVERLAP_TOLERANCE: f64 = 1e-9;
/// Most vertices a footprint or static obstacle may have (a limit of this implementation).
pub const MAX_POLYGON_VERTICES: usize = 256;
/// Largest supported footprint vertex coordinate, metres (body frame).
pub const MAX_FOOTPRINT_EXTENT: f64 = 1e4;

/// Why a footprint polygon is unusable. `vertex` indexes the footprint list.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FootprintError {
    /// Fewer than 3 vertices.
    #[error("footprint needs at least 3 vertices, got {got}")]
    TooFewVertices {
        /// Count given.
        got: usize,
    },
    /// More than [`MAX_POLYGON_VERTICES`] vertices.
    #[error("footprint has {got} vertices; at most {MAX_POLYGON_VERTICES} are supported")]
    TooManyVertices {
        /// Count given.
        got: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("footprint[{vertex}] is not finite")]
    NonFinite {
        /// Vertex index.
        vertex: usize,
    },
    /// A coordinate beyond [`MAX_FOOTPRINT_EXTENT`].
    #[error(
        "footprint[{vertex}] is farther than {MAX_FOOTPRINT_EXTENT} m from the reference point"
    )]
    OutOfRange {
        /// Vertex index.
        vertex: usize,
    },
    /// Two consecutive vertices coincide.
    #[error("footprint[{vertex}] repeats the previous vertex")]
    RepeatedVertex {
        /// Vertex index.
        vertex: usize,
    },
    /// Zero area.
    #[error("footprint has zero area")]
    Degenerate,
    /// Vertices are listed clockwise.
    #[error("footprint is clockwise; `shared/FORMATS.md` requires counter-clockwise vertices")]
    Clockwise,
    /// The polygon turns the wrong way at a vertex (or winds more than once).
    #[error("footprint is not convex at footprint[{vertex}]")]
    NotConvex {
        /// Vertex index.
        vertex: usize,
    },
}

/// A convex robot or obstacle footprint in its body frame.
#[derive(Debug, Clone)]
pub struct Footprint {
    vertices: Vec<[f64; 2]>,
    /// Unit outward normal of edge `i` (from vertex `i` to `i + 1`), body frame.
    normals: Vec<[f64; 2]>,
    shape: ConvexPolygon,
    radius: f64,
    centroid: [f64; 2],
    inner_radius: f64,
    outer_radius: f64,
}

/// A footprint's placement in the world, ready for repeated queries.
#[derive(Debug, Clone, Copy)]
pub struct Placement(Isometry<f64>);

impl Placement {
    /// The placement of a body at `pose`.
    pub fn at(pose: &Pose) -> Placement {
        Placement(Isometry::new(Vector::new(pose.x, pose.y), pose.theta))
    }
}

impl Footprint {
    /// A footprint from counter-clockwise convex vertices.
    pub fn new(vertices: &[[f64; 2]]) -> Result<Footprint, FootprintError> {
        check_convex_ccw(vertices)?;
        let points = vertices.iter().map(|v| Point::new(v[0], v[1])).collect();
        // Collinear vertices are allowed by `shared/FORMATS.md`; parry drops them.
        let shape =
            ConvexPolygon::from_convex_polyline(points).ok_or(FootprintError::Degenerate)?;
        let radius = vertices
            .iter()
            .map(|v| v[0].hypot(v[1]))
            .fold(0.0, f64::max);
        let n = vertices.len();
        let normals = (0..n)
            .map(|i| {
                let (a, b) = (vertices[i], vertices[(i + 1) % n]);
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let len = dx.hypot(dy);
                [dy / len, -dx / len]
            })
            .collect();
        let centroid = polygon_centroid(vertices);
        let inner_radius = vertices
            .iter()
            .zip(&normals)
            .map(|(v, n): (&[f64; 2], &[f64; 2])| {
                n[0] * (v[0] - centroid[0]) + n[1] * (v[1] - centroid[1])
            })
            .fold(f64::INFINITY, f64::min);
        let outer_radius = vertices
            .iter()
            .map(|v| (v[0] - centroid[0]).hypot(v[1] - centroid[1]))
            .fold(0.0, f64::max);
        Ok(Footprint {
            vertices: vertices.to_vec(),
            normals,
            shape,
            radius,
            centroid,
            inner_radius,
            outer_radius,
        })
    }

    /// The footprint grown outward by `margin` metres: every edge moved out along its normal,
    /// corners mitred. It contains every point within `margin` of this footprint.
    ///
    /// When to use: planning with a tracking-error budget. A robot whose footprint vertices
    /// all stay within `margin` of where its setpoint puts them lies inside the grown
    /// footprint at the setpoint, so zones computed with grown footprints keep real robots
    /// apart while they track within the budget.
    pub fn grown(&self, margin: f64) -> Result<Footprint, FootprintError> {
        if !(0.0..=MAX_FOOTPRINT_EXTENT).contains(&margin) {
            return Err(FootprintError::OutOfRange { vertex: 0 });
        }
        if margin == 0.0 {
            return Ok(self.clone());
        }
        let n = self.vertices.len();
        let vertices: Vec<[f64; 2]> = (0..n)
            .map(|i| {
                let (a, b) = (self.normals[(i + n - 1) % n], self.normals[i]);
                let v = self.vertices[i];
                let cross = a[0] * b[1] - a[1] * b[0];
                if cross.abs() < 1e-9 {
                    // Collinear edges: move the vertex straight out.
                    return [v[0] + margin * b[0], v[1] + margin * b[1]];
                }
                // Intersection of the two offset edge lines n . p = n . v + margin; the
                // mitre vector w solves a . w = b . w = margin.
                let w = [
                    margin * (b[1] - a[1]) / cross,
                    margin * (a[0] - b[0]) / cross,
                ];
                [v[0] + w[0], v[1] + w[1]]
            })
            .collect();
        Footprint::new(&vertices)
    }

    /// Body-frame vertices as given.
    pub fn vertices(&self) -> &[[f64; 2]] {
        &self.vertices
    }

    /// Largest distance of a vertex from the body origin (the path's reference point): no
    /// footprint point moves faster than `v * (1 + |kappa| * radius)`.
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// World-frame vertices at `pose`.
    pub fn world_vertices(&self, pose: &Pose) -> Vec<[f64; 2]> {
        let mut out = Vec::with_capacity(self.vertices.len());
        self.extend_world_vertices(pose, &mut out);
        out
    }

    /// Appends the world-frame vertices at `pose` to `out` (what [`Pose::transform_point`]
    /// gives for each, with one sine and cosine).
    ///
    /// When to use: many placements in a loop, without a vector for each.
    pub fn extend_world_vertices(&self, pose: &Pose, out: &mut Vec<[f64; 2]>) {
        let (s, c) = pose.theta.sin_cos();
        out.extend(
            self.vertices
                .iter()
                .map(|p| [pose.x + c * p[0] - s * p[1], pose.y + s * p[0] + c * p[1]]),
        );
    }

    /// World-frame axis-aligned bounding box `[min_x, min_y, max_x, max_y]` at `pose`.
    pub fn world_aabb(&self, pose: &Pose) -> [f64; 4] {
        let mut b = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for v in &self.vertices {
            let w = pose.transform_point(*v);
            b = [
                b[0].min(w[0]),
                b[1].min(w[1]),
                b[2].max(w[0]),
                b[3].max(w[1]),
            ];
        }
        b
    }

    /// Area centroid, body frame.
    pub fn centroid(&self) -> [f64; 2] {
        self.centroid
    }

    /// Radius of a disk around the centroid inside the footprint.
    pub fn inner_radius(&self) -> f64 {
        self.inner_radius
    }

    /// Radius of the disk around the centroid containing the footprint.
    pub fn outer_radius(&self) -> f64 {
        self.outer_radius
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.vertices.len()
    }

    /// Appends the world-frame vertices, face normals and face offsets at `pose` to the given
    /// buffers (one entry per vertex each), for [`sat_separation`].
    pub fn place_faces(
        &self,
        pose: &Pose,
        vertices: &mut Vec<[f64; 2]>,
        normals: &mut Vec<[f64; 2]>,
        offsets: &mut Vec<f64>,
    ) {
        let (sin, cos) = pose.theta.sin_cos();
        for (v, n) in self.vertices.iter().zip(&self.normals) {
            let w = pose.transform_point(*v);
            let nw = [cos * n[0] - sin * n[1], sin * n[0] + cos * n[1]];
            vertices.push(w);
            normals.push(nw);
            offsets.push(nw[0] * w[0] + nw[1] * w[1]);
        }
    }

    /// Distance between two placed footprints; 0 when they touch or overlap.
    pub fn distance(a: &Footprint, pa: &Placement, b: &Footprint, pb: &Placement) -> f64 {
        // Convex polygon pairs are always supported by parry's dispatcher.
        query::distance(&pa.0, &a.shape, &pb.0, &b.shape).unwrap_or(0.0)
    }

    /// Whether two placed footprints overlap with positive area (touching is not overlap).
    ///
    /// parry's boolean intersection test decides contact; the separating-axis value over both
    /// polygons' face normals (exact in 2D) then tells positive-area overlap from touching.
    /// parry 0.25's polygon `contact` query is not used: it reports zero depth for deep
    /// overlaps (see the regression test below).
    pub fn overlaps(a: &Footprint, pa: &Placement, b: &Footprint, pb: &Placement) -> bool {
        match query::intersection_test(&pa.0, &a.shape, &pb.0, &b.shape) {
            Ok(false) => false,
            Ok(true) => Footprint::separation(a, pa, b, pb) < -OVERLAP_TOLERANCE,
            // Unsupported cannot happen for convex polygons; fail safe.
            Err(_) => true,
        }
    }

    /// Separating-axis value of two placed footprints (see [`sat_separation`]), computed
    /// without allocating.
    pub fn separation(a: &Footprint, pa: &Placement, b: &Footprint, pb: &Placement) -> f64 {
        fn one_way(a: &Footprint, pa: &Placement, b: &Footprint, pb: &Placement) -> f64 {
            let mut best = f64::NEG_INFINITY;
            for (v, n) in a.vertices.iter().zip(&a.normals) {
                let origin = pa.0 * Point::new(v[0], v[1]);
                let normal = pa.0.rotation * Vector::new(n[0], n[1]);
                let min_b = b
                    .vertices
                    .iter()
                    .map(|w| normal.dot(&((pb.0 * Point::new(w[0], w[1])) - origin)))
                    .fold(f64::INFINITY, f64::min);
                best = best.max(min_b);
            }
            best
        }
        one_way(a, pa, b, pb).max(one_way(b, pb, a, pa))
    }
}

/// A convex polygon in the world frame (for example a footprint's swept hull), with the
/// face data the separating-axis test needs and a parry shape for exact distances.
#[derive(Debug, Clone)]
pub struct WorldPolygon {
    shape: ConvexPolygon,
    offsets: Vec<f64>,
}

impl WorldPolygon {
    /// The convex hull of `points`, or `None` if it has no area.
    pub fn hull(points: &[[f64; 2]]) -> Option<WorldPolygon> {
        let hull = convex_hull(points);
        let shape = ConvexPolygon::from_convex_polyline(
            hull.iter().map(|p| Point::new(p[0], p[1])).collect(),
        )?;
        let offsets = shape
            .points()
            .iter()
            .zip(shape.normals())
            .map(|(p, n)| n.x * p.x + n.y * p.y)
            .collect();
        Some(WorldPolygon { shape, offsets })
    }

    /// Axis-aligned bounding box `[min_x, min_y, max_x, max_y]`.
    pub fn aabb(&self) -> [f64; 4] {
        let mut b = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for p in self.shape.points() {
            b = [b[0].min(p.x), b[1].min(p.y), b[2].max(p.x), b[3].max(p.y)];
        }
        b
    }

    /// Separating-axis value of two world polygons (see [`sat_separation`]).
    pub fn sat_separation(&self, other: &WorldPolygon) -> f64 {
        fn one_way(a: &WorldPolygon, b: &WorldPolygon) -> f64 {
            let mut best = f64::NEG_INFINITY;
            for (n, off) in a.shape.normals().iter().zip(&a.offsets) {
                let mut min_b = f64::INFINITY;
                for v in b.shape.points() {
                    min_b = min_b.min(n.x * v.x + n.y * v.y);
                }
                best = best.max(min_b - off);
            }
            best
        }
        one_way(self, other).max(one_way(other, self))
    }

    /// Exact distance between two world polygons; 0 when they touch or overlap.
    pub fn distance(&self, other: &WorldPolygon) -> f64 {
        let identity = Isometry::identity();
        query::distance(&identity, &self.shape, &identity, &other.shape).unwrap_or(0.0)
    }
}

/// Convex hull (Andrew's monotone chain), counter-clockwise, without collinear points.
pub fn convex_hull(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut pts = points.to_vec();
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// World-frame faces of a placed convex polygon (see [`Footprint::place_faces`]).
#[derive(Debug, Clone, Copy)]
pub struct PlacedFaces<'a> {
    /// Vertices, counter-clockwise.
    pub vertices: &'a [[f64; 2]],
    /// Unit outward normal of each edge.
    pub normals: &'a [[f64; 2]],
    /// `normal . vertex` of each edge.
    pub offsets: &'a [f64],
}

/// Separating-axis value of two placed convex polygons over all their face normals.
///
/// When it is `<= 0` the polygons touch or overlap (in 2D the face normals of two convex
/// polygons are a complete set of candidate axes); when positive it is a lower bound on their
/// distance (exact unless the closest features are two vertices). So `> eps` proves a
/// clearance above `eps` and `<= 0` proves contact, leaving only `(0, eps]` to an exact
/// distance query.
pub fn sat_separation(a: &PlacedFaces<'_>, b: &PlacedFaces<'_>) -> f64 {
    // Rectangles and other quadrilaterals are the common footprint: a fixed-size copy lets
    // the compiler unroll both loops.
    if let (Ok(av), Ok(an), Ok(ao), Ok(bv), Ok(bn), Ok(bo)) = (
        <&[[f64; 2]; 4]>::try_from(a.vertices),
        <&[[f64; 2]; 4]>::try_from(a.normals),
        <&[f64; 4]>::try_from(a.offsets),
        <&[[f64; 2]; 4]>::try_from(b.vertices),
        <&[[f64; 2]; 4]>::try_from(b.normals),
        <&[f64; 4]>::try_from(b.offsets),
    ) {
        return one_way(an, ao, bv).max(one_way(bn, bo, av));
    }
    one_way(a.normals, a.offsets, b.vertices).max(one_way(b.normals, b.offsets, a.vertices))
}

/// Largest separation of `vertices` beyond the faces `(normals, offsets)`.
#[inline(always)]
fn one_way(normals: &[[f64; 2]], offsets: &[f64], vertices: &[[f64; 2]]) -> f64 {
    let mut best = f64::NEG_INFINITY;
    for (n, off) in normals.iter().zip(offsets) {
        let mut min_b = f64::INFINITY;
        for v in vertices {
            min_b = min_b.min(n[0] * v[0] + n[1] * v[1]);
        }
        best = best.max(min_b - off);
    }
    best
}

/// Area centroid of a simple polygon with non-zero area.
fn polygon_centroid(vertices: &[[f64; 2]]) -> [f64; 2] {
    let n = vertices.len();
    let (mut a2, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (p, q) = (vertices[i], vertices[(i + 1) % n]);
        let cross = p[0] * q[1] - q[0] * p[1];
        a2 += cross;
        cx += (p[0] + q[0]) * cross;
        cy += (p[1] + q[1]) * cross;
    }
    [cx / (3.0 * a2), cy / (3.0 * a2)]
}

/// Checks `shared/FORMATS.md`'s footprint rule: at least 3 finite vertices, convex, counter-clockwise.
fn check_convex_ccw(vertices: &[[f64; 2]]) -> Result<(), FootprintError> {
    let n = vertices.len();
    if n < 3 {
        return Err(FootprintError::TooFewVertices { got: n });
    }
    if n > MAX_POLYGON_VERTICES {
        return Err(FootprintError::TooManyVertices { got: n });
    }
    if let Some(vertex) = vertices
        .iter()
        .position(|v| !(v[0].is_finite() && v[1].is_finite()))
    {
        return Err(FootprintError::NonFinite { vertex });
    }
    if let Some(vertex) = vertices
        .iter()
        .position(|v| v[0].abs() > MAX_FOOTPRINT_EXTENT || v[1].abs() > MAX_FOOTPRINT_EXTENT)
    {
        return Err(FootprintError::OutOfRange { vertex });
    }
    let edge = |i: usize| {
        let (a, b) = (vertices[i], vertices[(i + 1) % n]);
        [b[0] - a[0], b[1] - a[1]]
    };
    for i in 0..n {
        let e = edge(i);
        if e[0].hypot(e[1]) <= 1e-12 {
            return Err(FootprintError::RepeatedVertex {
                vertex: (i + 1) % n,
            });
        }
    }
    let area2: f64 = (0..n)
        .map(|i| {
            let (a, b) = (vertices[i], vertices[(i + 1) % n]);
            a[0] * b[1] - a[1] * b[0]
        })
        .sum();
    let scale = vertices
        .iter()
        .map(|v| v[0].abs().max(v[1].abs()))
        .fold(1.0, f64::max);
    if area2.abs() <= 1e-12 * scale * scale {
        return Err(FootprintError::Degenerate);
    }
    let orientation = area2.signum();
    let mut turning = 0.0;
    for i in 0..n {
        let (e0, e1) = (edge((i + n - 1) % n), edge(i));
        let cross = e0[0] * e1[1] - e0[1] * e1[0];
        let dot = e0[0] * e1[0] + e0[1] * e1[1];
        let tol = 1e-12 * e0[0].hypot(e0[1]) * e1[0].hypot(e1[1]);
        if cross * orientation < -tol {
            return Err(FootprintError::NotConvex { vertex: i });
        }
        turning += cross.atan2(dot);
    }
    // A convex simple polygon turns exactly once; a star-shaped winding turns more.
    if (turning.abs() - std::f64::consts::TAU).abs() > 1e-6 {
        return Err(FootprintError::NotConvex { vertex: 0 });
    }
    if orientation < 0.0 {
        return Err(FootprintError::Clockwise);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const RECT: [[f64; 2]; 4] = [[-0.2, -0.3], [0.8, -0.3], [0.8, 0.3], [-0.2, 0.3]];

    #[test]
    fn grown_rectangle_moves_every_edge_out_by_the_margin() {
        let grown = Footprint::new(&RECT)
            .expect("valid")
            .grown(0.05)
            .expect("grows");
        let expected = [[-0.25, -0.35], [0.85, -0.35], [0.85, 0.35], [-0.25, 0.35]];
        for (got, want) in grown.vertices().iter().zip(expected) {
            assert!((got[0] - want[0]).abs() < 1e-12 && (got[1] - want[1]).abs() < 1e-12);
        }
    }

    #[test]
    fn grown_footprint_contains_every_displacement_within_the_margin() {
        // A hexagon with a collinear vertex: each vertex of the original displaced by up to
        // the margin in any direction stays inside (or on) the grown polygon.
        let hexagon = [
            [0.0, -0.3],
            [0.4, -0.3],
            [0.8, -0.3],
            [1.0, 0.0],
            [0.6, 0.4],
            [-0.2, 0.2],
        ];
        let base = Footprint::new(&hexagon).expect("valid");
        let margin = 0.1;
        let grown = base.grown(margin).expect("grows");
        let (gv, gn) = (grown.vertices(), &grown.normals);
        for v in base.vertices() {
            for k in 0..64 {
                let a = k as f64 * std::f64::consts::TAU / 64.0;
                let p = [v[0] + margin * a.cos(), v[1] + margin * a.sin()];
                for (q, n) in gv.iter().zip(gn) {
                    let outside = n[0] * (p[0] - q[0]) + n[1] * (p[1] - q[1]);
                    assert!(outside <= 1e-12, "{p:?} is {outside} m outside");
                }
            }
        }
        assert!(base.grown(-0.1).is_err() && base.grown(f64::NAN).is_err());
    }

    #[test]
    fn rectangle_is_accepted_and_clockwise_is_rejected() {
        assert!(Footprint::new(&RECT).is_ok());
        let mut cw = RECT;
        cw.reverse();
        assert_eq!(Footprint::new(&cw).err(), Some(FootprintError::Clockwise));
    }

    #[test]
    fn non_convex_and_self_winding_polygons_are_rejected() {
        let dart = [[0.0, 0.0], [2.0, 0.0], [1.0, 0.2], [1.0, 2.0]];
        assert!(matches!(
            Footprint::new(&dart),
            Err(FootprintError::NotConvex { .. })
        ));
        // pentagram: every turn is left, but it winds twice
        let star: Vec<[f64; 2]> = (0..5)
            .map(|k| {
                let a = k as f64 * 4.0 * std::f64::consts::PI / 5.0;
                [a.cos(), a.sin()]
            })
            .collect();
        assert!(matches!(
            Footprint::new(&star),
            Err(FootprintError::NotConvex { .. })
        ));
    }

    #[test]
    fn sat_separation_is_exact_for_face_separation_and_signals_contact() {
        let f = Footprint::new(&RECT).expect("valid");
        let faces = |pose: Pose| {
            let (mut v, mut n, mut o) = (Vec::new(), Vec::new(), Vec::new());
            f.place_faces(&pose, &mut v, &mut n, &mut o);
            (v, n, o)
        };
        let a = faces(Pose::new(0.0, 0.0, 0.0));
        type Faces = (Vec<[f64; 2]>, Vec<[f64; 2]>, Vec<f64>);
        fn view(x: &Faces) -> PlacedFaces<'_> {
            PlacedFaces {
                vertices: &x.0,
                normals: &x.1,
                offsets: &x.2,
            }
        }
        for (pose, expect_contact) in [
            (Pose::new(0.0, 1.0, 0.0), false),
            (Pose::new(0.0, 0.5, 0.7), true),
            (Pose::new(1.6, 0.9, 0.785), false),
        ] {
            let b = faces(pose);
            let sep = sat_separation(&view(&a), &view(&b));
            let dist = Footprint::distance(
                &f,
                &Placement::at(&Pose::new(0.0, 0.0, 0.0)),
                &f,
                &Placement::at(&pose),
            );
            assert_eq!(sep <= 0.0, expect_contact, "{pose:?}: sep {sep}");
            assert!(sep <= dist + 1e-12, "{pose:?}: sep {sep} > dist {dist}");
        }
    }

    #[test]
    fn rectangle_disks_are_its_incircle_and_circumcircle() {
        let f = Footprint::new(&RECT).expect("valid");
        let c = f.centroid();
        assert!((c[0] - 0.3).abs() < 1e-12 && c[1].abs() < 1e-12);
        assert!((f.inner_radius() - 0.3).abs() < 1e-12);
        assert!((f.outer_radius() - 0.5f64.hypot(0.3)).abs() < 1e-12);
    }

    #[test]
    fn hull_of_two_offset_rectangles_is_their_sweep() {
        let f = Footprint::new(&RECT).expect("valid");
        let mut points = f.world_vertices(&Pose::new(0.0, 0.0, 0.0));
        points.extend(f.world_vertices(&Pose::new(1.0, 0.0, 0.0)));
        let hull = convex_hull(&points);
        assert_eq!(hull.len(), 4, "{hull:?}");
        let w = WorldPolygon::hull(&points).expect("area");
        assert_eq!(w.aabb(), [-0.2, -0.3, 1.8, 0.3]);
        let far = WorldPolygon::hull(&f.world_vertices(&Pose::new(3.8, 0.0, 0.0))).expect("area");
        assert!((w.distance(&far) - 1.8).abs() < 1e-12);
        assert!((w.sat_separation(&far) - 1.8).abs() < 1e-12);
    }

    #[test]
    fn deep_overlap_is_detected_although_parry_contact_reports_zero_depth() {
        let f = Footprint::new(&RECT).expect("valid");
        let a = Placement::at(&Pose::new(0.0, 0.0, 0.0));
        for dx in [0.0, 0.1, 0.5, 0.95] {
            let b = Placement::at(&Pose::new(dx, 0.0, 0.0));
            assert!(Footprint::overlaps(&f, &a, &f, &b), "dx = {dx}");
            let depth = (1.0f64 - dx).min(0.6);
            assert!((Footprint::separation(&f, &a, &f, &b) + depth).abs() < 1e-12);
        }
        let end_to_end = Placement::at(&Pose::new(1.0, 0.0, 0.0));
        assert!(!Footprint::overlaps(&f, &a, &f, &end_to_end));
    }

    #[test]
    fn touching_is_not_overlap_but_has_zero_distance() {
        let f = Footprint::new(&RECT).expect("valid");
        let a = Placement::at(&Pose::new(0.0, 0.0, 0.0));
        let touching = Placement::at(&Pose::new(0.0, 0.6, 0.0));
        let overlapping = Placement::at(&Pose::new(0.0, 0.59, 0.0));
        let apart = Placement::at(&Pose::new(0.0, 1.0, 0.0));
        assert!(!Footprint::overlaps(&f, &a, &f, &touching));
        assert!(Footprint::distance(&f, &a, &f, &touching) < 1e-12);
        assert!(Footprint::overlaps(&f, &a, &f, &overlapping));
        assert!((Footprint::distance(&f, &a, &f, &apart) - 0.4).abs() < 1e-12);
    }
}
