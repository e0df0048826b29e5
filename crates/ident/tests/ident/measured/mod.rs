//! Refinement on the measured records shipped in `examples/measured` (DaISy): estimated on
//! the first 2/3, judged on the last 1/3 by `compare` (each part centred on its own mean,
//! initial state estimated). Refinement must not make the held-out fit worse than the
//! subspace model it starts from (by more than half a point), in either focus (simulation fit for the simulation focus,
//! one-step prediction fit for the prediction focus). Part of the `ident` test binary (tests/ident/main.rs).

use std::path::Path;
use washout_ident::compare::{compare, CompareOptions};
use washout_ident::estimate::{estimate, EstimateOptions, Feedthrough};
use washout_ident::pem::Focus;
use washout_ident::subspace::Options;

/// Two thirds (rounded) estimate, the rest validates.
fn split(name: &str) -> (Vec<washout_ident::IoData>, Vec<washout_ident::IoData>) {
    crate::common::measured_split(name, |n| (n as f64 * 2.0 / 3.0).round() as usize)
}

/// Held-out fit of the final model: simulation or one-step prediction (None if unstable).
fn heldout(est: &washout_ident::estimate::Estimate, val: &[washout_ident::IoData], focus: Focus) -> Option<f64> {
    let (model, k, _) = est.model();
    let k = (focus == Focus::Prediction).then_some(k);
    let c = compare(model, k, &val, &CompareOptions::default()).unwrap();
    match focus {
        Focus::Simulation => c.simulation_fit[0],
        Focus::Prediction => c.prediction_fit[0].fit[0],
    }
}

#[test]
fn refinement_never_worsens_the_heldout_fit_on_measured_records() {
    for (name, order) in [("exchanger.csv", 3), ("robot_arm.csv", 6), ("heating_system.csv", 2)] {
        let (est_data, val) = split(name);
        for focus in [Focus::Simulation, Focus::Prediction] {
            for feed in [Feedthrough::Zero, Feedthrough::Estimate] {
                let opts = |refine| EstimateOptions {
                    subspace: Options {
                        order: Some(order),
                        ..Default::default()
                    },
                    feedthrough: feed,
                    focus: Some(focus),
                    refine,
                    ..Default::default()
                };
                let dt = est_data[0].dt;
                let sub = estimate(&est_data, dt, &opts(false)).unwrap();
                let refd = estimate(&est_data, dt, &opts(true)).unwrap();
                let (before, after) = (heldout(&sub, &val, focus), heldout(&refd, &val, focus));
                let after = after.unwrap_or_else(|| panic!("{name} {focus:?} {feed:?}: the refined model is unstable"));
                // Refinement minimizes the error on the estimation part; on the held-out part
                // it may lose a little to the subspace model (seen: 0.12 points, exchanger,
                // order 3, simulation focus with D), never more than half a point here.
                if let Some(b) = before {
                    assert!(after >= b - 0.5, "{name} order {order} {focus:?} {feed:?}: held-out fit {after:.2} % after refinement < {b:.2} % before");
                }
            }
        }
    }
}

/// The peers' held-out simulation fits, from `tests/fixtures/peers.json`, written by
/// `python3 bench/ident_vs_peers.py --no-washout --json crates/ident/tests/fixtures/peers.json`
/// (nfoursid and SIPPY's N4SID, MOESP, CVA, PARSIM-K with and without D, scored by the
/// script's own numpy simulation with x0 by least squares): (best at `order`, best at any order).
fn best_peers(record: &str, order: usize) -> (f64, f64) {
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/peers.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let rec = &v["records"][record];
    let at = rec["best_peer"][order.to_string()]["fit"].as_f64().unwrap();
    let any = rec["best_peer_any"]["fit"].as_f64().unwrap();
    (at, any)
}

#[test]
fn defaults_within_five_points_of_the_best_peer_on_measured_records() {
    // The targets on the three records: with every choice automatic (focus, past,
    // order, feedthrough) the held-out simulation fit is within 5 points of the best peer at
    // any order; the simulation focus at each record's reference order is within a point of
    // the best peer at that order (the bench prints the comparison at every order).
    for (record, file, reference) in [
        ("exchanger", "exchanger.csv", 3),
        ("robot_arm", "robot_arm.csv", 6),
        ("heating_system", "heating_system.csv", 2),
    ] {
        let (est_data, val) = crate::common::bench_split(file);
        let dt = est_data[0].dt;
        let (at_ref, any) = best_peers(record, reference);
        let auto = estimate(&est_data, dt, &EstimateOptions::default()).unwrap();
        assert_eq!(
            auto.focus,
            Focus::Simulation,
            "{record}: open-loop data, yet {}",
            auto.choice.focus
        );
        let fit = heldout(&auto, &val, Focus::Simulation).unwrap_or(f64::NEG_INFINITY);
        eprintln!(
            "{record}: defaults {fit:.2} % at order {} (best peer {any:.2} %)",
            auto.subspace.order
        );
        assert!(
            fit >= any - 5.0,
            "{record}: defaults give {fit:.2} %, the best peer {any:.2} %"
        );
        let fixed = EstimateOptions {
            subspace: Options {
                order: Some(reference),
                ..Default::default()
            },
            focus: Some(Focus::Simulation),
            ..Default::default()
        };
        let sim = estimate(&est_data, dt, &fixed).unwrap();
        let fit = heldout(&sim, &val, Focus::Simulation).unwrap_or(f64::NEG_INFINITY);
        eprintln!("{record}: simulation focus, order {reference}: {fit:.2} % (best peer {at_ref:.2} %)");
        assert!(
            fit >= at_ref - 1.0,
            "{record} order {reference}: {fit:.2} % against the best peer's {at_ref:.2} %"
        );
    }
}
