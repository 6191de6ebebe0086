//! Simulated runs of the whole system: the controller's loop on the simulated arm, sensor and
//! bones, on simulated time — `tka-sim cut`, and the surgery, jog, accuracy and fault
//! campaigns built on it.

pub mod budget;
pub mod budget_plots;
pub mod campaign;
pub mod campaign_plots;
pub mod cut;
pub mod devices;
pub mod faults;
pub mod job;
pub mod jog;
pub mod recovery;
pub(crate) mod registrars;
pub mod rig;
pub mod surgery;
pub mod surgery_html;

pub use job::{
    ACTIVITIES, GivenRegistration, JobHooks, JobOptions, JobOutcome, MeasuredRow, MeasuredStats,
    PlaneClock, SimIo, run_job, run_job_on,
};
pub use rig::{HardwareParams, Stage, Theatre, TheatreBone};

/// Peak resident memory of this process and of its largest child, MiB: what a campaign's
/// workers cost (docs/accuracy.md, "Runs per minute and memory").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakMemory {
    /// The worker threads the runs were spread over.
    pub workers: usize,
    /// This process (every worker thread and what they share).
    pub process_mib: f64,
    /// The largest child process that has ended and been waited for (a `tka-register`).
    pub largest_child_mib: f64,
}

/// [`PeakMemory`] now (`getrusage`: `ru_maxrss`, KiB on Linux), after runs on `workers`
/// threads.
pub fn peak_memory(workers: usize) -> PeakMemory {
    let of = |who| {
        // SAFETY: `usage` is a valid, writable rusage; `who` is RUSAGE_SELF or
        // RUSAGE_CHILDREN, which Linux always accepts.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        let ok = unsafe { libc::getrusage(who, &mut usage) } == 0;
        if ok {
            usage.ru_maxrss as f64 / 1024.0
        } else {
            f64::NAN
        }
    };
    PeakMemory {
        workers,
        process_mib: of(libc::RUSAGE_SELF),
        largest_child_mib: of(libc::RUSAGE_CHILDREN),
    }
}

impl std::fmt::Display for PeakMemory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "peak memory: this process {:.0} MiB on {} worker threads, its largest child process {:.0} MiB",
            self.process_mib, self.workers, self.largest_child_mib
        )
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn peak_memory_reads_this_process_and_grows_with_what_it_touches() {
        let before = super::peak_memory(1).process_mib;
        assert!(before > 1.0, "{before}");
        // 64 MiB written page by page must show in the peak.
        let block = vec![1u8; 64 << 20];
        let after = super::peak_memory(1).process_mib;
        assert!(after >= before.max(64.0), "{before} → {after}");
        assert_eq!(std::hint::black_box(block)[12345], 1);
    }
}
