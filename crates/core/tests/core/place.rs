//! Integration tests of `washout_core::place`: seeded random systems (n ≤ 20, r ≤ 3, real and
//! complex poles), repeated poles, single input, conjugate and uncontrollable-mode errors,
//! observer duality, and a comparison with scipy.signal.place_poles (tests/fixtures/place.json,
//! written by tests/fixtures/gen_place.py).
//!
//! Accuracy is judged against the Bauer–Fike scale of the problem: a placed pole can be trusted
//! to about eps · cond(X) · ‖A + B F‖, so the checks are relative to that (plus absolute bounds
//! where the conditioning is known to be good).

use crate::common;

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use washout_core::linalg::{eigvals, pole_distance};
use washout_core::place::{place, place_observer, PlaceOptions, Placement};
use washout_core::{Error, C64};

const EPS: f64 = f64::EPSILON;

fn uniform(rng: &mut ChaCha8Rng, r: usize, c: usize) -> DMatrix<f64> {
    DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0))
}

/// `pairs` complex pairs and n − 2·pairs real poles, all with 0.2 ≤ |z| ≤ 0.9.
fn poles_in_disk(rng: &mut ChaCha8Rng, n: usize, pairs: usize) -> Vec<C64> {
    let mut p = Vec::with_capacity(n);
    for _ in 0..pairs {
        let z = C64::from_polar(rng.random_range(0.2..0.9), rng.random_range(0.1..3.0));
        p.push(z);
        p.push(z.conj());
    }
    while p.len() < n {
        let v: f64 = rng.random_range(0.2..0.9);
        p.push(C64::new(if rng.random::<bool>() { v } else { -v }, 0.0));
    }
    p
}

fn spectral_norm(m: &DMatrix<f64>) -> f64 {
    m.clone().svd(false, false).singular_values.max()
}

/// The error scale eps · cond(X) · ‖A + B F‖ of a placement.
fn error_scale(a: &DMatrix<f64>, b: &DMatrix<f64>, p: &Placement) -> f64 {
    EPS * p.eigvec_cond * spectral_norm(&(a + b * &p.gain)).max(1.0)
}

/// Checks the placement against an independent eigenvalue computation; returns the error.
fn check(a: &DMatrix<f64>, b: &DMatrix<f64>, poles: &[C64], p: &Placement, what: &str) -> f64 {
    let ev = eigvals(&(a + b * &p.gain)).unwrap();
    let err = pole_distance(&ev, poles);
    assert!(
        (err - p.max_error).abs() <= 1e-12 * err.max(1.0),
        "{what}: reported error differs"
    );
    let bound = 1e3 * error_scale(a, b, p);
    assert!(
        err <= bound,
        "{what}: error {err:.2e} above 1e3·eps·cond·‖A+BF‖ = {bound:.2e}"
    );
    err
}

#[test]
fn random_systems_mimo_and_siso() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let opts = PlaceOptions::default();
    let (mut worst_mimo, mut worst_siso, mut worst_rel, mut count) = (0.0f64, 0.0f64, 0.0f64, 0);
    for n in [1usize, 2, 3, 4, 6, 9, 13, 20] {
        for r in 1..=3usize.min(n) {
            for seed in 0..4 {
                let a = uniform(&mut rng, n, n) * (3.0 / n as f64).sqrt();
                let b = uniform(&mut rng, n, r);
                let pairs = (seed * n / 6).min(n / 2); // from all real to mostly complex
                let poles = poles_in_disk(&mut rng, n, pairs);
                if r == 1 && n > 9 {
                    continue; // single input beyond ~10 states is too ill-conditioned to test
                }
                let what = format!("n={n} r={r} seed={seed}");
                let p = place(&a, &b, &poles, &opts).unwrap_or_else(|e| panic!("{what}: {e}"));
                assert_eq!(p.gain.shape(), (r, n));
                let err = check(&a, &b, &poles, &p, &what);
                worst_rel = worst_rel.max(err / error_scale(&a, &b, &p));
                if r == 1 {
                    worst_siso = worst_siso.max(err);
                } else {
                    worst_mimo = worst_mimo.max(err);
                    // With r ≥ 2 inputs and these poles the robust X is well conditioned.
                    assert!(p.eigvec_cond < 1e5, "{what}: cond(X) = {:.2e}", p.eigvec_cond);
                    assert!(err < 1e-10, "{what}: error {err:.2e}");
                }
                count += 1;
            }
        }
    }
    println!(
        "{count} systems: largest pole error MIMO {worst_mimo:.2e}, SISO {worst_siso:.2e}, \
         largest error / (eps·cond·‖A+BF‖) = {worst_rel:.1}"
    );
    assert!(
        worst_mimo < 1e-10 && worst_siso < 1e-8,
        "MIMO {worst_mimo:.2e} SISO {worst_siso:.2e}"
    );
}

#[test]
fn repeated_poles_up_to_rank_b() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let opts = PlaceOptions::default();
    let mut worst = 0.0f64;
    for (n, r) in [(4, 2), (6, 2), (6, 3), (9, 3), (12, 3), (16, 2)] {
        let a = uniform(&mut rng, n, n);
        let b = uniform(&mut rng, n, r);
        // Each value r times: reals, and a complex pair repeated r times when it fits.
        let mut poles = Vec::new();
        let z = C64::new(-0.3, 0.4);
        if n >= 2 * r + r {
            for _ in 0..r {
                poles.extend([z, z.conj()]);
            }
        }
        let mut k = 0;
        while poles.len() < n {
            let v = C64::new(-0.9 + 0.25 * (k / r) as f64, 0.0);
            poles.push(v);
            k += 1;
        }
        let what = format!("repeated n={n} r={r}");
        let p = place(&a, &b, &poles, &opts).unwrap_or_else(|e| panic!("{what}: {e}"));
        let err = check(&a, &b, &poles, &p, &what);
        assert!(err < 1e-9, "{what}: error {err:.2e}, cond {:.2e}", p.eigvec_cond);
        println!(
            "{what}: error {err:.2e}, cond(X) {:.3e}, |F| {:.2e}",
            p.eigvec_cond,
            p.gain.norm()
        );
        worst = worst.max(err);
        // One more repetition than rank B is refused.
        let mut too_many = vec![C64::new(-0.05, 0.0); r + 1];
        too_many.extend((too_many.len()..n).map(|k| C64::new(0.04 * k as f64 - 0.9, 0.0)));
        match place(&a, &b, &too_many, &opts) {
            Err(Error::Multiplicity { count, max, .. }) => assert_eq!((count, max), (r + 1, r)),
            other => panic!("{what}: expected Multiplicity, got {other:?}"),
        }
    }
    println!("repeated poles: largest pole error {worst:.2e}");
}

/// Ackermann's formula F = −e_nᵀ 𝒞⁻¹ p(A) for eig(A + b F) (test reference only, small n).
fn ackermann(a: &DMatrix<f64>, b: &DMatrix<f64>, poles: &[C64]) -> DMatrix<f64> {
    let n = a.nrows();
    let mut ctrb = DMatrix::zeros(n, n);
    let mut col = b.column(0).into_owned();
    for k in 0..n {
        ctrb.set_column(k, &col);
        col = a * col;
    }
    let mut pa = DMatrix::<C64>::identity(n, n);
    let ac = a.map(|v| C64::new(v, 0.0));
    for &z in poles {
        pa = &pa * (&ac - DMatrix::identity(n, n) * z);
    }
    let pa = pa.map(|z| z.re);
    let mut en = DMatrix::zeros(1, n);
    en[(0, n - 1)] = 1.0;
    -(en * ctrb.try_inverse().unwrap() * pa)
}

#[test]
fn single_input_gain_is_the_unique_one() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut worst = 0.0f64;
    for n in 1..=6 {
        for seed in 0..5 {
            let a = uniform(&mut rng, n, n);
            let b = uniform(&mut rng, n, 1);
            let poles = poles_in_disk(&mut rng, n, (seed % 2) * n / 2);
            let p = place(&a, &b, &poles, &PlaceOptions::default()).unwrap();
            assert_eq!(p.iterations, 0);
            let f_ref = ackermann(&a, &b, &poles);
            let rel = (&p.gain - &f_ref).norm() / f_ref.norm().max(1.0);
            assert!(rel < 1e-9, "n={n} seed={seed}: |F − F_ackermann|/|F| = {rel:.2e}");
            worst = worst.max(check(&a, &b, &poles, &p, &format!("siso n={n}")));
        }
    }
    println!("single input: largest pole error {worst:.2e}");
}

#[test]
fn conjugate_closure_is_checked() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let a = uniform(&mut rng, 4, 4);
    let b = uniform(&mut rng, 4, 2);
    let opts = PlaceOptions::default();
    let z = C64::new(-0.5, 0.5);
    let lone = [z, C64::new(-0.1, 0.0), C64::new(-0.2, 0.0), C64::new(-0.3, 0.0)];
    assert!(matches!(place(&a, &b, &lone, &opts), Err(Error::NonConjugate(p)) if p == z));
    // A partner off by more than the tolerance (1e-10 relative) is no partner.
    let off = [
        z,
        z.conj() + C64::new(0.0, 1e-7),
        C64::new(-0.2, 0.0),
        C64::new(-0.3, 0.0),
    ];
    assert!(matches!(place(&a, &b, &off, &opts), Err(Error::NonConjugate(_))));
    let two_upper = [z, z, C64::new(-0.2, 0.0), C64::new(-0.3, 0.0)];
    assert!(matches!(place(&a, &b, &two_upper, &opts), Err(Error::NonConjugate(_))));
    // Within tolerance, and a "real" pole with a rounding-level imaginary part, are accepted.
    let ok = [
        z,
        z.conj() + C64::new(1e-13, 0.0),
        C64::new(-0.2, 1e-14),
        C64::new(-0.3, 0.0),
    ];
    let p = place(&a, &b, &ok, &opts).unwrap();
    assert!(p.max_error < 1e-11, "error {:.2e}", p.max_error);
    assert!(p.gain.iter().all(|v| v.is_finite()));
}

/// (A, B) = T ([A₁₁ A₁₂; 0 A₂₂], [B₁; 0]) T⁻¹ with a random orthogonal T: eig(A₂₂) is
/// uncontrollable but not visible in the structure.
fn with_uncontrollable(rng: &mut ChaCha8Rng, n1: usize, a22: DMatrix<f64>, r: usize) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = n1 + a22.nrows();
    let mut a = uniform(rng, n, n);
    a.view_mut((n1, 0), (a22.nrows(), n1)).fill(0.0);
    a.view_mut((n1, n1), a22.shape()).copy_from(&a22);
    let mut b = uniform(rng, n, r);
    b.rows_mut(n1, a22.nrows()).fill(0.0);
    let t = uniform(rng, n, n).qr().q();
    (&t * a * t.transpose(), &t * b)
}

#[test]
fn uncontrollable_modes_must_be_requested() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let opts = PlaceOptions::default();
    // Real uncontrollable mode 0.7 and a complex pair 0.2 ± 0.5i.
    let a22 = DMatrix::from_row_slice(3, 3, &[0.7, 0.3, -0.1, 0.0, 0.2, 0.5, 0.0, -0.5, 0.2]);
    for r in 1..=3 {
        let (a, b) = with_uncontrollable(&mut rng, 5, a22.clone(), r);
        let mut poles: Vec<C64> = (0..5).map(|k| C64::new(-0.1 - 0.15 * k as f64, 0.0)).collect();
        poles.extend([C64::new(-0.6, 0.0), C64::new(-0.7, 0.0), C64::new(-0.8, 0.0)]);
        match place(&a, &b, &poles, &opts) {
            Err(Error::CannotMove {
                kind: "uncontrollable",
                pole,
            }) => {
                let fixed = [C64::new(0.7, 0.0), C64::new(0.2, 0.5), C64::new(0.2, -0.5)];
                assert!(fixed.iter().any(|z| (z - pole).norm() < 1e-10), "r={r}: pole {pole}");
            }
            other => panic!("r={r}: expected CannotMove, got {other:?}"),
        }
        // Requesting only the real one is not enough either.
        poles[5] = C64::new(0.7, 0.0);
        assert!(
            matches!(place(&a, &b, &poles, &opts), Err(Error::CannotMove { .. })),
            "r={r}"
        );
        // With all three requested the others are placed and these stay.
        poles[6] = C64::new(0.2, 0.5);
        poles[7] = C64::new(0.2, -0.5);
        let p = place(&a, &b, &poles, &opts).unwrap_or_else(|e| panic!("r={r}: {e}"));
        let err = check(&a, &b, &poles, &p, &format!("uncontrollable r={r}"));
        assert!(err < 1e-9, "r={r}: error {err:.2e}");
        // The same through the observer: (Aᵀ, Bᵀ) has these modes unobservable.
        let e = place_observer(&a.transpose(), &b.transpose(), &poles[..], &opts).unwrap();
        assert!(e.max_error < 1e-9);
        poles[5] = C64::new(-0.6, 0.0);
        assert!(matches!(
            place_observer(&a.transpose(), &b.transpose(), &poles, &opts),
            Err(Error::CannotMove {
                kind: "unobservable",
                ..
            })
        ));
    }
}

#[test]
fn observer_is_dual_of_state_feedback() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let opts = PlaceOptions::default();
    let mut worst = 0.0f64;
    for (n, m) in [(3, 1), (5, 2), (8, 3), (12, 2)] {
        let a = uniform(&mut rng, n, n);
        let c = uniform(&mut rng, m, n);
        let poles = poles_in_disk(&mut rng, n, n / 3);
        let l = place_observer(&a, &c, &poles, &opts).unwrap();
        assert_eq!(l.gain.shape(), (n, m));
        let ev = eigvals(&(&a + &l.gain * &c)).unwrap();
        let err = pole_distance(&ev, &poles);
        assert!(
            err < 1e-9 && (err - l.max_error).abs() < 1e-12,
            "n={n} m={m}: {err:.2e}"
        );
        let f = place(&a.transpose(), &c.transpose(), &poles, &opts).unwrap();
        assert_eq!(f.gain.transpose(), l.gain);
        worst = worst.max(err);
    }
    assert!(matches!(
        place_observer(
            &DMatrix::zeros(3, 3),
            &DMatrix::zeros(1, 2),
            &[C64::new(0.0, 0.0); 3],
            &opts
        ),
        Err(Error::Dimension(_))
    ));
    println!("observer: largest pole error {worst:.2e}");
}

#[test]
fn rank_deficient_and_scaled_inputs() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let opts = PlaceOptions::default();
    // B with a duplicated direction (rank 2 of 3 columns).
    let a = uniform(&mut rng, 7, 7);
    let mut b = uniform(&mut rng, 7, 3);
    let dup = b.column(0) * 2.0 - b.column(1) * 0.5;
    b.set_column(2, &dup);
    let poles = poles_in_disk(&mut rng, 7, 2);
    let p = place(&a, &b, &poles, &opts).unwrap();
    check(&a, &b, &poles, &p, "rank-deficient B");
    assert!(p.max_error < 1e-10, "error {:.2e}", p.max_error);
    // Continuous-time poles of large magnitude: accuracy relative to the scale.
    let s = 1e3;
    let a = uniform(&mut rng, 6, 6) * s;
    let b = uniform(&mut rng, 6, 2);
    let poles: Vec<C64> = poles_in_disk(&mut rng, 6, 2).iter().map(|z| (z - 1.0) * s).collect();
    let p = place(&a, &b, &poles, &opts).unwrap();
    check(&a, &b, &poles, &p, "scaled");
    assert!(p.max_error < 1e-10 * s, "error {:.2e}", p.max_error);
}

#[test]
fn invalid_input_is_a_typed_error() {
    let opts = PlaceOptions::default();
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, 0.0]);
    let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    let p2 = [C64::new(-1.0, 0.0), C64::new(-2.0, 0.0)];
    assert!(matches!(place(&a, &b, &p2[..1], &opts), Err(Error::Dimension(_))));
    assert!(matches!(
        place(&DMatrix::zeros(2, 3), &b, &p2, &opts),
        Err(Error::Dimension(_))
    ));
    assert!(matches!(
        place(&a, &DMatrix::zeros(3, 1), &p2, &opts),
        Err(Error::Dimension(_))
    ));
    let mut bad = b.clone();
    bad[(0, 0)] = f64::INFINITY;
    assert!(matches!(place(&a, &bad, &p2, &opts), Err(Error::NonFinite(_))));
    let nan = [C64::new(f64::NAN, 0.0), C64::new(-2.0, 0.0)];
    assert!(matches!(place(&a, &b, &nan, &opts), Err(Error::NonFinite(_))));
    let twice = [C64::new(-1.0, 0.0), C64::new(-1.0, 0.0)];
    assert!(matches!(
        place(&a, &b, &twice, &opts),
        Err(Error::Multiplicity { count: 2, max: 1, .. })
    ));
    assert!(matches!(
        place(&a, &b, &p2, &PlaceOptions { rtol: 2.0, ..opts }),
        Err(Error::Invalid(_))
    ));
    // Huge but finite entries overflow inside: an error, not a panic or a NaN gain.
    let huge = &a * 1e300;
    let r = place(&huge, &b, &[C64::new(-1e300, 0.0), C64::new(-2e300, 0.0)], &opts);
    assert!(r.map_or(true, |p| p.gain.iter().all(|v| v.is_finite())));
}

fn matrix(v: &Value) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
        .collect();
    let cols = rows.first().map_or(0, Vec::len);
    DMatrix::from_fn(rows.len(), cols, |i, j| rows[i][j])
}

#[test]
fn at_least_as_accurate_as_scipy() {
    let text = include_str!("../fixtures/place.json");
    let doc: Value = serde_json::from_str(text).unwrap();
    let systems = doc["systems"].as_array().unwrap();
    assert!(systems.len() >= 10);
    let mut lines = Vec::new();
    for s in systems {
        let name = s["name"].as_str().unwrap();
        let (a, b) = (matrix(&s["a"]), matrix(&s["b"]));
        let poles: Vec<C64> = s["poles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|z| C64::new(z[0].as_f64().unwrap(), z[1].as_f64().unwrap()))
            .collect();
        let (scipy_err, scipy_cond) = (
            s["scipy_max_error"].as_f64().unwrap(),
            s["scipy_cond_x"].as_f64().unwrap(),
        );
        let p = place(&a, &b, &poles, &PlaceOptions::default()).unwrap();
        check(&a, &b, &poles, &p, name);
        assert!(
            p.max_error <= (10.0 * scipy_err).max(1e-8),
            "{name}: error {:.2e}, scipy {scipy_err:.2e}",
            p.max_error
        );
        // Robustness comparable to scipy's (the MIMO gain is not unique; X's conditioning is).
        assert!(
            p.eigvec_cond <= 1.5 * scipy_cond,
            "{name}: cond {:.3e}, scipy {scipy_cond:.3e}",
            p.eigvec_cond
        );
        if b.ncols() == 1 {
            // Single input: the gain is unique; scipy's K = −F.
            let k = matrix(&s["k_scipy"]);
            let rel = (&p.gain + &k).norm() / k.norm().max(1.0);
            assert!(rel < 1e-10, "{name}: |F + K_scipy|/|K| = {rel:.2e}");
            // So are the (unit-column) eigenvectors: the reported conditioning must be scipy's.
            let c = (p.eigvec_cond - scipy_cond).abs() / scipy_cond;
            assert!(c < 1e-6, "{name}: cond {:.6e} vs scipy {scipy_cond:.6e}", p.eigvec_cond);
        }
        lines.push(format!(
            "{name:<22} err {:.1e} (scipy {scipy_err:.1e})  cond {:.3} (scipy {scipy_cond:.3})",
            p.max_error, p.eigvec_cond
        ));
    }
    println!("{}", lines.join("\n"));
}

#[test]
fn iteration_options_are_honoured() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let a = uniform(&mut rng, 10, 10);
    let b = uniform(&mut rng, 10, 3);
    let poles = poles_in_disk(&mut rng, 10, 3);
    let none = place(
        &a,
        &b,
        &poles,
        &PlaceOptions {
            max_iter: 0,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!((none.iterations, none.converged), (0, false));
    let forced = place(
        &a,
        &b,
        &poles,
        &PlaceOptions {
            rtol: -1.0,
            max_iter: 7,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!((forced.iterations, forced.converged), (7, false));
    let default = place(&a, &b, &poles, &PlaceOptions::default()).unwrap();
    assert!(default.converged && default.iterations >= 1);
    // Optimizing X improves (never worsens) its conditioning.
    assert!(
        forced.eigvec_cond <= none.eigvec_cond * 1.0001,
        "{} vs {}",
        forced.eigvec_cond,
        none.eigvec_cond
    );
    assert!(default.eigvec_cond <= none.eigvec_cond * 1.0001);
    for p in [&none, &forced, &default] {
        assert!(p.max_error < 1e-10);
    }
}

// ---------------------------------------------------------------------------------------------
// Balancing: placement on plants whose states are scaled by T = diag(10^kᵢ).

/// The diagonal of T = diag(10^kᵢ), kᵢ evenly spread over [−k, k], in a random order.
fn scaling(rng: &mut ChaCha8Rng, n: usize, k: f64) -> Vec<f64> {
    common::spread_exponents(rng, n, k)
        .iter()
        .map(|&v| 10f64.powf(v))
        .collect()
}

/// (T⁻¹AT, T⁻¹B).
fn scale_pair(a: &DMatrix<f64>, b: &DMatrix<f64>, t: &[f64]) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    (
        DMatrix::from_fn(n, n, |i, j| a[(i, j)] * t[j] / t[i]),
        DMatrix::from_fn(n, b.ncols(), |i, j| b[(i, j)] / t[i]),
    )
}

/// A gain F_s of the scaled pair as a gain of the unscaled one: A_s + B_s F_s = T⁻¹(A + B F)T
/// with F = F_s T⁻¹.
fn unscale_gain(f_s: &DMatrix<f64>, t: &[f64]) -> DMatrix<f64> {
    DMatrix::from_fn(f_s.nrows(), f_s.ncols(), |i, j| f_s[(i, j)] / t[j])
}

/// Pole error of A + B F against the request, relative to max(1, |p|), from an eigenvalue
/// computation on the well-scaled A + B F (independent of the solver's `achieved`).
fn independent_error(a: &DMatrix<f64>, b: &DMatrix<f64>, f: &DMatrix<f64>, poles: &[C64]) -> f64 {
    let scale = poles.iter().fold(1.0f64, |m, p| m.max(p.norm()));
    pole_distance(&eigvals(&(a + b * f)).unwrap(), poles) / scale
}

/// Random pairs (seeded; n up to 30 with two or three inputs, up to 6 with one; pole sets from
/// all real to mostly complex) in states scaled by 10^±4: placement on the scaled pair reaches
/// the requested poles to 1e-8 (checked on A + B (F_s T⁻¹)), and with one input the gain is the
/// unscaled one.
#[test]
fn placement_is_invariant_under_state_scaling() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let opts = PlaceOptions::default();
    let (mut worst, mut worst_gain, mut count) = (0.0f64, 0.0f64, 0);
    for n in [2usize, 3, 4, 6, 8, 12, 20, 30] {
        for r in 1..=3usize.min(n) {
            for trial in 0..3 {
                let a = uniform(&mut rng, n, n) * (3.0 / n as f64).sqrt();
                let b = uniform(&mut rng, n, r);
                let poles = poles_in_disk(&mut rng, n, (trial + 1) * n / 8);
                let t = scaling(&mut rng, n, 4.0);
                if r == 1 && n > 6 {
                    continue; // one input and many states: 1e-8 is out of reach even unscaled
                }
                let what = format!("n={n} r={r} trial={trial}");
                let (a_s, b_s) = scale_pair(&a, &b, &t);
                let p = place(&a, &b, &poles, &opts).unwrap_or_else(|e| panic!("{what}: {e}"));
                let ps = place(&a_s, &b_s, &poles, &opts)
                    .unwrap_or_else(|e| panic!("{what} scaled: {e} (unscaled error {:.1e})", p.max_error));
                let f = unscale_gain(&ps.gain, &t);
                let err = independent_error(&a, &b, &f, &poles);
                let err0 = independent_error(&a, &b, &p.gain, &poles);
                assert!(
                    err < 1e-8,
                    "{what}: scaled placement misses by {err:.2e} (unscaled {err0:.2e})"
                );
                assert!(ps.max_error < 1e-8, "{what}: reported error {:.2e}", ps.max_error);
                worst = worst.max(err);
                if r == 1 {
                    let rel = (&f - &p.gain).norm() / p.gain.norm().max(1.0);
                    assert!(rel < 1e-8, "{what}: |F_s T⁻¹ − F| / |F| = {rel:.2e}");
                    worst_gain = worst_gain.max(rel);
                }
                count += 1;
            }
        }
    }
    println!(
        "{count} scaled pairs: largest pole error {worst:.2e}, single-input gain difference \
         {worst_gain:.2e}"
    );
}

/// The "cannot move" decisions on uncontrollable (unobservable) modes are those of the unscaled
/// pair: refused without the hidden modes among the requested poles, with the same mode
/// named; placed with them.
#[test]
fn cannot_move_decisions_are_invariant_under_state_scaling() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let opts = PlaceOptions::default();
    let a22 = DMatrix::from_row_slice(3, 3, &[0.7, 0.3, -0.1, 0.0, 0.2, 0.5, 0.0, -0.5, 0.2]);
    let fixed = [C64::new(0.7, 0.0), C64::new(0.2, 0.5), C64::new(0.2, -0.5)];
    for (n1, r) in [(5, 1), (5, 2), (5, 3), (12, 2), (20, 3)] {
        let (a, b) = with_uncontrollable(&mut rng, n1, a22.clone(), r);
        let n = a.nrows();
        let t = scaling(&mut rng, n, 4.0);
        let (a_s, b_s) = scale_pair(&a, &b, &t);
        let what = format!("n={n} r={r}");
        let mut poles: Vec<C64> = poles_in_disk(&mut rng, n1, n1 / 3).iter().map(|z| z * 0.8).collect();
        poles.extend([C64::new(-0.6, 0.0), C64::new(-0.7, 0.0), C64::new(-0.8, 0.0)]);
        let refused = |res: Result<Placement, Error>, kind: &str| match res {
            Err(Error::CannotMove { kind: k, pole }) if k == kind => {
                assert!(fixed.iter().any(|z| (z - pole).norm() < 1e-9), "{what}: mode {pole}")
            }
            other => panic!("{what}: expected CannotMove ({kind}), got {other:?}"),
        };
        refused(place(&a, &b, &poles, &opts), "uncontrollable");
        refused(place(&a_s, &b_s, &poles, &opts), "uncontrollable");
        refused(
            place_observer(&a_s.transpose(), &b_s.transpose(), &poles, &opts),
            "unobservable",
        );
        poles.truncate(n1);
        poles.extend(fixed);
        let ps = place(&a_s, &b_s, &poles, &opts).unwrap_or_else(|e| panic!("{what} scaled: {e}"));
        let err = independent_error(&a, &b, &unscale_gain(&ps.gain, &t), &poles);
        assert!(err < 1e-8, "{what}: error {err:.2e}");
        // Observer of the dual scaled pair (A_sᵀ, B_sᵀ): A_sᵀ + L B_sᵀ = T(Aᵀ + T⁻¹L Bᵀ)T⁻¹.
        let l = place_observer(&a_s.transpose(), &b_s.transpose(), &poles, &opts)
            .unwrap_or_else(|e| panic!("{what} observer: {e}"));
        let l_unscaled = DMatrix::from_fn(n, r, |i, j| l.gain[(i, j)] / t[i]);
        let err = independent_error(&a.transpose(), &l_unscaled, &b.transpose(), &poles);
        assert!(err < 1e-8, "{what}: observer error {err:.2e}");
    }
}

/// Regression: a controllable mode of a plant scaled by logspace(−3, 3) was declared
/// uncontrollable ("cannot move"); it is placed, to 1e-8.
#[test]
fn controllable_mode_of_a_scaled_plant_is_placed() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let opts = PlaceOptions::default();
    let t: Vec<f64> = (0..6).map(|i| 10f64.powf(-3.0 + 1.2 * i as f64)).collect();
    for r in [1, 2] {
        for trial in 0..6 {
            let a = uniform(&mut rng, 6, 6);
            let b = uniform(&mut rng, 6, r);
            let poles = poles_in_disk(&mut rng, 6, 2);
            let (a_s, b_s) = scale_pair(&a, &b, &t);
            let what = format!("r={r} trial={trial}");
            let p = place(&a_s, &b_s, &poles, &opts).unwrap_or_else(|e| panic!("{what}: {e}"));
            let err = independent_error(&a, &b, &unscale_gain(&p.gain, &t), &poles);
            assert!(err < 1e-8, "{what}: error {err:.2e}");
        }
    }
}
