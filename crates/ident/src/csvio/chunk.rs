//! Parsing one chunk of a CSV file: whole lines, independent of the other chunks, so that the
//! chunks of a file can be parsed on several threads. Row numbers, the time step across
//! chunk boundaries and the order of the errors are settled by the caller
//! ([`super::record`]), which gets the chunks back in file order.
//!
//! Per line, first the fast path ([`fast_row`]): the cells parsed in one forward scan where
//! they start. A line it does not take goes the careful way: blank lines are skipped; the
//! fields are split at `,` (the header's count is checked before any cell is parsed); then
//! the selected cells in the order outputs, inputs, `t`, each trimmed and unquoted
//! ([`super::cell_text`]) and parsed by `fast_float2`. The time column must increase. The first fault stops the chunk: only the first one in file
//! order is reported.

use super::{cell_text, MAX_LINE_BYTES};

/// The columns to keep: `cols` = output columns then input columns (m of them outputs).
#[derive(Debug, Clone)]
pub(crate) struct Layout {
    pub ncols: usize,
    pub cols: Vec<usize>,
    pub m: usize,
    pub time: Option<usize>,
}

impl Layout {
    /// Per column of the file, whether a cell of it is read (selected or the time).
    fn needed(&self) -> Vec<bool> {
        let mut need = vec![false; self.ncols];
        for &c in self.cols.iter().chain(&self.time) {
            need[c] = true;
        }
        need
    }
}

/// Skips the blanks of a cell (ASCII white space except the newline).
#[inline(always)]
fn skip_blanks(bytes: &[u8], mut p: usize) -> usize {
    while let Some(b' ' | b'\t' | b'\r' | b'\x0c') = bytes.get(p) {
        p += 1;
    }
    p
}

/// The fast path of the line that starts at `pos`: every needed cell a finite number, at
/// most surrounded by blanks (no quotes), and exactly `ncols` fields. Each number is parsed
/// where its cell starts (`fast_float2::parse_partial` says where it ends), so neither the
/// line nor its cells need a separate scan; unneeded cells are skipped with `memchr`. Returns
/// the start of the next line, or None for any other line, which the careful path then reads
/// (and, if it is wrong, reports exactly as the line reader).
#[inline]
fn fast_row(bytes: &[u8], pos: usize, need: &[bool], values: &mut [f64]) -> Option<usize> {
    let ncols = need.len();
    let mut p = pos;
    for (col, &needed) in need.iter().enumerate() {
        if needed {
            p = skip_blanks(bytes, p);
            let (v, len) = fast_float2::parse_partial::<f64, _>(&bytes[p..]).ok()?;
            if len == 0 || !v.is_finite() {
                return None;
            }
            values[col] = v;
            p = skip_blanks(bytes, p + len);
        } else {
            p = memchr::memchr2(b',', b'\n', &bytes[p..]).map_or(bytes.len(), |i| p + i);
        }
        let last = col + 1 == ncols;
        match bytes.get(p) {
            Some(b',') if !last => p += 1,
            Some(b'\n') if last => return Some(p + 1),
            None if last => return Some(p),
            _ => return None,
        }
    }
    None
}

/// What is wrong at a line.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Fault {
    /// The line has this many fields (not the header's).
    Fields(usize),
    /// Selected cell `channel` (outputs, inputs, then the time column as channel m + r) is
    /// not a number (`finite` false: a number, but not finite).
    Cell {
        channel: usize,
        text: Vec<u8>,
        finite: bool,
    },
    /// The time does not increase: `before` then `t`.
    Time { before: f64, t: f64 },
    /// The line is longer than [`MAX_LINE_BYTES`].
    Long,
}

/// The time column of the parsed rows of a chunk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Steps {
    pub first: f64,
    /// Line (0-based, in the chunk) of the first parsed row.
    pub first_line: usize,
    pub last: f64,
    /// Smallest and largest step inside the chunk (∞ and 0 with one row).
    pub dt_min: f64,
    pub dt_max: f64,
}

/// The parsed samples of a chunk (row-major outputs and inputs), its line count, its time
/// steps and its first fault (line index 0-based in the chunk); rows after a fault are not
/// parsed.
#[derive(Debug, Default)]
pub(crate) struct Parsed {
    pub y: Vec<f64>,
    pub u: Vec<f64>,
    pub rows: usize,
    pub lines: usize,
    pub steps: Option<Steps>,
    pub fault: Option<(usize, Fault)>,
    /// Largest |value| of each selected channel (outputs, inputs) over the parsed rows.
    pub magnitudes: Vec<f64>,
}

/// A cell's number: `Err(finite)` when it is not a (finite) number.
#[inline]
fn number(text: &[u8]) -> Result<f64, bool> {
    match fast_float2::parse::<f64, _>(text) {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(false),
        Err(_) => Err(true),
    }
}

/// Parses the whole lines in `bytes` (the last one may lack its newline).
pub(crate) fn parse(bytes: &[u8], lay: &Layout) -> Parsed {
    let (m, nsel) = (lay.m, lay.cols.len());
    // Rough row count from the first line, so that the vectors rarely grow.
    let first_len = memchr::memchr(b'\n', bytes).map_or(bytes.len(), |i| i + 1).max(1);
    let rows_guess = bytes.len() / first_len + 16;
    let mut out = Parsed {
        y: Vec::with_capacity(rows_guess * m),
        u: Vec::with_capacity(rows_guess * (nsel - m)),
        ..Default::default()
    };
    // Field bounds of the current line (start, end), all columns (careful path); the values of
    // the needed cells by column (fast path).
    let mut fields: Vec<(usize, usize)> = Vec::with_capacity(lay.ncols);
    let need = lay.needed();
    let mut values = vec![0.0f64; lay.ncols];
    let mut steps: Option<Steps> = None;
    let mut pos = 0;
    let mut line = 0usize;
    while pos < bytes.len() {
        let this = line;
        line += 1;
        if let Some(next) = fast_row(bytes, pos, &need, &mut values).filter(|&next| next - pos <= MAX_LINE_BYTES) {
            let t = lay.time.map(|tc| values[tc]);
            let step_ok = match (t, &mut steps) {
                (None, _) => true,
                (Some(t), None) => {
                    steps = Some(Steps {
                        first: t,
                        first_line: this,
                        last: t,
                        dt_min: f64::INFINITY,
                        dt_max: 0.0,
                    });
                    true
                }
                (Some(t), Some(s)) => {
                    let dt = t - s.last;
                    let ok = dt > 0.0;
                    if ok {
                        s.dt_min = s.dt_min.min(dt);
                        s.dt_max = s.dt_max.max(dt);
                        s.last = t;
                    }
                    ok
                }
            };
            if step_ok {
                out.y.extend(lay.cols[..m].iter().map(|&c| values[c]));
                out.u.extend(lay.cols[m..].iter().map(|&c| values[c]));
                out.rows += 1;
                pos = next;
                continue;
            }
            // A time that does not increase: the careful path reports it.
        }
        let end = memchr::memchr(b'\n', &bytes[pos..]).map_or(bytes.len(), |i| pos + i);
        let text = &bytes[pos..end];
        pos = end + 1;
        if text.len() > MAX_LINE_BYTES {
            out.fault = Some((this, Fault::Long));
            break;
        }
        if text.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        fields.clear();
        let mut start = 0;
        for (i, &b) in text.iter().enumerate() {
            if b == b',' {
                fields.push((start, i));
                start = i + 1;
            }
        }
        fields.push((start, text.len()));
        if fields.len() != lay.ncols {
            out.fault = Some((this, Fault::Fields(fields.len())));
            break;
        }
        let cell = |col: usize| {
            let (a, b) = fields[col];
            cell_text(&text[a..b])
        };
        let mut bad = None;
        for (k, &col) in lay.cols.iter().enumerate() {
            match number(cell(col)) {
                Ok(v) => {
                    if k < m {
                        out.y.push(v)
                    } else {
                        out.u.push(v)
                    }
                }
                Err(finite) => {
                    bad = Some(Fault::Cell {
                        channel: k,
                        text: cell(col).to_vec(),
                        finite,
                    });
                    break;
                }
            }
        }
        if bad.is_none() {
            if let Some(tc) = lay.time {
                match number(cell(tc)) {
                    Ok(t) => match &mut steps {
                        None => {
                            steps = Some(Steps {
                                first: t,
                                first_line: this,
                                last: t,
                                dt_min: f64::INFINITY,
                                dt_max: 0.0,
                            })
                        }
                        Some(s) => {
                            let dt = t - s.last;
                            if dt.is_nan() || dt <= 0.0 {
                                bad = Some(Fault::Time { before: s.last, t });
                            } else {
                                s.dt_min = s.dt_min.min(dt);
                                s.dt_max = s.dt_max.max(dt);
                                s.last = t;
                            }
                        }
                    },
                    Err(finite) => {
                        bad = Some(Fault::Cell {
                            channel: nsel,
                            text: cell(tc).to_vec(),
                            finite,
                        })
                    }
                }
            }
        }
        if let Some(f) = bad {
            out.fault = Some((this, f));
            break;
        }
        out.rows += 1;
    }
    // The rows of a faulty line may have been stored in part: cut them off.
    out.y.truncate(out.rows * m);
    out.u.truncate(out.rows * (nsel - m));
    out.lines = line;
    out.steps = steps;
    out.magnitudes = vec![0.0; nsel];
    let (my, mu) = out.magnitudes.split_at_mut(m);
    largest(&out.y, my);
    largest(&out.u, mu);
    out
}

/// The largest |value| per column of row-major `values` (as many columns as `mags`), into
/// `mags`.
fn largest(values: &[f64], mags: &mut [f64]) {
    if mags.is_empty() {
        return;
    }
    for row in values.chunks_exact(mags.len()) {
        for (g, v) in mags.iter_mut().zip(row) {
            *g = g.max(v.abs());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lay() -> Layout {
        // t, u, y  → outputs [y], inputs [u], time t.
        Layout {
            ncols: 3,
            cols: vec![2, 1],
            m: 1,
            time: Some(0),
        }
    }

    #[test]
    fn rows_blank_lines_and_steps() {
        let p = parse(b"0,1,2\n\n 0.5 , \"3\" ,4\r\n1.5,5,6", &lay());
        assert_eq!((p.rows, p.lines), (3, 4));
        assert_eq!(p.y, vec![2.0, 4.0, 6.0]);
        assert_eq!(p.u, vec![1.0, 3.0, 5.0]);
        let s = p.steps.unwrap();
        assert_eq!(
            (s.first, s.first_line, s.last, s.dt_min, s.dt_max),
            (0.0, 0, 1.5, 0.5, 1.0)
        );
        assert!(p.fault.is_none());
    }

    #[test]
    fn the_first_fault_of_a_line_in_the_reader_order() {
        // Field count before cells; outputs before inputs before t.
        let p = parse(b"0,1,2\n1,x\n", &lay());
        assert_eq!(p.fault, Some((1, Fault::Fields(2))));
        assert_eq!(p.rows, 1);
        let p = parse(b"0,1,2\nq,x,y\n", &lay());
        assert_eq!(
            p.fault,
            Some((
                1,
                Fault::Cell {
                    channel: 0,
                    text: b"y".to_vec(),
                    finite: true
                }
            ))
        );
        assert_eq!((p.y.len(), p.u.len()), (1, 1));
        let p = parse(b"0,1,2\nq,1,inf\n", &lay());
        assert!(matches!(
            p.fault,
            Some((
                1,
                Fault::Cell {
                    channel: 0,
                    finite: false,
                    ..
                }
            ))
        ));
        let p = parse(b"0,1,2\nq,1,2\n", &lay());
        assert!(matches!(
            p.fault,
            Some((
                1,
                Fault::Cell {
                    channel: 2,
                    finite: true,
                    ..
                }
            ))
        ));
        let p = parse(b"0,1,2\n\n0,1,2\n", &lay());
        assert_eq!(p.fault, Some((2, Fault::Time { before: 0.0, t: 0.0 })));
    }
}
