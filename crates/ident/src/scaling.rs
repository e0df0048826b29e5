//! Identification independent of the data's units: every channel multiplied by a power of two
//! before any sum is formed, the results converted back exactly.
//!
//! The estimators form sums of products of samples ([`crate::cov`], [`crate::gram`], the fit
//! and residual sums of [`crate::validate`], [`crate::compare`] and [`crate::pem`]). Squares of
//! data near 1e160 exceed the largest double (≈ 1.8e308) and squares of data near 1e-300 fall
//! below the smallest, so such data looked constant. [`Scaling::of`] picks for each channel the
//! power of two 2⁻ᵉ that brings its largest |value| ([`Record::magnitudes`]) into [0.5, 1);
//! [`Scaled`] is the record with every sample multiplied by it. Multiplying by a power of two
//! changes only the exponent, so the scaled samples are exact, and so are the conversions of
//! models between the two units ([`Scaling::model_to_scaled`], [`Scaling::model_from_scaled`]):
//! with y_s = G_y y and u_s = G_u u (G diagonal, the state unchanged) the model
//! (A, B, C, D, K, Σ_e) is (A, B G_u⁻¹, G_y C, G_y D G_u⁻¹, K G_y⁻¹, G_y Σ_e G_y) in scaled
//! units, and the state may be multiplied by a power of two too (a model of the data's units
//! applied to scaled data keeps states of the data's size otherwise). A change of units by a
//! power of two therefore changes no digit of an identification, and any other change of
//! units only the rounding of the samples.
//!
//! The public entry points that read a record ([`crate::estimate::estimate`],
//! [`crate::cov::accumulate_record`], [`crate::validate::validate_record`],
//! [`crate::compare::compare`], [`crate::pem::refine`], [`crate::pem::Evaluator`]) scale it
//! themselves; on a record that is already scaled the factors are 1 and nothing is copied.

use crate::cov::FactorMemo;
use crate::error::{IdentError, Result};
use crate::record::{whole_samples, Event, Record};
use nalgebra::DMatrix;
use washout_core::StateSpace;

/// Per-channel power-of-two factors, channels [y; u].
#[derive(Debug, Clone, PartialEq)]
pub struct Scaling {
    m: usize,
    gains: Vec<f64>,
}

/// 2ᵏ, k clamped to the exponents of doubles (-1074 ..= 1023; below -1022 subnormal, still
/// exact).
fn pow2(k: i32) -> f64 {
    let k = k.clamp(-1074, 1023);
    if k < -1022 {
        f64::from_bits(1u64 << (k + 1074))
    } else {
        f64::from_bits(((k + 1023) as u64) << 52)
    }
}

/// The exponent e with |v| = f·2ᵉ, f in [0.5, 1) (v finite and nonzero).
fn exponent(v: f64) -> i32 {
    let v = v.abs();
    if v < f64::MIN_POSITIVE {
        // Subnormal: scale into the normal range first (exact).
        return exponent(v * pow2(64)) - 64;
    }
    ((v.to_bits() >> 52) & 0x7ff) as i32 - 1022
}

/// The factor for a channel of largest |value| `mag`: 2⁻ᵉ with mag·2⁻ᵉ in [0.5, 1); 1 for a
/// channel that is zero or not finite (left to the estimators' own checks).
pub fn gain(mag: f64) -> f64 {
    if mag.is_finite() && mag > 0.0 {
        pow2(-exponent(mag))
    } else {
        1.0
    }
}

impl Scaling {
    /// The factors of `data` (from [`Record::magnitudes`]).
    pub fn of(data: &dyn Record) -> Result<Scaling> {
        let (m, r) = data.channels();
        let mags = data.magnitudes()?;
        if mags.len() != m + r {
            return Err(IdentError::Dimension(format!(
                "{} channel magnitudes for {m} outputs and {r} inputs",
                mags.len()
            )));
        }
        Ok(Scaling {
            m,
            gains: mags.iter().map(|&g| gain(g)).collect(),
        })
    }

    /// No scaling, for m outputs and r inputs.
    pub fn identity(m: usize, r: usize) -> Scaling {
        Scaling {
            m,
            gains: vec![1.0; m + r],
        }
    }

    /// The same factors with every output's replaced by the smallest of them: for measures
    /// whose least squares sum the outputs unweighted (the initial states of
    /// [`crate::compare`]), which a different factor per output would weight differently.
    pub fn common_output_factor(mut self) -> Scaling {
        let g = self.gains[..self.m].iter().copied().fold(f64::INFINITY, f64::min);
        if g.is_finite() {
            self.gains[..self.m].iter_mut().for_each(|v| *v = g);
        }
        self
    }

    /// Every factor is 1.
    pub fn is_identity(&self) -> bool {
        self.gains.iter().all(|&g| g == 1.0)
    }

    /// The factors, channels [y; u].
    pub fn gains(&self) -> &[f64] {
        &self.gains
    }

    fn gy(&self) -> &[f64] {
        &self.gains[..self.m]
    }

    fn gu(&self) -> &[f64] {
        &self.gains[self.m..]
    }

    /// `data` with every sample multiplied by its channel's factor.
    pub fn record<'a>(&self, data: &'a dyn Record) -> Result<Scaled<'a>> {
        let mags = data.magnitudes()?;
        Ok(Scaled {
            data,
            scaling: self.clone(),
            magnitudes: mags.iter().zip(&self.gains).map(|(v, g)| v * g).collect(),
            memo: data.factor_memo().map(|_| FactorMemo::default()),
        })
    }

    /// Per-experiment means [ȳ; ū] in scaled units.
    pub fn means_to_scaled(&self, means: &[Vec<f64>]) -> Vec<Vec<f64>> {
        means
            .iter()
            .map(|v| v.iter().zip(&self.gains).map(|(x, g)| x * g).collect())
            .collect()
    }

    /// Per-experiment means [ȳ; ū] in the data's units.
    pub fn means_from_scaled(&self, means: &[Vec<f64>]) -> Vec<Vec<f64>> {
        means
            .iter()
            .map(|v| v.iter().zip(&self.gains).map(|(x, g)| x / g).collect())
            .collect()
    }

    /// Output values (one per output) in the data's units.
    pub fn outputs_from_scaled(&self, y: &[f64]) -> Vec<f64> {
        y.iter().zip(self.gy()).map(|(v, g)| v / g).collect()
    }

    /// The plot tail of a validation in the data's units (its y, prediction and simulation).
    pub fn tail_from_scaled(&self, tail: &mut [crate::validate::TailSample]) {
        for s in tail {
            s.1 = self.outputs_from_scaled(&s.1);
            s.2 = self.outputs_from_scaled(&s.2);
            s.3 = self.outputs_from_scaled(&s.3);
        }
    }

    /// An output covariance (m×m) in the data's units, G_y⁻¹ Σ G_y⁻¹. Entries beyond the range
    /// of doubles become ±∞ or 0 (see [`representable`]).
    pub fn covariance_from_scaled(&self, cov: &DMatrix<f64>) -> DMatrix<f64> {
        let gy = self.gy();
        DMatrix::from_fn(cov.nrows(), cov.ncols(), |i, j| {
            cov[(i, j)] / gy.get(i).copied().unwrap_or(1.0) / gy.get(j).copied().unwrap_or(1.0)
        })
    }

    /// A model in the data's units (deviations from the means) and its K, in scaled units,
    /// with its state multiplied by a power of two t (returned) that balances the input and
    /// output maps: a model of the data's units applied to scaled data would otherwise keep
    /// states of the data's size (1e160), whose squares overflow. Conversions are exact.
    pub fn model_to_scaled(
        &self,
        model: &StateSpace,
        k: Option<&DMatrix<f64>>,
    ) -> Result<(StateSpace, Option<DMatrix<f64>>, f64)> {
        let (gy, gu) = (self.gy(), self.gu());
        self.check_model(model)?;
        let b = DMatrix::from_fn(model.nstates(), model.ninputs(), |i, j| model.b()[(i, j)] / gu[j]);
        let c = DMatrix::from_fn(model.noutputs(), model.nstates(), |i, j| model.c()[(i, j)] * gy[i]);
        let d = DMatrix::from_fn(model.noutputs(), model.ninputs(), |i, j| {
            model.d()[(i, j)] * gy[i] / gu[j]
        });
        let k = k.map(|k| {
            DMatrix::from_fn(k.nrows(), k.ncols(), |i, j| {
                k[(i, j)] / gy.get(j).copied().unwrap_or(1.0)
            })
        });
        let what = "the model in the scaled units of the data";
        finite(&b, "B", what)?;
        finite(&c, "C", what)?;
        finite(&d, "D", what)?;
        if let Some(k) = &k {
            finite(k, "K", what)?;
        }
        // t = 2^round((log2‖C‖ − log2‖[B K]‖)/2): ‖t·[B K]‖ ≈ ‖C/t‖.
        let largest = |m: &DMatrix<f64>| m.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let into = largest(&b).max(k.as_ref().map_or(0.0, largest));
        let out = largest(&c);
        let t = match (into > 0.0, out > 0.0) {
            (true, true) => pow2(((exponent(out) - exponent(into)) as f64 / 2.0).round() as i32),
            (false, true) => pow2(exponent(out)),
            _ => 1.0,
        };
        let (b, c, k) = (b * t, c / t, k.map(|k| k * t));
        Ok((rebuild(model, b, c, d)?, k, t))
    }

    /// A model (and its K) in scaled units whose state is t times the data-unit model's (1
    /// for a model identified from the scaled data), in the data's units. An entry beyond
    /// the range of doubles there is an error (the model cannot be written in these units).
    pub fn model_from_scaled(
        &self,
        model: &StateSpace,
        k: &DMatrix<f64>,
        t: f64,
    ) -> Result<(StateSpace, DMatrix<f64>)> {
        let (gy, gu) = (self.gy(), self.gu());
        self.check_model(model)?;
        let b = DMatrix::from_fn(model.nstates(), model.ninputs(), |i, j| model.b()[(i, j)] * gu[j] / t);
        let c = DMatrix::from_fn(model.noutputs(), model.nstates(), |i, j| model.c()[(i, j)] / gy[i] * t);
        let d = DMatrix::from_fn(model.noutputs(), model.ninputs(), |i, j| {
            model.d()[(i, j)] / gy[i] * gu[j]
        });
        let k = DMatrix::from_fn(k.nrows(), k.ncols(), |i, j| {
            k[(i, j)] * gy.get(j).copied().unwrap_or(1.0) / t
        });
        let what = "the identified model in the data's units";
        finite(&b, "B", what)?;
        finite(&c, "C", what)?;
        finite(&d, "D", what)?;
        finite(&k, "K", what)?;
        Ok((rebuild(model, b, c, d)?, k))
    }

    fn check_model(&self, model: &StateSpace) -> Result<()> {
        if model.noutputs() != self.m || model.ninputs() != self.gains.len() - self.m {
            return Err(IdentError::Dimension(format!(
                "the model has {} output(s) and {} input(s), the data {} and {}",
                model.noutputs(),
                model.ninputs(),
                self.m,
                self.gains.len() - self.m
            )));
        }
        Ok(())
    }
}

/// Whether every entry of a covariance converted to the data's units is a finite double and
/// none that was nonzero became zero or subnormal (its digits lost): else it cannot be written
/// in those units.
pub fn representable(scaled: &DMatrix<f64>, unscaled: &DMatrix<f64>) -> bool {
    scaled
        .iter()
        .zip(unscaled.iter())
        .all(|(s, u)| u.is_finite() && (*s == 0.0 || u.abs() >= f64::MIN_POSITIVE))
}

/// The same model (A, dt) with new B, C, D.
fn rebuild(model: &StateSpace, b: DMatrix<f64>, c: DMatrix<f64>, d: DMatrix<f64>) -> Result<StateSpace> {
    Ok(StateSpace::new(model.a().clone(), b, c, d, model.domain())?)
}

/// An error naming the matrix whose entries left the range of doubles.
fn finite(mat: &DMatrix<f64>, name: &str, what: &str) -> Result<()> {
    if let Some(v) = mat.iter().find(|v| !v.is_finite()) {
        return Err(IdentError::Settings(format!(
            "{what} has an entry of {name} beyond the range of doubles ({v}); rescale the data"
        )));
    }
    Ok(())
}

/// A record with every sample multiplied by its channel's factor ([`Scaling::record`]).
pub struct Scaled<'a> {
    data: &'a dyn Record,
    scaling: Scaling,
    magnitudes: Vec<f64>,
    /// A memo of factors when the record has one (its samples never change).
    memo: Option<FactorMemo>,
}

impl Scaled<'_> {
    /// The factors.
    pub fn scaling(&self) -> &Scaling {
        &self.scaling
    }
}

impl Record for Scaled<'_> {
    fn channels(&self) -> (usize, usize) {
        self.data.channels()
    }
    fn names(&self) -> Vec<String> {
        self.data.names()
    }
    fn lengths(&self) -> Result<Vec<usize>> {
        self.data.lengths()
    }
    fn magnitudes(&self) -> Result<Vec<f64>> {
        Ok(self.magnitudes.clone())
    }
    fn factor_memo(&self) -> Option<&FactorMemo> {
        self.memo.as_ref()
    }
    fn pass(&self, sink: &mut dyn FnMut(Event<'_>) -> Result<()>) -> Result<()> {
        let (m, r) = self.data.channels();
        let (gy, gu) = (self.scaling.gy().to_vec(), self.scaling.gu().to_vec());
        let (mut ys, mut us) = (Vec::new(), Vec::new());
        self.data.pass(&mut |ev| match ev {
            Event::Samples { y, u } => {
                whole_samples(y, u, m, r)?;
                scaled_rows(y, &gy, &mut ys);
                scaled_rows(u, &gu, &mut us);
                sink(Event::Samples { y: &ys, u: &us })
            }
            Event::End => sink(Event::End),
        })
    }
}

/// The row-major samples `x` (rows of `g.len()` channels) times the channel factors `g`, into
/// `out` (a loop the compiler vectorizes; one factor for a single channel).
fn scaled_rows(x: &[f64], g: &[f64], out: &mut Vec<f64>) {
    out.clear();
    out.resize(x.len(), 0.0);
    match g {
        [] => {}
        [g] => out.iter_mut().zip(x).for_each(|(o, v)| *o = v * g),
        _ => {
            for (o, v) in out.chunks_exact_mut(g.len()).zip(x.chunks_exact(g.len())) {
                o.iter_mut().zip(v).zip(g).for_each(|((o, v), g)| *o = v * g);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gains_bring_the_largest_value_into_half_to_one() {
        for v in [
            1.0,
            0.5,
            0.75,
            3.0,
            1e160,
            1e-300,
            4.9e-324,
            1.7976931348623157e308,
            2.0f64.powi(-1022),
        ] {
            let g = gain(v);
            let s = v * g;
            assert_eq!(g.log2(), g.log2().round(), "{v}: {g} is a power of two");
            if v >= 2f64.powi(-1000) {
                assert!((0.5..1.0).contains(&s), "{v} * {g} = {s}");
            } else {
                // Subnormal: the factor is the largest double power of two.
                assert!(s > 0.0 && s < 1.0, "{v} * {g} = {s}");
            }
        }
        assert_eq!(gain(0.0), 1.0);
        assert_eq!(gain(f64::INFINITY), 1.0);
        assert_eq!(gain(f64::NAN), 1.0);
    }

    #[test]
    fn models_convert_exactly_both_ways() {
        let s = Scaling {
            m: 1,
            gains: vec![2f64.powi(-531), 2f64.powi(40)],
        };
        let a = DMatrix::from_row_slice(2, 2, &[0.5, 0.1, -0.2, 0.3]);
        let model = StateSpace::discrete(
            a,
            DMatrix::from_row_slice(2, 1, &[1.0, -3.0]),
            DMatrix::from_row_slice(1, 2, &[0.25, 7.0]),
            DMatrix::from_row_slice(1, 1, &[1.5]),
            0.1,
        )
        .unwrap();
        let k = DMatrix::from_row_slice(2, 1, &[0.3, 0.6]);
        let (ms, ks, t) = s.model_to_scaled(&model, Some(&k)).unwrap();
        let (back, kb) = s.model_from_scaled(&ms, &ks.unwrap(), t).unwrap();
        assert_eq!(back, model);
        assert_eq!(kb, k);
        // The covariance of y_s = g y is g² Σ: converted back exactly.
        let cov = DMatrix::from_element(1, 1, 2.5 * 2f64.powi(-1062));
        assert_eq!(s.covariance_from_scaled(&cov)[(0, 0)], 2.5);
        // Out of range in the data's units: an error naming the matrix.
        let big = Scaling {
            m: 1,
            gains: vec![2f64.powi(-1000), 2f64.powi(1000)],
        };
        let e = big.model_from_scaled(&model, &k, 1.0).unwrap_err().to_string();
        assert!(e.contains("entry of D"), "{e}");
    }
}
