//! The fixed-rate loop: absolute deadlines, plan hand-over through lock-free queues, setpoints
//! to a sink, statistics. Generic over the clock and the sink so tests run it in simulated time.

use crate::clock::Clock;
use crate::executor::Executor;
use crate::gating::Report;
use crate::plan::ActivePlan;
use crate::stats::LoopStats;
use heapless::spsc::{Consumer, Producer};
use kinofleet_shared::ipc::{EXECUTOR_FINAL, ExecutorStatusMsg, MAX_ROBOTS, SetpointMsg};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Capacity of the plan hand-over queues (a power of two; one slot stays free).
pub const HANDOVER_SLOTS: usize = 8;

/// The executor's connection to the robots: where setpoints go each tick and where their
/// states come from (iceoryx2 services in production, simulated robots in tests).
pub trait RobotLink {
    /// Delivers one tick's setpoints (each names its robot's index in the plan). Must not
    /// block.
    fn deliver(&mut self, setpoints: &[SetpointMsg]);

    /// Fills `into` (the running plan's robot order) with each robot's newest state since
    /// the last call (`None`: nothing new). Must not block.
    fn states(&mut self, into: &mut [Option<Report>]);

    /// Called when a plan arrives, well before its take-over (a schedule starts, and a replan
    /// switches, at least a lead after it is published): the place to collect per-robot ports
    /// made off the loop, or make those still missing (may allocate; happens only on arrival,
    /// never on a take-over tick).
    fn plan_offered(&mut self, _plan: &ActivePlan) {}

    /// Called when a new plan has become current, before its first setpoints: the place to
    /// put the ports prepared by [`RobotLink::plan_offered`] in the plan's robot order
    /// (creates none).
    fn plan_changed(&mut self, _plan: &ActivePlan) {}

    /// Delivers a status (every [`LoopConfig::status_every`] ticks). Must not block.
    fn status(&mut self, _status: &ExecutorStatusMsg) {}

    /// An operator's pause (`Some(true)`) or resume (`Some(false)`) since the last call.
    /// Must not block.
    fn command(&mut self) -> Option<bool> {
        None
    }
}

/// The loop's ends of the two plan queues.
pub struct Handover<'q> {
    /// Validated plans from the receiver.
    pub incoming: Consumer<'q, Arc<ActivePlan>>,
    /// Displaced plans back to the receiver, to be dropped off the loop.
    pub retired: Producer<'q, Arc<ActivePlan>>,
}

/// Loop settings.
#[derive(Debug, Clone, Copy)]
pub struct LoopConfig {
    /// Tick period, ns.
    pub period_ns: u64,
    /// Stop after this many ticks (`None`: until `stop` is set).
    pub max_ticks: Option<u64>,
    /// Stop once the running plan has finished and nothing is pending.
    pub stop_when_finished: bool,
    /// Publish a status every this many ticks, and a final one when the loop ends (0: never).
    pub status_every: u64,
}

/// Each tick: operator commands, take-over, robot states, setpoints. Runs the loop from the clock's next period boundary until `stop` is set (or `max_ticks`).
///
/// Deadlines are absolute: tick `k` is due at `first + k * period`, so wake-up latency never
/// accumulates. After an overrun the missed deadlines are skipped, not bunched. Plans arrive
/// on `handover.incoming`; displaced plans leave on `handover.retired` (when that queue is
/// full the executor keeps them until the next tick, never dropping them on the loop).
pub fn run<C: Clock, S: RobotLink>(
    clock: &C,
    config: LoopConfig,
    executor: &mut Executor,
    handover: &mut Handover<'_>,
    sink: &mut S,
    stats: &mut LoopStats,
    stop: &AtomicBool,
) {
    let period = config.period_ns.max(1);
    let mut deadline = clock.now_ns() / period * period + period;
    let mut ticks = 0u64;
    let mut reports = [None; MAX_ROBOTS];
    while !stop.load(Ordering::Relaxed) && config.max_ticks.is_none_or(|m| ticks < m) {
        clock.sleep_until(deadline);
        let mut woke = clock.now_ns();
        let mut arrived = false;
        while let Some(plan) = handover.incoming.dequeue() {
            sink.plan_offered(&plan);
            executor.offer(plan);
            arrived = true;
        }
        if arrived {
            // Preparing ports takes a while: the take-over is decided for when they are ready.
            woke = clock.now_ns();
        }
        if let Some(paused) = sink.command() {
            executor.set_paused(paused);
        }
        if let Some(plan) = executor.take_over(woke) {
            sink.plan_changed(plan);
        }
        reports.fill(None);
        sink.states(&mut reports);
        // The tick is for the instant the states were read: none is stamped after it, so every
        // robot of a new plan is taken over at this tick (regression: a state published while
        // they were read, stamped after the wake-up, put its robot off by one tick, and the
        // fleet's first setpoints came a tick apart).
        let read_at = clock.now_ns();
        sink.deliver(executor.tick(read_at, &reports));
        executor.retire(|old| handover.retired.enqueue(old));
        let done = clock.now_ns();
        stats.record(
            woke,
            woke.saturating_sub(deadline),
            done.saturating_sub(woke),
        );
        if config.stop_when_finished && executor.idle_after(woke) {
            break;
        }
        ticks += 1;
        if config.status_every > 0 && ticks.is_multiple_of(config.status_every) {
            sink.status(&status(executor, done, stats, &config, 0));
        }
        deadline += period;
        if done > deadline {
            stats.overruns += 1;
            let missed = (done - deadline) / period + 1;
            stats.skipped += missed;
            deadline += missed * period;
        }
    }
    if config.status_every > 0 {
        sink.status(&status(
            executor,
            clock.now_ns(),
            stats,
            &config,
            EXECUTOR_FINAL,
        ));
    }
}

/// The executor's status at `now_ns` with the loop's own figures.
fn status(
    executor: &Executor,
    now_ns: u64,
    stats: &LoopStats,
    config: &LoopConfig,
    flags: u64,
) -> ExecutorStatusMsg {
    let status = executor.status(now_ns, stats);
    ExecutorStatusMsg {
        period_ns: config.period_ns,
        flags: status.flags | flags,
        ..status
    }
}
