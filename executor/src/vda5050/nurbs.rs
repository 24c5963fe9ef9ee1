//! A stretch of a kinofleet path as a VDA 5050 edge `trajectory`: a NURBS of degree 2 built of
//! one rational quadratic Bezier per piece (or per part of a piece), joined with double knots.
//! Lines and arcs are exact (an arc is split into parts of at most 90 degrees, each a conic
//! with middle weight `cos(delta / 2)`); clothoids have no exact NURBS and are fitted by
//! quadratic Beziers tangent at both ends, halved until every sampled point lies within the
//! tolerance; a pose polyline's piece is the line its position follows.
//!
//! When to use: [`trajectory`] for an edge from arc length `from` to `to`; [`Nurbs::point_at`]
//! to evaluate it (tests check every path against it).

use kinofleet_shared::path::{Path, PieceSpec, Pose};

/// Largest distance of a fitted clothoid from its NURBS, m.
pub const CLOTHOID_TOLERANCE: f64 = 0.002;

/// Samples per Bezier when a clothoid fit is checked.
const FIT_SAMPLES: usize = 16;

/// Most Beziers one clothoid is split into.
const MAX_FIT_PARTS: usize = 1024;

/// A NURBS curve as VDA 5050 carries it.
#[derive(Debug, Clone, PartialEq)]
pub struct Nurbs {
    /// Degree (2).
    pub degree: u32,
    /// Non-decreasing knots in `[0, 1]`, `control_points.len() + degree + 1` of them.
    pub knots: Vec<f64>,
    /// Control points `[x, y, weight]`.
    pub control_points: Vec<[f64; 3]>,
}

/// One rational quadratic Bezier: ends `p0`, `p2`, middle `p1` with weight `w1`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Conic {
    p0: [f64; 2],
    p1: [f64; 2],
    w1: f64,
    p2: [f64; 2],
}

impl Conic {
    fn point_at(&self, u: f64) -> [f64; 2] {
        let (b0, b1, b2) = ((1.0 - u) * (1.0 - u), 2.0 * u * (1.0 - u) * self.w1, u * u);
        let w = b0 + b1 + b2;
        [
            (b0 * self.p0[0] + b1 * self.p1[0] + b2 * self.p2[0]) / w,
            (b0 * self.p0[1] + b1 * self.p1[1] + b2 * self.p2[1]) / w,
        ]
    }

    /// The straight line from `a` to `b`.
    fn line(a: [f64; 2], b: [f64; 2]) -> Conic {
        Conic {
            p0: a,
            p1: [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0],
            w1: 1.0,
            p2: b,
        }
    }

    /// The quadratic tangent to headings `a.theta` at `a` and `b.theta` at `b` (their
    /// tangents' intersection as middle point); a line when the tangents are parallel.
    fn tangent(a: &Pose, b: &Pose, w1: f64) -> Conic {
        let (da, db) = (
            [a.theta.cos(), a.theta.sin()],
            [b.theta.cos(), b.theta.sin()],
        );
        let cross = da[0] * db[1] - da[1] * db[0];
        let (p0, p2) = ([a.x, a.y], [b.x, b.y]);
        if cross.abs() < 1e-12 {
            return Conic::line(p0, p2);
        }
        // p0 + t da = p2 + u db
        let t = ((p2[0] - p0[0]) * db[1] - (p2[1] - p0[1]) * db[0]) / cross;
        Conic {
            p0,
            p1: [p0[0] + t * da[0], p0[1] + t * da[1]],
            w1,
            p2,
        }
    }
}

impl Nurbs {
    /// The point at parameter `u` in `[0, 1]`.
    pub fn point_at(&self, u: f64) -> [f64; 2] {
        let parts = (self.control_points.len() - 1) / 2;
        let x = (u.clamp(0.0, 1.0) * parts as f64).min(parts as f64 - 1e-12);
        let k = (x.floor() as usize).min(parts - 1);
        let c = |i: usize| self.control_points[2 * k + i];
        Conic {
            p0: [c(0)[0], c(0)[1]],
            p1: [c(1)[0], c(1)[1]],
            w1: c(1)[2],
            p2: [c(2)[0], c(2)[1]],
        }
        .point_at(x - k as f64)
    }

    fn of(conics: &[Conic]) -> Nurbs {
        let n = conics.len().max(1);
        let mut control_points = Vec::with_capacity(2 * n + 1);
        let mut knots = vec![0.0; 3];
        for (k, c) in conics.iter().enumerate() {
            if k == 0 {
                control_points.push([c.p0[0], c.p0[1], 1.0]);
            }
            control_points.push([c.p1[0], c.p1[1], c.w1]);
            control_points.push([c.p2[0], c.p2[1], 1.0]);
            if k + 1 < n {
                let knot = (k + 1) as f64 / n as f64;
                knots.extend([knot, knot]);
            }
        }
        knots.extend([1.0; 3]);
        Nurbs {
            degree: 2,
            knots,
            control_points,
        }
    }
}

/// The stretch of `path` from arc length `from` to `to` as a NURBS; clothoids within
/// `tolerance`.
pub fn trajectory(path: &Path, from: f64, to: f64, tolerance: f64) -> Nurbs {
    let (from, to) = (from.clamp(0.0, path.length()), to.clamp(0.0, path.length()));
    let (_, rest) = path.split_at(from);
    let pieces = match Path::from_pieces(&rest) {
        Ok(rest) => rest.split_at(to - from).0,
        Err(_) => Vec::new(),
    };
    let mut conics = Vec::new();
    for piece in &pieces {
        conics.extend(piece_conics(piece, tolerance));
    }
    if conics.is_empty() {
        // A stretch of no length: the point itself.
        let p = path.pose_at(from);
        conics.push(Conic::line([p.x, p.y], [p.x, p.y]));
    }
    Nurbs::of(&conics)
}

fn piece_conics(piece: &PieceSpec, tolerance: f64) -> Vec<Conic> {
    let Ok(single) = Path::from_pieces(std::slice::from_ref(piece)) else {
        return Vec::new();
    };
    let length = single.length();
    let at = |s: f64| single.pose_at(s);
    match *piece {
        PieceSpec::Line { .. } => {
            let (a, b) = (at(0.0), at(length));
            vec![Conic::line([a.x, a.y], [b.x, b.y])]
        }
        PieceSpec::PoseLerp { from, to, .. } => vec![Conic::line([from.x, from.y], [to.x, to.y])],
        PieceSpec::Arc { kappa, .. } => {
            let turn = kappa * length;
            let parts = ((turn.abs() / std::f64::consts::FRAC_PI_2).ceil() as usize).max(1);
            let weight = (turn / parts as f64 / 2.0).cos();
            (0..parts)
                .map(|k| {
                    let (s0, s1) = (
                        length * k as f64 / parts as f64,
                        length * (k + 1) as f64 / parts as f64,
                    );
                    Conic::tangent(&at(s0), &at(s1), weight)
                })
                .collect()
        }
        PieceSpec::Clothoid { .. } => fit(&single, tolerance),
    }
}

/// Quadratic Beziers tangent to `path` at their ends, as many as it takes for every sampled
/// point of the path to lie within `tolerance` of them.
fn fit(path: &Path, tolerance: f64) -> Vec<Conic> {
    let length = path.length();
    let mut parts = 1;
    loop {
        let conics: Vec<Conic> = (0..parts)
            .map(|k| {
                let (s0, s1) = (
                    length * k as f64 / parts as f64,
                    length * (k + 1) as f64 / parts as f64,
                );
                Conic::tangent(&path.pose_at(s0), &path.pose_at(s1), 1.0)
            })
            .collect();
        let worst = conics
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let s0 = length * k as f64 / parts as f64;
                let ds = length / parts as f64;
                fit_error(c, |f| path.pose_at(s0 + f * ds))
            })
            .fold(0.0, f64::max);
        if worst <= tolerance || parts >= MAX_FIT_PARTS {
            return conics;
        }
        parts *= 2;
    }
}

/// Largest distance from points of the curve `at(f)`, `f` in `[0, 1]`, to the conic.
fn fit_error(conic: &Conic, at: impl Fn(f64) -> Pose) -> f64 {
    let dense: Vec<[f64; 2]> = (0..=8 * FIT_SAMPLES)
        .map(|k| conic.point_at(k as f64 / (8 * FIT_SAMPLES) as f64))
        .collect();
    (0..=FIT_SAMPLES)
        .map(|k| {
            let p = at(k as f64 / FIT_SAMPLES as f64);
            distance_to_polyline(&dense, [p.x, p.y])
        })
        .fold(0.0, f64::max)
}

/// Distance from `p` to a polyline.
pub(crate) fn distance_to_polyline(points: &[[f64; 2]], p: [f64; 2]) -> f64 {
    points
        .windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let d = [b[0] - a[0], b[1] - a[1]];
            let len2 = d[0] * d[0] + d[1] * d[1];
            let t = if len2 > 0.0 {
                (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (p[0] - a[0] - t * d[0]).hypot(p[1] - a[1] - t * d[1])
        })
        .fold(f64::INFINITY, f64::min)
}
