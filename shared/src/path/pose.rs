//! Planar poses and angle helpers.

use serde::{Deserialize, Serialize};

/// A planar pose: position in metres, heading in radians counter-clockwise from +x.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// World x in metres.
    pub x: f64,
    /// World y in metres.
    pub y: f64,
    /// Heading in radians, counter-clockwise from +x.
    pub theta: f64,
}

impl Pose {
    /// A pose from its three components.
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    /// Euclidean distance between the positions of two poses.
    pub fn distance_to(&self, other: &Pose) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }

    /// The pose reached by driving `length` metres straight ahead.
    pub fn advance_straight(&self, length: f64) -> Pose {
        Pose::new(
            self.x + length * self.theta.cos(),
            self.y + length * self.theta.sin(),
            self.theta,
        )
    }

    /// The pose reached by driving `length` metres on a circle of signed curvature `kappa`.
    ///
    /// Uses the chord form, which is exact and stays accurate as `kappa -> 0`.
    pub fn advance_arc(&self, kappa: f64, length: f64) -> Pose {
        let dtheta = kappa * length;
        let half = 0.5 * dtheta;
        // chord = 2 sin(half) / kappa = length * sinc(half)
        let chord = length * sinc(half);
        let dir = self.theta + half;
        Pose::new(
            self.x + chord * dir.cos(),
            self.y + chord * dir.sin(),
            self.theta + dtheta,
        )
    }

    /// Maps a point given in this pose's frame to the world frame.
    pub fn transform_point(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        [self.x + c * p[0] - s * p[1], self.y + s * p[0] + c * p[1]]
    }
}

/// `sin(x)/x`, accurate near zero.
pub fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        let x2 = x * x;
        1.0 - x2 / 6.0 + x2 * x2 / 120.0
    } else {
        x.sin() / x
    }
}

/// Wraps an angle into `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let mut r = a.rem_euclid(TAU);
    if r > PI {
        r -= TAU;
    }
    r
}
