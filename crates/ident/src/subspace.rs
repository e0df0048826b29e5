//! SSARX (M. Jansson, "Subspace identification and ARX modeling", IFAC SYSID 2003; the paper's
//! Section IV.A) and an open-loop CVA comparator, both from one [`StackFactor`].
//!
//! SSARX, step by step (paper eq. 25):
//! 1. a high-order ARX model of order p (the past horizon) — [`crate::arx`];
//! 2. from its coefficients, the predictor Markov parameters C Ã^{i−1} B̃ and C Ã^{i−1} K that
//!    fill the block-Toeplitz matrices D̃ and K̃;
//! 3. z(k) = y_f(k) − D̃ u_f(k) − K̃ y_f(k), which is ≈ Õ L̃ p(k) + noise with no future-input
//!    term — this is what removes the feedback bias of open-loop methods;
//! 4. canonical correlation analysis between z and the past p(k): the first n canonical
//!    variates of p are the state estimate x̂(k) = V_nᵀ Σ_pp^{−1/2} p(k);
//! 5. least squares for C, D from y(k) = C x̂ + D u + e, then for A, B, K from
//!    x̂(k+1) = A x̂ + B u + K e (innovation form (24)), and the innovation covariance.
//!
//! The open-loop comparator (CVA, Larimore's canonical variate analysis, an N4SID-family
//! method) does step 4 between y_f and p after removing the future inputs u_f from both,
//! which is unbiased only when u is independent of the noise (open loop).
//!
//! Square-root form: z, p, y_f, u_f, x̂ are linear maps M of the window vector, so their data
//! are 𝒲Mᵀ = Q (R Mᵀ) with R the streamed triangular factor ([`crate::cov`]); every step works
//! on the small q-row matrices R Mᵀ. Least squares (steps 1, 5, and the removal of u_f for CVA)
//! are QR solves ([`crate::arx`]). The CCA (step 4) takes the QR factorizations
//! R Zᵀ = Q_z R_z and R Pᵀ = Q_p R_p: R_z, R_p are the Cholesky factors of Σ_zz, Σ_pp (up to
//! signs), the canonical correlations are the singular values of Q_zᵀ Q_p = R_z⁻ᵀ Σ_zp R_p⁻¹
//! (Björck & Golub, "Numerical methods for computing angles between linear subspaces", Math.
//! Comp. 1973), and x̂ = √windows · V_nᵀ R_p⁻ᵀ p by a triangular solve. No covariance is
//! formed except the innovation covariance that is returned; the condition numbers of the
//! regressor data (the square roots of the covariances') are reported in [`Conditioning`].
//!
//! The past horizon p, when not given, is chosen so that ρ(A − KC)^p < [`PAST_TARGET`]
//! ([`identify_auto_past`]): the truncation of the ARX predictor in step 1 leaves terms of
//! size ρ(Ã)^p.
//!
//! Everything is computed in the scaled units of the factor and converted back to the
//! data's units at the end. D = 0 unless `feedthrough` (a closed loop whose controller has a
//! direct term makes a free D biased).

use crate::arx::{self, least_squares, past_rows, selector, u_rows, y_rows};
use crate::cov::{self, StackFactor};
use crate::data::{common_shape, IoData};
use crate::error::{IdentError, Result};
use crate::record::Record;
use nalgebra::DMatrix;
use washout_core::StateSpace;

/// Which subspace method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Closed-loop SSARX (the default, and the paper's method).
    Ssarx,
    /// Open-loop canonical variate analysis (N4SID family), as a comparator.
    Cva,
}

/// Options of [`identify`]. `Default`: order chosen automatically, horizons from the data.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    pub method: Method,
    /// Model order; `None` chooses it from the canonical correlations (see [`OrderChoice`]).
    pub order: Option<usize>,
    /// Past horizon p (also the ARX order); `None`: chosen by [`identify`] so that
    /// ρ(A − KC)^p < [`PAST_TARGET`], starting from the default of [`default_horizons`].
    pub past: Option<usize>,
    /// Future horizon f; `None` for the default.
    pub future: Option<usize>,
    /// Estimate a direct term D (default false: D = 0).
    pub feedthrough: bool,
    /// Ridge regularization of the least-squares steps, relative to the mean regressor
    /// variance (default 0).
    pub ridge: f64,
    /// Largest order considered by the automatic choice (default 10).
    pub max_order: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            method: Method::Ssarx,
            order: None,
            past: None,
            future: None,
            feedthrough: false,
            ridge: 0.0,
            max_order: 10,
        }
    }
}

/// How the order was chosen.
#[derive(Debug, Clone, PartialEq)]
pub struct OrderChoice {
    /// True when `order` was given by the user.
    pub given: bool,
    /// SVC(n) = σ²_{n+1} + d(n)·ln(N)/N for n = 0, 1, …: Bauer's singular value criterion on
    /// the canonical correlations σ, with d(n) = n(2m + r) (+ m r with a direct term) free
    /// parameters; the minimizer is the chosen order.
    pub criterion: Vec<f64>,
    /// One line explaining the choice.
    pub explanation: String,
}

/// An identified model with its diagnostics.
#[derive(Debug, Clone)]
pub struct Identified {
    /// (A, B, C, D) in the data's units (deviations from the operating point), discrete time.
    pub model: StateSpace,
    /// Innovation gain K (n×m) of the innovation form (24).
    pub k: DMatrix<f64>,
    /// Innovation covariance (m×m).
    pub noise_cov: DMatrix<f64>,
    /// Canonical correlations, nonincreasing.
    pub canonical_correlations: Vec<f64>,
    pub order: usize,
    pub order_choice: OrderChoice,
    pub past: usize,
    pub future: usize,
    pub method: Method,
    /// Channel means [y; u] per experiment (the operating points that were removed).
    pub means: Vec<Vec<f64>>,
    /// Windows used.
    pub windows: usize,
    /// Is the predictor A − K C stable (the assumption of SSARX)?
    pub predictor_stable: bool,
    /// Condition numbers of the regressions (square-root data).
    pub conditioning: Conditioning,
    /// How the factor was accumulated (Gram route or square-root form).
    pub accumulation: cov::Accumulation,
    /// How the past was chosen, ρ(A − KC) and ρ^p.
    pub past_choice: PastChoice,
    /// Reciprocal condition of the inputs' block of the window covariance (order p + f):
    /// small means the input is not persistently exciting of that order (None without
    /// inputs).
    pub input_rcond: Option<f64>,
}

/// Default horizons: f = max(2n, 10) (n the order if given, else `max_order`/2), p = 2f, both
/// halved while the data has fewer than 10 windows per past regressor (N < 10·p·(m+r)),
/// never below f = n + 1 and p = f. Returns an error naming the samples needed.
pub fn default_horizons(
    samples: usize,
    m: usize,
    r: usize,
    order: Option<usize>,
    max_order: usize,
) -> Result<(usize, usize)> {
    let n = order.unwrap_or(max_order.div_ceil(2)).max(1);
    let fmin = n.div_ceil(m) + 1;
    let mut f = (2 * n).max(10).max(fmin);
    let mut p = 2 * f;
    let need = |p: usize, f: usize| samples_needed(p, f, m, r);
    while samples < need(p, f) && p > f.max(fmin) {
        f = (f / 2).max(fmin);
        p = (p / 2).max(f);
    }
    if samples < need(p, f) {
        return Err(IdentError::TooShort {
            have: samples,
            need: need(p, f),
            why: format!("past {p}, future {f} horizons for order {n}"),
        });
    }
    Ok((p, f))
}

/// Identifies from in-memory experiments ([`identify_record`] on them).
pub fn identify(data: &[IoData], opts: &Options) -> Result<Identified> {
    let (_, _, dt) = common_shape(data)?;
    identify_record(&data, dt, opts)
}

/// Identifies from a record (in memory or in files): accumulates the factor in one pass,
/// then [`identify_cov`]; without `opts.past`, the automatic past of [`identify_auto_past`]
/// (from the factor built for [`auto_build_past`], with one more pass when the chosen past
/// exceeds it). `dt` is the sampling time of the data.
pub fn identify_record(data: &dyn Record, dt: f64, opts: &Options) -> Result<Identified> {
    identify_record_with_factor(data, dt, opts).map(|(id, _)| id)
}

/// [`identify_record`], also returning the factor the model was identified from (its past
/// is at least the model's: [`StackFactor::with_past`] gives the model's), so that models of
/// other orders can be computed from it with [`identify_cov`].
pub fn identify_record_with_factor(data: &dyn Record, dt: f64, opts: &Options) -> Result<(Identified, StackFactor)> {
    let (m, r) = data.channels();
    let samples: usize = data.lengths()?.iter().sum();
    let (p, f) = horizons(samples, m, r, opts)?;
    if opts.past.is_some() {
        let cov = cov::accumulate_record(data, p, f)?;
        return Ok((identify_cov(&cov, dt, opts)?, cov));
    }
    let limit = past_limit(samples, m, r, f);
    let cov = cov::accumulate_record(data, auto_build_past(samples, m, r, p, f), f)?;
    match identify_auto_past(&cov, dt, opts, p, limit, Vec::new(), true)? {
        AutoPast::Done(id) => Ok((*id, cov)),
        AutoPast::NeedPast { build, first, id } => {
            let cov = cov::accumulate_record(data, build, f)?;
            match identify_auto_past(&cov, dt, opts, first, limit, id.past_choice.tried, false)? {
                AutoPast::Done(id) | AutoPast::NeedPast { id, .. } => Ok((*id, cov)),
            }
        }
    }
}

/// Horizons from the options or the defaults, checked against the order (without
/// `opts.past`, the past returned is the first one the automatic choice tries).
pub fn horizons(samples: usize, m: usize, r: usize, opts: &Options) -> Result<(usize, usize)> {
    let (dp, df) = match (opts.past, opts.future) {
        (Some(p), Some(f)) => (p, f),
        _ => default_horizons(samples, m, r, opts.order, opts.max_order)?,
    };
    let p = opts.past.unwrap_or(dp.max(opts.future.unwrap_or(0)));
    let f = opts.future.unwrap_or(df.min(p + 1));
    if f > p + 1 {
        return Err(IdentError::Settings(format!(
            "future horizon {f} exceeds past horizon {p} + 1 (the ARX order must cover the future Markov parameters)"
        )));
    }
    if let Some(n) = opts.order {
        if n == 0 || n > f * m || n > p * (m + r) {
            return Err(IdentError::Settings(format!(
                "order {n} is not possible with past {p}, future {f}: it must be between 1 and {}",
                (f * m).min(p * (m + r))
            )));
        }
    }
    Ok((p, f))
}

/// The target of the automatic past: ρ(A − KC)^p below this (the ARX truncation error of
/// SSARX step 1 decays like ρ(Ã)^p, Ã = A − KC the predictor matrix).
pub const PAST_TARGET: f64 = 0.02;

/// Largest past the automatic choice considers, whatever the data allow (the factor has
/// ((p + f)·d)² numbers and each sample costs ≈ 2((p + f)·d)² flops).
pub const MAX_AUTO_PAST: usize = 200;

/// Samples needed for past p and future f: 10 windows per past regressor, plus one window.
fn samples_needed(p: usize, f: usize, m: usize, r: usize) -> usize {
    10 * p * (m + r) + p + f
}

/// Largest past the data size allows (N ≥ 10·p·(m+r) + p + f), at most [`MAX_AUTO_PAST`].
pub fn past_limit(samples: usize, m: usize, r: usize, future: usize) -> usize {
    let per = 10 * (m + r) + 1;
    (samples.saturating_sub(future) / per).min(MAX_AUTO_PAST)
}

/// ceil(ln [`PAST_TARGET`] / ln ρ): the past at which ρ^p < 0.02 (None when ρ ≥ 1; 1 when
/// ρ = 0).
pub fn past_for_radius(rho: f64) -> Option<usize> {
    if rho.is_nan() || rho >= 1.0 {
        return None;
    }
    if rho <= 0.0 {
        return Some(1);
    }
    let p = PAST_TARGET.ln() / rho.ln();
    // The smallest integer p with ρ^p < target (guard the rounding at exact integers).
    let mut k = p.ceil().max(1.0) as usize;
    if rho.powi(k as i32) >= PAST_TARGET {
        k += 1;
    }
    Some(k)
}

/// The past the accumulation is built for when `--past` is not given: twice the default
/// past (so that the automatic choice can re-identify from the leading block of the same
/// factor, [`crate::cov::StackFactor::with_past`]), within [`past_limit`].
pub fn auto_build_past(samples: usize, m: usize, r: usize, first_past: usize, future: usize) -> usize {
    (2 * first_past).min(past_limit(samples, m, r, future)).max(first_past)
}

/// How the past horizon was chosen, and the truncation measure ρ(A − KC)^p.
#[derive(Debug, Clone, PartialEq)]
pub struct PastChoice {
    /// True when `past` was given by the user.
    pub given: bool,
    /// Spectral radius ρ of the identified predictor matrix Ã = A − KC.
    pub rho: f64,
    /// ρ^p for the past p used (the ARX truncation bias decays like it).
    pub rho_p: f64,
    /// The pasts identified with, in order (the last is the one used).
    pub tried: Vec<usize>,
    /// Why ρ^p < [`PAST_TARGET`] was not reached, when it was not (data limit, cost cap,
    /// unstable predictor).
    pub limited: Option<String>,
    /// One line explaining the choice.
    pub explanation: String,
}

/// Conditioning of the regressions, as computed (in square-root form).
#[derive(Debug, Clone, PartialEq)]
pub struct Conditioning {
    /// κ₂ of the high-order ARX regressor data R Xᵀ (SSARX step 1); the regressor
    /// covariance, which normal equations would solve with, has κ² (for CVA: of the future
    /// inputs' data, from which u_f is projected out).
    pub regression: f64,
    /// κ₂ of the past data R Pᵀ of the canonical correlation analysis (step 4).
    pub past: f64,
}

/// Spectral radius of Ã = A − KC in scaled units (the same eigenvalues as in data units).
fn predictor_radius(a: &DMatrix<f64>, k: &DMatrix<f64>, c: &DMatrix<f64>) -> Result<f64> {
    Ok(washout_core::linalg::eigvals(&(a - k * c))?
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max))
}

/// Outcome of [`identify_auto_past`] on one factor.
#[derive(Debug, Clone)]
pub enum AutoPast {
    /// The identification with the chosen past.
    Done(Box<Identified>),
    /// The chosen past `first` exceeds the factor's: accumulate again for past `build` (one
    /// more pass; `build` = 2·`first` leaves room for ρ estimated from a shorter past being low)
    /// and call [`identify_auto_past`] on that factor with `first`. `id` is the last model.
    NeedPast {
        build: usize,
        first: usize,
        id: Box<Identified>,
    },
}

/// The automatic past: identify with `first_past` (≤ `cov.past`) from the leading block of the
/// factor, compute ρ = ρ(Ã) of the model, set p = ceil(ln 0.02 / ln ρ) plus 10 % (for the
/// estimation error of ρ) clamped to
/// [max(f − 1, 1), `limit`], re-identify, and repeat until p settles (at most 4 times). When p
/// exceeds the factor's past, returns [`AutoPast::NeedPast`]. The identified ρ is itself
/// estimated with a past that may be too short (biased low), hence the iteration. `limit` is the largest past the
/// data allow ([`past_limit`]); `tried` the pasts already identified with (by an earlier pass);
/// without `more_passes` the past stays within the factor's (and the report says so).
pub fn identify_auto_past(
    cov: &StackFactor,
    dt: f64,
    opts: &Options,
    first_past: usize,
    limit: usize,
    mut tried: Vec<usize>,
    more_passes: bool,
) -> Result<AutoPast> {
    let f = cov.future;
    // f ≤ p + 1, and a given order n needs p·(m + r) ≥ n regressors.
    let low = f
        .saturating_sub(1)
        .max(1)
        .max(opts.order.map_or(1, |n| n.div_ceil(cov.d())));
    let data_limit = limit.max(low);
    let limit = if more_passes {
        data_limit
    } else {
        data_limit.min(cov.past).max(low.min(cov.past))
    };
    let mut p = first_past.clamp(1, cov.past);
    for _ in 0..4 {
        let mut id = identify_fixed(&cov.with_past(p)?, dt, opts)?;
        tried.push(p);
        let rho = id.past_choice.rho;
        // 10 % above ceil(ln 0.02 / ln ρ̂): the needed past is ∝ 1/(1 − ρ), and ρ̂ comes from a
        // finite record (a relative error δ in 1 − ρ̂ changes the needed past by ≈ δ).
        let want = past_for_radius(rho).map(|w| w + w.div_ceil(10));
        let next = want.unwrap_or(limit).clamp(low, limit);
        let settled = next == p || (tried.contains(&next) && id.past_choice.rho_p < PAST_TARGET);
        if next > cov.past && !settled {
            return Ok(AutoPast::NeedPast {
                build: (2 * next).min(limit),
                first: next,
                id: Box::new(id),
            });
        }
        if settled || tried.len() >= 4 {
            let limited = match want {
                None => Some(format!(
                    "the identified predictor A - KC is not stable (rho = {rho:.4}): no past makes rho^p small; used the largest the data allow ({limit})"
                )),
                Some(w) if w > limit && id.past_choice.rho_p >= PAST_TARGET => Some(if w > data_limit {
                    let why = if data_limit >= MAX_AUTO_PAST {
                        format!("above the cap {MAX_AUTO_PAST}")
                    } else {
                        format!(
                            "but {} samples allow at most {data_limit} (10 windows per past regressor)",
                            cov.samples
                        )
                    };
                    let pass = if limit < data_limit {
                        format!("; the data were accumulated for past {limit} (no further pass)")
                    } else {
                        String::new()
                    };
                    format!("rho^p < {PAST_TARGET} needs past {w}, {why}{pass}")
                } else {
                    format!("rho^p < {PAST_TARGET} needs past {w}; the data were accumulated for past {limit} (no further pass)")
                }),
                _ => None,
            };
            let tried_text = tried.iter().map(|t| t.to_string()).collect::<Vec<_>>().join(" -> ");
            id.past_choice = PastChoice {
                given: false,
                rho,
                rho_p: id.past_choice.rho_p,
                tried: tried.clone(),
                explanation: format!(
                    "past {p} chosen so that rho(A - KC)^p < {PAST_TARGET}: rho = {rho:.4}, rho^p = {:.2e} (pasts tried {tried_text}){}",
                    id.past_choice.rho_p,
                    limited.as_ref().map(|l| format!("; not reached: {l}")).unwrap_or_default()
                ),
                limited,
            };
            return Ok(AutoPast::Done(Box::new(id)));
        }
        p = next;
    }
    unreachable!("the loop returns within 4 identifications")
}

/// Identifies from an accumulated factor; `dt` is the sampling time of the data. Uses the
/// factor's past as given (see [`identify_auto_past`] for the automatic choice).
pub fn identify_cov(cov: &StackFactor, dt: f64, opts: &Options) -> Result<Identified> {
    let mut id = identify_fixed(cov, dt, opts)?;
    id.past_choice.given = true;
    id.past_choice.tried = vec![cov.past];
    id.past_choice.explanation = format!(
        "past {} as given: rho(A - KC) = {:.4}, rho^p = {:.2e}{}",
        cov.past,
        id.past_choice.rho,
        id.past_choice.rho_p,
        if id.past_choice.rho_p < PAST_TARGET {
            String::new()
        } else {
            format!(" (above {PAST_TARGET}: the ARX truncation may bias the model; a longer past would reduce it)")
        }
    );
    Ok(id)
}

/// QR of square-root data: the thin Q and the triangular R, with R checked for rank.
fn thin_qr(a: DMatrix<f64>, what: &str) -> Result<(DMatrix<f64>, DMatrix<f64>, f64)> {
    let cond = arx::condition(&a);
    if cond.is_nan() || cond > arx::MAX_CONDITION {
        return Err(IdentError::SingularCovariance(format!(
            "{what} is singular (condition number of its data {cond:.1e}): data not exciting enough for these horizons"
        )));
    }
    let qr = a.qr();
    Ok((qr.q(), qr.r(), cond))
}

fn identify_fixed(cov: &StackFactor, dt: f64, opts: &Options) -> Result<Identified> {
    let (m, r, p, f) = (cov.m, cov.r, cov.past, cov.future);
    let q = cov.factor.nrows();
    if f > p + 1 {
        return Err(IdentError::Settings(format!(
            "future horizon {f} exceeds past horizon {p} + 1"
        )));
    }
    let need = p * (m + r) + f * (m + r) + 1;
    if cov.windows < need {
        return Err(IdentError::TooShort {
            have: cov.samples,
            need: need + p + f - 1,
            why: format!("at least {need} windows for past {p}, future {f}"),
        });
    }
    let pmap = selector(&past_rows(cov, 0), q);
    let p1map = selector(&past_rows(cov, 1), q);
    // Step 1–3 (SSARX) or the conditioning on u_f (CVA): the "future" map Z and the past map.
    let (zmap, past_map, regression_cond) = match opts.method {
        Method::Ssarx => {
            let model = arx::arx(cov, opts.feedthrough, opts.ridge)?;
            let mut z = DMatrix::zeros(f * m, q);
            for i in 0..f {
                let rows = i * m..(i + 1) * m;
                for (a, &c) in y_rows(cov, i as isize).iter().enumerate() {
                    z[(i * m + a, c)] += 1.0;
                }
                for j in 0..i {
                    let lag = i - j; // 1 ≤ lag ≤ f − 1 ≤ p
                    for (b, &c) in y_rows(cov, j as isize).iter().enumerate() {
                        for a in 0..m {
                            z[(rows.start + a, c)] -= model.a[lag - 1][(a, b)];
                        }
                    }
                    for (b, &c) in u_rows(cov, j as isize).iter().enumerate() {
                        for a in 0..m {
                            z[(rows.start + a, c)] -= model.b[lag - 1][(a, b)];
                        }
                    }
                }
                if opts.feedthrough {
                    for (b, &c) in u_rows(cov, i as isize).iter().enumerate() {
                        for a in 0..m {
                            z[(rows.start + a, c)] -= model.d[(a, b)];
                        }
                    }
                }
            }
            (z, pmap.clone(), model.condition)
        }
        Method::Cva => {
            let yf: Vec<usize> = (0..f as isize).flat_map(|o| y_rows(cov, o)).collect();
            let uf: Vec<usize> = (0..f as isize).flat_map(|o| u_rows(cov, o)).collect();
            let (yf, ufm) = (selector(&yf, q), selector(&uf, q));
            if r == 0 {
                (yf, pmap.clone(), 1.0)
            } else {
                // M − (M Φ U_fᵀ)(U_f Φ U_fᵀ)⁻¹ U_f: the least-squares residual map of M on u_f.
                let both = stack(&yf, &pmap);
                let fit = least_squares(cov, &both, &ufm, 0.0, "the future inputs (CVA)")?;
                let removed = &both - &fit.theta * &ufm;
                let (ny, np) = (yf.nrows(), pmap.nrows());
                (
                    removed.rows(0, ny).into_owned(),
                    removed.rows(ny, np).into_owned(),
                    fit.condition,
                )
            }
        }
    };
    // Step 4: canonical correlation analysis between z and the past, from their square-root
    // data: R Zᵀ = Q_z R_z, R Pᵀ = Q_p R_p, so R_zᵀR_z = Σ_zz, R_pᵀR_p = Σ_pp and the
    // canonical correlations are the singular values of Q_zᵀ Q_p = R_z⁻ᵀ Σ_zp R_p⁻¹ (Björck &
    // Golub 1973).
    let (qz, _, _) = thin_qr(cov.data(&zmap), "the covariance of the corrected future z")?;
    let (qp, rp, past_cond) = thin_qr(cov.data(&past_map), "the covariance of the past")?;
    let gamma = qz.tr_mul(&qp);
    let svd = gamma.svd(false, true);
    let vt = svd
        .v_t
        .ok_or_else(|| IdentError::SingularCovariance("SVD failed".into()))?;
    let mut idx: Vec<usize> = (0..svd.singular_values.len()).collect();
    idx.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let cc: Vec<f64> = idx.iter().map(|&i| svd.singular_values[i].min(1.0)).collect();
    let nmax = opts.max_order.min(cc.len()).min(f * m);
    let choice = choose_order(&cc, opts, m, r, cov.windows, nmax)?;
    let n = match opts.order {
        Some(n) if n <= cc.len() => n,
        Some(n) => {
            return Err(IdentError::Settings(format!(
                "order {n} exceeds the {} canonical correlations available",
                cc.len()
            )))
        }
        None => choice.1,
    };
    let vn = DMatrix::from_fn(n, vt.ncols(), |i, j| vt[(idx[i], j)]);
    // x̂ = T_x p with unit covariance per window: T_x = √windows · V_nᵀ R_p⁻ᵀ.
    let tx_t = rp
        .solve_upper_triangular(&vn.transpose())
        .ok_or_else(|| IdentError::SingularCovariance("past covariance factor".into()))?;
    let tx = tx_t.transpose() * (cov.windows as f64).sqrt();
    // Both methods estimate the state from the (unconditioned) past: x̂(k) = T_x p(k).
    let (xmap, x1map) = (&tx * &pmap, &tx * &p1map);
    // Step 5: least squares in the innovation form (24).
    let y0 = selector(&y_rows(cov, 0), q);
    let u0 = selector(&u_rows(cov, 0), q);
    let reg_cd = if opts.feedthrough {
        stack(&xmap, &u0)
    } else {
        xmap.clone()
    };
    let cd = least_squares(cov, &y0, &reg_cd, opts.ridge, "the output equation (C, D)")?.theta;
    let e = &y0 - &cd * &reg_cd;
    let reg_abk = stack(&stack(&xmap, &u0), &e);
    let abk = least_squares(cov, &x1map, &reg_abk, opts.ridge, "the state equation (A, B, K)")?.theta;
    let ed = cov.data(&e);
    let noise = ed.tr_mul(&ed) / cov.windows as f64;
    let c = cd.columns(0, n).into_owned();
    let d = if opts.feedthrough {
        cd.columns(n, r).into_owned()
    } else {
        DMatrix::zeros(m, r)
    };
    let a = abk.columns(0, n).into_owned();
    let b = abk.columns(n, r).into_owned();
    let k = abk.columns(n + r, m).into_owned();
    // Undo the scaling.
    let sy = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(m, cov.scale[..m].iter().copied()));
    let su_inv = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        r,
        cov.scale[m..].iter().map(|s| 1.0 / s),
    ));
    let sy_inv = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        m,
        cov.scale[..m].iter().map(|s| 1.0 / s),
    ));
    let model = StateSpace::discrete(a.clone(), &b * &su_inv, &sy * &c, &sy * &d * &su_inv, dt)?;
    let k_phys = &k * &sy_inv;
    let noise_phys = &sy * ((&noise + noise.transpose()) * 0.5) * &sy;
    let rho = predictor_radius(&a, &k, &c)?;
    let predictor_stable = rho < 1.0;
    let order_choice = OrderChoice {
        given: opts.order.is_some(),
        criterion: choice.0,
        explanation: match opts.order {
            Some(n) => format!("order {n} as given"),
            None => format!(
                "order {} minimizes SVC(n) = sigma_(n+1)^2 + n(2m+r)ln(N)/N over n = 1..{nmax} (canonical correlations {})",
                choice.1,
                cc.iter().take(nmax + 2).map(|v| format!("{v:.3}")).collect::<Vec<_>>().join(", ")
            ),
        },
    };
    Ok(Identified {
        model,
        k: k_phys,
        noise_cov: noise_phys,
        canonical_correlations: cc,
        order: n,
        order_choice,
        past: p,
        future: f,
        method: opts.method,
        means: cov.means.clone(),
        windows: cov.windows,
        predictor_stable,
        conditioning: Conditioning {
            regression: regression_cond,
            past: past_cond,
        },
        accumulation: cov.accumulation.clone(),
        input_rcond: input_excitation(cov),
        past_choice: PastChoice {
            given: true,
            rho,
            rho_p: rho.powi(p as i32),
            tried: vec![p],
            limited: None,
            explanation: String::new(),
        },
    })
}

/// rcond of the input-only block of the window covariance, from the square-root data of the
/// input columns R Sᵀ: rcond(S Φ Sᵀ) = rcond(R Sᵀ)².
fn input_excitation(cov: &StackFactor) -> Option<f64> {
    if cov.r == 0 {
        return None;
    }
    let cols: Vec<usize> = (-(cov.past as isize)..cov.future as isize)
        .flat_map(|o| (cov.m..cov.d()).map(move |c| (o, c)))
        .map(|(o, c)| cov.index(o, c))
        .collect();
    let q = cov.factor.nrows();
    let sub = DMatrix::from_fn(q, cols.len(), |i, j| cov.factor[(i, cols[j])]);
    Some(washout_core::linalg::rcond(&sub).powi(2))
}

/// SVC values for n = 0..=nmax and the minimizer over n ≥ 1.
fn choose_order(
    cc: &[f64],
    opts: &Options,
    m: usize,
    r: usize,
    windows: usize,
    nmax: usize,
) -> Result<(Vec<f64>, usize)> {
    if nmax == 0 {
        return Err(IdentError::Settings("no order is possible with these horizons".into()));
    }
    let nn = windows as f64;
    let crit: Vec<f64> = (0..=nmax)
        .map(|n| {
            let next = cc.get(n).copied().unwrap_or(0.0);
            let dof = n * (2 * m + r) + if opts.feedthrough { m * r } else { 0 };
            next * next + dof as f64 * nn.ln() / nn
        })
        .collect();
    let best = (1..=nmax).min_by(|&a, &b| crit[a].total_cmp(&crit[b])).unwrap_or(1);
    Ok((crit, best))
}

fn stack(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    washout_core::lti::stack_rows(a, b)
}
