//! Building plans from bundled scenarios for the executor's tests.
#![allow(dead_code)]

use kinofleet_executor::clock::SimClock;
use kinofleet_executor::executor::{DEFAULT_SETPOINT_HORIZON_NS, Executor};
use kinofleet_executor::gating::GatingConfig;
use kinofleet_executor::plan::ActivePlan;
use kinofleet_executor::run::{HANDOVER_SLOTS, Handover, LoopConfig, RobotLink, run};
use kinofleet_executor::stats::LoopStats;
use kinofleet_shared::Fleet;
use kinofleet_shared::document::ScheduleDoc;
use kinofleet_shared::ipc::zeroed::zeroed_in_place;
use kinofleet_shared::ipc::{ScheduleMsg, SetpointMsg, encode_schedule};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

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
    ScheduleDoc::uncoordinated(fleet)
}

/// The plan an executor would build from the message for `doc`.
pub fn plan(
    fleet: &Fleet,
    doc: &ScheduleDoc,
    id: u64,
    start_ns: u64,
    switch_ns: u64,
) -> Arc<ActivePlan> {
    plan_with_flags(fleet, doc, (id, start_ns, switch_ns), 0)
}

/// [`plan`] with `flags` set in the message (id, start and switch in the tuple), say
/// `SCHEDULE_RESETS_CLOCKS` for a plan made from the robots' measured states.
pub fn plan_with_flags(
    fleet: &Fleet,
    doc: &ScheduleDoc,
    (id, start_ns, switch_ns): (u64, u64, u64),
    flags: u32,
) -> Arc<ActivePlan> {
    let mut slot = Box::<ScheduleMsg>::new_uninit();
    let msg = zeroed_in_place(&mut slot);
    encode_schedule(msg, fleet, doc, id, start_ns, switch_ns).expect("fits");
    msg.flags |= flags;
    ActivePlan::from_message(msg, 1.0).expect("valid")
}

/// Runs `ticks` ticks of `period_ns` in simulated time with `plans` queued up front.
pub fn run_simulated(
    clock: &SimClock,
    period_ns: u64,
    ticks: u64,
    plans: Vec<Arc<ActivePlan>>,
    sink: &mut impl RobotLink,
) -> LoopStats {
    run_simulated_with(&mut open_loop(), clock, period_ns, ticks, plans, sink)
}

/// [`run_simulated`] with `executor` (say [`closed_loop`], for a link that reports states).
pub fn run_simulated_with(
    executor: &mut Executor,
    clock: &SimClock,
    period_ns: u64,
    ticks: u64,
    plans: Vec<Arc<ActivePlan>>,
    sink: &mut impl RobotLink,
) -> LoopStats {
    let mut queue_in = heapless::spsc::Queue::<Arc<ActivePlan>, HANDOVER_SLOTS>::new();
    let mut queue_out = heapless::spsc::Queue::<Arc<ActivePlan>, HANDOVER_SLOTS>::new();
    let (mut tx, incoming) = queue_in.split();
    let (retired, _) = queue_out.split();
    for plan in plans {
        assert!(tx.enqueue(plan).is_ok(), "hand-over queue full");
    }
    let mut handover = Handover { incoming, retired };
    let mut stats = LoopStats::new();
    let config = LoopConfig {
        period_ns,
        max_ticks: Some(ticks),
        stop_when_finished: false,
        status_every: 0,
    };
    run(
        clock,
        config,
        executor,
        &mut handover,
        sink,
        &mut stats,
        &AtomicBool::new(false),
    );
    stats
}

/// An executor in closed loop with the default settings, as a fleet runs it: its commands
/// follow the robots' reported states.
pub fn closed_loop() -> Executor {
    Executor::with_config(DEFAULT_SETPOINT_HORIZON_NS, GatingConfig::default())
}

/// An executor that takes its commands as the robots' states (these tests have no robots).
pub fn open_loop() -> Executor {
    Executor::with_config(
        DEFAULT_SETPOINT_HORIZON_NS,
        GatingConfig {
            open_loop: true,
            ..GatingConfig::default()
        },
    )
}

/// One tick as the loop runs it, without robot states: the schedule that took over at it
/// (if any) and the setpoints.
pub fn step(ex: &mut Executor, now: u64) -> (Option<u64>, Vec<SetpointMsg>) {
    let took_over = ex.take_over(now).map(|p| p.schedule_id);
    (took_over, ex.tick(now, &[]).to_vec())
}
