//! The process's real-time setup: lock memory (`mlockall`) and run the loop thread under
//! `SCHED_FIFO`, pinned to a CPU when asked (`sched_setaffinity`). `mlockall` and the pinning
//! go through `rustix` (safe calls); `pthread_setschedparam`, which rustix does not cover,
//! through `libc`. Both need privileges (root or `CAP_SYS_NICE` / `CAP_IPC_LOCK` and a
//! suitable `RLIMIT_RTPRIO`); without them the loop still runs, and says so at start-up.

use serde::Serialize;

/// Default `SCHED_FIFO` priority of the loop thread: high (80 of 99), above the kernel's
/// threaded interrupt handlers (50), as PREEMPT_RT guides recommend for the one control thread.
pub const DEFAULT_PRIORITY: i32 = 80;

/// What the real-time setup achieved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct RtSetup {
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` succeeded.
    pub memory_locked: bool,
    /// The calling thread runs under `SCHED_FIFO`.
    pub fifo: bool,
    /// The priority asked for.
    pub priority: i32,
    /// `errno` of the failed `mlockall`, or 0.
    pub mlock_errno: i32,
    /// Error number of the failed `pthread_setschedparam`, or 0.
    pub sched_errno: i32,
    /// The CPU the loop thread was pinned to, when one was asked for and the pinning worked.
    pub cpu: Option<usize>,
    /// `errno` of the failed `sched_setaffinity`, or 0.
    pub affinity_errno: i32,
}

impl RtSetup {
    /// One line for the start-up log.
    pub fn describe(&self) -> String {
        let mem = if self.memory_locked {
            "memory locked".to_string()
        } else {
            format!(
                "mlockall refused (errno {}): pages may fault in the loop",
                self.mlock_errno
            )
        };
        let fifo = if self.fifo {
            format!("SCHED_FIFO priority {}", self.priority)
        } else {
            format!(
                "SCHED_FIFO refused (error {}): running with normal scheduling, timing not guaranteed",
                self.sched_errno
            )
        };
        let cpu = match (self.cpu, self.affinity_errno) {
            (Some(c), _) => format!("; pinned to CPU {c}"),
            (None, 0) => String::new(),
            (None, e) => format!("; CPU pinning refused (errno {e})"),
        };
        format!("{mem}; {fifo}{cpu}")
    }
}

/// Locks all present and future pages of the process in memory.
pub fn lock_memory() -> Result<(), i32> {
    use rustix::mm::{MlockAllFlags, mlockall};
    mlockall(MlockAllFlags::CURRENT | MlockAllFlags::FUTURE).map_err(|e| e.raw_os_error())
}

/// Puts the calling thread under `SCHED_FIFO` at `priority`.
pub fn set_fifo(priority: i32) -> Result<(), i32> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pthread_self() is always a valid handle for the calling thread and `param` is a
    // valid sched_param that outlives the call.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 { Ok(()) } else { Err(rc) }
}

/// Pins the calling thread to one CPU (`sched_setaffinity`). With `isolcpus=` or a cpuset
/// keeping other work off that CPU, this is what bounds the loop's wake-up latency on a
/// multi-core machine; without, it at least keeps the loop's cache warm.
pub fn pin_to_cpu(cpu: usize) -> Result<(), i32> {
    use rustix::thread::{CpuSet, sched_setaffinity};
    if cpu >= CpuSet::MAX_CPU {
        return Err(rustix::io::Errno::INVAL.raw_os_error());
    }
    let mut set = CpuSet::new();
    set.set(cpu);
    // `None`: the calling thread.
    sched_setaffinity(None, &set).map_err(|e| e.raw_os_error())
}

/// Tries all three, for the calling thread (call it from the loop thread before its first
/// cycle): lock memory when `lock`, `SCHED_FIFO` at `priority`, and pin to `cpu` when given.
pub fn setup(priority: i32, lock: bool, cpu: Option<usize>) -> RtSetup {
    let (memory_locked, mlock_errno) = if lock {
        match lock_memory() {
            Ok(()) => (true, 0),
            Err(e) => (false, e),
        }
    } else {
        (false, 0)
    };
    let (fifo, sched_errno) = match set_fifo(priority) {
        Ok(()) => (true, 0),
        Err(e) => (false, e),
    };
    let (cpu, affinity_errno) = match cpu.map(|c| (c, pin_to_cpu(c))) {
        Some((c, Ok(()))) => (Some(c), 0),
        Some((_, Err(e))) => (None, e),
        None => (None, 0),
    };
    RtSetup {
        memory_locked,
        fifo,
        priority,
        mlock_errno,
        sched_errno,
        cpu,
        affinity_errno,
    }
}
