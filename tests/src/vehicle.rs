//! A simple vehicle model for simulated endpoints: a robot that tracks its setpoints along its
//! path with a first-order velocity lag, position feedback and random acceleration noise.
//!
//! When to use: tests and the demo. A real vehicle driver replaces it; its tracking error must
//! then stay within the planner's `--tracking-margin` the same way.

use kinofleet_shared::dynamics::Limits;
use kinofleet_shared::geometry::Footprint;
use kinofleet_shared::path::{Path, Pose};

/// Tracking behaviour of a simulated robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleModel {
    /// Time constant of the velocity response, s (0: follows its command at once).
    pub lag: f64,
    /// Position feedback gain, 1/s: the speed command is `v_ref + gain * (s_ref - s)`.
    pub gain: f64,
    /// Standard deviation of a random acceleration disturbance, m/s^2.
    pub noise: f64,
    /// Seed of the disturbance.
    pub seed: u64,
}

impl Default for VehicleModel {
    fn default() -> Self {
        VehicleModel {
            lag: 0.05,
            gain: 5.0,
            noise: 0.05,
            seed: 1,
        }
    }
}

/// Where the setpoint says the robot should be at a given instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// Arc length, m.
    pub s: f64,
    /// Speed, m/s.
    pub v: f64,
}

/// A simulated robot's state along its path.
#[derive(Debug, Clone)]
pub struct Vehicle {
    /// Arc length, m.
    pub s: f64,
    /// Speed, m/s (never negative: the robot does not reverse).
    pub v: f64,
    rng: u64,
}

/// Fraction of its braking limit a vehicle plans its approach to a reference ahead with.
const APPROACH_BRAKING: f64 = 0.7;

/// Largest integration sub-step as a fraction of the lag (explicit Euler stays accurate).
const SUBSTEPS_PER_LAG: f64 = 10.0;

impl Vehicle {
    /// A robot at rest at arc length `s`.
    pub fn at_rest(s: f64, seed: u64) -> Vehicle {
        Vehicle {
            s,
            v: 0.0,
            // xorshift must not start at zero
            rng: seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1,
        }
    }

    fn uniform(&mut self) -> f64 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        ((self.rng >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// A standard normal sample (Box-Muller).
    fn gaussian(&mut self) -> f64 {
        let (u, w) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * w).cos()
    }

    /// Advances `dt` seconds towards `reference` (held over the step) on a path `length` long,
    /// within the vehicle's own `limits`: it never drives faster than `v_max`, and its drive
    /// accelerates at most `a_max` and brakes at most `d_max` (the disturbance comes on top, as
    /// a slope or a slipping wheel would), so catching up after a gap is as a real vehicle's.
    pub fn step(
        &mut self,
        model: &VehicleModel,
        limits: &Limits,
        reference: Reference,
        dt: f64,
        length: f64,
    ) {
        if !(dt > 0.0) {
            return;
        }
        let substeps = if model.lag > 0.0 {
            (dt * SUBSTEPS_PER_LAG / model.lag).ceil().max(1.0)
        } else {
            1.0
        };
        let h = dt / substeps;
        let disturbance = model.noise * self.gaussian();
        for _ in 0..substeps as usize {
            // Position feedback, but never faster than lets the vehicle stop at the reference
            // (with some of its braking in reserve for its lag): catching up a reference far
            // ahead, it arrives there instead of overshooting it.
            let ahead = (reference.s - self.s).max(0.0);
            let reserve = 2.0 * APPROACH_BRAKING * limits.d_max * ahead;
            let approach = reference.v + reserve.sqrt();
            // Faster than the reference, close behind it: never faster than lets it come down
            // to the reference's speed by the time it reaches it (a reference braking for a
            // stop line is met there, not overshot).
            let merging = if self.v > reference.v {
                (reference.v * reference.v + reserve).sqrt()
            } else {
                f64::INFINITY
            };
            let command = (reference.v + model.gain * (reference.s - self.s))
                .min(approach)
                .min(merging)
                .clamp(0.0, limits.v_max);
            // Commanded to stand and standing: the brake holds. (Without this the disturbance
            // ratchets a held vehicle forward, since it never reverses: found by the
            // randomized closed-loop runs, a robot held at a stop line crept 10 cm past it.)
            if command == 0.0 && self.v == 0.0 {
                continue;
            }
            let drive = if model.lag > 0.0 {
                (command - self.v) / model.lag
            } else {
                (command - self.v) / h
            };
            let accel = drive.clamp(-limits.d_max, limits.a_max) + disturbance;
            self.v = (self.v + h * accel).clamp(0.0, limits.v_max);
            self.s = (self.s + h * self.v).clamp(0.0, length);
        }
    }
}

/// The largest displacement of any footprint vertex between two poses: the distance by which
/// a robot at `actual` is off a robot at `setpoint`.
pub fn footprint_displacement(footprint: &Footprint, actual: &Pose, setpoint: &Pose) -> f64 {
    footprint
        .vertices()
        .iter()
        .map(|v| {
            let (a, b) = (actual.transform_point(*v), setpoint.transform_point(*v));
            (a[0] - b[0]).hypot(a[1] - b[1])
        })
        .fold(0.0, f64::max)
}

/// Tracking error of a robot at arc length `s` whose setpoint is at `s_ref` on `path`: how
/// far its footprint is off the setpoint's when it is ahead of it. A robot trailing its
/// setpoint along its path has none: under gating that is always safe (its stop lines bind
/// its setpoint, and the robots it releases see where it really is), so what the tracking
/// margin must cover is overshoot and, for a real vehicle, leaving the path sideways.
pub fn tracking_error(footprint: &Footprint, path: &Path, s: f64, s_ref: f64) -> f64 {
    if s <= s_ref {
        return 0.0;
    }
    footprint_displacement(footprint, &path.pose_at(s), &path.pose_at(s_ref))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The test vehicle's limits: room above the trapezoid's 2 m/s and 1 m/s^2.
    const LIMITS: Limits = Limits {
        v_max: 2.5,
        a_max: 2.0,
        d_max: 2.0,
    };

    /// Trapezoid reference: 1 m/s^2 up to 2 m/s, cruise, 1 m/s^2 down, over 20 m.
    fn trapezoid(t: f64) -> Reference {
        let (a, v, length) = (1.0, 2.0, 20.0);
        let ramp = v / a;
        let cruise = (length - v * ramp) / v;
        if t < ramp {
            Reference {
                s: 0.5 * a * t * t,
                v: a * t,
            }
        } else if t < ramp + cruise {
            Reference {
                s: 0.5 * v * ramp + v * (t - ramp),
                v,
            }
        } else if t < 2.0 * ramp + cruise {
            let u = 2.0 * ramp + cruise - t;
            Reference {
                s: length - 0.5 * a * u * u,
                v: a * u,
            }
        } else {
            Reference { s: length, v: 0.0 }
        }
    }

    fn run(model: &VehicleModel, dt: f64) -> (f64, f64, Vehicle) {
        let mut robot = Vehicle::at_rest(0.0, model.seed);
        let (mut worst, mut largest_dv) = (0.0_f64, 0.0_f64);
        let mut t = 0.0;
        while t < 16.0 {
            let before = robot.v;
            robot.step(model, &LIMITS, trapezoid(t), dt, 20.0);
            t += dt;
            worst = worst.max((trapezoid(t).s - robot.s).abs());
            largest_dv = largest_dv.max((robot.v - before).abs());
        }
        (worst, largest_dv, robot)
    }

    #[test]
    fn default_model_tracks_a_trapezoid_within_two_centimetres_and_settles_at_the_goal() {
        let (worst, _, robot) = run(&VehicleModel::default(), 0.004);
        assert!(worst < 0.02, "worst along-track error {worst} m");
        assert!((robot.s - 20.0).abs() < 1e-3 && robot.v < 1e-2, "{robot:?}");
    }

    #[test]
    fn velocity_stays_continuous_under_noise() {
        let model = VehicleModel {
            noise: 0.5,
            ..VehicleModel::default()
        };
        let dt = 0.001;
        let (_, largest_dv, _) = run(&model, dt);
        // Bounded by (command gap / lag + noise tail) * dt: no jump.
        assert!(
            largest_dv < 0.05,
            "speed jumped {largest_dv} m/s in one step"
        );
    }

    #[test]
    fn more_lag_means_more_tracking_error() {
        let quick = run(&VehicleModel::default(), 0.002).0;
        let slow = run(
            &VehicleModel {
                lag: 0.4,
                ..VehicleModel::default()
            },
            0.002,
        )
        .0;
        assert!(
            slow > 2.0 * quick,
            "lag 0.4 s: {slow} m vs lag 0.05 s: {quick} m"
        );
    }

    #[test]
    fn catching_up_after_a_gap_stays_within_the_vehicles_limits() {
        // 2 m behind a reference at 1 m/s: the position feedback asks for 11 m/s.
        let model = VehicleModel {
            noise: 0.0,
            ..VehicleModel::default()
        };
        let mut robot = Vehicle::at_rest(0.0, 1);
        let dt = 0.001;
        let mut before = robot.v;
        for k in 0..5_000 {
            let t = k as f64 * dt;
            let reference = Reference { s: 2.0 + t, v: 1.0 };
            robot.step(&model, &LIMITS, reference, dt, 100.0);
            assert!(robot.v <= LIMITS.v_max + 1e-12, "{} m/s", robot.v);
            let a = (robot.v - before) / dt;
            assert!(
                (-LIMITS.d_max - 1e-9..=LIMITS.a_max + 1e-9).contains(&a),
                "{a} m/s^2"
            );
            before = robot.v;
        }
        assert!(robot.v >= LIMITS.v_max - 1e-9 || (robot.s - 7.0).abs() < 0.1);
    }

    #[test]
    fn a_robot_never_reverses_or_leaves_its_path() {
        let model = VehicleModel {
            noise: 5.0,
            ..VehicleModel::default()
        };
        let mut robot = Vehicle::at_rest(19.99, 3);
        for _ in 0..10_000 {
            robot.step(&model, &LIMITS, Reference { s: 20.0, v: 0.0 }, 0.001, 20.0);
            assert!(robot.v >= 0.0 && (0.0..=20.0).contains(&robot.s));
        }
    }

    /// Regression: a vehicle held past its reference crept forward under the disturbance
    /// (it cannot reverse, so the noise ratcheted it on), 10 cm in a few seconds.
    #[test]
    fn a_vehicle_commanded_to_stand_does_not_creep() {
        let model = VehicleModel::default();
        let mut robot = Vehicle::at_rest(5.0, 11);
        for _ in 0..100_000 {
            robot.step(&model, &LIMITS, Reference { s: 4.99, v: 0.0 }, 0.001, 20.0);
        }
        assert_eq!(robot.s, 5.0);
    }
}
