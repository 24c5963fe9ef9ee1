//! A latency measurement's figures: percentiles to p99.99, the worst ticks, and the
//! conditions (machine, scheduler, affinity, load) without which a figure means nothing.

use super::reference::ReferenceFigures;
use crate::stats::{LoopStats, TickRecord};
use hdrhistogram::Histogram;

/// Percentiles of one quantity, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Quantiles {
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// 99.99th percentile.
    pub p9999: u64,
    /// Largest.
    pub max: u64,
    /// Samples.
    pub count: u64,
}

impl Quantiles {
    /// The percentiles of `h`.
    pub fn of(h: &Histogram<u64>) -> Quantiles {
        Quantiles {
            p50: h.value_at_quantile(0.5),
            p90: h.value_at_quantile(0.9),
            p99: h.value_at_quantile(0.99),
            p999: h.value_at_quantile(0.999),
            p9999: h.value_at_quantile(0.9999),
            max: h.max(),
            count: h.len(),
        }
    }

    fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "p50_ns": self.p50, "p90_ns": self.p90, "p99_ns": self.p99,
            "p99_9_ns": self.p999, "p99_99_ns": self.p9999, "max_ns": self.max,
            "count": self.count,
        })
    }

    fn row(&self, name: &str) -> String {
        let us = |ns: u64| format!("{:>9.1}", ns as f64 / 1e3);
        format!(
            "{name:<18}{}{}{}{}{}{}  {:>8}",
            us(self.p50),
            us(self.p90),
            us(self.p99),
            us(self.p999),
            us(self.p9999),
            us(self.max),
            self.count
        )
    }
}

/// What a measurement ran under.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Conditions {
    /// Loop rate, Hz.
    pub rate_hz: f64,
    /// Measured time, s.
    pub seconds: f64,
    /// Robots driven.
    pub robots: usize,
    /// The loop thread's scheduler.
    pub scheduler: String,
    /// Its CPU affinity.
    pub affinity: String,
    /// Whether memory is locked.
    pub memory: String,
    /// Hybrid wake spin, ns (0: plain sleep).
    pub spin_ns: u64,
    /// The load started beside the loop.
    pub load: String,
    /// Monotonic time of the first measured tick's deadline neighbourhood, ns.
    pub started_ns: u64,
    /// Setpoints the sink could not send.
    pub unsent_setpoints: u64,
}

/// One of the worst ticks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorstTick {
    /// When it woke, ms after the measurement began.
    pub at_ms: f64,
    /// Its wake-up latency, ns.
    pub jitter_ns: u64,
    /// Its work, ns.
    pub compute_ns: u64,
}

/// How many worst ticks a report lists.
pub const WORST_TICKS: usize = 10;
/// A tick waking later than this after its deadline is counted apart, ns (the 2 ms).
pub const LATE_TICK_NS: u64 = 2_000_000;

/// The figures of one measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct LatencyReport {
    /// What it ran under.
    pub conditions: Conditions,
    /// The machine: CPU model, CPUs, kernel.
    pub machine: String,
    /// The loop's wake-up latency, ns.
    pub jitter: Quantiles,
    /// Its work per tick, ns.
    pub compute: Quantiles,
    /// The reference thread, when it ran.
    pub reference: Option<ReferenceFigures>,
    /// Setpoint latency executor to a busy-polling endpoint, when one ran (`Err`: it could not
    /// be set up, and why).
    pub endpoint: Option<Result<Quantiles, String>>,
    /// Setpoint latency executor to each `kinofleet-sim` endpoint process, when they ran.
    pub sims: Vec<super::load::SimLatency>,
    /// Ticks whose work ended after the next deadline.
    pub overruns: u64,
    /// Deadlines skipped after overruns.
    pub skipped: u64,
    /// Ticks that woke more than [`LATE_TICK_NS`] late.
    pub late_ticks: usize,
    /// The [`WORST_TICKS`] latest wake-ups, latest first.
    pub worst: Vec<WorstTick>,
    /// Time spent spinning in hybrid wakes, ns.
    pub spun_ns: u64,
}

impl LatencyReport {
    /// The report of a measured run.
    pub fn new(
        conditions: Conditions,
        stats: &LoopStats,
        spun_ns: u64,
        reference: Option<ReferenceFigures>,
        endpoint: Option<Result<Quantiles, String>>,
    ) -> LatencyReport {
        let timeline = stats.timeline();
        let began = timeline
            .first()
            .map_or(conditions.started_ns, |t| t.woke_ns);
        LatencyReport {
            machine: machine(),
            jitter: Quantiles::of(stats.jitter_histogram()),
            compute: Quantiles::of(stats.compute_histogram()),
            reference,
            endpoint,
            sims: Vec::new(),
            overruns: stats.overruns,
            skipped: stats.skipped,
            late_ticks: timeline
                .iter()
                .filter(|t| t.jitter_ns > LATE_TICK_NS)
                .count(),
            worst: worst_ticks(timeline, began),
            spun_ns,
            conditions,
        }
    }

    /// The executor's p99 jitter over the reference thread's (`None` without a reference).
    pub fn p99_ratio(&self) -> Option<f64> {
        self.reference
            .as_ref()
            .map(|r| self.jitter.p99 as f64 / r.jitter.p99.max(1) as f64)
    }

    /// The report as a table for people.
    pub fn table(&self) -> String {
        let c = &self.conditions;
        let mut out = vec![
            format!(
                "kinofleet-executor latency: {} robots at {} Hz for {} s",
                c.robots, c.rate_hz, c.seconds
            ),
            format!("machine   {}", self.machine),
            format!(
                "loop      {}, {}, {}, {}",
                c.scheduler,
                c.affinity,
                c.memory,
                spin_text(c.spin_ns)
            ),
            format!("load      {}", c.load),
            format!(
                "{:<18}{:>9}{:>9}{:>9}{:>9}{:>9}{:>9}  {:>8}",
                "(us)", "p50", "p90", "p99", "p99.9", "p99.99", "max", "samples"
            ),
            self.jitter.row("loop jitter"),
        ];
        if let Some(r) = &self.reference {
            out.push(r.jitter.row("reference jitter"));
        }
        out.push(self.compute.row("compute per tick"));
        match &self.endpoint {
            Some(Ok(q)) => out.push(q.row("setpoint latency")),
            Some(Err(e)) => out.push(format!("setpoint latency  not measured: {e}")),
            None => {}
        }
        for (k, sim) in self.sims.iter().enumerate() {
            out.push(sim_row(k, sim));
        }
        if let (Some(ratio), Some(r)) = (self.p99_ratio(), &self.reference) {
            out.push(format!(
                "loop p99 / reference p99: {ratio:.2} (reference: {}, {})",
                r.scheduler, r.affinity
            ));
        }
        out.push(format!(
            "overruns {}, skipped deadlines {}, ticks woken > {} ms late: {}, unsent setpoints {}",
            self.overruns,
            self.skipped,
            LATE_TICK_NS / 1_000_000,
            self.late_ticks,
            c.unsent_setpoints
        ));
        if c.spin_ns > 0 {
            let per_tick = self.spun_ns as f64 / self.jitter.count.max(1) as f64;
            out.push(format!(
                "spin budget: {:.1} ms in all, {:.1} us per tick",
                self.spun_ns as f64 / 1e6,
                per_tick / 1e3
            ));
        }
        let worst: Vec<String> = self
            .worst
            .iter()
            .map(|w| {
                format!(
                    "{:.1} ms: {:.1} us (compute {:.1} us)",
                    w.at_ms,
                    w.jitter_ns as f64 / 1e3,
                    w.compute_ns as f64 / 1e3
                )
            })
            .collect();
        out.push(format!("worst wake-ups: {}", worst.join("; ")));
        out.join("\n")
    }

    /// The report as JSON for machines (times in ns).
    pub fn json(&self) -> serde_json::Value {
        let c = &self.conditions;
        serde_json::json!({
            "format": "kinofleet-latency/1",
            "conditions": {
                "robots": c.robots, "rate_hz": c.rate_hz, "seconds": c.seconds,
                "scheduler": c.scheduler, "affinity": c.affinity, "memory": c.memory,
                "spin_ns": c.spin_ns, "load": c.load, "machine": self.machine,
            },
            "jitter": self.jitter.json(),
            "compute": self.compute.json(),
            "reference": self.reference.as_ref().map(|r| serde_json::json!({
                "jitter": r.jitter.json(), "scheduler": r.scheduler, "affinity": r.affinity,
            })),
            "setpoint_latency": match &self.endpoint {
                Some(Ok(q)) => q.json(),
                Some(Err(e)) => serde_json::json!({ "error": e }),
                None => serde_json::Value::Null,
            },
            "sim_setpoint_latency": self.sims.iter().map(|s| serde_json::json!({
                "robots": s.robots,
                "latency": match &s.latency {
                    Ok(l) => serde_json::json!({
                        "count": l.count, "p50_ns": l.p50, "p99_ns": l.p99,
                        "p99_9_ns": l.p999, "max_ns": l.max,
                    }),
                    Err(e) => serde_json::json!({ "error": e }),
                },
            })).collect::<Vec<_>>(),
            "p99_ratio": self.p99_ratio(),
            "overruns": self.overruns,
            "skipped": self.skipped,
            "late_ticks": self.late_ticks,
            "late_tick_ns": LATE_TICK_NS,
            "unsent_setpoints": c.unsent_setpoints,
            "spun_ns": self.spun_ns,
            "worst": self.worst.iter().map(|w| serde_json::json!({
                "at_ms": w.at_ms, "jitter_ns": w.jitter_ns, "compute_ns": w.compute_ns,
            })).collect::<Vec<_>>(),
        })
    }
}

/// One simulated endpoint's setpoint latency as a table line.
fn sim_row(k: usize, sim: &super::load::SimLatency) -> String {
    let us = |ns: u64| ns as f64 / 1e3;
    match &sim.latency {
        Ok(l) => format!(
            "setpoint latency at kinofleet-sim {k} ({} robots): p50 {:.1}, p99 {:.1}, p99.9 {:.1}, max {:.1} us over {} setpoints",
            sim.robots.len(),
            us(l.p50),
            us(l.p99),
            us(l.p999),
            us(l.max),
            l.count
        ),
        Err(e) => format!("setpoint latency at kinofleet-sim {k}: not measured: {e}"),
    }
}

fn spin_text(spin_ns: u64) -> String {
    if spin_ns == 0 {
        "plain absolute sleep".to_string()
    } else {
        format!(
            "hybrid wake (sleep, then spin the last {:.0} us)",
            spin_ns as f64 / 1e3
        )
    }
}

/// The [`WORST_TICKS`] latest wake-ups of `timeline`, latest first.
fn worst_ticks(timeline: &[TickRecord], began_ns: u64) -> Vec<WorstTick> {
    let mut ticks: Vec<&TickRecord> = timeline.iter().collect();
    ticks.sort_by_key(|t| std::cmp::Reverse(t.jitter_ns));
    ticks
        .into_iter()
        .take(WORST_TICKS)
        .map(|t| WorstTick {
            at_ms: t.woke_ns.saturating_sub(began_ns) as f64 / 1e6,
            jitter_ns: t.jitter_ns,
            compute_ns: t.compute_ns,
        })
        .collect()
}

/// CPU model, CPU count and kernel release, from /proc.
fn machine() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            info.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".to_string());
    // Counted from /proc (the loop thread may be pinned, which `available_parallelism` sees).
    let cpus = std::fs::read_to_string("/proc/cpuinfo").map_or(0, |info| {
        info.lines().filter(|l| l.starts_with("processor")).count()
    });
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map_or_else(|_| "unknown".to_string(), |k| k.trim().to_string());
    format!("{model}, {cpus} CPUs, Linux {kernel}")
}
