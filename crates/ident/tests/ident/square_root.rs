//! The square-root numerics of SSARX/CVA against independent dense computations, on an
//! ill-conditioned record, and the automatic past.

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use washout_core::C64;
use washout_ident::subspace::{identify, Method, Options, PAST_TARGET};
use washout_ident::{arx, cov, IoData};

fn normal(r: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = r.random::<f64>().max(1e-300);
    let u2: f64 = r.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// SISO innovation-form plant in observer canonical form, y = x₁ + e,
/// x⁺ = [−a₁ 1; −a₂ 0] x + b u + k e, under u = −g y + σ_r r; returns (u, y) and the true
/// plant and predictor (A − kC) poles.
struct Loop {
    a: [f64; 2],
    b: [f64; 2],
    k: [f64; 2],
    g: f64,
    r_std: f64,
    e_std: f64,
}

impl Loop {
    /// With plant poles `plant` (a conjugate pair ρ e^{±iω} given as (ρ, ω)) and real predictor
    /// poles `pred`.
    fn new(plant: (f64, f64), pred: [f64; 2], b: [f64; 2], g: f64, r_std: f64, e_std: f64) -> Loop {
        let a = [-2.0 * plant.0 * plant.1.cos(), plant.0 * plant.0];
        // det(zI − (A − kC)) = z² + (a₁ + k₁) z + (a₂ + k₂) = (z − p₁)(z − p₂).
        let k = [-(pred[0] + pred[1]) - a[0], pred[0] * pred[1] - a[1]];
        Loop {
            a,
            b,
            k,
            g,
            r_std,
            e_std,
        }
    }
    fn a_matrix(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(2, 2, &[-self.a[0], 1.0, -self.a[1], 0.0])
    }
    fn plant_poles(&self) -> Vec<C64> {
        washout_core::linalg::eigvals(&self.a_matrix()).unwrap()
    }
    fn predictor_radius(&self) -> f64 {
        let c = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
        let k = DMatrix::from_column_slice(2, 1, &self.k);
        let p = washout_core::linalg::eigvals(&(self.a_matrix() - k * c)).unwrap();
        p.iter().map(|z| z.norm()).fold(0.0, f64::max)
    }
    fn simulate(&self, n: usize, seed: u64) -> (DMatrix<f64>, DMatrix<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut x, mut u, mut y) = ([0.0f64; 2], DMatrix::zeros(n, 1), DMatrix::zeros(n, 1));
        for t in 0..n {
            let e = self.e_std * normal(&mut rng);
            let yt = x[0] + e;
            let ut = -self.g * yt + self.r_std * normal(&mut rng);
            x = [
                -self.a[0] * x[0] + x[1] + self.b[0] * ut + self.k[0] * e,
                -self.a[1] * x[0] + self.b[1] * ut + self.k[1] * e,
            ];
            u[(t, 0)] = ut;
            y[(t, 0)] = yt;
        }
        assert!(y.amax() < 1e3, "the closed loop is not stable");
        (u, y)
    }
}

fn fixed(method: Method, order: usize, past: usize, future: usize) -> Options {
    Options {
        method,
        order: Some(order),
        past: Some(past),
        future: Some(future),
        ..Default::default()
    }
}

/// Least squares by nalgebra's SVD of the explicit regressor matrix: X θ ≈ y (columns).
fn lstsq(x: &DMatrix<f64>, y: &DMatrix<f64>) -> DMatrix<f64> {
    x.clone().svd(true, true).solve(y, 1e-14).unwrap()
}

/// Orthonormal basis of the columns (left singular vectors of a full-rank matrix).
fn basis(x: &DMatrix<f64>) -> DMatrix<f64> {
    x.clone().svd(true, false).u.unwrap()
}

/// (a) On a small closed-loop record, the square-root path equals a direct dense computation on
/// the explicitly built data matrices: the ARX coefficients (least squares by SVD), the
/// canonical correlations of SSARX and CVA (singular values of the product of orthonormal
/// bases), and the poles of the state-space model built from the explicit canonical variates.
#[test]
fn square_root_path_equals_dense_computation() {
    let lp = Loop::new((0.9, 0.4), [0.5, -0.2], [1.0, 0.5], 0.3, 1.0, 0.5);
    let (n, p, f, order) = (600usize, 6usize, 4usize, 2usize);
    let (u, y) = lp.simulate(n, 5);
    // Offsets: the operating point must be removed as the mean of all samples.
    let data = IoData::new(u.add_scalar(2.0), y.add_scalar(-7.0), 0.1).unwrap();
    // Explicit: center on the record's mean, scale to unit RMS, windows k = p … n−f.
    let cs = |v: &DMatrix<f64>| {
        let mu = v.mean();
        let c = v.add_scalar(-mu);
        let rms = (c.norm_squared() / n as f64).sqrt();
        c / rms
    };
    let (us, ys) = (cs(&data.u), cs(&data.y));
    let nw = n - p - f + 1;
    let at = |v: &DMatrix<f64>, o: isize| DMatrix::from_fn(nw, 1, |i, _| v[(((p + i) as isize + o) as usize, 0)]);
    let cat = |blocks: Vec<DMatrix<f64>>| {
        let cols: usize = blocks.iter().map(|b| b.ncols()).sum();
        let mut m = DMatrix::zeros(nw, cols);
        let mut j = 0;
        for b in blocks {
            m.view_mut((0, j), (nw, b.ncols())).copy_from(&b);
            j += b.ncols();
        }
        m
    };
    let past = |shift: isize| {
        cat((1..=p as isize)
            .map(|i| at(&ys, shift - i))
            .chain((1..=p as isize).map(|i| at(&us, shift - i)))
            .collect())
    };
    let (pm, p1m) = (past(0), past(1));
    let yf: Vec<DMatrix<f64>> = (0..f as isize).map(|o| at(&ys, o)).collect();
    let uf: Vec<DMatrix<f64>> = (0..f as isize).map(|o| at(&us, o)).collect();
    // ARX: y(k) on p(k).
    let theta = lstsq(&pm, &yf[0]);
    let fac = cov::accumulate(std::slice::from_ref(&data), p, f).unwrap();
    let model = arx::arx(&fac, false, 0.0).unwrap();
    for i in 0..p {
        assert!((model.a[i][(0, 0)] - theta[(i, 0)]).abs() < 1e-10, "A_{}", i + 1);
        assert!((model.b[i][(0, 0)] - theta[(p + i, 0)]).abs() < 1e-10, "B_{}", i + 1);
    }
    // The condition number reported is that of the explicit regressor matrix.
    let sv = pm.singular_values();
    let kappa = sv.max() / sv.min();
    assert!(
        (model.condition / kappa - 1.0).abs() < 1e-8,
        "{} vs {kappa}",
        model.condition
    );
    // SSARX: z = y_f − Σ_{j<i} (A_{i−j} y(k+j) + B_{i−j} u(k+j)); CCA of z and p.
    let z = cat((0..f)
        .map(|i| {
            let mut zi = yf[i].clone();
            for j in 0..i {
                zi -= &yf[j] * theta[(i - j - 1, 0)] + &uf[j] * theta[(p + i - j - 1, 0)];
            }
            zi
        })
        .collect());
    let (qz, qp) = (basis(&z), basis(&pm));
    let svd = (qz.transpose() * &qp).svd(false, true);
    let mut cc: Vec<f64> = svd.singular_values.iter().copied().collect();
    cc.sort_by(|a, b| b.total_cmp(a));
    let id = identify(std::slice::from_ref(&data), &fixed(Method::Ssarx, order, p, f)).unwrap();
    for (a, b) in id.canonical_correlations.iter().zip(&cc) {
        assert!(
            (a - b).abs() < 1e-10,
            "SSARX canonical correlations {:?} vs {cc:?}",
            id.canonical_correlations
        );
    }
    // Step 5 from the explicit canonical variates: x̂ = P W S⁻¹ V_n (P = U S Wᵀ), x̂(k+1)
    // from p(k+1) with the same map; C, then A, B, K by least squares.
    let psvd = pm.clone().svd(true, true);
    let whiten =
        psvd.v_t.as_ref().unwrap().transpose() * DMatrix::from_diagonal(&psvd.singular_values.map(|s| 1.0 / s));
    let gsvd = (qz.transpose() * (&pm * &whiten)).svd(false, true);
    let mut order_idx: Vec<usize> = (0..gsvd.singular_values.len()).collect();
    order_idx.sort_by(|&a, &b| gsvd.singular_values[b].total_cmp(&gsvd.singular_values[a]));
    let vt = gsvd.v_t.unwrap();
    let vn = DMatrix::from_fn(vt.ncols(), order, |i, j| vt[(order_idx[j], i)]);
    let (x, x1) = (&pm * &whiten * &vn, &p1m * &whiten * &vn);
    let c = lstsq(&x, &yf[0]);
    let e = &yf[0] - &x * &c;
    let abk = lstsq(&cat(vec![x.clone(), uf[0].clone(), e]), &x1).transpose();
    let a_dense = abk.columns(0, order).into_owned();
    let want = washout_core::linalg::eigvals(&a_dense).unwrap();
    let got = id.model.poles().unwrap();
    let d = washout_core::linalg::pole_distance(&got, &want);
    assert!(d < 1e-9, "poles {got:?} vs dense {want:?}");
    // CVA: remove u_f from y_f and p by least squares, then the CCA.
    let ufm = cat(uf.clone());
    let yfm = cat(yf.clone());
    let remove = |m: &DMatrix<f64>| m - &ufm * lstsq(&ufm, m);
    let svd = (basis(&remove(&yfm)).transpose() * basis(&remove(&pm))).svd(false, false);
    let mut cc: Vec<f64> = svd.singular_values.iter().copied().collect();
    cc.sort_by(|a, b| b.total_cmp(a));
    let cva = identify(std::slice::from_ref(&data), &fixed(Method::Cva, order, p, f)).unwrap();
    for (a, b) in cva.canonical_correlations.iter().zip(&cc) {
        assert!(
            (a - b).abs() < 1e-10,
            "CVA canonical correlations {:?} vs {cc:?}",
            cva.canonical_correlations
        );
    }
}

/// (b) A nearly deterministic closed-loop record (innovations 1e-7 of the excitation) with the
/// channels scaled by 1e6 and 1e-6 and large offsets: the past outputs and inputs are linearly
/// dependent up to the innovations, so the regressor data have condition number ~1e7–1e8 and
/// the regressor covariance ~1e15–1e16 (no digits left for normal equations). The square-root
/// path still recovers the plant poles to 1e-6.
#[test]
fn ill_conditioned_record_stays_accurate() {
    let lp = Loop::new((0.9, 0.3), [0.2, 0.1], [1.0, 0.5], 0.2, 1.0, 1e-7);
    let (u, y) = lp.simulate(8000, 17);
    let data = IoData::new(u.map(|v| 1e-6 * v + 3e-4), y.map(|v| 1e6 * v - 2e7), 1.0).unwrap();
    let id = identify(std::slice::from_ref(&data), &fixed(Method::Ssarx, 2, 15, 8)).unwrap();
    let kappa = id.conditioning.regression;
    assert!(
        kappa > 1e6 && kappa * kappa > 1e13,
        "the record is not ill-conditioned: regression condition {kappa:.2e}"
    );
    // The Gram route (lagged products, Cholesky) was tried and rejected: its error bound
    // kappa(R)^2 u g is far above the tolerance, so the factor comes from the square-root pass.
    match &id.accumulation {
        cov::Accumulation::SquareRoot { gram_bound: Some(b) } => {
            assert!(*b > 1e3 * washout_ident::gram::GRAM_TOLERANCE, "Gram bound {b:.2e}")
        }
        other => panic!("the ill-conditioned record was accumulated by {other:?}"),
    }
    let err = washout_core::linalg::pole_distance(&id.model.poles().unwrap(), &lp.plant_poles());
    eprintln!("regression condition {kappa:.2e}, pole error {err:.2e}");
    assert!(
        err < 1e-6,
        "poles {:?} vs {:?} (condition {kappa:.2e})",
        id.model.poles().unwrap(),
        lp.plant_poles()
    );
    // The input gain too: the first Markov parameter C B = b₁ in data units (1e6 / 1e-6).
    let cb = (id.model.c() * id.model.b())[(0, 0)];
    assert!((cb / 1e12 - lp.b[0]).abs() < 1e-6 * lp.b[0], "C B = {cb:.6e}");
}

/// (e) The Gram route and the square-root accumulation agree on a well-conditioned closed
/// loop (several experiments with different offsets, long enough for several blocks of lagged
/// products): the Gram matrices RᵀR, and the models identified from each factor (poles,
/// canonical correlations, Markov parameters C B and C K); and the automatic choice takes the
/// Gram route there.
#[test]
fn gram_route_and_square_root_agree_when_well_conditioned() {
    let lp = Loop::new((0.9, 0.4), [0.5, -0.2], [1.0, 0.5], 0.3, 1.0, 0.5);
    let data: Vec<IoData> = [(20000usize, 1u64, 3.0), (9000, 2, -40.0)]
        .iter()
        .map(|&(n, seed, off)| {
            let (u, y) = lp.simulate(n, seed);
            IoData::new(u.add_scalar(0.5 * off), y.add_scalar(off), 0.1).unwrap()
        })
        .collect();
    let (p, f) = (12, 6);
    let gram = washout_ident::gram::accumulate(&data, p, f).unwrap();
    let g = gram.factor.clone().expect("a positive definite Gram matrix");
    let s = cov::accumulate_square_root(&data, p, f).unwrap();
    let (pg, ps) = (g.gram(), s.gram());
    let rel = (&pg - &ps).norm() / ps.norm();
    assert!(rel < 1e-12, "Gram matrices differ by {rel:.2e}");
    eprintln!("kappa(R) {:.2e}, bound {:.2e}", gram.condition, gram.bound);
    assert!(gram.bound <= washout_ident::gram::GRAM_TOLERANCE);
    let auto = cov::accumulate_record(&data, p, f).unwrap();
    assert!(
        matches!(auto.accumulation, cov::Accumulation::Gram { .. }),
        "{:?}",
        auto.accumulation
    );
    for method in [Method::Ssarx, Method::Cva] {
        let opts = fixed(method, 2, p, f);
        let a = washout_ident::subspace::identify_cov(&g, 0.1, &opts).unwrap();
        let b = washout_ident::subspace::identify_cov(&s, 0.1, &opts).unwrap();
        let d = washout_core::linalg::pole_distance(&a.model.poles().unwrap(), &b.model.poles().unwrap());
        assert!(d < 1e-9, "{method:?}: poles differ by {d:.2e}");
        for (x, y) in a.canonical_correlations.iter().zip(&b.canonical_correlations) {
            assert!((x - y).abs() < 1e-10, "{method:?}: canonical correlations {x} vs {y}");
        }
        let cb = |id: &washout_ident::subspace::Identified| (id.model.c() * id.model.b())[(0, 0)];
        let ck = |id: &washout_ident::subspace::Identified| (id.model.c() * &id.k)[(0, 0)];
        assert!((cb(&a) - cb(&b)).abs() < 1e-9 * cb(&b).abs(), "{method:?}: C B");
        assert!((ck(&a) - ck(&b)).abs() < 1e-9 * ck(&b).abs(), "{method:?}: C K");
        assert!(matches!(a.accumulation, cov::Accumulation::Gram { .. }));
    }
}

/// (d) The automatic past: on loops with known Ã = A − KC the chosen p satisfies
/// ρ(Ã)^p < 0.02 — from the first factor when it fits (ρ = 0.9 needs 38 > the default 20), with
/// one more accumulation when it does not (ρ = 0.95 needs 77 > 40), and the report says when
/// the data size prevented it. A given past keeps its meaning.
#[test]
fn automatic_past_reaches_the_target() {
    for (rho, seed) in [(0.9, 3u64), (0.95, 4)] {
        let lp = Loop::new((0.8, 0.5), [rho, 0.3], [1.0, 0.4], 0.3, 1.0, 0.3);
        assert!((lp.predictor_radius() - rho).abs() < 1e-12);
        let (u, y) = lp.simulate(20000, seed);
        let data = IoData::new(u, y, 1.0).unwrap();
        let id = identify(std::slice::from_ref(&data), &Options::default()).unwrap();
        let pc = &id.past_choice;
        eprintln!("rho {rho}: {}", pc.explanation);
        assert!(!pc.given);
        assert!(
            rho.powi(id.past as i32) < PAST_TARGET,
            "rho {rho}: past {} gives rho^p = {:.3} ({})",
            id.past,
            rho.powi(id.past as i32),
            pc.explanation
        );
        assert!(pc.rho_p < PAST_TARGET && pc.limited.is_none(), "{}", pc.explanation);
        assert!((pc.rho - rho).abs() < 0.03, "identified rho {} vs {rho}", pc.rho);
        assert!(pc.tried.len() >= 2 && pc.tried[0] == 20, "{:?}", pc.tried);
        assert_eq!(id.order, 2, "{}", id.order_choice.explanation);
        let err = washout_core::linalg::pole_distance(&id.model.poles().unwrap(), &lp.plant_poles());
        assert!(err < 0.02, "poles {:?}", id.model.poles().unwrap());
    }
    // Too few samples for ρ = 0.95 (N = 800 allows past 37): past limited to (N − f)/(10·2 + 1),
    // and said so.
    let lp = Loop::new((0.8, 0.5), [0.95, 0.3], [1.0, 0.4], 0.3, 1.0, 0.3);
    let (u, y) = lp.simulate(800, 9);
    let data = IoData::new(u, y, 1.0).unwrap();
    let id = identify(std::slice::from_ref(&data), &Options::default()).unwrap();
    eprintln!("N = 800: {}", id.past_choice.explanation);
    assert_eq!(id.past, (800 - id.future) / 21);
    assert!(id.past_choice.rho_p >= PAST_TARGET);
    assert!(
        id.past_choice
            .limited
            .as_deref()
            .is_some_and(|l| l.contains("800 samples")),
        "{:?}",
        id.past_choice.limited
    );
    // A given past is used as given.
    let id = identify(std::slice::from_ref(&data), &fixed(Method::Ssarx, 2, 12, 6)).unwrap();
    assert_eq!(id.past, 12);
    assert!(id.past_choice.given && id.past_choice.tried == vec![12]);
    let want = id.past_choice.rho.powi(12);
    assert!((id.past_choice.rho_p - want).abs() <= 1e-12 * want);
}
