//! `washout_ident::compare` against the dense numpy reference `tests/fixtures/compare.json`
//! (written by `tests/fixtures/gen_compare.py`, whose docstring states the conventions), and
//! properties: exact data give 100 % and recover x₀, a `Segment` is its in-memory slice.
//! Part of the `ident` test binary (tests/ident/main.rs).

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use washout_core::format::ModelFile;
use washout_core::StateSpace;
use washout_ident::compare::{compare, CompareOptions, Comparison};
use washout_ident::record::Segment;
use washout_ident::{IdentError, IoData};

const TOL: f64 = 1e-8;

fn fixture() -> Value {
    serde_json::from_str(include_str!(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/compare.json"
    )))
    .expect("fixture is valid JSON")
}

fn rows(v: &Value) -> DMatrix<f64> {
    let r: Vec<Vec<f64>> = serde_json::from_value(v.clone()).unwrap();
    let ncols = r.first().map_or(0, |x| x.len());
    DMatrix::from_fn(r.len(), ncols, |i, j| r[i][j])
}

fn close(what: &str, got: f64, want: f64, worst: &mut f64) {
    let err = (got - want).abs() / want.abs().max(1.0);
    *worst = worst.max(err);
    assert!(err <= TOL, "{what}: {got} vs numpy {want} (error {err:.2e})");
}

fn close_vec(what: &str, got: &[f64], want: &Value, worst: &mut f64) {
    let want: Vec<f64> = serde_json::from_value(want.clone()).unwrap();
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        close(&format!("{what}[{i}]"), *g, *w, worst);
    }
}

fn run_case(case: &Value, horizons: &[usize], lags: usize) -> Comparison {
    let mf = ModelFile::from_json(&case["model"].to_string()).unwrap();
    let data: Vec<IoData> = case["experiments"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| IoData::new(rows(&e["u"]), rows(&e["y"]), mf.system.dt().unwrap()).unwrap())
        .collect();
    let opts = CompareOptions {
        horizons: horizons.to_vec(),
        lags,
        plot_samples: 100,
    };
    compare(&mf.system, mf.k.as_ref(), &data, &opts).unwrap()
}

#[test]
fn compare_matches_the_numpy_reference() {
    let doc = fixture();
    let horizons: Vec<usize> = serde_json::from_value(doc["horizons"].clone()).unwrap();
    let lags = doc["lags"].as_u64().unwrap() as usize;
    let mut worst = 0.0f64;
    for case in doc["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let ex = &case["expected"];
        let c = run_case(case, &horizons, lags);
        assert_eq!(c.samples as u64, ex["samples"].as_u64().unwrap(), "{name}");
        assert_eq!(c.model_stable, ex["model_stable"].as_bool().unwrap(), "{name}");
        assert_eq!(c.predictor_stable, ex["predictor_stable"].as_bool().unwrap(), "{name}");
        if ex["simulation_fit"].is_null() {
            assert!(
                c.simulation_fit.iter().all(Option::is_none),
                "{name}: {:?}",
                c.simulation_fit
            );
            assert!(c.x0.is_none(), "{name}");
            assert!(c.tail.iter().all(|s| s.simulated.is_none()), "{name}");
        } else {
            let sim: Vec<f64> = c.simulation_fit.iter().map(|f| f.expect("defined")).collect();
            close_vec(
                &format!("{name} simulation fit"),
                &sim,
                &ex["simulation_fit"],
                &mut worst,
            );
            let x0 = c.x0.as_ref().expect("x0 of a stable model");
            for (e, (got, want)) in x0.iter().zip(ex["x0"].as_array().unwrap()).enumerate() {
                close_vec(
                    &format!("{name} x0 of experiment {e}"),
                    got.as_slice(),
                    want,
                    &mut worst,
                );
            }
        }
        for hf in &c.prediction_fit {
            let fit: Vec<f64> = hf.fit.iter().map(|f| f.expect("defined")).collect();
            let want = &ex["prediction_fit"][hf.horizon.to_string()];
            close_vec(&format!("{name} {}-step fit", hf.horizon), &fit, want, &mut worst);
        }
        let xp = c.x0_predictor.as_ref().expect("x0 of the predictor");
        assert_eq!(xp.len(), case["experiments"].as_array().unwrap().len());
        for (e, (got, want)) in xp.iter().zip(ex["x0_predictor"].as_array().unwrap()).enumerate() {
            close_vec(
                &format!("{name} predictor x0 of experiment {e}"),
                got.as_slice(),
                want,
                &mut worst,
            );
        }
        let t = c.residuals.as_ref().expect("residual tests");
        let q: Vec<f64> = t.ljung_box.iter().map(|p| p.0).collect();
        close_vec(&format!("{name} Ljung-Box Q"), &q, &ex["ljung_box_q"], &mut worst);
        for (i, acf) in t.residual_acf.iter().enumerate() {
            close_vec(
                &format!("{name} acf of output {i}"),
                acf,
                &ex["residual_acf"][i],
                &mut worst,
            );
        }
        for (j, per) in t.cross_corr.iter().enumerate() {
            for (i, r) in per.iter().enumerate() {
                close_vec(
                    &format!("{name} r_ue[{j}][{i}]"),
                    r,
                    &ex["cross_corr"][j][i],
                    &mut worst,
                );
            }
        }
        if name == "siso_no_k" {
            assert!(!c.innovation_gain);
            for hf in &c.prediction_fit {
                assert_eq!(hf.fit, c.simulation_fit, "without K the prediction is the simulation");
            }
        }
        // The plot tail: the last 100 samples, in the data's units.
        assert_eq!(c.tail.len(), 100);
        assert_eq!(c.tail.last().unwrap().index, c.samples - 1);
        let last = case["experiments"].as_array().unwrap().last().unwrap();
        let y_last = rows(&last["y"]);
        assert_eq!(
            c.tail.last().unwrap().measured,
            y_last.row(y_last.nrows() - 1).iter().copied().collect::<Vec<_>>()
        );
    }
    println!("largest relative difference from numpy: {worst:.2e}");
}

fn normal(r: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = r.random::<f64>().max(1e-300);
    let u2: f64 = r.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// A 2×2, 3rd-order model with a direct term and K (A − KC stable).
fn mimo() -> (StateSpace, DMatrix<f64>) {
    let a = DMatrix::from_row_slice(3, 3, &[0.6, 0.3, 0.0, -0.3, 0.6, 0.1, 0.0, 0.2, 0.85]);
    let b = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.2, 0.5, 0.0, 1.0]);
    let c = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.3, 0.0, 0.7, 1.0]);
    let d = DMatrix::from_row_slice(2, 2, &[0.1, 0.0, 0.0, -0.2]);
    let k = DMatrix::from_row_slice(3, 2, &[0.3, 0.05, 0.1, 0.2, 0.0, 0.4]);
    (StateSpace::discrete(a, b, c, d, 0.1).unwrap(), k)
}

/// Exact data of `model` from x₀: an input of zero sample mean and x₀ chosen (near `x_try`)
/// so that the output has zero sample mean too; then the detrending by the experiment's own
/// means leaves exactly the model's response. Offsets are added to u and y.
fn exact_experiment(model: &StateSpace, len: usize, seed: u64, x_try: &DVector<f64>) -> (IoData, DVector<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (n, m, r) = (model.nstates(), model.noutputs(), model.ninputs());
    let mut u = DMatrix::from_fn(len, r, |_, _| normal(&mut rng));
    for j in 0..r {
        let mean = u.column(j).mean();
        u.column_mut(j).add_scalar_mut(-mean);
    }
    let (y_free, _) = model.simulate(&u, None).unwrap();
    // Mean of C Aᵏ over the experiment: M x₀ = −mean(y_free), x₀ nearest to x_try.
    let mut mean_phi = DMatrix::zeros(m, n);
    let mut pk = DMatrix::identity(n, n);
    for _ in 0..len {
        mean_phi += model.c() * &pk / len as f64;
        pk = model.a() * pk;
    }
    let target = -DVector::from_fn(m, |i, _| y_free.column(i).mean()) - &mean_phi * x_try;
    let x0 = x_try + mean_phi.clone().pseudo_inverse(1e-14).unwrap() * target;
    let (mut y, _) = model.simulate(&u, Some(&x0)).unwrap();
    for i in 0..m {
        assert!(y.column(i).mean().abs() < 1e-12, "output mean {}", y.column(i).mean());
        y.column_mut(i).add_scalar_mut(3.0 + i as f64 * 7.5);
    }
    for j in 0..r {
        u.column_mut(j).add_scalar_mut(-2.0 + j as f64);
    }
    (IoData::new(u, y, 0.1).unwrap(), x0)
}

#[test]
fn exact_data_fit_100_percent_and_recover_the_initial_states() {
    let (model, k) = mimo();
    let tries = [
        DVector::from_vec(vec![2.0, -1.0, 0.5]),
        DVector::from_vec(vec![-0.3, 4.0, 1.0]),
    ];
    let (e1, x1) = exact_experiment(&model, 400, 7, &tries[0]);
    let (e2, x2) = exact_experiment(&model, 250, 8, &tries[1]);
    assert!(x1.norm() > 1.0 && x2.norm() > 1.0, "nonzero initial states");
    let opts = CompareOptions {
        horizons: vec![1, 4, 20],
        lags: 10,
        plot_samples: 50,
    };
    let data = vec![e1, e2];
    for kk in [Some(&k), None] {
        let c = compare(&model, kk, &data, &opts).unwrap();
        for (got, want) in c.x0.as_ref().unwrap().iter().zip([&x1, &x2]) {
            assert!((got - want).norm() < 1e-9 * want.norm(), "x0 {got} vs {want}");
        }
        for (got, want) in c.x0_predictor.as_ref().unwrap().iter().zip([&x1, &x2]) {
            assert!((got - want).norm() < 1e-9 * want.norm(), "predictor x0 {got} vs {want}");
        }
        for f in &c.simulation_fit {
            assert!((f.unwrap() - 100.0).abs() < 1e-8, "simulation fit {f:?}");
        }
        for hf in &c.prediction_fit {
            for f in &hf.fit {
                assert!((f.unwrap() - 100.0).abs() < 1e-8, "{}-step fit {f:?}", hf.horizon);
            }
        }
        assert_eq!(c.means.len(), 2);
        assert!((c.means[1][1] - 10.5).abs() < 1e-12, "mean of y2 {:?}", c.means[1]);
        let last = c.tail.last().unwrap();
        assert_eq!((last.index, last.experiment, c.tail.len()), (649, 1, 50));
        let (sim, pred) = (last.simulated.as_ref().unwrap(), last.predicted.as_ref().unwrap());
        for i in 0..2 {
            assert!((sim[i] - last.measured[i]).abs() < 1e-9 && (pred[i] - last.measured[i]).abs() < 1e-9);
        }
    }
}

#[test]
fn a_segment_gives_the_same_as_the_in_memory_slice() {
    let (model, k) = mimo();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut exp = |len: usize, off: f64| {
        let u = DMatrix::from_fn(len, 2, |_, _| normal(&mut rng) + off);
        let (mut y, _) = model.simulate(&u, None).unwrap();
        y.iter_mut().for_each(|v| *v += 0.3 * normal(&mut rng) - off);
        IoData::new(u, y, 0.1).unwrap()
    };
    // Longer than the record's blocks (1024 rows), the segment cuts across the boundary.
    let data = vec![exp(1500, 1.0), exp(900, -4.0)];
    let seg = Segment {
        record: &data,
        from: 1200,
        to: 2000,
    };
    let sliced = vec![data[0].slice(1200, 1500).unwrap(), data[1].slice(0, 500).unwrap()];
    let opts = CompareOptions {
        horizons: vec![5, 1, 5, 2],
        lags: 15,
        plot_samples: 2000,
    };
    let a = compare(&model, Some(&k), &seg, &opts).unwrap();
    let b = compare(&model, Some(&k), &sliced, &opts).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.lengths, vec![300, 500]);
    assert_eq!(a.tail.len(), 800, "all samples kept when fewer than plot_samples");
    let hs: Vec<usize> = a.prediction_fit.iter().map(|h| h.horizon).collect();
    assert_eq!(hs, vec![5, 1, 2], "duplicates dropped, order kept");
    assert_eq!(a.plot_horizon, 5);
    // And the whole record differs (the segment really is a part of it).
    let whole = compare(&model, Some(&k), &data, &opts).unwrap();
    assert_ne!(whole.simulation_fit, a.simulation_fit);
}

#[test]
fn counts_that_do_not_match_are_a_dimension_error() {
    let (model, k) = mimo();
    let data = vec![IoData::new(DMatrix::zeros(50, 1), DMatrix::zeros(50, 2), 0.1).unwrap()];
    let err = compare(&model, Some(&k), &data, &CompareOptions::default()).unwrap_err();
    assert!(matches!(err, IdentError::Dimension(_)), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("2 input(s)") && msg.contains("1 input(s)"), "{msg}");
    let bad_k = DMatrix::zeros(2, 2);
    let data = vec![IoData::new(DMatrix::zeros(50, 2), DMatrix::zeros(50, 2), 0.1).unwrap()];
    let err = compare(&model, Some(&bad_k), &data, &CompareOptions::default()).unwrap_err();
    assert!(err.to_string().contains("K is 2x2, expected 3x2"), "{err}");
    let zero = CompareOptions {
        horizons: vec![0],
        ..Default::default()
    };
    assert!(matches!(
        compare(&model, Some(&k), &data, &zero),
        Err(IdentError::Settings(_))
    ));
    // A constant output has no fit.
    let err = compare(&model, Some(&k), &data, &CompareOptions::default()).unwrap_err();
    assert!(matches!(err, IdentError::Constant(_)), "{err}");
}

#[test]
fn operating_point_offsets_do_not_change_the_results() {
    // The initial states are fitted on the raw data with the means as extra regressors (one
    // pass for both): large offsets must not cost accuracy beyond their rounding.
    let (model, k) = mimo();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let u = DMatrix::from_fn(700, 2, |_, _| normal(&mut rng));
    let x0 = DVector::from_vec(vec![1.0, -2.0, 0.5]);
    let (mut y, _) = model.simulate(&u, Some(&x0)).unwrap();
    y.iter_mut().for_each(|v| *v += 0.2 * normal(&mut rng));
    let opts = CompareOptions {
        horizons: vec![1, 10],
        lags: 10,
        plot_samples: 0,
    };
    let base = compare(
        &model,
        Some(&k),
        &vec![IoData::new(u.clone(), y.clone(), 0.1).unwrap()],
        &opts,
    )
    .unwrap();
    for off in [1e2, 1e4, 1e6] {
        let shifted = vec![IoData::new(u.add_scalar(off), y.add_scalar(-3.0 * off), 0.1).unwrap()];
        let c = compare(&model, Some(&k), &shifted, &opts).unwrap();
        let dx = (&c.x0.as_ref().unwrap()[0] - &base.x0.as_ref().unwrap()[0]).norm();
        let dxp = (&c.x0_predictor.as_ref().unwrap()[0] - &base.x0_predictor.as_ref().unwrap()[0]).norm();
        let df = c
            .simulation_fit
            .iter()
            .zip(&base.simulation_fit)
            .chain(
                c.prediction_fit
                    .iter()
                    .zip(&base.prediction_fit)
                    .flat_map(|(a, b)| a.fit.iter().zip(&b.fit)),
            )
            .map(|(a, b)| (a.unwrap() - b.unwrap()).abs())
            .fold(0.0, f64::max);
        println!("offset {off:e}: |dx0| {dx:.1e}, |dx0_pred| {dxp:.1e}, max fit change {df:.1e} %");
        // Rounding of the data alone is 1e-16·offset relative to unit-size signals.
        let tol = 1e-12 * off;
        assert!(
            dx < tol && dxp < tol && df < 100.0 * tol,
            "offset {off}: {dx} {dxp} {df}"
        );
    }
}
