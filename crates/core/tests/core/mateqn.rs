//! Riccati / Lyapunov solutions against scipy and python-control
//! (`tests/fixtures/mateqn.json`, written by `tests/fixtures/gen_mateqn.py`; the conventions of
//! the stored results are in that script's docstring).

use nalgebra::DMatrix;
use serde_json::Value;
use washout_core::mateqn::{care, dare, dkalman, dlqr, dlyap, kalman, lqr, lyap};

const TOL: f64 = 1e-8;

fn fixture() -> Vec<Value> {
    let text = include_str!("../fixtures/mateqn.json");
    let doc: Value = serde_json::from_str(text).expect("fixture is valid JSON");
    doc["cases"].as_array().expect("cases").clone()
}

/// Matrix from an array of rows (`None` for JSON null).
fn mat(v: &Value) -> Option<DMatrix<f64>> {
    let rows = v.as_array()?;
    let cols = rows.first().map_or(0, |r| r.as_array().expect("row").len());
    let data: Vec<f64> = rows
        .iter()
        .flat_map(|r| r.as_array().expect("row").iter().map(|x| x.as_f64().expect("number")))
        .collect();
    Some(DMatrix::from_row_slice(rows.len(), cols, &data))
}

fn get(case: &Value, key: &str) -> DMatrix<f64> {
    mat(&case[key]).unwrap_or_else(|| panic!("{}: missing {key}", case["name"]))
}

fn rel(ours: &DMatrix<f64>, theirs: &DMatrix<f64>) -> f64 {
    assert_eq!(ours.shape(), theirs.shape());
    (ours - theirs).norm() / theirs.norm().max(f64::MIN_POSITIVE)
}

/// Runs every case, checks each quantity to `TOL`, and returns the largest relative error.
#[test]
fn matches_scipy_and_python_control() {
    let cases = fixture();
    assert!(cases.len() >= 10, "fixture has {} cases", cases.len());
    let mut worst = (0.0f64, String::new());
    for case in &cases {
        let name = case["name"].as_str().expect("name");
        let discrete = !case["dt"].is_null();
        let (a, b, c, q, r) = (
            get(case, "a"),
            get(case, "b"),
            get(case, "c"),
            get(case, "q"),
            get(case, "r"),
        );
        let (s, nn) = (mat(&case["s"]), mat(&case["nn"]));
        let (qn, rn) = (get(case, "qn"), get(case, "rn"));

        let (lyap_a, lyap_q) = (get(case, "lyap_a"), get(case, "lyap_q"));
        let x_lyap = if discrete {
            dlyap(&lyap_a, &lyap_q)
        } else {
            lyap(&lyap_a, &lyap_q)
        }
        .unwrap();
        let ric = if discrete {
            dare(&a, &b, &q, &r, s.as_ref())
        } else {
            care(&a, &b, &q, &r, s.as_ref())
        }
        .unwrap();
        let reg = if discrete {
            dlqr(&a, &b, &q, &r, s.as_ref())
        } else {
            lqr(&a, &b, &q, &r, s.as_ref())
        }
        .unwrap();
        let est = if discrete {
            dkalman(&a, &c, &qn, &rn, nn.as_ref())
        } else {
            kalman(&a, &c, &qn, &rn, nn.as_ref())
        }
        .unwrap();
        assert!(
            ric.stabilizing && reg.riccati.stabilizing && est.riccati.stabilizing,
            "{name}"
        );
        assert!(ric.residual_norm < 1e-13, "{name}: residual {:e}", ric.residual_norm);

        let checks = [
            ("lyap_x", x_lyap, get(case, "lyap_x")),
            ("riccati_x", ric.x.clone(), get(case, "riccati_x")),
            ("riccati_k", ric.gain.clone(), get(case, "riccati_k")),
            ("lqr_k (F = -K)", -&reg.f, get(case, "lqr_k")),
            ("kalman_l (ours = -L)", -&est.l, get(case, "kalman_l")),
            ("kalman_p", est.p.clone(), get(case, "kalman_p")),
        ];
        for (what, ours, theirs) in checks {
            let e = rel(&ours, &theirs);
            eprintln!("{name:>20} {what:<22} rel err {e:.2e}");
            assert!(e < TOL, "{name}: {what} differs from the reference by {e:e}");
            if e > worst.0 {
                worst = (e, format!("{name} {what}"));
            }
        }
    }
    eprintln!("largest relative difference {:.2e} ({})", worst.0, worst.1);
}

/// The pendulum's DLQR (Q = diag(1,1,10,1), R = 1, ZOH at 20 ms) in our sign convention:
/// A + B F is stable and F matches python-control's −K.
#[test]
fn pendulum_dlqr_sign_convention() {
    let cases = fixture();
    let case = cases
        .iter()
        .find(|c| c["name"] == "pendulum_zoh_20ms")
        .expect("pendulum case");
    let (a, b) = (get(case, "a"), get(case, "b"));
    let reg = dlqr(&a, &b, &get(case, "q"), &get(case, "r"), None).unwrap();
    let acl = &a + &b * &reg.f;
    let rho = washout_core::linalg::eigvals(&acl)
        .unwrap()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max);
    assert!(rho < 1.0, "spectral radius {rho}");
    assert!(rel(&reg.f, &-get(case, "lqr_k")) < TOL);
    assert!(reg.riccati.closed_loop_poles.iter().all(|z| z.norm() < 1.0));
}

/// The hard cases of `tests/fixtures/riccati_hard.json` (written by `gen_riccati_hard.py`, the
/// generator of `bench/numerics_vs_scipy.py` with n ≤ 8).
fn hard_cases() -> Vec<Value> {
    let doc: Value = serde_json::from_str(include_str!("../fixtures/riccati_hard.json")).expect("valid JSON");
    doc["cases"].as_array().expect("cases").clone()
}

/// Relative textbook residual of the Riccati equation (no cross term) at X, recomputed here.
fn textbook_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
    discrete: bool,
) -> f64 {
    let (res, scale) = if discrete {
        let atxa = a.transpose() * x * a;
        let m = a.transpose() * x * b;
        let term = &m
            * (r + b.transpose() * x * b)
                .lu()
                .solve(&m.transpose())
                .expect("R + BᵀXB invertible");
        let scale = atxa.norm() + x.norm() + term.norm() + q.norm();
        (atxa - x - &term + q, scale)
    } else {
        let xa = x * a;
        let term = x * b * r.clone().lu().solve(&(b.transpose() * x)).expect("R invertible");
        let scale = 2.0 * xa.norm() + term.norm() + q.norm();
        (xa.transpose() + &xa - &term + q, scale)
    };
    let res = (&res + res.transpose()) * 0.5;
    res.norm() / scale
}

/// The residual of X after a symmetric relative perturbation of one unit roundoff per entry
/// (signs from a fixed pattern): what storing X in double precision alone costs. With cheap
/// control (R = 1e-12) R⁻¹ amplifies it far above 1e-12.
fn rounding_floor(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
    discrete: bool,
) -> f64 {
    let n = x.nrows();
    let xp = DMatrix::from_fn(n, n, |i, j| {
        let sign = if (i * 7 + j * 7 + (i * j) % 3) % 2 == 0 {
            1.0
        } else {
            -1.0
        };
        x[(i, j)] * (1.0 + sign * f64::EPSILON)
    });
    textbook_residual(a, b, q, r, &xp, discrete)
}

/// Problem data in the LQR form of the case (Kalman: the dual, Aᵀ and Cᵀ), and our X and gain
/// K (A − B K stable) in that form, or our refusal message.
#[allow(clippy::type_complexity)]
fn solve_hard(case: &Value) -> ([DMatrix<f64>; 4], Result<(DMatrix<f64>, DMatrix<f64>), String>) {
    let discrete = case["domain"] == "d";
    let a = get(case, "a");
    if case["kind"] == "lqr" {
        let (b, q, r) = (get(case, "b"), get(case, "q"), get(case, "r"));
        let res = if discrete {
            dlqr(&a, &b, &q, &r, None)
        } else {
            lqr(&a, &b, &q, &r, None)
        };
        let out = res.map(|d| (d.riccati.x, -d.f)).map_err(|e| e.to_string());
        ([a, b, q, r], out)
    } else {
        let (c, qn, rn) = (get(case, "c"), get(case, "qn"), get(case, "rn"));
        let res = if discrete {
            dkalman(&a, &c, &qn, &rn, None)
        } else {
            kalman(&a, &c, &qn, &rn, None)
        };
        let out = res.map(|k| (k.p, -k.l.transpose())).map_err(|e| e.to_string());
        ([a.transpose(), c.transpose(), qn, rn], out)
    }
}

/// Scaled (10^±4), cheap-control / low-noise, lightly damped and near-boundary-uncontrollable
/// plants: the gains equal scipy's to 1e-8 where scipy's own residual shows it is a reference,
/// and our X satisfies the Riccati equation, recomputed here, to 1e-12 — or, where rounding X to
/// double precision alone costs more than that (cheap continuous control, X ~ 1e8), to within 10×
/// of that floor.
#[test]
fn hard_classes_match_scipy() {
    let cases = hard_cases();
    let solvable: Vec<&Value> = cases.iter().filter(|c| c["expect"] == "solvable").collect();
    assert!(solvable.len() >= 20, "{} solvable cases", solvable.len());
    let (mut worst_gain, mut worst_res, mut compared) = (0.0f64, 0.0f64, 0);
    for case in solvable {
        let id = case["id"].as_str().expect("id");
        let discrete = case["domain"] == "d";
        let ([a, b, q, r], ours) = solve_hard(case);
        let (x, k) = ours.unwrap_or_else(|e| panic!("{id}: refused: {e}"));
        let res = textbook_residual(&a, &b, &q, &r, &x, discrete);
        eprintln!("{id:<28} residual {res:.1e}, reference {}", case["reference"]);
        let floor = rounding_floor(&a, &b, &q, &r, &x, discrete);
        assert!(
            res <= 1e-12 || res <= 10.0 * floor,
            "{id}: recomputed residual {res:e} (rounding floor {floor:e})"
        );
        let cl = washout_core::linalg::eigvals(&(&a - &b * &k)).expect("eigenvalues");
        assert!(
            cl.iter().all(|z| if discrete { z.norm() < 1.0 } else { z.re < 0.0 }),
            "{id}: closed loop not stable"
        );
        worst_res = worst_res.max(res);
        if case["reference"] == true {
            let e = rel(&k, &get(case, "k"));
            assert!(e <= 1e-8, "{id}: gain differs from scipy's by {e:e}");
            worst_gain = worst_gain.max(e);
            compared += 1;
        }
    }
    assert!(compared >= 16, "only {compared} cases with a scipy reference");
    eprintln!("worst gain error vs scipy {worst_gain:.1e} ({compared} cases), worst residual {worst_res:.1e}");
}

/// No stabilizing solution: an unweighted uncontrollable mode on the boundary (z = ±1; s = 0,
/// ±i), a controllable but unweighted one, and an unstable uncontrollable (Kalman: undetectable)
/// mode. Each is refused, and the message names the boundary and the mode or says that the
/// stable subspace is not a graph.
#[test]
fn hard_refusals_name_the_mode() {
    let cases = hard_cases();
    let refused: Vec<&Value> = cases.iter().filter(|c| c["expect"] == "refused").collect();
    assert!(refused.len() >= 20);
    for case in refused {
        let id = case["id"].as_str().expect("id");
        let discrete = case["domain"] == "d";
        let (_, ours) = solve_hard(case);
        let msg = match ours {
            Ok(_) => panic!("{id} ({}): accepted", case["variant"]),
            Err(m) => m,
        };
        assert!(msg.starts_with("no stabilizing solution"), "{id}: {msg}");
        if case["why"] == "graph" {
            assert!(msg.contains("not a graph") && msg.contains("U11"), "{id}: {msg}");
        } else {
            let boundary = if discrete {
                "on the unit circle"
            } else {
                "on the imaginary axis"
            };
            assert!(msg.contains(boundary), "{id}: {msg}");
            // The eigenvalue named in the message: z = ±1, s = 0 or ±i (6 decimals).
            let mode = case["mode"].as_f64().expect("mode");
            let named = if discrete {
                format!("{mode:.6}")
            } else if mode == 0.0 {
                "0.000000".to_string()
            } else {
                "1.000000i".to_string()
            };
            assert!(msg.contains(&named), "{id}: {msg} does not name {named}");
        }
        eprintln!("{id}: {msg}");
    }
}
