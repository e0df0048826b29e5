//! Property tests of the washout design (Theorems 1/2, eqs. 13, 21, 23, Remark 1) over seeded
//! random plants, and the rejections of docs/conventions.md.

mod h2;
mod options;

use crate::common::*;
use nalgebra::{DMatrix, DVector};
use washout_core::linalg::{eigvals, pole_distance};
use washout_core::washout::{
    self, acceptance, baselines, DesignSpec, ModalSpec, ModalTarget, ModeSelection, ObserverChoice, StateFeedbackChoice,
};
use washout_core::{Domain, Error, StateSpace, C64};

struct Worst {
    k_ss: f64,
    placed: f64,
    closed_loop: f64,
    lft: f64,
    kappa: f64,
    policy_refused: usize,
}

/// Plant poles moved modestly into the stability region (mirrored if unstable, pulled in).
fn moved_poles(p: &StateSpace) -> Vec<C64> {
    p.poles()
        .unwrap()
        .into_iter()
        .map(|z| match p.domain() {
            Domain::Discrete(_) => {
                let rad = z.norm();
                let target = if rad >= 1.0 { 0.9 / rad } else { 0.9 * rad };
                z * (target / rad.max(1e-12))
            }
            Domain::Continuous => C64::new(-z.re.abs() - 0.2, z.im),
        })
        .collect()
}

/// max of ‖(2,1) block‖, ‖(1,1) − (A+BF)‖, ‖(2,2) − (A+LC)‖ of T⁻¹ A_c T with T = [I 0; I I],
/// relative to ‖A_c‖.
fn block_triangular_error(p: &StateSpace, k: &StateSpace, f: &DMatrix<f64>, l: &DMatrix<f64>) -> f64 {
    let ac = p.closed_loop_with(k).unwrap().a().clone();
    let n = p.nstates();
    let mut t = DMatrix::identity(2 * n, 2 * n);
    let mut ti = DMatrix::identity(2 * n, 2 * n);
    for i in 0..n {
        t[(n + i, i)] = 1.0;
        ti[(n + i, i)] = -1.0;
    }
    let m = &ti * &ac * &t;
    let nrm = ac.norm().max(1.0);
    let e21 = m.view((n, 0), (n, n)).norm();
    let e11 = (m.view((0, 0), (n, n)) - (p.a() + p.b() * f)).norm();
    let e22 = (m.view((n, n), (n, n)) - (p.a() + l * p.c())).norm();
    e21.max(e11).max(e22) / nrm
}

/// Designs from random stable pole lists on random plants and checks every identity.
fn sweep(domain: Domain, seed0: u64, cases: usize) -> Worst {
    let mut w = Worst {
        k_ss: 0.0,
        placed: 0.0,
        closed_loop: 0.0,
        lft: 0.0,
        kappa: 0.0,
        policy_refused: 0,
    };
    // SISO up to n = 20 in discrete time; in continuous time a random SISO plant of order 20
    // needs gains whose controller Â has a condition number beyond 1e13 (refused with
    // Error::Singular), so SISO stops at n = 12 there. MIMO goes to n = 20, r = 3 in both.
    let siso_max = if domain == Domain::Continuous { 12 } else { 20 };
    let sizes = [
        (1, 1, 1),
        (2, 1, 1),
        (3, 1, 2),
        (4, 2, 1),
        (6, 2, 2),
        (8, 3, 2),
        (12, 3, 3),
        (20, 3, 3),
        (siso_max, 1, 1),
    ];
    let mut done = 0;
    let mut refused = 0;
    let mut seed = seed0;
    while done < cases {
        seed += 1;
        let mut r = rng(seed);
        let (n, ni, no) = sizes[done % sizes.len()];
        let with_d = done % 2 == 1;
        let p = plant(&mut r, n, ni, no, domain, with_d);
        if washout::existence(&p).map_or(true, |d| d < 0.05) {
            continue; // no washout controller (or a poorly conditioned one): Theorems 1/2
        }
        // Large SISO (and continuous) plants: random targets would need enormous gains (the
        // placement and the controller are then ill-conditioned, not wrong: such designs are
        // refused with Error::Singular); move the plant's own poles instead.
        let (sp, op) = if n > 8 && (ni == 1 || domain == Domain::Continuous) {
            (moved_poles(&p), moved_poles(&p))
        } else {
            (stable_poles(&mut r, n, domain), stable_poles(&mut r, n, domain))
        };
        let spec = DesignSpec {
            state_feedback: StateFeedbackChoice::Poles(sp.clone()),
            observer: ObserverChoice::Poles(op.clone()),
        };
        let d = match washout::design(&p, &spec) {
            Ok(d) => d,
            // I + Q'D singular can legitimately refuse a random D; the loop bound below
            // keeps such refusals rare.
            Err(e @ (Error::IllPosed(_) | Error::NearlySingular { .. } | Error::Singular { .. })) => {
                if std::env::var("WASHOUT_TEST_VERBOSE").is_ok() {
                    eprintln!("seed {seed} n={n}: refused: {e}");
                }
                refused += 1;
                continue;
            }
            Err(e) => panic!("seed {seed} n={n} r={ni} m={no} D={with_d}: {e}"),
        };
        let scale = 1.0f64.max(sp.iter().chain(&op).map(|z| z.norm()).fold(0.0, f64::max));
        let placed = pole_distance(&eigvals(&(p.a() + p.b() * &d.f)).unwrap(), &sp)
            .max(pole_distance(&eigvals(&(p.a() + &d.l * p.c())).unwrap(), &op))
            / scale;
        // Closed loop: in the coordinates [x; w − x] the matrix A_c of (16) is block triangular
        // with diagonal blocks A + BF and A + LC (the paper's proof of Theorem 1). This identity
        // is well conditioned, unlike the eigenvalues of a non-normal 2n×2n matrix.
        let cl = block_triangular_error(&p, &d.controller, &d.f, &d.l);
        if n <= 4 {
            let mut union = sp.clone();
            union.extend(&op);
            let ev = pole_distance(&d.diagnostics.closed_loop_poles, &union) / scale;
            // A pole of A+BF close to one of A+LC makes a near-double eigenvalue of A_c,
            // whose computed value is accurate to ~sqrt(eps) only: hence 1e-5.
            assert!(ev < 1e-5, "seed {seed} n={n}: closed-loop eigenvalues off by {ev:.3e}");
        }
        let lft = washout::from_gains_lft(&p, &d.f, &d.l).unwrap();
        let lft_err = rel(&stacked(&lft), &stacked(&d.controller));
        let kss = washout::check(&d.controller).unwrap();
        assert!(
            kss.is_washout,
            "seed {seed} n={n}: not washout, relative residual {:.3e} rcond {:.3e} {:?} {}",
            kss.relative_residual,
            kss.rcond,
            d.diagnostics.controller_poles,
            d.controller.a().norm()
        );
        // Bauer–Fike: computed eigenvalues of A+BF are accurate to κ(X)·O(n·eps·‖A+BF‖),
        // X the closed-loop eigenvectors; the placement reports κ(X).
        let opts = washout_core::place::PlaceOptions::default();
        let kx = washout_core::place::place(p.a(), p.b(), &sp, &opts)
            .unwrap()
            .eigvec_cond;
        let ko = washout_core::place::place_observer(p.a(), p.c(), &op, &opts)
            .unwrap()
            .eigvec_cond;
        let bound = 1e-9
            + 100.0
                * n as f64
                * f64::EPSILON
                * kx.max(ko)
                * (p.a() + p.b() * &d.f).norm().max((p.a() + &d.l * p.c()).norm())
                / scale;
        assert!(
            placed < bound,
            "seed {seed} n={n}: placed poles off by {placed:.3e} (bound {bound:.2e})"
        );
        w.kappa = w.kappa.max(kx.max(ko));
        assert!(
            cl < 1e-9,
            "seed {seed} n={n}: closed loop not block triangular ({cl:.3e})"
        );
        assert!(
            lft_err < 1e-8,
            "seed {seed} n={n}: closed form vs LFT differ by {lft_err:.3e}"
        );
        w.k_ss = w.k_ss.max(kss.relative_residual);
        // The acceptance policy against independent measures: it refuses a pole mismatch only
        // where the plain forward distance of the pole sets (computed here) or of the placed
        // poles exceeds its limit, and it always refuses placed poles that miss the request.
        let policy = acceptance::Policy::numerical();
        let mut verdict = acceptance::assess(&p, &d.diagnostics, Some((&d.f, &d.l)), &policy);
        verdict
            .rejections
            .extend(acceptance::requested_mismatch(&p, &d, &spec, &policy));
        let mismatch = verdict
            .rejections
            .iter()
            .any(|r| matches!(r, acceptance::Rejection::PoleMismatch { .. }));
        let mut union = sp.clone();
        union.extend(&op);
        let forward = pole_distance(&d.diagnostics.closed_loop_poles, &union) / scale;
        if mismatch {
            assert!(
                forward > policy.max_pole_mismatch || placed > policy.max_pole_mismatch,
                "seed {seed} n={n}: refused although the poles are off by only {forward:.3e}: {:?}",
                verdict.rejections
            );
        }
        if placed > 2.0 * policy.max_pole_mismatch {
            assert!(
                mismatch,
                "seed {seed} n={n}: placed poles off by {placed:.3e} and not refused"
            );
        }
        if mismatch && std::env::var("WASHOUT_TEST_VERBOSE").is_ok() {
            eprintln!(
                "seed {seed} n={n} r={ni}: policy: {:?} forward {forward:.2e} placed {placed:.2e} kappa {:.1e}",
                verdict.rejections, w.kappa
            );
        }
        w.policy_refused += usize::from(mismatch);
        w.placed = w.placed.max(placed);
        w.closed_loop = w.closed_loop.max(cl);
        w.lft = w.lft.max(lft_err);
        done += 1;
    }
    assert!(seed - seed0 < 3 * cases as u64, "too many rejected random plants");
    assert!(
        refused * 20 <= cases,
        "{refused} of {cases} designs refused as ill-posed"
    );
    eprintln!(
        "{domain:?}: {done} designs, {refused} refused near the boundary of S, {} refused by the numerical acceptance policy",
        w.policy_refused
    );
    // Random pole lists put poles of A + BF next to poles of A + LC, whose double eigenvalues
    // in the loop are sensitive, and the continuous SISO n = 12 plants need eigenvector
    // conditions near 1e8, where the computed loop poles are off by up to O(1): such designs
    // are refused, but they must stay exceptions (seen: 1 of 90 discrete, 15 of 90 continuous).
    let allowed = if domain == Domain::Continuous {
        cases / 4
    } else {
        cases / 10
    };
    assert!(
        w.policy_refused <= allowed,
        "{} of {cases} designs refused by the acceptance policy",
        w.policy_refused
    );
    w
}

#[test]
fn discrete_designs_satisfy_theorem_2() {
    let w = sweep(Domain::Discrete(0.02), 1000, 90);
    eprintln!(
        "discrete: max rel |K(1)| {:.2e}, placed {:.2e}, closed loop {:.2e}, closed form vs LFT {:.2e}, max eigenvector condition {:.1e}",
        w.k_ss, w.placed, w.closed_loop, w.lft, w.kappa
    );
    assert!(w.k_ss < 1e-9);
}

#[test]
fn continuous_designs_satisfy_theorem_1() {
    let w = sweep(Domain::Continuous, 5000, 90);
    eprintln!(
        "continuous: max rel |K(0)| {:.2e}, placed {:.2e}, closed loop {:.2e}, closed form vs LFT {:.2e}, max eigenvector condition {:.1e}",
        w.k_ss, w.placed, w.closed_loop, w.lft, w.kappa
    );
    assert!(w.k_ss < 1e-9);
}

/// Eq. (7): with a constant operating point ỹ added to y, u → 0 for a stabilizing washout
/// controller — checked by simulating the loop, independently of the algebra.
#[test]
fn support_input_washes_out_in_simulation() {
    for seed in 0..10u64 {
        let mut r = rng(77 + seed);
        let p = plant(&mut r, 3, 1, 1, Domain::Discrete(0.02), seed % 2 == 0);
        if washout::existence(&p).map_or(true, |d| d < 0.05) {
            continue;
        }
        let spec = DesignSpec {
            state_feedback: StateFeedbackChoice::Poles(stable_poles(&mut r, 3, p.domain())),
            observer: ObserverChoice::Poles(stable_poles(&mut r, 3, p.domain())),
        };
        let Ok(d) = washout::design(&p, &spec) else { continue };
        let k = &d.controller;
        let (mut x, mut w) = (DVector::zeros(3), DVector::zeros(3));
        let offset = 0.7;
        let (mut u_last, mut y_last, mut u_scale) = (f64::NAN, f64::NAN, 0.0f64);
        for _ in 0..3000 {
            // y = C x + D u + ỹ, u = Ĉ w + D̂ y: solve the algebraic loop.
            let cx = (p.c() * &x)[0] + offset;
            let cw = (k.c() * &w)[0];
            let (dp, dk) = (p.d()[(0, 0)], k.d()[(0, 0)]);
            let u = (cw + dk * cx) / (1.0 - dk * dp);
            let y = cx + dp * u;
            x = p.a() * &x + p.b() * u;
            w = k.a() * &w + k.b() * y;
            u_last = u;
            y_last = y;
            u_scale = u_scale.max(cw.abs() + (dk * cx).abs());
        }
        // u is the difference of two terms of size u_scale that cancel at steady state.
        assert!(
            u_last.abs() < 1e-10 * u_scale.max(1.0),
            "seed {seed}: u did not wash out: {u_last:.3e} (terms {u_scale:.2e})"
        );
        assert!(
            (y_last - offset).abs() < 1e-10 * u_scale.max(1.0),
            "seed {seed}: y did not settle at the operating point: {y_last} vs {offset}, closed loop {:?}",
            d.diagnostics.closed_loop_poles
        );
    }
}

/// ‖K(1)‖ (discrete) or ‖K(0)‖ (continuous) of a controller relative to the two terms that
/// cancel, D̂ and Ĉ(I − Â)⁻¹B̂ (or −Ĉ Â⁻¹ B̂), by plain LU solves (not the library's check).
fn steady_state_gain_rel(k: &StateSpace) -> f64 {
    let n = k.nstates();
    let m = match k.domain() {
        Domain::Discrete(_) => DMatrix::identity(n, n) - k.a(),
        Domain::Continuous => -k.a().clone(),
    };
    let x = m.lu().solve(k.b()).expect("nonsingular");
    let term = k.c() * x;
    (k.d() + &term).norm() / (k.d().norm() + term.norm())
}

#[test]
fn lqr_and_kalman_designs_are_washout_and_stable() {
    for (dom, seed) in [(Domain::Discrete(0.05), 11u64), (Domain::Continuous, 12)] {
        let mut r = rng(seed);
        let p = plant(&mut r, 6, 2, 2, dom, true);
        washout::existence(&p).unwrap();
        let spec = DesignSpec {
            state_feedback: StateFeedbackChoice::Lqr {
                q: DMatrix::identity(6, 6),
                r: DMatrix::identity(2, 2),
            },
            observer: ObserverChoice::Kalman {
                qn: DMatrix::identity(6, 6),
                rn: DMatrix::identity(2, 2) * 0.1,
            },
        };
        let d = washout::design(&p, &spec).unwrap();
        assert!(d.diagnostics.closed_loop_stable);
        assert!(d.diagnostics.blocking_residual_rel < 1e-9);
        // Independently of the diagnostics: both gains stabilize, K has its blocking zero, and F
        // is the LQR gain (P from the closed-loop Lyapunov equation, then the optimality
        // condition).
        for m in [p.a() + p.b() * &d.f, p.a() + &d.l * p.c()] {
            assert!(
                eigvals(&m).unwrap().iter().all(|&z| dom.is_stable_pole(z)),
                "{dom:?}: not stabilizing"
            );
        }
        assert!(steady_state_gain_rel(&d.controller) < 1e-9, "{dom:?}: no blocking zero");
        let (a, b) = (p.a(), p.b());
        let ac = a + b * &d.f;
        let qf = DMatrix::identity(6, 6) + d.f.transpose() * &d.f;
        let optimal = match dom {
            Domain::Discrete(_) => {
                let pm = washout_core::mateqn::dlyap(&ac.transpose(), &qf).unwrap();
                -(DMatrix::identity(2, 2) + b.transpose() * &pm * b)
                    .try_inverse()
                    .unwrap()
                    * b.transpose()
                    * &pm
                    * a
            }
            Domain::Continuous => {
                let pm = washout_core::mateqn::lyap(&ac.transpose(), &qf).unwrap();
                -(b.transpose() * &pm)
            }
        };
        let err = (&optimal - &d.f).norm() / d.f.norm();
        assert!(err < 1e-7, "{dom:?}: F is not the LQR gain (relative error {err:.2e})");
        assert!(
            d.diagnostics.pole_mismatch.unwrap() < 1e-6,
            "{:?}",
            d.diagnostics.pole_mismatch
        );
        assert!(block_triangular_error(&p, &d.controller, &d.f, &d.l) < 1e-10);
    }
}

/// Modal design: unselected modes stay exactly where they were; selected ones get the damping.
#[test]
fn modal_design_moves_only_selected_modes() {
    // A lightly damped pair, a slow mode near z = 1 and a well-damped real mode, in random
    // coordinates.
    let dt = 0.02;
    let mut r = rng(5);
    let modes = DMatrix::from_row_slice(
        5,
        5,
        &[
            0.97, 0.20, 0.0, 0.0, 0.0, -0.20, 0.97, 0.0, 0.0, 0.0, 0.0, 0.0, 0.99, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0,
            0.0, 0.0, 0.0, 0.0, 1.04,
        ],
    );
    let t = randn(&mut r, 5, 5) + DMatrix::identity(5, 5) * 2.0;
    let a = &t * &modes * t.clone().try_inverse().unwrap();
    let p = StateSpace::discrete(a, randn(&mut r, 5, 1), randn(&mut r, 1, 5), DMatrix::zeros(1, 1), dt).unwrap();
    let select = ModeSelection {
        keep_near_steady_state: 0.03,
        max_damping: Some(0.3),
    };
    for target in [ModalTarget::Damping(0.6), ModalTarget::Lqr { q: 1.0, r: 1.0 }] {
        let spec = DesignSpec {
            state_feedback: StateFeedbackChoice::Modal(ModalSpec {
                select: select.clone(),
                target: target.clone(),
            }),
            observer: ObserverChoice::Modal(ModalSpec {
                select: select.clone(),
                target: target.clone(),
            }),
        };
        let d = washout::design(&p, &spec).unwrap();
        for m in [p.a() + p.b() * &d.f, p.a() + &d.l * p.c()] {
            let ev = eigvals(&m).unwrap();
            for kept in [0.99, 0.5] {
                let nearest = ev
                    .iter()
                    .map(|z| (z - C64::new(kept, 0.0)).norm())
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    nearest < 1e-9,
                    "{target:?}: kept mode {kept} moved by {nearest:.2e}; {ev:?}"
                );
            }
            for z in &ev {
                assert!(z.norm() < 1.0, "{target:?}: unstable {z}");
                if z.im.abs() > 1e-9 {
                    let (_, zeta) = washout::gains::damping(*z, p.domain());
                    assert!(zeta > 0.3, "{target:?}: pair {z} still lightly damped ({zeta:.3})");
                }
            }
        }
        // The controller is a washout controller: K(1) = 0, evaluated directly.
        assert!(
            steady_state_gain_rel(&d.controller) < 1e-9,
            "{target:?}: K(1) = {:.2e} relative",
            steady_state_gain_rel(&d.controller)
        );
    }
}

#[test]
fn rejections_of_design_md_section_1() {
    let dt = 0.02;
    // Pole at z = 1 exactly, and within 1e-10 of it.
    for eps in [0.0, 1e-10] {
        let p = StateSpace::discrete(
            DMatrix::from_row_slice(2, 2, &[1.0 - eps, 0.1, 0.0, 0.5]),
            DMatrix::from_row_slice(2, 1, &[0.0, 1.0]),
            DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            DMatrix::zeros(1, 1),
            dt,
        )
        .unwrap();
        match washout::existence(&p) {
            Err(Error::NoWashout { distance, .. }) => assert!((distance - eps).abs() < 1e-12),
            other => panic!("eps {eps}: {other:?}"),
        }
    }
    // Continuous: pole at s = 0.
    let pc = StateSpace::continuous(
        DMatrix::from_row_slice(1, 1, &[0.0]),
        DMatrix::identity(1, 1),
        DMatrix::identity(1, 1),
        DMatrix::zeros(1, 1),
    )
    .unwrap();
    assert!(matches!(washout::existence(&pc), Err(Error::NoWashout { .. })));

    let p = StateSpace::discrete(
        DMatrix::from_row_slice(2, 2, &[1.1, 0.1, 0.0, 0.5]),
        DMatrix::from_row_slice(2, 1, &[0.0, 1.0]),
        DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
        DMatrix::zeros(1, 1),
        dt,
    )
    .unwrap();
    let poles = |v: &[C64]| StateFeedbackChoice::Poles(v.to_vec());
    let obs = ObserverChoice::Poles(vec![C64::new(0.5, 0.0), C64::new(0.6, 0.0)]);
    let design = |sf| {
        washout::design(
            &p,
            &DesignSpec {
                state_feedback: sf,
                observer: obs.clone(),
            },
        )
    };
    assert!(matches!(
        design(poles(&[C64::new(1.2, 0.0), C64::new(0.5, 0.0)])),
        Err(Error::UnstablePole { .. })
    ));
    assert!(matches!(
        design(poles(&[C64::new(0.5, 0.2), C64::new(0.5, 0.1)])),
        Err(Error::NonConjugate(_))
    ));
    // A diagonal A with B = [0; 1]: the mode at 1.1 is uncontrollable and the request moves it.
    let pu = StateSpace::discrete(
        DMatrix::from_row_slice(2, 2, &[1.1, 0.0, 0.0, 0.5]),
        DMatrix::from_row_slice(2, 1, &[0.0, 1.0]),
        DMatrix::from_row_slice(1, 2, &[1.0, 1.0]),
        DMatrix::zeros(1, 1),
        dt,
    )
    .unwrap();
    let e = washout::design(
        &pu,
        &DesignSpec {
            state_feedback: poles(&[C64::new(0.3, 0.0), C64::new(0.4, 0.0)]),
            observer: obs.clone(),
        },
    );
    // Unstable and uncontrollable: no gain stabilizes it, whatever is requested.
    assert!(
        matches!(&e, Err(Error::NotStabilizing(m)) if m.contains("1.100000") && m.contains("uncontrollable")),
        "{e:?}"
    );
    // Stable but uncontrollable (0.5 with B = [1; 0]), and the request moves it.
    let ps = StateSpace::discrete(
        DMatrix::from_row_slice(2, 2, &[1.1, 0.0, 0.0, 0.5]),
        DMatrix::from_row_slice(2, 1, &[1.0, 0.0]),
        DMatrix::from_row_slice(1, 2, &[1.0, 1.0]),
        DMatrix::zeros(1, 1),
        dt,
    )
    .unwrap();
    let e = washout::design(
        &ps,
        &DesignSpec {
            state_feedback: poles(&[C64::new(0.3, 0.0), C64::new(0.4, 0.0)]),
            observer: obs.clone(),
        },
    );
    assert!(matches!(e, Err(Error::CannotMove { .. })), "{e:?}");
    // Gains that do not stabilize.
    let e = washout::design(
        &p,
        &DesignSpec {
            state_feedback: StateFeedbackChoice::Gain(DMatrix::zeros(1, 2)),
            observer: obs.clone(),
        },
    );
    assert!(matches!(e, Err(Error::NotStabilizing(_))), "{e:?}");
    // Wrong shapes.
    assert!(matches!(
        washout::from_gains(&p, &DMatrix::zeros(2, 2), &DMatrix::zeros(2, 1)),
        Err(Error::Dimension(_))
    ));
    // I + Q'D singular: Q' = F (I − A)⁻¹ L is a scalar here; choose D = −1/Q'.
    let f = DMatrix::from_row_slice(1, 2, &[-2.0, -1.0]);
    let l = DMatrix::from_row_slice(2, 1, &[-0.5, -0.2]);
    let q = washout::q_matrix(&p, &f, &l).unwrap()[(0, 0)];
    let (a, b, c, _, _) = p.clone().into_parts();
    let pd = StateSpace::discrete(a, b, c, DMatrix::from_element(1, 1, -1.0 / q), dt).unwrap();
    assert!(matches!(
        washout::from_gains(&pd, &f, &l),
        Err(Error::NearlySingular { what: "I + Q'D", .. })
    ));
}

/// The stand-alone pendulum of docs/plant.md: a stabilizing washout controller must itself be
/// unstable with an odd number of real poles above 1 (det(I − A_d) < 0).
#[test]
fn pendulum_alone_needs_an_unstable_washout_controller() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../examples/pendulum.json")).unwrap();
    let p = washout_core::format::ModelFile::from_json(&text).unwrap().system;
    let n = p.nstates();
    assert!((DMatrix::identity(n, n) - p.a()).determinant() < 0.0);
    let spec = DesignSpec {
        state_feedback: StateFeedbackChoice::Poles(vec![C64::new(0.9, 0.0), C64::new(0.85, 0.0)]),
        observer: ObserverChoice::Poles(vec![C64::new(0.8, 0.0), C64::new(0.75, 0.0)]),
    };
    let d = washout::design(&p, &spec).unwrap();
    assert!(d.diagnostics.closed_loop_stable);
    let above = d
        .diagnostics
        .controller_poles
        .iter()
        .filter(|z| z.im.abs() < 1e-12 && z.re > 1.0)
        .count();
    assert_eq!(above % 2, 1, "controller poles {:?}", d.diagnostics.controller_poles);
}

#[test]
fn baselines_are_washout_controllers_and_damp_a_resonance() {
    let dt = 0.02;
    // A lightly damped resonance (ζ = 0.02, 1 Hz) — the shape of a manual control loop.
    let wn = 2.0 * std::f64::consts::PI;
    let zeta = 0.02;
    let pc = StateSpace::continuous(
        DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -wn * wn, -2.0 * zeta * wn]),
        DMatrix::from_row_slice(2, 1, &[0.0, wn * wn]),
        DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
        DMatrix::zeros(1, 1),
    )
    .unwrap();
    let p = pc.c2d(dt, washout_core::lti::Discretization::Zoh).unwrap();
    let rho0 = p.poles().unwrap().iter().map(|z| z.norm()).fold(0.0, f64::max);
    let wf = baselines::design_washout_filter(&p).unwrap();
    let dfc = baselines::design_delayed_feedback(&p, 5).unwrap();
    for (name, b) in [("washout filter", &wf), ("delayed feedback", &dfc)] {
        assert!(washout::check(&b.controller).unwrap().is_washout, "{name}");
        assert!(
            b.stabilizing && b.objective < rho0 - 1e-3,
            "{name}: spectral radius {} vs open loop {rho0}",
            b.objective
        );
    }
    // The structure of (9): B̂ = I − Â, D̂ = −Ĉ.
    let k = &wf.controller;
    assert!((k.b() - (DMatrix::identity(1, 1) - k.a())).norm() < 1e-15);
    assert!((k.d() + k.c()).norm() < 1e-15);
    // Delayed feedback: u(k) = K'(y(k−d) − y(k)) on an impulse.
    let kd = baselines::delayed_feedback(DMatrix::from_element(1, 1, 2.0), 3, dt).unwrap();
    let mut imp = DMatrix::zeros(6, 1);
    imp[(0, 0)] = 1.0;
    let (u, _) = kd.simulate(&imp, None).unwrap();
    assert_eq!(
        u.column(0).iter().copied().collect::<Vec<_>>(),
        vec![-2.0, 0.0, 0.0, 2.0, 0.0, 0.0]
    );
}

fn pendulum_design(state: [f64; 2], observer: [f64; 2]) -> (StateSpace, washout::WashoutDesign) {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../examples/pendulum.json")).unwrap();
    let p = washout_core::format::ModelFile::from_json(&text).unwrap().system;
    let real = |v: [f64; 2]| v.iter().map(|&x| C64::new(x, 0.0)).collect();
    let spec = DesignSpec {
        state_feedback: StateFeedbackChoice::Poles(real(state)),
        observer: ObserverChoice::Poles(real(observer)),
    };
    let d = washout::design(&p, &spec).unwrap();
    (p, d)
}

/// Each limit of the acceptance policy fires on its own quantity, at its threshold, with the
/// numbers in the typed reason.
#[test]
fn acceptance_policy_limits() {
    use acceptance::{assess, Policy, Rejection, Warning};
    let (p, d) = pendulum_design([0.95, 0.94], [0.95, 0.9]);
    let numerical = Policy::numerical();
    let base = assess(&p, &d.diagnostics, Some((&d.f, &d.l)), &numerical);
    assert!(base.accepted() && base.warnings.is_empty(), "{base:?}");
    let with = |edit: &dyn Fn(&mut washout::Diagnostics), policy: &Policy| {
        let mut g = d.diagnostics.clone();
        edit(&mut g);
        assess(&p, &g, Some((&d.f, &d.l)), policy)
    };
    // Modulus margin: refused below the limit, accepted at it; warned below 0.2.
    let mut strict = Policy::numerical();
    strict.min_modulus_margin = 0.3;
    let v = with(&|g| g.margins.modulus_margin = 0.299, &strict);
    assert!(
        matches!(v.rejections[..], [Rejection::ModulusMargin { margin, limit, .. }] if margin == 0.299 && limit == 0.3),
        "{v:?}"
    );
    assert!(with(&|g| g.margins.modulus_margin = 0.3, &strict).accepted());
    let v = with(&|g| g.margins.modulus_margin = 0.19, &numerical);
    assert!(
        v.accepted() && matches!(v.warnings[..], [Warning::LowModulusMargin { .. }]),
        "{v:?}"
    );
    // Controller poles: 1 − |z| against the limit.
    let mut strict = Policy::numerical();
    strict.min_controller_stability_margin = Some(0.005);
    let v = with(&|g| g.controller_poles = vec![C64::new(0.0, 0.996)], &strict);
    assert!(
        matches!(v.rejections[..], [Rejection::ControllerPole { margin, .. }] if (margin - 0.004).abs() < 1e-12),
        "{v:?}"
    );
    assert!(with(&|g| g.controller_poles = vec![C64::new(0.0, 0.994)], &strict).accepted());
    // Peak gain: strictly below the limit.
    let mut strict = Policy::numerical();
    strict.max_peak_gain = 50.0;
    assert!(matches!(
        with(&|g| g.peak_gain = 50.0, &strict).rejections[..],
        [Rejection::PeakGain { .. }]
    ));
    assert!(with(&|g| g.peak_gain = 49.9, &strict).accepted());
    // Blocking zero, unless the policy is for a controller without one.
    let v = with(&|g| g.blocking_residual_rel = 2e-9, &numerical);
    assert!(
        matches!(v.rejections[..], [Rejection::BlockingResidual { .. }]),
        "{v:?}"
    );
    assert!(with(
        &|g| g.blocking_residual_rel = 2e-9,
        &numerical.clone().without_blocking_zero()
    )
    .accepted());
    // An unstable closed-loop pole, and the worst one is named.
    let v = with(
        &|g| g.closed_loop_poles = vec![C64::new(1.01, 0.0), C64::new(-1.2, 0.0), C64::new(0.5, 0.0)],
        &numerical,
    );
    assert!(
        matches!(v.rejections[0], Rejection::ClosedLoopUnstable { pole } if pole.re == -1.2),
        "{v:?}"
    );
    // Pole mismatch: by the backward error of the loop's block structure; by cluster means,
    // which — while the structure holds — says the poles cannot be verified (a non-normal
    // loop), and otherwise that they are missed.
    let v = with(&|g| g.structure_residual = Some(2e-6), &numerical);
    assert!(
        matches!(v.rejections[..], [Rejection::PoleMismatch { mismatch, .. }] if mismatch == 2e-6),
        "{v:?}"
    );
    let v = with(&|g| g.pole_cluster_mismatch = Some(2e-6), &numerical);
    assert!(
        matches!(v.rejections[..], [Rejection::UnverifiablePoles { mismatch, loop_norm, .. }]
            if mismatch == 2e-6 && loop_norm == d.diagnostics.closed_loop_norm),
        "{v:?}"
    );
    let v = with(
        &|g| {
            g.pole_cluster_mismatch = Some(3e-6);
            g.structure_residual = Some(2e-6);
        },
        &numerical,
    );
    assert!(
        matches!(v.rejections[..], [Rejection::PoleMismatch { .. }, Rejection::PoleMismatch { mismatch, .. }] if mismatch == 3e-6),
        "{v:?}"
    );
    // The real numbers of this design are far inside every limit.
    assert!(d.diagnostics.structure_residual.unwrap() < 1e-12);
    assert!(d.diagnostics.pole_cluster_mismatch.unwrap() < 1e-12);
}

/// The weight back-off: weights start/factorᵏ in order, stops at the first design that passes
/// the policy and the extra check, and logs every attempt with its typed outcome.
#[test]
fn acceptance_back_off_log() {
    use acceptance::{back_off, BackOff, Outcome, Policy, Rejection};
    let (p, good) = pendulum_design([0.95, 0.94], [0.95, 0.9]);
    let design = |w: f64| -> washout_core::Result<washout::WashoutDesign> {
        if w > 0.2 {
            Err(Error::Invalid(format!("weight {w} too large")))
        } else {
            Ok(good.clone())
        }
    };
    let extra = |_: &washout::WashoutDesign| -> Option<Rejection> { None };
    let r = back_off(&p, &design, &Policy::numerical(), &extra, BackOff::default());
    let weights: Vec<f64> = r.attempts.iter().map(|a| a.weight).collect();
    assert_eq!(weights, vec![1.0, 1.0 / 3.0, 1.0 / 9.0]);
    assert!(matches!(r.attempts[0].outcome, Outcome::Failed(Error::Invalid(_))));
    assert_eq!(r.attempts[2].outcome, Outcome::Accepted);
    assert!(r.design.is_some());
    // An extra check that refuses everything: all attempts logged, the reason kept.
    let never = |_: &washout::WashoutDesign| {
        Some(Rejection::UnstableOnValidation {
            model: "half".into(),
            pole: C64::new(1.1, 0.0),
        })
    };
    let r = back_off(&p, &design, &Policy::numerical(), &never, BackOff::default());
    assert!(r.design.is_none());
    assert_eq!(r.attempts.len(), 9);
    assert!(matches!(r.last_rejection(), Some(Rejection::UnstableOnValidation { model, .. }) if model == "half"));
}

/// The well-posedness decisions do not depend on how the plant's states are scaled: the same
/// (F, L) in scaled coordinates give the same controller transfer function, and a loop that is
/// ill-posed (1 + QD ≈ 0, continuous, one input) is refused in every scaling.
#[test]
fn well_posedness_is_scale_invariant_and_absolute() {
    let (p, d) = pendulum_design([0.9, 0.85], [0.8, 0.75]);
    let dt = p.dt().unwrap();
    for k in [4.0f64, -4.0, 8.0] {
        let t = DMatrix::from_diagonal(&DVector::from_vec(vec![10f64.powf(k), 10f64.powf(-k)]));
        let ti = t.clone().try_inverse().unwrap();
        let ps = StateSpace::discrete(&t * p.a() * &ti, &t * p.b(), p.c() * &ti, p.d().clone(), dt).unwrap();
        let ks = washout::from_gains(&ps, &(&d.f * &ti), &(&t * &d.l)).unwrap();
        let z = C64::new(0.3, 0.7);
        let (g0, g1) = (d.controller.eval(z).unwrap(), ks.eval(z).unwrap());
        assert!(
            (g0[(0, 0)] - g1[(0, 0)]).norm() < 1e-8 * g0[(0, 0)].norm(),
            "scale 1e{k}: {g0} vs {g1}"
        );
    }
    // Continuous, one input: choose D so that 1 + QD = 1e-12 with Q = −F A⁻¹ L.
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -2.0, -0.3]);
    let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    let c = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    let f = DMatrix::from_row_slice(1, 2, &[-1.0, -2.0]);
    let l = DMatrix::from_row_slice(2, 1, &[-3.0, -1.0]);
    let q = -(&f * a.clone().try_inverse().unwrap() * &l)[(0, 0)];
    let dd = DMatrix::from_element(1, 1, (1e-12 - 1.0) / q);
    for k in [0.0f64, 3.0, -3.0] {
        let t = DMatrix::from_diagonal(&DVector::from_vec(vec![10f64.powf(k), 10f64.powf(-k)]));
        let ti = t.clone().try_inverse().unwrap();
        let pc = StateSpace::continuous(&t * &a * &ti, &t * &b, &c * &ti, dd.clone()).unwrap();
        let e = washout::from_gains(&pc, &(&f * &ti), &(&t * &l));
        assert!(
            matches!(&e, Err(Error::NearlySingular { what: "I + QD", sigma_min, .. }) if *sigma_min < 1e-11),
            "scale 1e{k}: {e:?}"
        );
    }
}
