//! Real-time plumbing of the control loop: clocks on absolute deadlines, the fixed-rate
//! schedule, timing statistics and the process's real-time setup (SCHED_FIFO, mlockall).

pub mod alloc;
pub mod clock;
pub mod sched;
pub mod schedule;
pub mod stats;

pub use clock::{DEFAULT_SPIN_NS, StepClock, WallClock};
pub use schedule::{Schedule, Tick};
pub use stats::{CycleStats, Histogram, Percentiles};
