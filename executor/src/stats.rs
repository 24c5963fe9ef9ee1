//! Loop statistics in histograms allocated once, before the loop starts.

use hdrhistogram::Histogram;

/// p50 / p99 / p99.9 / max of one quantity, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Percentiles {
    /// Median.
    pub p50: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Largest.
    pub max: u64,
    /// Samples.
    pub count: u64,
}

/// One tick as the timeline keeps it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickRecord {
    /// When the tick woke, monotonic ns.
    pub woke_ns: u64,
    /// Its wake-up latency, ns.
    pub jitter_ns: u64,
    /// Its work, ns.
    pub compute_ns: u64,
}

/// Jitter (actual minus intended wake time) and compute time per tick; optionally every tick
/// in a timeline allocated up front (the latency tool's worst ticks and jitter over time).
#[derive(Debug, Clone)]
pub struct LoopStats {
    jitter: Histogram<u64>,
    compute: Histogram<u64>,
    /// Every tick while capacity lasts (empty capacity: no timeline).
    timeline: Vec<TickRecord>,
    /// Ticks whose work ended after the next deadline.
    pub overruns: u64,
    /// Deadlines skipped after overruns.
    pub skipped: u64,
}

/// Largest value a histogram tracks exactly: 10 s in ns; larger values saturate.
const HISTOGRAM_MAX_NS: u64 = 10_000_000_000;

/// A latency histogram: 3 significant digits, 1 ns to 10 s (larger values saturate when
/// recorded with `saturating_record`). Allocates.
pub fn nanosecond_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, HISTOGRAM_MAX_NS, 3)
        .unwrap_or_else(|_| unreachable!("valid bounds"))
}

impl LoopStats {
    /// Allocates both histograms ([`nanosecond_histogram`]).
    pub fn new() -> LoopStats {
        LoopStats {
            jitter: nanosecond_histogram(),
            compute: nanosecond_histogram(),
            timeline: Vec::new(),
            overruns: 0,
            skipped: 0,
        }
    }

    /// Like [`LoopStats::new`], also keeping the first `ticks` ticks in a timeline
    /// allocated now.
    pub fn with_timeline(ticks: usize) -> LoopStats {
        LoopStats {
            timeline: Vec::with_capacity(ticks),
            ..LoopStats::new()
        }
    }

    /// Records one tick that woke at `woke_ns` (never allocates).
    pub fn record(&mut self, woke_ns: u64, jitter_ns: u64, compute_ns: u64) {
        self.jitter.saturating_record(jitter_ns.max(1));
        self.compute.saturating_record(compute_ns.max(1));
        if self.timeline.len() < self.timeline.capacity() {
            self.timeline.push(TickRecord {
                woke_ns,
                jitter_ns,
                compute_ns,
            });
        }
    }

    /// The ticks kept (see [`LoopStats::with_timeline`]).
    pub fn timeline(&self) -> &[TickRecord] {
        &self.timeline
    }

    /// The jitter histogram, ns.
    pub fn jitter_histogram(&self) -> &Histogram<u64> {
        &self.jitter
    }

    /// The compute-time histogram, ns.
    pub fn compute_histogram(&self) -> &Histogram<u64> {
        &self.compute
    }

    fn percentiles(h: &Histogram<u64>) -> Percentiles {
        Percentiles {
            p50: h.value_at_quantile(0.5),
            p99: h.value_at_quantile(0.99),
            p999: h.value_at_quantile(0.999),
            max: h.max(),
            count: h.len(),
        }
    }

    /// Loop jitter.
    pub fn jitter(&self) -> Percentiles {
        Self::percentiles(&self.jitter)
    }

    /// Compute time per tick.
    pub fn compute(&self) -> Percentiles {
        Self::percentiles(&self.compute)
    }
}

impl Default for LoopStats {
    fn default() -> Self {
        LoopStats::new()
    }
}
