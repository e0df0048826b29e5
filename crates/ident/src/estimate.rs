//! The whole estimation a careful engineer runs: subspace estimate, automatic order and
//! feedthrough chosen on held-out data, prediction-error refinement.
//!
//! 1. **Held-out split.** With several experiments the last one is held out; with one, its
//!    last `holdout` fraction (default 1/3). The automatic choices are scored there; the final
//!    model is estimated on everything.
//! 2. **Feedthrough** ([`Feedthrough::Auto`]): if the data look closed-loop (the input of a
//!    D = 0 model correlated with its past residuals) *and* the input is correlated with the
//!    residual within the sample, a direct term of the plant cannot be told from one of the
//!    controller, and D = 0 is kept (the paper's plants are strictly proper; a free D would
//!    absorb the controller's direct term). Otherwise D is estimated when it lowers the
//!    held-out error by more than two standard errors of the error sum, 2·√(2/N_v).
//! 3. **Order** (when not given): every order up to `max_order` is identified from the
//!    factor of the estimation part and scored by its held-out error (one-step prediction,
//!    or simulation in the simulation focus, initial states estimated); with refinement,
//!    the three best of each feedthrough choice are refined on the estimation part and
//!    scored again. The smallest order within 2·√(2/N_v) of the best score is chosen (the
//!    canonical correlations' SVC criterion is reported beside it).
//! 4. **Refinement** ([`crate::pem`]) of the full-record subspace model in the chosen focus.

use crate::error::{IdentError, Result};
use crate::pem::{self, Evaluation, Evaluator, Focus, RefineOptions, Refined, Status};
use crate::record::{Record, Segment};
use crate::subspace::{self, Identified, Options};
use crate::validate::{validate_record, Feedback};
use nalgebra::DMatrix;
use washout_core::StateSpace;

/// Whether the model has a direct term D.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feedthrough {
    /// Chosen from the data (see the module docs).
    Auto,
    /// Estimated.
    Estimate,
    /// D = 0.
    Zero,
}

/// Options of [`estimate`].
#[derive(Debug, Clone, PartialEq)]
pub struct EstimateOptions {
    /// The subspace step (its `feedthrough` is set from [`EstimateOptions::feedthrough`]).
    pub subspace: Options,
    pub feedthrough: Feedthrough,
    pub focus: Focus,
    /// Refine by prediction-error minimization (default true).
    pub refine: bool,
    /// Fraction of a single record held out for the automatic choices (default 1/3).
    pub holdout: f64,
}

impl Default for EstimateOptions {
    fn default() -> Self {
        EstimateOptions {
            subspace: Options::default(),
            feedthrough: Feedthrough::Auto,
            focus: Focus::Prediction,
            refine: true,
            holdout: 1.0 / 3.0,
        }
    }
}

/// One candidate of the automatic choice, with its held-out scores.
#[derive(Debug, Clone)]
pub struct Candidate {
    pub order: usize,
    pub feedthrough: bool,
    /// Held-out score of the subspace model (None: unstable in the focus' sense).
    pub subspace: Option<Evaluation>,
    /// Held-out score after refinement on the estimation part (when refined).
    pub refined: Option<Evaluation>,
    /// SVC value of the order (canonical correlations of the estimation part).
    pub svc: Option<f64>,
}

impl Candidate {
    /// The score that ranks it: refined when refined, else the subspace one.
    pub fn score(&self) -> Option<f64> {
        self.refined.as_ref().or(self.subspace.as_ref()).map(|e| e.cost)
    }
}

/// What the automatic choices saw and decided.
#[derive(Debug, Clone, Default)]
pub struct Choice {
    /// The held-out part, in words (empty when nothing was chosen automatically).
    pub holdout: String,
    pub candidates: Vec<Candidate>,
    pub order: String,
    pub feedthrough: String,
}

/// The result: the subspace model of the chosen order and feedthrough on the whole record,
/// its refinement, and the choices.
#[derive(Debug, Clone)]
pub struct Estimate {
    pub subspace: Identified,
    pub refined: Option<Refined>,
    pub choice: Choice,
    pub feedthrough: bool,
}

impl Estimate {
    /// The final model, innovation gain and noise covariance: the refined ones unless the
    /// refinement kept the subspace model (or did not run).
    pub fn model(&self) -> (&StateSpace, &DMatrix<f64>, &DMatrix<f64>) {
        match &self.refined {
            Some(r) if !matches!(r.status, Status::Kept(_)) => (&r.model, &r.k, &r.noise_cov),
            _ => (&self.subspace.model, &self.subspace.k, &self.subspace.noise_cov),
        }
    }
}

/// Subspace estimate, automatic order and feedthrough, refinement (see the module docs).
pub fn estimate(data: &dyn Record, dt: f64, opts: &EstimateOptions) -> Result<Estimate> {
    if !(opts.holdout > 0.0 && opts.holdout < 1.0) {
        return Err(IdentError::Settings(format!(
            "the held-out fraction must be between 0 and 1, got {}",
            opts.holdout
        )));
    }
    let lens = data.lengths()?;
    let mut choice = Choice::default();
    let auto_order = opts.subspace.order.is_none();
    let mut feed = match opts.feedthrough {
        Feedthrough::Estimate => Some(true),
        Feedthrough::Zero => Some(false),
        Feedthrough::Auto => None,
    };
    if feed.is_none() {
        // The feedback / direct-term check: feedback from a model with D free (whose
        // residuals carry no direct-term misfit), the within-sample response from D = 0.
        let free = subspace::identify_record(
            data,
            dt,
            &Options {
                feedthrough: true,
                ..opts.subspace.clone()
            },
        )?;
        let zero = subspace::identify_record(
            data,
            dt,
            &Options {
                feedthrough: false,
                ..opts.subspace.clone()
            },
        )?;
        if let Some(why) = ambiguous_direct_term(data, &free, &zero)? {
            choice.feedthrough = why;
            feed = Some(false);
        }
    }
    let mut order = opts.subspace.order;
    if auto_order || feed.is_none() {
        let total: usize = lens.iter().sum();
        let (head, tail, words) = split(&lens, total, opts.holdout);
        choice.holdout = words;
        let head_rec = Segment {
            record: data,
            from: head.0,
            to: head.1,
        };
        let tail_rec = Segment {
            record: data,
            from: tail.0,
            to: tail.1,
        };
        let judge = Evaluator::new(&tail_rec)?;
        let feeds: Vec<bool> = match feed {
            Some(f) => vec![f],
            None => vec![false, true],
        };
        for &f in &feeds {
            let sub = Options {
                feedthrough: f,
                ..opts.subspace.clone()
            };
            choice
                .candidates
                .extend(score_orders(&head_rec, &judge, dt, &sub, opts)?);
        }
        let scores: Vec<f64> = choice.candidates.iter().filter_map(|c| c.score()).collect();
        let best = scores.iter().copied().fold(f64::INFINITY, f64::min);
        if best.is_finite() {
            let slack = 2.0 * (2.0 / judge.samples().max(1) as f64).sqrt();
            // Smallest order within the slack of the best; at equal order D = 0 first.
            let mut pool: Vec<&Candidate> = choice
                .candidates
                .iter()
                .filter(|c| c.score().is_some_and(|s| s <= best * (1.0 + slack)))
                .collect();
            pool.sort_by_key(|c| (c.order, c.feedthrough));
            let pick = pool[0].clone();
            if auto_order {
                choice.order = format!(
                    "order {} has the smallest held-out {} error within {:.1} % of the best ({})",
                    pick.order,
                    focus_word(opts.focus),
                    100.0 * slack,
                    choice.holdout
                );
                order = Some(pick.order);
            }
            if feed.is_none() {
                let other = choice
                    .candidates
                    .iter()
                    .filter(|c| c.order == pick.order && c.feedthrough != pick.feedthrough)
                    .filter_map(|c| c.score())
                    .next();
                let with = if pick.feedthrough { pick.score() } else { other };
                let without = if pick.feedthrough { other } else { pick.score() };
                choice.feedthrough = match (with, without) {
                (Some(w), Some(wo)) => format!(
                    "D {}: held-out error {:.4e} with D, {:.4e} without (D is kept when it lowers the error by more than {:.1} %)",
                    if pick.feedthrough { "estimated" } else { "= 0" },
                    w,
                    wo,
                    100.0 * slack
                ),
                _ => format!("D {}: the other choice gave no stable model", if pick.feedthrough { "estimated" } else { "= 0" }),
            };
                feed = Some(pick.feedthrough);
            }
        } else {
            // Nothing to rank: keep the given or SVC order and D = 0, and say so.
            if feed.is_none() {
                choice.feedthrough = "D = 0: no candidate was stable on the held-out data (in the sense of the focus), so the held-out error could not decide".into();
                feed = Some(false);
            }
            if auto_order {
                choice.order =
                    "no candidate was stable on the held-out data: order from the canonical correlations (SVC)".into();
            }
        }
    }
    let feedthrough = feed.unwrap_or(false);
    if choice.feedthrough.is_empty() {
        choice.feedthrough = format!("D {} as asked", if feedthrough { "estimated" } else { "= 0" });
    }
    let final_opts = Options {
        order,
        feedthrough,
        ..opts.subspace.clone()
    };
    let (mut sub, full_cov) = subspace::identify_record_with_factor(data, dt, &final_opts)?;
    if auto_order {
        sub.order_choice.given = false;
        sub.order_choice.explanation = format!(
            "{}; SVC of the canonical correlations would choose {}",
            choice.order,
            svc_choice(&sub).map_or("-".into(), |n| n.to_string())
        );
    }
    let refined = if opts.refine {
        let ro = RefineOptions {
            feedthrough,
            ..RefineOptions::new(opts.focus)
        };
        let cov = full_cov.with_past(sub.past)?;
        Some(refine_from_starts(&cov, dt, &final_opts, &sub, data, &ro)?)
    } else {
        None
    };
    Ok(Estimate {
        subspace: sub,
        refined,
        choice,
        feedthrough,
    })
}

/// The candidates of one feedthrough choice: every order (or the given one) identified from
/// the factor of the estimation part `head` and scored on the held-out part by `judge`; with
/// refinement, the three best (stable ones first) refined on `head` and scored again.
fn score_orders(
    head: &dyn Record,
    judge: &Evaluator,
    dt: f64,
    sub: &Options,
    opts: &EstimateOptions,
) -> Result<Vec<Candidate>> {
    let (head_id, cov) = subspace::identify_record_with_factor(head, dt, sub)?;
    let cov = cov.with_past(head_id.past)?;
    let orders: Vec<usize> = match opts.subspace.order {
        Some(n) => vec![n],
        None => (1..head_id.order_choice.criterion.len()).collect(),
    };
    let mut cands: Vec<(Candidate, Identified)> = Vec::new();
    for n in orders {
        let fixed = Options {
            order: Some(n),
            ..sub.clone()
        };
        let Ok(id) = subspace::identify_cov(&cov, dt, &fixed) else {
            continue;
        };
        let candidate = Candidate {
            order: n,
            feedthrough: sub.feedthrough,
            subspace: judge.evaluate(&id.model, Some(&id.k), opts.focus)?,
            refined: None,
            svc: head_id.order_choice.criterion.get(n).copied(),
        };
        cands.push((candidate, id));
    }
    if opts.refine {
        // Stable subspace models by held-out cost, then the unstable ones (they can still be
        // refined: they are stabilized first).
        let mut ranked: Vec<usize> = (0..cands.len()).collect();
        ranked.sort_by(|&a, &b| {
            let cost = |i: usize| cands[i].0.subspace.as_ref().map_or(f64::INFINITY, |e| e.cost);
            cost(a).total_cmp(&cost(b))
        });
        let ro = RefineOptions {
            feedthrough: sub.feedthrough,
            lags: 0,
            ..RefineOptions::new(opts.focus)
        };
        for &i in ranked.iter().take(3) {
            match refine_from_starts(&cov, dt, sub, &cands[i].1, head, &ro) {
                Ok(rf) if !matches!(rf.status, Status::Kept(_)) => {
                    cands[i].0.refined = judge.evaluate(&rf.model, Some(&rf.k), opts.focus)?;
                }
                _ => {}
            }
        }
    }
    Ok(cands.into_iter().map(|c| c.0).collect())
}

/// The refinement of the best of several starting models of the same order on `data`: in
/// the simulation focus the output-error cost has local minima, so the SSARX model, the CVA
/// model and the SSARX model of half the past (all from the same factor) are refined and the
/// lowest cost on `data` wins; in the prediction focus the SSARX model alone. The result
/// reports the fit before refinement of `primary` (the model the user's options give); it is
/// `primary`'s own refinement ([`Status::Kept`] included) when no other start does better.
/// An error is `primary`'s; the other starts are skipped when they fail.
fn refine_from_starts(
    cov: &crate::cov::StackFactor,
    dt: f64,
    sub: &Options,
    primary: &Identified,
    data: &dyn Record,
    ro: &RefineOptions,
) -> Result<Refined> {
    let refine = |id: &Identified| pem::refine(&id.model, Some(&id.k), data, Some(&id.means), ro);
    let first = refine(primary)?;
    let mut others = Vec::new();
    if ro.focus == Focus::Simulation {
        let fixed = Options {
            order: Some(primary.order),
            ..sub.clone()
        };
        let cva = Options {
            method: subspace::Method::Cva,
            ..fixed.clone()
        };
        others.extend(subspace::identify_cov(cov, dt, &cva));
        let half = (cov.past / 2).max(cov.future.saturating_sub(1)).max(1);
        if half < cov.past {
            others.extend(cov.with_past(half).and_then(|c| subspace::identify_cov(&c, dt, &fixed)));
        }
    }
    let improved = |r: &Refined| !matches!(r.status, Status::Kept(_));
    let best = others
        .iter()
        .filter_map(|id| refine(id).ok())
        .filter(improved)
        .min_by(|a, b| a.cost_after.total_cmp(&b.cost_after));
    Ok(match best {
        Some(mut b) if !improved(&first) || b.cost_after < first.cost_after => {
            b.fit_before = first.fit_before;
            b.cost_before = first.cost_before;
            b
        }
        _ => first,
    })
}

fn focus_word(f: Focus) -> &'static str {
    match f {
        Focus::Prediction => "one-step prediction",
        Focus::Simulation => "simulation",
    }
}

/// The SVC minimizer over n ≥ 1 of an identification's criterion.
fn svc_choice(id: &Identified) -> Option<usize> {
    let c = &id.order_choice.criterion;
    (1..c.len()).min_by(|&a, &b| c[a].total_cmp(&c[b]))
}

/// (estimation range, held-out range, description) over the samples counted across
/// experiments.
fn split(lens: &[usize], total: usize, frac: f64) -> ((usize, usize), (usize, usize), String) {
    if lens.len() >= 2 {
        let last = *lens.last().unwrap_or(&0);
        let cut = total - last;
        (
            (0, cut),
            (cut, total),
            format!("held out: the last experiment, {last} samples"),
        )
    } else {
        let keep = ((total as f64) * (1.0 - frac)).round() as usize;
        (
            (0, keep),
            (keep, total),
            format!(
                "held out: samples {}..{} of {total} (the last {:.0} %)",
                keep + 1,
                total,
                100.0 * frac
            ),
        )
    }
}

/// Closed-loop data whose input responds within the sample: the direct term is ambiguous.
/// Feedback: the input u(k) correlated with past residuals e(k − τ), τ ≥ 1, of the model
/// with D free; the within-sample response: u(k) correlated with e(k) of the D = 0 model.
fn ambiguous_direct_term(data: &dyn Record, free: &Identified, zero: &Identified) -> Result<Option<String>> {
    if free.model.ninputs() == 0 {
        return Ok(None);
    }
    let lags = 25;
    // The two validation passes are independent: side by side on two threads.
    let (with_d, without_d) = std::thread::scope(|s| {
        let other = s.spawn(|| cross_correlations(data, zero, lags));
        let first = cross_correlations(data, free, lags);
        (first, other.join())
    });
    let (rf, band) = with_d?;
    let (r0, _) = without_d.map_err(|_| IdentError::Internal("a validation thread stopped".into()))??;
    let feedback = Feedback::from_cross(&rf, band);
    let lag0 = r0.iter().flatten().map(|r| r[lags].abs()).fold(0.0f64, f64::max);
    if feedback.seen() && lag0 > band {
        Ok(Some(format!(
            "D = 0 kept: the data look closed-loop (the input is correlated with past residuals at {} of {} lags) and the input responds within the sample (|r(u, e)| = {lag0:.3} > {band:.4} at lag 0): a direct term of the plant cannot be told from one of the controller (--feedthrough forces it)",
            feedback.outside, feedback.tested
        )))
    } else {
        Ok(None)
    }
}

/// The input–residual cross-correlations of a model's one-step residuals (the layout of
/// [`crate::validate::ResidualTests::cross_corr`]) and their 99 % band.
fn cross_correlations(data: &dyn Record, id: &Identified, lags: usize) -> Result<(Vec<Vec<Vec<f64>>>, f64)> {
    let val = validate_record(&id.model, &id.k, id.means.clone(), data, lags, 0)?;
    Ok((val.tests.cross_corr, val.tests.band))
}
