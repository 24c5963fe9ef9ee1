//! The fleet a latency measurement drives: a scenario's robots, or a synthetic fleet, on the
//! uncoordinated schedule (every robot at full speed along its own path, ignoring the others:
//! a load for the loop, never a plan to drive real robots with).

use super::{FleetSource, LatencyError};
use crate::plan::ActivePlan;
use kinofleet_shared::Fleet;
use kinofleet_shared::ipc::zeroed::zeroed_in_place;
use kinofleet_shared::ipc::{MAX_ROBOTS, ScheduleMsg, encode_schedule};
use std::sync::Arc;

/// Speed limit of the synthetic robots, m/s.
const SYNTHETIC_V_MAX: f64 = 1.0;
/// Lateral spacing of the synthetic robots' paths, m.
const SYNTHETIC_SPACING: f64 = 3.0;

/// The fleet of `source` and its scenario document; a synthetic one long enough to move for
/// `seconds`.
pub fn load(source: &FleetSource, seconds: f64) -> Result<(Fleet, String), LatencyError> {
    match source {
        FleetSource::Scenario(path) => {
            let fail = |reason: String| LatencyError::Scenario {
                path: path.clone(),
                reason,
            };
            let text = std::fs::read_to_string(path).map_err(|e| fail(e.to_string()))?;
            let fleet = Fleet::from_json(&text).map_err(|e| fail(e.to_string()))?;
            if fleet.robots.len() > MAX_ROBOTS {
                return Err(fail(format!(
                    "{} robots; the executor drives at most {MAX_ROBOTS}",
                    fleet.robots.len()
                )));
            }
            Ok((fleet, text))
        }
        FleetSource::Synthetic(n) if (1..=MAX_ROBOTS).contains(n) => synthetic(*n, seconds),
        FleetSource::Synthetic(n) => Err(LatencyError::FleetSize(*n)),
    }
}

/// `n` robots side by side, each on a line, an arc (so the loop evaluates curved pieces) and
/// a line, long enough to be moving for `seconds` and more.
fn synthetic(n: usize, seconds: f64) -> Result<(Fleet, String), LatencyError> {
    let length = SYNTHETIC_V_MAX * (seconds + 5.0);
    let (radius, angle) = (4.0_f64, 0.6_f64);
    let straight = ((length - radius * angle) / 2.0).max(0.5);
    let robots: Vec<String> = (0..n)
        .map(|i| {
            format!(
                r#"{{"id": "l{i:02}", "footprint": [[-0.5, -0.3], [0.5, -0.3], [0.5, 0.3], [-0.5, 0.3]],
                "path": {{"start": [0.0, {y}, 0.0], "segments": [{{"line": {straight}}},
                  {{"arc": {{"radius": {radius}, "angle": {angle}}}}}, {{"line": {straight}}}]}},
                "limits": {{"v_max": {SYNTHETIC_V_MAX}, "a_max": 0.5}}}}"#,
                y = i as f64 * SYNTHETIC_SPACING,
            )
        })
        .collect();
    let doc = format!(
        r#"{{"format": "kinofleet-scenario/1", "name": "latency{n}", "robots": [{}]}}"#,
        robots.join(",")
    );
    let fleet = Fleet::from_json(&doc)
        .map_err(|e| LatencyError::Settings(format!("synthetic fleet: {e}")))?;
    Ok((fleet, doc))
}

/// The uncoordinated schedule of `fleet` starting at `start_ns`, as the executor runs it.
pub fn plan(fleet: &Fleet, start_ns: u64) -> Result<Arc<ActivePlan>, LatencyError> {
    let doc = kinofleet_shared::document::ScheduleDoc::uncoordinated(fleet);
    let mut slot = Box::<ScheduleMsg>::new_uninit();
    let msg = zeroed_in_place(&mut slot);
    let invalid = |e: String| LatencyError::Settings(format!("the fleet's schedule: {e}"));
    encode_schedule(msg, fleet, &doc, 1, start_ns, 0).map_err(|e| invalid(e.to_string()))?;
    ActivePlan::from_message(msg, 1.0).map_err(|e| invalid(e.to_string()))
}
