//! The real-time `step(y) -> u` for n = 6 SISO and n = 20 MIMO (3 measurements, 2 inputs).
//! Target (issue 2): under 100 ns for n = 6; zero allocations (checked in tests/core/alloc.rs).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use nalgebra::DMatrix;
use std::hint::black_box;
use washout_core::runtime::ControllerRuntime;
use washout_core::StateSpace;

/// A stable controller with a washout structure-independent fill (the cost depends on sizes only).
fn controller(n: usize, m: usize, r: usize) -> StateSpace {
    let f = |i: usize, j: usize, s: f64| ((i * 31 + j * 17) % 13) as f64 / 13.0 * s - 0.5 * s;
    let a = DMatrix::from_fn(n, n, |i, j| if i == j { 0.5 } else { f(i, j, 0.2 / n as f64) });
    StateSpace::discrete(
        a,
        DMatrix::from_fn(n, m, |i, j| f(i, j, 1.0)),
        DMatrix::from_fn(r, n, |i, j| f(i, j, 1.0)),
        DMatrix::from_fn(r, m, |i, j| f(i, j, 0.1)),
        0.02,
    )
    .unwrap()
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("runtime_step");
    for (n, m, r) in [(6usize, 1usize, 1usize), (20, 3, 2)] {
        let mut rt = ControllerRuntime::new(&controller(n, m, r), 0.0).unwrap();
        rt.set_support(true);
        let y: Vec<f64> = (0..m).map(|i| 0.1 * (i + 1) as f64).collect();
        let mut k = 0u64;
        g.bench_with_input(BenchmarkId::new(format!("n{n}_m{m}_r{r}"), n), &n, |bch, _| {
            bch.iter(|| {
                k += 1;
                let mut yk = [0.0; 3];
                yk[..m].copy_from_slice(&y);
                yk[0] += ((k % 7) as f64) * 1e-3;
                black_box(rt.step(black_box(&yk[..m])).unwrap()[0])
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
