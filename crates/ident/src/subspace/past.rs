//! The automatic past horizon: p chosen so that ρ(A − KC)^p < [`PAST_TARGET`], where A − KC
//! is the predictor matrix of the identified model. For SSARX the high-order ARX model of
//! step 1 is truncated at lag p and its error decays like ρ(A − KC)^p; for CVA and MOESP the
//! state estimate from the last p samples is the Kalman filter started p samples ago, whose
//! difference from the steady one decays at the same rate. ρ is itself estimated from a
//! model identified with some past, hence the iteration of [`identify_auto_past`].

use super::{identify_fixed, Identified, Options};
use crate::cov::StackFactor;
use crate::error::Result;

/// The target of the automatic past: ρ(A − KC)^p below this (the ARX truncation error of
/// SSARX step 1 decays like ρ(Ã)^p, Ã = A − KC the predictor matrix).
pub const PAST_TARGET: f64 = 0.02;

/// Largest past the automatic choice considers, whatever the data allow (the factor has
/// ((p + f)·d)² numbers and each sample costs ≈ 2((p + f)·d)² flops).
pub const MAX_AUTO_PAST: usize = 200;

/// Largest past the data size allows (N ≥ 10·p·(m+r) + p + f), at most [`MAX_AUTO_PAST`] and
/// within the window limit (p + f)(m + r) ≤ [`crate::cov::MAX_WINDOW`].
pub fn past_limit(samples: usize, m: usize, r: usize, future: usize) -> usize {
    let d = (m + r).max(1);
    let per = d.saturating_mul(10).saturating_add(1);
    let window = (crate::cov::MAX_WINDOW / d).saturating_sub(future);
    (samples.saturating_sub(future) / per).min(MAX_AUTO_PAST).min(window)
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
    first_past
        .saturating_mul(2)
        .min(past_limit(samples, m, r, future))
        .max(first_past)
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
                build: next.saturating_mul(2).min(limit),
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
