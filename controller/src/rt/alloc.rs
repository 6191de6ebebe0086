//! Counting heap allocations and frees on chosen threads, to prove the loop neither allocates
//! nor frees: the workspace's one counting allocator, [`alloc_count`], re-exported so that the
//! session and the `tka-controller` binary (STATS.json `allocations_after_start`) name it
//! where the rest of the loop's real-time plumbing lives.
//!
//! The binary installs [`CountingAllocator`] as its `#[global_allocator]`; the loop thread
//! calls [`count_this_thread`]`(true)` when its cycles start; [`counts`] (every opted-in
//! thread) or [`thread_counts`] (this thread) then say what it did to the heap.

pub use alloc_count::{
    AllocCounts, CountingAllocator, count_this_thread, counted, counts, thread_counts,
};
