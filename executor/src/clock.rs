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

/// CLOCK_MONOTONIC with a hybrid wake: sleeps until `spin_ns` before the deadline, then spins
/// on the clock until it. When to use: a loop whose wake-up latency matters more than a core's
/// idle time (the spin absorbs the kernel's timer slack and wake-up path); the time spent
/// spinning is counted, so a report can state the budget it cost.
#[derive(Debug, Default)]
pub struct HybridClock {
    spin_ns: u64,
    spun_ns: AtomicU64,
}

impl HybridClock {
    /// Wakes `spin_ns` early and spins the rest (0: a plain absolute sleep).
    pub fn new(spin_ns: u64) -> HybridClock {
        HybridClock {
            spin_ns,
            spun_ns: AtomicU64::new(0),
        }
    }

    /// Total time spent spinning so far, ns.
    pub fn spun_ns(&self) -> u64 {
        self.spun_ns.load(Ordering::Relaxed)
    }
}

impl Clock for HybridClock {
    fn now_ns(&self) -> u64 {
        MonotonicClock.now_ns()
    }

    fn sleep_until(&self, deadline_ns: u64) {
        MonotonicClock.sleep_until(deadline_ns.saturating_sub(self.spin_ns));
        let began = self.now_ns();
        if began >= deadline_ns {
            return;
        }
        let mut now = began;
        while now < deadline_ns {
            std::hint::spin_loop();
            now = self.now_ns();
        }
        self.spun_ns
            .fetch_add(now.saturating_sub(began), Ordering::Relaxed);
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
    fn hybrid_clock_never_wakes_early_and_counts_its_spin() {
        let c = HybridClock::new(200_000);
        for _ in 0..20 {
            let deadline = c.now_ns() + 500_000;
            c.sleep_until(deadline);
            let woke = c.now_ns();
            assert!(woke >= deadline, "woke {} ns early", deadline - woke);
        }
        // A deadline in the past neither sleeps nor spins.
        let spun = c.spun_ns();
        c.sleep_until(c.now_ns().saturating_sub(1_000_000));
        assert_eq!(c.spun_ns(), spun);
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
