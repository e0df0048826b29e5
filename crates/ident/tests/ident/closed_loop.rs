//! Closed-loop identification accuracy, small version of `examples/montecarlo.rs`: fixed-seed
//! runs of case 1 (Verhaegen's closed-loop example, N = 1200; 20 runs) and case 3 (washout
//! controller, N = 3000; 10 runs); SSARX must show no bias beyond a loose multiple of its
//! Monte Carlo standard error while the open-loop CVA on the same data does, and on case 3 a
//! clearly smaller pole error than CVA; SSARX's prediction-error refinement must show neither
//! bias nor a larger pole error.
//!
//! Where the bounds come from (the example's 50-run Monte Carlo, and 40 independent seed sets
//! of the sizes used here): CVA's pole bias on these loops is an asymptotic feedback effect —
//! 17 (case 1) and 65 (case 3) standard errors at 50 runs, 57 and 189 with 10× the data, the
//! bias itself unchanged — and it was ≥ 6.7 standard errors in all 40 twenty-run sets of case
//! 1 and ≥ 15.6 in all 40 ten-run sets of case 3; SSARX's is a finite-sample O(1/N) effect,
//! ≤ 4.6 standard errors over the same sets. A pure-noise statistic √(t_re² + t_im²) with t ~
//! t₉ exceeds 6 with probability < 1e-3 (less for t₁₉), so the SSARX bound 6 is loose, and it
//! separates the two methods: CVA fails it. The RMS-error ratio SSARX/CVA was ≤ 0.33 on case 3
//! over its 40 sets (0.25 at 50 runs): the bound 0.6 demands a clear win. On case 1 the CVA
//! of `subspace::open_loop` (A from the shift invariance of the observability matrix) has a
//! smaller variance than SSARX, which offsets its bias at N = 1200: the ratio was 0.70 at 50
//! runs and ≤ 0.99 over the 40 twenty-run sets, so there the bound 1.15 only asks that SSARX
//! be not worse.

use washout_ident::benchmarks;

use benchmarks::{Case, Estimator, MethodResult};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use washout_core::C64;
use washout_ident::subspace::Method;

fn normal_stream(seed: u64) -> impl FnMut() -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut spare: Option<f64> = None;
    move || {
        if let Some(z) = spare.take() {
            return z;
        }
        let u1 = 1.0 - rng.random::<f64>();
        let u2: f64 = rng.random();
        let rad = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * std::f64::consts::PI * u2).sin_cos();
        spare = Some(rad * s);
        rad * c
    }
}

fn run(case: &Case, seed: u64, runs: usize) -> (MethodResult, MethodResult, MethodResult) {
    let ssarx = |c: &Case, u: &DMatrix<f64>, y: &DMatrix<f64>| benchmarks::estimate_poles(Method::Ssarx, c, u, y);
    let refined = |c: &Case, u: &DMatrix<f64>, y: &DMatrix<f64>| benchmarks::estimate_refined_poles(c, u, y);
    let cva = |c: &Case, u: &DMatrix<f64>, y: &DMatrix<f64>| benchmarks::estimate_poles(Method::Cva, c, u, y);
    let estimators: [Estimator<'_>; 3] = [("SSARX", &ssarx), ("SSARX+PEM", &refined), ("CVA", &cva)];
    let mut res = benchmarks::monte_carlo(case, runs, |k| normal_stream(seed + k as u64), &estimators).unwrap();
    let cva = res.pop().unwrap();
    let refined = res.pop().unwrap();
    let ssarx = res.pop().unwrap();
    for r in [&ssarx, &refined, &cva] {
        assert!(
            r.failures.is_empty(),
            "{} failed on case {}: {:?}",
            r.method,
            case.key,
            r.failures
        );
        assert_eq!(r.runs.len(), runs);
        for s in &r.stats {
            eprintln!(
                "{} {}: true {} mean {} std ({:.1e}, {:.1e}) bias/SE {:.2} rms {:.2e}",
                case.key,
                r.method,
                benchmarks::fmt_c(s.truth, 5),
                benchmarks::fmt_c(s.mean, 5),
                s.std_re,
                s.std_im,
                s.bias_over_se,
                s.rms
            );
        }
    }
    (ssarx, refined, cva)
}

fn check(case: &Case, seed: u64, runs: usize, rms_ratio_max: f64) {
    let (ssarx, refined, cva) = run(case, seed, runs);
    let (ts, tc) = (ssarx.max_bias_over_se(), cva.max_bias_over_se());
    let (rs, rc) = (ssarx.mean_rms(), cva.mean_rms());
    eprintln!(
        "{}: SSARX max bias/SE {ts:.2}, mean RMS {rs:.2e}; CVA max bias/SE {tc:.2}, mean RMS {rc:.2e}",
        case.key
    );
    assert!(ts < 6.0, "{}: SSARX pole bias is {ts:.1} standard errors", case.key);
    assert!(tc > 6.0, "{}: CVA is not biased on these closed-loop data ({tc:.1} standard errors): the benchmark no longer exercises feedback", case.key);
    assert!(
        rs < rms_ratio_max * rc,
        "{}: SSARX RMS pole error {rs:.2e} is not below {rms_ratio_max} times CVA's {rc:.2e}",
        case.key
    );
    // Prediction-error refinement of the SSARX model (K free) stays unbiased and does not
    // add error: in the 50-run Monte Carlo of the example it lowered the mean RMS pole error
    // in all six cases (by 0.2–10 %) and the mean |bias| in five.
    let (tp, rp) = (refined.max_bias_over_se(), refined.mean_rms());
    eprintln!("{}: SSARX+PEM max bias/SE {tp:.2}, mean RMS {rp:.2e}", case.key);
    assert!(tp < 6.0, "{}: refined pole bias is {tp:.1} standard errors", case.key);
    assert!(
        rp <= 1.05 * rs,
        "{}: refinement raised the RMS pole error from {rs:.2e} to {rp:.2e}",
        case.key
    );
}

#[test]
fn verhaegen_example_ssarx_unbiased_cva_biased() {
    let case = benchmarks::verhaegen(30, 15).unwrap();
    check(&case, 31_000, 20, 1.15);
}

#[test]
fn washout_loop_ssarx_unbiased_cva_biased() {
    let case = benchmarks::washout_loop(30, 15).unwrap();
    check(&case, 33_000, 10, 0.6);
}

#[test]
fn case_definitions_are_as_documented() {
    // Case 1: the plant has a pole at z = 1; eig(A − KC) = {0.8, 0.7, 0.6, ±0.1} with
    // K₅ = 0.86336; the controller blocks z = 1, so the loop keeps that pole (marginal) and
    // is otherwise stable; the other sign of feedback is unstable.
    let v = benchmarks::verhaegen(30, 15).unwrap();
    let p = v.true_poles().unwrap();
    assert!(
        p.iter().any(|z| (z - C64::new(1.0, 0.0)).norm() < 1e-9),
        "no plant pole at z = 1: {p:?}"
    );
    let mut pk = washout_core::linalg::eigvals(&(&v.a - &v.k * &v.c)).unwrap();
    pk.sort_by(|a, b| a.re.total_cmp(&b.re));
    for (z, want) in pk.iter().zip([-0.1, 0.1, 0.6, 0.7, 0.8]) {
        assert!((z - C64::new(want, 0.0)).norm() < 1e-9, "eig(A - KC) = {pk:?}");
    }
    assert!(v.controller.dc_gain().unwrap()[(0, 0)].abs() < 1e-12);
    let cl = v.closed_loop_poles().unwrap();
    assert!((benchmarks::spectral_radius(&cl) - 1.0).abs() < 1e-9);
    assert_eq!(
        cl.iter().filter(|z| z.norm() > 0.999).count(),
        1,
        "closed-loop poles {cl:?}"
    );
    let mut flipped = v.clone();
    flipped.feedback_sign = 1.0;
    assert!(benchmarks::spectral_radius(&flipped.closed_loop_poles().unwrap()) > 1.05);
    // Cases 2 and 3: stable loops, stable predictors; case 3 is a washout controller whose
    // closed loop has the poles eig(A + BF) ∪ eig(A + LC) (the damped mode, twice).
    for c in [
        benchmarks::mimo(20, 10).unwrap(),
        benchmarks::washout_loop(30, 15).unwrap(),
    ] {
        assert!(
            benchmarks::spectral_radius(&c.closed_loop_poles().unwrap()) < 0.99,
            "{}",
            c.key
        );
        assert!(c.predictor_radius().unwrap() < 0.8, "{}", c.key);
    }
    let w = benchmarks::washout_loop(30, 15).unwrap();
    assert!(washout_core::washout::check(&w.controller).unwrap().is_washout);
    let cl = w.closed_loop_poles().unwrap();
    let (_, zeta) = washout_core::washout::gains::damping(cl[0], washout_core::Domain::Discrete(w.dt));
    assert!((zeta - 0.5).abs() < 1e-6, "closed-loop damping {zeta}");
}

#[test]
fn pole_matching_and_statistics() {
    let c = |re: f64, im: f64| C64::new(re, im);
    let truth = [c(0.9, 0.1), c(0.9, -0.1), c(0.5, 0.0)];
    let est = [c(0.52, 0.0), c(0.88, -0.09), c(0.91, 0.12)];
    let m = benchmarks::match_poles(&truth, &est).unwrap();
    assert_eq!(m, vec![c(0.91, 0.12), c(0.88, -0.09), c(0.52, 0.0)]);
    assert!(benchmarks::match_poles(&truth, &est[..2]).is_none());
    // Greedy nearest matching would pair 0.5 with 0.3 and leave 0.8 to 0.0 (Σ|d|² = 0.68);
    // the optimum crosses over (0.18).
    let m = benchmarks::match_poles(&[c(0.5, 0.0), c(0.0, 0.0)], &[c(0.3, 0.0), c(0.8, 0.0)]).unwrap();
    assert_eq!(m, vec![c(0.8, 0.0), c(0.3, 0.0)]);
    // Statistics: two runs symmetric about the truth have zero bias; a shifted set has the
    // bias it was shifted by, and bias/SE = shift / (std / √runs).
    let runs = vec![
        vec![c(0.91, 0.1), c(0.91, -0.1), c(0.5, 0.0)],
        vec![c(0.89, 0.1), c(0.89, -0.1), c(0.5, 0.0)],
    ];
    let s = benchmarks::pole_stats(&truth, &runs);
    assert_eq!(s.len(), 2, "conjugate omitted");
    assert!(s[0].bias.norm() < 1e-12 && s[0].bias_over_se < 1e-9);
    assert!((s[0].rms - 0.01).abs() < 1e-12);
    let shifted: Vec<Vec<C64>> = runs
        .iter()
        .map(|r| r.iter().map(|z| z + c(0.01, 0.0)).collect())
        .collect();
    let s = benchmarks::pole_stats(&truth, &shifted);
    let std = (2.0f64 * 0.01 * 0.01).sqrt(); // sample std of {+0.01, −0.01}
    assert!((s[0].bias.re - 0.01).abs() < 1e-12);
    assert!((s[0].bias_over_se - 0.01 / (std / 2f64.sqrt())).abs() < 1e-9);
    assert!(s[1].bias_over_se.is_infinite(), "zero spread and nonzero bias");
}

#[test]
fn automatic_focus_is_prediction_under_feedback_and_simulation_without() {
    use washout_ident::estimate::{estimate, EstimateOptions};
    use washout_ident::pem::Focus;
    // The same lightly damped MIMO plant with its output feedback (closed loop) and without
    // it (the feedback sign 0: u is the white excitation alone, open loop).
    let closed = benchmarks::mimo(20, 10).unwrap();
    let mut open = closed.clone();
    open.feedback_sign = 0.0;
    for (case, want) in [(&closed, Focus::Prediction), (&open, Focus::Simulation)] {
        let (u, y) = case.simulate(&mut normal_stream(41_000)).unwrap();
        let data = washout_ident::IoData::new(u, y, case.dt).unwrap();
        let opts = EstimateOptions {
            subspace: fixed_structure(case),
            feedthrough: washout_ident::estimate::Feedthrough::Zero,
            refine: false,
            ..Default::default()
        };
        let est = estimate(&vec![data], case.dt, &opts).unwrap();
        assert_eq!(
            est.focus, want,
            "feedback sign {}: {}",
            case.feedback_sign, est.choice.focus
        );
    }
}

/// The validation `washout identify` reports is the final model's own, whether the estimate
/// hands back one the feedback check already made (unrefined D = 0 or D-free model) or
/// validates anew (refined model): fits, residual tests and plot tail equal a fresh pass.
#[test]
fn the_reported_validation_is_the_final_models_own() {
    use washout_ident::estimate::{estimate, EstimateOptions, Feedthrough, FEEDBACK_LAGS, REPORT_TAIL};
    use washout_ident::validate::validate_record;
    let case = benchmarks::mimo(20, 10).unwrap();
    let (u, y) = case.simulate(&mut normal_stream(7_000)).unwrap();
    let data = vec![washout_ident::IoData::new(u, y, case.dt).unwrap()];
    for (feedthrough, refine) in [
        (Feedthrough::Auto, false),
        (Feedthrough::Estimate, false),
        (Feedthrough::Zero, true),
    ] {
        let opts = EstimateOptions {
            subspace: fixed_structure(&case),
            feedthrough,
            refine,
            ..Default::default()
        };
        let est = estimate(&data, case.dt, &opts).unwrap();
        let (model, k, _) = est.model();
        let fresh = validate_record(model, k, est.subspace.means.clone(), &data, FEEDBACK_LAGS, REPORT_TAIL).unwrap();
        let given = est.validation(&data, FEEDBACK_LAGS, REPORT_TAIL).unwrap();
        let case_name = format!("{feedthrough:?}, refine {refine}");
        assert_eq!(given.fit_prediction, fresh.fit_prediction, "{case_name}");
        assert_eq!(given.fit_simulation, fresh.fit_simulation, "{case_name}");
        assert_eq!(given.tests, fresh.tests, "{case_name}");
        assert_eq!(given.tail.len(), REPORT_TAIL, "{case_name}");
        assert_eq!(
            given.tail.iter().map(|s| s.2.clone()).collect::<Vec<_>>(),
            fresh.tail.iter().map(|s| s.2.clone()).collect::<Vec<_>>(),
            "{case_name}"
        );
        // Other lags: always a new pass, still the final model's.
        let other = est.validation(&data, 10, 0).unwrap();
        let fresh10 = validate_record(model, k, est.subspace.means.clone(), &data, 10, 0).unwrap();
        assert_eq!(other.tests, fresh10.tests, "{case_name}");
    }
}

/// A benchmark case's own order and horizons.
fn fixed_structure(case: &benchmarks::Case) -> washout_ident::subspace::Options {
    washout_ident::subspace::Options {
        order: Some(case.order),
        past: Some(case.past),
        future: Some(case.future),
        ..Default::default()
    }
}
