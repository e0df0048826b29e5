//! The double blocking zero (`washout::double`) and the H2 design (`washout::h2`), checked
//! against properties computed independently of the code under test: K(z) evaluated near
//! z = 1 for K′(1), the closed loop formed by the generic interconnection for the cost and the
//! poles, a time-domain ramp response, the impulse response's energy for J, and central
//! finite differences for the gradient.

use crate::common::*;
use nalgebra::DMatrix;
use washout_core::linalg::{eigvals, pole_distance};
use washout_core::washout::h2::{self, Blocking, Disturbance};
use washout_core::washout::{self, acceptance, double, gains, ObserverChoice, StateFeedbackChoice};
use washout_core::{Domain, StateSpace, C64};

/// A seeded discrete SISO/MIMO plant with placed F, L and a disturbance model (K with
/// A − KC stable, Σ positive definite).
fn case(
    seed: u64,
    n: usize,
    ni: usize,
    no: usize,
    with_d: bool,
) -> (StateSpace, DMatrix<f64>, DMatrix<f64>, Disturbance) {
    let mut r = rng(seed);
    let dom = Domain::Discrete(0.02);
    let p = plant(&mut r, n, ni, no, dom, with_d);
    let f = gains::state_feedback(&p, &StateFeedbackChoice::Poles(stable_poles(&mut r, n, dom))).unwrap();
    let l = gains::observer(&p, &ObserverChoice::Poles(stable_poles(&mut r, n, dom))).unwrap();
    let kl = gains::observer(&p, &ObserverChoice::Poles(stable_poles(&mut r, n, dom))).unwrap();
    let s = randn(&mut r, no, no);
    let dist = Disturbance {
        k: -kl,
        noise_cov: &s * s.transpose() + DMatrix::identity(no, no) * 0.1,
    };
    (p, f, l, dist)
}

fn k_at(k: &StateSpace, z: f64) -> DMatrix<f64> {
    k.eval(C64::new(z, 0.0)).unwrap().map(|c| c.re)
}

#[test]
fn the_double_zero_controller_blocks_z_1_twice_and_places_the_poles() {
    for seed in 0..12u64 {
        let (ni, no) = [(1, 1), (2, 1), (1, 2), (2, 2)][seed as usize % 4];
        let (p, f, l, _) = case(seed, 4, ni, no, seed % 3 == 0);
        let k = double::from_gains(&p, &f, &l).unwrap();
        assert_eq!(k.nstates(), 4 + no);
        // K(1) = 0, and K(1 + d) shrinks like d² (double zero), not like d (single zero):
        // halving d divides ‖K(1 + d)‖ by 4. Independent of `double::check`.
        let scale = k.d().norm() + k_at(&k, 1.5).norm();
        assert!(
            k_at(&k, 1.0).norm() <= 1e-9 * scale,
            "seed {seed}: K(1) = {}",
            k_at(&k, 1.0)
        );
        // d well inside the distance of the controller's nearest pole to z = 1.
        let order = |k: &StateSpace| {
            let near = k
                .poles()
                .unwrap()
                .iter()
                .map(|z| (z - C64::new(1.0, 0.0)).norm())
                .fold(1.0, f64::min);
            let d = 1e-3 * near;
            (k_at(k, 1.0 + 2.0 * d).norm() / k_at(k, 1.0 + d).norm()).log2()
        };
        let o2 = order(&k);
        assert!((o2 - 2.0).abs() < 0.05, "seed {seed}: K(1 + d) ~ d^{o2:.3}, not d^2");
        let single = washout::from_gains(&p, &f, &l).unwrap();
        let o1 = order(&single);
        assert!(
            (o1 - 1.0).abs() < 0.05,
            "seed {seed}: the single zero goes like d^{o1:.3}"
        );
        let chk = double::check(&k).unwrap();
        assert!(chk.is_double, "seed {seed}: {chk:?}");
        assert!(!double::check(&single).unwrap().is_double);
        // Closed-loop poles from the generic interconnection.
        let cl = p.closed_loop_with(&k).unwrap().poles().unwrap();
        let predicted = double::predicted_poles(&p, &f, &l).unwrap();
        let dist = pole_distance(&predicted, &cl);
        assert!(dist < 1e-6, "seed {seed}: closed-loop poles off by {dist:.2e}");
    }
}

/// Under a ramp on the output (the operating point ỹ(k) = c k), u → K′(1) c for the single
/// zero and → 0 for the double zero: simulated, not computed from K′(1).
#[test]
fn a_ramping_operating_point_leaves_no_bias_with_the_double_zero() {
    for seed in [1u64, 5, 9] {
        let (p, f, l, _) = case(seed, 3, 1, 1, false);
        for (k, double_zero) in [
            (washout::from_gains(&p, &f, &l).unwrap(), false),
            (double::from_gains(&p, &f, &l).unwrap(), true),
        ] {
            let (n, nk) = (p.nstates(), k.nstates());
            let (mut x, mut w) = (DMatrix::<f64>::zeros(n, 1), DMatrix::<f64>::zeros(nk, 1));
            let c = 1e-3;
            let mut u = DMatrix::zeros(1, 1);
            for step in 0..4000 {
                // y = C x + ỹ (D = 0), u = Ĉ w + D̂ y.
                let y = p.c() * &x + DMatrix::from_element(1, 1, c * step as f64);
                u = k.c() * &w + k.d() * &y;
                x = p.a() * &x + p.b() * &u;
                w = k.a() * &w + k.b() * &y;
            }
            let kp = (k_at(&k, 1.0 + 1e-5) - k_at(&k, 1.0 - 1e-5)) / 2e-5;
            if double_zero {
                assert!(
                    u[(0, 0)].abs() < 1e-6 * (1.0 + kp.norm()),
                    "seed {seed}: u = {}",
                    u[(0, 0)]
                );
            } else {
                let expect = kp[(0, 0)] * c;
                assert!(
                    (u[(0, 0)] - expect).abs() <= 1e-3 * expect.abs().max(1e-12),
                    "seed {seed}: u = {} against K'(1) c = {expect}",
                    u[(0, 0)]
                );
            }
        }
    }
}

/// J of the Youla form equals J of the realized controller through the generic loop, and the
/// truncated energy of the loop's impulse responses (y and u driven by e with covariance Σ).
#[test]
fn the_cost_is_the_closed_loop_variance() {
    for seed in 0..8u64 {
        let (ni, no) = [(1, 1), (2, 1), (1, 2), (2, 2)][seed as usize % 4];
        let (p, f, l, dist) = case(seed + 40, 4, ni, no, seed % 2 == 1);
        let rho = 0.3;
        for b in [Blocking::None, Blocking::Single, Blocking::Double] {
            let prob = h2::Problem::new(&p, &dist, rho, b).unwrap();
            let j = prob.cost(&f, &l).unwrap();
            let k = prob.controller(&f, &l).unwrap();
            let jl = h2::loop_cost(&p, &dist, rho, &k).unwrap();
            assert!(
                (j.total - jl.total).abs() <= 1e-8 * j.total,
                "seed {seed} {b:?}: Youla {} loop {}",
                j.total,
                jl.total
            );
            // Impulse responses of the loop from e = Σ^{1/2} δ: Σ_k ‖h(k)‖².
            let cl = p.closed_loop_with(&k).unwrap();
            let (nc, m, r) = (cl.nstates(), no, ni);
            let sqrt = dist.noise_cov.clone().cholesky().unwrap().l();
            // Closed loop driven by e: x gets K e on top of the loop's input u-channel B.
            let (acl, mut xb) = (cl.a().clone(), DMatrix::<f64>::zeros(nc, m));
            // Build the e-input map by the interconnection with the disturbance as an output
            // disturbance and a state disturbance: y = C x + D u + e, x⁺ = A x + B u + K e.
            let kd = k.d();
            let imdd = DMatrix::<f64>::identity(r, r) - kd * p.d();
            let g = imdd.try_inverse().unwrap();
            let e_m = (DMatrix::<f64>::identity(m, m) - p.d() * kd).try_inverse().unwrap();
            xb.view_mut((0, 0), (p.nstates(), m))
                .copy_from(&(p.b() * &g * kd + &dist.k));
            xb.view_mut((p.nstates(), 0), (k.nstates(), m))
                .copy_from(&(k.b() * &e_m));
            let cy = cl.c().clone();
            // u = G (D̂ C x + Ĉ w) + G D̂ e.
            let mut cu = DMatrix::zeros(r, nc);
            cu.view_mut((0, 0), (r, p.nstates())).copy_from(&(&g * kd * p.c()));
            cu.view_mut((0, p.nstates()), (r, k.nstates())).copy_from(&(&g * k.c()));
            let (dy, du) = (e_m.clone(), &g * kd);
            let mut energy = (&dy * &sqrt).norm_squared() + rho * (&du * &sqrt).norm_squared();
            let mut state = &xb * &sqrt;
            for _ in 0..20000 {
                energy += (&cy * &state).norm_squared() + rho * (&cu * &state).norm_squared();
                state = &acl * &state;
                if state.norm() < 1e-14 {
                    break;
                }
            }
            assert!(
                (energy - j.total).abs() <= 1e-6 * j.total,
                "seed {seed} {b:?}: impulse energy {energy} against J {}",
                j.total
            );
        }
    }
}

#[test]
fn the_gradient_matches_central_differences() {
    for seed in 0..6u64 {
        let (ni, no) = [(1, 1), (2, 1), (1, 2)][seed as usize % 3];
        let (p, f, l, dist) = case(seed + 80, 4, ni, no, seed % 2 == 0);
        for b in [Blocking::None, Blocking::Single, Blocking::Double] {
            let prob = h2::Problem::new(&p, &dist, 0.5, b).unwrap();
            let (_, gf, gl) = prob.cost_and_gradient(&f, &l).unwrap();
            let mut worst = 0.0f64;
            let scale = gf.norm() + gl.norm();
            for which in 0..2 {
                let (rows, cols) = if which == 0 { f.shape() } else { l.shape() };
                for i in 0..rows {
                    for j in 0..cols {
                        let h = 1e-6;
                        let (mut fp, mut lp) = (f.clone(), l.clone());
                        let (mut fm, mut lm) = (f.clone(), l.clone());
                        if which == 0 {
                            fp[(i, j)] += h;
                            fm[(i, j)] -= h;
                        } else {
                            lp[(i, j)] += h;
                            lm[(i, j)] -= h;
                        }
                        let fd = (prob.cost(&fp, &lp).unwrap().total - prob.cost(&fm, &lm).unwrap().total) / (2.0 * h);
                        let an = if which == 0 { gf[(i, j)] } else { gl[(i, j)] };
                        worst = worst.max((fd - an).abs() / scale);
                    }
                }
            }
            assert!(
                worst < 1e-5,
                "seed {seed} {b:?}: gradient off by {worst:.2e} (relative)"
            );
        }
    }
}

/// The design descends from every admissible start, stays admissible, and ends where no
/// coordinate step of the gains lowers J while staying stable (a local minimum, or the policy's
/// boundary).
#[test]
fn the_design_improves_on_its_starts_within_the_policy() {
    for seed in 0..4u64 {
        let (p, f, l, dist) = case(seed + 120, 4, 1, 1, false);
        for b in [Blocking::Single, Blocking::Double, Blocking::None] {
            let spec = h2::Spec::new(0.1, b).with_policy(acceptance::Policy::numerical());
            let mut starts = vec![h2::Start {
                name: "placed".into(),
                f: f.clone(),
                l: l.clone(),
            }];
            if let Ok(s) = h2::lqr_start(&p, &dist, 0.1) {
                starts.push(s);
            }
            let d = h2::design(&p, &dist, &spec, &starts).unwrap();
            for s in &d.starts {
                if let (Some(c0), Some(c1)) = (s.start_cost, s.cost) {
                    assert!(
                        c1.total <= c0.total,
                        "seed {seed} {b:?}: {} rose from {} to {}",
                        s.name,
                        c0.total,
                        c1.total
                    );
                }
            }
            let prob = h2::Problem::new(&p, &dist, 0.1, b).unwrap();
            let (_, _, verdict) = prob.assess(&d.f, &d.l, &spec.policy).unwrap();
            assert!(verdict.accepted(), "seed {seed} {b:?}: {:?}", verdict.rejections);
            let radius = eigvals(&(p.a() + p.b() * &d.f))
                .unwrap()
                .iter()
                .chain(eigvals(&(p.a() + &d.l * p.c())).unwrap().iter())
                .map(|z| z.norm())
                .fold(0.0, f64::max);
            assert!(radius < 1.0);
            // Never worse than the best admissible start.
            let best_start = d
                .starts
                .iter()
                .filter_map(|s| s.start_cost)
                .map(|c| c.total)
                .fold(f64::INFINITY, f64::min);
            assert!(d.cost.total <= best_start, "seed {seed} {b:?}");
        }
    }
}

#[test]
fn bad_disturbance_models_are_refused_with_the_quantity() {
    let (p, _, l, dist) = case(3, 3, 1, 1, false);
    let bad_k = Disturbance {
        k: DMatrix::zeros(2, 1),
        noise_cov: dist.noise_cov.clone(),
    };
    let e = h2::Problem::new(&p, &bad_k, 0.1, Blocking::Single)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("innovation gain K is 2x1"), "{e}");
    let neg = Disturbance {
        k: dist.k.clone(),
        noise_cov: DMatrix::from_element(1, 1, -1.0),
    };
    let e = h2::Problem::new(&p, &neg, 0.1, Blocking::Single)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("not positive semidefinite"), "{e}");
    let e = h2::Problem::new(&p, &dist, -1.0, Blocking::Single)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("effort weight"), "{e}");
    // An unstable A + BF: J is infinite, said so.
    let prob = h2::Problem::new(&p, &dist, 0.1, Blocking::Single).unwrap();
    let e = prob
        .cost(&DMatrix::from_element(1, 3, 1e3), &l)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("spectral radius"), "{e}");
}

/// Against `tests/fixtures/h2_ref.json` (written by `tests/fixtures/gen_h2.py`: numpy/scipy,
/// from the formulas of docs/optimal-design.md, not from this code): J of every family at the
/// placed gains, the controllers' frequency responses (realization independent), and the
/// scipy BFGS optimum of the single-zero J from the same start.
#[test]
fn costs_controllers_and_optimum_match_scipy() {
    use crate::common::json_matrix as mat;
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/h2_ref.json")).unwrap();
    let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut worst = (0.0f64, 0.0f64);
    let mut worst_interior = 0usize;
    for (i, c) in doc["cases"].as_array().unwrap().iter().enumerate() {
        let p = StateSpace::discrete(
            mat(&c["a"]),
            mat(&c["b"]),
            mat(&c["c"]),
            mat(&c["d"]),
            c["dt"].as_f64().unwrap(),
        )
        .unwrap();
        let dist = Disturbance {
            k: mat(&c["k"]),
            noise_cov: mat(&c["noise_cov"]),
        };
        let (f, l, rho) = (mat(&c["f"]), mat(&c["l"]), c["rho"].as_f64().unwrap());
        let zs: Vec<C64> = c["z"]
            .as_array()
            .unwrap()
            .iter()
            .map(|z| C64::new(z[0].as_f64().unwrap(), z[1].as_f64().unwrap()))
            .collect();
        for (name, b) in [
            ("single", Blocking::Single),
            ("double", Blocking::Double),
            ("none", Blocking::None),
        ] {
            let r = &c[name];
            let want = r["cost"].as_f64().unwrap();
            let prob = h2::Problem::new(&p, &dist, rho, b).unwrap();
            let got = prob.cost(&f, &l).unwrap().total;
            let k = prob.controller(&f, &l).unwrap();
            let via_loop = h2::loop_cost(&p, &dist, rho, &k).unwrap().total;
            let e = ((got - want).abs() / want).max((via_loop - want).abs() / want);
            worst.0 = worst.0.max(e);
            assert!(
                e < 1e-8,
                "case {i} {name}: J {got} / loop {via_loop} against scipy {want}"
            );
            assert_eq!(k.nstates() as u64, r["states"].as_u64().unwrap());
            for (j, z) in zs.iter().enumerate() {
                let re = mat(&r["response_re"][j]);
                let im = mat(&r["response_im"][j]);
                let ours = k.eval(*z).unwrap();
                let scale = re.norm() + im.norm();
                let diff = (ours.map(|v| v.re) - &re).norm() + (ours.map(|v| v.im) - &im).norm();
                assert!(
                    diff <= 1e-8 * scale.max(1e-12) || diff < 1e-12,
                    "case {i} {name} z {z}: K differs by {diff:.2e}"
                );
            }
        }
        // The descent from the placed gains reaches scipy's BFGS optimum (or lower).
        let opt = c["single"]["optimum"].as_f64().unwrap();
        let spec = h2::Spec::new(rho, Blocking::Single)
            .with_policy(acceptance::Policy::numerical())
            .with_iterations(2000);
        let start = h2::Start {
            name: "placed".into(),
            f: f.clone(),
            l: l.clone(),
        };
        let d = h2::design(&p, &dist, &spec, &[start]).unwrap();
        let rel = (d.cost.total - opt) / opt;
        worst.1 = worst.1.max(rel);
        println!(
            "case {i}: ours {:.6e}, scipy BFGS {opt:.6e} ({rel:+.2e}), start {:.6e}, {} iterations",
            d.cost.total,
            c["single"]["cost"].as_f64().unwrap(),
            d.starts[0].iterations
        );
        // Where the descent ends on the design's stability limit (a constrained optimum) it
        // stops there; elsewhere it must reach scipy's optimum.
        let prob = h2::Problem::new(&p, &dist, rho, Blocking::Single).unwrap();
        let on_limit = prob.radius(&d.f, &d.l).unwrap() > 1.0 - h2::STABILITY_MARGIN - 1e-9;
        assert!(
            rel < 1e-3 || (on_limit && rel < 0.05),
            "case {i}: our optimum {} against scipy's {opt} (on the stability limit: {on_limit})",
            d.cost.total
        );
        worst_interior += usize::from(!on_limit && rel >= 1e-3);
    }
    println!(
        "largest J difference {:.2e}, largest optimum excess {:+.2e}",
        worst.0, worst.1
    );
    assert_eq!(worst_interior, 0);
}
