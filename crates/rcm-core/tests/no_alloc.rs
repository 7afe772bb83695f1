//! A counting global allocator proves that the control step allocates nothing: 100,000 steps of
//! each law (and the kernels they use) with zero allocations on the stepping thread.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use nalgebra::{SVector, Unit, Vector3};
use rcm_core::kinematics::forward;
use rcm_core::laws::{self, CommandState, Input, Params, ServoState, TranslateState};
use rcm_core::rcm::{Shaft, Trocar};
use rcm_core::wrench::Wrench;

struct Counting;

thread_local! {
    // Per thread, so tests running in parallel never see each other's allocations.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: every call is forwarded unchanged to the system allocator; counting has no effect on
// the memory handed out.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.with(|a| a.set(a.get() + 1));
            // Set NO_ALLOC_TRACE to see where an allocation comes from.
            COUNTING.with(|c| c.set(false));
            if std::env::var_os("NO_ALLOC_TRACE").is_some() {
                eprintln!(
                    "allocation of {} bytes:\n{}",
                    layout.size(),
                    std::backtrace::Backtrace::force_capture()
                );
            }
            COUNTING.with(|c| c.set(true));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.with(|a| a.set(a.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counted<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = ALLOCATIONS.with(|a| a.get());
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCATIONS.with(|a| a.get()) - before)
}

#[test]
fn the_counter_sees_an_allocation() {
    let (v, n) = counted(|| vec![1u8; 16]);
    assert_eq!(v.len(), 16);
    assert!(n >= 1, "the counting allocator works");
}

#[test]
fn a_hundred_thousand_steps_of_each_law_allocate_nothing() {
    let q0 = common::ra605_pose();
    let params = Params::new(common::ra605(), common::tool(), common::admittance());
    let shaft = Shaft::new(&forward(&params.chain, &q0), &params.tool);
    let trocar = Trocar {
        point: shaft.tip - shaft.z * 0.08,
        axis: Unit::new_normalize(shaft.z),
    };
    let mut t = TranslateState::start(&params, &q0, Wrench::zero());
    let mut c = CommandState::start(&params, &q0, trocar, Wrench::zero());
    let mut s = ServoState::start(&params, &q0, trocar, Wrench::zero());
    let (ok, n) = counted(|| {
        let mut ok = 0usize;
        for k in 0..100_000 {
            let phase = k as f64 * 1e-3;
            let mut q = q0;
            q[0] += 0.01 * libm_free_sin(phase);
            let input = Input {
                q,
                qd: SVector::zeros(),
                wrench: Wrench::new(Vector3::new(1.0, -2.0, -3.4), Vector3::new(0.1, 0.0, 0.02)),
                dt: 1e-3,
            };
            ok += laws::translate_step(&params, &mut t, &input).is_ok() as usize;
            ok += laws::command_step(&params, &mut c, &input).is_ok() as usize;
            ok += laws::servo_step(&params, &mut s, &input).is_ok() as usize;
            ok += rcm_core::laws::tare(&params, &q, &input.wrench).is_finite() as usize;
        }
        ok
    });
    assert_eq!(ok, 400_000, "every step ran");
    assert_eq!(n, 0, "allocations during 100,000 steps of each law");
}

/// A sine without any library call (a short Taylor series is plenty for |x| < 100 after
/// reduction), so the test's own input generation cannot allocate either.
fn libm_free_sin(x: f64) -> f64 {
    let two_pi = core::f64::consts::TAU;
    let r = x - (x / two_pi).round() * two_pi;
    let r2 = r * r;
    r * (1.0 - r2 / 6.0 * (1.0 - r2 / 20.0 * (1.0 - r2 / 42.0 * (1.0 - r2 / 72.0))))
}
