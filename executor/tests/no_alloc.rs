//! The executor's loop path never allocates or frees: a counting global allocator watches
//! thousands of ticks, including a plan take-over. (Its own test binary, so no other test's
//! allocations are counted.)

mod support;

use kinofleet_executor::clock::SimClock;
use kinofleet_executor::plan::ActivePlan;
use kinofleet_executor::run::{HANDOVER_SLOTS, Handover, LoopConfig, RobotLink, run};
use kinofleet_executor::stats::LoopStats;
use kinofleet_shared::ipc::SetpointMsg;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static FREES: AtomicUsize = AtomicUsize::new(0);

// The workspace denies unsafe code; implementing GlobalAlloc requires it, in this test only.
#[allow(unsafe_code)]
// SAFETY: forwards every call unchanged to the system allocator, only counting them.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        FREES.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

struct Sink {
    checksum: f64,
    statuses: u64,
}

impl RobotLink for Sink {
    fn states(&mut self, _into: &mut [Option<kinofleet_executor::gating::Report>]) {}

    fn deliver(&mut self, setpoints: &[SetpointMsg]) {
        self.checksum += setpoints.iter().map(|s| s.s + s.pose[0]).sum::<f64>();
    }

    fn status(&mut self, status: &kinofleet_shared::ipc::ExecutorStatusMsg) {
        self.statuses += 1;
        self.checksum += f64::from(status.progress[0]);
    }
}

#[test]
fn ticks_neither_allocate_nor_free() {
    let fleet = support::scenario("scc12");
    let doc = support::fastest_schedule(&fleet);
    let start = 1_000_000_000_000u64;
    let first = support::plan(&fleet, &doc, 1, start, 0);
    let second = support::plan(&fleet, &doc, 2, start, start + 2_000_000_000);
    let clock = SimClock::new(start);
    let mut queue_in = heapless::spsc::Queue::<Arc<ActivePlan>, HANDOVER_SLOTS>::new();
    let mut queue_out = heapless::spsc::Queue::<Arc<ActivePlan>, HANDOVER_SLOTS>::new();
    let (mut tx, rx) = queue_in.split();
    let (retired, mut drain) = queue_out.split();
    let mut handover = Handover {
        incoming: rx,
        retired,
    };
    assert!(tx.enqueue(first).is_ok() && tx.enqueue(second).is_ok());
    let mut stats = LoopStats::new();
    let mut executor = support::open_loop();
    let mut sink = Sink {
        checksum: 0.0,
        statuses: 0,
    };
    let stop = AtomicBool::new(false);
    let (a0, f0) = (
        ALLOCATIONS.load(Ordering::SeqCst),
        FREES.load(Ordering::SeqCst),
    );
    run(
        &clock,
        LoopConfig {
            period_ns: 1_000_000,
            max_ticks: Some(10_000),
            stop_when_finished: false,
            status_every: 100,
        },
        &mut executor,
        &mut handover,
        &mut sink,
        &mut stats,
        &stop,
    );
    let (a1, f1) = (
        ALLOCATIONS.load(Ordering::SeqCst),
        FREES.load(Ordering::SeqCst),
    );
    assert_eq!((a1 - a0, f1 - f0), (0, 0), "the loop allocated or freed");
    assert!(sink.checksum > 0.0);
    assert_eq!(
        sink.statuses, 101,
        "a status every 100 of the 10,000 ticks, and the final one"
    );
    assert_eq!(
        executor.current().map(|p| p.schedule_id),
        Some(2),
        "the take-over happened inside the watched ticks"
    );
    assert_eq!(
        drain.dequeue().map(|p| p.schedule_id),
        Some(1),
        "the retired plan left the loop alive"
    );
}
