//! The real-time step allocates nothing: counted with a global allocator, and only on the
//! thread that runs the loop. This module shares its test binary (`tests/core/main.rs`) with
//! every other integration test of the crate, so the allocator below serves all of them; both
//! the flag and the count are thread-local, so allocations of tests running concurrently on
//! other threads (or of the harness's own bookkeeping) cannot reach the count.

use nalgebra::DMatrix;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use washout_core::runtime::ControllerRuntime;
use washout_core::StateSpace;

struct Counting;

thread_local! {
    /// Set on the thread whose allocations are counted (const-initialized, no destructor: no
    /// allocation, and usable from the allocator at any point of the thread's life).
    static COUNTED: Cell<bool> = const { Cell::new(false) };
    /// Allocations made on this thread while `COUNTED` was set (const-initialized as well).
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    if COUNTED.with(|c| c.get()) {
        ALLOCS.with(|n| n.set(n.get() + 1));
    }
}

/// Allocations counted so far on the calling thread.
fn allocs() -> usize {
    ALLOCS.with(|n| n.get())
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, s: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(p, l, s) }
    }
}

/// The global allocator of the whole `core` test binary (a `#[global_allocator]` may live in a
/// submodule; there must be exactly one per binary).
#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_allocates_nothing() {
    for (n, m, r) in [(6usize, 1usize, 1usize), (20, 3, 2)] {
        let a = DMatrix::from_fn(n, n, |i, j| if i == j { 0.5 } else { 0.01 });
        let k = StateSpace::discrete(
            a,
            DMatrix::from_element(n, m, 0.1),
            DMatrix::from_element(r, n, 0.2),
            DMatrix::from_element(r, m, 0.3),
            0.02,
        )
        .unwrap();
        let mut rt = ControllerRuntime::new(&k, 0.1).unwrap();
        let y = vec![0.2; m];
        let bad = vec![f64::NAN; m];
        rt.step(&y).unwrap();
        COUNTED.with(|c| c.set(true));
        let before = allocs();
        let mut acc = 0.0;
        for i in 0..10_000 {
            // Exercise every path: off, fading in, on, a fault and its recovery, fading out.
            if i == 10 {
                rt.set_support(true);
            }
            if i == 5000 {
                rt.set_support(false);
            }
            let u = if i % 997 == 0 {
                rt.step(&bad).unwrap()
            } else {
                rt.step(&y).unwrap()
            };
            acc += u[0];
        }
        let after = allocs();
        COUNTED.with(|c| c.set(false));
        assert!(acc.is_finite());
        assert_eq!(
            after - before,
            0,
            "n = {n}: {} allocations in 10000 steps",
            after - before
        );
    }
}
