//! Counting heap allocations and frees on chosen threads, to prove that real-time paths (the
//! control loop, the safety gate, the serial drivers, the simulator's step, the registration
//! subscriber) neither allocate nor free.
//!
//! A binary or test installs [`CountingAllocator`] as its `#[global_allocator]`; a thread
//! opts in with [`count_this_thread`]`(true)` (or runs a closure under [`counted`]). Then:
//! - [`thread_counts`] says what the calling thread did while it counted — exact even when
//!   tests run in parallel threads of one binary;
//! - [`counts`] says what every opted-in thread did together, totals since the process
//!   started (a binary with one counted thread, `tka-controller run`, reports this).
//!
//! Threads that did not opt in are not counted, so logger and supervisor threads may allocate
//! (and free what the loop handed them) freely.
//!
//! A free matters as much as an allocation: the allocator may take a lock, return memory to the
//! system or walk its free lists, so a `Box` dropped on the loop thread is the same hazard as
//! one made there.
//!
//! No dependency at all (ours or external): a leaf any crate may take as a dev-dependency.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static REALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static FREES: AtomicU64 = AtomicU64::new(0);
static BYTES_ALLOCATED: AtomicU64 = AtomicU64::new(0);
static BYTES_FREED: AtomicU64 = AtomicU64::new(0);

/// One thread's state: whether it counts, and what it counted.
#[derive(Clone, Copy)]
struct ThreadState {
    on: bool,
    counts: AllocCounts,
}

thread_local! {
    // Const-initialised, `Copy` and without a destructor: touching it never allocates and
    // never recurses into the allocator.
    static THREAD: Cell<ThreadState> = const {
        Cell::new(ThreadState { on: false, counts: AllocCounts::ZERO })
    };
}

/// The system allocator, counting the allocations and frees of opted-in threads.
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAllocator;

/// What threads did to the heap while they counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AllocCounts {
    /// `alloc` and `alloc_zeroed` calls.
    pub allocations: u64,
    /// `realloc` calls (each may allocate and free).
    pub reallocations: u64,
    /// `dealloc` calls.
    pub frees: u64,
    /// Bytes asked for (`realloc`: the new size).
    pub bytes_allocated: u64,
    /// Bytes given back (`realloc`: the old size).
    pub bytes_freed: u64,
}

impl AllocCounts {
    /// No heap call at all.
    pub const ZERO: AllocCounts = AllocCounts {
        allocations: 0,
        reallocations: 0,
        frees: 0,
        bytes_allocated: 0,
        bytes_freed: 0,
    };

    /// What happened between `earlier` and `self`.
    pub fn since(&self, earlier: &AllocCounts) -> AllocCounts {
        AllocCounts {
            allocations: self.allocations.wrapping_sub(earlier.allocations),
            reallocations: self.reallocations.wrapping_sub(earlier.reallocations),
            frees: self.frees.wrapping_sub(earlier.frees),
            bytes_allocated: self.bytes_allocated.wrapping_sub(earlier.bytes_allocated),
            bytes_freed: self.bytes_freed.wrapping_sub(earlier.bytes_freed),
        }
    }

    /// The calls that ask the heap for memory: allocations and reallocations.
    pub fn allocating_calls(&self) -> u64 {
        self.allocations.wrapping_add(self.reallocations)
    }

    /// Nothing was allocated, reallocated or freed.
    pub fn is_zero(&self) -> bool {
        *self == AllocCounts::ZERO
    }
}

/// What one heap call adds to the counts.
#[derive(Clone, Copy)]
enum Call {
    Alloc(usize),
    Realloc { old: usize, new: usize },
    Free(usize),
}

/// Counts `call` if the calling thread counts (a thread being torn down does not).
fn record(call: Call) {
    let _ = THREAD.try_with(|t| {
        let mut s = t.get();
        if !s.on {
            return;
        }
        let (a, r, f, plus, minus) = match call {
            Call::Alloc(n) => (1, 0, 0, n, 0),
            Call::Realloc { old, new } => (0, 1, 0, new, old),
            Call::Free(n) => (0, 0, 1, 0, n),
        };
        let c = &mut s.counts;
        c.allocations = c.allocations.wrapping_add(a);
        c.reallocations = c.reallocations.wrapping_add(r);
        c.frees = c.frees.wrapping_add(f);
        c.bytes_allocated = c.bytes_allocated.wrapping_add(plus as u64);
        c.bytes_freed = c.bytes_freed.wrapping_add(minus as u64);
        t.set(s);
        for (counter, n) in [
            (&ALLOCATIONS, a),
            (&REALLOCATIONS, r),
            (&FREES, f),
            (&BYTES_ALLOCATED, plus as u64),
            (&BYTES_FREED, minus as u64),
        ] {
            if n != 0 {
                counter.fetch_add(n, Ordering::Relaxed);
            }
        }
    });
}

// SAFETY: every method forwards to `System` with the same arguments, so the allocator's
// contract is System's; the counting touches only atomics and a const thread-local `Cell`
// without a destructor, which neither allocates nor re-enters the allocator.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        record(Call::Alloc(layout.size()));
        // SAFETY: forwarded unchanged; the caller upholds `alloc`'s contract.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        record(Call::Alloc(layout.size()));
        // SAFETY: forwarded unchanged; the caller upholds `alloc_zeroed`'s contract.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        record(Call::Realloc {
            old: layout.size(),
            new: new_size,
        });
        // SAFETY: forwarded unchanged; `ptr` came from this allocator, i.e. from System.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        record(Call::Free(layout.size()));
        // SAFETY: forwarded unchanged; `ptr` came from System.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Starts (or stops) counting the calling thread's allocations and frees.
pub fn count_this_thread(on: bool) {
    let _ = THREAD.try_with(|t| {
        let mut s = t.get();
        s.on = on;
        t.set(s);
    });
}

/// What the calling thread did while it counted, totals since it started.
pub fn thread_counts() -> AllocCounts {
    THREAD
        .try_with(|t| t.get().counts)
        .unwrap_or(AllocCounts::ZERO)
}

/// Everything counted so far, over every opted-in thread.
pub fn counts() -> AllocCounts {
    AllocCounts {
        allocations: ALLOCATIONS.load(Ordering::Relaxed),
        reallocations: REALLOCATIONS.load(Ordering::Relaxed),
        frees: FREES.load(Ordering::Relaxed),
        bytes_allocated: BYTES_ALLOCATED.load(Ordering::Relaxed),
        bytes_freed: BYTES_FREED.load(Ordering::Relaxed),
    }
}

/// Runs `f` counting the calling thread, and returns what `f` did to the heap (on this thread
/// only). Whether the thread counted before is restored afterwards.
pub fn counted<T>(f: impl FnOnce() -> T) -> (T, AllocCounts) {
    let was_on = THREAD.try_with(|t| t.get().on).unwrap_or(false);
    let before = thread_counts();
    count_this_thread(true);
    let out = f();
    count_this_thread(was_on);
    (out, thread_counts().since(&before))
}
