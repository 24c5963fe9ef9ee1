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

/// Jitter (actual minus intended wake time) and compute time per tick.
#[derive(Debug, Clone)]
pub struct LoopStats {
    jitter: Histogram<u64>,
    compute: Histogram<u64>,
    /// Ticks whose work ended after the next deadline.
    pub overruns: u64,
    /// Deadlines skipped after overruns.
    pub skipped: u64,
}

/// Largest value a histogram tracks exactly: 10 s in ns; larger values saturate.
const HISTOGRAM_MAX_NS: u64 = 10_000_000_000;

impl LoopStats {
    /// Allocates both histograms (3 significant digits, 1 ns to 10 s).
    pub fn new() -> LoopStats {
        let histogram = || {
            Histogram::new_with_bounds(1, HISTOGRAM_MAX_NS, 3)
                .unwrap_or_else(|_| unreachable!("valid bounds"))
        };
        LoopStats {
            jitter: histogram(),
            compute: histogram(),
            overruns: 0,
            skipped: 0,
        }
    }

    /// Records one tick (never allocates).
    pub fn record(&mut self, jitter_ns: u64, compute_ns: u64) {
        self.jitter.saturating_record(jitter_ns.max(1));
        self.compute.saturating_record(compute_ns.max(1));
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
