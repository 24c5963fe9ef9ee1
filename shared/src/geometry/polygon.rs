//! Static obstacle polygons: simple (possibly non-convex) polygons, triangulated by ear
//! clipping so each piece is a convex shape parry can test.

use super::{Footprint, MAX_POLYGON_VERTICES, Placement};
use parry2d_f64::math::Point;
use parry2d_f64::query;
use parry2d_f64::shape::ConvexPolygon;

/// Why a static obstacle polygon is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ObstacleError {
    /// Fewer than 3 vertices.
    #[error("needs at least 3 vertices, got {got}")]
    TooFewVertices {
        /// Count given.
        got: usize,
    },
    /// More than [`MAX_POLYGON_VERTICES`] vertices.
    #[error("has {got} vertices; at most {MAX_POLYGON_VERTICES} are supported")]
    TooManyVertices {
        /// Count given.
        got: usize,
    },
    /// A coordinate is NaN, infinite or beyond the supported range.
    #[error(
        "vertex {vertex} is not a finite coordinate within {} m",
        crate::path::MAX_COORDINATE
    )]
    NonFinite {
        /// Vertex index.
        vertex: usize,
    },
    /// Zero area, or the polygon crosses itself so it cannot be triangulated.
    #[error("is not a simple polygon with positive area")]
    NotSimple,
}

/// A static obstacle: a simple polygon in the world frame, either orientation.
#[derive(Debug, Clone)]
pub struct ObstaclePolygon {
    vertices: Vec<[f64; 2]>,
    triangles: Vec<ConvexPolygon>,
    aabb: [f64; 4],
}

impl ObstaclePolygon {
    /// An obstacle from its world-frame vertices.
    pub fn new(vertices: &[[f64; 2]]) -> Result<ObstaclePolygon, ObstacleError> {
        if vertices.len() < 3 {
            return Err(ObstacleError::TooFewVertices {
                got: vertices.len(),
            });
        }
        if vertices.len() > MAX_POLYGON_VERTICES {
            return Err(ObstacleError::TooManyVertices {
                got: vertices.len(),
            });
        }
        if let Some(vertex) = vertices.iter().position(|v| {
            !(v[0].abs() <= crate::path::MAX_COORDINATE
                && v[1].abs() <= crate::path::MAX_COORDINATE)
        }) {
            return Err(ObstacleError::NonFinite { vertex });
        }
        let triangles = ear_clip(vertices)?
            .into_iter()
            .map(|t| {
                ConvexPolygon::from_convex_polyline(
                    t.iter().map(|v| Point::new(v[0], v[1])).collect(),
                )
                .ok_or(ObstacleError::NotSimple)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut aabb = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for v in vertices {
            aabb = [
                aabb[0].min(v[0]),
                aabb[1].min(v[1]),
                aabb[2].max(v[0]),
                aabb[3].max(v[1]),
            ];
        }
        Ok(ObstaclePolygon {
            vertices: vertices.to_vec(),
            triangles,
            aabb,
        })
    }

    /// World-frame vertices as given.
    pub fn vertices(&self) -> &[[f64; 2]] {
        &self.vertices
    }

    /// Axis-aligned bounding box `[min_x, min_y, max_x, max_y]`.
    pub fn aabb(&self) -> [f64; 4] {
        self.aabb
    }

    /// Distance from a placed footprint to the obstacle; 0 when touching or overlapping.
    pub fn distance(&self, footprint: &Footprint, at: &Placement) -> f64 {
        let identity = parry2d_f64::math::Isometry::identity();
        self.triangles
            .iter()
            .map(|t| query::distance(&at.0, &footprint.shape, &identity, t).unwrap_or(0.0))
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether a placed footprint touches or overlaps the obstacle.
    pub fn touches(&self, footprint: &Footprint, at: &Placement) -> bool {
        self.distance(footprint, at) <= 0.0
    }
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Whether segments `p1 p2` and `q1 q2` share a point.
fn segments_intersect(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]) -> bool {
    let (d1, d2) = (cross(q1, q2, p1), cross(q1, q2, p2));
    let (d3, d4) = (cross(p1, p2, q1), cross(p1, p2, q2));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |a: [f64; 2], b: [f64; 2], p: [f64; 2], d: f64| {
        d == 0.0
            && p[0] >= a[0].min(b[0])
            && p[0] <= a[0].max(b[0])
            && p[1] >= a[1].min(b[1])
            && p[1] <= a[1].max(b[1])
    };
    on(q1, q2, p1, d1) || on(q1, q2, p2, d2) || on(p1, p2, q1, d3) || on(p1, p2, q2, d4)
}

/// Ear-clipping triangulation of a simple polygon, counter-clockwise triangles.
fn ear_clip(vertices: &[[f64; 2]]) -> Result<Vec<[[f64; 2]; 3]>, ObstacleError> {
    let n = vertices.len();
    // Simple: no two non-adjacent edges meet.
    for i in 0..n {
        for j in i + 2..n {
            if i == 0 && j == n - 1 {
                continue;
            }
            let (p1, p2) = (vertices[i], vertices[(i + 1) % n]);
            let (q1, q2) = (vertices[j], vertices[(j + 1) % n]);
            if segments_intersect(p1, p2, q1, q2) {
                return Err(ObstacleError::NotSimple);
            }
        }
    }
    let area2: f64 = (0..n)
        .map(|i| cross([0.0, 0.0], vertices[i], vertices[(i + 1) % n]))
        .sum();
    if area2.abs() <= 1e-12 {
        return Err(ObstacleError::NotSimple);
    }
    let mut ring: Vec<[f64; 2]> = vertices.to_vec();
    if area2 < 0.0 {
        ring.reverse();
    }
    let mut triangles = Vec::with_capacity(n - 2);
    while ring.len() > 3 {
        let m = ring.len();
        let ear = (0..m).find(|&i| {
            let (a, b, c) = (ring[(i + m - 1) % m], ring[i], ring[(i + 1) % m]);
            cross(a, b, c) > 1e-12
                && ring.iter().all(|&p| {
                    p == a
                        || p == b
                        || p == c
                        || !(cross(a, b, p) >= 0.0
                            && cross(b, c, p) >= 0.0
                            && cross(c, a, p) >= 0.0)
                })
        });
        let i = ear.ok_or(ObstacleError::NotSimple)?;
        triangles.push([ring[(i + m - 1) % m], ring[i], ring[(i + 1) % m]]);
        ring.remove(i);
    }
    if cross(ring[0], ring[1], ring[2]) <= 1e-12 {
        return Err(ObstacleError::NotSimple);
    }
    triangles.push([ring[0], ring[1], ring[2]]);
    Ok(triangles)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::path::Pose;

    #[test]
    fn non_convex_obstacle_touches_only_where_it_is() {
        // An L shape: the notch at (1.5, 1.5) is free.
        let l = ObstaclePolygon::new(&[
            [0.0, 0.0],
            [2.0, 0.0],
            [2.0, 1.0],
            [1.0, 1.0],
            [1.0, 2.0],
            [0.0, 2.0],
        ])
        .expect("simple");
        let dot =
            Footprint::new(&[[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]]).expect("ok");
        assert!(!l.touches(&dot, &Placement::at(&Pose::new(1.5, 1.5, 0.0))));
        assert!(l.touches(&dot, &Placement::at(&Pose::new(0.5, 1.5, 0.0))));
        assert!(l.touches(&dot, &Placement::at(&Pose::new(1.5, 0.5, 0.0))));
    }

    #[test]
    fn self_crossing_obstacle_is_rejected() {
        let bowtie = [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]];
        assert_eq!(
            ObstaclePolygon::new(&bowtie).err(),
            Some(ObstacleError::NotSimple)
        );
        // unequal lobes: non-zero signed area, still not simple
        let lopsided = [[0.0, 0.0], [3.0, 1.0], [3.0, 0.0], [0.0, 1.0]];
        assert_eq!(
            ObstaclePolygon::new(&lopsided).err(),
            Some(ObstacleError::NotSimple)
        );
    }
}
