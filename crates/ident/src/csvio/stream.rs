//! The line-by-line reader: one sample at a time, the standard library's float parser (the
//! reference implementation of the format; [`super::CsvRecord`] is the fast one).

use super::MAX_LINE_BYTES;
use super::{cell_error, cell_text, check_selection, long_line_error, open_data, time_error, uniform_step, Columns};
use crate::data::IoData;
use crate::error::{IdentError, Result};
use nalgebra::DMatrix;
use std::path::{Path, PathBuf};

/// A streaming reader of selected columns.
pub struct CsvStream {
    path: PathBuf,
    reader: std::io::BufReader<std::fs::File>,
    line: Vec<u8>,
    /// Field boundaries of the current line.
    fields: Vec<(usize, usize)>,
    ncols: usize,
    inputs: Vec<(usize, String)>,
    outputs: Vec<(usize, String)>,
    time: Option<usize>,
    row: usize,
    t_first: Option<f64>,
    t_prev: Option<f64>,
    dt_min: f64,
    dt_max: f64,
    samples: usize,
}

impl CsvStream {
    /// Opens `path` and finds the named input and output columns in its header.
    pub fn open(path: &Path, inputs: &[String], outputs: &[String]) -> Result<Self> {
        check_selection(inputs, outputs)?;
        let file = open_data(path)?;
        let mut reader = std::io::BufReader::with_capacity(1 << 20, file);
        let mut first = Vec::new();
        read_line(&mut reader, &mut first)
            .map_err(|e| IdentError::Csv(format!("{}: cannot read the header: {e}", path.display())))?;
        if first.len() > MAX_LINE_BYTES && first.last() != Some(&b'\n') {
            return Err(long_line_error(path, 1));
        }
        let Columns {
            ncols,
            outputs,
            inputs,
            time,
        } = Columns::from_header(path, &first, inputs, outputs)?;
        Ok(CsvStream {
            path: path.to_path_buf(),
            reader,
            line: Vec::with_capacity(256),
            fields: Vec::with_capacity(16),
            ncols,
            inputs,
            outputs,
            time,
            row: 1,
            t_first: None,
            t_prev: None,
            dt_min: f64::INFINITY,
            dt_max: 0.0,
            samples: 0,
        })
    }

    /// Input and output column names, in the order given.
    pub fn names(&self) -> (Vec<String>, Vec<String>) {
        (
            self.inputs.iter().map(|c| c.1.clone()).collect(),
            self.outputs.iter().map(|c| c.1.clone()).collect(),
        )
    }

    /// Reads the next sample into `y` and `u`; `Ok(false)` at the end of the file.
    pub fn next_sample(&mut self, y: &mut [f64], u: &mut [f64]) -> Result<bool> {
        loop {
            self.line.clear();
            let got = read_line(&mut self.reader, &mut self.line)
                .map_err(|e| IdentError::Csv(format!("{}: row {}: {e}", self.path.display(), self.row + 1)))?;
            if got == 0 {
                return Ok(false);
            }
            self.row += 1;
            if got > MAX_LINE_BYTES && self.line.last() != Some(&b'\n') {
                return Err(long_line_error(&self.path, self.row));
            }
            let text = self.line.trim_ascii();
            if text.is_empty() {
                continue; // blank lines (at the end) are fine
            }
            self.fields.clear();
            let base = self.line.len() - self.line.trim_ascii_start().len();
            let mut start = base;
            for (i, &b) in text.iter().enumerate() {
                if b == b',' {
                    self.fields.push((start, base + i));
                    start = base + i + 1;
                }
            }
            self.fields.push((start, base + text.len()));
            if self.fields.len() != self.ncols {
                return Err(IdentError::Csv(format!(
                    "{}: row {}: {} fields, the header has {}",
                    self.path.display(),
                    self.row,
                    self.fields.len(),
                    self.ncols
                )));
            }
            break;
        }
        let row = self.row;
        let path = &self.path;
        let (line, fields) = (&self.line, &self.fields);
        let cell = |col: usize, name: &str| -> Result<f64> {
            let (a, b) = fields[col];
            let raw = cell_text(&line[a..b]);
            let s = std::str::from_utf8(raw).unwrap_or("<not UTF-8>");
            let v: f64 = s.parse().map_err(|_| cell_error(path, row, name, raw, true))?;
            if !v.is_finite() {
                return Err(cell_error(path, row, name, raw, false));
            }
            Ok(v)
        };
        for (k, (col, name)) in self.outputs.iter().enumerate() {
            y[k] = cell(*col, name)?;
        }
        for (k, (col, name)) in self.inputs.iter().enumerate() {
            u[k] = cell(*col, name)?;
        }
        if let Some(tc) = self.time {
            let t = cell(tc, "t")?;
            if let Some(tp) = self.t_prev {
                let dt = t - tp;
                if dt.is_nan() || dt <= 0.0 {
                    return Err(time_error(&self.path, row, tp, t));
                }
                self.dt_min = self.dt_min.min(dt);
                self.dt_max = self.dt_max.max(dt);
            } else {
                self.t_first = Some(t);
            }
            self.t_prev = Some(t);
        }
        self.samples += 1;
        Ok(true)
    }

    /// Sampling time from the `t` column (None without one), checked to be uniform to 1e-6
    /// relative (after the whole file was read).
    pub fn dt(&self) -> Result<Option<f64>> {
        let (Some(t0), Some(t1)) = (self.t_first, self.t_prev) else {
            return Ok(None);
        };
        uniform_step(&self.path, t0, t1, self.samples, self.dt_min, self.dt_max)
    }

    /// Samples read so far.
    pub fn samples(&self) -> usize {
        self.samples
    }
}

/// Reads one line into `buf` (its line end included), at most [`MAX_LINE_BYTES`] + 1 bytes:
/// more than [`MAX_LINE_BYTES`] without a line end is a line that is too long.
fn read_line(reader: &mut impl std::io::BufRead, buf: &mut Vec<u8>) -> std::io::Result<usize> {
    std::io::BufRead::read_until(&mut std::io::Read::take(reader, MAX_LINE_BYTES as u64 + 1), b'\n', buf)
}

/// Reads a whole file into memory (for small data sets; large ones should be streamed).
/// `dt` overrides the `t` column; without either, dt = 1 (time counted in samples).
pub fn read_csv(path: &Path, inputs: &[String], outputs: &[String], dt: Option<f64>) -> Result<IoData> {
    let mut s = CsvStream::open(path, inputs, outputs)?;
    let (m, r) = (outputs.len(), inputs.len());
    let (mut yv, mut uv) = (Vec::new(), Vec::new());
    let (mut y, mut u) = (vec![0.0; m], vec![0.0; r]);
    while s.next_sample(&mut y, &mut u)? {
        yv.extend_from_slice(&y);
        uv.extend_from_slice(&u);
    }
    let n = s.samples();
    let dt = match dt {
        Some(dt) => dt,
        None => s.dt()?.unwrap_or(1.0),
    };
    let (inames, onames) = s.names();
    IoData::with_names(
        DMatrix::from_row_slice(n, r, &uv),
        DMatrix::from_row_slice(n, m, &yv),
        dt,
        inames,
        onames,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("washout-csv-{}-{name}.csv", std::process::id()));
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn reads_and_reports_errors() {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        let p = write("ok", "t,u,theta\n0,1,0.5\n0.02,2,0.6\n0.04,3e-1,7E-1\n\n\n");
        let d = read_csv(&p, &s(&["u"]), &s(&["theta"]), None).unwrap();
        assert_eq!(d.len(), 3);
        assert!((d.dt - 0.02).abs() < 1e-12);
        assert_eq!(d.u[(2, 0)], 0.3);
        let e = read_csv(&p, &s(&["v"]), &s(&["theta"]), None).unwrap_err().to_string();
        assert!(e.contains("no column `v`") && e.contains("t, u, theta"), "{e}");
        let p2 = write("bad", "u,y\n1,2\n3,x\n");
        let e = read_csv(&p2, &s(&["u"]), &s(&["y"]), None).unwrap_err().to_string();
        assert!(e.contains("row 3, column `y`: `x` is not a number"), "{e}");
        let p3 = write("nan", "u,y\n1,NaN\n");
        assert!(read_csv(&p3, &s(&["u"]), &s(&["y"]), None)
            .unwrap_err()
            .to_string()
            .contains("not finite"));
        let p4 = write("uneven", "t,u,y\n0,1,2\n1,1,2\n3,1,2\n");
        assert!(read_csv(&p4, &s(&["u"]), &s(&["y"]), None)
            .unwrap_err()
            .to_string()
            .contains("not uniformly spaced"));
        assert_eq!(read_csv(&p4, &s(&["u"]), &s(&["y"]), Some(0.5)).unwrap().dt, 0.5);
        let p5 = write("short", "u,y\n1,2\n3\n");
        assert!(read_csv(&p5, &s(&["u"]), &s(&["y"]), None)
            .unwrap_err()
            .to_string()
            .contains("row 3"));
        for p in [p, p2, p3, p4, p5] {
            let _ = std::fs::remove_file(p);
        }
    }
}
