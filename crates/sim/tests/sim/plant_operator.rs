//! The plant against its physics (docs/plant.md) and the reference operator against the
//! statistics docs/operator.md reports for it without support.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use washout_sim::operator::{Operator, OperatorParams};
use washout_sim::plant::{Actuator, InclinedPendulum};

#[test]
fn unforced_plant_conserves_energy() {
    let p = InclinedPendulum::default();
    let mut s = [0.0, 0.3, p.params.alpha + 0.4, -1.0];
    let e0 = p.energy(&s);
    let mut worst: f64 = 0.0;
    for _ in 0..500 {
        s = p.step(&s, 0.0, 0.02, 10);
        worst = worst.max((p.energy(&s) - e0).abs());
    }
    assert!(worst < 1e-9, "energy drift {worst:.2e} J over 10 s");
    // The drift shrinks like h⁴ (RK4): a coarser step drifts measurably more.
    let mut s2 = [0.0, 0.3, p.params.alpha + 0.4, -1.0];
    let mut worst2: f64 = 0.0;
    for _ in 0..500 {
        s2 = p.step(&s2, 0.0, 0.02, 1);
        worst2 = worst2.max((p.energy(&s2) - e0).abs());
    }
    assert!(worst2 > 100.0 * worst, "{worst2:.2e} vs {worst:.2e}");
}

#[test]
fn holding_force_keeps_the_upright_equilibrium() {
    let p = InclinedPendulum::default();
    let f = p.holding_force();
    assert!((f - 0.511).abs() < 5e-4, "holding force {f}");
    let mut s = [0.1, 0.0, p.params.alpha, 0.0];
    for _ in 0..100 {
        s = p.step(&s, f, 0.02, 10);
    }
    assert!(
        s.iter()
            .zip([0.1, 0.0, p.params.alpha, 0.0])
            .all(|(a, b)| (a - b).abs() < 1e-12),
        "{s:?}"
    );
}

#[test]
fn linearization_matches_design_md_and_the_simulator() {
    let p = InclinedPendulum::default();
    let lin = p.linearize().unwrap();
    // θ/F = −5.8949/(s² − 17.105): poles ±4.136 rad/s and the gain at s = 1 (avoiding the poles).
    let g1 = lin.eval(washout_core::C64::new(1.0, 0.0)).unwrap()[(0, 0)].re;
    assert!((g1 - (-5.8949 / (1.0 - 17.105))).abs() < 1e-4, "{g1}");
    let poles = lin.poles().unwrap();
    assert!(
        poles.iter().any(|z| (z.re - 4.1358).abs() < 1e-3) && poles.iter().any(|z| (z.re + 4.1358).abs() < 1e-3),
        "{poles:?}"
    );
    // ZOH at 20 ms: 1.08623, 0.92061 (and the unobservable cart modes at 1).
    let d = lin.c2d(0.02, washout_core::lti::Discretization::Zoh).unwrap();
    for target in [1.08623, 0.92061, 1.0] {
        assert!(
            d.poles().unwrap().iter().any(|z| (z.re - target).abs() < 5e-5),
            "{target}"
        );
    }
    // Against a central-difference Jacobian of the nonlinear right-hand side, every actuator.
    for act in [
        Actuator::Force,
        Actuator::Acceleration,
        Actuator::PositionServo { omega: 10.0, zeta: 0.8 },
    ] {
        let q = InclinedPendulum { actuator: act, ..p };
        let lin = q.linearize().unwrap();
        let v0 = if act == Actuator::Force { q.holding_force() } else { 0.0 };
        let s0 = [0.0, 0.0, q.params.alpha, 0.0];
        let eps = 1e-6;
        for j in 0..5 {
            let (mut sp, mut sm, mut vp, mut vm) = (s0, s0, v0, v0);
            if j < 4 {
                sp[j] += eps;
                sm[j] -= eps;
            } else {
                vp += eps;
                vm -= eps;
            }
            let (fp, fm) = (q.rhs(&sp, vp), q.rhs(&sm, vm));
            for i in 0..4 {
                let num = (fp[i] - fm[i]) / (2.0 * eps);
                let ana = if j < 4 { lin.a()[(i, j)] } else { lin.b()[(i, 0)] };
                assert!(
                    (num - ana).abs() < 1e-6 * (1.0 + ana.abs()),
                    "{act:?} d f{i}/d{j}: {num} vs {ana}"
                );
            }
        }
    }
}

/// 20 seeds × 60 s of manual control: docs/operator.md reports 20/20 upright, RMS(θ − α) ≈ 0.026
/// rad (0.023–0.029), std(v) ≈ 0.16 N, max |x| ≈ 0.26 m for the Python reference.
#[test]
fn reference_operator_statistics() {
    let plant = InclinedPendulum::default();
    let h = 0.02;
    let (mut rms, mut stdv, mut maxx) = (Vec::new(), Vec::new(), Vec::new());
    for seed in 0..20u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let th0: f64 = StandardNormal.sample(&mut rng);
        let mut op = Operator::new(OperatorParams::default(), h, plant.holding_force(), rng);
        let mut s = [0.0, 0.0, plant.params.alpha + 0.02 * th0, 0.0];
        let mut f_applied = plant.holding_force();
        let (mut phis, mut vs, mut mx) = (Vec::new(), Vec::new(), 0.0f64);
        for k in 0..3000 {
            let phidd = plant.rhs(&s, f_applied)[3];
            let v = op.step([s[0], s[1], s[2] - plant.params.alpha, s[3], phidd]);
            f_applied = v;
            s = plant.step(&s, f_applied, h, 10);
            assert!(
                (s[2] - plant.params.alpha).abs() < 0.6,
                "seed {seed} fell at {:.1} s",
                k as f64 * h
            );
            if k >= 500 {
                phis.push(s[2] - plant.params.alpha);
                vs.push(v);
            }
            mx = mx.max(s[0].abs());
        }
        rms.push((phis.iter().map(|p| p * p).sum::<f64>() / phis.len() as f64).sqrt());
        let mean = vs.iter().sum::<f64>() / vs.len() as f64;
        stdv.push((vs.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / vs.len() as f64).sqrt());
        maxx.push(mx);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[9] + v[10]) / 2.0
    };
    let (r, sv, mx) = (median(&mut rms), median(&mut stdv), median(&mut maxx));
    eprintln!("median RMS(θ−α) {r:.4} rad, std(v) {sv:.3} N, max|x| {mx:.2} m");
    assert!((0.021..0.031).contains(&r), "median RMS {r}");
    assert!((0.12..0.20).contains(&sv), "median std(v) {sv}");
    assert!(mx < 0.6, "median max |x| {mx}");
}

#[test]
fn operator_parameters_are_validated() {
    let ok = OperatorParams::default();
    assert_eq!(ok.validate(0.02, 20.0), Ok(()));
    type Edit = fn(&mut OperatorParams);
    let cases: [(Edit, &str); 10] = [
        (|p| p.delay = 1e300, "delay"),
        (|p| p.delay = -0.01, "delay"),
        (|p| p.delay = f64::NAN, "delay"),
        (|p| p.muscle_lag = -0.08, "muscle_lag"),
        (|p| p.remnant_std = -0.03, "remnant_std"),
        (|p| p.obs_std[3] = -1.0, "obs_std"),
        (|p| p.tremor_band = (12.0, 8.0), "tremor_band"),
        (|p| p.tremor_band = (8.0, 30.0), "tremor_band"),
        (|p| p.trim_err = 1.0, "trim_err"),
        (|p| p.k_phi = f64::INFINITY, "k_phi"),
    ];
    for (edit, name) in cases {
        let mut p = ok;
        edit(&mut p);
        let e = p.validate(0.02, 20.0).unwrap_err();
        assert_eq!(e.name, name, "{e}");
    }
    // The delay must be shorter than the run.
    let p = OperatorParams { delay: 0.5, ..ok };
    assert!(p.validate(0.02, 1.0).is_ok() && p.validate(0.02, 0.5).is_err());
    // T_N = −0 passes (it is ≥ 0) and means no lag, as 0 does.
    let p = OperatorParams { muscle_lag: -0.0, ..ok };
    assert!(p.validate(0.02, 20.0).is_ok());
    let mut op = Operator::new(p, 0.02, 0.5, ChaCha8Rng::seed_from_u64(2));
    assert!((0..10).all(|_| op.step([0.01, 0.0, 0.02, 0.0, 0.0]).is_finite()));
    // Unvalidated parameters never make the constructor panic or allocate without bound.
    let plant = InclinedPendulum::default();
    let huge = OperatorParams { delay: 1e300, ..ok };
    let mut op = Operator::new(huge, 0.02, plant.holding_force(), ChaCha8Rng::seed_from_u64(1));
    assert!(op.step([0.0; 5]).is_finite());
}

mod operator_json {
    use super::*;
    use proptest::prelude::*;

    const KEYS: [&str; 15] = [
        "delay",
        "muscle_lag",
        "k_x",
        "k_v",
        "k_phi",
        "k_omega",
        "k_a",
        "k_i",
        "trim_err",
        "obs_std",
        "remnant_std",
        "remnant_corner",
        "tremor_amp",
        "tremor_band",
        "tremor_jitter",
    ];

    /// A JSON object with some keys (or near-keys) and values of any JSON type.
    fn near_valid() -> impl Strategy<Value = String> {
        let value = prop_oneof![
            any::<f64>().prop_map(|v| format!("{v:e}")),
            (-1e3f64..1e3).prop_map(|v| v.to_string()),
            Just("null".to_string()),
            Just("\"0.2\"".to_string()),
            (any::<f64>(), any::<f64>()).prop_map(|(a, b)| format!("[{a:e}, {b:e}]")),
            prop::collection::vec(-1.0f64..1.0, 0..7)
                .prop_map(|v| format!("[{}]", v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(","))),
        ];
        let key = prop_oneof![(0..KEYS.len()).prop_map(|i| KEYS[i].to_string()), "[a-z_]{1,12}",];
        prop::collection::vec((key, value), 0..6).prop_map(|kv| {
            let body: Vec<String> = kv.iter().map(|(k, v)| format!("\"{k}\": {v}")).collect();
            format!("{{{}}}", body.join(", "))
        })
    }

    /// Every number in a JSON value.
    fn numbers(v: &serde_json::Value) -> Vec<f64> {
        match v {
            serde_json::Value::Number(n) => n.as_f64().into_iter().collect(),
            serde_json::Value::Array(a) => a.iter().flat_map(numbers).collect(),
            serde_json::Value::Object(o) => o.values().flat_map(numbers).collect(),
            _ => Vec::new(),
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 3000, failure_persistence: None, rng_seed: proptest::test_runner::RngSeed::Fixed(7), ..ProptestConfig::default() })]

        /// Parsed and validated, or refused in one line; a validated operator runs with
        /// finite outputs.
        #[test]
        fn operator_files(text in prop_oneof![near_valid(), "\\PC{0,60}"]) {
            let parsed: Result<OperatorParams, _> = serde_json::from_str(&text);
            let Ok(p) = parsed else {
                let e = parsed.unwrap_err().to_string();
                prop_assert!(!e.contains('\n'), "{e}");
                return Ok(());
            };
            match p.validate(0.02, 20.0) {
                Err(e) => prop_assert!(!e.to_string().contains('\n')),
                Ok(()) => {
                    // Moderate parameters give finite forces (huge gains may overflow, and
                    // must still not panic).
                    let moderate = numbers(&serde_json::to_value(p).unwrap()).iter().all(|v| v.abs() < 1e6);
                    let mut op = Operator::new(p, 0.02, 0.0, ChaCha8Rng::seed_from_u64(3));
                    for _ in 0..50 {
                        let v = op.step([0.01, 0.0, 0.02, 0.0, 0.0]);
                        prop_assert!(v.is_finite() || !moderate, "{v} from {text}");
                    }
                }
            }
        }
    }
}
