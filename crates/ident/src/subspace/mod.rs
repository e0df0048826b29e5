//! Subspace identification from one [`StackFactor`]: the closed-loop SSARX (M. Jansson,
//! "Subspace identification and ARX modeling", IFAC SYSID 2003; the paper's Section IV.A,
//! [`ssarx`]) and two open-loop methods of the N4SID family, CVA and PO-MOESP
//! ([`open_loop`]), with the order chosen from the canonical correlations and the past
//! horizon from ρ(A − KC)^p.
//!
//! | method | what removes the noise from the future | state / realization |
//! | --- | --- | --- |
//! | [`Method::Ssarx`] | the predictor Markov parameters of a high-order ARX model (unbiased in closed loop) | canonical variates of the past, innovation-form least squares |
//! | [`Method::Cva`] | projecting out the future inputs (open loop only) | observability matrix Σ_zz^{1/2}-weighted, shift invariance |
//! | [`Method::Moesp`] | the same | observability matrix unweighted (PO-MOESP), shift invariance |
//!
//! Square-root form: every data matrix a method uses is a linear map M of the window
//! vector W(k) (future and past of y and u), so its data are 𝒲Mᵀ = Q (R Mᵀ) with R the
//! streamed triangular factor ([`crate::cov`]); every step works on the small q-row matrices
//! R Mᵀ, never on N-row ones. Least squares are QR solves ([`crate::arx`]); canonical
//! correlations come from QR factorizations of two such matrices (R Zᵀ = Q_z R_z,
//! R Pᵀ = Q_p R_p, the correlations are the singular values of Q_zᵀ Q_p = R_z⁻ᵀ Σ_zp R_p⁻¹;
//! Björck & Golub, "Numerical methods for computing angles between linear subspaces", Math.
//! Comp. 1973). No covariance is formed except the innovation covariance that is returned
//! (and, for the open-loop methods, the n + m residual covariance that the Kalman gain is
//! solved from); the condition numbers of the regressor data (the square roots of the
//! covariances') are reported in [`Conditioning`].
//!
//! The past horizon p, when not given, is chosen so that ρ(A − KC)^p < [`PAST_TARGET`]
//! ([`identify_auto_past`]): the truncation of the ARX predictor of SSARX leaves terms of
//! size ρ(Ã)^p, and the state estimate of the open-loop methods, a filter of the last p
//! samples, is the steady Kalman filter up to terms of the same size.
//!
//! Everything is computed in the scaled units of the factor and converted back to the
//! data's units at the end. D = 0 unless `feedthrough` (a closed loop whose controller has a
//! direct term makes a free D biased).

use crate::arx;
use crate::cov::{self, StackFactor};
use crate::data::{common_shape, IoData};
use crate::error::{IdentError, Result};
use crate::record::Record;
use nalgebra::DMatrix;
use washout_core::StateSpace;

pub mod open_loop;
mod past;
pub mod ssarx;

pub use past::{
    auto_build_past, identify_auto_past, past_for_radius, past_limit, AutoPast, PastChoice, MAX_AUTO_PAST, PAST_TARGET,
};

/// Which subspace method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Closed-loop SSARX (the default, and the paper's method).
    Ssarx,
    /// Open-loop canonical variate analysis (N4SID family, Larimore's weighting), as a
    /// comparator: biased under feedback.
    Cva,
    /// Open-loop PO-MOESP (Verhaegen 1994, past outputs as instruments), as a comparator:
    /// biased under feedback.
    Moesp,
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
    /// Innovation covariance (m×m), in the data's units (an entry beyond the range of doubles
    /// there, as for data near 1e160, is ∞ or 0: [`crate::scaling::representable`]).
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
/// never below f = n + 1 and p = f. Returns an error naming the samples needed. (The
/// defaults of SSARX; CVA and MOESP shorten the past first, see [`horizons`].)
pub fn default_horizons(
    samples: usize,
    m: usize,
    r: usize,
    order: Option<usize>,
    max_order: usize,
) -> Result<(usize, usize)> {
    let n = order.unwrap_or(max_order.div_ceil(2)).max(1);
    let fmin = n.div_ceil(m.max(1)).saturating_add(1);
    let mut f = n.saturating_mul(2).max(10).max(fmin);
    let mut p = f.saturating_mul(2);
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

/// The smallest default future horizon of CVA and MOESP (SIPPY's default f). Their A comes
/// from the shift invariance of the f block rows of the observability matrix, so a slow mode
/// must decay visibly over f samples: on the DaISy heating system (SIPPY and nfoursid find
/// poles near 0.92 and 0.986) PO-MOESP of order 2 with D gave poles 0.956 and 0.993 and a
/// held-out simulation fit of 78 % with f = 10, and 0.928, 0.987 and 93 % with f = 20.
const OPEN_LOOP_FUTURE: usize = 20;

/// Default horizons of CVA and MOESP: f = max(2n, [`OPEN_LOOP_FUTURE`]) and p = 2f, but when
/// the data are short (N < 10·p·(m + r) + p + f, as for [`default_horizons`]) the past is
/// shortened first, to no less than f, and only then the future, with p = f: f must stay
/// well above n/m + 1 for the shift invariance to be overdetermined, whereas the past (no ARX
/// model to cover the future) only needs to carry the state.
fn open_loop_horizons(
    samples: usize,
    m: usize,
    r: usize,
    order: Option<usize>,
    max_order: usize,
) -> Result<(usize, usize)> {
    let n = order.unwrap_or(max_order.div_ceil(2)).max(1);
    let fmin = n.div_ceil(m.max(1)).saturating_add(1);
    let mut f = n.saturating_mul(2).max(OPEN_LOOP_FUTURE).max(fmin);
    let need = |p: usize, f: usize| samples_needed(p, f, m, r);
    // need(p, f) = 10·p·(m + r) + p + f is increasing in p.
    let per = (m + r).saturating_mul(10);
    let fits = |f: usize| (samples.saturating_sub(f)) / per.saturating_add(1);
    let mut p = f.saturating_mul(2).min(fits(f));
    if p < f {
        // p = f: need(f, f) = f·(10(m + r) + 2) ≤ samples.
        f = (samples / per.saturating_add(2)).max(fmin);
        p = f;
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
    check_options(m, r, opts)?;
    let lens = data.lengths()?;
    let samples: usize = lens.iter().sum();
    let (p, f) = horizons(samples, m, r, opts)?;
    if opts.past.is_some() {
        enough_windows(&lens, p, p, f, m + r)?;
        let cov = cov::accumulate_record(data, p, f)?;
        return Ok((identify_cov(&cov, dt, opts)?, cov));
    }
    let limit = past_limit(samples, m, r, f);
    let build = auto_build_past(samples, m, r, p, f);
    enough_windows(&lens, build, p, f, m + r)?;
    let cov = cov::accumulate_record(data, build, f)?;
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

/// The settings [`identify_record`] refuses before it reads or allocates anything, from the
/// channel counts alone: no output, an order, past, future or largest order of 0, a window
/// beyond [`cov::MAX_WINDOW`] numbers (given horizons; an order beyond it), a ridge that is
/// negative or not finite. Arithmetic is checked (no overflow).
pub fn check_options(m: usize, r: usize, opts: &Options) -> Result<()> {
    let d = m.saturating_add(r);
    if m == 0 {
        return Err(IdentError::Settings("at least one output is needed".into()));
    }
    for (name, v) in [
        ("order", opts.order),
        ("past horizon", opts.past),
        ("future horizon", opts.future),
    ] {
        if v == Some(0) {
            return Err(IdentError::Settings(format!("the {name} must be at least 1, got 0")));
        }
    }
    if opts.max_order == 0 {
        return Err(IdentError::Settings(
            "the largest order must be at least 1, got 0".into(),
        ));
    }
    for (name, v) in [("order", opts.order), ("largest order", Some(opts.max_order))] {
        if let Some(n) = v.filter(|&n| n > cov::MAX_WINDOW) {
            return Err(IdentError::TooLarge {
                what: format!("the {name}"),
                value: n.to_string(),
                limit: cov::MAX_WINDOW,
                why: "an order needs a window of at least as many numbers".into(),
            });
        }
    }
    // The window the given horizons make (the future at least 1 when only the past is given,
    // the past at least f - 1 when only the future is).
    let (p, f, exact) = match (opts.past, opts.future) {
        (Some(p), Some(f)) => (p, f, true),
        (Some(p), None) => (p, 1, false),
        (None, Some(f)) => (f.saturating_sub(1).max(1), f, false),
        (None, None) => (1, 1, true),
    };
    let q = p.checked_add(f).and_then(|l| l.checked_mul(d));
    if q.is_none_or(|q| q > cov::MAX_WINDOW) {
        let horizons = match (opts.past, opts.future) {
            (Some(p), Some(f)) => format!("past {p} + future {f}"),
            (Some(p), None) => format!("past {p} + a future of at least 1"),
            _ => format!("future {f} + a past of at least {p}"),
        };
        return Err(IdentError::TooLarge {
            what: format!("the window ({horizons} samples of {d} channels)"),
            value: q.map_or("beyond the range of integers".to_string(), |q| {
                format!("{}{q} numbers", if exact { "" } else { "at least " })
            }),
            limit: cov::MAX_WINDOW,
            why: "the accumulated factor holds its square of numbers; shorten the horizons".into(),
        });
    }
    if !(opts.ridge >= 0.0 && opts.ridge.is_finite()) {
        return Err(IdentError::Settings(format!(
            "the ridge must be a finite number >= 0, got {}",
            opts.ridge
        )));
    }
    Ok(())
}

/// With a given past, whether experiments of `lens` samples have the windows the
/// identification needs ([`identify_record`] checks the same before accumulating); without
/// one, the automatic past adapts to the data and nothing is checked here.
pub fn check_given_past_fits(lens: &[usize], m: usize, r: usize, opts: &Options) -> Result<()> {
    if opts.past.is_none() {
        return Ok(());
    }
    let (p, f) = horizons(lens.iter().sum(), m, r, opts)?;
    enough_windows(lens, p, p, f, m + r)
}

/// Whether the factor for past `build` (≥ `past`) and future f over experiments of `lens`
/// samples has the windows the identification with past `past` needs
/// ((p + f)(m + r) + 1, as [`identify_cov`] requires), and one window per experiment:
/// checked before the accumulation.
fn enough_windows(lens: &[usize], build: usize, past: usize, f: usize, d: usize) -> Result<()> {
    let l = build.saturating_add(f);
    let samples: usize = lens.iter().sum();
    if let Some(&n) = lens.iter().find(|&&n| n < l) {
        return Err(IdentError::TooShort {
            have: n,
            need: l,
            why: format!("one window of past {build} + future {f} samples per experiment"),
        });
    }
    let windows: usize = lens.iter().map(|&n| n + 1 - l).sum();
    let need = past.saturating_add(f).saturating_mul(d).saturating_add(1);
    if windows < need {
        return Err(IdentError::TooShort {
            have: samples,
            need: need.saturating_add(l - 1),
            why: format!("at least {need} windows for past {past}, future {f}"),
        });
    }
    Ok(())
}

/// Horizons from the options or the defaults ([`default_horizons`] for SSARX, the past
/// shortened first for CVA and MOESP), checked against the order (without `opts.past`, the
/// past returned is the first one the automatic choice tries).
pub fn horizons(samples: usize, m: usize, r: usize, opts: &Options) -> Result<(usize, usize)> {
    let (dp, df) = match (opts.past, opts.future) {
        (Some(p), Some(f)) => (p, f),
        _ if opts.method == Method::Ssarx => default_horizons(samples, m, r, opts.order, opts.max_order)?,
        _ => open_loop_horizons(samples, m, r, opts.order, opts.max_order)?,
    };
    let p = opts.past.unwrap_or(dp.max(opts.future.unwrap_or(0)));
    let f = opts.future.unwrap_or(df.min(p.saturating_add(1)));
    if f > p.saturating_add(1) {
        return Err(IdentError::Settings(format!(
            "future horizon {f} exceeds past horizon {p} + 1 (the ARX order must cover the future Markov parameters)"
        )));
    }
    if let Some(n) = opts.order {
        let most = f.saturating_mul(m).min(p.saturating_mul(m + r));
        if n == 0 || n > most {
            return Err(IdentError::Settings(format!(
                "order {n} is not possible with past {p}, future {f}: it must be between 1 and {most}"
            )));
        }
    }
    Ok((p, f))
}

/// Samples needed for past p and future f: 10 windows per past regressor, plus one window.
fn samples_needed(p: usize, f: usize, m: usize, r: usize) -> usize {
    p.saturating_mul(m + r)
        .saturating_mul(10)
        .saturating_add(p)
        .saturating_add(f)
}

/// Conditioning of the regressions, as computed (in square-root form).
#[derive(Debug, Clone, PartialEq)]
pub struct Conditioning {
    /// κ₂ of the high-order ARX regressor data R Xᵀ (SSARX step 1); the regressor
    /// covariance, which normal equations would solve with, has κ² (for CVA and MOESP: of the
    /// future inputs' data, from which u_f is projected out).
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

/// A canonical correlation analysis between two maps Z and P of the window, from their
/// square-root data: R Zᵀ = Q_z R_z, R Pᵀ = Q_p R_p, so R_zᵀR_z and R_pᵀR_p are the Gram
/// matrices 𝒵ᵀ𝒵, 𝒫ᵀ𝒫 and the canonical correlations are the singular values of
/// Q_zᵀ Q_p = R_z⁻ᵀ (𝒵ᵀ𝒫) R_p⁻¹ (Björck & Golub 1973). Singular vectors sorted by
/// decreasing correlation.
pub(super) struct Cca {
    pub q_z: DMatrix<f64>,
    pub r_z: DMatrix<f64>,
    pub q_p: DMatrix<f64>,
    pub rp: DMatrix<f64>,
    /// Left singular vectors of Q_zᵀ Q_p (columns, Z side).
    pub u: DMatrix<f64>,
    /// Right singular vectors (rows, P side).
    pub v_t: DMatrix<f64>,
    /// The canonical correlations, nonincreasing, clipped to 1.
    pub correlations: Vec<f64>,
    /// κ₂ of the data R Pᵀ.
    pub past_cond: f64,
}

pub(super) fn cca(cov: &StackFactor, zmap: &DMatrix<f64>, past_map: &DMatrix<f64>, zwhat: &str) -> Result<Cca> {
    let (q_z, r_z, _) = thin_qr(cov.data(zmap), zwhat)?;
    let (q_p, rp, past_cond) = thin_qr(cov.data(past_map), "the covariance of the past")?;
    let svd = q_z.tr_mul(&q_p).svd(true, true);
    let (u, v_t) = match (svd.u, svd.v_t) {
        (Some(u), Some(v)) => (u, v),
        _ => {
            return Err(IdentError::SingularCovariance(
                "SVD of the canonical correlations failed".into(),
            ))
        }
    };
    let s = &svd.singular_values;
    let mut idx: Vec<usize> = (0..s.len()).collect();
    idx.sort_by(|&a, &b| s[b].total_cmp(&s[a]));
    Ok(Cca {
        u: DMatrix::from_fn(u.nrows(), idx.len(), |i, j| u[(i, idx[j])]),
        v_t: DMatrix::from_fn(idx.len(), v_t.ncols(), |i, j| v_t[(idx[i], j)]),
        correlations: idx.iter().map(|&i| s[i].min(1.0)).collect(),
        q_z,
        r_z,
        q_p,
        rp,
        past_cond,
    })
}

/// The order: given, or the SVC minimizer over 1..=`nmax`. Returns (criterion, SVC
/// minimizer, order used).
pub(super) fn order(
    cc: &[f64],
    opts: &Options,
    m: usize,
    r: usize,
    windows: usize,
    nmax: usize,
) -> Result<(Vec<f64>, usize, usize)> {
    let (criterion, best) = choose_order(cc, opts, m, r, windows, nmax)?;
    let n = match opts.order {
        Some(n) if n <= cc.len() => n,
        Some(n) => {
            return Err(IdentError::Settings(format!(
                "order {n} exceeds the {} canonical correlations available",
                cc.len()
            )))
        }
        None => best,
    };
    Ok((criterion, best, n))
}

/// A model in the scaled units of the factor, as a method computes it.
pub(super) struct Scaled {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
    pub k: DMatrix<f64>,
    /// Innovation covariance.
    pub noise: DMatrix<f64>,
    pub correlations: Vec<f64>,
    /// SVC criterion for n = 0..=nmax and its minimizer over n ≥ 1.
    pub criterion: Vec<f64>,
    pub best: usize,
    pub nmax: usize,
    pub regression_cond: f64,
    pub past_cond: f64,
}

fn identify_fixed(cov: &StackFactor, dt: f64, opts: &Options) -> Result<Identified> {
    let (m, r, p, f) = (cov.m, cov.r, cov.past, cov.future);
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
    let s = match opts.method {
        Method::Ssarx => ssarx::estimate(cov, opts)?,
        Method::Cva | Method::Moesp => open_loop::estimate(cov, opts)?,
    };
    let n = s.a.nrows();
    // Undo the scaling.
    let diag = |v: Vec<f64>| DMatrix::from_diagonal(&nalgebra::DVector::from_vec(v));
    let sy = diag(cov.scale[..m].to_vec());
    let sy_inv = diag(cov.scale[..m].iter().map(|s| 1.0 / s).collect());
    let su_inv = diag(cov.scale[m..].iter().map(|s| 1.0 / s).collect());
    let model = StateSpace::discrete(s.a.clone(), &s.b * &su_inv, &sy * &s.c, &sy * &s.d * &su_inv, dt)?;
    let k_phys = &s.k * &sy_inv;
    let noise_phys = &sy * ((&s.noise + s.noise.transpose()) * 0.5) * &sy;
    let rho = predictor_radius(&s.a, &s.k, &s.c)?;
    let cc = s.correlations;
    let order_choice =
        OrderChoice {
            given: opts.order.is_some(),
            criterion: s.criterion,
            explanation: match opts.order {
                Some(n) => format!("order {n} as given"),
                None => format!(
                "order {} minimizes SVC(n) = sigma_(n+1)^2 + n(2m+r)ln(N)/N over n = 1..{} (canonical correlations {})",
                s.best,
                s.nmax,
                cc.iter().take(s.nmax + 2).map(|v| format!("{v:.3}")).collect::<Vec<_>>().join(", ")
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
        predictor_stable: rho < 1.0,
        conditioning: Conditioning {
            regression: s.regression_cond,
            past: s.past_cond,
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
