//! Inputs that used to crash, allocate without bound or be misread: sizes checked before any
//! allocation (with checked arithmetic), files that are not regular files or have endless
//! lines, duplicate column names, settings of 0, and data whose units (1e160, 1e-300) made
//! the sums overflow or underflow. Part of the `ident` test binary (tests/ident/main.rs).

mod csv_props;

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use std::path::Path;
use std::time::{Duration, Instant};
use washout_core::C64;
use washout_ident::compare::{compare, CompareOptions};
use washout_ident::csvio::{read_csv, CsvRecord, MAX_LINE_BYTES};
use washout_ident::estimate::{estimate, EstimateOptions, Feedthrough};
use washout_ident::pem::Focus;
use washout_ident::subspace::Options;
use washout_ident::validate::validate_record;
use washout_ident::{IdentError, IoData};

/// Options with the order and horizons fixed, D = 0, no refinement.
fn fixed(order: usize, past: usize, future: usize) -> EstimateOptions {
    EstimateOptions {
        subspace: Options {
            order: Some(order),
            past: Some(past),
            future: Some(future),
            ..Default::default()
        },
        feedthrough: Feedthrough::Zero,
        refine: false,
        ..Default::default()
    }
}

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

fn normal(r: &mut rand_chacha::ChaCha8Rng) -> f64 {
    let u1: f64 = r.random::<f64>().max(1e-300);
    let u2: f64 = r.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// A second-order plant (poles 0.75 ± 0.371i) in innovation form under u = −0.4 y + r, the
/// output about an operating point 3: (u, y) of `n` samples.
fn closed_loop(n: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (mut x, mut us, mut ys) = ([0.0f64; 2], Vec::new(), Vec::new());
    for _ in 0..n {
        let e = 0.5 * normal(&mut rng);
        let y = x[0] + 0.5 * x[1] + e;
        let u = -0.4 * y + normal(&mut rng);
        x = [1.5 * x[0] - 0.7 * x[1] + u + 0.8 * e, x[0] + 0.3 * e];
        us.push(u);
        ys.push(y + 3.0);
    }
    (us, ys)
}

/// The record of (u, y) with u multiplied by `su` and y by `sy`.
fn record(u: &[f64], y: &[f64], su: f64, sy: f64) -> Vec<IoData> {
    let n = u.len();
    vec![IoData::new(
        DMatrix::from_fn(n, 1, |k, _| u[k] * su),
        DMatrix::from_fn(n, 1, |k, _| y[k] * sy),
        0.02,
    )
    .unwrap()]
}

fn sorted_poles(p: Vec<C64>) -> Vec<C64> {
    let mut p = p;
    p.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
    p
}

/// The largest relative difference of two pole sets (sorted alike).
fn pole_difference(a: &[C64], b: &[C64]) -> f64 {
    assert_eq!(a.len(), b.len(), "{a:?} vs {b:?}");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).norm() / y.norm())
        .fold(0.0, f64::max)
}

/// C Aᵏ B for k = 0 … 9 and C Aᵏ K, the model's impulse responses.
fn markov(m: &washout_core::StateSpace, k: &DMatrix<f64>) -> (Vec<f64>, Vec<f64>) {
    let (mut gb, mut gk) = (Vec::new(), Vec::new());
    let mut ak = DMatrix::<f64>::identity(m.nstates(), m.nstates());
    for _ in 0..10 {
        gb.push((m.c() * &ak * m.b())[(0, 0)]);
        gk.push((m.c() * &ak * k)[(0, 0)]);
        ak = &ak * m.a();
    }
    (gb, gk)
}

fn max_rel(a: &[f64], b: &[f64], ratio: f64) -> f64 {
    let scale = b.iter().map(|v| v.abs()).fold(0.0, f64::max);
    a.iter()
        .zip(b)
        .map(|(x, y)| (x / ratio - y).abs() / scale)
        .fold(0.0, f64::max)
}

/// Identification does not depend on the data's units: data multiplied by 1e160 or 1e-300
/// (whose squares leave the range of doubles) give the poles of the unscaled data to 1e-9,
/// the same choices, and the model in the data's units (Markov parameters scaled as the units
/// are, K unchanged, the noise covariance by the squared factor, or left out when it is not
/// representable); a power of two changes no digit. The reference is the identification of
/// the same data unscaled.
#[test]
fn identification_does_not_depend_on_the_units() {
    let (u, y) = closed_loop(2500, 7);
    let auto = EstimateOptions::default();
    let fixed = EstimateOptions {
        subspace: Options {
            order: Some(2),
            past: Some(12),
            future: Some(6),
            ..Default::default()
        },
        feedthrough: Feedthrough::Zero,
        focus: Some(Focus::Prediction),
        ..Default::default()
    };
    let mut worst = 0.0f64;
    for (opts, name) in [(&auto, "automatic"), (&fixed, "fixed")] {
        let base = estimate(&record(&u, &y, 1.0, 1.0), 0.02, opts).unwrap();
        let (bm, bk, bn) = base.model();
        let bp = sorted_poles(bm.poles().unwrap());
        let (bgb, bgk) = markov(bm, bk);
        // (input factor, output factor, exact): the same factor on both, or different ones.
        let factors: &[(f64, f64, bool)] = if name == "automatic" {
            &[
                (1e160, 1e160, false),
                (1e-300, 1e-300, false),
                (2f64.powi(-400), 2f64.powi(500), true),
            ]
        } else {
            &[
                (1e160, 1e160, false),
                (1e-300, 1e-300, false),
                (1e-100, 1e100, false),
                (2f64.powi(300), 2f64.powi(-500), true),
            ]
        };
        for &(su, sy, exact) in factors {
            let est = estimate(&record(&u, &y, su, sy), 0.02, opts).unwrap();
            let (m, k, noise) = est.model();
            let what = format!("{name}, u x {su:e}, y x {sy:e}");
            assert_eq!(est.subspace.order, base.subspace.order, "{what}");
            assert_eq!(est.subspace.past, base.subspace.past, "{what}");
            assert_eq!(est.feedthrough, base.feedthrough, "{what}");
            assert_eq!(est.focus, base.focus, "{what}");
            let p = sorted_poles(m.poles().unwrap());
            let dp = pole_difference(&p, &bp);
            worst = worst.max(dp);
            if exact {
                assert_eq!(p, bp, "{what}: a power of two changes no digit");
            } else {
                assert!(dp < 1e-9, "{what}: poles {p:?} vs {bp:?} ({dp:.2e})");
            }
            let (gb, gk) = markov(m, k);
            let (eb, ek) = (max_rel(&gb, &bgb, sy / su), max_rel(&gk, &bgk, 1.0));
            assert!(eb < 1e-8 && ek < 1e-8, "{what}: Markov parameters {eb:.2e}, {ek:.2e}");
            // The operating point in the data's units.
            let mean = est.subspace.means[0][0];
            assert!(
                (mean / sy - base.subspace.means[0][0]).abs() < 1e-9 * 3.0,
                "{what}: mean {mean}"
            );
            match est.representable_noise_cov() {
                Some(nc) => {
                    let ratio = nc[(0, 0)] / (sy * sy) / bn[(0, 0)];
                    assert!((ratio - 1.0).abs() < 1e-8, "{what}: noise covariance ratio {ratio}");
                }
                None => {
                    let want = bn[(0, 0)].log10() + 2.0 * sy.log10();
                    assert!(
                        !(-307.0..308.0).contains(&want),
                        "{what}: a covariance near 1e{want:.0} is representable, got {noise}"
                    );
                }
            }
            // The validation on the scaled record, in its units: the same fits and tests; the
            // plotted outputs scaled.
            let rec = record(&u, &y, su, sy);
            let v = est.validation(&rec, 25, 50).unwrap();
            let v0 = base.validation(&record(&u, &y, 1.0, 1.0), 25, 50).unwrap();
            assert!((v.fit_prediction[0] - v0.fit_prediction[0]).abs() < 1e-7, "{what}");
            assert_eq!(v.tests.residual_white, v0.tests.residual_white, "{what}");
            let (t, t0) = (v.tail.last().unwrap(), v0.tail.last().unwrap());
            assert!(
                (t.1[0] / sy - t0.1[0]).abs() < 1e-12 * t0.1[0].abs(),
                "{what}: measured"
            );
            assert!(
                (t.2[0] / sy - t0.2[0]).abs() < 1e-6 * t0.1[0].abs(),
                "{what}: predicted"
            );
        }
    }
    eprintln!("largest relative pole difference over the scaled records: {worst:.2e}");
}

/// `compare` and `validate_record` of one model on data in other units (the model converted
/// exactly): the same fits; on unscaled data they are the reference.
#[test]
fn validation_does_not_depend_on_the_units() {
    let (u, y) = closed_loop(1500, 11);
    let base = record(&u, &y, 1.0, 1.0);
    let est = estimate(&base, 0.02, &fixed(2, 10, 5)).unwrap();
    let (m, k, _) = est.model();
    let opts = CompareOptions {
        horizons: vec![1, 5],
        lags: 20,
        plot_samples: 10,
    };
    let c0 = compare(m, Some(k), &base, &opts).unwrap();
    let v0 = validate_record(m, k, est.subspace.means.clone(), &base, 20, 0).unwrap();
    for f in [2f64.powi(500), 2f64.powi(-900), 1e160, 1e-300] {
        let scaled = record(&u, &y, f, f);
        // The same model serves data in units f times larger (u and y alike: the same
        // transfer functions; its states f times larger). The means scale, x0 too.
        let c = compare(m, Some(k), &scaled, &opts).unwrap();
        if f.log2().fract() == 0.0 {
            // A power of two: no digit changes.
            assert_eq!(c.simulation_fit, c0.simulation_fit, "x{f:e}");
            assert_eq!(c.prediction_fit, c0.prediction_fit, "x{f:e}");
            let x0: Vec<Vec<f64>> =
                c.x0.as_ref()
                    .unwrap()
                    .iter()
                    .map(|x| x.iter().map(|v| v / f).collect())
                    .collect();
            let want: Vec<Vec<f64>> = c0
                .x0
                .as_ref()
                .unwrap()
                .iter()
                .map(|x| x.iter().copied().collect())
                .collect();
            assert_eq!(x0, want, "x{f:e}: x0");
        }
        for (x, x0) in c.x0.as_ref().unwrap()[0].iter().zip(c0.x0.as_ref().unwrap()[0].iter()) {
            assert!((x / f - x0).abs() < 1e-6 * (1.0 + x0.abs()), "x{f:e}: x0 {x} vs {x0}");
        }
        for (a, b) in c.simulation_fit.iter().zip(&c0.simulation_fit) {
            assert!(
                (a.unwrap() - b.unwrap()).abs() < 1e-7,
                "x{f:e}: simulation fit {a:?} vs {b:?}"
            );
        }
        for (h, h0) in c.prediction_fit.iter().zip(&c0.prediction_fit) {
            assert!(
                (h.fit[0].unwrap() - h0.fit[0].unwrap()).abs() < 1e-7,
                "x{f:e}: {}-step",
                h.horizon
            );
        }
        assert!(
            (c.means[0][0] / f - c0.means[0][0]).abs() < 1e-12 * 3.0,
            "x{f:e}: means"
        );
        assert_eq!(
            c.residuals.as_ref().map(|t| t.residual_white),
            c0.residuals.as_ref().map(|t| t.residual_white)
        );
        let means: Vec<Vec<f64>> = est
            .subspace
            .means
            .iter()
            .map(|v| v.iter().map(|x| x * f).collect())
            .collect();
        let v = validate_record(m, k, means, &scaled, 20, 0).unwrap();
        assert!(
            (v.fit_prediction[0] - v0.fit_prediction[0]).abs() < 1e-7,
            "x{f:e}: validation"
        );
    }
}

/// A channel is constant when its spread is zero or below 1e-12 of its own magnitude,
/// whatever that magnitude: tiny but varying data are not constant, a huge offset with a
/// spread of rounding is.
#[test]
fn constant_channels_are_judged_relative_to_their_magnitude() {
    let (u, y) = closed_loop(800, 3);
    let opts = Options {
        order: Some(2),
        past: Some(8),
        future: Some(4),
        ..Default::default()
    };
    let id = washout_ident::subspace::identify(&record(&u, &y, 1e-300, 1e-300), &opts);
    assert!(id.is_ok(), "{:?}", id.err());
    // u = 1e300 + spread 1e284 (1e-16 relative: rounding only).
    let n = u.len();
    let flat = vec![IoData::new(
        DMatrix::from_fn(n, 1, |k, _| 1e300 * (1.0 + f64::EPSILON * (k % 3) as f64)),
        DMatrix::from_fn(n, 1, |k, _| y[k]),
        1.0,
    )
    .unwrap()];
    assert!(
        matches!(washout_ident::subspace::identify(&flat, &opts), Err(IdentError::Constant(c)) if c == "u1"),
        "a spread of rounding is constant"
    );
    let zero = vec![IoData::new(DMatrix::zeros(n, 1), DMatrix::from_fn(n, 1, |k, _| y[k]), 1.0).unwrap()];
    assert!(matches!(
        washout_ident::subspace::identify(&zero, &opts),
        Err(IdentError::Constant(_))
    ));
}

/// Sizes that would allocate without bound are refused before anything is allocated, in
/// well under a second, with checked arithmetic (no overflow panic), naming the quantity and
/// the limit or the samples needed.
#[test]
fn sizes_are_checked_before_allocating() {
    let (u, y) = closed_loop(3000, 5);
    let data = record(&u, &y, 1.0, 1.0);
    let with = |past: Option<usize>, future: Option<usize>, order: Option<usize>, max_order: usize| EstimateOptions {
        subspace: Options {
            past,
            future,
            order,
            max_order,
            ..Default::default()
        },
        ..Default::default()
    };
    let half = usize::MAX / 4 + 1; // 2^62: past + future = 2^63, times 2 channels overflows
    let cases: Vec<(EstimateOptions, &str)> = vec![
        (with(Some(1_000_000_000), None, None, 10), "past 1000000000"),
        (with(Some(half), Some(half), None, 10), "beyond the range of integers"),
        (
            with(Some(usize::MAX), Some(usize::MAX), None, 10),
            "beyond the range of integers",
        ),
        (with(Some(20_000), None, None, 10), "past 20000"),
        (with(None, Some(5_000_000), None, 10), "future 5000000"),
        (with(None, None, Some(1_000_000_000), 10), "the order is 1000000000"),
        (with(None, None, None, 1_000_000_000), "the largest order is 1000000000"),
        (with(None, None, None, usize::MAX), "largest order"),
        (with(Some(0), None, None, 10), "at least 1, got 0"),
        (with(None, Some(0), None, 10), "at least 1, got 0"),
        (with(None, None, Some(0), 10), "at least 1, got 0"),
        (with(None, None, None, 0), "at least 1, got 0"),
        // Within the window limit but beyond 3000 samples: refused from the row count.
        (with(Some(900), Some(10), None, 10), "too few samples"),
        (with(Some(900), Some(10), Some(2), 10), "too few samples"),
    ];
    for (opts, needle) in cases {
        let start = Instant::now();
        let e = estimate(&data, 0.02, &opts).unwrap_err();
        let took = start.elapsed();
        let text = e.to_string();
        assert!(text.contains(needle), "{:?}: `{text}` lacks `{needle}`", opts.subspace);
        assert!(!text.contains('\n'));
        assert!(took < Duration::from_secs(1), "{:?}: {took:?}", opts.subspace);
        assert!(
            matches!(
                e,
                IdentError::TooLarge { .. } | IdentError::Settings(_) | IdentError::TooShort { .. }
            ),
            "{e:?}"
        );
    }
    let ridge = EstimateOptions {
        subspace: Options {
            ridge: f64::NAN,
            ..Default::default()
        },
        ..Default::default()
    };
    assert!(estimate(&data, 0.02, &ridge).unwrap_err().to_string().contains("ridge"));
    assert!(estimate(&data, 0.0, &EstimateOptions::default()).is_err());
    assert!(estimate(&data, f64::NAN, &EstimateOptions::default()).is_err());
    // The accumulators themselves (public) refuse the same, without overflow.
    let names = s(&["y", "u"]);
    assert!(matches!(
        washout_ident::cov::Accumulator::new(1, 1, usize::MAX, usize::MAX, names.clone()),
        Err(IdentError::TooLarge { .. })
    ));
    assert!(matches!(
        washout_ident::cov::Accumulator::new(1, 1, 1_000_000_000, 10, names),
        Err(IdentError::TooLarge {
            limit: washout_ident::cov::MAX_WINDOW,
            ..
        })
    ));
    for (p, f) in [(half, half), (5000, 10), (1500, 1500)] {
        assert!(
            matches!(
                washout_ident::cov::accumulate_record(&data, p, f),
                Err(IdentError::TooLarge { .. })
            ),
            "{p} {f}"
        );
        assert!(
            matches!(
                washout_ident::gram::accumulate(&data, p, f),
                Err(IdentError::TooLarge { .. })
            ),
            "{p} {f}"
        );
    }
    // Within the window limit, longer than the record: refused from its length.
    let short = record(&u[..100], &y[..100], 1.0, 1.0);
    assert!(matches!(
        washout_ident::cov::accumulate_record(&short, 200, 100),
        Err(IdentError::TooShort {
            have: 100,
            need: 300,
            ..
        })
    ));
}

/// No lag means no residual test: refused, not reported as white.
#[test]
fn residual_tests_need_a_lag() {
    let (u, y) = closed_loop(600, 9);
    let data = record(&u, &y, 1.0, 1.0);
    let est = estimate(&data, 0.02, &fixed(2, 8, 4)).unwrap();
    let (m, k, _) = est.model();
    for lags in [0, washout_ident::validate::MAX_LAGS + 1] {
        assert!(est.validation(&data, lags, 0).is_err(), "validation, {lags} lags");
        let opts = CompareOptions {
            lags,
            ..Default::default()
        };
        assert!(compare(m, Some(k), &data, &opts).is_err(), "compare, {lags} lags");
    }
    let e = validate_record(m, k, est.subspace.means.clone(), &data, 0, 0).unwrap_err();
    assert!(e.to_string().contains("at least 1 lag"), "{e}");
    let huge = CompareOptions {
        horizons: vec![1, usize::MAX],
        ..Default::default()
    };
    assert!(matches!(
        compare(m, Some(k), &data, &huge),
        Err(IdentError::TooLarge { .. })
    ));
}

/// The errors of both readers on `p` (u, y selected): both must fail alike.
fn both_fail(p: &Path, inputs: &[&str], outputs: &[&str]) -> String {
    let a = read_csv(p, &s(inputs), &s(outputs), None).unwrap_err().to_string();
    let b = CsvRecord::open(&[p.to_path_buf()], &s(inputs), &s(outputs), None)
        .unwrap_err()
        .to_string();
    assert_eq!(a, b, "{}", p.display());
    assert!(!a.contains('\n'));
    a
}

/// A directory, a FIFO and a device are refused from their metadata: a FIFO is never opened
/// (opening one without a writer would block).
#[test]
fn files_that_are_not_regular_are_refused_before_opening() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("fifo.csv");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    let mut paths = vec![dir.path().to_path_buf()];
    if made.is_ok_and(|s| s.success()) {
        paths.push(fifo);
    }
    if Path::new("/dev/zero").exists() {
        paths.push("/dev/zero".into());
    }
    for p in paths {
        let (tx, rx) = std::sync::mpsc::channel();
        let q = p.clone();
        std::thread::spawn(move || {
            let _ = tx.send(both_fail(&q, &["u"], &["y"]));
        });
        let e = rx
            .recv_timeout(Duration::from_secs(5))
            .unwrap_or_else(|_| panic!("{} blocked or failed", p.display()));
        assert!(e.contains("not a regular file"), "{e}");
    }
}

/// Lines longer than MAX_LINE_BYTES are refused by both readers with the row, at the limit
/// exactly and at every chunk boundary; a file without any line end stops after the limit.
#[test]
fn endless_lines_are_refused_at_the_limit() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("long.csv");
    // A header of exactly MAX bytes (a long unselected name) is read; one byte more is not.
    for (extra, ok) in [(0usize, true), (1, false)] {
        let pad = MAX_LINE_BYTES - "u,y,".len() + extra;
        let text = format!("u,y,{}\n1,2,3\n3,4,5\n", "n".repeat(pad));
        std::fs::write(&p, text).unwrap();
        if ok {
            let d = read_csv(&p, &s(&["u"]), &s(&["y"]), None).unwrap();
            assert_eq!(d.len(), 2);
            let r = CsvRecord::open(std::slice::from_ref(&p), &s(&["u"]), &s(&["y"]), None).unwrap();
            assert_eq!(r.samples(), 2);
        } else {
            assert!(both_fail(&p, &["u"], &["y"]).contains("row 1 is longer than"));
        }
    }
    // A data row beyond the limit (spaces inside a cell's blanks), after some rows.
    let mut text = String::from("u,y\n");
    for k in 0..1000 {
        text.push_str(&format!("{k},{}\n", k % 7));
    }
    text.push_str(&format!("1,{}2\n", " ".repeat(MAX_LINE_BYTES)));
    text.push_str("3,4\n");
    std::fs::write(&p, &text).unwrap();
    assert!(both_fail(&p, &["u"], &["y"]).contains("row 1002 is longer than"));
    // An earlier fault is reported first, as the line reader does.
    std::fs::write(&p, text.replacen("500,3", "500,x", 1)).unwrap();
    assert!(both_fail(&p, &["u"], &["y"]).contains("row 502, column `y`"));
    // No line end at all: refused after the limit, quickly, with bounded memory.
    std::fs::write(&p, vec![b'7'; 5 * MAX_LINE_BYTES]).unwrap();
    let start = Instant::now();
    assert!(both_fail(&p, &["u"], &["y"]).contains("row 1 is longer than"));
    assert!(start.elapsed() < Duration::from_secs(5));
    let mut text = b"u,y\n1,2\n".to_vec();
    text.extend(vec![b'7'; 3 * MAX_LINE_BYTES]);
    std::fs::write(&p, text).unwrap();
    assert!(both_fail(&p, &["u"], &["y"]).contains("row 3 is longer than"));
}

/// A selected name or `t` twice in the header is an error naming both positions; a name
/// selected twice or empty is refused; unselected duplicates are fine; a byte-order mark
/// before the header is skipped.
#[test]
fn duplicate_and_empty_column_names_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("dup.csv");
    std::fs::write(&p, "t,u,y,note,y\n0,1,2,a,3\n1,2,3,b,4\n").unwrap();
    let e = both_fail(&p, &["u"], &["y"]);
    assert!(
        e.contains("column `y` appears twice in the header (columns 3 and 5)"),
        "{e}"
    );
    std::fs::write(&p, "t,u,y,t\n0,1,2,0\n1,2,3,1\n").unwrap();
    let e = both_fail(&p, &["u"], &["y"]);
    assert!(
        e.contains("column `t` appears twice in the header (columns 1 and 4)"),
        "{e}"
    );
    // Quoting does not make two names different.
    std::fs::write(&p, "u,\"y\", y \n1,2,3\n").unwrap();
    assert!(both_fail(&p, &["u"], &["y"]).contains("columns 2 and 3"));
    // Unselected duplicates are not read.
    std::fs::write(&p, "u,y,n,n\n1,2,a,b\n2,4,c,d\n").unwrap();
    assert_eq!(read_csv(&p, &s(&["u"]), &s(&["y"]), None).unwrap().len(), 2);
    assert_eq!(
        CsvRecord::open(std::slice::from_ref(&p), &s(&["u"]), &s(&["y"]), None)
            .unwrap()
            .samples(),
        2
    );
    let e = both_fail(&p, &["y"], &["y"]);
    assert!(
        e.contains("column `y` is selected twice (as output 1 and as input 1)"),
        "{e}"
    );
    assert!(both_fail(&p, &["u", "u"], &["y"]).contains("selected twice"));
    assert!(both_fail(&p, &[""], &["y"]).contains("empty"));
    // A byte-order mark.
    std::fs::write(&p, "\u{feff}t,u,y\n0,1,2\n1,2,3\n").unwrap();
    let d = read_csv(&p, &s(&["u"]), &s(&["y"]), None).unwrap();
    assert_eq!((d.len(), d.dt), (2, 1.0));
    assert_eq!(
        CsvRecord::open(std::slice::from_ref(&p), &s(&["u"]), &s(&["y"]), None)
            .unwrap()
            .time_steps(),
        vec![Some(1.0)]
    );
    // A cell with terminal control characters is shown escaped.
    std::fs::write(&p, "u,y\n1,2\n1,\x1b[31m\n").unwrap();
    let e = both_fail(&p, &["u"], &["y"]);
    assert!(e.contains("\\u{1b}[31m") && !e.contains('\x1b'), "{e:?}");
}
