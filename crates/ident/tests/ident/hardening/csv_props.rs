//! Property tests of the two CSV readers (docs/formats.md, `washout_ident::csvio`): on random
//! bytes and on valid files mutated byte by byte and line by line, neither panics, every error
//! is one line, and the chunked, threaded [`CsvRecord`] (tiny chunks, so that every line
//! boundary is a chunk boundary somewhere) and the line-by-line [`read_csv`] agree: the same
//! samples bit for bit and the same sampling time, or the same error.

use proptest::prelude::*;
use std::path::Path;
use washout_ident::csvio::{read_csv, CsvOptions, CsvRecord};
use washout_ident::record::{Event, Record};

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

/// What a reader made of a file: per sample the bits of y then u, and dt; or the error text.
type Outcome = Result<(Vec<Vec<u64>>, u64), String>;

fn line_reader(p: &Path, inputs: &[String], outputs: &[String], dt: Option<f64>) -> Outcome {
    let d = read_csv(p, inputs, outputs, dt).map_err(|e| e.to_string())?;
    let rows = (0..d.len())
        .map(|t| {
            d.y.row(t)
                .iter()
                .chain(d.u.row(t).iter())
                .map(|v| v.to_bits())
                .collect()
        })
        .collect();
    Ok((rows, d.dt.to_bits()))
}

fn chunked_reader(p: &Path, inputs: &[String], outputs: &[String], dt: Option<f64>, opts: &CsvOptions) -> Outcome {
    let rec = CsvRecord::open_with(&[p.to_path_buf()], inputs, outputs, dt, opts).map_err(|e| e.to_string())?;
    let (m, r) = rec.channels();
    let mut rows = Vec::new();
    rec.pass(&mut |ev| {
        if let Event::Samples { y, u } = ev {
            for t in 0..y.len() / m {
                let row: Vec<u64> = y[t * m..(t + 1) * m]
                    .iter()
                    .chain(&u[t * r..(t + 1) * r])
                    .map(|v| v.to_bits())
                    .collect();
                rows.push(row);
            }
        }
        Ok(())
    })
    .map_err(|e| e.to_string())?;
    let step = dt.or(rec.time_steps()[0]).unwrap_or(1.0);
    Ok((rows, step.to_bits()))
}

/// Both readers on `bytes`; panics (fails the case) when they disagree or an error is not
/// one line.
fn agree(
    bytes: &[u8],
    outputs: &[&str],
    inputs: &[&str],
    dt: Option<f64>,
    chunk: usize,
    threads: usize,
    budget: usize,
) {
    thread_local! {
        static DIR: tempfile::TempDir = tempfile::tempdir().unwrap();
    }
    let p = DIR.with(|d| d.path().join("d.csv"));
    std::fs::write(&p, bytes).unwrap();
    let (i, o) = (s(inputs), s(outputs));
    let opts = CsvOptions {
        memory_budget: budget,
        threads,
        chunk_bytes: chunk,
    };
    let want = line_reader(&p, &i, &o, dt);
    let got = chunked_reader(&p, &i, &o, dt, &opts);
    for r in [&want, &got] {
        if let Err(e) = r {
            assert!(
                !e.is_empty() && !e.contains('\n') && !e.contains('\r') && !e.chars().any(char::is_control),
                "not one line: {e:?}"
            );
            assert!(e.len() < 600, "an error of {} bytes: {e:?}", e.len());
        }
    }
    assert_eq!(
        got,
        want,
        "chunked reader vs line reader on {:?}",
        String::from_utf8_lossy(bytes)
    );
}

/// A valid file: header `t,u,y` (or with an unselected text column), rows of numbers in the
/// spellings of docs/formats.md.
fn valid_csv() -> impl Strategy<Value = Vec<u8>> {
    let cell = prop_oneof![
        (-1e6f64..1e6).prop_map(|v| format!("{v}")),
        (-1e6f64..1e6).prop_map(|v| format!("{v:e}")),
        (-100i64..100).prop_map(|v| v.to_string()),
        Just(" 1.5 ".to_string()),
        Just("\"2\"".to_string()),
        Just("-.5".to_string()),
        Just("+3.".to_string()),
        Just("1E-300".to_string()),
    ];
    (
        proptest::collection::vec((cell.clone(), cell), 0..30),
        any::<bool>(),
        0.001f64..10.0,
    )
        .prop_map(|(rows, extra, step)| {
            let mut text = String::from(if extra { "t,u,note,y\n" } else { "t,u,y\n" });
            for (k, (u, y)) in rows.iter().enumerate() {
                let t = k as f64 * step;
                if extra {
                    text.push_str(&format!("{t},{u},n{k},{y}\n"));
                } else {
                    text.push_str(&format!("{t},{u},{y}\n"));
                }
            }
            text.into_bytes()
        })
}

/// One edit of a file.
#[derive(Debug, Clone)]
enum Mutation {
    Delete(usize),
    Insert(usize, u8),
    Replace(usize, u8),
    InsertText(usize, &'static str),
    DuplicateLine(usize),
    SwapLines(usize, usize),
    DeleteLine(usize),
    Bom,
    Crlf,
    Truncate(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let interesting = prop_oneof![
        Just(b','),
        Just(b'\n'),
        Just(b'\r'),
        Just(b'"'),
        Just(b' '),
        Just(b'e'),
        Just(b'-'),
        Just(b'.'),
        Just(b'0'),
        Just(b'9'),
        Just(0u8),
        Just(0xffu8),
        any::<u8>(),
    ];
    let text = prop_oneof![
        Just("NaN"),
        Just("nan"),
        Just("inf"),
        Just("-Infinity"),
        Just("1e400"),
        Just("-1e400"),
        Just("1e-400"),
        Just("1e308"),
        Just("-1.7976931348623157e308"),
        Just("4.9e-324"),
        Just("\"\""),
        Just("\""),
        Just(",,"),
        Just("\n\n"),
        Just("   \n"),
        Just("\u{feff}"),
        Just("é"),
        Just("0x10"),
        Just("1_000"),
        Just("t"),
        Just("u"),
        Just("y"),
        Just("\t"),
        Just("\x1b[31m"),
    ];
    prop_oneof![
        any::<usize>().prop_map(Mutation::Delete),
        (any::<usize>(), interesting.clone()).prop_map(|(i, b)| Mutation::Insert(i, b)),
        (any::<usize>(), interesting).prop_map(|(i, b)| Mutation::Replace(i, b)),
        (any::<usize>(), text).prop_map(|(i, t)| Mutation::InsertText(i, t)),
        any::<usize>().prop_map(Mutation::DuplicateLine),
        (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        any::<usize>().prop_map(Mutation::DeleteLine),
        Just(Mutation::Bom),
        Just(Mutation::Crlf),
        any::<usize>().prop_map(Mutation::Truncate),
    ]
}

fn lines(bytes: &[u8]) -> Vec<Vec<u8>> {
    bytes.split(|&b| b == b'\n').map(|l| l.to_vec()).collect()
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    let at = |i: usize, len: usize| if len == 0 { 0 } else { i % (len + 1) };
    match *m {
        Mutation::Delete(i) if !bytes.is_empty() => {
            let i = i % bytes.len();
            bytes.remove(i);
        }
        Mutation::Delete(_) => {}
        Mutation::Insert(i, b) => {
            let i = at(i, bytes.len());
            bytes.insert(i, b);
        }
        Mutation::Replace(i, b) if !bytes.is_empty() => {
            let i = i % bytes.len();
            bytes[i] = b;
        }
        Mutation::Replace(..) => {}
        Mutation::InsertText(i, t) => {
            let i = at(i, bytes.len());
            bytes.splice(i..i, t.bytes());
        }
        Mutation::DuplicateLine(i) => {
            let mut l = lines(bytes);
            let i = i % l.len();
            let dup = l[i].clone();
            l.insert(i, dup);
            *bytes = l.join(&b'\n');
        }
        Mutation::SwapLines(a, b) => {
            let mut l = lines(bytes);
            let n = l.len();
            l.swap(a % n, b % n);
            *bytes = l.join(&b'\n');
        }
        Mutation::DeleteLine(i) => {
            let mut l = lines(bytes);
            let i = i % l.len();
            l.remove(i);
            *bytes = l.join(&b'\n');
        }
        Mutation::Bom => drop(bytes.splice(0..0, [0xef, 0xbb, 0xbf])),
        Mutation::Crlf => {
            *bytes = lines(bytes).join(&b"\r\n"[..]);
        }
        Mutation::Truncate(i) => {
            let i = at(i, bytes.len());
            bytes.truncate(i);
        }
    }
}

/// The reading settings: selected columns, --dt, chunk size, threads, memory budget.
fn settings() -> impl Strategy<Value = (usize, Option<f64>, usize, usize, usize)> {
    (
        0usize..3,
        prop_oneof![3 => Just(None), 1 => Just(Some(0.5))],
        prop_oneof![1usize..16, 16usize..200, Just(1 << 20)],
        1usize..4,
        prop_oneof![Just(0usize), Just(1usize << 30)],
    )
}

fn columns(which: usize) -> (&'static [&'static str], &'static [&'static str]) {
    match which {
        0 => (&["y"], &["u"]),
        1 => (&["y"], &[]),
        _ => (&["u", "y"], &["t"]),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, failure_persistence: None, rng_seed: proptest::test_runner::RngSeed::Fixed(3000), ..ProptestConfig::default() })]

    /// Near-valid files: a valid file with up to 6 edits.
    #[test]
    fn readers_agree_on_mutated_files(
        base in valid_csv(),
        edits in proptest::collection::vec(mutation(), 0..6),
        (which, dt, chunk, threads, budget) in settings(),
    ) {
        let mut bytes = base;
        for e in &edits {
            apply(&mut bytes, e);
        }
        let (o, i) = columns(which);
        agree(&bytes, o, i, dt, chunk, threads, budget);
    }

}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1500, failure_persistence: None, rng_seed: proptest::test_runner::RngSeed::Fixed(1500), ..ProptestConfig::default() })]

    /// Random bytes, alone or after a valid header.
    #[test]
    fn readers_agree_on_random_bytes(
        header in any::<bool>(),
        noise in proptest::collection::vec(prop_oneof![
            4 => any::<u8>(),
            2 => prop::sample::select(b"0123456789.,-+eE \n\"".to_vec()),
        ], 0..400),
        (which, dt, chunk, threads, budget) in settings(),
    ) {
        let mut bytes = if header { b"t,u,y\n".to_vec() } else { Vec::new() };
        bytes.extend(noise);
        let (o, i) = columns(which);
        agree(&bytes, o, i, dt, chunk, threads, budget);
    }
}
