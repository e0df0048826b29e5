//! The open-loop methods (`Method::Moesp`, `Method::Cva`) against the dense numpy reference
//! `tests/fixtures/open_loop.json` (written by `tests/fixtures/gen_open_loop.py`, whose
//! docstring states the algorithm it implements and the peers' runs), and on the measured
//! DaISy records of `examples/measured`: stable models at orders 1–8 and held-out simulation
//! fits within a margin of the peer packages' (nfoursid 1.0.2, SIPPY 1.0.1) fits stored in
//! the fixture. Part of the `ident` test binary (tests/ident/main.rs).

use nalgebra::DMatrix;
use serde_json::Value;
use std::sync::OnceLock;
use washout_core::C64;
use washout_ident::compare::{compare, CompareOptions};
use washout_ident::subspace::{identify, Identified, Method, Options};
use washout_ident::IoData;

fn fixture() -> &'static Value {
    static DOC: OnceLock<Value> = OnceLock::new();
    DOC.get_or_init(|| {
        serde_json::from_str(include_str!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/open_loop.json"
        )))
        .expect("fixture is valid JSON")
    })
}

fn rows(v: &Value) -> DMatrix<f64> {
    let r: Vec<Vec<f64>> = serde_json::from_value(v.clone()).unwrap();
    let ncols = r.first().map_or(0, |x| x.len());
    DMatrix::from_fn(r.len(), ncols, |i, j| r[i][j])
}

fn method_of(key: &str) -> (Method, bool) {
    let m = if key.starts_with("cva") {
        Method::Cva
    } else {
        Method::Moesp
    };
    (m, key.ends_with("+D"))
}

fn fixed(method: Method, feedthrough: bool, order: usize, past: usize, future: usize) -> Options {
    Options {
        method,
        order: Some(order),
        past: Some(past),
        future: Some(future),
        feedthrough,
        ..Default::default()
    }
}

/// The quantities compared, which do not depend on the state basis.
const PARTS: [&str; 5] = [
    "poles",
    "D, C A^k B",
    "C A^k K",
    "innovation covariance",
    "canonical correlations",
];

/// Largest relative error (scale max(|want|, 1)) of `id` against a reference model of the
/// fixture, per part of [`PARTS`]: poles (largest matched distance), D and C A^k B, C A^k K
/// (k < 10), the innovation covariance, the leading canonical correlations. With the worst
/// entry of each, in words.
fn errors(id: &Identified, want: &Value) -> Vec<(f64, String)> {
    let mut worst = vec![(0.0f64, String::new()); PARTS.len()];
    let mut check = |part: usize, what: String, got: f64, w: f64| {
        let e = (got - w).abs() / w.abs().max(1.0);
        if e > worst[part].0 || e.is_nan() {
            worst[part] = (e, format!("{what}: {got} vs numpy {w}"));
        }
    };
    let poles: Vec<C64> = want["poles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|z| C64::new(z[0].as_f64().unwrap(), z[1].as_f64().unwrap()))
        .collect();
    let d = washout_core::linalg::pole_distance(&id.model.poles().unwrap(), &poles);
    check(0, "largest matched distance".into(), d, 0.0);
    let (a, b, c) = (id.model.a(), id.model.b(), id.model.c());
    let markov = want["markov"].as_array().unwrap();
    let kmarkov = want["kmarkov"].as_array().unwrap();
    let mut entries = |part: usize, name: &str, got: &DMatrix<f64>, want: &Value| {
        let w = rows(want);
        assert_eq!(got.shape(), w.shape(), "{name}: shape");
        for i in 0..w.nrows() {
            for j in 0..w.ncols() {
                check(part, format!("{name} [{i},{j}]"), got[(i, j)], w[(i, j)]);
            }
        }
    };
    entries(1, "D", id.model.d(), &markov[0]);
    let mut ca = c.clone();
    for k in 0..kmarkov.len() {
        entries(1, &format!("C A^{k} B"), &(&ca * b), &markov[k + 1]);
        entries(2, &format!("C A^{k} K"), &(&ca * &id.k), &kmarkov[k]);
        ca = &ca * a;
    }
    entries(3, "noise covariance", &id.noise_cov, &want["noise_cov"]);
    let ccw: Vec<f64> = serde_json::from_value(want["canonical_correlations"].clone()).unwrap();
    for (i, w) in ccw.iter().enumerate().take(id.canonical_correlations.len()) {
        // The reference's are not clipped to 1.
        check(
            4,
            format!("canonical correlation {i}"),
            id.canonical_correlations[i],
            w.min(1.0),
        );
    }
    worst
}

/// Asserts `errors` within `tol` per part; prints them.
fn assert_close(tag: &str, errs: &[(f64, String)], tol: &[f64; 5]) {
    for ((part, (e, what)), t) in PARTS.iter().zip(errs).zip(tol) {
        eprintln!("{tag}: {part}: worst relative error {e:.1e} ({what})");
        assert!(*e <= *t, "{tag}: {part}: {what} (relative error {e:.2e} > {t:.0e})");
    }
}

/// Simulated open-loop MIMO record (2 outputs, 2 inputs, order 4, N = 2000), both methods,
/// with and without D: the factor-based computation agrees with the dense numpy one to
/// 1e-12 in every part (observed ≤ 3e-15; the quantities are O(1)). The reference's subspace
/// agrees with nfoursid's and SIPPY's to 1e-6 rad (checked by the script, stored in the
/// fixture).
#[test]
fn open_loop_methods_match_the_numpy_reference_on_a_simulated_record() {
    let sim = &fixture()["simulated"];
    let data = IoData::new(rows(&sim["u"]), rows(&sim["y"]), 1.0).unwrap();
    let (n, p, f) = (4, 10, 6);
    assert_eq!(
        (sim["order"].as_u64(), sim["past"].as_u64(), sim["future"].as_u64()),
        (Some(n as u64), Some(p as u64), Some(f as u64))
    );
    let angles = sim["subspace_angles_to_peers"].as_object().unwrap();
    assert!(angles.values().all(|v| v.as_f64().unwrap() < 1e-6), "{angles:?}");
    for (key, want) in sim["models"].as_object().unwrap() {
        let (method, feed) = method_of(key);
        let id = identify(std::slice::from_ref(&data), &fixed(method, feed, n, p, f)).unwrap();
        assert_close(&format!("simulated {key}"), &errors(&id, want), &[1e-12; 5]);
        assert!(id.predictor_stable, "simulated {key}: A - KC unstable");
    }
}

/// The robot-arm estimation record at order 6, p = f = 20. The record is ill conditioned: its
/// input is a periodic sine sweep (the past inputs nearly determine the future ones) and the
/// leading canonical correlations are 1 − 1e-8 (R_z has condition number 1.3e7), so two
/// correct computations (the streamed factor here, numpy's QR and SVD of the 643-row data
/// there) agree to 1e-8–1e-7 in the poles and Markov parameters and less in what goes
/// through the state sequence X̂ = Γ⁺ L p (the regression L on an ill-conditioned past):
/// C A^k K and the innovation covariance. SIPPY, which forms Z Zᵀ, is 1e-3 rad off in the CVA
/// subspace (stored in the fixture); its MOESP subspace and nfoursid's agree with the
/// reference's to 1e-6 rad.
#[test]
fn open_loop_methods_match_the_numpy_reference_on_the_robot_arm() {
    let arm = &fixture()["robot_arm"];
    let (est, _) = crate::common::bench_split("robot_arm.csv");
    assert_eq!(est[0].len() as u64, arm["samples"].as_u64().unwrap());
    for (key, want) in arm["models"].as_object().unwrap() {
        let (method, feed) = method_of(key);
        let id = identify(&est, &fixed(method, feed, 6, 20, 20)).unwrap();
        // Per part of PARTS; observed (MOESP / CVA): poles 5e-8 / 4e-7, D and C A^k B 7e-9 /
        // 2e-8, C A^k K 3e-6 / 2e-5, innovation covariance 2e-7 / 5e-6, correlations 7e-8.
        let tol = if method == Method::Moesp {
            [1e-6, 1e-7, 1e-4, 1e-5, 1e-6]
        } else {
            [1e-5, 1e-6, 1e-3, 1e-4, 1e-6]
        };
        assert_close(&format!("robot arm {key}"), &errors(&id, want), &tol);
    }
}

const RECORDS: [&str; 3] = ["exchanger", "robot_arm", "heating_system"];
const VARIANTS: [(&str, Method, bool); 4] = [
    ("cva", Method::Cva, false),
    ("cva+D", Method::Cva, true),
    ("moesp", Method::Moesp, false),
    ("moesp+D", Method::Moesp, true),
];

/// One identification with the default horizons (automatic past) on an estimation part.
struct Run {
    record: &'static str,
    variant: &'static str,
    order: usize,
    id: Identified,
    /// Held-out simulation fit (None: unstable model).
    fit: Option<f64>,
}

/// Orders 1–8 × the four variants × the three records, computed once for the tests below.
fn runs() -> &'static [Run] {
    static RUNS: OnceLock<Vec<Run>> = OnceLock::new();
    RUNS.get_or_init(|| {
        let mut out = Vec::new();
        for record in RECORDS {
            let (est, val) = crate::common::bench_split(&format!("{record}.csv"));
            for (variant, method, feedthrough) in VARIANTS {
                for order in 1..=8 {
                    let opts = Options {
                        method,
                        order: Some(order),
                        feedthrough,
                        ..Default::default()
                    };
                    let id = identify(&est, &opts).unwrap_or_else(|e| panic!("{record} {variant} order {order}: {e}"));
                    let fit = compare(&id.model, None, &val, &CompareOptions::default())
                        .unwrap()
                        .simulation_fit[0];
                    out.push(Run {
                        record,
                        variant,
                        order,
                        id,
                        fit,
                    });
                }
            }
        }
        out
    })
}

/// The largest share of one mode in the input-output response: for A = V Λ V⁻¹, the mode i
/// contributes |C vᵢ| |wᵢᵀ B| (wᵢᵀ the rows of V⁻¹); returns (|λ|, share relative to the largest
/// mode's) for every mode with |λ| ≥ 1.
fn unstable_modes(id: &Identified) -> Vec<(f64, f64)> {
    let a = id.model.a();
    let eig = washout_core::linalg::eigvals(a).unwrap();
    let n = a.nrows();
    let ac = washout_core::linalg::to_complex(a);
    let bc = washout_core::linalg::to_complex(id.model.b());
    let cc = washout_core::linalg::to_complex(id.model.c());
    // Right and left eigenvectors from the null spaces of A − λI (distinct eigenvalues).
    let mut gains = Vec::new();
    for &lam in eig.iter() {
        let shifted = &ac - DMatrix::<C64>::identity(n, n) * lam;
        let svd = shifted.clone().svd(true, true);
        let j = (0..n)
            .min_by(|&x, &y| svd.singular_values[x].total_cmp(&svd.singular_values[y]))
            .unwrap();
        let v = svd.v_t.as_ref().unwrap().row(j).adjoint();
        let w = svd.u.as_ref().unwrap().column(j).adjoint();
        let scale = (&w * &v)[(0, 0)].norm();
        gains.push(((&cc * &v).norm() * (&w * &bc).norm() / scale, lam.norm()));
    }
    let top = gains.iter().map(|g| g.0).fold(0.0, f64::max);
    gains
        .iter()
        .filter(|g| g.1 >= 1.0)
        .map(|&(g, rho)| (rho, g / top))
        .collect()
}

/// CVA: ρ(A) < 1 at every order 1–8 on the three records, with and without D. PO-MOESP the
/// same, except on the heat exchanger, whose data carry a drift: PO-MOESP's past-output
/// instruments identify it as a disturbance mode at |z| ≈ 1 that the input does not drive
/// (seen: |z| = 1.0001 and 1.001 at orders 6 and 8, input-output share < 1e-3 of the largest
/// mode's). Such a mode is allowed there only: |z| < 1.01 and share < 1e-2, at most 4 of the
/// 16 exchanger models. A − KC is stable everywhere (the Kalman gain of the Riccati equation).
#[test]
fn open_loop_models_are_stable_on_the_measured_records() {
    let mut drift = 0;
    for run in runs() {
        let tag = format!("{} {} order {}", run.record, run.variant, run.order);
        assert!(run.id.predictor_stable, "{tag}: A - KC is unstable");
        let modes = unstable_modes(&run.id);
        if modes.is_empty() {
            continue;
        }
        let moesp = run.variant.starts_with("moesp");
        assert!(
            moesp && run.record == "exchanger",
            "{tag}: unstable modes (|z|, share) {modes:?}"
        );
        assert!(
            modes.len() == 1 && modes[0].0 < 1.01 && modes[0].1 < 1e-2,
            "{tag}: not a drift mode: (|z|, input-output share) {modes:?}"
        );
        drift += 1;
    }
    assert!(drift <= 4, "{drift} exchanger MOESP models with a drift mode");
}

/// Held-out simulation fits at orders 2–8 against the peers' fits in the fixture: each method
/// against its namesakes — CVA against SIPPY CVA (D = 0 and +D), MOESP against SIPPY MOESP
/// (D = 0) and the better of SIPPY MOESP +D and nfoursid (PO-MOESP, always with D). Ours must
/// be within 2.5 points of the peer wherever both are stable (observed: at worst 2.1 points
/// below, PO-MOESP +D on the heating system at order 5; mostly above, by up to 80 points on
/// the robot arm where the peers' state regression fails); when the peer is unstable ours
/// must be stable. Also CVA with D within 2.5 points of the best of all peers' fits with D.
#[test]
fn open_loop_fits_are_within_a_margin_of_the_peers() {
    let peers = &fixture()["peer_fits"];
    let orders: Vec<usize> = serde_json::from_value(peers["orders"].clone()).unwrap();
    let fit_of = |record: &str, key: &str, order: usize| -> Option<f64> {
        let i = orders.iter().position(|&o| o == order).unwrap();
        peers["records"][record][key][i].as_f64()
    };
    let best = |record: &str, keys: &[&str], order: usize| -> Option<f64> {
        keys.iter().filter_map(|k| fit_of(record, k, order)).reduce(f64::max)
    };
    const MARGIN: f64 = 2.5;
    let mut worst: (f64, String) = (f64::INFINITY, String::new());
    for run in runs().iter().filter(|r| r.order >= 2) {
        let namesakes: &[&str] = match run.variant {
            "cva" => &["SIPPY CVA"],
            "cva+D" => &["SIPPY CVA +D"],
            "moesp" => &["SIPPY MOESP"],
            _ => &["SIPPY MOESP +D", "nfoursid"],
        };
        let tag = format!("{} {} order {}", run.record, run.variant, run.order);
        let peer = best(run.record, namesakes, run.order);
        let mut cmp = |peer: Option<f64>, against: &str| match (run.fit, peer) {
            (Some(ours), Some(theirs)) => {
                if ours - theirs < worst.0 {
                    worst = (ours - theirs, format!("{tag} vs {against}"));
                }
                assert!(
                    ours >= theirs - MARGIN,
                    "{tag}: held-out fit {ours:.1} % < {against} {theirs:.1} % - {MARGIN}"
                );
            }
            (None, None) => panic!("{tag}: unstable, and so is {against}"),
            (Some(_), None) => {}
            // Ours unstable: the drift modes allowed by the stability test.
            (None, Some(_)) => assert!(
                run.variant.starts_with("moesp") && run.record == "exchanger",
                "{tag}: unstable"
            ),
        };
        cmp(peer, &namesakes.join("/"));
        if run.variant == "cva+D" {
            let all = [
                "nfoursid",
                "SIPPY N4SID +D",
                "SIPPY MOESP +D",
                "SIPPY CVA +D",
                "SIPPY PARSIM-K +D",
            ];
            cmp(best(run.record, &all, run.order), "the best peer with D");
        }
    }
    eprintln!("closest to the peers: {:.2} points ({})", worst.0, worst.1);
}
