//! The JSON model format of docs/formats.md, as strings (reading and writing files is the
//! caller's business).
//!
//! Matrices are arrays of rows; `dt` absent or `null` means continuous time; an empty `a`
//! means a static gain (then `b` and `c` may be empty, their other dimension taken from `d`).
//! Identified models add `k` (n×m) and `noise_cov` (m×m); designed washout controllers add
//! `f` (r×n), `l` (n×m), `"kind": "washout"` and the design's `margins`. Unknown fields are
//! ignored.

use crate::error::{Error, Result};
use crate::lti::{Domain, StateSpace};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// A model file: a state-space system plus the optional fields of docs/formats.md.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelFile {
    pub system: StateSpace,
    /// Innovation gain K (n×m) of an identified model.
    pub k: Option<DMatrix<f64>>,
    /// Innovation covariance (m×m) of an identified model.
    pub noise_cov: Option<DMatrix<f64>>,
    /// State-feedback gain F (r×n of the plant) a washout controller was built from.
    pub f: Option<DMatrix<f64>>,
    /// Observer gain L (n×m of the plant) a washout controller was built from.
    pub l: Option<DMatrix<f64>>,
    /// `"washout"` for a designed washout controller.
    pub kind: Option<String>,
    /// The margins of the design on its plant and the warnings it was written with
    /// (informational: written by `washout design`, not needed to run the controller).
    pub margins: Option<MarginRecord>,
}

/// Margins of a designed controller on the plant it was designed for, as stored in the
/// controller file under `"margins"`. Margins that do not exist (e.g. the gain margins of a
/// MIMO loop) are absent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct MarginRecord {
    /// min_ω σ_min(I − P K): the distance of the loop from instability.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modulus_margin: Option<f64>,
    /// Its frequency (rad/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modulus_margin_freq: Option<f64>,
    /// Gain increase factor that destabilizes (SISO).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain_margin_upper: Option<f64>,
    /// Gain decrease factor that destabilizes (SISO).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain_margin_lower: Option<f64>,
    /// Phase margin in degrees (SISO).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase_margin_deg: Option<f64>,
    /// max_ω σ_max(K).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peak_gain: Option<f64>,
    /// The warnings the design was written with, one line each.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

impl MarginRecord {
    /// The record of a design's [`crate::washout::Margins`] and peak gain (non-finite values
    /// left out).
    pub fn new(m: &crate::washout::Margins, peak_gain: f64, warnings: Vec<String>) -> Self {
        let fin = |v: f64| v.is_finite().then_some(v);
        MarginRecord {
            modulus_margin: fin(m.modulus_margin),
            modulus_margin_freq: fin(m.modulus_margin_freq),
            gain_margin_upper: m.gain_margin_upper.and_then(fin),
            gain_margin_lower: m.gain_margin_lower.and_then(fin),
            phase_margin_deg: m.phase_margin_deg.and_then(fin),
            peak_gain: fin(peak_gain),
            warnings,
        }
    }
}

type Rows = Vec<Vec<f64>>;

#[derive(Serialize, Deserialize)]
struct Raw {
    a: Rows,
    b: Rows,
    c: Rows,
    d: Rows,
    #[serde(default)]
    dt: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    k: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    noise_cov: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    f: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    l: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    kind: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    margins: Option<MarginRecord>,
}

impl ModelFile {
    /// A bare system with no optional fields.
    pub fn new(system: StateSpace) -> Self {
        ModelFile {
            system,
            k: None,
            noise_cov: None,
            f: None,
            l: None,
            kind: None,
            margins: None,
        }
    }

    /// Parses and validates a model from JSON text.
    pub fn from_json(text: &str) -> Result<Self> {
        let raw: Raw = serde_json::from_str(text).map_err(|e| Error::Format(e.to_string()))?;
        let d = matrix(&raw.d, "d", None)?;
        let (m, r) = d.shape();
        let a = matrix(&raw.a, "a", Some(0))?;
        let n = a.nrows();
        let b = matrix(&raw.b, "b", (n == 0).then_some(r))?;
        let b = if n == 0 && b.nrows() == 0 {
            DMatrix::zeros(0, r)
        } else {
            b
        };
        let c = matrix(&raw.c, "c", (n == 0).then_some(0))?;
        let c = if n == 0 && c.ncols() == 0 {
            DMatrix::zeros(m, 0)
        } else {
            c
        };
        let domain = match raw.dt {
            None => Domain::Continuous,
            Some(dt) => Domain::discrete(dt)?,
        };
        let system = StateSpace::new(a, b, c, d, domain)?;
        let opt = |rows: &Option<Rows>, name: &str, shape: (usize, usize)| -> Result<Option<DMatrix<f64>>> {
            match rows {
                None => Ok(None),
                Some(rows) => {
                    let mtx = matrix(rows, name, None)?;
                    let mtx = if mtx.is_empty() {
                        DMatrix::zeros(shape.0, shape.1)
                    } else {
                        mtx
                    };
                    if mtx.shape() != shape {
                        return Err(Error::Dimension(format!(
                            "`{name}` is {}x{}, expected {}x{}",
                            mtx.nrows(),
                            mtx.ncols(),
                            shape.0,
                            shape.1
                        )));
                    }
                    crate::linalg::check_finite(&mtx, name)?;
                    Ok(Some(mtx))
                }
            }
        };
        let k = opt(&raw.k, "k", (n, m))?;
        let noise_cov = opt(&raw.noise_cov, "noise_cov", (m, m))?;
        // f and l belong to the plant the controller was designed for: plant inputs = our
        // outputs (r_p = m), plant outputs = our inputs (m_p = r); the plant order is free.
        let f = match &raw.f {
            None => None,
            Some(rows) => Some(matrix(rows, "f", None)?),
        };
        let l = match &raw.l {
            None => None,
            Some(rows) => Some(matrix(rows, "l", None)?),
        };
        Ok(ModelFile {
            system,
            k,
            noise_cov,
            f,
            l,
            kind: raw.kind,
            margins: raw.margins,
        })
    }

    /// Serializes to pretty JSON (full precision: f64 values round-trip exactly).
    pub fn to_json(&self) -> String {
        let s = &self.system;
        let raw = Raw {
            a: rows(s.a()),
            b: rows(s.b()),
            c: rows(s.c()),
            d: rows(s.d()),
            dt: s.dt(),
            k: self.k.as_ref().map(rows),
            noise_cov: self.noise_cov.as_ref().map(rows),
            f: self.f.as_ref().map(rows),
            l: self.l.as_ref().map(rows),
            kind: self.kind.clone(),
            margins: self.margins.clone(),
        };
        serde_json::to_string_pretty(&raw).expect("finite matrices always serialize")
    }
}

fn rows(m: &DMatrix<f64>) -> Rows {
    (0..m.nrows()).map(|i| m.row(i).iter().copied().collect()).collect()
}

/// Matrix from an array of rows; `empty_cols` gives the column count to use for `[]`.
fn matrix(rows: &Rows, name: &str, empty_cols: Option<usize>) -> Result<DMatrix<f64>> {
    if rows.is_empty() {
        return Ok(DMatrix::zeros(0, empty_cols.unwrap_or(0)));
    }
    let nc = rows[0].len();
    for (i, r) in rows.iter().enumerate() {
        if r.len() != nc {
            return Err(Error::Dimension(format!(
                "`{name}` row {} has {} entries, row 1 has {nc}",
                i + 1,
                r.len()
            )));
        }
    }
    Ok(DMatrix::from_fn(rows.len(), nc, |i, j| rows[i][j]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let text = r#"{"a": [[0.9, 0.1], [0.0, 0.8]], "b": [[0.0], [1.0]], "c": [[1.0, 0.0]], "d": [[0.0]], "dt": 0.02, "extra": 1}"#;
        let m = ModelFile::from_json(text).unwrap();
        assert_eq!(m.system.dt(), Some(0.02));
        assert_eq!(m.system.a()[(0, 1)], 0.1);
        let back = ModelFile::from_json(&m.to_json()).unwrap();
        assert_eq!(back, m);
        let gain = ModelFile::from_json(r#"{"a": [], "b": [], "c": [], "d": [[2.0, 1.0]]}"#).unwrap();
        assert_eq!(
            (gain.system.nstates(), gain.system.ninputs(), gain.system.noutputs()),
            (0, 2, 1)
        );
        assert!(matches!(
            ModelFile::from_json(r#"{"a": [[1.0, 2.0], [3.0]], "b": [[1.0],[1.0]], "c": [[1.0, 0.0]], "d": [[0.0]]}"#),
            Err(Error::Dimension(_))
        ));
        assert!(matches!(
            ModelFile::from_json(r#"{"a": [[1.0]], "b": [[1.0]], "c": [[1.0]]}"#),
            Err(Error::Format(_))
        ));
        assert!(matches!(
            ModelFile::from_json(r#"{"a": [[1.0]], "b": [[1.0]], "c": [[1.0]], "d": [[0.0]], "dt": -1}"#),
            Err(Error::SamplingTime(_))
        ));
        assert!(matches!(
            ModelFile::from_json(r#"{"a": [[1.0]], "b": [[1.0]], "c": [[1.0]], "d": [[0.0]], "k": [[1.0, 2.0]]}"#),
            Err(Error::Dimension(_))
        ));
    }
}
