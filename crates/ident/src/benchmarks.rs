//! Closed-loop identification accuracy benchmarks: the plant / controller / noise cases, a
//! simulator of the loop, pole matching and the Monte Carlo statistics.
//!
//! Shared by `examples/montecarlo.rs` (the full Monte Carlo, one table) and
//! `tests/ident/closed_loop.rs` (a small version with assertions). Randomness comes from the caller
//! as a standard-normal generator and the estimators are closures, so no random-number crate
//! is needed here; [`estimate_poles`] and [`estimate_refined_poles`] are the estimators the
//! two use (SSARX or CVA, and SSARX refined by prediction-error minimization).
//!
//! Every case is an innovation-form plant (24)
//! `x(k+1) = A x + B u + K e`, `y = C x + e`, `e ~ N(0, Σ_e)` white, D = 0, in a loop
//! `w(k+1) = Â w + B̂ y`, `u = s·(Ĉ w + D̂ y) + r` with a white reference / excitation
//! `r ~ N(0, Σ_r)` and the sign `s` of the source (−1: textbook negative feedback u = r − C(z) y;
//! +1: the paper's positive feedback u = K(z) y, docs/conventions.md).

use nalgebra::{DMatrix, DVector};
use washout_core::lti::Discretization;
use washout_core::washout::{
    self, DesignSpec, ModalSpec, ModalTarget, ModeSelection, ObserverChoice, StateFeedbackChoice,
};
use washout_core::{linalg, mateqn, Domain, Error, Result, StateSpace, C64};

/// One benchmark: plant, noise, controller, excitation, experiment length and identification
/// settings.
#[derive(Debug, Clone)]
pub struct Case {
    /// Short key ("verhaegen", "mimo", "washout"; a variant of [`Case::with_samples`] appends
    /// `-N<samples>`).
    pub key: String,
    /// One line for the table header.
    pub title: String,
    /// Where the numbers come from and what was checked.
    pub notes: Vec<String>,
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    /// Innovation gain K (n×m).
    pub k: DMatrix<f64>,
    /// Innovation covariance Σ_e (m×m).
    pub noise_cov: DMatrix<f64>,
    /// The controller (Â, B̂, Ĉ, D̂): input y, output Ĉ w + D̂ y (a static gain has no states).
    pub controller: StateSpace,
    /// u = `feedback_sign` · (controller output) + r.
    pub feedback_sign: f64,
    /// Covariance Σ_r of the white reference / excitation added to u (r×r).
    pub excitation_cov: DMatrix<f64>,
    /// Samples used for identification.
    pub samples: usize,
    /// Samples simulated and dropped first (0: start from zero state, as in the source).
    pub warmup: usize,
    /// Sampling time (s).
    pub dt: f64,
    /// Identification settings: order, past and future horizons.
    pub order: usize,
    pub past: usize,
    pub future: usize,
}

impl Case {
    pub fn nstates(&self) -> usize {
        self.a.nrows()
    }

    pub fn ninputs(&self) -> usize {
        self.b.ncols()
    }
    pub fn noutputs(&self) -> usize {
        self.c.nrows()
    }

    /// The same case with `samples` data points (key suffixed `-N<samples>`), e.g. to tell a
    /// finite-sample bias (shrinks like 1/N) from an asymptotic one (stays).
    pub fn with_samples(&self, samples: usize) -> Case {
        let mut c = self.clone();
        c.samples = samples;
        c.key = format!("{}-N{samples}", self.key);
        c.notes = vec![format!(
            "case {} with N = {samples} instead of {}",
            self.key, self.samples
        )];
        c
    }

    /// The plant (A, B, C, 0) from u to y.
    pub fn plant(&self) -> Result<StateSpace> {
        StateSpace::discrete(
            self.a.clone(),
            self.b.clone(),
            self.c.clone(),
            DMatrix::zeros(self.noutputs(), self.ninputs()),
            self.dt,
        )
    }

    /// The poles to be estimated: eig(A).
    pub fn true_poles(&self) -> Result<Vec<C64>> {
        linalg::eigvals(&self.a)
    }

    /// ρ(A − K C): SSARX's ARX truncation bias decays like ρ^past.
    pub fn predictor_radius(&self) -> Result<f64> {
        Ok(spectral_radius(&linalg::eigvals(&(&self.a - &self.k * &self.c))?))
    }

    /// The closed-loop state matrix on [x; w]:
    /// `[A + s B D̂ C, s B Ĉ; B̂ C, Â]`.
    pub fn closed_loop_matrix(&self) -> DMatrix<f64> {
        let (n, nc) = (self.nstates(), self.controller.nstates());
        let s = self.feedback_sign;
        let k = &self.controller;
        let mut m = DMatrix::zeros(n + nc, n + nc);
        m.view_mut((0, 0), (n, n))
            .copy_from(&(&self.a + &self.b * k.d() * &self.c * s));
        m.view_mut((0, n), (n, nc)).copy_from(&(&self.b * k.c() * s));
        m.view_mut((n, 0), (nc, n)).copy_from(&(k.b() * &self.c));
        m.view_mut((n, n), (nc, nc)).copy_from(k.a());
        m
    }

    pub fn closed_loop_poles(&self) -> Result<Vec<C64>> {
        linalg::eigvals(&self.closed_loop_matrix())
    }

    /// Simulates one experiment: returns u (N×r) and y (N×m), N = `samples`, after `warmup`
    /// dropped samples. `normal` must return independent standard normal numbers; it is called
    /// m + r times per sample (innovation first, then excitation), in a fixed order.
    pub fn simulate(&self, normal: &mut dyn FnMut() -> f64) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
        let (n, r, m) = (self.nstates(), self.ninputs(), self.noutputs());
        let le = cholesky(&self.noise_cov, "innovation covariance")?;
        let lr = cholesky(&self.excitation_cov, "excitation covariance")?;
        let k = &self.controller;
        let s = self.feedback_sign;
        let mut x = DVector::<f64>::zeros(n);
        let mut w = DVector::<f64>::zeros(k.nstates());
        let total = self.warmup + self.samples;
        let mut u_out = DMatrix::zeros(self.samples, r);
        let mut y_out = DMatrix::zeros(self.samples, m);
        let mut ze = DVector::<f64>::zeros(m);
        let mut zr = DVector::<f64>::zeros(r);
        for t in 0..total {
            for v in ze.iter_mut() {
                *v = normal();
            }
            for v in zr.iter_mut() {
                *v = normal();
            }
            let e = &le * &ze;
            let y = &self.c * &x + &e;
            let u = (k.c() * &w + k.d() * &y) * s + &lr * &zr;
            x = &self.a * &x + &self.b * &u + &self.k * &e;
            w = k.a() * &w + k.b() * &y;
            if t >= self.warmup {
                u_out.set_row(t - self.warmup, &u.transpose());
                y_out.set_row(t - self.warmup, &y.transpose());
            }
        }
        if y_out.iter().chain(u_out.iter()).any(|v| !v.is_finite()) {
            return Err(Error::NonFinite(format!("simulated data of case {}", self.key)));
        }
        Ok((u_out, y_out))
    }
}

fn cholesky(m: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
    m.clone()
        .cholesky()
        .map(|c| c.l())
        .ok_or_else(|| Error::Invalid(format!("{what} is not positive definite")))
}

/// Largest modulus of a set of poles.
pub fn spectral_radius(p: &[C64]) -> f64 {
    p.iter().map(|z| z.norm()).fold(0.0, f64::max)
}

fn poles_text(p: &[C64]) -> String {
    p.iter().map(|z| fmt_c(*z, 4)).collect::<Vec<_>>().join(", ")
}

/// Case 1: the closed-loop example of Verhaegen (Automatica 29(4), 1993), as used by Van
/// Overschee & De Moor (closed-loop subspace identification, 1997) and Jansson (SSARX, SYSID
/// 2003). Fifth-order SISO plant in observer canonical form with a pole at z = 1, fourth-order
/// controller in negative feedback u = r − C(z) y, σ_r² = 1, σ_e² = 1/9, N = 1200.
///
/// Provenance: the plant (A, B, C, K) matches public code of this system (`model_Favoreel1999.m`
/// of a TU Delft closed-loop data-driven predictive control repository; Favoreel et al. 1999
/// reuse the example), including K₅ = 0.86336. The controller and the variances are as
/// remembered by the brief and could not be confirmed from a public source. Checked: the plant
/// has a pole at z = 1; only the negative-feedback sign is not unstable; the controller has
/// C(1) = 0 to the printed digits, so the loop keeps the plant's integrator as a closed-loop
/// pole at exactly z = 1 (marginally stable; y contains a random walk, u is stationary).
pub fn verhaegen(past: usize, future: usize) -> Result<Case> {
    let a = DMatrix::from_row_slice(
        5,
        5,
        &[
            4.40, 1.0, 0.0, 0.0, 0.0, -8.09, 0.0, 1.0, 0.0, 0.0, 7.83, 0.0, 0.0, 1.0, 0.0, -4.00, 0.0, 0.0, 0.0, 1.0,
            0.86, 0.0, 0.0, 0.0, 0.0,
        ],
    );
    let b = DMatrix::from_column_slice(5, 1, &[0.00098, 0.01299, 0.01859, 0.0033, -0.00002]);
    let c = DMatrix::from_row_slice(1, 5, &[1.0, 0.0, 0.0, 0.0, 0.0]);
    // K₅ = 0.86336 (public code of the example, model_Favoreel1999.m): with it eig(A − KC) is
    // exactly {0.8, 0.7, 0.6, 0.1, −0.1}; the rounded 0.86 gives ρ(A − KC) = 0.884 instead.
    let k = DMatrix::from_column_slice(5, 1, &[2.3, -6.64, 7.515, -4.0146, 0.86336]);
    let ac = DMatrix::from_row_slice(
        4,
        4,
        &[
            2.65, -3.11, 1.75, -0.39, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    );
    let bc = DMatrix::from_column_slice(4, 1, &[1.0, 0.0, 0.0, 0.0]);
    let cc = DMatrix::from_row_slice(1, 4, &[-0.4135, 0.8629, -0.7625, 0.2521]);
    let dc = DMatrix::from_element(1, 1, 0.61);
    let controller = StateSpace::discrete(ac, bc, cc, dc, 1.0)?;
    let k1 = controller.dc_gain()?[(0, 0)];
    let mut case = Case {
        key: "verhaegen".into(),
        title: "1. Verhaegen (1993) closed-loop example: SISO, n = 5 (pole at z = 1), 4th-order controller, u = r - C(z) y, sigma_r^2 = 1, sigma_e^2 = 1/9".into(),
        notes: Vec::new(),
        a,
        b,
        c,
        k,
        noise_cov: DMatrix::from_element(1, 1, 1.0 / 9.0),
        controller,
        feedback_sign: -1.0,
        excitation_cov: DMatrix::from_element(1, 1, 1.0),
        samples: 1200,
        warmup: 0,
        dt: 1.0,
        order: 5,
        past,
        future,
    };
    let cl = case.closed_loop_poles()?;
    let slowest = cl
        .iter()
        .copied()
        .min_by(|x, y| {
            (x - C64::new(1.0, 0.0))
                .norm()
                .total_cmp(&(y - C64::new(1.0, 0.0)).norm())
        })
        .unwrap_or_default();
    case.notes = vec![
        format!("plant poles {}", poles_text(&case.true_poles()?)),
        format!("rho(A - KC) = {:.3}; closed-loop spectral radius {:.6} (pole {}), controller C(1) = {k1:.1e}", case.predictor_radius()?, spectral_radius(&cl), fmt_c(slowest, 6)),
        "C(1) = 0: the controller blocks z = 1, so the plant's integrator stays a closed-loop pole and y carries a random walk (u stays stationary); the loop is marginally, not asymptotically, stable. With u = r + C(z) y it would be unstable.".into(),
        "plant (A, B, C, K) matches public code of this system (model_Favoreel1999.m, K5 = 0.86336); controller and variances as remembered in the brief, not confirmed from a source".into(),
        "zero initial state, N = 1200 samples, as in the source".into(),
    ];
    Ok(case)
}

/// Case 2: a lightly damped 4-state, 2-input, 2-output plant (poles 0.97 e^{±0.35i},
/// 0.92 e^{±1.1i} in a non-modal basis), Kalman innovation form (process noise 0.05 I, output
/// noise covariance [0.05 0.01; 0.01 0.04]), under static output feedback u = −F y + r with
/// F = 0.3 [1 0.2; −0.1 1] (closed-loop spectral radius 0.88; F = 0.4 would be unstable),
/// Σ_r = 0.04 I so that u is dominated by the feedback of the noise, N = 2000.
///
/// With a static controller the closed loop has no states of its own, so the n leading
/// canonical variates of the past remain a basis of the plant state (a regression of their
/// shift in innovation form, SSARX's step 5, stays consistent). The open-loop CVA takes A
/// from the observability matrix of y_f projected along u_f, which carries the future noise
/// through the feedback: its pole bias here is asymptotic like in cases 1 and 3 (mean |bias|
/// 0.17 at N = 2000 and at 10× the data, 50 runs of `examples/montecarlo`).
pub fn mimo(past: usize, future: usize) -> Result<Case> {
    let rot =
        |r: f64, th: f64| DMatrix::from_row_slice(2, 2, &[r * th.cos(), -r * th.sin(), r * th.sin(), r * th.cos()]);
    let j = washout_core::lti::block_diag(&rot(0.97, 0.35), &rot(0.92, 1.1));
    let t = DMatrix::from_row_slice(
        4,
        4,
        &[
            1.0, 0.3, 0.0, 0.2, 0.0, 1.0, 0.4, 0.0, 0.1, 0.0, 1.0, 0.3, 0.0, 0.2, 0.0, 1.0,
        ],
    );
    let a = &t * j * linalg::inv(&t, "T")?;
    let b = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, 0.5, -0.4, 0.0, 1.0, -0.3, 0.6]);
    let c = DMatrix::from_row_slice(2, 4, &[1.0, 0.0, 0.5, 0.0, 0.0, 0.8, 0.0, -0.5]);
    let qn = DMatrix::identity(4, 4) * 0.05;
    let rn = DMatrix::from_row_slice(2, 2, &[0.05, 0.01, 0.01, 0.04]);
    let kf = mateqn::dkalman(&a, &c, &qn, &rn, None)?;
    let k = -kf.l;
    let noise_cov = &c * &kf.p * c.transpose() + &rn;
    let f = DMatrix::from_row_slice(2, 2, &[1.0, 0.2, -0.1, 1.0]) * 0.3;
    let controller = StateSpace::gain(f, Domain::discrete(1.0)?)?;
    let mut case = Case {
        key: "mimo".into(),
        title: "2. MIMO n = 4, r = m = 2, lightly damped (zeta 0.09, 0.08), Kalman innovation form, static feedback u = -F y + r, Sigma_r = 0.04 I".into(),
        notes: Vec::new(),
        a,
        b,
        c,
        k,
        noise_cov,
        controller,
        feedback_sign: -1.0,
        excitation_cov: DMatrix::identity(2, 2) * 0.04,
        samples: 2000,
        warmup: 500,
        dt: 1.0,
        order: 4,
        past,
        future,
    };
    case.notes = vec![
        format!("plant poles {} (0.97 e^(+-0.35i), 0.92 e^(+-1.1i))", poles_text(&case.true_poles()?)),
        format!("rho(A - KC) = {:.3}; closed-loop spectral radius {:.3}; Sigma_e = steady-state innovation covariance (diag {:.3}, {:.3})", case.predictor_radius()?, spectral_radius(&case.closed_loop_poles()?), case.noise_cov[(0, 0)], case.noise_cov[(1, 1)]),
    ];
    Ok(case)
}

/// Case 3: the shape of the manual control system (operator + pendulum, docs/operator.md: stable,
/// poorly damped at 0.73 Hz, ζ = 0.1), here as the 2nd-order force → angle plant
/// 0.3 ω² / (s² + 2ζω s + ω²) rad/N sampled with ZOH at 20 ms, in Kalman innovation form
/// (remnant 0.1 N on the input, encoder noise 0.002 rad on y), under a washout controller
/// designed with [`washout::design`] (modal: the 0.73 Hz mode damped to ζ = 0.5 by both F and
/// L) with a small white excitation (0.01 N) added to u: u = K(z) y + r. N = 3000 (60 s).
///
/// (A 4th-order variant with a 2.5 Hz, ζ = 0.6 neuromuscular mode was tried first: that mode
/// is hardly identifiable from 60 s by either method, and with process noise entering only
/// through B its ZOH sampling zeros push ρ(A − KC) to 0.86–0.94, so the table would be about
/// that, not about feedback.)
pub fn washout_loop(past: usize, future: usize) -> Result<Case> {
    let dt = 0.02;
    let (w1, z1, gain) = (2.0 * std::f64::consts::PI * 0.73, 0.1, 0.3);
    // y = x1 (angle, rad), x2 its rate.
    let ac = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -w1 * w1, -2.0 * z1 * w1]);
    let bc = DMatrix::from_column_slice(2, 1, &[0.0, gain * w1 * w1]);
    let c = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    let plant = StateSpace::continuous(ac, bc, c.clone(), DMatrix::zeros(1, 1))?.c2d(dt, Discretization::Zoh)?;
    let (a, b) = (plant.a().clone(), plant.b().clone());
    // Remnant 0.1 N on the input, encoder noise 0.002 rad.
    let (remnant, encoder, excitation, zeta) = (0.1, 0.002, 0.01, 0.5);
    let qn = &b * b.transpose() * (remnant * remnant) + DMatrix::identity(2, 2) * 1e-12;
    let rn = DMatrix::from_element(1, 1, encoder * encoder);
    let kf = mateqn::dkalman(&a, &c, &qn, &rn, None)?;
    let k = -kf.l;
    let noise_cov = &c * &kf.p * c.transpose() + &rn;
    let modal = ModalSpec {
        select: ModeSelection {
            keep_near_steady_state: 0.03,
            max_damping: Some(0.3),
        },
        target: ModalTarget::Damping(zeta),
    };
    let spec = DesignSpec {
        state_feedback: StateFeedbackChoice::Modal(modal.clone()),
        observer: ObserverChoice::Modal(modal),
    };
    let design = washout::design(&plant, &spec)?;
    let controller = design.controller;
    let k1 = controller.dc_gain()?.norm();
    let mut case = Case {
        key: "washout".into(),
        title: "3. Manual-control-like SISO plant (0.73 Hz, zeta 0.1, dt = 20 ms), Kalman innovation form, washout controller (modal, zeta 0.5) u = K(z) y + r, sigma_r = 0.01 N".into(),
        notes: Vec::new(),
        a,
        b,
        c,
        k,
        noise_cov,
        controller,
        feedback_sign: 1.0,
        excitation_cov: DMatrix::from_element(1, 1, excitation * excitation),
        samples: 3000,
        warmup: 1000,
        dt,
        order: 2,
        past,
        future,
    };
    case.notes = vec![
        format!("plant poles {}", poles_text(&case.true_poles()?)),
        format!(
            "rho(A - KC) = {:.3} (remnant {remnant} N on u, encoder noise {encoder} rad, sigma_e = {:.2e} rad); washout controller by modal design (zeta {zeta} on the 0.73 Hz mode, F and L), |K(1)| = {k1:.1e}, closed-loop spectral radius {:.4}",
            case.predictor_radius()?,
            case.noise_cov[(0, 0)].sqrt(),
            spectral_radius(&case.closed_loop_poles()?)
        ),
        format!("closed-loop poles {}", poles_text(&case.closed_loop_poles()?)),
    ];
    Ok(case)
}

/// Default horizons (past, future) of the three cases, from ρ(A − KC) (the ARX truncation
/// bias decays like ρ^past) and the data length: case 1 ρ = 0.8, 0.8³⁰ ≈ 1e-3 (past 20 shows
/// a truncation bias that more data does not remove); case 2 ρ = 0.57, 0.57²⁰ ≈ 1e-5; case 3
/// ρ = 0.785, 0.785³⁰ ≈ 7e-4. Future = past / 2.
pub const DEFAULT_HORIZONS: [(usize, usize); 3] = [(30, 15), (20, 10), (30, 15)];

/// All three cases with the default horizons.
pub fn all_cases() -> Result<Vec<Case>> {
    all_cases_with(&DEFAULT_HORIZONS)
}

/// All three cases with the given (past, future) horizons.
pub fn all_cases_with(h: &[(usize, usize); 3]) -> Result<Vec<Case>> {
    Ok(vec![
        verhaegen(h[0].0, h[0].1)?,
        mimo(h[1].0, h[1].1)?,
        washout_loop(h[2].0, h[2].1)?,
    ])
}

/// `est` reordered so that `est[i]` goes with `truth[i]`, minimizing Σ |truth_i − est_i|²
/// over all one-to-one assignments (exact, by dynamic programming over subsets; sets of up
/// to 16 poles). `None` when the sets differ in size.
pub fn match_poles(truth: &[C64], est: &[C64]) -> Option<Vec<C64>> {
    let n = truth.len();
    if est.len() != n || n > 16 {
        return None;
    }
    let full = 1usize << n;
    let mut cost = vec![f64::INFINITY; full];
    let mut choice = vec![usize::MAX; full];
    cost[0] = 0.0;
    for mask in 0..full {
        if !cost[mask].is_finite() {
            continue;
        }
        let i = mask.count_ones() as usize; // next truth pole to assign
        if i == n {
            continue;
        }
        for (j, e) in est.iter().enumerate() {
            if mask & (1 << j) == 0 {
                let next = mask | (1 << j);
                let c = cost[mask] + (truth[i] - e).norm_sqr();
                if c < cost[next] {
                    cost[next] = c;
                    choice[next] = j;
                }
            }
        }
    }
    let mut out = vec![C64::new(0.0, 0.0); n];
    let mut mask = full - 1;
    for i in (0..n).rev() {
        let j = choice[mask];
        out[i] = est[j];
        mask &= !(1 << j);
    }
    Some(out)
}

/// Monte Carlo statistics of one true pole.
#[derive(Debug, Clone, PartialEq)]
pub struct PoleStats {
    pub truth: C64,
    pub mean: C64,
    /// Sample standard deviations of the real and imaginary parts (denominator runs − 1).
    pub std_re: f64,
    pub std_im: f64,
    /// mean − truth.
    pub bias: C64,
    /// |bias| in units of the Monte Carlo standard error: √(t_re² + t_im²) with
    /// t = bias / (std / √runs) per part (a part with zero spread and zero bias counts 0).
    /// Without bias this is ~|t| (real pole) or ~√χ²₂ (complex pole), mostly below 3.
    pub bias_over_se: f64,
    /// √(mean |estimate − truth|²) over runs.
    pub rms: f64,
}

/// Statistics per true pole from the matched estimates of each run (`runs[k][i]` goes with
/// `truth[i]`). Only poles with Im ≥ 0 are reported (a conjugate carries the same numbers).
pub fn pole_stats(truth: &[C64], runs: &[Vec<C64>]) -> Vec<PoleStats> {
    let r = runs.len() as f64;
    let mut out = Vec::new();
    if runs.len() < 2 {
        return out;
    }
    for (i, &p) in truth.iter().enumerate() {
        if p.im < 0.0 {
            continue;
        }
        let xs: Vec<C64> = runs.iter().map(|v| v[i]).collect();
        let mean = xs.iter().sum::<C64>() / r;
        let var_re = xs.iter().map(|z| (z.re - mean.re).powi(2)).sum::<f64>() / (r - 1.0);
        let var_im = xs.iter().map(|z| (z.im - mean.im).powi(2)).sum::<f64>() / (r - 1.0);
        let (std_re, std_im) = (var_re.sqrt(), var_im.sqrt());
        let bias = mean - p;
        let t = |b: f64, s: f64| {
            if s > 0.0 {
                b / (s / r.sqrt())
            } else if b.abs() <= 1e-15 {
                0.0
            } else {
                f64::INFINITY
            }
        };
        let bias_over_se = (t(bias.re, std_re).powi(2) + t(bias.im, std_im).powi(2)).sqrt();
        let rms = (xs.iter().map(|z| (z - p).norm_sqr()).sum::<f64>() / r).sqrt();
        out.push(PoleStats {
            truth: p,
            mean,
            std_re,
            std_im,
            bias,
            bias_over_se,
            rms,
        });
    }
    out
}

/// The Monte Carlo result of one method on one case.
#[derive(Debug, Clone)]
pub struct MethodResult {
    pub method: String,
    /// Matched estimated poles of each successful run.
    pub runs: Vec<Vec<C64>>,
    /// Runs where the estimator failed, with the error text.
    pub failures: Vec<(usize, String)>,
    pub stats: Vec<PoleStats>,
}

impl MethodResult {
    /// Mean over the reported poles of the RMS pole error.
    pub fn mean_rms(&self) -> f64 {
        self.stats.iter().map(|s| s.rms).sum::<f64>() / self.stats.len().max(1) as f64
    }
    /// Largest bias / standard error over the reported poles.
    pub fn max_bias_over_se(&self) -> f64 {
        self.stats.iter().map(|s| s.bias_over_se).fold(0.0, f64::max)
    }
    /// Mean over the reported poles of |bias|.
    pub fn mean_abs_bias(&self) -> f64 {
        self.stats.iter().map(|s| s.bias.norm()).sum::<f64>() / self.stats.len().max(1) as f64
    }
}

/// An estimator: from (case, u, y) to the estimated poles.
pub type Estimator<'a> = (
    &'a str,
    &'a dyn Fn(&Case, &DMatrix<f64>, &DMatrix<f64>) -> std::result::Result<Vec<C64>, String>,
);

/// Runs the Monte Carlo of one case: for run k = 0..runs, `normal_for_run(k)` gives the
/// standard-normal stream of that run (one independent stream per run), the loop is
/// simulated once and every estimator is applied to the same data.
pub fn monte_carlo<N: FnMut() -> f64>(
    case: &Case,
    runs: usize,
    mut normal_for_run: impl FnMut(usize) -> N,
    estimators: &[Estimator<'_>],
) -> Result<Vec<MethodResult>> {
    let truth = case.true_poles()?;
    let mut out: Vec<MethodResult> = estimators
        .iter()
        .map(|(name, _)| MethodResult {
            method: name.to_string(),
            runs: Vec::new(),
            failures: Vec::new(),
            stats: Vec::new(),
        })
        .collect();
    for run in 0..runs {
        let mut normal = normal_for_run(run);
        let (u, y) = case.simulate(&mut normal)?;
        for ((_, est), res) in estimators.iter().zip(out.iter_mut()) {
            match est(case, &u, &y) {
                Ok(p) => match match_poles(&truth, &p) {
                    Some(m) => res.runs.push(m),
                    None => res
                        .failures
                        .push((run, format!("{} poles estimated, {} expected", p.len(), truth.len()))),
                },
                Err(e) => res.failures.push((run, e)),
            }
        }
    }
    for res in out.iter_mut() {
        res.stats = pole_stats(&truth, &res.runs);
    }
    Ok(out)
}

/// A complex number as `a+bi` with `digits` decimals (`a` alone when real).
pub fn fmt_c(z: C64, digits: usize) -> String {
    if z.im == 0.0 {
        format!("{:.*}", digits, z.re)
    } else {
        format!(
            "{:.*}{}{:.*}i",
            digits,
            z.re,
            if z.im < 0.0 { "-" } else { "+" },
            digits,
            z.im.abs()
        )
    }
}

fn fmt_ce(z: C64) -> String {
    if z.im == 0.0 {
        format!("{:+.1e}", z.re)
    } else {
        format!("{:+.1e}{}{:.1e}i", z.re, if z.im < 0.0 { "-" } else { "+" }, z.im.abs())
    }
}

/// Column names of the table (CSV header).
pub const CSV_HEADER: &str = "case,method,samples,order,past,future,runs_ok,runs,true_re,true_im,mean_re,mean_im,std_re,std_im,bias_re,bias_im,bias_over_se,rms_error";

/// The CSV rows (no header) of one case.
pub fn csv_rows(case: &Case, results: &[MethodResult], runs: usize) -> Vec<String> {
    let mut rows = Vec::new();
    for res in results {
        for s in &res.stats {
            rows.push(format!(
                "{},{},{},{},{},{},{},{},{:.8},{:.8},{:.8},{:.8},{:.3e},{:.3e},{:.3e},{:.3e},{:.3},{:.3e}",
                case.key,
                res.method,
                case.samples,
                case.order,
                case.past,
                case.future,
                res.runs.len(),
                runs,
                s.truth.re,
                s.truth.im,
                s.mean.re,
                s.mean.im,
                s.std_re,
                s.std_im,
                s.bias.re,
                s.bias.im,
                s.bias_over_se,
                s.rms
            ));
        }
    }
    rows
}

/// Header of the markdown table.
pub fn markdown_header() -> String {
    "| case | method | N | n | past | future | runs | true pole | mean | std (re, im) | bias | bias/SE | RMS error |\n\
     |---|---|---|---|---|---|---|---|---|---|---|---|---|"
        .to_string()
}

/// Markdown table rows of one case (one per method and reported pole).
pub fn markdown_rows(case: &Case, results: &[MethodResult], runs: usize) -> Vec<String> {
    let mut rows = Vec::new();
    for res in results {
        for s in &res.stats {
            rows.push(format!(
                "| {} | {} | {} | {} | {} | {} | {}/{} | {} | {} | {:.1e}, {:.1e} | {} | {:.1} | {:.1e} |",
                case.key,
                res.method,
                case.samples,
                case.order,
                case.past,
                case.future,
                res.runs.len(),
                runs,
                fmt_c(s.truth, 5),
                fmt_c(s.mean, 5),
                s.std_re,
                s.std_im,
                fmt_ce(s.bias),
                s.bias_over_se,
                s.rms
            ));
        }
    }
    rows
}

/// Identifies one run of `case` with `method` (its order and horizons) and returns the poles.
pub fn estimate_poles(
    method: crate::subspace::Method,
    case: &Case,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
) -> std::result::Result<Vec<C64>, String> {
    let data = crate::IoData::new(u.clone(), y.clone(), case.dt).map_err(|e| e.to_string())?;
    let opts = crate::subspace::Options {
        method,
        order: Some(case.order),
        past: Some(case.past),
        future: Some(case.future),
        ..Default::default()
    };
    let id = crate::subspace::identify(std::slice::from_ref(&data), &opts).map_err(|e| e.to_string())?;
    id.model.poles().map_err(|e| e.to_string())
}

/// Identifies one run of `case` by SSARX (its order and horizons), refines the model by
/// prediction-error minimization ([`crate::pem`], [`crate::pem::Focus::Prediction`], K free,
/// D = 0 as the case knows) and returns the poles of the refined model (the SSARX model's when
/// the refinement kept it).
pub fn estimate_refined_poles(
    case: &Case,
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
) -> std::result::Result<Vec<C64>, String> {
    use crate::pem::{self, Focus, RefineOptions, Status};
    let data = crate::IoData::new(u.clone(), y.clone(), case.dt).map_err(|e| e.to_string())?;
    let opts = crate::subspace::Options {
        order: Some(case.order),
        past: Some(case.past),
        future: Some(case.future),
        ..Default::default()
    };
    let id = crate::subspace::identify(std::slice::from_ref(&data), &opts).map_err(|e| e.to_string())?;
    let ro = RefineOptions {
        lags: 0,
        ..RefineOptions::new(Focus::Prediction)
    };
    let record = vec![data];
    let rf = pem::refine(&id.model, Some(&id.k), &record, Some(&id.means), &ro).map_err(|e| e.to_string())?;
    let model = if matches!(rf.status, Status::Kept(_)) {
        &id.model
    } else {
        &rf.model
    };
    model.poles().map_err(|e| e.to_string())
}
