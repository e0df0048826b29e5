//! Refinement on the measured records shipped in `examples/measured` (DaISy): estimated on
//! the first 2/3, judged on the last 1/3 by `compare` (each part centred on its own mean,
//! initial state estimated). Refinement must not make the held-out fit worse than the
//! subspace model it starts from (by more than half a point), in either focus (simulation fit for the simulation focus,
//! one-step prediction fit for the prediction focus). Part of the `smoke` test binary.

use std::path::Path;
use washout_ident::compare::{compare, CompareOptions};
use washout_ident::csvio::read_csv;
use washout_ident::estimate::{estimate, EstimateOptions, Feedthrough};
use washout_ident::pem::Focus;
use washout_ident::subspace::Options;

fn split(name: &str) -> (Vec<washout_ident::IoData>, Vec<washout_ident::IoData>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples/measured")
        .join(name);
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    let d = read_csv(&path, &s(&["u"]), &s(&["y"]), None).unwrap();
    let cut = (d.len() as f64 * 2.0 / 3.0).round() as usize;
    (vec![d.slice(0, cut).unwrap()], vec![d.slice(cut, d.len()).unwrap()])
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
