//! An overlap test of convex polygons written for the judges of the test suite: it shares no
//! code with the planner's zones or the shared geometry (separating axes over both polygons'
//! edge normals, computed here).

/// A convex polygon in world coordinates, counter-clockwise or clockwise.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldPolygon {
    /// Its vertices.
    pub vertices: Vec<[f64; 2]>,
}

impl WorldPolygon {
    /// Axis-aligned bounds `[min_x, min_y, max_x, max_y]`.
    pub fn bounds(&self) -> [f64; 4] {
        self.vertices.iter().fold(
            [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
            |b, v| {
                [
                    b[0].min(v[0]),
                    b[1].min(v[1]),
                    b[2].max(v[0]),
                    b[3].max(v[1]),
                ]
            },
        )
    }
}

/// The largest gap between `a` and `b` along any edge normal of either: positive means
/// separated by at least that much along that axis (a lower bound of their distance),
/// negative or zero means they overlap (for convex polygons).
pub fn separation(a: &WorldPolygon, b: &WorldPolygon) -> f64 {
    let mut best = f64::NEG_INFINITY;
    for (p, q) in [(a, b), (b, a)] {
        let n = p.vertices.len();
        for k in 0..n {
            let (u, w) = (p.vertices[k], p.vertices[(k + 1) % n]);
            let (ex, ey) = (w[0] - u[0], w[1] - u[1]);
            let len = ex.hypot(ey);
            if len == 0.0 {
                continue;
            }
            let axis = [ey / len, -ex / len];
            let project = |poly: &WorldPolygon| {
                poly.vertices
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                        let d = v[0] * axis[0] + v[1] * axis[1];
                        (lo.min(d), hi.max(d))
                    })
            };
            let ((plo, phi), (qlo, qhi)) = (project(p), project(q));
            best = best.max((qlo - phi).max(plo - qhi));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x: f64, y: f64) -> WorldPolygon {
        WorldPolygon {
            vertices: vec![[x, y], [x + 1.0, y], [x + 1.0, y + 1.0], [x, y + 1.0]],
        }
    }

    #[test]
    fn separated_squares_report_their_gap_and_overlapping_ones_do_not() {
        assert!((separation(&square(0.0, 0.0), &square(1.5, 0.0)) - 0.5).abs() < 1e-12);
        assert!(separation(&square(0.0, 0.0), &square(0.9, 0.5)) < 0.0);
        // a rotated square whose corner pokes into the other
        let diamond = WorldPolygon {
            vertices: vec![[1.6, 0.5], [2.2, -0.1], [2.8, 0.5], [2.2, 1.1]],
        };
        assert!(separation(&square(0.0, 0.0), &diamond) > 0.0);
        let poking = WorldPolygon {
            vertices: vec![[0.9, 0.5], [1.5, -0.1], [2.1, 0.5], [1.5, 1.1]],
        };
        assert!(separation(&square(0.0, 0.0), &poking) < 0.0);
    }
}
