//! The whole estimation a careful engineer runs: subspace estimate, focus, horizons, order
//! and feedthrough chosen on held-out data, prediction-error refinement.
//!
//! 1. **Feedback check.** A subspace model with D free is identified on the whole record and
//!    its one-step residuals are correlated with the input at lags 1…25 ([`Feedback`]): the
//!    data look closed-loop when the input is correlated with past residuals.
//! 2. **Focus** (when not given): prediction (one-step error, K free) on closed-loop data,
//!    where it is consistent and a simulation error is not; simulation (output error, K = 0)
//!    otherwise, the model that reproduces the output from the input alone.
//! 3. **Held-out split.** With several experiments the last one is held out; with one, its
//!    last `holdout` fraction (default 1/3). The automatic choices are scored there; the final
//!    model is estimated on everything. The held-out score is the one-step prediction error
//!    on closed-loop data and the simulation error otherwise (which tests the input-to-output
//!    dynamics a one-step predictor can hide behind K), initial states estimated.
//! 4. **Past horizon** (without `past`): the pasts max(f − 1, 1), 1.5 f, 2 f, 3 f, 4 f and the
//!    ρ(A − KC)^p rule's ([`subspace::identify_auto_past`]) are tried from one factor of the
//!    estimation part; the past whose best subspace model (over orders and feedthrough) has the
//!    smallest held-out score is used. (On the flexible robot arm record the ρ^p rule takes
//!    the largest past the data allow, where the input is no longer persistently exciting.)
//! 5. **Order and feedthrough** (when not given): every order up to `max_order`, with and
//!    without D, is identified with that past, refined on the estimation part
//!    ([`CANDIDATE_ITERATIONS`] iterations, enough to rank) and scored. Every candidate is
//!    compared with the best one by the *paired* difference of their squared held-out errors,
//!    whose standard error (long-run variance, [`Paired`]) cancels the error both models share.
//!    The candidates within two standard errors of the best are the ones the held-out data
//!    cannot tell apart; among them the order nearest the canonical correlations' SVC order
//!    is chosen (the smaller at equal distance), D = 0 first. A direct term is therefore only
//!    estimated when every model without it is significantly worse; on closed-loop data whose
//!    input responds within the sample it is kept at 0 whatever the scores (a plant's direct
//!    term cannot be told from the controller's).
//! 6. **Refinement** ([`crate::pem`]) of the full-record subspace model in the focus. In the
//!    simulation focus (whose cost has local minima) from the best of several starts, each
//!    refined on the estimation part and scored on the held-out part.

use crate::error::{IdentError, Result};
use crate::pem::{self, Evaluation, Evaluator, Focus, Paired, RefineOptions, Refined, Status};
use crate::record::{Record, Segment};
use crate::scaling::Scaling;
use crate::subspace::{self, Identified, Options};
use crate::validate::{validate_record, Feedback, Validation};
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
    /// The refinement's focus; None chooses it from the data (see the module docs).
    pub focus: Option<Focus>,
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
            focus: None,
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
    /// The paired comparison of its held-out errors with the best candidate's (when it was
    /// compared: the candidates of smaller order than the chosen one, and the chosen one).
    pub versus_best: Option<Paired>,
}

/// The model a candidate was scored with (refined when refined).
struct Scored {
    model: StateSpace,
    k: DMatrix<f64>,
}

impl Scored {
    fn pair(&self) -> (&StateSpace, Option<&DMatrix<f64>>) {
        (&self.model, Some(&self.k))
    }
}

impl Candidate {
    /// The score that ranks it: refined when refined, else the subspace one.
    pub fn score(&self) -> Option<f64> {
        self.refined.as_ref().or(self.subspace.as_ref()).map(|e| e.cost)
    }
}

/// What the automatic choices saw and decided.
#[derive(Debug, Clone)]
pub struct Choice {
    /// The focus, and why.
    pub focus: String,
    /// The held-out part, in words (empty when nothing was chosen automatically).
    pub holdout: String,
    /// The error the held-out scores measure (see the module docs).
    pub score_focus: Focus,
    /// The past horizon: how it was chosen, and the best held-out score of each past tried.
    pub past: String,
    pub pasts: Vec<(usize, Option<f64>)>,
    pub candidates: Vec<Candidate>,
    pub order: String,
    pub feedthrough: String,
    /// The start of the refinement in the simulation focus, and why (empty: the subspace
    /// model, the only start).
    pub start: String,
}

/// A model the feedback check validated: model, gain, channel means, validation (in the
/// scaled units of the estimation, [`crate::scaling`]).
type Checked = (StateSpace, DMatrix<f64>, Vec<Vec<f64>>, Validation);

/// The result: the subspace model of the chosen order and feedthrough on the whole record,
/// its refinement, and the choices.
#[derive(Debug, Clone)]
pub struct Estimate {
    /// The focus of the refinement (as asked, or chosen: [`Choice::focus`] says why).
    pub focus: Focus,
    pub subspace: Identified,
    pub refined: Option<Refined>,
    pub choice: Choice,
    pub feedthrough: bool,
    /// The validations the feedback check made, for [`Estimate::validation`].
    checked: Vec<Checked>,
    /// The factors the data were scaled by ([`crate::scaling`]); the fields above are in the
    /// data's units.
    scaling: Scaling,
    /// The final model, its K and the channel means in the scaled units.
    scaled: (StateSpace, DMatrix<f64>, Vec<Vec<f64>>),
    /// The final noise covariance in the scaled units.
    scaled_noise: DMatrix<f64>,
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

    /// Is the final model's predictor A − KC stable? (The subspace step's verdict when it is
    /// the final model, else from the refined model's eigenvalues.)
    pub fn predictor_stable(&self) -> bool {
        match &self.refined {
            None => self.subspace.predictor_stable,
            Some(_) => {
                let (m, k, _) = self.model();
                washout_core::linalg::eigvals(&(m.a() - k * m.c())).is_ok_and(|e| e.iter().all(|z| z.norm() < 1.0))
            }
        }
    }

    /// The validation of the final model on `data` (the record it was estimated on) with
    /// `lags` residual lags and the last `tail` samples kept. When the final model is one the
    /// feedback check already validated (the unrefined D-free or D = 0 model of the given
    /// order), with [`FEEDBACK_LAGS`] lags and [`REPORT_TAIL`] samples, that validation is
    /// returned and the record is not read again.
    pub fn validation(&self, data: &dyn Record, lags: usize, tail: usize) -> Result<Validation> {
        let (model, k, means) = &self.scaled;
        let cached = (lags == FEEDBACK_LAGS && tail == REPORT_TAIL)
            .then(|| {
                self.checked
                    .iter()
                    .find(|(m, kk, mu, _)| m == model && kk == k && mu == means)
                    .map(|(.., v)| v.clone())
            })
            .flatten();
        let mut v = match cached {
            Some(v) => v,
            None if self.scaling.is_identity() => validate_record(model, k, means.clone(), data, lags, tail)?,
            None => validate_record(model, k, means.clone(), &self.scaling.record(data)?, lags, tail)?,
        };
        self.scaling.tail_from_scaled(&mut v.tail);
        Ok(v)
    }

    /// The final noise covariance in the data's units when every entry is a double there
    /// (data near 1e160 have a covariance near 1e320, beyond them): None otherwise.
    pub fn representable_noise_cov(&self) -> Option<&DMatrix<f64>> {
        let (_, _, noise) = self.model();
        crate::scaling::representable(&self.scaled_noise, noise).then_some(noise)
    }

    /// The factors the data were scaled by for the estimation (powers of two, channels
    /// [y; u]; see [`crate::scaling`]).
    pub fn scaling(&self) -> &Scaling {
        &self.scaling
    }

    /// The estimate made in the units of `scaling`'s scaled data, in the data's units.
    fn into_units(mut self, scaling: Scaling) -> Result<Estimate> {
        let id = &mut self.subspace;
        (id.model, id.k) = scaling.model_from_scaled(&id.model, &id.k, 1.0)?;
        id.noise_cov = scaling.covariance_from_scaled(&id.noise_cov);
        id.means = scaling.means_from_scaled(&id.means);
        if let Some(r) = self.refined.as_mut() {
            (r.model, r.k) = scaling.model_from_scaled(&r.model, &r.k, 1.0)?;
            r.noise_cov = scaling.covariance_from_scaled(&r.noise_cov);
        }
        self.scaling = scaling;
        Ok(self)
    }
}

/// Subspace estimate, automatic order and feedthrough, refinement (see the module docs). The
/// settings are checked first ([`subspace::check_options`]); the data are scaled by powers of
/// two ([`crate::scaling`]) and the models converted back, so that the result does not depend
/// on the data's units.
pub fn estimate(data: &dyn Record, dt: f64, opts: &EstimateOptions) -> Result<Estimate> {
    if !(opts.holdout > 0.0 && opts.holdout < 1.0) {
        return Err(IdentError::Settings(format!(
            "the held-out fraction must be between 0 and 1, got {}",
            opts.holdout
        )));
    }
    if !(dt.is_finite() && dt > 0.0) {
        return Err(IdentError::Settings(format!(
            "sampling time must be positive, got {dt}"
        )));
    }
    let (m, r) = data.channels();
    subspace::check_options(m, r, &opts.subspace)?;
    let scaling = Scaling::of(data)?;
    if scaling.is_identity() {
        return estimate_scaled(data, dt, opts);
    }
    estimate_scaled(&scaling.record(data)?, dt, opts)?.into_units(scaling)
}

/// [`estimate`] on data already scaled (all in the units of `data`).
fn estimate_scaled(data: &dyn Record, dt: f64, opts: &EstimateOptions) -> Result<Estimate> {
    let lens = data.lengths()?;
    // A given past must fit the whole record and, when something is chosen on held-out data
    // (the order, or D unless given), its estimation part: checked before any pass.
    let (m, r) = data.channels();
    subspace::check_given_past_fits(&lens, m, r, &opts.subspace)?;
    if opts.subspace.order.is_none() || opts.feedthrough == Feedthrough::Auto {
        let (head, _, _) = split_record(data, &lens, opts.holdout);
        subspace::check_given_past_fits(&head.lengths()?, m, r, &opts.subspace)?;
    }
    let mut choice = Choice {
        focus: String::new(),
        holdout: String::new(),
        score_focus: Focus::Prediction,
        past: String::new(),
        pasts: Vec::new(),
        candidates: Vec::new(),
        order: String::new(),
        feedthrough: String::new(),
        start: String::new(),
    };
    let auto_order = opts.subspace.order.is_none();
    let mut feed = match opts.feedthrough {
        Feedthrough::Estimate => Some(true),
        Feedthrough::Zero => Some(false),
        Feedthrough::Auto => None,
    };
    // Feedback: the input correlated with past one-step residuals of a subspace model with
    // D free (whose residuals carry no direct-term misfit). Without a given feedthrough the
    // D = 0 model's residuals are needed too (its within-sample response): the two
    // validation passes are independent and run side by side.
    let free = subspace::identify_record(
        data,
        dt,
        &Options {
            feedthrough: true,
            ..opts.subspace.clone()
        },
    )?;
    // With D = 0, the order and the past given, the D = 0 model is validated beside it too
    // (its factor is the memo's when the record keeps one): it is then the final subspace
    // model, whose validation the report reuses instead of a further pass.
    let final_is_zero = feed == Some(false) && opts.subspace.order.is_some() && opts.subspace.past.is_some();
    let zero = if feed.is_none() || final_is_zero {
        Some(subspace::identify_record(
            data,
            dt,
            &Options {
                feedthrough: false,
                ..opts.subspace.clone()
            },
        )?)
    } else {
        None
    };
    let (free_val, zero_val) = validate_side_by_side(data, &free, zero.as_ref())?;
    let feedback = Feedback::from_cross(&free_val.tests.cross_corr, free_val.tests.band);
    let closed_loop = free.model.ninputs() == 0 || feedback.seen();
    let focus = match opts.focus {
        Some(f) => {
            choice.focus = format!("{} as asked", focus_name(f));
            f
        }
        None if closed_loop => {
            choice.focus = format!(
                "{} (automatic): the data look closed-loop (the input is correlated with past residuals at {} of {} lags, largest {:.3} against the 99 % band {:.4}), where only the prediction error is consistent",
                focus_name(Focus::Prediction),
                feedback.outside,
                feedback.tested,
                feedback.largest,
                feedback.band
            );
            Focus::Prediction
        }
        None => {
            choice.focus = format!(
                "{} (automatic): no feedback seen (the input is uncorrelated with past residuals: {} of {} lags outside the 99 % band, largest {:.3} against {:.4}), so the model is fitted to reproduce the output from the input alone (--focus prediction for the one-step predictor)",
                focus_name(Focus::Simulation),
                feedback.outside,
                feedback.tested,
                feedback.largest,
                feedback.band
            );
            Focus::Simulation
        }
    };
    if let (None, Some(zero_val)) = (feed, &zero_val) {
        if let Some(why) = ambiguous_direct_term(&feedback, zero_val) {
            choice.feedthrough = why;
            feed = Some(false);
        }
    }
    let mut order = opts.subspace.order;
    let auto_past = opts.subspace.past.is_none();
    let mut past = opts.subspace.past;
    if auto_order || feed.is_none() || auto_past {
        let (head_rec, tail_rec, words) = split_record(data, &lens, opts.holdout);
        choice.holdout = words;
        let judge = Evaluator::new(&tail_rec)?;
        let feeds: Vec<bool> = match feed {
            Some(f) => vec![f],
            None => vec![false, true],
        };
        // The held-out score: one-step prediction under feedback (a simulation error is
        // then biased), else the simulation error, which tests the input-to-output
        // dynamics that a one-step predictor can hide behind K.
        choice.score_focus = if focus == Focus::Simulation || closed_loop {
            focus
        } else {
            Focus::Simulation
        };
        let (head_cov, chosen_past) = head_factor(&head_rec, dt, opts, &feeds, &judge, &mut choice)?;
        if auto_past {
            past = Some(chosen_past);
        }
        let mut models: Vec<Scored> = Vec::new();
        for &f in &feeds {
            let sub = Options {
                feedthrough: f,
                past: Some(chosen_past),
                ..opts.subspace.clone()
            };
            for (c, m) in score_orders(
                &head_rec,
                &judge,
                dt,
                &sub,
                opts,
                &head_cov,
                (focus, choice.score_focus),
            )? {
                choice.candidates.push(c);
                models.push(m);
            }
        }
        let best = (0..choice.candidates.len())
            .filter(|&i| choice.candidates[i].score().is_some())
            .min_by(|&a, &b| {
                let s = |i: usize| choice.candidates[i].score().unwrap_or(f64::INFINITY);
                s(a).total_cmp(&s(b))
            });
        if let Some(best) = best {
            // The candidates the held-out data cannot tell from the best: the paired
            // difference of squared errors within two standard errors. Among them, the order
            // nearest the canonical correlations' SVC order (the smaller one at equal
            // distance), D = 0 first.
            for i in 0..choice.candidates.len() {
                if i != best && choice.candidates[i].score().is_some() {
                    choice.candidates[i].versus_best =
                        judge.compare(models[i].pair(), models[best].pair(), choice.score_focus)?;
                }
            }
            let equivalent = |i: usize| {
                i == best
                    || choice.candidates[i]
                        .versus_best
                        .is_some_and(|p| p.mean <= 2.0 * p.std_error)
            };
            let best_c = choice.candidates[best].clone();
            let svc_order = choice
                .candidates
                .iter()
                .filter(|c| c.feedthrough == best_c.feedthrough)
                .filter_map(|c| c.svc.map(|v| (v, c.order)))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map_or(best_c.order, |(_, n)| n);
            let pick = (0..choice.candidates.len())
                .filter(|&i| equivalent(i))
                .min_by_key(|&i| {
                    let c = &choice.candidates[i];
                    (c.order.abs_diff(svc_order), c.order, c.feedthrough)
                })
                .unwrap_or(best);
            let picked = choice.candidates[pick].clone();
            if auto_order {
                let tied: Vec<String> = {
                    let mut o: Vec<usize> = (0..choice.candidates.len())
                        .filter(|&i| equivalent(i))
                        .map(|i| choice.candidates[i].order)
                        .collect();
                    o.sort_unstable();
                    o.dedup();
                    o.iter().map(|n| n.to_string()).collect()
                };
                choice.order = format!(
                    "order {}: the smallest held-out {} error is order {}'s{}; the held-out data cannot tell orders {} from it (paired squared-error difference within two standard errors), and of these order {} is nearest the SVC order {svc_order} ({})",
                    picked.order,
                    focus_word(choice.score_focus),
                    best_c.order,
                    if best_c.feedthrough { " (with D)" } else { "" },
                    tied.join(", "),
                    picked.order,
                    choice.holdout
                );
                order = Some(picked.order);
            }
            if feed.is_none() {
                // The other feedthrough choice at the picked order, compared pairwise.
                let other = (0..choice.candidates.len()).find(|&i| {
                    let c = &choice.candidates[i];
                    c.order == picked.order && c.feedthrough != picked.feedthrough && c.score().is_some()
                });
                let (with_d, without_d) = if picked.feedthrough {
                    (Some(pick), other)
                } else {
                    (other, Some(pick))
                };
                let verdict = match (with_d, without_d) {
                    (Some(w), Some(wo)) => judge.compare(models[w].pair(), models[wo].pair(), choice.score_focus)?,
                    _ => None,
                };
                choice.feedthrough = match verdict {
                    Some(p) => format!(
                        "D {}: on the held-out data, D changes the mean squared error by {:.2e} ± {:.2e} at order {} (D is estimated only when the model without it is more than two standard errors worse than the best)",
                        if picked.feedthrough { "estimated" } else { "= 0" },
                        p.mean,
                        p.std_error,
                        picked.order
                    ),
                    None => format!(
                        "D {}: the other choice gave no model stable on the held-out data",
                        if picked.feedthrough { "estimated" } else { "= 0" }
                    ),
                };
                feed = Some(picked.feedthrough);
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
        past,
        ..opts.subspace.clone()
    };
    let (mut sub, full_cov) = subspace::identify_record_with_factor(data, dt, &final_opts)?;
    if auto_past && !choice.past.is_empty() {
        sub.past_choice.given = false;
        sub.past_choice.explanation = format!(
            "{}; on the whole record, with past {}: rho^p = {:.2e}",
            choice.past, sub.past, sub.past_choice.rho_p
        );
    }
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
            ..RefineOptions::new(focus)
        };
        let cov = full_cov.with_past(sub.past)?;
        let (r, start) = refine_from_starts(&cov, dt, &final_opts, &sub, data, &ro, opts.holdout)?;
        choice.start = start;
        Some(r)
    } else {
        None
    };
    let mut checked = vec![(free.model, free.k, free.means, free_val)];
    if let (Some(z), Some(v)) = (zero, zero_val) {
        checked.push((z.model, z.k, z.means, v));
    }
    let mut est = Estimate {
        focus,
        scaled: (sub.model.clone(), sub.k.clone(), sub.means.clone()),
        scaled_noise: sub.noise_cov.clone(),
        subspace: sub,
        refined,
        choice,
        feedthrough,
        checked,
        scaling: Scaling::identity(m, r),
    };
    let (model, k, noise) = est.model();
    let (scaled, scaled_noise) = ((model.clone(), k.clone(), est.subspace.means.clone()), noise.clone());
    (est.scaled, est.scaled_noise) = (scaled, scaled_noise);
    Ok(est)
}

/// Levenberg–Marquardt iterations of a candidate's refinement: enough to rank the candidates
/// (on the measured records of `examples/measured/`, 60 iterations took 2–5× the time and
/// changed one choice, between orders whose validation fits differed by 0.4 points); the
/// chosen model is refined to convergence, from several starts.
const CANDIDATE_ITERATIONS: usize = 20;

/// Samples a candidate is refined on: the last ones of the estimation part, at most this many
/// (ranking needs no more; the chosen model is refined on the whole record). On 10⁵ closed-loop
/// samples this cut the automatic choice from 39 s to 19 s and chose the same order.
const CANDIDATE_SAMPLES: usize = 20_000;

/// The candidates of one feedthrough choice: every order (or the given one) identified from
/// the factor of the estimation part `head` and scored on the held-out part by `judge`; with
/// refinement, each refined on `head` (from the subspace model alone) and scored again.
fn score_orders(
    head: &dyn Record,
    judge: &Evaluator,
    dt: f64,
    sub: &Options,
    opts: &EstimateOptions,
    head_cov: &crate::cov::StackFactor,
    (refine_focus, focus): (Focus, Focus),
) -> Result<Vec<(Candidate, Scored)>> {
    let cov = head_cov.with_past(sub.past.unwrap_or(head_cov.past))?;
    let head_id = subspace::identify_cov(
        &cov,
        dt,
        &Options {
            order: None,
            ..sub.clone()
        },
    )?;
    let orders: Vec<usize> = match opts.subspace.order {
        Some(n) => vec![n],
        None => (1..head_id.order_choice.criterion.len()).collect(),
    };
    let mut cands: Vec<(Candidate, Identified, Scored)> = Vec::new();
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
            subspace: judge.evaluate(&id.model, Some(&id.k), focus)?,
            refined: None,
            svc: head_id.order_choice.criterion.get(n).copied(),
            versus_best: None,
        };
        let scored = Scored {
            model: id.model.clone(),
            k: id.k.clone(),
        };
        cands.push((candidate, id, scored));
    }
    if opts.refine {
        let ro = RefineOptions {
            feedthrough: sub.feedthrough,
            lags: 0,
            max_iterations: CANDIDATE_ITERATIONS,
            ..RefineOptions::new(refine_focus)
        };
        // The candidates are refined on (at most) the last CANDIDATE_SAMPLES samples of the
        // estimation part, centred on their own means.
        let total: usize = head.lengths()?.iter().sum();
        let tail = Segment {
            record: head,
            from: total.saturating_sub(CANDIDATE_SAMPLES),
            to: total,
        };
        let cut = total > CANDIDATE_SAMPLES;
        let part: &dyn Record = if cut { &tail } else { head };
        // Two at a time (their costs grow with the order, so they alternate).
        let refined = on_two_threads(
            &cands,
            "refinement",
            |(_, start, _)| -> Result<Option<(Evaluation, Refined)>> {
                let means = (!cut).then_some(start.means.as_slice());
                match pem::refine(&start.model, Some(&start.k), part, means, &ro) {
                    Ok(rf) if !matches!(rf.status, Status::Kept(_)) => {
                        Ok(judge.evaluate(&rf.model, Some(&rf.k), focus)?.map(|e| (e, rf)))
                    }
                    _ => Ok(None),
                }
            },
        )?;
        for ((cand, _, scored), r) in cands.iter_mut().zip(refined) {
            if let Some((e, rf)) = r? {
                cand.refined = Some(e);
                *scored = Scored {
                    model: rf.model,
                    k: rf.k,
                };
            }
        }
    }
    Ok(cands.into_iter().map(|c| (c.0, c.2)).collect())
}

/// The refinement on `data` of the best of several starting models of the same order. In
/// the prediction focus the SSARX model `primary` alone. In the simulation focus the
/// output-error cost has local minima, so the starts are the SSARX model, the CVA and the
/// PO-MOESP models, the SSARX model of half the past (all from the same factor), and the
/// balanced truncation ([`washout_core::reduce`]) of the SSARX model of twice the order (the
/// dominant Hankel directions of a richer model: on the robot arm record at order 4 it finds
/// the two resonances that the same-order starts miss). Each is refined on the estimation
/// part of `data` (the split of the automatic choices, `holdout`) and scored by its
/// simulation error on the held-out part; the best is refined on the whole of `data`.
/// Choosing by the held-out error and not by the cost on `data` matters: on the exchanger
/// record at order 3 (with D) the start of lowest cost on the estimation data validated 1.5
/// points worse than the SSARX start. Returns the refinement and the choice in words (empty in
/// the prediction focus). An error is `primary`'s; the other starts are skipped when they
/// fail. The starts are scored on two threads; the result does not depend on how they are
/// shared.
fn refine_from_starts(
    cov: &crate::cov::StackFactor,
    dt: f64,
    sub: &Options,
    primary: &Identified,
    data: &dyn Record,
    ro: &RefineOptions,
    holdout: f64,
) -> Result<(Refined, String)> {
    let means = Some(primary.means.as_slice());
    let mut others: Vec<(String, StateSpace, DMatrix<f64>)> = Vec::new();
    let own = method_name(primary.method);
    if ro.focus == Focus::Simulation {
        let n = primary.order;
        let fixed = Options {
            order: Some(n),
            ..sub.clone()
        };
        let mut push = |name: String, r: Result<Identified>| {
            if let Ok(id) = r {
                others.push((name, id.model, id.k));
            }
        };
        for method in [subspace::Method::Ssarx, subspace::Method::Cva, subspace::Method::Moesp] {
            if method != primary.method {
                let o = Options {
                    method,
                    ..fixed.clone()
                };
                push(method_name(method).into(), subspace::identify_cov(cov, dt, &o));
            }
        }
        let half = (cov.past / 2).max(cov.future.saturating_sub(1)).max(1);
        if half < cov.past {
            push(
                format!("{own} (half the past)"),
                cov.with_past(half).and_then(|c| subspace::identify_cov(&c, dt, &fixed)),
            );
        }
        let most = (cov.future * cov.m).min(cov.past * cov.d());
        let richer = (2 * n).min(most);
        if richer > n {
            let big = subspace::identify_cov(
                cov,
                dt,
                &Options {
                    order: Some(richer),
                    ..sub.clone()
                },
            );
            let truncated = big
                .ok()
                .and_then(|id| washout_core::reduce::balanced_truncation(&id.model, n).ok());
            if let Some(t) = truncated {
                let k = DMatrix::zeros(n, t.model.noutputs());
                others.push((format!("balanced truncation ({own} of twice the order)"), t.model, k));
            }
        }
    }
    let whole = |m: &StateSpace, k: &DMatrix<f64>| pem::refine(m, Some(k), data, means, ro);
    if others.is_empty() {
        return Ok((whole(&primary.model, &primary.k)?, String::new()));
    }
    let mut starts: Vec<(String, StateSpace, DMatrix<f64>)> =
        vec![(own.into(), primary.model.clone(), primary.k.clone())];
    starts.extend(others);
    // Each start refined on the estimation part of `data` and scored on its held-out part
    // (two threads); the best one is refined on the whole of `data`.
    let (head, tail, words) = split_record(data, &data.lengths()?, holdout);
    let judge = Evaluator::new(&tail)?;
    let score = |(_, m, k): &(String, StateSpace, DMatrix<f64>)| -> Option<f64> {
        let scored = match pem::refine(m, Some(k), &head, None, ro) {
            Ok(r) if !matches!(r.status, Status::Kept(_)) => judge.evaluate(&r.model, Some(&r.k), Focus::Simulation),
            _ => judge.evaluate(m, Some(k), Focus::Simulation),
        };
        scored.ok().flatten().map(|e| e.cost)
    };
    let scores = on_two_threads(&starts, "refinement", score)?;
    let cost = |i: usize| scores[i].unwrap_or(f64::INFINITY);
    let best = (0..starts.len())
        .filter(|&i| scores[i].is_some())
        .min_by(|&a, &b| cost(a).total_cmp(&cost(b)))
        .unwrap_or(0);
    let list: Vec<String> = starts
        .iter()
        .zip(&scores)
        .map(|((name, ..), s)| format!("{name} {}", s.map_or("unstable".into(), |v| format!("{v:.4e}"))))
        .collect();
    let words = format!(
        "{}: the smallest held-out simulation error after refinement on the estimation part ({words}; {})",
        starts[best].0,
        list.join(", ")
    );
    let (_, m, k) = &starts[best];
    let chosen = whole(m, k);
    if best == 0 {
        return Ok((chosen?, words));
    }
    // The other starts may fail; the primary's failure is the error to report.
    match chosen {
        Ok(r) => Ok((r, words)),
        Err(_) => Ok((
            whole(&primary.model, &primary.k)?,
            format!("{words}; its refinement failed, so the {own} start"),
        )),
    }
}

/// The factor of the estimation part `head` and the past horizon: the given one, or (without
/// `--past`) the one whose best subspace model over orders and feedthrough choices has the
/// smallest held-out score. The pasts tried are max(f − 1, 1), 1.5 f, 2 f, 3 f, 4 f and the
/// ρ(A − KC)^p rule's past of [`subspace::identify_auto_past`], within what the data allow;
/// they all come from one factor ([`crate::cov::StackFactor::with_past`]).
fn head_factor(
    head: &dyn Record,
    dt: f64,
    opts: &EstimateOptions,
    feeds: &[bool],
    judge: &Evaluator,
    choice: &mut Choice,
) -> Result<(crate::cov::StackFactor, usize)> {
    let sub = Options {
        feedthrough: feeds[0],
        ..opts.subspace.clone()
    };
    let (rule, cov) = subspace::identify_record_with_factor(head, dt, &sub)?;
    if let Some(p) = opts.subspace.past {
        return Ok((cov, p));
    }
    let (m, r) = head.channels();
    let samples: usize = head.lengths()?.iter().sum();
    let f = cov.future;
    let low = f
        .saturating_sub(1)
        .max(1)
        .max(opts.subspace.order.map_or(1, |n| n.div_ceil(m + r)));
    let limit = subspace::past_limit(samples, m, r, f).max(low);
    let mut pasts: Vec<usize> = [low, (3 * f).div_ceil(2), 2 * f, 3 * f, 4 * f, rule.past]
        .iter()
        .map(|&p| p.clamp(low, limit))
        .collect();
    pasts.sort_unstable();
    pasts.dedup();
    let build = *pasts.last().unwrap_or(&rule.past);
    let cov = if build > cov.past {
        crate::cov::accumulate_record(head, build, f)?
    } else {
        cov
    };
    // Orders up to what the largest past allows (n ≤ f·m and n ≤ p·(m + r)).
    let most = (f * m).min(build * (m + r));
    let orders: Vec<usize> = match opts.subspace.order {
        Some(n) => vec![n],
        None => (1..=opts.subspace.max_order.min(most)).collect(),
    };
    let mut best: Option<(f64, usize)> = None;
    for &p in &pasts {
        let Ok(cp) = cov.with_past(p) else { continue };
        let mut score: Option<f64> = None;
        for &fd in feeds {
            for &n in &orders {
                let o = Options {
                    order: Some(n),
                    feedthrough: fd,
                    past: Some(p),
                    ..opts.subspace.clone()
                };
                let Ok(id) = subspace::identify_cov(&cp, dt, &o) else {
                    continue;
                };
                if let Some(e) = judge.evaluate(&id.model, Some(&id.k), choice.score_focus)? {
                    score = Some(score.map_or(e.cost, |s: f64| s.min(e.cost)));
                }
            }
        }
        choice.pasts.push((p, score));
        if let Some(sc) = score {
            if best.is_none_or(|(b, _)| sc < b) {
                best = Some((sc, p));
            }
        }
    }
    let chosen = best.map_or(rule.past, |(_, p)| p);
    let listed = choice
        .pasts
        .iter()
        .map(|(p, s)| format!("{p}: {}", s.map_or("unstable".into(), |s| format!("{s:.4e}"))))
        .collect::<Vec<_>>()
        .join(", ");
    let rule_text = format!(
        "the rho(A - KC)^p < {} rule gives past {} (rho = {:.4}, rho^p = {:.2e})",
        subspace::PAST_TARGET,
        rule.past,
        rule.past_choice.rho,
        rule.past_choice.rho_p
    );
    choice.past = match best {
        Some(_) => format!(
            "past {chosen}: the smallest held-out {} error of the best subspace model (pasts tried, best error: {listed}); {rule_text}",
            focus_word(choice.score_focus),
        ),
        None => format!("past {chosen}: no past gave a subspace model stable on the held-out data ({listed}); {rule_text}"),
    };
    Ok((cov, chosen))
}

fn focus_name(f: Focus) -> &'static str {
    match f {
        Focus::Prediction => "prediction focus",
        Focus::Simulation => "simulation focus",
    }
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

/// The estimation and held-out parts of `data` ([`split`]) and the split in words.
fn split_record<'a>(data: &'a dyn Record, lens: &[usize], holdout: f64) -> (Segment<'a>, Segment<'a>, String) {
    let (head, tail, words) = split(lens, lens.iter().sum(), holdout);
    let part = |(from, to): (usize, usize)| Segment { record: data, from, to };
    (part(head), part(tail), words)
}

/// Closed-loop data whose input responds within the sample: the direct term is ambiguous.
/// `feedback`: the input u(k) against past residuals e(k − τ), τ ≥ 1, of the model with D
/// free; the within-sample response: u(k) correlated with e(k) of the D = 0 model `zero`.
fn ambiguous_direct_term(feedback: &Feedback, zero: &Validation) -> Option<String> {
    let (cross, band) = (&zero.tests.cross_corr, zero.tests.band);
    // No inputs: nothing to correlate.
    cross.iter().flatten().next()?;
    let lag0 = cross
        .iter()
        .flatten()
        .map(|r| r[FEEDBACK_LAGS].abs())
        .fold(0.0f64, f64::max);
    (feedback.seen() && lag0 > band).then(|| format!(
        "D = 0 kept: the data look closed-loop (the input is correlated with past residuals at {} of {} lags) and the input responds within the sample (|r(u, e)| = {lag0:.3} > {band:.4} at lag 0): a direct term of the plant cannot be told from one of the controller (--feedthrough forces it)",
        feedback.outside, feedback.tested
    ))
}

/// The validations (on the whole record, [`FEEDBACK_LAGS`] lags, the last [`REPORT_TAIL`]
/// samples kept) of the D-free model and, when given, of the D = 0 one, on two threads.
fn validate_side_by_side(
    data: &dyn Record,
    free: &Identified,
    zero: Option<&Identified>,
) -> Result<(Validation, Option<Validation>)> {
    let models: Vec<&Identified> = std::iter::once(free).chain(zero).collect();
    let mut vals = on_two_threads(&models, "validation", |id| {
        validate_record(&id.model, &id.k, id.means.clone(), data, FEEDBACK_LAGS, REPORT_TAIL)
    })?
    .into_iter();
    let free_val = vals
        .next()
        .ok_or_else(|| IdentError::Internal("no validation of the D-free model".into()))??;
    Ok((free_val, vals.next().transpose()?))
}

/// `f` of every item, in item order, on two threads (the items alternate between them, so
/// that costs growing along the list are shared evenly); the results do not depend on the
/// sharing. `what` names the work if a thread stops.
fn on_two_threads<T: Sync, R: Send>(items: &[T], what: &str, f: impl Fn(&T) -> R + Sync) -> Result<Vec<R>> {
    let (mine, theirs) = std::thread::scope(|s| {
        let other = s.spawn(|| items.iter().skip(1).step_by(2).map(&f).collect::<Vec<R>>());
        let mine: Vec<R> = items.iter().step_by(2).map(&f).collect();
        (mine, other.join())
    });
    let theirs = theirs.map_err(|_| IdentError::Internal(format!("a {what} thread stopped")))?;
    let mut out = Vec::with_capacity(items.len());
    let mut theirs = theirs.into_iter();
    for r in mine {
        out.push(r);
        out.extend(theirs.next());
    }
    Ok(out)
}

/// The name of a subspace method in reports.
fn method_name(method: subspace::Method) -> &'static str {
    match method {
        subspace::Method::Ssarx => "SSARX",
        subspace::Method::Cva => "CVA",
        subspace::Method::Moesp => "PO-MOESP",
    }
}

/// Samples at the end of the record a validation keeps for the plot of `washout identify`.
pub const REPORT_TAIL: usize = 500;

/// Lags of the feedback check.
pub const FEEDBACK_LAGS: usize = 25;
