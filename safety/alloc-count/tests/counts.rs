//! The counter sees what it must see — allocations, reallocations and frees with their sizes,
//! on the counting thread only — and nothing while a thread does not count: without this the
//! zero-allocation tests that use it could not fail.

use std::sync::atomic::{AtomicBool, Ordering};

use alloc_count::{
    AllocCounts, CountingAllocator, count_this_thread, counted, counts, thread_counts,
};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

#[test]
fn an_allocation_a_reallocation_and_a_free_are_counted_with_their_sizes() {
    let (v, c) = counted(|| {
        let mut v: Vec<u8> = Vec::with_capacity(std::hint::black_box(16));
        v.reserve_exact(48); // empty, so 16 → 48 bytes: a reallocation
        v
    });
    assert_eq!(v.capacity(), 48);
    assert_eq!(
        c,
        AllocCounts {
            allocations: 1,
            reallocations: 1,
            frees: 0,
            bytes_allocated: 16 + 48,
            bytes_freed: 16,
        }
    );
    assert_eq!(c.allocating_calls(), 2);
    let ((), c) = counted(|| drop(v));
    assert_eq!((c.frees, c.bytes_freed, c.allocating_calls()), (1, 48, 0));
}

#[test]
fn a_thread_that_does_not_count_is_not_counted() {
    let before = thread_counts();
    let v = std::hint::black_box(vec![1u8; 32]);
    drop(v);
    assert!(thread_counts().since(&before).is_zero());
    // Another thread's heap calls are not this thread's, counting or not: it allocates a
    // distinctive 12345 bytes while this thread counts and waits on atomics.
    let (go, done) = (AtomicBool::new(false), AtomicBool::new(false));
    std::thread::scope(|s| {
        s.spawn(|| {
            count_this_thread(true);
            while !go.load(Ordering::Acquire) {
                std::hint::spin_loop();
            }
            drop(std::hint::black_box(vec![0u8; 12345]));
            done.store(true, Ordering::Release);
        });
        let ((), c) = counted(|| {
            go.store(true, Ordering::Release);
            while !done.load(Ordering::Acquire) {
                std::hint::spin_loop();
            }
        });
        assert!(c.is_zero(), "{c:?}");
    });
}

#[test]
fn the_process_totals_add_up_the_counting_threads() {
    let before = counts();
    let n = std::thread::spawn(|| {
        count_this_thread(true);
        let v = std::hint::black_box(vec![0u8; 24]);
        count_this_thread(false);
        v.len()
    })
    .join()
    .unwrap_or(0);
    assert_eq!(n, 24);
    let d = counts().since(&before);
    // Other tests of this binary may count at the same time: at least this thread's call.
    assert!(d.allocations >= 1 && d.bytes_allocated >= 24, "{d:?}");
}

#[test]
fn counted_restores_whether_the_thread_counted() {
    count_this_thread(true);
    let _ = counted(|| ());
    let before = thread_counts();
    let v = std::hint::black_box(vec![0u8; 4]);
    assert_eq!(thread_counts().since(&before).allocations, 1);
    count_this_thread(false);
    drop(v);
}
