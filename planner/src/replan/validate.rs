//! Stage 1 of a replan: the request itself names each robot of the fleet at most once.

use super::{PathChange, ReplanError};
use kinofleet_shared::Fleet;
use std::collections::HashMap;

/// The changes by robot id, or the first defect of the request: no change, an unknown robot,
/// a robot changed twice.
pub(super) fn validate_changes<'c>(
    fleet: &Fleet,
    changes: &'c [PathChange],
) -> Result<HashMap<&'c str, &'c PathChange>, ReplanError> {
    if changes.is_empty() {
        return Err(ReplanError::Empty);
    }
    let mut changed = HashMap::new();
    for c in changes {
        if !fleet.robots.iter().any(|r| r.body.id == c.robot) {
            return Err(ReplanError::UnknownRobot(c.robot.clone()));
        }
        if changed.insert(c.robot.as_str(), c).is_some() {
            return Err(ReplanError::DuplicateRobot(c.robot.clone()));
        }
    }
    Ok(changed)
}
