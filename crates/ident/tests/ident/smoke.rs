//! Quick end-to-end checks: SSARX recovers a closed-loop plant and its order, and
//! `record::Experiments` estimates as the plain slice.

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use washout_ident::subspace::{identify, Method, Options};
use washout_ident::IoData;

fn normal(r: &mut rand_chacha::ChaCha8Rng) -> f64 {
    let u1: f64 = r.random::<f64>().max(1e-300);
    let u2: f64 = r.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

#[test]
fn ssarx_recovers_a_closed_loop_plant_and_its_order() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let (a, b, c, k) = (
        DMatrix::from_row_slice(2, 2, &[1.5, -0.7, 1.0, 0.0]),
        [1.0, 0.0],
        [1.0, 0.5],
        [0.8, 0.3],
    );
    let n = 5000;
    let (mut x, mut u, mut y) = ([0.0f64; 2], DMatrix::zeros(n, 1), DMatrix::zeros(n, 1));
    for t in 0..n {
        let e = 0.5 * normal(&mut rng);
        let yt = c[0] * x[0] + c[1] * x[1] + e + 3.0;
        let ut = -0.4 * (yt - 3.0) + normal(&mut rng);
        let xn = [
            a[(0, 0)] * x[0] + a[(0, 1)] * x[1] + b[0] * ut + k[0] * e,
            a[(1, 0)] * x[0] + a[(1, 1)] * x[1] + b[1] * ut + k[1] * e,
        ];
        x = xn;
        u[(t, 0)] = ut;
        y[(t, 0)] = yt;
    }
    let data = IoData::new(u, y, 1.0).unwrap();
    let truth = washout_core::linalg::eigvals(&a).unwrap();
    let opts = Options {
        method: Method::Ssarx,
        order: Some(2),
        past: Some(20),
        future: Some(10),
        ..Default::default()
    };
    let id = identify(std::slice::from_ref(&data), &opts).unwrap();
    let err = washout_core::linalg::pole_distance(&id.model.poles().unwrap(), &truth);
    assert!(err < 0.02, "SSARX poles {:?} vs {truth:?}", id.model.poles().unwrap());
    assert!(
        (id.noise_cov[(0, 0)] - 0.25).abs() < 0.03,
        "innovation variance {}",
        id.noise_cov[(0, 0)]
    );
    assert!(id.predictor_stable);
    // Two canonical correlations near 1, the rest small: the automatic choice finds order 2.
    let auto = identify(std::slice::from_ref(&data), &Options::default()).unwrap();
    assert_eq!(auto.order, 2, "{}", auto.order_choice.explanation);
    // The same data split in two experiments (different operating points) gives nearly the
    // same model: boundaries are not glued and each experiment is detrended on its own.
    let mut b = data.slice(2500, 5000).unwrap();
    b.y.add_scalar_mut(-10.0);
    let split = identify(&[data.slice(0, 2500).unwrap(), b], &opts).unwrap();
    let d = washout_core::linalg::pole_distance(&split.model.poles().unwrap(), &id.model.poles().unwrap());
    assert!(
        d < 0.02,
        "split {:?} vs whole {:?}",
        split.model.poles().unwrap(),
        id.model.poles().unwrap()
    );
    assert_eq!(split.means.len(), 2);
}

/// `record::Experiments` (in-memory experiments with a factor memo) gives the estimate of the
/// plain slice bit for bit, and its passes deliver the samples row-major as stored, for
/// several channels and experiments (values with a non-power-of-two scale, so that the
/// scaled pass is exercised).
#[test]
fn in_memory_experiments_with_a_memo_estimate_as_the_plain_slice() {
    use washout_ident::estimate::{estimate, EstimateOptions, Feedthrough};
    use washout_ident::record::{Event, Experiments};
    use washout_ident::Record;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let experiment = |rng: &mut rand_chacha::ChaCha8Rng, n: usize| {
        let u = DMatrix::from_fn(n, 2, |_, _| 3.7 * normal(rng));
        let mut y = DMatrix::zeros(n, 2);
        for t in 1..n {
            y[(t, 0)] = 0.8 * y[(t - 1, 0)] + 0.5 * u[(t - 1, 0)] + 0.1 * normal(rng);
            y[(t, 1)] = 0.6 * y[(t - 1, 1)] - 0.3 * u[(t - 1, 1)] + 0.2 * y[(t - 1, 0)] + 0.1 * normal(rng);
        }
        IoData::new(u, y * 1234.5, 0.1).unwrap()
    };
    let data = vec![experiment(&mut rng, 2500), experiment(&mut rng, 1800)];
    let with_memo = Experiments::new(data.clone()).unwrap();
    // The pass: row t of experiment e, channel by channel, in order.
    let mut seen = Vec::new();
    with_memo
        .pass(&mut |ev| {
            if let Event::Samples { y, u } = ev {
                for (yr, ur) in y.chunks_exact(2).zip(u.chunks_exact(2)) {
                    seen.push([yr[0], yr[1], ur[0], ur[1]]);
                }
            }
            Ok(())
        })
        .unwrap();
    let stored: Vec<[f64; 4]> = data
        .iter()
        .flat_map(|e| (0..e.len()).map(move |t| [e.y[(t, 0)], e.y[(t, 1)], e.u[(t, 0)], e.u[(t, 1)]]))
        .collect();
    assert_eq!(seen, stored);
    assert_eq!(with_memo.magnitudes().unwrap(), data.as_slice().magnitudes().unwrap());
    for feedthrough in [Feedthrough::Auto, Feedthrough::Zero, Feedthrough::Estimate] {
        let mut opts = EstimateOptions::default();
        opts.subspace.order = Some(2);
        opts.feedthrough = feedthrough;
        let a = estimate(&data, 0.1, &opts).unwrap();
        let b = estimate(&with_memo, 0.1, &opts).unwrap();
        assert_eq!(a.model(), b.model(), "{feedthrough:?}");
    }
    // Experiments of different channels are refused.
    let odd = IoData::new(DMatrix::zeros(100, 1), DMatrix::zeros(100, 2), 0.1).unwrap();
    assert!(Experiments::new(vec![data[0].clone(), odd]).is_err());
}
