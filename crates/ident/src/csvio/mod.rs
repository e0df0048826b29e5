//! The time-series CSV format of docs/formats.md.
//!
//! One header row of column names, one row per sample, `,` separated; columns are chosen by
//! name; an optional `t` column holds time in seconds (its spacing gives the sampling time and
//! must be uniform). Blank lines are skipped (they still count as rows); anything else that is
//! not a number is an error naming the row (1-based, the header is row 1) and the column.
//!
//! Two readers of the same format:
//!
//! * [`CsvRecord`] — what the commands use: each file is read **once**, split at line ends
//!   into chunks that are parsed on several threads ([`chunk`]), and only the selected columns
//!   are kept, as f64, in memory up to a budget and beyond it in an anonymous temporary file,
//!   from which every further pass reads them back ([`record`]). Memory is bounded by the
//!   budget plus a few chunks, whatever the length of the file. It is a [`crate::Record`]
//!   (one experiment per file).
//! * [`CsvStream`] / [`read_csv`] — a line-by-line reader (one sample at a time, the standard
//!   library's float parser), kept as the plain reference implementation of the format and
//!   for small files read into an [`IoData`].
//!
//! The header goes through the `csv` crate (quoted names); data rows are numbers and are split
//! by hand, which is several times faster than a general CSV record reader. Numbers are
//! parsed by `fast-float2` in [`CsvRecord`] where their cells start (the Eisel–Lemire algorithm,
//! Lemire 2021, "Number parsing at a gigabyte per second", on the bytes without UTF-8
//! validation); both readers accept the same syntax and give the same doubles (tested).

pub mod chunk;
pub mod record;
mod stream;

pub use record::{CsvOptions, CsvRecord};
pub use stream::{read_csv, CsvStream};

use crate::error::{IdentError, Result};
use std::path::Path;

/// The columns a reader keeps: outputs and inputs by name (in the order asked for), the
/// optional time column, and the number of fields of every row.
#[derive(Debug, Clone)]
pub(crate) struct Columns {
    pub ncols: usize,
    pub outputs: Vec<(usize, String)>,
    pub inputs: Vec<(usize, String)>,
    pub time: Option<usize>,
}

impl Columns {
    /// Finds the named columns in the header line `first` (the file's first line, newline
    /// included or not) of `path`.
    pub(crate) fn from_header(path: &Path, first: &[u8], inputs: &[String], outputs: &[String]) -> Result<Columns> {
        let header = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .from_reader(first)
            .headers()
            .map_err(|e| IdentError::Csv(format!("{}: cannot read the header: {e}", path.display())))?
            .clone();
        if header.is_empty() || header.iter().all(|h| h.is_empty()) {
            return Err(IdentError::Csv(format!(
                "{}: the file is empty or has no header row",
                path.display()
            )));
        }
        let find = |name: &str| -> Result<usize> {
            header.iter().position(|h| h == name).ok_or_else(|| {
                IdentError::Csv(format!(
                    "{}: no column `{name}` (columns: {})",
                    path.display(),
                    header.iter().collect::<Vec<_>>().join(", ")
                ))
            })
        };
        let inputs = inputs
            .iter()
            .map(|n| Ok((find(n)?, n.clone())))
            .collect::<Result<Vec<_>>>()?;
        let outputs = outputs
            .iter()
            .map(|n| Ok((find(n)?, n.clone())))
            .collect::<Result<Vec<_>>>()?;
        if outputs.is_empty() {
            return Err(IdentError::Settings("at least one --output column is needed".into()));
        }
        Ok(Columns {
            ncols: header.len(),
            outputs,
            inputs,
            time: header.iter().position(|h| h == "t"),
        })
    }
}

/// The field text a cell holds: trimmed, one pair of surrounding quotes removed.
pub(crate) fn cell_text(raw: &[u8]) -> &[u8] {
    let raw = raw.trim_ascii();
    raw.strip_prefix(b"\"")
        .and_then(|r| r.strip_suffix(b"\""))
        .unwrap_or(raw)
}

/// The error of a cell that is not a number (`finite` false: a number, but not finite).
pub(crate) fn cell_error(path: &Path, row: usize, column: &str, text: &[u8], finite: bool) -> IdentError {
    let s = std::str::from_utf8(text).unwrap_or("<not UTF-8>");
    IdentError::Csv(if finite {
        format!(
            "{}: row {row}, column `{column}`: `{s}` is not a number",
            path.display()
        )
    } else {
        format!("{}: row {row}, column `{column}`: `{s}` is not finite", path.display())
    })
}

/// The error of a time column that does not increase at `row`.
pub(crate) fn time_error(path: &Path, row: usize, before: f64, t: f64) -> IdentError {
    IdentError::Csv(format!(
        "{}: row {row}: time `t` does not increase ({before} then {t})",
        path.display()
    ))
}

/// The sampling time of a `t` column from its first and last value, the number of samples
/// and the smallest and largest step, checked to be uniform to 1e-6 relative (None with
/// fewer than two samples).
pub(crate) fn uniform_step(
    path: &Path,
    first: f64,
    last: f64,
    samples: usize,
    dt_min: f64,
    dt_max: f64,
) -> Result<Option<f64>> {
    if samples < 2 {
        return Ok(None);
    }
    let dt = (last - first) / (samples - 1) as f64;
    if dt_max - dt_min > 1e-6 * dt.max(1e-12) + 1e-9 {
        return Err(IdentError::Csv(format!(
            "{}: the `t` column is not uniformly spaced (steps from {dt_min} to {dt_max} s); resample or pass --dt",
            path.display()
        )));
    }
    Ok(Some(dt))
}
