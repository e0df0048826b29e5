//! A short version of the procedure on a few seeds: loose versions of the experiment's targets.

use washout_sim::experiment::{batch_size, monte_carlo, monte_carlo_streamed, run_procedure, ExperimentConfig};

#[test]
fn washout_removes_the_bias_the_conventional_controller_leaves() {
    let cfg = ExperimentConfig::default();
    let runs = monte_carlo(&cfg, 4, &|| {});
    let mut checked = 0;
    for r in &runs {
        // Scored phases run without excitation; the identification runs with it. Manual
        // control's recorded u is then exactly zero (there is no support to add anything).
        assert!(r.phases.iter().all(|p| p.excitation == 0.0), "run {}", r.index);
        for p in r.phases.iter().filter(|p| p.name.starts_with("manual")) {
            assert!(
                p.result.trace.u.iter().all(|&u| u == 0.0),
                "run {} {}: u is not zero",
                r.index,
                p.name
            );
        }
        assert_eq!(r.identification.len(), 2, "run {}: {:?}", r.index, r.notes);
        assert!(r.identification.iter().all(|i| i.excitation == cfg.excitation));
        let get = |name: &str| r.phases.iter().find(|p| p.name == name);
        let (Some(manual), Some(tuned)) = (get("manual"), get("tuned")) else {
            continue;
        };
        checked += 1;
        assert!(!tuned.metrics.fell, "run {}: tuned run fell", r.index);
        assert!(
            tuned.metrics.mean_u_last30.abs() < 0.005,
            "run {}: mean u {}",
            r.index,
            tuned.metrics.mean_u_last30
        );
        assert!(tuned.k1_residual.unwrap() < 1e-9);
        assert!(
            manual.metrics.fell || tuned.metrics.rms_theta_dev < manual.metrics.rms_theta_dev,
            "run {}: no reduction",
            r.index
        );
        // The conventional controller (no blocking zero, tuned for the same objective) biases
        // u: by 10× more than washout, or so much that the cart runs to the end of the rail
        // (the supervisor fades it out, or the run ends).
        if let Some(conv) = get("conventional") {
            let biased = conv.metrics.mean_u_last30.abs() > 10.0 * tuned.metrics.mean_u_last30.abs().max(1e-4);
            assert!(
                biased || conv.metrics.fell || conv.metrics.interventions > 0,
                "run {}: conventional bias {}",
                r.index,
                conv.metrics.mean_u_last30
            );
        }
    }
    assert!(checked >= 3, "only {checked} complete runs");
}

#[test]
fn same_seed_same_outcome_whatever_the_order() {
    let cfg = ExperimentConfig {
        seed: 7,
        ..Default::default()
    };
    // Streamed, keeping the traces of run 0 only: the same numbers, in run order.
    let mut par = Vec::new();
    monte_carlo_streamed(&cfg, 3, &|i| i == 0, &|| {}, &mut |r| par.push(r));
    assert_eq!(par.iter().map(|r| r.index).collect::<Vec<_>>(), [0, 1, 2]);
    assert!(par[0].phases.iter().all(|p| !p.result.trace.t.is_empty()));
    assert!(par[1..]
        .iter()
        .flat_map(|r| &r.phases)
        .all(|p| p.result.trace.t.is_empty()));
    let one = run_procedure(&cfg, 2);
    let (a, b) = (&par[2], &one);
    assert_eq!(a.phases.len(), b.phases.len());
    for (p, q) in a.phases.iter().zip(&b.phases) {
        // Debug text, so that a NaN (no damping estimate) compares equal to itself.
        assert_eq!(
            format!("{:?}", p.metrics),
            format!("{:?}", q.metrics),
            "phase {}",
            p.name
        );
    }
}

#[test]
fn streamed_runs_cross_batches_in_order_with_the_numbers_of_single_runs() {
    // Short runs: the procedure's steps may fail into notes; only order and identity matter.
    let cfg = ExperimentConfig {
        seed: 11,
        duration: 3.0,
        ident_duration: 3.0,
        ..Default::default()
    };
    let n = batch_size() + 2;
    let mut got = Vec::new();
    monte_carlo_streamed(&cfg, n, &|i| i == 0, &|| {}, &mut |r| got.push(r));
    assert_eq!(
        got.iter().map(|r| r.index).collect::<Vec<_>>(),
        (0..n).collect::<Vec<_>>()
    );
    // The last run, in the second batch, is the run computed alone.
    let alone = run_procedure(&cfg, n - 1);
    let last = &got[n - 1];
    assert_eq!(last.phases.len(), alone.phases.len());
    assert_eq!(last.notes, alone.notes);
    for (p, q) in last.phases.iter().zip(&alone.phases) {
        assert_eq!(
            format!("{:?}", p.metrics),
            format!("{:?}", q.metrics),
            "phase {}",
            p.name
        );
    }
}
