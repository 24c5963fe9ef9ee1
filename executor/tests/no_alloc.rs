//! The executor's loop path never allocates or frees: a counting global allocator watches
//! thousands of closed-loop ticks (robot states in, gates holding and releasing, a pause and
//! a resume), including a plan take-over. Only the thread running the loop is counted: the
//! test harness's own thread allocates when it pleases (counting every thread failed about
//! 1 run in 30 on a loaded machine with 2 to 4 allocations and no frees, never with the
//! harness on the test's thread, `--test-threads=1`).

mod support;

use kinofleet_executor::clock::SimClock;
use kinofleet_executor::executor::Executor;
use kinofleet_executor::gating::Report;
use kinofleet_executor::plan::ActivePlan;
use kinofleet_executor::run::{HANDOVER_SLOTS, Handover, LoopConfig, RobotLink, run};
use kinofleet_executor::stats::LoopStats;
use kinofleet_shared::gating::{Gate, Release};
use kinofleet_shared::ipc::{MAX_ROBOTS, SetpointMsg};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static FREES: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Whether this thread's allocations are counted (constant-initialised and without a
    /// destructor, so reading it never allocates).
    static WATCHED: Cell<bool> = const { Cell::new(false) };
}

/// Counts one event in `counter` if the calling thread is watched.
fn count(counter: &AtomicUsize) {
    if WATCHED.try_with(Cell::get).unwrap_or(false) {
        counter.fetch_add(1, Ordering::Relaxed);
    }
}

// The workspace denies unsafe code; implementing GlobalAlloc requires it, in this test only.
#[allow(unsafe_code)]
// SAFETY: forwards every call unchanged to the system allocator, only counting them.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count(&ALLOCATIONS);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        count(&FREES);
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Perfect robots: each reports where its last setpoint put it. Also pauses the fleet for a
/// while, so the braking and resuming paths run inside the watched ticks too.
struct Sink {
    checksum: f64,
    statuses: u64,
    reports: [Option<Report>; MAX_ROBOTS],
    delivered: u64,
}

impl RobotLink for Sink {
    fn states(&mut self, into: &mut [Option<Report>]) {
        into.copy_from_slice(&self.reports[..into.len()]);
    }

    fn deliver(&mut self, setpoints: &[SetpointMsg]) {
        self.delivered += 1;
        self.checksum += setpoints.iter().map(|s| s.s + s.pose[0]).sum::<f64>();
        for sp in setpoints {
            self.reports[sp.robot as usize] = Some(Report::on_track(sp.s, sp.v, sp.stamp_ns));
        }
    }

    fn command(&mut self) -> Option<bool> {
        match self.delivered {
            3_000 => Some(true),
            4_000 => Some(false),
            _ => None,
        }
    }

    fn status(&mut self, status: &kinofleet_shared::ipc::ExecutorStatusMsg) {
        self.statuses += 1;
        self.checksum += f64::from(status.progress[0]);
    }
}

/// `plan` with a gate on every robot for each earlier robot: it waits a fifth along its path
/// until the earlier one is a third along its own.
fn gated(plan: Arc<ActivePlan>) -> Arc<ActivePlan> {
    let mut plan = (*plan).clone();
    for j in 0..plan.robots.len() {
        for i in 0..j {
            plan.gate_slack.push(0.0);
            plan.gates.push(Gate {
                robot: j,
                stop_s: plan.robots[j].path.length() / 5.0,
                clear_s: plan.robots[j].path.length() / 4.0,
                release: Release::Robot {
                    robot: i,
                    past_s: plan.robots[i].path.length() / 3.0,
                },
            });
        }
    }
    plan.index_gates();
    Arc::new(plan)
}

#[test]
fn ticks_neither_allocate_nor_free() {
    let fleet = support::scenario("scc12");
    let doc = support::fastest_schedule(&fleet);
    let start = 1_000_000_000_000u64;
    // Closed loop: robot states in, gates held and released, a pause and a resume, and a
    // take-over, all inside the watched ticks.
    let first = gated(support::plan(&fleet, &doc, 1, start, 0));
    let second = gated(support::plan(&fleet, &doc, 2, start, start + 2_000_000_000));
    // The loop starts a second before the schedule, so every robot is known from its start
    // (in closed loop a robot is known once it reports, or from the plan before the start).
    let clock = SimClock::new(start - 1_000_000_000);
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
    let mut executor = Executor::new();
    let mut sink = Sink {
        checksum: 0.0,
        statuses: 0,
        reports: [None; MAX_ROBOTS],
        delivered: 0,
    };
    let stop = AtomicBool::new(false);
    let (a0, f0) = (
        ALLOCATIONS.load(Ordering::SeqCst),
        FREES.load(Ordering::SeqCst),
    );
    WATCHED.set(true);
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
    WATCHED.set(false);
    let (a1, f1) = (
        ALLOCATIONS.load(Ordering::SeqCst),
        FREES.load(Ordering::SeqCst),
    );
    assert_eq!((a1 - a0, f1 - f0), (0, 0), "the loop allocated or freed");
    assert!(sink.checksum > 0.0);
    let holds: u32 = executor.governors().iter().map(|g| g.holds).sum();
    assert!(holds > 0, "gates held robots inside the watched ticks");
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
