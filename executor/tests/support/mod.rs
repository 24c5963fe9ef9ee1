//! Building plans from bundled scenarios for the executor's tests.
#![allow(dead_code)]

use kinofleet_executor::plan::ActivePlan;
use kinofleet_shared::Fleet;
use kinofleet_shared::document::{RobotScheduleDoc, SCHEDULE_FORMAT, ScheduleDoc};
use kinofleet_shared::ipc::zeroed::zeroed_in_place;
use kinofleet_shared::ipc::{ScheduleMsg, encode_schedule};
use kinofleet_shared::profile::Profile;
use std::sync::Arc;

/// A bundled scenario.
pub fn scenario(name: &str) -> Fleet {
    Fleet::load(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(format!("../tests/scenarios/{name}.json")),
    )
    .expect("bundled scenario")
}

/// Every robot driving alone at full speed (not collision-free: the executor does not care).
pub fn fastest_schedule(fleet: &Fleet) -> ScheduleDoc {
    let robots: Vec<RobotScheduleDoc> = fleet
        .robots
        .iter()
        .map(|r| RobotScheduleDoc {
            id: r.body.id.clone(),
            length: r.body.path.length(),
            phases: Profile::fastest_alone(r.body.path.length(), &r.dynamics.limits)
                .phases()
                .to_vec(),
        })
        .collect();
    let makespan = robots
        .iter()
        .map(|r| r.phases[r.phases.len() - 1].t)
        .fold(0.0, f64::max);
    ScheduleDoc {
        format: SCHEDULE_FORMAT.into(),
        scenario: fleet.name.clone(),
        model: "test".into(),
        makespan,
        lower_bound: None,
        robots,
        stats: None,
    }
}

/// The plan an executor would build from the message for `doc`.
pub fn plan(
    fleet: &Fleet,
    doc: &ScheduleDoc,
    id: u64,
    start_ns: u64,
    switch_ns: u64,
) -> Arc<ActivePlan> {
    let mut slot = Box::<ScheduleMsg>::new_uninit();
    let msg = zeroed_in_place(&mut slot);
    encode_schedule(msg, fleet, doc, id, start_ns, switch_ns).expect("fits");
    ActivePlan::from_message(msg, 1.0).expect("valid")
}
