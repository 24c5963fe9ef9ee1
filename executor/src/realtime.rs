//! What a real-time loop thread asks of the operating system: SCHED_FIFO, locked memory, a
//! prefaulted stack and CPU affinity. Each call reports what it got, so a figure always comes
//! with the conditions it was measured under; none fails the program when not permitted.

/// SCHED_FIFO for the calling thread at `priority` (1-99; 0 keeps the normal scheduler).
/// Returns what the thread runs under, for the log and the latency report.
pub fn go_realtime(priority: u8) -> String {
    use thread_priority::{
        RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
        set_thread_priority_and_policy, thread_native_id,
    };
    if priority == 0 {
        return "normal scheduler (SCHED_FIFO not requested)".to_string();
    }
    let Ok(value) = ThreadPriorityValue::try_from(priority) else {
        return format!("normal scheduler (priority {priority} is out of range)");
    };
    let policy = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
    match set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        policy,
    ) {
        Ok(()) => format!("SCHED_FIFO priority {priority}"),
        Err(e) => format!("normal scheduler (SCHED_FIFO not permitted: {e:?})"),
    }
}

/// Locks the process's memory (current and future) so page faults do not stall the loop.
/// Returns what happened.
pub fn lock_memory() -> String {
    use nix::sys::mman::{MlockAllFlags, mlockall};
    match mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
        Ok(()) => "memory locked (mlockall)".to_string(),
        Err(e) => format!("memory not locked (mlockall not permitted: {e})"),
    }
}

/// Stack the loop may use, prefaulted before the first tick, bytes.
pub const PREFAULT_STACK_BYTES: usize = 256 * 1024;

/// Touches [`PREFAULT_STACK_BYTES`] of the calling thread's stack so its pages are mapped
/// (and, after [`lock_memory`], locked) before the loop starts.
pub fn prefault_stack() {
    let mut block = [0u8; PREFAULT_STACK_BYTES];
    for page in block.iter_mut().step_by(4096) {
        *page = 1;
    }
    std::hint::black_box(&block);
}

/// Pins the calling thread to CPU `cpu`. Returns what happened.
pub fn pin_to_cpu(cpu: usize) -> String {
    use nix::sched::{CpuSet, sched_setaffinity};
    use nix::unistd::Pid;
    let mut set = CpuSet::new();
    if let Err(e) = set.set(cpu) {
        return format!("not pinned (CPU {cpu}: {e})");
    }
    match sched_setaffinity(Pid::from_raw(0), &set) {
        Ok(()) => format!("pinned to CPU {cpu}"),
        Err(e) => format!("not pinned (CPU {cpu}: {e})"),
    }
}
