//! Washout controllers against an independent numpy implementation of Remark 1 and eq. (21)
//! (`tests/fixtures/washout_ref.json`, written by `tests/fixtures/gen_washout.py`; the stored
//! quantities and conventions are in that script's docstring), with F and L from
//! scipy.signal.place_poles and margins from python-control. Run with `--nocapture` to see the
//! largest differences.
//!
//! * SISO: F and L are unique for given poles, so our `design` must reproduce scipy's F, L and
//!   the reference controller matrices themselves (relative 1e-9).
//! * MIMO: F and L are not unique (our robust placement and scipy's KNV/YT pick different
//!   ones), so the designed controllers differ; we check the closed-loop poles and the
//!   blocking zero of our design, and that `from_gains` with the *reference's* F and L
//!   reproduces the reference controller (relative 1e-9).
//! * Margins of the loop L = −P K (the paper's positive feedback u = K y closes 1 − P K):
//!   ours come from a 2000-point log grid with linear interpolation, python-control's are
//!   exact polynomial roots; 1e-3 relative, 1 % for the frequency of the modulus margin (see
//!   `margins_match_python_control`).
//!
//! `margins_phase_crossover_at_nyquist` FAILS against the current library (for dt = 0.1 and
//! 2.5): a phase crossover at exactly ω = π/dt is found or missed depending on the rounding
//! of Im L at the last grid point (diagnostics.rs, `margins`). See the test's comment.

use crate::common::{json_cvec as cvec, json_matrix as mat, pole_set_distance, stacked};

use nalgebra::DMatrix;
use serde_json::Value;
use std::cell::RefCell;
use std::collections::BTreeMap;
use washout_core::washout::{self, design, from_gains, DesignSpec, ObserverChoice, StateFeedbackChoice};
use washout_core::{Domain, StateSpace};

const TOL: f64 = 1e-9;
/// Margins: our 2000-point log grid with linear interpolation against exact crossings. The
/// grid spacing is 0.5–0.8 %, interpolation errors are second order in it (seen: ≤ 2e-5), so
/// 1e-3 relative for crossing values and the modulus margin.
const MARGIN_TOL: f64 = 1e-3;
/// The frequency of the modulus margin is the arg-min of a flat minimum, located on the grid
/// only (no interpolation): within one grid spacing, < 1 %.
const MODULUS_FREQ_TOL: f64 = 1e-2;

fn cases() -> Vec<Value> {
    let doc: Value = serde_json::from_str(include_str!("../fixtures/washout_ref.json")).expect("fixture is valid JSON");
    doc["cases"].as_array().expect("cases").clone()
}

thread_local! {
    static WORST: RefCell<BTreeMap<String, (f64, String)>> = const { RefCell::new(BTreeMap::new()) };
}

fn record(what: &str, case: &str, e: f64, tol: f64) {
    assert!(
        e.is_finite() && e <= tol,
        "{case}: {what} differs by {e:e} (tolerance {tol:e})"
    );
    eprintln!("  {case:<20} {what:<44} {e:.2e}");
    WORST.with(|w| {
        let mut w = w.borrow_mut();
        let v = w.entry(what.to_string()).or_insert((0.0, String::new()));
        if e >= v.0 {
            *v = (e, case.to_string());
        }
    });
}

fn report(test: &str) {
    WORST.with(|w| {
        for (k, (v, c)) in w.borrow().iter() {
            eprintln!("[{test}] largest {k:<44} {v:.2e} ({c})");
        }
    });
}

fn sys(v: &Value) -> StateSpace {
    let dom = match v["dt"].as_f64() {
        Some(dt) => Domain::Discrete(dt),
        None => Domain::Continuous,
    };
    StateSpace::new(mat(&v["a"]), mat(&v["b"]), mat(&v["c"]), mat(&v["d"]), dom).unwrap()
}

fn rel(x: &DMatrix<f64>, y: &DMatrix<f64>) -> f64 {
    assert_eq!(x.shape(), y.shape());
    (x - y).norm() / y.norm().max(f64::MIN_POSITIVE)
}

fn spec(case: &Value) -> DesignSpec {
    DesignSpec {
        state_feedback: StateFeedbackChoice::Poles(cvec(&case["state_poles"])),
        observer: ObserverChoice::Poles(cvec(&case["observer_poles"])),
    }
}

fn is_siso(p: &StateSpace) -> bool {
    p.ninputs() == 1 && p.noutputs() == 1
}

/// ‖K(1)‖₂ (‖K(0)‖₂) of a controller by direct evaluation at z = 1 (s = 0), relative to the
/// reference's size of the two terms that cancel.
fn blocking_residual(k: &StateSpace, scale: f64) -> f64 {
    let g = k.eval(k.domain().steady_state_point()).unwrap();
    g.norm() / scale
}

/// Closed-loop poles (our interconnection (16)) of the washout loop: eig(A+BF) ∪ eig(A+LC).
/// The closed-loop A_c is 2n×2n and only block-triangular after the similarity T = [I 0; I I];
/// its eigenvalues agree with the reference's to ~1e-13 here; 1e-9 relative.
const POLE_TOL: f64 = 1e-9;

/// SISO: our design reproduces scipy's F, L and the reference controller exactly.
#[test]
fn siso_designs_match_reference_controllers() {
    let mut n = 0;
    for case in cases() {
        let plant = sys(&case["plant"]);
        if !is_siso(&plant) {
            continue;
        }
        n += 1;
        let name = case["name"].as_str().unwrap();
        let dsn = design(&plant, &spec(&case)).unwrap();
        record(
            "F vs scipy place_poles (F = -K)",
            name,
            rel(&dsn.f, &mat(&case["f"])),
            TOL,
        );
        record(
            "L vs scipy place_poles (L = -K_obs^T)",
            name,
            rel(&dsn.l, &mat(&case["l"])),
            TOL,
        );
        let kref = sys(&case["controller"]);
        assert_eq!(dsn.controller.domain(), kref.domain());
        record(
            "controller [A B; C D] vs numpy",
            name,
            rel(&stacked(&dsn.controller), &stacked(&kref)),
            TOL,
        );
        let scale = case["k_ss_scale"].as_f64().unwrap();
        record(
            "K(1) / K(0) (relative)",
            name,
            blocking_residual(&dsn.controller, scale),
            1e-12,
        );
        record(
            "closed-loop poles",
            name,
            pole_set_distance(&dsn.diagnostics.closed_loop_poles, &cvec(&case["closed_loop_poles"])),
            POLE_TOL,
        );
        record(
            "controller poles",
            name,
            pole_set_distance(&dsn.diagnostics.controller_poles, &cvec(&case["controller_poles"])),
            POLE_TOL,
        );
        assert!(dsn.diagnostics.closed_loop_stable, "{name}");
        assert!(washout::check(&dsn.controller).unwrap().is_washout, "{name}");
    }
    assert!(n >= 3, "{n} SISO cases");
    report("siso");
}

/// MIMO: F, L (hence the controller realization) are not unique; our design must still place
/// the reference's closed-loop poles and have the blocking zero.
#[test]
fn mimo_designs_place_poles_and_wash_out() {
    let mut n = 0;
    for case in cases() {
        let plant = sys(&case["plant"]);
        if is_siso(&plant) {
            continue;
        }
        n += 1;
        let name = case["name"].as_str().unwrap();
        assert!(plant.d().norm() > 0.0, "{name}: MIMO cases have D != 0");
        let dsn = design(&plant, &spec(&case)).unwrap();
        let cl = plant.closed_loop_with(&dsn.controller).unwrap().poles().unwrap();
        record(
            "closed-loop poles (MIMO, own F, L)",
            name,
            pole_set_distance(&cl, &cvec(&case["closed_loop_poles"])),
            POLE_TOL,
        );
        record(
            "diagnostics.closed_loop_poles (MIMO)",
            name,
            pole_set_distance(&dsn.diagnostics.closed_loop_poles, &cvec(&case["closed_loop_poles"])),
            POLE_TOL,
        );
        let scale = case["k_ss_scale"].as_f64().unwrap();
        let own_scale = washout::check(&dsn.controller).unwrap();
        assert!(own_scale.is_washout, "{name}: {own_scale:?}");
        record(
            "K(1) / K(0) (MIMO, own F, L; vs ref scale)",
            name,
            blocking_residual(&dsn.controller, scale),
            1e-9,
        );
        assert!(dsn.diagnostics.closed_loop_stable);
    }
    assert!(n >= 2, "{n} MIMO cases");
    report("mimo");
}

/// `from_gains` with the reference's F and L reproduces the reference controller (all cases).
#[test]
fn from_gains_reproduces_reference_controllers() {
    for case in cases() {
        let name = case["name"].as_str().unwrap();
        let plant = sys(&case["plant"]);
        let (f, l) = (mat(&case["f"]), mat(&case["l"]));
        let k = from_gains(&plant, &f, &l).unwrap();
        let kref = sys(&case["controller"]);
        record(
            "from_gains(ref F, L) vs numpy controller",
            name,
            rel(&stacked(&k), &stacked(&kref)),
            TOL,
        );
        let klft = washout::from_gains_lft(&plant, &f, &l).unwrap();
        record(
            "from_gains_lft(ref F, L) vs numpy controller",
            name,
            rel(&stacked(&klft), &stacked(&kref)),
            TOL,
        );
        let scale = case["k_ss_scale"].as_f64().unwrap();
        record(
            "K(1) / K(0) of from_gains(ref F, L)",
            name,
            blocking_residual(&k, scale),
            1e-12,
        );
        let cl = plant.closed_loop_with(&k).unwrap().poles().unwrap();
        record(
            "closed-loop poles with ref F, L",
            name,
            pole_set_distance(&cl, &cvec(&case["closed_loop_poles"])),
            POLE_TOL,
        );
        // design with the explicit gains goes through the same checks and diagnostics
        let spec = DesignSpec {
            state_feedback: StateFeedbackChoice::Gain(f.clone()),
            observer: ObserverChoice::Gain(l.clone()),
        };
        let dsn = design(&plant, &spec).unwrap();
        record(
            "design(Gain(ref F), Gain(ref L)) vs numpy",
            name,
            rel(&stacked(&dsn.controller), &stacked(&kref)),
            TOL,
        );
    }
    report("from_gains");
}

fn opt(v: &Value) -> Option<f64> {
    v.as_f64()
}

fn rel_scalar(ours: f64, theirs: f64) -> f64 {
    (ours - theirs).abs() / theirs.abs()
}

/// Margins of L = −P K against python-control's `stability_margins(−P K, returnall=True)`.
///
/// Mapping: python-control returns one gain margin per phase crossover (all of them with
/// `returnall`; without it, the one with the smallest |log gm|, which is < 1 for these loops
/// around an unstable plant: pendulum_discrete's summary gm is 0.646). Our `Margins` splits
/// them: `gain_margin_upper` = the smallest gm > 1 (a gain increase that destabilizes),
/// `gain_margin_lower` = the largest gm < 1 (a gain decrease that destabilizes). The phase
/// margin is the one of smallest |pm| over all gain crossovers, with its frequency; the
/// modulus margin is python-control's stability margin min |1 + L| = min |1 − P K|.
///
/// Tolerance: our grid has 2000 log-spaced points (discrete: 1e-4/dt … π/dt, spacing 0.52 %;
/// continuous: 1e-3·min|pole| … 1e3·max|pole|, spacing ≈ 0.8 % here), crossings located by
/// linear interpolation of Re/Im (gain margin) and |L| (phase margin) between grid points, so
/// the errors are second order in the spacing (seen ≤ 2e-5): 1e-3 relative ([`MARGIN_TOL`]);
/// the arg-min frequency of the modulus margin only to the grid spacing ([`MODULUS_FREQ_TOL`]).
/// Phase margins are compared in degrees relative to their value (the smallest here is ~20°).
/// python-control's discrete 'poly' roots are themselves accurate to ~1e-9 only (checked in
/// the generator), far below these tolerances.
#[test]
fn margins_match_python_control() {
    let mut n = 0;
    for case in cases() {
        let plant = sys(&case["plant"]);
        if !is_siso(&plant) {
            assert!(case["margins"].is_null());
            continue;
        }
        n += 1;
        let name = case["name"].as_str().unwrap();
        let mref = &case["margins"];
        let dsn = design(&plant, &spec(&case)).unwrap();
        let m = &dsn.diagnostics.margins;
        eprintln!("  {name}: ours {m:?}");
        eprintln!("  {name}: python-control all crossings {}", mref["all"]);
        for (what, ours, theirs) in [
            ("gain_margin_upper", m.gain_margin_upper, opt(&mref["gm_upper"])),
            ("gain_margin_lower", m.gain_margin_lower, opt(&mref["gm_lower"])),
            ("phase_margin_deg", m.phase_margin_deg, opt(&mref["pm"])),
            ("crossover_freq", m.crossover_freq, opt(&mref["wgc"])),
        ] {
            match (ours, theirs) {
                (Some(o), Some(t)) => record(&format!("margin {what} (relative)"), name, rel_scalar(o, t), MARGIN_TOL),
                (None, None) => {}
                _ => panic!("{name}: {what}: ours {ours:?}, python-control {theirs:?}"),
            }
        }
        let sm = mref["sm"].as_f64().unwrap();
        record(
            "margin modulus_margin (relative)",
            name,
            rel_scalar(m.modulus_margin, sm),
            MARGIN_TOL,
        );
        let wms = mref["wms"].as_f64().unwrap();
        record(
            "margin modulus_margin_freq (relative)",
            name,
            rel_scalar(m.modulus_margin_freq, wms),
            MODULUS_FREQ_TOL,
        );
        // python-control's single-number summary is one of our two gain margins.
        let s_gm = mref["summary"]["gm"].as_f64().unwrap();
        let ours: Vec<f64> = [m.gain_margin_upper, m.gain_margin_lower]
            .into_iter()
            .flatten()
            .collect();
        assert!(
            ours.iter().any(|g| rel_scalar(*g, s_gm) < MARGIN_TOL),
            "{name}: summary gm {s_gm} not in {ours:?}"
        );
    }
    assert!(n >= 3);
    report("margins");
}

/// A phase crossover exactly at the Nyquist frequency (analytic reference; python-control
/// 0.10.2 misses this one: `stability_margins` returns no gain margin at all for this loop).
///
/// KNOWN FAILURE (library bug, crates/core/src/washout/diagnostics.rs, `margins`): a phase
/// crossover is detected only when Im L changes sign between two grid points. L(e^{jπ}) is
/// real for every real system, so at the last grid point ω = π/dt Im L is rounding noise
/// (~1e-17) and the crossing there is found or missed by the sign of that noise: here it is
/// found for dt = 1, 0.02, 0.05, 0.3, 0.01, 0.001 and missed for dt = 0.1 and 2.5
/// (gain_margin_upper = None instead of 5). The loop is the same z-domain loop for every dt, so the margin must not depend on dt.
/// A robust rule: evaluate L(−1) (real) and count it as a phase crossover when it is < 0.
/// The same situation arises in practice: for `siso_discrete_d` in the fixture L(−1) = −0.248,
/// an upper gain margin of 4.03 at Nyquist (harmless there only because 1.56 is smaller).
///
/// P(z) = z⁻¹ and the washout controller K(z) = −k (1 − z⁻¹) (K(1) = 0) give
/// L = −P K = k (z⁻¹ − z⁻²). Im L(e^{jω}) = k sin ω (2 cos ω − 1) vanishes at ω = π/3, where
/// Re L = k > 0, and at ω = π, where L = −2k: the only phase crossover is at Nyquist, with
/// gain margin 1/(2k). Check: 1 + g L = 0 ⇔ z² + g k z − g k = 0, which has the root z = −1
/// exactly when g k = 1/2. With k = 0.1 the loop is stable (roots 0.27, −0.37) and the
/// gain margin is 5.
#[test]
fn margins_phase_crossover_at_nyquist() {
    // The loop is the same in the z-domain for every dt; only the frequency axis scales.
    let mut missed = Vec::new();
    for dt in [1.0, 0.02, 0.05, 0.1, 0.3, 0.01, 0.001, 2.5] {
        match nyquist_loop(dt) {
            Some(gm) => record(
                "nyquist loop gain_margin_upper (relative)",
                &format!("nyquist dt={dt}"),
                rel_scalar(gm, 5.0),
                MARGIN_TOL,
            ),
            None => missed.push(dt),
        }
    }
    assert!(
        missed.is_empty(),
        "the phase crossover at ω = π/dt (L = −0.2, gain margin 5) is missed (gain_margin_upper = None) for dt in {missed:?}"
    );
}

/// The margins of the Nyquist-crossover loop at sampling time `dt`: checks the modulus margin
/// and returns gain_margin_upper.
fn nyquist_loop(dt: f64) -> Option<f64> {
    let k = 0.1;
    let one = |v: f64| DMatrix::from_element(1, 1, v);
    let plant = StateSpace::discrete(one(0.0), one(1.0), one(1.0), one(0.0), dt).unwrap();
    let ctrl = StateSpace::discrete(one(0.0), one(1.0), one(k), one(-k), dt).unwrap();
    assert!(washout::check(&ctrl).unwrap().is_washout);
    let diag = washout::diagnostics::diagnose(&plant, &ctrl, None).unwrap();
    assert!(diag.closed_loop_stable);
    let m = &diag.margins;
    eprintln!("  nyquist crossover loop, dt = {dt}: {m:?}");
    // min |1 + L| = |1 − 2k| = 0.8, at ω = π/dt (python-control: sm 0.8 at ω = π for dt = 1).
    record(
        "nyquist loop modulus margin (relative)",
        &format!("nyquist dt={dt}"),
        rel_scalar(m.modulus_margin, 0.8),
        MARGIN_TOL,
    );
    assert_eq!(m.gain_margin_lower, None, "dt = {dt}");
    m.gain_margin_upper
}
