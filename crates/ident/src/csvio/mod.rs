//! The time-series CSV format of docs/formats.md.
//!
//! One header row of column names, one row per sample, `,` separated; columns are chosen by
//! name; an optional `t` column holds time in seconds (its spacing gives the sampling time and
//! must be uniform). Blank lines are skipped (they still count as rows); anything else that is
//! not a number is an error naming the row (1-based, the header is row 1) and the column.
//!
//! Refused before anything is parsed: a path that is not a regular file (a directory, a FIFO,
//! a device such as /dev/zero — checked from its metadata, before it is opened, so that a FIFO
//! cannot block), a selected name or `t` that appears twice in the header (both positions
//! named), a name selected twice, an empty name. Refused while reading: a line (header or
//! data) longer than [`MAX_LINE_BYTES`], so that a file of one endless line cannot exhaust
//! memory. A UTF-8 byte-order mark before the header is skipped.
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

/// The longest line (header or data row, without its line end) the readers accept: far above
/// any row of numbers (a thousand columns of 25-digit numbers is 26 kB), small enough that a
/// file without line ends cannot exhaust memory.
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// Why a path cannot be read as a data (or model) file.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error("cannot read it: {0}")]
    Io(#[from] std::io::Error),
    #[error("not a regular file (a {0})")]
    NotRegular(&'static str),
}

/// Checks from its metadata, without opening it, that `path` is a regular file; its length.
pub fn check_regular(path: &Path) -> std::result::Result<u64, OpenError> {
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(OpenError::NotRegular(file_kind(&meta.file_type())));
    }
    Ok(meta.len())
}

/// Opens `path` for reading if it is a regular file, with its length: refused from its
/// metadata first, then (on Unix) opened without blocking and checked again through the open
/// descriptor, so that a FIFO never blocks and nothing can be swapped in between.
pub fn open_regular(path: &Path) -> std::result::Result<(std::fs::File, u64), OpenError> {
    check_regular(path)?;
    let mut opts = std::fs::OpenOptions::new();
    opts.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.custom_flags(libc::O_NONBLOCK);
    }
    let file = opts.open(path)?;
    let meta = file.metadata()?;
    if !meta.is_file() {
        return Err(OpenError::NotRegular(file_kind(&meta.file_type())));
    }
    Ok((file, meta.len()))
}

/// [`open_regular`] with the error of the readers.
pub(crate) fn open_data(path: &Path) -> Result<std::fs::File> {
    open_regular(path).map(|(f, _)| f).map_err(|e| match e {
        OpenError::Io(e) => IdentError::Csv(format!("{}: cannot open: {e}", path.display())),
        e => IdentError::Csv(format!("{}: {e}; give a CSV file", path.display())),
    })
}

/// What a file that is not a regular one is, in words.
pub fn file_kind(t: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "FIFO";
        }
        if t.is_char_device() || t.is_block_device() {
            return "device";
        }
        if t.is_socket() {
            return "socket";
        }
    }
    if t.is_dir() {
        "folder"
    } else if t.is_symlink() {
        "symbolic link"
    } else {
        "special file"
    }
}

/// The error of a line longer than [`MAX_LINE_BYTES`] at `row`.
pub(crate) fn long_line_error(path: &Path, row: usize) -> IdentError {
    IdentError::Csv(format!(
        "{}: row {row} is longer than {MAX_LINE_BYTES} bytes (is this a CSV file with line ends?)",
        path.display()
    ))
}

/// Text from a file or the command line as it is shown in a message: control characters
/// escaped (no line break or terminal sequence reaches the one-line error), at most 40
/// characters.
pub(crate) fn shown(text: &[u8]) -> String {
    washout_core::error::quoted(&String::from_utf8_lossy(text), 40)
}

/// The selected names must be non-empty and distinct (a column used twice would be fitted to
/// itself). Both readers check it first; callers may check it before opening anything.
pub fn check_selection(inputs: &[String], outputs: &[String]) -> Result<()> {
    let all: Vec<(&str, String)> = outputs
        .iter()
        .enumerate()
        .map(|(i, n)| (n.as_str(), format!("output {}", i + 1)))
        .chain(
            inputs
                .iter()
                .enumerate()
                .map(|(j, n)| (n.as_str(), format!("input {}", j + 1))),
        )
        .collect();
    for (k, (name, role)) in all.iter().enumerate() {
        if name.is_empty() {
            return Err(IdentError::Settings(format!("the name of {role} is empty")));
        }
        if let Some((_, first)) = all[..k].iter().find(|(n, _)| n == name) {
            return Err(IdentError::Settings(format!(
                "column `{}` is selected twice (as {first} and as {role})",
                shown(name.as_bytes())
            )));
        }
    }
    Ok(())
}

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
        let first = first.strip_prefix(b"\xef\xbb\xbf").unwrap_or(first);
        // Names as bytes: a header in another encoding still has its ASCII names.
        let header = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .from_reader(first)
            .byte_headers()
            .map_err(|e| IdentError::Csv(format!("{}: cannot read the header: {e}", path.display())))?
            .clone();
        if header.is_empty() || header.iter().all(|h| h.is_empty()) {
            return Err(IdentError::Csv(format!(
                "{}: the file is empty or has no header row",
                path.display()
            )));
        }
        // A selected name (or `t`) twice in the header: which one is meant is a guess.
        let unique = |name: &str| -> Result<Option<usize>> {
            let mut at = header
                .iter()
                .enumerate()
                .filter(|(_, h)| *h == name.as_bytes())
                .map(|(i, _)| i);
            let first = at.next();
            if let (Some(a), Some(b)) = (first, at.next()) {
                return Err(IdentError::Csv(format!(
                    "{}: column `{}` appears twice in the header (columns {} and {}); rename one",
                    path.display(),
                    shown(name.as_bytes()),
                    a + 1,
                    b + 1
                )));
            }
            Ok(first)
        };
        let find = |name: &str| -> Result<usize> {
            unique(name)?.ok_or_else(|| {
                let names: Vec<String> = header.iter().take(20).map(shown).collect();
                let more = if header.len() > 20 {
                    format!(", … ({} columns)", header.len())
                } else {
                    String::new()
                };
                IdentError::Csv(format!(
                    "{}: no column `{}` (columns: {}{more})",
                    path.display(),
                    shown(name.as_bytes()),
                    names.join(", ")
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
            time: unique("t")?,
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
    let s = shown(text);
    let column = shown(column.as_bytes());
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
    if !(dt.is_finite() && dt > 0.0) {
        return Err(IdentError::Csv(format!(
            "{}: the `t` column gives no usable sampling time (from {first} to {last} s in {samples} samples); pass --dt",
            path.display()
        )));
    }
    let spread = dt_max - dt_min;
    if spread.is_nan() || spread > 1e-6 * dt.max(1e-12) + 1e-9 {
        return Err(IdentError::Csv(format!(
            "{}: the `t` column is not uniformly spaced (steps from {dt_min} to {dt_max} s); resample or pass --dt",
            path.display()
        )));
    }
    Ok(Some(dt))
}
