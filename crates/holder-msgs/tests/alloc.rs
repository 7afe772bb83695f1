//! What the steady-state exchange allocates, watched by a counting global allocator.
//!
//! Receiving (`recv`, `drain_latest`, `wait`) and notifying allocate nothing once the ports
//! exist. Sending costs exactly one small heap allocation inside iceoryx2 0.10: each loan
//! creates a reference-counted shared state for the sample (48 bytes), freed when the sample is
//! sent. The daemon's own allocation test has to allow for that one allocation per published
//! sample; this test pins the figure so that a change in iceoryx2 is noticed.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use holder_msgs::*;

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller upholds GlobalAlloc's contract.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller upholds GlobalAlloc's contract.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller upholds GlobalAlloc's contract.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Runs `f` and returns the number of allocations it made.
fn allocations_in(f: impl FnOnce()) -> u64 {
    ALLOCATIONS.store(0, Ordering::Relaxed);
    COUNTING.store(true, Ordering::Relaxed);
    f();
    COUNTING.store(false, Ordering::Relaxed);
    ALLOCATIONS.load(Ordering::Relaxed)
}

/// One test only: the counter is process-wide, parallel tests would disturb it.
#[test]
fn receiving_allocates_nothing_and_sending_one_small_block() {
    let root = tempfile::tempdir().unwrap();
    let _cleanup_root = InstanceCleanup::new(root.path());
    let ipc = Ipc::open(IpcConfig::isolated(root.path(), "alloc", "node")).unwrap();
    let names = ipc.names().clone();
    let mut state_pub = ipc.publisher::<JointState>(&names.joint_state()).unwrap();
    let mut state_sub = ipc.subscriber::<JointState>(&names.joint_state()).unwrap();
    let mut cmd_pub = ipc
        .publisher::<JointCommand>(&names.joint_command())
        .unwrap();
    let mut cmd_sub = ipc
        .subscriber::<JointCommand>(&names.joint_command())
        .unwrap();
    let mut wrench_pub = ipc.publisher::<WrenchSample>(&names.wrench()).unwrap();
    let mut wrench_sub = ipc.subscriber::<WrenchSample>(&names.wrench()).unwrap();

    let mut send = |tick: u64| {
        let mut s = JointState::new(6, JointCommandMode::Position);
        s.tick = tick;
        state_pub.send(&s).unwrap();
        wrench_pub
            .send(&WrenchSample::new([0.0, 0.0, -3.4], [0.0; 3]))
            .unwrap();
        cmd_pub
            .send(&JointCommand::position(tick, &[0.1; 6], &[]).unwrap())
            .unwrap();
    };
    let mut receive = |tick: u64| {
        let got = state_sub.wait(Duration::from_millis(100)).unwrap().unwrap();
        assert_eq!(got.tick, tick);
        assert!(wrench_sub.drain_latest().unwrap().is_some());
        assert_eq!(cmd_sub.recv().unwrap().unwrap().tick, tick);
        assert!(state_sub.recv().unwrap().is_none());
    };
    // Warm up: connections are set up lazily on first use.
    for tick in 1..=20 {
        send(tick);
        receive(tick);
    }

    const CYCLES: u64 = 1000;
    let mut receive_allocations = 0;
    let mut send_allocations = 0;
    for tick in 21..21 + CYCLES {
        send_allocations += allocations_in(|| send(tick));
        receive_allocations += allocations_in(|| receive(tick));
    }
    assert_eq!(
        receive_allocations, 0,
        "receiving allocated {receive_allocations} times in {CYCLES} cycles"
    );
    assert_eq!(
        send_allocations,
        3 * CYCLES,
        "sending allocated {send_allocations} times for {} samples",
        3 * CYCLES
    );
}
