//! `washout_controller_step` through the C ABI for a 6-state SISO controller (the issue's
//! target: under 100 ns per call).

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use washout_ffi::*;

fn step(c: &mut Criterion) {
    // A stable 6-state SISO controller: a lower-bidiagonal Â with poles 0.5…0.95.
    let n = 6;
    let mut a = vec![0.0; n * n];
    for i in 0..n {
        a[i * n + i] = 0.5 + 0.09 * i as f64;
        if i > 0 {
            a[i * n + i - 1] = 0.1;
        }
    }
    let b: Vec<f64> = (0..n).map(|i| 0.1 * (i + 1) as f64).collect();
    let cc: Vec<f64> = (0..n).map(|i| if i % 2 == 0 { 1.0 } else { -0.5 }).collect();
    let d = [0.0];
    // SAFETY: the matrices have the sizes passed; the handle is freed below.
    let k = unsafe {
        washout_controller_new(
            n,
            1,
            1,
            a.as_ptr(),
            b.as_ptr(),
            cc.as_ptr(),
            d.as_ptr(),
            0.02,
            std::ptr::null_mut(),
            0,
        )
    };
    assert!(!k.is_null());
    // SAFETY: k is live.
    unsafe {
        washout_controller_set_fade(k, 0.0);
        washout_controller_set_support(k, 1);
    }
    let mut u = [0.0];
    let mut t = 0.0f64;
    c.bench_function("washout_controller_step, 6 states, SISO", |bench| {
        bench.iter(|| {
            t += 0.02;
            let y = [black_box(t.sin())];
            // SAFETY: k is live, y and u have the sizes of the controller.
            unsafe { washout_controller_step(k, y.as_ptr(), u.as_mut_ptr()) };
            black_box(u[0])
        })
    });
    // SAFETY: k is live and not used afterwards.
    unsafe { washout_controller_free(k) };
}

criterion_group!(benches, step);
criterion_main!(benches);
