//! A picture of a plan (placeholder replaced below).
use crate::schedule::Plan;
use kinofleet_shared::Fleet;

/// Renders `plan` as SVG.
pub fn render(_fleet: &Fleet, _plan: &Plan) -> String {
    String::new()
}
