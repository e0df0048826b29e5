//! The two halves of `washout identify`'s cost on a long SISO record (N = 1e6, 17 significant
//! digits, header `t,u,y`, 48 MB): reading the CSV into a `CsvRecord` (chunked, parallel,
//! parsed once), and the window factor for past = future = 20 from it by the Gram route
//! (lagged products + Cholesky) and, for comparison, by the square-root accumulation.
//! `bench/ssarx_vs_numpy.py` times the whole command against numpy.

use criterion::{criterion_group, criterion_main, Criterion};
use std::io::Write;
use washout_ident::csvio::CsvRecord;
use washout_ident::{cov, gram};

/// A closed loop (2nd-order plant in innovation form, u = −0.4 y + r) driven by an LCG,
/// written with 17 significant digits.
fn write_csv(path: &std::path::Path, n: usize) {
    let mut s: u64 = 7;
    let mut rnd = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    writeln!(out, "t,u,y").unwrap();
    let mut x = [0.0f64; 2];
    for t in 0..n {
        let e = rnd();
        let y = x[0] + 0.5 * x[1] + e;
        let u = -0.4 * y + 2.0 * rnd();
        x = [1.5 * x[0] - 0.7 * x[1] + u + 0.8 * e, x[0] + 0.3 * e];
        writeln!(out, "{:.2},{u:.16e},{y:.16e}", t as f64 * 0.01).unwrap();
    }
}

fn bench(c: &mut Criterion) {
    let n = 1_000_000;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("closed_loop.csv");
    write_csv(&path, n);
    let paths = [path];
    let (u, y) = (vec!["u".to_string()], vec!["y".to_string()]);
    let mut g = c.benchmark_group("csv_gram");
    g.sample_size(10);
    g.bench_function("parse 1e6 rows t,u,y", |b| {
        b.iter(|| CsvRecord::open(&paths, &u, &y, None).unwrap())
    });
    let rec = CsvRecord::open(&paths, &u, &y, None).unwrap();
    g.bench_function("gram p20 f20, 1e6 samples", |b| {
        b.iter(|| gram::accumulate(&rec, 20, 20).unwrap())
    });
    g.bench_function("square-root p20 f20, 1e6 samples", |b| {
        b.iter(|| cov::accumulate_square_root(&rec, 20, 20).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
