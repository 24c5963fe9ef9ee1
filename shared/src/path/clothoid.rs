//! Clothoid (Euler spiral) evaluation by composite Gauss-Legendre quadrature.
//!
//! Heading along a clothoid is a quadratic in arc length, so position is the integral of
//! `(cos theta(u), sin theta(u))`. The integral is split at knots where the heading changes by at
//! most `MAX_KNOT_TURN` radians; on such an interval a 10-point Gauss-Legendre rule is accurate
//! far below 1e-12 m. Knot poses are precomputed once, so a lookup integrates one short interval.

use super::pose::Pose;

/// Largest heading change between two knots, radians.
const MAX_KNOT_TURN: f64 = 0.2;
/// Largest arc length between two knots, metres.
const MAX_KNOT_SPACING: f64 = 0.5;
/// Most knots one clothoid may need (bounds memory for absurd inputs).
pub const MAX_KNOTS: usize = 1_000_000;

/// 10-point Gauss-Legendre nodes on [-1, 1] (positive half) and weights.
const GL_NODES: [f64; 5] = [
    0.148_874_338_981_631_22,
    0.433_395_394_129_247_2,
    0.679_409_568_299_024_4,
    0.865_063_366_688_984_5,
    0.973_906_528_517_171_7,
];
const GL_WEIGHTS: [f64; 5] = [
    0.295_524_224_714_752_87,
    0.269_266_719_309_996_35,
    0.219_086_362_515_982_04,
    0.149_451_349_150_580_6,
    0.066_671_344_308_688_14,
];

/// A clothoid piece with precomputed knot poses.
#[derive(Debug, Clone, PartialEq)]
pub struct Clothoid {
    start: Pose,
    k0: f64,
    sharpness: f64,
    length: f64,
    spacing: f64,
    knots: Vec<Pose>,
}

impl Clothoid {
    /// A clothoid from `start`, curvature varying linearly from `k0` to `k1` over `length`;
    /// `None` if it would need more than [`MAX_KNOTS`] knots.
    pub fn new(start: Pose, k0: f64, k1: f64, length: f64) -> Option<Self> {
        let kmax = k0.abs().max(k1.abs());
        let spacing = if kmax > 0.0 {
            (MAX_KNOT_TURN / kmax).min(MAX_KNOT_SPACING)
        } else {
            MAX_KNOT_SPACING
        };
        let knots = (length / spacing).ceil();
        if !(knots <= MAX_KNOTS as f64) || !((k1 - k0) / length).is_finite() {
            return None;
        }
        let n = (knots as usize).max(1);
        let spacing = length / n as f64;
        let mut c = Clothoid {
            start,
            k0,
            sharpness: (k1 - k0) / length,
            length,
            spacing,
            knots: Vec::with_capacity(n + 1),
        };
        let mut pose = start;
        c.knots.push(pose);
        for i in 0..n {
            let u0 = i as f64 * spacing;
            pose = c.integrate(pose, u0, u0 + spacing);
            c.knots.push(pose);
        }
        Some(c)
    }

    /// Heading at arc length `u` from the clothoid's start.
    pub fn heading(&self, u: f64) -> f64 {
        self.start.theta + self.k0 * u + 0.5 * self.sharpness * u * u
    }

    /// Signed curvature at arc length `u` from the clothoid's start.
    pub fn curvature(&self, u: f64) -> f64 {
        self.k0 + self.sharpness * u
    }

    /// Rate of change of curvature, 1/m^2.
    pub fn sharpness(&self) -> f64 {
        self.sharpness
    }

    /// Length in metres.
    pub fn length(&self) -> f64 {
        self.length
    }

    /// Pose at arc length `u` (clamped to the clothoid).
    pub fn pose(&self, u: f64) -> Pose {
        let u = u.clamp(0.0, self.length);
        let j = ((u / self.spacing) as usize).min(self.knots.len() - 1);
        let u0 = j as f64 * self.spacing;
        if u - u0 <= 0.0 {
            return self.knots[j];
        }
        self.integrate(self.knots[j], u0, u)
    }

    /// Integrates position from `from` (the pose at `u0`) to `u1`; heading is evaluated exactly.
    fn integrate(&self, from: Pose, u0: f64, u1: f64) -> Pose {
        let half = 0.5 * (u1 - u0);
        let mid = 0.5 * (u1 + u0);
        let (mut dx, mut dy) = (0.0, 0.0);
        for (node, w) in GL_NODES.iter().zip(GL_WEIGHTS) {
            for u in [mid - half * node, mid + half * node] {
                let th = self.heading(u);
                dx += w * th.cos();
                dy += w * th.sin();
            }
        }
        Pose::new(from.x + half * dx, from.y + half * dy, self.heading(u1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fresnel integrals C(1), S(1) (Abramowitz and Stegun, table 7.7).
    const FRESNEL_C1: f64 = 0.779_893_400_376_822_8;
    const FRESNEL_S1: f64 = 0.438_259_147_390_354_8;

    #[test]
    fn standard_clothoid_matches_fresnel_integrals() {
        // theta(u) = pi/2 u^2 gives x(1) = C(1), y(1) = S(1).
        let c =
            Clothoid::new(Pose::new(0.0, 0.0, 0.0), 0.0, std::f64::consts::PI, 1.0).expect("small");
        let p = c.pose(1.0);
        assert!((p.x - FRESNEL_C1).abs() < 1e-12, "x = {}", p.x);
        assert!((p.y - FRESNEL_S1).abs() < 1e-12, "y = {}", p.y);
    }

    #[test]
    fn constant_curvature_clothoid_is_an_arc() {
        let start = Pose::new(1.0, -2.0, 0.3);
        let c = Clothoid::new(start, 0.5, 0.5, 5.0).expect("small");
        for i in 0..=50 {
            let u = i as f64 * 0.1;
            let a = start.advance_arc(0.5, u);
            let p = c.pose(u);
            assert!(a.distance_to(&p) < 1e-9, "u = {u}: {p:?} vs {a:?}");
        }
    }

    #[test]
    fn long_tight_clothoid_agrees_with_fine_quadrature() {
        // Reference: 20000 midpoint steps of exact heading, error O(h^2) ~ 1e-10.
        let c = Clothoid::new(Pose::new(0.0, 0.0, 0.0), -0.3, 2.5, 6.0).expect("small");
        let n = 200_000;
        let h = 6.0 / n as f64;
        let (mut x, mut y) = (0.0, 0.0);
        for i in 0..n {
            let th = c.heading((i as f64 + 0.5) * h);
            x += h * th.cos();
            y += h * th.sin();
        }
        let p = c.pose(6.0);
        assert!(
            (p.x - x).abs() < 1e-9 && (p.y - y).abs() < 1e-9,
            "{p:?} vs ({x}, {y})"
        );
    }
}
