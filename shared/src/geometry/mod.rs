//! Footprints, obstacle polygons and overlap queries. This is the only module that touches
//! parry2d; everything else talks in [`Pose`]s and plain vertex lists, so a parry upgrade (or a
//! move to its glam-based line) stays local to this file.
//!
//! When to use: [`Footprint::distance`] for clearance (zero when touching or overlapping),
//! [`Footprint::overlaps`] for formats.md's "overlap with positive area", and
//! [`ObstaclePolygon::touches`] for static obstacles, where touching already counts.

mod polygon;

pub use polygon::{ObstacleError, ObstaclePolygon};

use crate::path::Pose;
use parry2d_f64::math::{Isometry, Point, Vector};
use parry2d_f64::query;
use parry2d_f64::shape::ConvexPolygon;

/// Penetration depth (metres) below which two shapes count as touching, not overlapping.
pub const OVERLAP_TOLERANCE: f64 = 1e-9;

/// Why a footprint polygon is unusable. `vertex` indexes the footprint list.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FootprintError {
    /// Fewer than 3 vertices.
    #[error("footprint needs at least 3 vertices, got {got}")]
    TooFewVertices {
        /// Count given.
        got: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("footprint[{vertex}] is not finite")]
    NonFinite {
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
    #[error("footprint is clockwise; formats.md requires counter-clockwise vertices")]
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
    shape: ConvexPolygon,
    radius: f64,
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
        // Collinear vertices are allowed by formats.md; parry drops them.
        let shape = ConvexPolygon::from_convex_polyline(points).ok_or(FootprintError::Degenerate)?;
        let radius = vertices
            .iter()
            .map(|v| v[0].hypot(v[1]))
            .fold(0.0, f64::max);
        Ok(Footprint {
            vertices: vertices.to_vec(),
            shape,
            radius,
        })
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
        self.vertices
            .iter()
            .map(|v| pose.transform_point(*v))
            .collect()
    }

    /// World-frame axis-aligned bounding box `[min_x, min_y, max_x, max_y]` at `pose`.
    pub fn world_aabb(&self, pose: &Pose) -> [f64; 4] {
        let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
        for v in &self.vertices {
            let w = pose.transform_point(*v);
            b = [b[0].min(w[0]), b[1].min(w[1]), b[2].max(w[0]), b[3].max(w[1])];
        }
        b
    }

    /// Distance between two placed footprints; 0 when they touch or overlap.
    pub fn distance(a: &Footprint, pa: &Placement, b: &Footprint, pb: &Placement) -> f64 {
        // Convex polygon pairs are always supported by parry's dispatcher.
        query::distance(&pa.0, &a.shape, &pb.0, &b.shape).unwrap_or(0.0)
    }

    /// Whether two placed footprints overlap with positive area (touching is not overlap).
    pub fn overlaps(a: &Footprint, pa: &Placement, b: &Footprint, pb: &Placement) -> bool {
        match query::contact(&pa.0, &a.shape, &pb.0, &b.shape, 0.0) {
            Ok(Some(contact)) => contact.dist < -OVERLAP_TOLERANCE,
            Ok(None) => false,
            // Unsupported cannot happen for convex polygons; fail safe.
            Err(_) => true,
        }
    }
}

/// Checks formats.md's footprint rule: at least 3 finite vertices, convex, counter-clockwise.
fn check_convex_ccw(vertices: &[[f64; 2]]) -> Result<(), FootprintError> {
    let n = vertices.len();
    if n < 3 {
        return Err(FootprintError::TooFewVertices { got: n });
    }
    if let Some(vertex) = vertices.iter().position(|v| !(v[0].is_finite() && v[1].is_finite())) {
        return Err(FootprintError::NonFinite { vertex });
    }
    let edge = |i: usize| {
        let (a, b) = (vertices[i], vertices[(i + 1) % n]);
        [b[0] - a[0], b[1] - a[1]]
    };
    for i in 0..n {
        let e = edge(i);
        if e[0].hypot(e[1]) <= 1e-12 {
            return Err(FootprintError::RepeatedVertex { vertex: (i + 1) % n });
        }
    }
    let area2: f64 = (0..n)
        .map(|i| {
            let (a, b) = (vertices[i], vertices[(i + 1) % n]);
            a[0] * b[1] - a[1] * b[0]
        })
        .sum();
    let scale = vertices.iter().map(|v| v[0].abs().max(v[1].abs())).fold(1.0, f64::max);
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
    fn rectangle_is_accepted_and_clockwise_is_rejected() {
        assert!(Footprint::new(&RECT).is_ok());
        let mut cw = RECT;
        cw.reverse();
        assert_eq!(Footprint::new(&cw).err(), Some(FootprintError::Clockwise));
    }

    #[test]
    fn non_convex_and_self_winding_polygons_are_rejected() {
        let dart = [[0.0, 0.0], [2.0, 0.0], [1.0, 0.2], [1.0, 2.0]];
        assert!(matches!(Footprint::new(&dart), Err(FootprintError::NotConvex { .. })));
        // pentagram: every turn is left, but it winds twice
        let star: Vec<[f64; 2]> = (0..5)
            .map(|k| {
                let a = k as f64 * 4.0 * std::f64::consts::PI / 5.0;
                [a.cos(), a.sin()]
            })
            .collect();
        assert!(matches!(Footprint::new(&star), Err(FootprintError::NotConvex { .. })));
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
