//! `LoggerHandle::push`, `LoggerHandle::push_cycle` and `LoggerHandle::health` allocate
//! nothing: a counting global allocator counts the pushing thread's allocations over 100,000
//! pushes (and 20,000 cycles) while the logging thread encodes, compresses and writes.

mod common;

use common::*;
use holder_log::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn count(size: usize) {
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(size as u64, Ordering::Relaxed);
    }
}

// SAFETY: every call is forwarded unchanged to the system allocator; counting touches only
// atomics and a const-initialised thread-local, neither of which allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count(layout.size());
        // SAFETY: the caller upholds `alloc`'s contract, which is passed on as is.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count(layout.size());
        // SAFETY: as for `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count(new_size);
        // SAFETY: as for `alloc`; `ptr` came from `System` with `layout`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn one_hundred_thousand_pushes_allocate_zero_bytes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut c = config(dir.path(), "alloc");
    c.queue_capacity = 4096;
    let (logger, handle) = Logger::start(c, header(b"a")).expect("starts");
    let mut g = Gen::new(4);
    // Records are built before counting starts; the control thread builds them on its stack.
    let batch: Vec<Vec<Record>> = (1..=64).map(|t| records_at(&mut g, t, t * 1000)).collect();

    // The instrument itself: one allocation on this thread while counting is seen.
    COUNTING.with(|c| c.set(true));
    drop(std::hint::black_box(Vec::<u8>::with_capacity(16)));
    COUNTING.with(|c| c.set(false));
    assert_eq!(ALLOCATIONS.swap(0, Ordering::Relaxed), 1);
    assert_eq!(BYTES.swap(0, Ordering::Relaxed), 16);

    COUNTING.with(|c| c.set(true));
    let mut pushes = 0u64;
    let mut refused = 0u64;
    let mut failed = false;
    'outer: loop {
        for step in &batch {
            for &r in step {
                if handle.push(r).is_err() {
                    refused += 1;
                }
                pushes += 1;
                if pushes == 100_000 {
                    break 'outer;
                }
            }
            let health = handle.health();
            failed |= health.failed;
            // For the first 90,000 pushes, keep pace with the logging thread, so it is encoding
            // and compressing all along; the last 10,000 run flat out into a full queue.
            if pushes < 90_000 {
                while pushes > handle.health().written + health.dropped + refused + 1024 {
                    std::thread::yield_now();
                }
            }
        }
    }
    COUNTING.with(|c| c.set(false));

    assert_eq!(
        ALLOCATIONS.load(Ordering::Relaxed),
        0,
        "allocations on the pushing thread"
    );
    assert_eq!(BYTES.load(Ordering::Relaxed), 0);
    assert!(!failed);
    let summary = logger.finish().expect("finishes");
    // The logging thread really was busy writing while we pushed.
    assert!(summary.written > 80_000, "{summary:?}");
    assert_eq!(summary.written + summary.dropped + refused, 100_000 + 2);
}

#[test]
fn twenty_thousand_cycle_pushes_allocate_zero_bytes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut c = config(dir.path(), "alloc_cycles");
    c.queue_capacity = 1024;
    let (logger, handle) = Logger::start(c, header(b"c")).expect("starts");
    let mut g = Gen::new(5);
    let cycles: Vec<CycleRecords> = (1..=64)
        .map(|t| cycle_at(&mut g, t, t * 1000, t % 2 == 0))
        .collect();

    COUNTING.with(|c| c.set(true));
    let mut refused = 0u64;
    let mut records = 0u64;
    for k in 0..20_000usize {
        let cycle = cycles[k % cycles.len()];
        if handle.push_cycle(cycle).is_err() {
            refused += 1;
        }
        records += cycle.len() as u64;
        // Keep pace for the first 18,000, then run flat out into a full queue.
        if k < 18_000 {
            let health = handle.health();
            while records > handle.health().written + health.dropped + 8 * 256 {
                std::thread::yield_now();
            }
        }
    }
    COUNTING.with(|c| c.set(false));

    assert_eq!(
        ALLOCATIONS.load(Ordering::Relaxed),
        0,
        "allocations on the pushing thread"
    );
    let summary = logger.finish().expect("finishes");
    assert!(summary.written > 100_000, "{summary:?}");
    assert_eq!(summary.refused, 2 * refused);
    assert_eq!(
        summary.written + summary.dropped + summary.refused,
        records + 2
    );
}
