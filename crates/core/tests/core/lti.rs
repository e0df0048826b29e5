//! `lti.rs` against independent references (`tests/fixtures/lti.json`, written by
//! `tests/fixtures/gen_lti.py` from numpy, scipy and python-control; what each section holds is
//! in that script's docstring). Run with `--nocapture` to see the largest differences.
//!
//! Tolerances: relative 1e-10 where the computation is exact in exact arithmetic and well
//! conditioned (c2d, d2c, frequency responses, interconnections, LFT, DC gains, simple poles).
//! Looser ones are explained where they are used.

mod format;
use crate::common;
use crate::common::{json_cvec as cvec, json_matrix as mat, pole_set_distance, spread_exponents};

use nalgebra::DMatrix;
use serde_json::Value;
use std::cell::RefCell;
use std::collections::BTreeMap;
use washout_core::lti::Discretization;
use washout_core::{Domain, StateSpace, C64};

const TOL: f64 = 1e-10;

fn doc() -> Value {
    serde_json::from_str(include_str!("../fixtures/lti.json")).expect("fixture is valid JSON")
}

/// A named interconnection to evaluate.
type Op<'a> = (&'static str, Box<dyn Fn() -> StateSpace + 'a>);

thread_local! {
    static WORST: RefCell<BTreeMap<String, f64>> = const { RefCell::new(BTreeMap::new()) };
}

/// Records a difference under `what`, asserts it is below `tol`.
fn record(what: &str, case: &str, e: f64, tol: f64) {
    assert!(
        e.is_finite() && e <= tol,
        "{case}: {what} differs by {e:e} (tolerance {tol:e})"
    );
    WORST.with(|w| {
        let mut w = w.borrow_mut();
        let v = w.entry(what.to_string()).or_insert(0.0);
        *v = v.max(e);
    });
}

fn report(test: &str) {
    WORST.with(|w| {
        for (k, v) in w.borrow().iter() {
            eprintln!("[{test}] largest {k:<40} {v:.2e}");
        }
    });
}

/// A complex matrix {"re": rows, "im": rows}.
fn cmat(v: &Value) -> DMatrix<C64> {
    let (re, im) = (mat(&v["re"]), mat(&v["im"]));
    DMatrix::from_fn(re.nrows(), re.ncols(), |i, j| C64::new(re[(i, j)], im[(i, j)]))
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn sys(v: &Value) -> StateSpace {
    let dom = match v["dt"].as_f64() {
        Some(dt) => Domain::Discrete(dt),
        None => Domain::Continuous,
    };
    let d = mat(&v["d"]);
    if v["a"].as_array().expect("a").is_empty() {
        return StateSpace::gain(d, dom).unwrap();
    }
    StateSpace::new(mat(&v["a"]), mat(&v["b"]), mat(&v["c"]), d, dom).unwrap()
}

fn rel(x: &DMatrix<f64>, y: &DMatrix<f64>) -> f64 {
    assert_eq!(x.shape(), y.shape());
    (x - y).norm() / y.norm().max(f64::MIN_POSITIVE)
}

fn crel(x: &DMatrix<C64>, y: &DMatrix<C64>) -> f64 {
    assert_eq!(x.shape(), y.shape());
    (x - y).norm() / y.norm().max(f64::MIN_POSITIVE)
}

fn compare_sys(what: &str, case: &str, ours: &StateSpace, theirs: &StateSpace, tol: f64) {
    assert_eq!(ours.domain().dt(), theirs.domain().dt(), "{case}: {what} domain");
    let e = rel(ours.a(), theirs.a())
        .max(rel(ours.b(), theirs.b()))
        .max(rel(ours.c(), theirs.c()))
        .max(rel(ours.d(), theirs.d()));
    record(what, case, e, tol);
}

fn compare_freq(what: &str, case: &str, s: &StateSpace, omega: &[f64], freq: &Value, tol: f64) {
    let freq = freq.as_array().expect("freq list");
    assert_eq!(freq.len(), omega.len());
    for (w, g) in omega.iter().zip(freq) {
        let ours = s.freqresp(*w).unwrap();
        record(what, &format!("{case} at w = {w}"), crel(&ours, &cmat(g)), tol);
    }
}

/// docs/plant.md: the linearized inclined-rail pendulum, θ/F = −5.8949/(s² − 17.105), its
/// ZOH poles 1.08623, 0.92061, 1, 1 at 20 ms and scipy's ZOH/Tustin matrices.
#[test]
fn pendulum_linearization_and_discretization() {
    let p = &doc()["pendulum"];
    let g = sys(p);
    let h = p["h"].as_f64().unwrap();
    let (nb, da) = (p["tf_num_b"].as_f64().unwrap(), p["tf_den_a"].as_f64().unwrap());
    // The figures quoted in docs/plant.md (rounded there to 5 significant digits).
    assert!((nb + 5.8949).abs() < 1e-4 && (da - 17.105).abs() < 1e-3, "{nb} {da}");
    // θ/F of the 4-state model is exactly nb/(s² − da): compare G(jω) with the formula.
    compare_freq(
        "pendulum G(jw) vs b/(s^2-a)",
        "pendulum",
        &g,
        &floats(&p["omega"]),
        &p["freq"],
        TOL,
    );
    let poles = g.poles().unwrap();
    let r = da.sqrt();
    // Double pole at 0 (x, ẋ chain: a Jordan block), so its eigenvalues are only sqrt(eps)
    // accurate in general; here the block is exactly triangular and they come out exact, but
    // allow 1e-7 for the defective pair.
    let expect = [
        C64::new(-r, 0.0),
        C64::new(0.0, 0.0),
        C64::new(0.0, 0.0),
        C64::new(r, 0.0),
    ];
    record(
        "pendulum continuous poles (defective pair)",
        "pendulum",
        pole_set_distance(&poles, &expect),
        1e-7,
    );

    for (key, method) in [("zoh", Discretization::Zoh), ("tustin", Discretization::Tustin)] {
        let gd = g.c2d(h, method).unwrap();
        compare_sys(
            &format!("pendulum c2d {key} vs scipy"),
            "pendulum",
            &gd,
            &sys(&p[key]),
            TOL,
        );
        // Poles: the double pole at z = 1 is again a Jordan block (see above).
        let e = pole_set_distance(&gd.poles().unwrap(), &cvec(&p[&format!("{key}_poles")]));
        record(&format!("pendulum {key} poles vs numpy"), "pendulum", e, 1e-7);
        // Round trip back to continuous time.
        let back = gd.d2c(method).unwrap();
        compare_sys(&format!("pendulum d2c(c2d) {key}"), "pendulum", &back, &g, TOL);
    }
    // The numbers of docs/plant.md (5 decimals).
    let zp = g.c2d(h, Discretization::Zoh).unwrap().poles().unwrap();
    let quoted = [
        C64::new(0.92061, 0.0),
        C64::new(1.0, 0.0),
        C64::new(1.0, 0.0),
        C64::new(1.08623, 0.0),
    ];
    assert!(pole_set_distance(&zp, &quoted) < 5e-6, "ZOH poles {zp:?}");
    // ZOH poles of the unstable pair are exactly e^{±√a h}.
    let exact = [C64::new((-r * h).exp(), 0.0), C64::new((r * h).exp(), 0.0)];
    let real_pair: Vec<C64> = zp.iter().copied().filter(|z| (z.re - 1.0).abs() > 1e-3).collect();
    record(
        "pendulum ZOH poles vs e^{+-sqrt(a) h}",
        "pendulum",
        pole_set_distance(&real_pair, &exact),
        1e-13,
    );
    // P(1) of the minimal (θ) part: cos α / ((M+m) g) = 0.3446 rad/N.
    let gd = g.c2d(h, Discretization::Zoh).unwrap();
    let sub = |m: &DMatrix<f64>, r0: usize, c0: usize, nr: usize, nc: usize| m.view((r0, c0), (nr, nc)).into_owned();
    let gmin = StateSpace::discrete(
        sub(gd.a(), 2, 2, 2, 2),
        sub(gd.b(), 2, 0, 2, 1),
        sub(gd.c(), 0, 2, 1, 2),
        gd.d().clone(),
        h,
    )
    .unwrap();
    let p1 = gmin.dc_gain().unwrap()[(0, 0)];
    let p1_ref = p["dc_gain_discrete_minimal"].as_f64().unwrap();
    record(
        "pendulum P(1) of the minimal model",
        "pendulum",
        ((p1 - p1_ref) / p1_ref).abs(),
        TOL,
    );
    assert!((p1 - 0.3446).abs() < 1e-4);
    // x and ẋ are unobservable from θ: two modes at s = 0.
    let unobs = g.unobservable_modes().unwrap();
    assert_eq!(unobs.len(), 2, "{unobs:?}");
    assert!(unobs.iter().all(|z| z.norm() < 1e-7), "{unobs:?}");
    assert!(g.uncontrollable_modes().unwrap().is_empty());
    report("pendulum");
}

/// c2d by ZOH and Tustin against scipy's cont2discrete, and d2c(c2d(G)) = G.
#[test]
fn c2d_matches_scipy_and_round_trips() {
    let doc = doc();
    let cases = doc["c2d"].as_array().unwrap();
    assert!(cases.len() >= 3);
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let g = sys(&case["sys"]);
        assert!(g.d().norm() > 0.1, "{name}: the cases have D != 0");
        let h = case["h"].as_f64().unwrap();
        for (key, method) in [("zoh", Discretization::Zoh), ("tustin", Discretization::Tustin)] {
            let gd = g.c2d(h, method).unwrap();
            compare_sys(&format!("c2d {key} vs scipy"), name, &gd, &sys(&case[key]), TOL);
            let back = gd.d2c(method).unwrap();
            compare_sys(&format!("d2c(c2d(G)) {key}"), name, &back, &g, TOL);
            // d2c of scipy's discretization recovers G too.
            let back2 = sys(&case[key]).d2c(method).unwrap();
            compare_sys(&format!("d2c(scipy c2d(G)) {key}"), name, &back2, &g, TOL);
        }
    }
    report("c2d");
}

/// d2c of discrete systems: ZOH against scipy.linalg.logm, Tustin through the frequency
/// mapping G_c(jω) = G_d((1 + jωh/2)/(1 − jωh/2)); and c2d(d2c(G)) = G.
#[test]
fn d2c_matches_logm_and_bilinear_map() {
    let doc = doc();
    let cases = doc["d2c"].as_array().unwrap();
    assert!(cases.len() >= 3);
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let gd = sys(&case["sys"]);
        let h = gd.dt().unwrap();
        let gz = gd.d2c(Discretization::Zoh).unwrap();
        compare_sys("d2c zoh vs scipy logm", name, &gz, &sys(&case["zoh"]), TOL);
        compare_sys(
            "c2d(d2c(G)) zoh",
            name,
            &gz.c2d(h, Discretization::Zoh).unwrap(),
            &gd,
            TOL,
        );
        let gt = gd.d2c(Discretization::Tustin).unwrap();
        compare_freq(
            "d2c tustin G_c(jw) vs G_d(bilinear z)",
            name,
            &gt,
            &floats(&case["tustin_omega"]),
            &case["tustin_freq"],
            TOL,
        );
        compare_sys(
            "c2d(d2c(G)) tustin",
            name,
            &gt.c2d(h, Discretization::Tustin).unwrap(),
            &gd,
            TOL,
        );
    }
    report("d2c");
}

/// Poles, DC gain, frequency response and evaluation at complex points against numpy /
/// python-control, for continuous and discrete MIMO systems with D ≠ 0.
#[test]
fn poles_dc_gain_and_frequency_response() {
    let doc = doc();
    let cases = doc["systems"].as_array().unwrap();
    assert!(cases.len() >= 6);
    let (mut nc, mut nd) = (0, 0);
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let g = sys(&case["sys"]);
        if g.is_discrete() {
            nd += 1
        } else {
            nc += 1
        }
        // Random systems have simple, well separated eigenvalues: eigenvalues agree to rounding
        // times their condition numbers (≤ ~1e3 here).
        let e = pole_set_distance(&g.poles().unwrap(), &cvec(&case["poles"]));
        record("poles vs numpy eigvals", name, e, TOL);
        record(
            "dc_gain vs python-control dcgain",
            name,
            rel(&g.dc_gain().unwrap(), &mat(&case["dc_gain"])),
            TOL,
        );
        compare_freq(
            "freqresp vs python-control",
            name,
            &g,
            &floats(&case["omega"]),
            &case["freq"],
            TOL,
        );
        let pts = cvec(&case["points"]);
        let vals = case["values"].as_array().unwrap();
        for (z, v) in pts.iter().zip(vals) {
            record(
                "eval(z) vs python-control",
                name,
                crel(&g.eval(*z).unwrap(), &cmat(v)),
                TOL,
            );
        }
    }
    assert!(nc >= 3 && nd >= 3);
    report("systems");
}

/// series / parallel / feedback (both signs) against python-control, by frequency response
/// (realizations may differ) and by the pole sets (both build the state [x1; x2]).
#[test]
fn interconnections_match_python_control() {
    let doc = doc();
    let cases = doc["interconnections"].as_array().unwrap();
    let mut seen = BTreeMap::<&str, usize>::new();
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let (g1, g2) = (sys(&case["g1"]), sys(&case["g2"]));
        let omega = floats(&case["omega"]);
        let ops: [Op; 4] = [
            ("series", Box::new(|| g1.series(&g2).unwrap())),
            ("parallel", Box::new(|| g1.parallel(&g2).unwrap())),
            ("feedback_neg", Box::new(|| g1.feedback(&g2, -1.0).unwrap())),
            ("feedback_pos", Box::new(|| g1.feedback(&g2, 1.0).unwrap())),
        ];
        for (key, build) in ops.iter() {
            if case[*key].is_null() {
                continue;
            }
            *seen.entry(key).or_default() += 1;
            let s = build();
            compare_freq(&format!("{key} freqresp"), name, &s, &omega, &case[*key]["freq"], TOL);
            // Closed-loop poles of random loops: simple but less well conditioned than the
            // open-loop ones; 1e-9 relative.
            let e = pole_set_distance(&s.poles().unwrap(), &cvec(&case[*key]["poles"]));
            record(&format!("{key} poles"), name, e, 1e-9);
        }
    }
    for key in ["series", "parallel", "feedback_neg", "feedback_pos"] {
        assert!(seen.get(key).copied().unwrap_or(0) >= 2, "{key}: {seen:?}");
    }
    report("interconnections");
}

/// Lower LFT against F_l(M, N) = M11 + M12 N (I − M22 N)⁻¹ M21 evaluated pointwise.
#[test]
fn lft_matches_direct_evaluation() {
    let doc = doc();
    let cases = doc["lft"].as_array().unwrap();
    assert!(cases.len() >= 3);
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let (m, n) = (sys(&case["m"]), sys(&case["n"]));
        assert_eq!(n.ninputs(), case["ny"].as_u64().unwrap() as usize);
        assert_eq!(n.noutputs(), case["nu"].as_u64().unwrap() as usize);
        let f = m.lft(&n).unwrap();
        assert_eq!(f.nstates(), m.nstates() + n.nstates());
        compare_freq(
            "lft freqresp vs M11 + M12 N (I - M22 N)^-1 M21",
            name,
            &f,
            &floats(&case["omega"]),
            &case["freq"],
            TOL,
        );
    }
    report("lft");
}

/// PBH: the modes hidden by construction, no others.
#[test]
fn pbh_finds_the_constructed_modes() {
    let doc = doc();
    let cases = doc["pbh"].as_array().unwrap();
    assert!(cases.len() >= 3);
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let g = sys(&case["sys"]);
        for (key, ours) in [
            ("uncontrollable", g.uncontrollable_modes().unwrap()),
            ("unobservable", g.unobservable_modes().unwrap()),
        ] {
            let expect = cvec(&case[key]);
            assert_eq!(
                ours.len(),
                expect.len(),
                "{name}: {key} modes {ours:?}, expected {expect:?}"
            );
            if !expect.is_empty() {
                // Eigenvalues of a matrix similar (cond T ≈ 4) to a block-diagonal one:
                // accurate to ~1e-14; 1e-10 relative.
                record(&format!("{key} modes"), name, pole_set_distance(&ours, &expect), TOL);
            }
        }
        assert_eq!(g.is_controllable().unwrap(), cvec(&case["uncontrollable"]).is_empty());
        assert_eq!(g.is_observable().unwrap(), cvec(&case["unobservable"]).is_empty());
        // numpy's PBH margins: the modes that are found sit at rounding level, the others far
        // from the 1e-9 threshold, so the classification is not a close call.
        let (sb, sc) = (floats(&case["pbh_ctrb_rel"]), floats(&case["pbh_obsv_rel"]));
        let hidden = sb.iter().filter(|&&v| v <= 1e-9).count();
        assert_eq!(hidden, cvec(&case["uncontrollable"]).len());
        assert_eq!(
            sc.iter().filter(|&&v| v <= 1e-9).count(),
            cvec(&case["unobservable"]).len()
        );
        let gap = sb
            .iter()
            .chain(&sc)
            .filter(|&&v| v > 1e-9)
            .fold(f64::INFINITY, |a, &b| a.min(b));
        eprintln!("[pbh] {name}: smallest PBH sigma of a non-hidden mode (relative) {gap:.2e}");
    }
    report("pbh");
}

// ---------------------------------------------------------------------------------------------
// Balancing: invariance under a diagonal similarity of the states.

/// The plant in the states x_s = T⁻¹x, T = diag(10^kᵢ): (T⁻¹AT, T⁻¹B, CT, D).
fn rescaled(g: &StateSpace, k: &[f64]) -> StateSpace {
    let t: Vec<f64> = k.iter().map(|&e| 10f64.powf(e)).collect();
    let a = DMatrix::from_fn(g.nstates(), g.nstates(), |i, j| g.a()[(i, j)] * t[j] / t[i]);
    let b = DMatrix::from_fn(g.nstates(), g.ninputs(), |i, j| g.b()[(i, j)] / t[i]);
    let c = DMatrix::from_fn(g.noutputs(), g.nstates(), |i, j| g.c()[(i, j)] * t[j]);
    StateSpace::new(a, b, c, g.d().clone(), g.domain()).unwrap()
}

/// Eigenvalues from nalgebra's Schur form without balancing (what `poles` did before).
fn unbalanced_eigenvalues(a: &DMatrix<f64>) -> Option<Vec<C64>> {
    let s = nalgebra::linalg::Schur::try_new(a.clone(), f64::EPSILON, 100 * a.nrows().max(10))?;
    Some(s.complex_eigenvalues().iter().copied().collect())
}

/// numpy's (balanced LAPACK) eigenvalues of badly scaled matrices, tests/fixtures/balance.json
/// from gen_balance.py, including the six-state logspace(−4, 4) case and a 10^±5 one.
#[test]
fn eigenvalues_of_scaled_matrices_match_numpy() {
    let doc: Value = serde_json::from_str(include_str!("../fixtures/balance.json")).unwrap();
    let cases = doc["cases"].as_array().unwrap();
    assert!(cases.len() >= 4);
    let mut worst_unbalanced = 0.0f64;
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let a = mat(&case["a_scaled"]);
        let ours = washout_core::linalg::eigvals(&a).unwrap();
        record(
            "eigenvalues vs numpy",
            name,
            pole_set_distance(&ours, &cvec(&case["eig"])),
            TOL,
        );
        // numpy's eigenvalues of the unscaled matrix: the same spectrum from a well-scaled one.
        let unscaled = cvec(&case["eig_unscaled"]);
        record(
            "eigenvalues vs unscaled",
            name,
            pole_set_distance(&ours, &unscaled),
            TOL,
        );
        if let Some(ev) = unbalanced_eigenvalues(&a) {
            let e = pole_set_distance(&ev, &unscaled);
            eprintln!("[balance.json] {name}: unbalanced nalgebra Schur error {e:.1e}");
            worst_unbalanced = worst_unbalanced.max(e);
        }
    }
    // The fixture is hard enough to need the balancing.
    assert!(worst_unbalanced > 1e-6, "unbalanced error only {worst_unbalanced:.1e}");
    report("balance.json");
}

/// Random plants (seeded; SISO and MIMO; n up to 30; discrete and continuous) in states scaled
/// by T = diag(10^kᵢ), kᵢ spread over [−4, 4]: the poles equal the unscaled plant's to 1e-10
/// relative, the stability verdict is the same, and so are controllability and observability.
#[test]
fn poles_and_decisions_are_invariant_under_state_scaling() {
    let mut rng = common::rng(41);
    let (mut worst, mut worst_unbalanced, mut count) = (0.0f64, 0.0f64, 0);
    for dom in [Domain::Discrete(0.01), Domain::Continuous] {
        for n in [1usize, 2, 3, 5, 8, 13, 20, 30] {
            for (ni, no) in [(1, 1), (2, 3)] {
                for _ in 0..3 {
                    let g = common::plant(&mut rng, n, ni, no, dom, true);
                    let k = spread_exponents(&mut rng, n, 4.0);
                    let s = rescaled(&g, &k);
                    let what = format!("{dom:?} n={n} {ni}x{no}");
                    let (p, ps) = (g.poles().unwrap(), s.poles().unwrap());
                    let e = pole_set_distance(&ps, &p);
                    record("poles of the scaled plant", &what, e, TOL);
                    worst = worst.max(e);
                    if let Some(ev) = unbalanced_eigenvalues(s.a()) {
                        worst_unbalanced = worst_unbalanced.max(pole_set_distance(&ev, &p));
                    }
                    assert_eq!(g.is_stable().unwrap(), s.is_stable().unwrap(), "{what}");
                    // Random plants are controllable and observable, scaled or not.
                    assert_eq!(g.uncontrollable_modes().unwrap(), vec![], "{what}");
                    assert_eq!(s.uncontrollable_modes().unwrap(), vec![], "{what}: scaled");
                    assert_eq!(s.unobservable_modes().unwrap(), vec![], "{what}: scaled");
                    count += 1;
                }
            }
        }
    }
    eprintln!(
        "[scaling] {count} plants: largest relative pole error {worst:.1e} (unbalanced Schur \
         {worst_unbalanced:.1e})"
    );
    assert!(worst_unbalanced > 1e-6, "the class does not need balancing");
    report("scaling");
}

/// A plant with `nu` uncontrollable modes (eig A₂₂) and `no` unobservable ones (eig A₃₃), hidden
/// by a random orthogonal similarity Q: A = Q [A₁₁ A₁₂ 0; 0 A₂₂ 0; A₃₁ A₃₂ A₃₃] Qᵀ,
/// B = Q [B₁; 0; B₃], C = [C₁ C₂ 0] Qᵀ.
fn with_hidden_modes(
    rng: &mut rand_chacha::ChaCha8Rng,
    n1: usize,
    nu: usize,
    no: usize,
    r: usize,
    m: usize,
    dom: Domain,
) -> StateSpace {
    let n = n1 + nu + no;
    let g = common::plant(rng, n, r, m, dom, false);
    let (mut a, mut b, mut c) = (g.a().clone(), g.b().clone(), g.c().clone());
    a.view_mut((n1, 0), (nu, n1)).fill(0.0);
    a.view_mut((n1, n1 + nu), (nu, no)).fill(0.0);
    a.view_mut((0, n1 + nu), (n1, no)).fill(0.0);
    b.rows_mut(n1, nu).fill(0.0);
    c.columns_mut(n1 + nu, no).fill(0.0);
    let q = common::randn(rng, n, n).qr().q();
    StateSpace::new(&q * a * q.transpose(), &q * b, c * q.transpose(), g.d().clone(), dom).unwrap()
}

/// Uncontrollable and unobservable modes are found identically on the scaled plant: same
/// count, same values to 1e-10 relative (they are eigenvalues of A).
#[test]
fn hidden_modes_are_invariant_under_state_scaling() {
    let mut rng = common::rng(43);
    let mut count = 0;
    for dom in [Domain::Discrete(0.01), Domain::Continuous] {
        for (n1, nu, no, r, m) in [(3, 1, 1, 1, 1), (6, 2, 1, 2, 2), (10, 1, 3, 1, 2), (22, 3, 2, 2, 3)] {
            for _ in 0..3 {
                let g = with_hidden_modes(&mut rng, n1, nu, no, r, m, dom);
                let n = g.nstates();
                let s = rescaled(&g, &spread_exponents(&mut rng, n, 4.0));
                let what = format!("{dom:?} n={n} hidden {nu}+{no}");
                let (gu, go) = (g.uncontrollable_modes().unwrap(), g.unobservable_modes().unwrap());
                let (su, so) = (s.uncontrollable_modes().unwrap(), s.unobservable_modes().unwrap());
                assert_eq!((gu.len(), go.len()), (nu, no), "{what}: unscaled {gu:?} {go:?}");
                assert_eq!((su.len(), so.len()), (nu, no), "{what}: scaled {su:?} {so:?}");
                record("uncontrollable modes, scaled", &what, pole_set_distance(&su, &gu), TOL);
                record("unobservable modes, scaled", &what, pole_set_distance(&so, &go), TOL);
                assert!(!s.is_controllable().unwrap() && !s.is_observable().unwrap());
                count += 1;
            }
        }
    }
    eprintln!("[hidden] {count} plants");
    report("hidden");
}

/// Seeded plants with the existence condition of Theorems 1/2 (n = 6, 12), each with the
/// states scaled by T = diag(10^kᵢ), kᵢ evenly spread over [−k, k] (k = 4, 5).
fn existence_cases() -> Vec<(String, StateSpace, StateSpace, f64)> {
    let mut rng = common::rng(47);
    let mut out = Vec::new();
    for (n, k) in [(6usize, 4.0), (6, 5.0), (12, 4.0)] {
        for dom in [Domain::Discrete(0.01), Domain::Continuous] {
            for _ in 0..4 {
                let g = common::plant(&mut rng, n, 1, 1, dom, false);
                let Ok(d) = washout_core::washout::existence(&g) else {
                    continue; // a random plant with a pole at the steady-state point
                };
                let e: Vec<f64> = (0..n).map(|i| -k + 2.0 * k * i as f64 / (n - 1) as f64).collect();
                out.push((format!("n={n} 10^±{k} {dom:?}"), g.clone(), rescaled(&g, &e), d));
            }
        }
    }
    assert!(out.len() >= 20, "only {} plants", out.len());
    out
}

/// The two quantities the existence test decides on, for plants in badly scaled states: the
/// nearest pole's distance to s = 0 / z = 1 (from `poles`, now balanced) equals the unscaled
/// plant's to 1e-10; the reciprocal condition of A / I − A is far above `RCOND_MIN` on the
/// balanced realization, while on the matrix as given it collapses by cond(T)² ≈ 1e16..1e20.
#[test]
fn existence_quantities_on_a_scaled_plant() {
    let mut worst_unbalanced_rcond = 1.0f64;
    for (name, g, s, d) in existence_cases() {
        let ss = g.domain().steady_state_point();
        let ds = s
            .poles()
            .unwrap()
            .iter()
            .map(|p| (p - ss).norm())
            .fold(f64::INFINITY, f64::min);
        record(
            "distance to the steady-state point",
            &name,
            (ds - d).abs() / d.max(1.0),
            TOL,
        );
        let steady = |a: &DMatrix<f64>| match g.domain() {
            Domain::Continuous => a.clone(),
            Domain::Discrete(_) => DMatrix::identity(a.nrows(), a.nrows()) - a,
        };
        let rc = washout_core::linalg::rcond(&steady(g.balanced().a()));
        let rc_s = washout_core::linalg::rcond(&steady(s.balanced().a()));
        assert!(
            rc_s >= washout_core::linalg::RCOND_MIN && rc_s >= 1e-3 * rc,
            "{name}: balanced rcond {rc_s:.1e} (unscaled {rc:.1e})"
        );
        worst_unbalanced_rcond = worst_unbalanced_rcond.min(washout_core::linalg::rcond(&steady(s.a())));
    }
    eprintln!("[existence] smallest rcond of the scaled plants' A / I − A as given: {worst_unbalanced_rcond:.1e}");
    report("existence");
}

/// Regression: `washout::existence` on a plant in badly scaled states refused it ("pole at
/// z = 1 (distance 4.1e-1)"). The poles are now right, but `existence` (washout/mod.rs) still
/// takes the reciprocal condition of I − A on the matrix as given, which the scaling drives
/// below `RCOND_MIN`; it passes once that line uses `plant.balanced().a()`.
#[test]
fn existence_on_a_scaled_plant() {
    for (name, _, s, d) in existence_cases() {
        let ds = washout_core::washout::existence(&s).unwrap_or_else(|err| panic!("{name}: {err}"));
        record("existence distance, scaled", &name, (ds - d).abs() / d.max(1.0), TOL);
    }
    report("existence");
}

/// Frequency responses (from the balanced Schur form) and DC gains of plants in states scaled
/// by 10^±4 equal the unscaled plant's: the transfer function does not depend on the state
/// basis, and the balanced computation keeps it accurate to 1e-10 relative.
#[test]
fn frequency_response_and_dc_gain_are_invariant_under_state_scaling() {
    let mut rng = common::rng(53);
    let omegas = [0.01, 0.3, 1.0, 4.0, 30.0];
    for dom in [Domain::Discrete(0.05), Domain::Continuous] {
        for (n, ni, no) in [(3, 1, 1), (8, 2, 2), (20, 2, 3), (30, 1, 2)] {
            let g = common::plant(&mut rng, n, ni, no, dom, true);
            let s = rescaled(&g, &spread_exponents(&mut rng, n, 4.0));
            let what = format!("{dom:?} n={n}");
            let (fg, fs) = (g.freqresp_grid(&omegas).unwrap(), s.freqresp_grid(&omegas).unwrap());
            for (x, y) in fg.into_iter().zip(fs) {
                let (x, y) = (x.unwrap(), y.unwrap());
                record("freqresp_grid, scaled", &what, crel(&y, &x), TOL);
            }
            if let Ok(k) = g.dc_gain() {
                record("dc_gain, scaled", &what, rel(&s.dc_gain().unwrap(), &k), TOL);
            }
        }
    }
    report("freqresp scaling");
}

/// A stable discrete 6-state SISO system with well-separated and lightly damped modes, in a
/// non-orthogonal basis (so nothing is balanced to begin with).
fn reduction_example() -> StateSpace {
    let mut a = DMatrix::zeros(6, 6);
    for (k, &(r, th)) in [(0.95f64, 0.3f64), (0.8, 1.1), (0.5, 2.0)].iter().enumerate() {
        let (s, c) = th.sin_cos();
        let i = 2 * k;
        a[(i, i)] = r * c;
        a[(i, i + 1)] = -r * s;
        a[(i + 1, i)] = r * s;
        a[(i + 1, i + 1)] = r * c;
    }
    let t = DMatrix::from_fn(6, 6, |i, j| {
        if i == j {
            2.0
        } else {
            0.3 / (1.0 + i as f64 + 2.0 * j as f64)
        }
    });
    let ti = t.clone().try_inverse().unwrap();
    let b = DMatrix::from_column_slice(6, 1, &[1.0, 0.2, 0.5, -0.4, 0.3, 0.1]);
    let c = DMatrix::from_row_slice(1, 6, &[0.7, -0.3, 0.4, 0.6, -0.2, 0.5]);
    StateSpace::discrete(&ti * a * &t, ti * b, c * t, DMatrix::from_element(1, 1, 0.1), 0.1).unwrap()
}

#[test]
fn balanced_truncation_meets_its_error_bounds() {
    use washout_core::reduce::balanced_truncation;
    let sys = reduction_example();
    let grid: Vec<f64> = (0..400)
        .map(|k| std::f64::consts::PI / 0.1 * k as f64 / 399.0)
        .collect();
    let gain_err = |r: &StateSpace| -> f64 {
        grid.iter()
            .map(|&w| (sys.freqresp(w).unwrap()[(0, 0)] - r.freqresp(w).unwrap()[(0, 0)]).norm())
            .fold(0.0, f64::max)
    };
    // The Hankel singular values are √eig(Wc Wo), whatever the basis.
    let wc = washout_core::mateqn::dlyap(sys.a(), &(sys.b() * sys.b().transpose())).unwrap();
    let wo = washout_core::mateqn::dlyap(&sys.a().transpose(), &(sys.c().transpose() * sys.c())).unwrap();
    let mut want: Vec<f64> = washout_core::linalg::eigvals(&(&wc * &wo))
        .unwrap()
        .iter()
        .map(|z| z.re.sqrt())
        .collect();
    want.sort_by(|x, y| y.total_cmp(x));
    let full = balanced_truncation(&sys, 6).unwrap();
    for (h, w) in full.hankel.iter().zip(&want) {
        assert!(
            (h - w).abs() < 1e-9 * want[0],
            "Hankel singular values {:?} vs {want:?}",
            full.hankel
        );
    }
    // Full order: the same transfer function, in balanced coordinates (both Gramians equal
    // diag(σ); a discrete truncation is stable but, unlike a continuous one, not balanced).
    assert!(
        gain_err(&full.model) < 1e-9,
        "full-order truncation changes G by {}",
        gain_err(&full.model)
    );
    let (a, b, c) = (full.model.a(), full.model.b(), full.model.c());
    let wcb = washout_core::mateqn::dlyap(a, &(b * b.transpose())).unwrap();
    let wob = washout_core::mateqn::dlyap(&a.transpose(), &(c.transpose() * c)).unwrap();
    for i in 0..6 {
        for j in 0..6 {
            let d = if i == j { want[i] } else { 0.0 };
            assert!(
                (wcb[(i, j)] - d).abs() < 1e-8 * want[0] && (wob[(i, j)] - d).abs() < 1e-8 * want[0],
                "not balanced: {wcb} {wob}"
            );
        }
    }
    for (n, &next) in want.iter().enumerate().take(6).skip(1) {
        let r = balanced_truncation(&sys, n).unwrap();
        assert_eq!(r.model.nstates(), n);
        assert!(
            r.model.poles().unwrap().iter().all(|p| p.norm() < 1.0),
            "order {n} unstable"
        );
        // σ_{n+1} ≤ ‖G − G_n‖_∞ ≤ 2 Σ_{i>n} σ_i (the grid max is a lower estimate of the norm,
        // so only the upper bound is exact here; the lower one holds to grid resolution).
        let e = gain_err(&r.model);
        assert!(
            e <= r.error_bound * (1.0 + 1e-9),
            "order {n}: error {e} above the bound {}",
            r.error_bound
        );
        assert!(e >= 0.9 * next, "order {n}: error {e} below sigma_(n+1) = {}", next);
    }
    // Refusals: an unstable system, order 0 or above the state count.
    let unstable = StateSpace::discrete(
        DMatrix::from_element(1, 1, 1.2),
        DMatrix::from_element(1, 1, 1.0),
        DMatrix::from_element(1, 1, 1.0),
        DMatrix::zeros(1, 1),
        0.1,
    )
    .unwrap();
    assert!(balanced_truncation(&unstable, 1).is_err());
    assert!(balanced_truncation(&sys, 0).is_err() && balanced_truncation(&sys, 7).is_err());
}
