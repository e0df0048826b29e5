//! The sampled loop and its metrics.

use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use washout_core::runtime::ControllerRuntime;
use washout_core::washout::baselines::washout_filter;
use washout_core::{Domain, StateSpace};
use washout_sim::metrics::{metrics, welch};
use washout_sim::operator::{Operator, OperatorParams};
use washout_sim::plant::InclinedPendulum;
use washout_sim::sampled::{run, ManualLoop, RunConfig};

/// u = −k (y − w), w = 0.95 w + 0.05 y: the washout-filter aided controller (9) with its pole
/// at 0.95; with k < 0 it pushes θ away.
fn high_pass_support(k: f64) -> StateSpace {
    washout_filter(
        DMatrix::from_element(1, 1, 0.95),
        DMatrix::from_element(1, 1, k),
        Domain::Discrete(0.02),
    )
    .unwrap()
}

fn manual(seed: u64) -> washout_sim::metrics::Metrics {
    let plant = InclinedPendulum::default();
    let mut op = Operator::new(
        OperatorParams::default(),
        0.02,
        plant.holding_force(),
        ChaCha8Rng::seed_from_u64(seed),
    );
    let a = plant.params.alpha;
    let r = run(
        &plant,
        &mut op,
        None,
        &RunConfig {
            seed,
            ..Default::default()
        },
        0.01,
        &|_| a,
    );
    metrics(&r, 0.02, 10.0)
}

#[test]
fn manual_control_has_the_reference_character() {
    let ms: Vec<_> = (0..10).map(manual).collect();
    assert!(ms.iter().all(|m| !m.fell));
    let mut f: Vec<f64> = ms.iter().map(|m| m.dominant_freq_hz).collect();
    let mut z: Vec<f64> = ms.iter().map(|m| m.damping).collect();
    f.sort_by(f64::total_cmp);
    z.sort_by(f64::total_cmp);
    eprintln!("dominant frequency median {:.3} Hz, damping median {:.3}", f[5], z[5]);
    // docs/operator.md: spectral peak ≈ 0.7 Hz (reference 0.68–0.73 Hz), damping ≈ 0.1.
    assert!((0.55..0.9).contains(&f[5]), "{f:?}");
    assert!((0.03..0.3).contains(&z[5]), "{z:?}");
    assert!(ms.iter().all(|m| m.mean_u_last30 == 0.0 && m.interventions == 0));
}

#[test]
fn same_seed_same_metrics() {
    // Debug text, so that a NaN (no damping estimate) compares equal to itself.
    let text = |s| format!("{:?}", manual(s));
    assert_eq!(text(3), text(3));
    assert_ne!(text(3), text(4));
}

#[test]
fn welch_finds_a_sinusoid() {
    let x: Vec<f64> = (0..4000)
        .map(|k| (2.0 * std::f64::consts::PI * 0.7 * k as f64 * 0.02).sin())
        .collect();
    let f: Vec<f64> = (0..100).map(|i| 0.2 + i as f64 * 0.01).collect();
    let p = welch(&x, 0.02, 1024, &f);
    let imax = p.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap().0;
    assert!((f[imax] - 0.7).abs() < 0.011, "{}", f[imax]);
}

/// A destabilizing "support" (positive feedback of θ − α through a high-pass, a gain far above
/// what the loop tolerates) is caught by the supervisor and faded out before the pendulum falls.
#[test]
fn supervisor_fades_out_a_destabilizing_controller() {
    for k in [-7.0, -8.0, -10.0, -12.0] {
        supervised_and_not(k);
    }
}

fn supervised_and_not(k: f64) {
    let plant = InclinedPendulum::default();
    let ctrl = high_pass_support(k);
    let mut rt = ControllerRuntime::new(&ctrl, 0.1).unwrap();
    let mut op = Operator::new(
        OperatorParams::default(),
        0.02,
        plant.holding_force(),
        ChaCha8Rng::seed_from_u64(1),
    );
    let a = plant.params.alpha;
    let cfg = RunConfig {
        duration: 30.0,
        ..Default::default()
    };
    let r = run(&plant, &mut op, Some(&mut rt), &cfg, 0.01, &|_| a);
    assert!(r.interventions >= 1, "k {k}: no intervention");
    assert!(r.fell.is_none(), "k {k}: fell at {:?}", r.fell);
    assert_eq!(*r.trace.gain.last().unwrap(), 0.0);
    // Without the supervisor (an envelope it never leaves) the same run falls.
    let mut rt = ControllerRuntime::new(&ctrl, 0.1).unwrap();
    let mut op = Operator::new(
        OperatorParams::default(),
        0.02,
        plant.holding_force(),
        ChaCha8Rng::seed_from_u64(1),
    );
    let loose = RunConfig {
        supervisor: washout_sim::sampled::Supervisor {
            theta_limit: 10.0,
            x_limit: 10.0,
            ..Default::default()
        },
        ..cfg
    };
    let r = run(&plant, &mut op, Some(&mut rt), &loose, 0.01, &|_| a);
    assert!(
        r.fell.is_some() && r.interventions == 0,
        "k {k}: the controller was not destabilizing: {:?}",
        r.fell
    );
}

/// The supervisor's reference is the running mean of the measured θ, not α: a pendulum held
/// still at any incline is inside the envelope, and a departure of 0.3 rad from where it has
/// been is outside, whatever the incline.
#[test]
fn the_supervisor_judges_theta_against_its_running_mean_not_the_incline() {
    use washout_sim::sampled::{Supervisor, ThetaMean};
    let sup = Supervisor::default();
    for alpha in [-0.3, 0.0, 0.18, 0.5] {
        let mut m = ThetaMean::new(0.02, sup.mean_time_constant);
        for _ in 0..2000 {
            assert!(!sup.outside(m.deviation(alpha + 0.01), 0.0));
        }
        // A fall: θ runs away at 1 rad/s; the envelope trips before 0.3 rad.
        let mut tripped_at = None;
        for k in 1..100 {
            let theta = alpha + 0.01 + 0.02 * k as f64;
            if sup.outside(m.deviation(theta), 0.0) {
                tripped_at = Some(theta - alpha - 0.01);
                break;
            }
        }
        let at = tripped_at.expect("never tripped");
        assert!(
            at > sup.theta_limit && at < sup.theta_limit + 0.05,
            "alpha {alpha}: tripped at {at}"
        );
    }
    // A slow ramp of the operating point (1 mrad/s) stays inside: the mean follows it.
    let mut m = ThetaMean::new(0.02, sup.mean_time_constant);
    for k in 0..30_000 {
        let theta = 0.18 + 0.001 * k as f64 * 0.02;
        assert!(!sup.outside(m.deviation(theta), 0.0), "k {k}");
    }
}

/// However violent the support, the pendulum never falls (nor the cart leaves the rail) with the
/// support still on: the soft envelope fades it, the hard one cuts it.
#[test]
fn no_run_ends_with_the_support_on() {
    let plant = InclinedPendulum::default();
    let a = plant.params.alpha;
    for (k, seed) in [(-20.0, 1u64), (-40.0, 2), (-80.0, 3), (25.0, 4), (60.0, 5)] {
        let ctrl = high_pass_support(k);
        let mut rt = ControllerRuntime::new(&ctrl, 1.0).unwrap();
        let mut op = Operator::new(
            OperatorParams::default(),
            0.02,
            plant.holding_force(),
            ChaCha8Rng::seed_from_u64(seed),
        );
        let cfg = RunConfig {
            duration: 30.0,
            ..Default::default()
        };
        let r = run(&plant, &mut op, Some(&mut rt), &cfg, 0.01, &|_| a);
        assert!(!r.fell_with_support, "k {k}: fell at {:?} with the support on", r.fell);
        assert!(
            r.interventions >= 1 || r.fell.is_none(),
            "k {k}: a fall without any intervention"
        );
    }
}

/// The reference operator with `seed`, trimmed for `plant`, sampled at 20 ms.
fn seeded_operator(plant: &InclinedPendulum, seed: u64) -> Operator {
    Operator::new(
        OperatorParams::default(),
        0.02,
        plant.holding_force(),
        ChaCha8Rng::seed_from_u64(seed),
    )
}

/// A [`ManualLoop`] driven by hand (manual control: v from the operator, u given) for
/// `duration` s or until the fall; the recorded θ and x per sample, as [`run`] records them.
fn drive_by_hand(plant: &InclinedPendulum, seed: u64, u: f64, duration: f64) -> (Vec<f64>, Vec<f64>) {
    let cfg = RunConfig::default();
    let mut lp = ManualLoop::new(*plant, seeded_operator(plant, seed), 0.01, cfg.h, cfg.substeps);
    let (mut theta, mut x) = (vec![], vec![]);
    for _ in 0..(duration / cfg.h).round() as usize {
        let v = lp.operator_input();
        theta.push(lp.theta());
        x.push(lp.state()[0]);
        lp.advance(v, u);
        if lp.fallen(cfg.fall_angle) {
            break;
        }
    }
    (theta, x)
}

/// The manual loop written out from the plant's and the operator's own steps (the sample of
/// Section V: the operator perceives [x, ẋ, φ, φ̇, φ̈] with φ̈ under the force held over the
/// last interval, then F = v is held over the next), independent of [`ManualLoop`] and
/// [`run`].
fn written_out(plant: &InclinedPendulum, seed: u64, duration: f64) -> (Vec<f64>, Vec<f64>) {
    let cfg = RunConfig::default();
    let a = plant.params.alpha;
    let mut op = seeded_operator(plant, seed);
    let (mut s, mut force) = ([0.0, 0.0, a + 0.01, 0.0], plant.holding_force());
    let (mut theta, mut x) = (vec![], vec![]);
    for _ in 0..(duration / cfg.h).round() as usize {
        let phidd = plant.rhs(&s, force)[3];
        let v = op.step([s[0], s[1], s[2] - a, s[3], phidd]);
        theta.push(s[2]);
        x.push(s[0]);
        force = v;
        s = plant.step(&s, force, cfg.h, cfg.substeps);
        if (s[2] - a).abs() > cfg.fall_angle || plant.off_rail(&s) || !s.iter().all(|v| v.is_finite()) {
            break;
        }
    }
    (theta, x)
}

/// The manual control system of Section V driven sample by sample is the loop written out
/// from the plant and the operator, and the loop of [`run`] without support: the same θ and x
/// traces, bit for bit, for the same seeds; and the support input u reaches the cart
/// (F = v + u), so a constant u moves the trace.
#[test]
fn a_manual_loop_driven_by_hand_is_the_run_without_support() {
    let plant = InclinedPendulum::default();
    let a = plant.params.alpha;
    for seed in [0u64, 3, 11] {
        let cfg = RunConfig {
            seed,
            ..Default::default()
        };
        let mut op = seeded_operator(&plant, seed);
        let r = run(&plant, &mut op, None, &cfg, 0.01, &|_| a);
        let (theta, x) = drive_by_hand(&plant, seed, 0.0, cfg.duration);
        assert_eq!(theta.len(), r.trace.theta.len(), "seed {seed}");
        let bits = |v: &[f64]| v.iter().map(|t| t.to_bits()).collect::<Vec<_>>();
        let (theta_w, x_w) = written_out(&plant, seed, cfg.duration);
        assert!(theta_w.len() > 100, "seed {seed}: the written-out loop fell at once");
        assert_eq!(
            bits(&theta),
            bits(&theta_w),
            "seed {seed}: θ differs from the written-out loop"
        );
        assert_eq!(bits(&x), bits(&x_w), "seed {seed}: x differs from the written-out loop");
        assert_eq!(bits(&theta), bits(&r.trace.theta), "seed {seed}: θ differs");
        assert_eq!(bits(&x), bits(&r.trace.x), "seed {seed}: x differs");
    }
    // u is applied: a constant 0.05 N on the cart shifts x and θ within the first second.
    let (theta0, x0) = drive_by_hand(&plant, 3, 0.0, 1.0);
    let (theta1, x1) = drive_by_hand(&plant, 3, 0.05, 1.0);
    assert_eq!(theta0[0], theta1[0]);
    let gap = |p: &[f64], q: &[f64]| p.iter().zip(q).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
    assert!(gap(&x0, &x1) > 1e-3, "x moved by {:.2e} m only", gap(&x0, &x1));
    assert!(
        gap(&theta0, &theta1) > 1e-4,
        "θ moved by {:.2e} rad only",
        gap(&theta0, &theta1)
    );
}
