//! Parsing one chunk of a CSV file: whole lines, independent of the other chunks, so that the
//! chunks of a file can be parsed on several threads. Row numbers, the time step across
//! chunk boundaries and the order of the errors are settled by the caller
//! ([`super::record`]), which gets the chunks back in file order.
//!
//! Per line: blank lines are skipped; the fields are split at `,` (the header's count is
//! checked before any cell is parsed); then the selected cells in the order outputs, inputs,
//! `t`, each trimmed and unquoted ([`super::cell_text`]) and parsed by `fast_float2`; the
//! time column must increase. The first fault stops the chunk: only the first one in file
//! order is reported.

use super::cell_text;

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

/// 10^0 … 10^22, the powers of ten that are exact doubles.
const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20,
    1e21, 1e22,
];

/// The short decimals of most CSV files without the general parser: `[+-]digits[.digits]`
/// with an optional exponent and at most 15 significant digits, whose value is w·10^q with
/// w < 10^15 < 2^53 and |q| ≤ 22. Then w and
/// 10^|q| are exact doubles and one multiplication or division rounds correctly (Clinger
/// 1990, "How to read floating point numbers accurately"): the double any correct parser
/// gives. Returns the value and the bytes it took, or None for anything else (the caller then
/// uses `fast_float2`).
#[inline]
fn short_decimal(s: &[u8]) -> Option<(f64, usize)> {
    let mut i = 0;
    let neg = match s.first() {
        Some(b'-') => {
            i = 1;
            true
        }
        Some(b'+') => {
            i = 1;
            false
        }
        _ => false,
    };
    let (mut w, mut digits, mut q, mut any) = (0u64, 0u32, 0i32, false);
    let mut digit = |d: u8, w: &mut u64| -> bool {
        if *w != 0 || d != 0 {
            // At most 15 significant digits (w < 10^15 < 2^53): longer numbers go to the
            // general parser at once.
            if digits == 15 {
                return false;
            }
            *w = *w * 10 + u64::from(d);
            digits += 1;
        }
        true
    };
    while let Some(&c) = s.get(i).filter(|c| c.is_ascii_digit()) {
        if !digit(c - b'0', &mut w) {
            return None;
        }
        any = true;
        i += 1;
    }
    if s.get(i) == Some(&b'.') {
        i += 1;
        while let Some(&c) = s.get(i).filter(|c| c.is_ascii_digit()) {
            if !digit(c - b'0', &mut w) {
                return None;
            }
            any = true;
            q -= 1;
            i += 1;
        }
    }
    if !any {
        return None;
    }
    if matches!(s.get(i), Some(b'e' | b'E')) {
        let mut j = i + 1;
        let eneg = match s.get(j) {
            Some(b'-') => {
                j += 1;
                true
            }
            Some(b'+') => {
                j += 1;
                false
            }
            _ => false,
        };
        let (mut e, mut seen) = (0i32, false);
        while let Some(&c) = s.get(j).filter(|c| c.is_ascii_digit()) {
            e = e.saturating_mul(10).saturating_add(i32::from(c - b'0'));
            seen = true;
            j += 1;
        }
        if !seen {
            return None;
        }
        q = q.saturating_add(if eneg { -e } else { e });
        i = j;
    }
    let v = if w == 0 {
        0.0
    } else if (0..=22).contains(&q) {
        w as f64 * POW10[q as usize]
    } else if (-22..0).contains(&q) {
        w as f64 / POW10[(-q) as usize]
    } else {
        return None;
    };
    Some((if neg { -v } else { v }, i))
}

/// The fast path of a line: every needed cell a finite number, at most surrounded by ASCII
/// white space (no quotes), and exactly `ncols` fields. Each number is parsed where its cell
/// starts (`parse_partial` says where it ends), so the cells need no separate scan for
/// commas; unneeded cells are skipped with `memchr`. Returns false for any other line, which
/// the careful path then reads (and, if it is wrong, reports exactly as the line reader).
#[inline]
fn fast_line(text: &[u8], need: &[bool], values: &mut [f64]) -> bool {
    let ncols = need.len();
    let mut pos = 0;
    for (col, &needed) in need.iter().enumerate() {
        let last = col + 1 == ncols;
        if needed {
            while pos < text.len() && text[pos].is_ascii_whitespace() {
                pos += 1;
            }
            let cell = &text[pos..];
            let Some((v, len)) = short_decimal(cell).or_else(|| fast_float2::parse_partial::<f64, _>(cell).ok()) else {
                return false;
            };
            if len == 0 || !v.is_finite() {
                return false;
            }
            values[col] = v;
            pos += len;
            while pos < text.len() && text[pos].is_ascii_whitespace() {
                pos += 1;
            }
            if last {
                return pos == text.len();
            }
            if text.get(pos) != Some(&b',') {
                return false;
            }
            pos += 1;
        } else if last {
            return memchr::memchr(b',', &text[pos..]).is_none();
        } else {
            match memchr::memchr(b',', &text[pos..]) {
                Some(i) => pos += i + 1,
                None => return false,
            }
        }
    }
    true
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
        let end = memchr::memchr(b'\n', &bytes[pos..]).map_or(bytes.len(), |i| pos + i);
        let text = &bytes[pos..end];
        pos = end + 1;
        let this = line;
        line += 1;
        if text.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        if fast_line(text, &need, &mut values) {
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
                continue;
            }
            // A time that does not increase: the careful path reports it.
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
    out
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

    /// The short-decimal path gives std's double wherever it answers, and answers for the
    /// usual spellings of short numbers.
    #[test]
    fn short_decimals_round_like_std() {
        let mut s: u64 = 99;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            s >> 11
        };
        let mut answered = 0;
        for k in 0..200_000 {
            let digits = 1 + next() % 18;
            let w = next() % 10u64.pow(digits as u32);
            let text = match k % 4 {
                0 => format!("{w}"),
                1 => format!("{}.{:0width$}", w / 1000, w % 1000, width = 3),
                2 => format!("-{w}e{}", next() % 50),
                _ => format!("{w}E-{}", next() % 50),
            };
            let want: f64 = text.parse().unwrap();
            if let Some((v, len)) = short_decimal(text.as_bytes()) {
                assert_eq!(len, text.len(), "{text}");
                assert_eq!(v.to_bits(), want.to_bits(), "{text}");
                answered += 1;
            }
        }
        assert!(answered > 80_000, "{answered}");
        for text in [
            "0.01",
            "-0",
            "-0.0",
            "1.e5",
            ".5",
            "+7",
            "100",
            "900719925474099",
            "1e22",
            "1e-22",
            "0e999",
        ] {
            let want: f64 = text.parse().unwrap();
            let (v, len) = short_decimal(text.as_bytes()).unwrap_or_else(|| panic!("{text}"));
            assert_eq!((v.to_bits(), len), (want.to_bits(), text.len()), "{text}");
        }
        for text in [
            "9007199254740993",
            "1234567890123456",
            "1e23",
            "1e-23",
            "12345678901234567890",
            ".",
            "+",
            "e5",
            "1e",
            "1e+",
            "inf",
            "nan",
            "",
        ] {
            assert!(short_decimal(text.as_bytes()).is_none(), "{text}");
        }
        assert_eq!(short_decimal(b"1.5.3"), Some((1.5, 3)));
        assert_eq!(short_decimal(b"2,3"), Some((2.0, 1)));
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
