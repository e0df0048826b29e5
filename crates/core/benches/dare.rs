//! Criterion benchmark of [`washout_core::mateqn::dare`] at n = 6 and n = 30 (m = 2) on the
//! seeded stabilizable problems of `dare_cases.json` (written by
//! `bench/dare_vs_scipy.py --regenerate`, which times scipy's `solve_discrete_are` on the same
//! matrices). The residual of each case is printed before it is timed.

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::DMatrix;
use serde_json::Value;
use std::hint::black_box;
use washout_core::mateqn::dare;

fn matrix(v: &Value) -> DMatrix<f64> {
    let rows = v.as_array().expect("rows");
    let cols = rows.first().map_or(0, |r| r.as_array().expect("row").len());
    let data: Vec<f64> = rows
        .iter()
        .flat_map(|r| r.as_array().expect("row").iter().map(|x| x.as_f64().expect("number")))
        .collect();
    DMatrix::from_row_slice(rows.len(), cols, &data)
}

fn bench_dare(c: &mut Criterion) {
    let doc: Value = serde_json::from_str(include_str!("dare_cases.json")).expect("valid JSON");
    let mut group = c.benchmark_group("dare");
    group.sample_size(50);
    for case in doc["cases"].as_array().expect("cases") {
        let name = case["name"].as_str().expect("name");
        let (a, b, q, r) = (
            matrix(&case["a"]),
            matrix(&case["b"]),
            matrix(&case["q"]),
            matrix(&case["r"]),
        );
        let sol = dare(&a, &b, &q, &r, None).expect("stabilizable case");
        eprintln!(
            "dare {name}: n = {}, residual {:.1e}, stabilizing {}",
            a.nrows(),
            sol.residual_norm,
            sol.stabilizing
        );
        group.bench_function(name, |bch| {
            bch.iter(|| dare(black_box(&a), &b, &q, &r, None).expect("solvable"))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_dare);
criterion_main!(benches);
