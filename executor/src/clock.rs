//! Clocks: the machine's monotonic clock, and a simulated one for tests.

use std::sync::atomic::{AtomicU64, Ordering};

/// A source of monotonic time in nanoseconds that can sleep until an absolute deadline.
pub trait Clock {
    /// Current time, ns.
    fn now_ns(&self) -> u64;
    /// Sleeps until `deadline_ns` (returns at once if it has passed).
    fn sleep_until(&self, deadline_ns: u64);
}

/// CLOCK_MONOTONIC, shared by every process of the machine (schedule start times are stated
/// on it), with `clock_nanosleep(TIMER_ABSTIME)` so sleeps never accumulate drift.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        kinofleet_shared::time::monotonic_now_ns()
    }

    fn sleep_until(&self, deadline_ns: u64) {
        use nix::sys::time::TimeSpec;
        use nix::time::{ClockId, ClockNanosleepFlags, clock_nanosleep};
        let deadline = TimeSpec::new(
            (deadline_ns / 1_000_000_000) as _,
            (deadline_ns % 1_000_000_000) as _,
        );
        // Interrupted sleeps (EINTR) resume towards the same absolute deadline.
        while let Err(nix::errno::Errno::EINTR) = clock_nanosleep(
            ClockId::CLOCK_MONOTONIC,
            ClockNanosleepFlags::TIMER_ABSTIME,
            &deadline,
        ) {}
    }
}

/// Simulated time: `sleep_until` jumps to the deadline plus a programmable wake-up delay, so a
/// test can run hours of loop in milliseconds and inject jitter.
#[derive(Debug, Default)]
pub struct SimClock {
    now: AtomicU64,
    wake_delay: AtomicU64,
}

impl SimClock {
    /// A clock at `start_ns`.
    pub fn new(start_ns: u64) -> SimClock {
        SimClock {
            now: AtomicU64::new(start_ns),
            wake_delay: AtomicU64::new(0),
        }
    }

    /// Makes the next sleeps wake `delay_ns` late (simulated scheduling latency).
    pub fn set_wake_delay(&self, delay_ns: u64) {
        self.wake_delay.store(delay_ns, Ordering::Relaxed);
    }

    /// Moves time forward by `ns` (simulated compute time).
    pub fn advance(&self, ns: u64) {
        self.now.fetch_add(ns, Ordering::Relaxed);
    }
}

impl Clock for SimClock {
    fn now_ns(&self) -> u64 {
        self.now.load(Ordering::Relaxed)
    }

    fn sleep_until(&self, deadline_ns: u64) {
        let woke = deadline_ns.max(self.now_ns()) + self.wake_delay.load(Ordering::Relaxed);
        self.now.store(woke, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_advances_and_sleeps_to_absolute_deadlines() {
        let c = MonotonicClock;
        let t0 = c.now_ns();
        c.sleep_until(t0 + 2_000_000);
        let t1 = c.now_ns();
        assert!(
            t1 >= t0 + 2_000_000,
            "woke {} ns early",
            t0 + 2_000_000 - t1
        );
        // a deadline in the past returns at once (a watchdog, not a timing assertion)
        c.sleep_until(t0);
    }

    #[test]
    fn sim_clock_wakes_at_deadline_plus_delay() {
        let c = SimClock::new(1_000);
        c.sleep_until(5_000);
        assert_eq!(c.now_ns(), 5_000);
        c.set_wake_delay(70);
        c.sleep_until(6_000);
        assert_eq!(c.now_ns(), 6_070);
        c.sleep_until(100); // past deadline: no time travel
        assert_eq!(c.now_ns(), 6_140);
    }
}
