//! The JSON model format of docs/formats.md, as strings (reading and writing files is the
//! caller's business).
//!
//! Matrices are arrays of rows; `dt` absent or `null` means continuous time; an empty `a`
//! means a static gain (then `b` and `c` may be empty, their other dimension taken from `d`).
//! Identified models add `k` (n×m) and `noise_cov` (m×m); designed washout controllers add
//! `f` (r×n), `l` (n×m), `"kind": "washout"` and the design's `margins`.
//!
//! Nothing is read that could be misread: an unknown key is an error that suggests the key
//! that was probably meant (`Ts` → `dt`), a model needs at least one input and one output, and
//! its size is bounded ([`MAX_STATES`], [`MAX_CHANNELS`]; the command line also caps the file
//! at [`MAX_FILE_BYTES`]).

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
#[serde(deny_unknown_fields)]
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

/// The largest model file the command line reads (64 MiB): far above any model this toolkit
/// designs for, far below what would exhaust memory.
pub const MAX_FILE_BYTES: u64 = 64 << 20;
/// The largest state dimension accepted: the designs are O(n³) dense computations (Schur
/// forms, Riccati, frequency sweeps), seconds at this size and hours at n = 3000.
pub const MAX_STATES: usize = 400;
/// The largest number of inputs or of outputs accepted.
pub const MAX_CHANNELS: usize = 100;

/// Names other tools use for our keys.
const ALIASES: [(&str, &str); 12] = [
    ("ts", "dt"),
    ("t", "dt"),
    ("sample_time", "dt"),
    ("sampling_time", "dt"),
    ("sampletime", "dt"),
    ("dt_s", "dt"),
    ("period", "dt"),
    ("kalman_gain", "k"),
    ("noise", "noise_cov"),
    ("noisecov", "noise_cov"),
    ("cov", "noise_cov"),
    ("type", "kind"),
];

/// The error for an unknown key `key` among `known`, with the key probably meant: an alias,
/// the same key in another case, a key it begins with (or that begins with it), or one at
/// edit distance ≤ 2.
fn unknown_key(key: &str, known: &[&str], place: &str) -> Error {
    let lower = key.to_ascii_lowercase();
    let hint = ALIASES
        .iter()
        .find(|(alias, _)| *alias == lower)
        .map(|(_, to)| *to)
        .filter(|to| known.contains(to))
        .or_else(|| known.iter().copied().find(|k| *k == lower))
        .or_else(|| {
            // `noise_covariance` → `noise_cov`, `marg` → `margins`.
            known
                .iter()
                .copied()
                .filter(|k| k.len() >= 2 && lower.len() >= 2)
                .find(|k| lower.starts_with(k) || k.starts_with(lower.as_str()))
        })
        .or_else(|| {
            known
                .iter()
                .copied()
                .map(|k| (edit_distance(&lower, k), k))
                .filter(|(d, _)| *d <= 2)
                .min_by_key(|(d, _)| *d)
                .map(|(_, k)| k)
        });
    let shown: String = key.chars().take(40).collect();
    Error::Format(match hint {
        Some(h) => format!("unknown key `{shown}`{place}: did you mean `{h}`?"),
        None => format!("unknown key `{shown}`{place} (known keys: {})", known.join(", ")),
    })
}

/// Levenshtein distance (short keys only: the caller bounds the work by the key lengths).
fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().take(64).collect();
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.iter().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + usize::from(ca != cb)).min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// A serde error, with the key probably meant when it is an unknown key (serde_json says
/// "unknown field `Ts`, expected one of `a`, `b`, …").
fn format_error(e: serde_json::Error) -> Error {
    let text = e.to_string();
    if let Some(rest) = text.strip_prefix("unknown field `") {
        let key = rest.split('`').next().unwrap_or_default();
        let known: Vec<&str> = rest
            .split_once("expected ")
            .map(|(_, list)| list.split('`').skip(1).step_by(2).collect())
            .unwrap_or_default();
        let place = if known.contains(&"modulus_margin") {
            " in `margins`"
        } else {
            ""
        };
        return unknown_key(key, &known, place);
    }
    Error::Format(text)
}

/// Rows of a matrix, read by [`RowsVisitor`]: refused while reading once it is larger than any
/// model within the limits (so a huge file is refused before it is held in memory).
struct Rows(Vec<Vec<f64>>);

impl std::ops::Deref for Rows {
    type Target = Vec<Vec<f64>>;
    fn deref(&self) -> &Self::Target {
        &self.0
    }
}

impl Serialize for Rows {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        self.0.serialize(s)
    }
}

/// The bound of [`Rows`]: no matrix of a model within the limits is larger in either direction.
const MAX_DIM: usize = if MAX_STATES > MAX_CHANNELS {
    MAX_STATES
} else {
    MAX_CHANNELS
};

/// Reads the rows of the matrix `name`, refusing it once it has more than [`MAX_DIM`] rows
/// or a row more than [`MAX_DIM`] entries.
struct RowsVisitor(&'static str);

impl<'de> serde::de::Visitor<'de> for RowsVisitor {
    type Value = Vec<Vec<f64>>;
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "the matrix `{}` as an array of rows", self.0)
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> std::result::Result<Self::Value, A::Error> {
        let mut rows = Vec::new();
        while let Some(r) = seq.next_element_seed(RowVisitor(self.0))? {
            if rows.len() == MAX_DIM {
                return Err(serde::de::Error::custom(too_large(self.0, "rows")));
            }
            rows.push(r);
        }
        Ok(rows)
    }
}

/// One row of the matrix `name` (a [`serde::de::DeserializeSeed`] so that it knows the name).
struct RowVisitor(&'static str);

impl<'de> serde::de::DeserializeSeed<'de> for RowVisitor {
    type Value = Vec<f64>;
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> std::result::Result<Vec<f64>, D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> serde::de::Visitor<'de> for RowVisitor {
    type Value = Vec<f64>;
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "a row of numbers of `{}`", self.0)
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> std::result::Result<Vec<f64>, A::Error> {
        let mut row = Vec::new();
        while let Some(v) = seq.next_element::<f64>()? {
            if row.len() == MAX_DIM {
                return Err(serde::de::Error::custom(too_large(self.0, "columns")));
            }
            row.push(v);
        }
        Ok(row)
    }
}

/// `Some(rows)` of the optional matrix `name`, `None` for `null`.
struct OptionalRows(&'static str);

impl<'de> serde::de::Visitor<'de> for OptionalRows {
    type Value = Option<Rows>;
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "the matrix `{}` or null", self.0)
    }
    fn visit_none<E: serde::de::Error>(self) -> std::result::Result<Self::Value, E> {
        Ok(None)
    }
    fn visit_unit<E: serde::de::Error>(self) -> std::result::Result<Self::Value, E> {
        Ok(None)
    }
    fn visit_some<D: serde::Deserializer<'de>>(self, d: D) -> std::result::Result<Self::Value, D::Error> {
        d.deserialize_seq(RowsVisitor(self.0)).map(|r| Some(Rows(r)))
    }
}

/// The bounded readers of each matrix field (`deserialize_with` takes a function per field).
macro_rules! bounded_fields {
    (required: $($required:ident = $rname:literal),*; optional: $($optional:ident = $oname:literal),*) => {
        $(
            fn $required<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Rows, D::Error> {
                d.deserialize_seq(RowsVisitor($rname)).map(Rows)
            }
        )*
        $(
            fn $optional<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Option<Rows>, D::Error> {
                d.deserialize_option(OptionalRows($oname))
            }
        )*
    };
}

bounded_fields! {
    required: rows_a = "a", rows_b = "b", rows_c = "c", rows_d = "d";
    optional: opt_k = "k", opt_noise_cov = "noise_cov", opt_f = "f", opt_l = "l"
}

fn too_large(name: &str, what: &str) -> String {
    format!(
        "`{name}` has more than {MAX_DIM} {what}: at most {MAX_STATES} states and {MAX_CHANNELS} \
         inputs and outputs are accepted"
    )
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    #[serde(deserialize_with = "rows_a")]
    a: Rows,
    #[serde(deserialize_with = "rows_b")]
    b: Rows,
    #[serde(deserialize_with = "rows_c")]
    c: Rows,
    #[serde(deserialize_with = "rows_d")]
    d: Rows,
    #[serde(default)]
    dt: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "opt_k")]
    k: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "opt_noise_cov")]
    noise_cov: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "opt_f")]
    f: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "opt_l")]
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
        let raw: Raw = serde_json::from_str(text).map_err(format_error)?;
        let d = matrix(&raw.d, "d", None)?;
        let (m, r) = d.shape();
        let a = matrix(&raw.a, "a", Some(0))?;
        let n = a.nrows();
        if n > MAX_STATES {
            return Err(Error::Dimension(format!(
                "the model has {n} states; at most {MAX_STATES} are accepted"
            )));
        }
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
        let (r, m) = (system.ninputs(), system.noutputs());
        if r == 0 || m == 0 {
            return Err(Error::Dimension(format!(
                "the model has {r} input(s) and {m} output(s); it needs at least one of each"
            )));
        }
        if r > MAX_CHANNELS || m > MAX_CHANNELS {
            return Err(Error::Dimension(format!(
                "the model has {r} inputs and {m} outputs; at most {MAX_CHANNELS} of each are accepted"
            )));
        }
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
        if let Some(kind) = raw.kind.as_deref().filter(|k| *k != "washout") {
            let shown: String = kind.chars().take(40).collect();
            return Err(Error::Format(format!(
                "unknown `kind` \"{shown}\" (the only kind is \"washout\", or no `kind` for a plain model)"
            )));
        }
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
    Rows((0..m.nrows()).map(|i| m.row(i).iter().copied().collect()).collect())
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
        let text =
            r#"{"a": [[0.9, 0.1], [0.0, 0.8]], "b": [[0.0], [1.0]], "c": [[1.0, 0.0]], "d": [[0.0]], "dt": 0.02}"#;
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
