//! Robot dynamics reduced to the constant limits of a forward-only double integrator.

use crate::document::{CarSpec, LimitsSpec};

/// Gravitational acceleration used by the car model, m/s^2.
pub const GRAVITY: f64 = 9.81;

/// Constant limits of a forward-only double integrator: `0 <= v <= v_max`,
/// `-d_max <= a <= a_max`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Top speed, m/s.
    pub v_max: f64,
    /// Largest acceleration, m/s^2.
    pub a_max: f64,
    /// Largest braking deceleration (positive), m/s^2.
    pub d_max: f64,
}

/// Why a `limits` or `car` object gives no usable limits.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LimitsError {
    /// Neither or both of `limits` and `car` are given.
    #[error("exactly one of `limits` or `car` is required")]
    NotExactlyOneModel,
    /// A field that must be finite and positive is not.
    #[error("`{field}` must be a finite number > 0, got {value}")]
    NotPositive {
        /// Field path, for example `limits.v_max`.
        field: &'static str,
        /// Value given.
        value: f64,
    },
    /// `car.f_min` must be a finite negative number.
    #[error("`car.f_min` must be a finite number < 0, got {value}")]
    BrakingForceNotNegative {
        /// Value given.
        value: f64,
    },
    /// Friction cannot carry the tangential force alone, so no curvature is admissible.
    #[error(
        "`car`: friction mu*g = {grip:.4} m/s^2 is not above the largest tangential acceleration {tangential:.4} m/s^2, so the robot cannot steer at any speed"
    )]
    NoGripLeft {
        /// `mu * g`.
        grip: f64,
        /// `max(f_max, -f_min) / mass`.
        tangential: f64,
    },
}

/// Limits a robot must respect, plus the curvature bound of a car-like robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dynamics {
    /// Double-integrator limits.
    pub limits: Limits,
    /// For car-like robots: the largest admissible `|curvature|` (1 / rho_min); the path must
    /// stay below it and be curvature-continuous.
    pub max_curvature: Option<f64>,
}

fn positive(field: &'static str, value: f64) -> Result<f64, LimitsError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(LimitsError::NotPositive { field, value })
    }
}

impl Limits {
    /// Limits from a `limits` object.
    pub fn from_spec(spec: &LimitsSpec) -> Result<Limits, LimitsError> {
        let a_max = positive("limits.a_max", spec.a_max)?;
        Ok(Limits {
            v_max: positive("limits.v_max", spec.v_max)?,
            a_max,
            d_max: match spec.d_max {
                Some(d) => positive("limits.d_max", d)?,
                None => a_max,
            },
        })
    }
}

impl Dynamics {
    /// Reduces a robot's `limits` or `car` object (exactly one of them) to constant limits.
    pub fn from_specs(
        limits: Option<&LimitsSpec>,
        car: Option<&CarSpec>,
    ) -> Result<Dynamics, LimitsError> {
        match (limits, car) {
            (Some(spec), None) => Ok(Dynamics {
                limits: Limits::from_spec(spec)?,
                max_curvature: None,
            }),
            (None, Some(car)) => Dynamics::from_car(car),
            _ => Err(LimitsError::NotExactlyOneModel),
        }
    }

    /// The car model of `planner/METHOD.md` section 4: `a_max = f_max/m`, `d_max = -f_min/m`, and the
    /// curvature bound `sqrt(mu^2 g^2 - (max(f_max, -f_min)/m)^2) / v_max^2` under which the
    /// friction circle never binds.
    pub fn from_car(car: &CarSpec) -> Result<Dynamics, LimitsError> {
        let mass = positive("car.mass", car.mass)?;
        let f_max = positive("car.f_max", car.f_max)?;
        if !(car.f_min.is_finite() && car.f_min < 0.0) {
            return Err(LimitsError::BrakingForceNotNegative { value: car.f_min });
        }
        let mu = positive("car.mu", car.mu)?;
        let v_max = positive("car.v_max", car.v_max)?;
        let grip = mu * GRAVITY;
        let tangential = f_max.max(-car.f_min) / mass;
        if grip <= tangential {
            return Err(LimitsError::NoGripLeft { grip, tangential });
        }
        Ok(Dynamics {
            limits: Limits {
                v_max,
                a_max: f_max / mass,
                d_max: -car.f_min / mass,
            },
            max_curvature: Some((grip * grip - tangential * tangential).sqrt() / (v_max * v_max)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn car_reduces_to_constant_limits_and_curvature_bound() {
        let d = Dynamics::from_car(&CarSpec {
            mass: 400.0,
            f_max: 200.0,
            f_min: -300.0,
            mu: 0.5,
            v_max: 1.5,
        })
        .expect("valid car");
        assert_eq!(d.limits.a_max, 0.5);
        assert_eq!(d.limits.d_max, 0.75);
        let expected = ((0.5f64 * 9.81).powi(2) - 0.75f64.powi(2)).sqrt() / 2.25;
        assert!((d.max_curvature.expect("car") - expected).abs() < 1e-12);
    }

    #[test]
    fn d_max_defaults_to_a_max() {
        let l = Limits::from_spec(&LimitsSpec {
            v_max: 1.0,
            a_max: 0.5,
            d_max: None,
        })
        .expect("valid");
        assert_eq!(l.d_max, 0.5);
    }
}
