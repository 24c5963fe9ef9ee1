//! The reference thread: a plain absolute `clock_nanosleep` loop at the executor's period and
//! priority, as cyclictest runs one. Measured in the same run, it is the machine's floor under
//! the same load: the executor cannot wake more punctually than it. Its deadlines fall half a
//! period after the loop's (cyclictest's `-d` distance), so on a shared CPU neither waits for
//! the other's work.

use super::report::Quantiles;
use crate::clock::{Clock, MonotonicClock};
use crate::realtime::{go_realtime, pin_to_cpu};
use crate::stats::nanosecond_histogram;
use std::sync::atomic::{AtomicBool, Ordering};

/// How the reference thread runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceSettings {
    /// Period, ns.
    pub period_ns: u64,
    /// SCHED_FIFO priority (0: normal scheduler).
    pub priority: u8,
    /// CPU to pin to.
    pub cpu: Option<usize>,
}

/// What the reference thread measured.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceFigures {
    /// Its wake-up latency, ns.
    pub jitter: Quantiles,
    /// The scheduler it ran under.
    pub scheduler: String,
    /// Its CPU affinity.
    pub affinity: String,
}

/// Sleeps to absolute deadlines `period_ns` apart until `stop`, recording each wake-up's
/// latency.
pub fn run(settings: ReferenceSettings, stop: &AtomicBool) -> ReferenceFigures {
    let affinity = settings
        .cpu
        .map_or_else(|| "not pinned".to_string(), pin_to_cpu);
    let scheduler = go_realtime(settings.priority);
    let mut jitter = nanosecond_histogram();
    let clock = MonotonicClock;
    let period = settings.period_ns.max(1);
    let mut deadline = clock.now_ns() / period * period + period + period / 2;
    while !stop.load(Ordering::Relaxed) {
        clock.sleep_until(deadline);
        let woke = clock.now_ns();
        jitter.saturating_record(woke.saturating_sub(deadline).max(1));
        deadline += period;
        if woke > deadline {
            deadline += (woke - deadline) / period * period + period;
        }
    }
    ReferenceFigures {
        jitter: Quantiles::of(&jitter),
        scheduler,
        affinity,
    }
}
