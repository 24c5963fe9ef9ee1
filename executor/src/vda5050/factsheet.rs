//! What the master control checks in a vehicle's `factsheet`: that the vehicle can drive the
//! schedule's motion (its speed, acceleration and braking are at least the robot's limits in
//! the scenario, so it can follow every profile and stop at the end of any base the schedule
//! releases) and how often it accepts orders (`minOrderInterval`).
//!
//! When to use: on every message of a vehicle's `factsheet` topic, before its first order.

use kinofleet_shared::dynamics::Limits;
use serde::Deserialize;

/// The part of a VDA 5050 `factsheet` the master control reads.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Factsheet {
    /// Speed and acceleration limits.
    pub physical_parameters: PhysicalParameters,
    /// Message limits and timing.
    pub protocol_limits: ProtocolLimits,
}

/// A factsheet's `physicalParameters` (the fields read).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct PhysicalParameters {
    /// Top speed, m/s.
    pub speed_max: f64,
    /// Largest acceleration, m/s^2.
    pub acceleration_max: f64,
    /// Largest deceleration, m/s^2.
    pub deceleration_max: f64,
}

/// A factsheet's `protocolLimits` (the field read).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct ProtocolLimits {
    /// Timing.
    pub timing: Timing,
}

/// A factsheet's `protocolLimits.timing` (the field read).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Timing {
    /// Shortest interval between two orders the vehicle accepts, s.
    pub min_order_interval: f64,
}

/// Why a vehicle cannot drive its robot's schedule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FactsheetRejection {
    /// Not JSON, or a required field missing or of the wrong type.
    #[error("malformed factsheet: {0}")]
    Malformed(String),
    /// A limit below the scenario's: the vehicle could not follow the planned profile.
    #[error("physicalParameters.{field} = {vehicle} is below the scenario's {scenario}")]
    BelowScenario {
        /// The factsheet field.
        field: &'static str,
        /// The vehicle's value.
        vehicle: f64,
        /// The scenario's.
        scenario: f64,
    },
    /// `minOrderInterval` negative or not finite.
    #[error("protocolLimits.timing.minOrderInterval = {0} is not an interval")]
    BadInterval(f64),
}

/// Relative rounding allowed when a vehicle's limit is compared with the scenario's.
const LIMIT_ROUNDING: f64 = 1e-6;

impl Factsheet {
    /// Reads a factsheet message and checks it against the robot's `limits`: the vehicle's
    /// `minOrderInterval`, s, when it can drive the schedule.
    pub fn check(text: &str, limits: &Limits) -> Result<f64, FactsheetRejection> {
        let sheet: Factsheet =
            serde_json::from_str(text).map_err(|e| FactsheetRejection::Malformed(e.to_string()))?;
        let p = sheet.physical_parameters;
        for (field, vehicle, scenario) in [
            ("speedMax", p.speed_max, limits.v_max),
            ("accelerationMax", p.acceleration_max, limits.a_max),
            ("decelerationMax", p.deceleration_max, limits.d_max),
        ] {
            if !(vehicle >= scenario * (1.0 - LIMIT_ROUNDING)) {
                return Err(FactsheetRejection::BelowScenario {
                    field,
                    vehicle,
                    scenario,
                });
            }
        }
        let interval = sheet.protocol_limits.timing.min_order_interval;
        if !(interval.is_finite() && interval >= 0.0) {
            return Err(FactsheetRejection::BadInterval(interval));
        }
        Ok(interval)
    }
}
