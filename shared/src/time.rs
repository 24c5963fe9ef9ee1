//! Time as every kinofleet process states it: instants on CLOCK_MONOTONIC in nanoseconds, and
//! the [`ScheduleClock`] that maps them to schedule seconds.
//!
//! When to use: whenever a monotonic instant becomes schedule time or back. Every process
//! (planner, executor, endpoints, the demo) converts through [`ScheduleClock`], so the rule
//! "schedule time = (now - start) x time scale" is written once.

/// CLOCK_MONOTONIC now, in ns: the clock every kinofleet process states times on.
pub fn monotonic_now_ns() -> u64 {
    use nix::time::{ClockId, clock_gettime};
    // CLOCK_MONOTONIC cannot fail on Linux; 0 would only make a schedule start late.
    clock_gettime(ClockId::CLOCK_MONOTONIC).map_or(0, |t| {
        t.tv_sec() as u64 * NANOS_PER_SECOND + t.tv_nsec() as u64
    })
}

/// Nanoseconds per second.
pub const NANOS_PER_SECOND: u64 = 1_000_000_000;

/// Maps monotonic instants to schedule time: schedule time 0 is `start_ns`, and schedule
/// time runs `time_scale` times faster than real time (1 on a real fleet; tests run faster).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScheduleClock {
    /// Monotonic instant of schedule time 0, ns.
    pub start_ns: u64,
    /// Schedule seconds per real second (positive).
    pub time_scale: f64,
}

impl ScheduleClock {
    /// A clock whose schedule time 0 is `start_ns`, running `time_scale` times real time.
    pub fn new(start_ns: u64, time_scale: f64) -> ScheduleClock {
        ScheduleClock {
            start_ns,
            time_scale,
        }
    }

    /// Schedule time (s) at monotonic instant `now_ns` (negative before the start).
    pub fn schedule_time(&self, now_ns: u64) -> f64 {
        (now_ns as f64 - self.start_ns as f64) / NANOS_PER_SECOND as f64 * self.time_scale
    }

    /// Schedule seconds that pass in `real_ns` nanoseconds of real time.
    pub fn span(&self, real_ns: u64) -> f64 {
        real_ns as f64 / NANOS_PER_SECOND as f64 * self.time_scale
    }

    /// The monotonic instant (ns) of schedule time `t` (clamped at 0 before the clock's
    /// epoch).
    pub fn instant(&self, t: f64) -> u64 {
        let ns = self.start_ns as f64 + t / self.time_scale * NANOS_PER_SECOND as f64;
        ns.max(0.0).round() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_time_and_instant_are_inverse_at_any_scale() {
        for scale in [0.5, 1.0, 4.0] {
            let clock = ScheduleClock::new(5 * NANOS_PER_SECOND, scale);
            assert_eq!(clock.schedule_time(5 * NANOS_PER_SECOND), 0.0);
            assert!((clock.schedule_time(6 * NANOS_PER_SECOND) - scale).abs() < 1e-12);
            assert!(clock.schedule_time(4 * NANOS_PER_SECOND) < 0.0);
            for t in [0.0, 0.001, 1.5, 100.0] {
                let back = clock.schedule_time(clock.instant(t));
                assert!((back - t).abs() < 1e-9, "scale {scale}, t {t}: {back}");
            }
            assert!((clock.span(NANOS_PER_SECOND / 2) - 0.5 * scale).abs() < 1e-12);
        }
    }

    #[test]
    fn monotonic_clock_never_runs_backwards() {
        let a = monotonic_now_ns();
        let b = monotonic_now_ns();
        assert!(a > 0 && b >= a);
    }
}
