//! The real-time step allocates nothing: counted with a global allocator in its own test
//! binary, and only on the thread that runs the loop (the test harness's own thread may still
//! be allocating its bookkeeping when the loop starts, which a loaded machine makes likely).

use nalgebra::DMatrix;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use washout_core::runtime::ControllerRuntime;
use washout_core::StateSpace;

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Set on the thread whose allocations are counted (const-initialized: no allocation).
    static COUNTED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if COUNTED.with(|c| c.get()) {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
    }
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
        let before = ALLOCS.load(Ordering::SeqCst);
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
        let after = ALLOCS.load(Ordering::SeqCst);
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
