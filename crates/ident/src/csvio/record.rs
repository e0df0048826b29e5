//! [`CsvRecord`]: CSV files read once, in parallel chunks, into a [`Record`] whose passes
//! replay the selected columns from memory or from a temporary file.
//!
//! Reading a file: the header line goes through [`Columns::from_header`]; the rest is read
//! in blocks of [`CsvOptions::chunk_bytes`], each cut after its last newline (the remainder
//! starts the next block), and the blocks are parsed by [`CsvOptions::threads`] threads
//! ([`super::chunk::parse`]) while this thread reads on. The parsed chunks are taken back in
//! file order, which settles the row numbers of errors (the lines of all earlier chunks are
//! known by then), the time step across chunk boundaries, and which error comes first: the
//! same error, with the same row and column, as the line-by-line reader
//! ([`super::CsvStream`]) reports.
//!
//! Storage: the outputs and inputs of each chunk, row-major f64 (the layout of
//! [`Event::Samples`], so an in-memory pass hands them over without copying). The first
//! [`CsvOptions::memory_budget`] bytes stay in memory; later chunks are written to an
//! anonymous temporary file (`tempfile`, deleted when the record is dropped, or by the system
//! if the process dies) and read back, one chunk at a time, by each pass. Memory is therefore
//! the budget plus a few chunks and their parse buffers, independent of the number of rows.
//! A memory map of the CSV file itself is not used: its pages would count as resident memory
//! of the process while it is read, and the text is several times larger than the numbers.

use super::chunk::{self, Fault, Layout, Parsed};
use super::MAX_LINE_BYTES;
use super::{cell_error, check_selection, long_line_error, open_data, time_error, uniform_step, Columns};
use crate::error::{IdentError, Result};
use crate::record::{Event, Record};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{channel, Receiver};
use std::sync::{Arc, Mutex};

/// How a [`CsvRecord`] reads and stores.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CsvOptions {
    /// Bytes of parsed samples (8 per value) kept in memory; the rest is spilled to a
    /// temporary file and read back by each pass.
    pub memory_budget: usize,
    /// Parser threads; 0: the available parallelism (at most 8).
    pub threads: usize,
    /// Bytes of the file per parsed chunk (whole lines; a longer line makes a longer chunk).
    pub chunk_bytes: usize,
}

impl Default for CsvOptions {
    fn default() -> Self {
        CsvOptions {
            memory_budget: 16 << 20,
            threads: 0,
            chunk_bytes: 1 << 20,
        }
    }
}

/// Stored samples of one chunk.
#[derive(Debug)]
enum Block {
    Memory {
        y: Vec<f64>,
        u: Vec<f64>,
    },
    /// `rows` samples at byte `offset` of the spill file: outputs, then inputs, row-major.
    Spilled {
        offset: u64,
        rows: usize,
    },
}

/// One file: its samples and what its `t` column said.
#[derive(Debug)]
struct Experiment {
    path: PathBuf,
    samples: usize,
    blocks: Vec<Block>,
    time_step: Option<f64>,
}

/// CSV files (one experiment each) read once into a [`Record`]; see the module docs.
#[derive(Debug)]
pub struct CsvRecord {
    m: usize,
    r: usize,
    names: Vec<String>,
    experiments: Vec<Experiment>,
    spill: Option<Mutex<File>>,
    spilled: u64,
    in_memory: usize,
    memo: crate::cov::FactorMemo,
    /// Largest |value| per channel [y; u] over all files.
    magnitudes: Vec<f64>,
}

/// Where parsed chunks go: memory up to the budget, then the spill file.
struct Store {
    budget: usize,
    in_memory: usize,
    file: Option<File>,
    len: u64,
    bytes: Vec<u8>,
}

impl Store {
    fn put(&mut self, mut y: Vec<f64>, mut u: Vec<f64>, rows: usize) -> Result<Block> {
        let size = 8 * (y.len() + u.len());
        if self.in_memory + size <= self.budget {
            self.in_memory += size;
            y.shrink_to_fit();
            u.shrink_to_fit();
            return Ok(Block::Memory { y, u });
        }
        let spill_error =
            |e: std::io::Error| IdentError::Csv(format!("cannot write the temporary file of parsed samples: {e}"));
        if self.file.is_none() {
            self.file = Some(tempfile::tempfile().map_err(spill_error)?);
        }
        self.bytes.clear();
        self.bytes.reserve(size);
        for v in y.iter().chain(&u) {
            self.bytes.extend_from_slice(&v.to_ne_bytes());
        }
        let offset = self.len;
        if let Some(f) = self.file.as_mut() {
            f.write_all(&self.bytes).map_err(spill_error)?;
        }
        self.len += size as u64;
        Ok(Block::Spilled { offset, rows })
    }
}

/// What the reading of one file gives.
struct FileRead {
    samples: usize,
    blocks: Vec<Block>,
    time_step: Option<f64>,
    magnitudes: Vec<f64>,
}

impl CsvRecord {
    /// Reads `paths` (one experiment each) with the named columns and the default
    /// [`CsvOptions`]. `dt` given: the `t` columns need not be uniform (they must still
    /// increase), and [`CsvRecord::time_steps`] are all None.
    pub fn open(paths: &[PathBuf], inputs: &[String], outputs: &[String], dt: Option<f64>) -> Result<Self> {
        Self::open_with(paths, inputs, outputs, dt, &CsvOptions::default())
    }

    /// [`CsvRecord::open`] with explicit options.
    pub fn open_with(
        paths: &[PathBuf],
        inputs: &[String],
        outputs: &[String],
        dt: Option<f64>,
        opts: &CsvOptions,
    ) -> Result<Self> {
        if let Some(dt) = dt {
            if !(dt.is_finite() && dt > 0.0) {
                return Err(IdentError::Settings(format!(
                    "sampling time must be positive, got {dt}"
                )));
            }
        }
        if paths.is_empty() {
            return Err(IdentError::Settings("no data files".into()));
        }
        check_selection(inputs, outputs)?;
        let threads = match opts.threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()).clamp(1, 8),
            t => t,
        };
        let mut store = Store {
            budget: opts.memory_budget,
            in_memory: 0,
            file: None,
            len: 0,
            bytes: Vec::new(),
        };
        let mut experiments = Vec::with_capacity(paths.len());
        let mut magnitudes = vec![0.0f64; outputs.len() + inputs.len()];
        for path in paths {
            let read = read_file(
                path,
                inputs,
                outputs,
                dt.is_none(),
                threads,
                opts.chunk_bytes.max(1),
                &mut store,
            )?;
            for (g, v) in magnitudes.iter_mut().zip(&read.magnitudes) {
                *g = g.max(*v);
            }
            experiments.push(Experiment {
                path: path.clone(),
                samples: read.samples,
                blocks: read.blocks,
                time_step: read.time_step,
            });
        }
        let names = outputs.iter().chain(inputs).cloned().collect();
        Ok(CsvRecord {
            m: outputs.len(),
            r: inputs.len(),
            names,
            experiments,
            spilled: store.len,
            in_memory: store.in_memory,
            memo: Default::default(),
            spill: store.file.map(Mutex::new),
            magnitudes,
        })
    }

    /// Samples in all files.
    pub fn samples(&self) -> usize {
        self.experiments.iter().map(|e| e.samples).sum()
    }

    /// Per file, the sampling time its `t` column gives (None: no `t` column, fewer than two
    /// samples, or `dt` was given).
    pub fn time_steps(&self) -> Vec<Option<f64>> {
        self.experiments.iter().map(|e| e.time_step).collect()
    }

    /// The files, in order.
    pub fn paths(&self) -> Vec<&Path> {
        self.experiments.iter().map(|e| e.path.as_path()).collect()
    }

    /// Bytes of samples kept in memory (at most [`CsvOptions::memory_budget`]) and in the
    /// temporary file.
    pub fn stored_bytes(&self) -> (usize, u64) {
        (self.in_memory, self.spilled)
    }
}

impl Record for CsvRecord {
    fn channels(&self) -> (usize, usize) {
        (self.m, self.r)
    }
    fn names(&self) -> Vec<String> {
        self.names.clone()
    }
    fn lengths(&self) -> Result<Vec<usize>> {
        Ok(self.experiments.iter().map(|e| e.samples).filter(|&n| n > 0).collect())
    }
    fn factor_memo(&self) -> Option<&crate::cov::FactorMemo> {
        Some(&self.memo)
    }
    /// Known from the parsing, without a pass.
    fn magnitudes(&self) -> Result<Vec<f64>> {
        Ok(self.magnitudes.clone())
    }
    fn pass(&self, sink: &mut dyn FnMut(Event<'_>) -> Result<()>) -> Result<()> {
        let (m, r) = (self.m, self.r);
        let (mut bytes, mut y, mut u) = (Vec::new(), Vec::new(), Vec::new());
        for e in &self.experiments {
            for b in &e.blocks {
                match b {
                    Block::Memory { y, u } => sink(Event::Samples { y, u })?,
                    Block::Spilled { offset, rows } => {
                        let (ny, nu) = (rows * m, rows * r);
                        bytes.resize(8 * (ny + nu), 0u8);
                        self.read_spilled(*offset, &mut bytes)?;
                        let mut vals = bytes
                            .chunks_exact(8)
                            .map(|c| f64::from_ne_bytes(c.try_into().unwrap_or([0; 8])));
                        y.clear();
                        y.extend(vals.by_ref().take(ny));
                        u.clear();
                        u.extend(vals);
                        sink(Event::Samples { y: &y, u: &u })?;
                    }
                }
            }
            sink(Event::End)?;
        }
        Ok(())
    }
}

impl CsvRecord {
    fn read_spilled(&self, offset: u64, buf: &mut [u8]) -> Result<()> {
        let err = |e: std::io::Error| IdentError::Csv(format!("cannot read the temporary file of parsed samples: {e}"));
        let file = self
            .spill
            .as_ref()
            .ok_or_else(|| IdentError::Internal("a spilled block without a spill file".into()))?;
        let mut f = file
            .lock()
            .map_err(|_| IdentError::Internal("the spill file lock is poisoned".into()))?;
        f.seek(SeekFrom::Start(offset)).map_err(err)?;
        f.read_exact(buf).map_err(err)
    }
}

/// Reads more of `file` into `buf` until it holds at least `want` bytes or the file ends;
/// returns false at the end of the file.
fn fill(file: &mut File, buf: &mut Vec<u8>, want: usize, path: &Path) -> Result<bool> {
    while buf.len() < want {
        let more = (want - buf.len()) as u64;
        buf.reserve(more as usize);
        // `read_to_end` on a bounded reader fills the spare capacity without zeroing it first.
        let got = loop {
            match file.take(more).read_to_end(buf) {
                Ok(n) => break n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(IdentError::Csv(format!("{}: cannot read: {e}", path.display()))),
            }
        };
        if got == 0 {
            return Ok(false);
        }
    }
    Ok(true)
}

/// The next chunk of whole lines: `carry` (the rest of the previous read) and more of the
/// file, cut after the last newline; the part after it stays in `carry`. Empty at the end.
/// None when the line that starts the chunk grows beyond [`MAX_LINE_BYTES`] without a line
/// end (the chunk is then one partial line; the caller reports it after the earlier chunks).
fn next_chunk(
    file: &mut File,
    carry: &mut Vec<u8>,
    spare: Option<Vec<u8>>,
    size: usize,
    path: &Path,
) -> Result<Option<Vec<u8>>> {
    let mut buf = spare.unwrap_or_default();
    buf.clear();
    buf.extend_from_slice(carry);
    carry.clear();
    let mut want = size;
    loop {
        let more = fill(file, &mut buf, want, path)?;
        if !more {
            return Ok(Some(buf));
        }
        if let Some(nl) = memchr::memrchr(b'\n', &buf) {
            carry.extend_from_slice(&buf[nl + 1..]);
            buf.truncate(nl + 1);
            return Ok(Some(buf));
        }
        if buf.len() > MAX_LINE_BYTES {
            return Ok(None);
        }
        // A line longer than the chunk: read on, up to just past the longest line accepted.
        want = (buf.len() * 2).min(MAX_LINE_BYTES + 1).max(buf.len() + 1);
    }
}

/// Reads one file into `store` (see the module docs).
fn read_file(
    path: &Path,
    inputs: &[String],
    outputs: &[String],
    check_uniform: bool,
    threads: usize,
    chunk_bytes: usize,
    store: &mut Store,
) -> Result<FileRead> {
    let mut file = open_data(path)?;
    // The header: the bytes up to the first newline.
    let mut carry = Vec::new();
    let header_end = loop {
        let start = carry.len();
        let more = fill(&mut file, &mut carry, start + 64 * 1024, path)?;
        if let Some(i) = memchr::memchr(b'\n', &carry[start..]) {
            break start + i + 1;
        }
        if !more {
            break carry.len();
        }
        if carry.len() > MAX_LINE_BYTES {
            return Err(long_line_error(path, 1));
        }
    };
    let header_len = carry[..header_end].strip_suffix(b"\n").map_or(header_end, |h| h.len());
    if header_len > MAX_LINE_BYTES {
        return Err(long_line_error(path, 1));
    }
    let cols = Columns::from_header(path, &carry[..header_end], inputs, outputs)?;
    carry.drain(..header_end);
    let layout = Arc::new(Layout {
        ncols: cols.ncols,
        cols: cols.outputs.iter().chain(&cols.inputs).map(|c| c.0).collect(),
        m: cols.outputs.len(),
        time: cols.time,
    });
    let mut acc = Merge {
        path,
        ncols: cols.ncols,
        row: 1,
        samples: 0,
        blocks: Vec::new(),
        t_first: None,
        t_last: None,
        dt_min: f64::INFINITY,
        dt_max: 0.0,
        magnitudes: vec![0.0; outputs.len() + inputs.len()],
    };
    std::thread::scope(|s| -> Result<()> {
        let (job_tx, job_rx) = channel::<(usize, Vec<u8>)>();
        let job_rx = Arc::new(Mutex::new(job_rx));
        let (res_tx, res_rx) = channel::<(usize, Parsed, Vec<u8>)>();
        for _ in 0..threads {
            let (job_rx, res_tx, layout) = (Arc::clone(&job_rx), res_tx.clone(), Arc::clone(&layout));
            s.spawn(move || worker(&job_rx, &res_tx, &layout));
        }
        drop(res_tx);
        let in_flight_max = 2 * threads;
        let (mut next_read, mut next_commit, mut in_flight) = (0usize, 0usize, 0usize);
        let mut pending: BTreeMap<usize, Parsed> = BTreeMap::new();
        let mut spare: Vec<Vec<u8>> = Vec::new();
        let mut eof = false;
        // A line without end beyond MAX_LINE_BYTES: reported once the chunks before it are
        // taken back (an earlier error comes first, as in the line reader).
        let mut long_line = false;
        loop {
            while !eof && in_flight < in_flight_max {
                let Some(buf) = next_chunk(&mut file, &mut carry, spare.pop(), chunk_bytes, path)? else {
                    eof = true;
                    long_line = true;
                    break;
                };
                if buf.is_empty() {
                    eof = true;
                    break;
                }
                job_tx
                    .send((next_read, buf))
                    .map_err(|_| IdentError::Internal("a CSV parser thread stopped".into()))?;
                next_read += 1;
                in_flight += 1;
            }
            if in_flight == 0 {
                if long_line {
                    return Err(long_line_error(path, acc.row + 1));
                }
                return Ok(());
            }
            let (i, parsed, buf) = receive(&res_rx)?;
            in_flight -= 1;
            spare.push(buf);
            pending.insert(i, parsed);
            while let Some(p) = pending.remove(&next_commit) {
                acc.commit(p, store, &cols)?;
                next_commit += 1;
            }
        }
    })?;
    let time_step = match (check_uniform, acc.t_first, acc.t_last) {
        (true, Some(t0), Some(t1)) => uniform_step(path, t0, t1, acc.samples, acc.dt_min, acc.dt_max)?,
        _ => None,
    };
    Ok(FileRead {
        samples: acc.samples,
        blocks: acc.blocks,
        time_step,
        magnitudes: acc.magnitudes,
    })
}

fn receive(rx: &Receiver<(usize, Parsed, Vec<u8>)>) -> Result<(usize, Parsed, Vec<u8>)> {
    rx.recv()
        .map_err(|_| IdentError::Internal("a CSV parser thread stopped".into()))
}

/// A parser thread: chunks in, parsed chunks (and the emptied buffer, for reuse) out, until
/// the job channel closes or the results are no longer wanted.
fn worker(
    jobs: &Mutex<Receiver<(usize, Vec<u8>)>>,
    results: &std::sync::mpsc::Sender<(usize, Parsed, Vec<u8>)>,
    layout: &Layout,
) {
    loop {
        let job = match jobs.lock() {
            Ok(rx) => rx.recv(),
            Err(_) => return,
        };
        let Ok((i, buf)) = job else {
            return;
        };
        let parsed = chunk::parse(&buf, layout);
        if results.send((i, parsed, buf)).is_err() {
            return;
        }
    }
}

/// The name of selected channel `k`: outputs, inputs, then the time column.
fn channel_name(cols: &Columns, k: usize) -> &str {
    let (m, r) = (cols.outputs.len(), cols.inputs.len());
    if k < m {
        &cols.outputs[k].1
    } else if k < m + r {
        &cols.inputs[k - m].1
    } else {
        "t"
    }
}

/// The chunks of a file taken back in order: row numbers, time steps, the first error.
struct Merge<'a> {
    path: &'a Path,
    /// Fields of the header.
    ncols: usize,
    /// Rows (lines) before the current chunk, the header included.
    row: usize,
    samples: usize,
    blocks: Vec<Block>,
    t_first: Option<f64>,
    t_last: Option<f64>,
    dt_min: f64,
    dt_max: f64,
    /// Largest |value| per channel of the committed chunks.
    magnitudes: Vec<f64>,
}

impl Merge<'_> {
    fn commit(&mut self, p: Parsed, store: &mut Store, cols: &Columns) -> Result<()> {
        let base = self.row + 1; // row number of the chunk's first line
        if let Some(s) = p.steps {
            match self.t_last {
                Some(before) => {
                    let dt = s.first - before;
                    if dt.is_nan() || dt <= 0.0 {
                        return Err(time_error(self.path, base + s.first_line, before, s.first));
                    }
                    self.dt_min = self.dt_min.min(dt).min(s.dt_min);
                    self.dt_max = self.dt_max.max(dt).max(s.dt_max);
                }
                None => {
                    self.t_first = Some(s.first);
                    self.dt_min = s.dt_min;
                    self.dt_max = s.dt_max;
                }
            }
            self.t_last = Some(s.last);
        }
        if let Some((line, fault)) = &p.fault {
            let row = base + line;
            return Err(match fault {
                Fault::Fields(n) => IdentError::Csv(format!(
                    "{}: row {row}: {n} fields, the header has {}",
                    self.path.display(),
                    self.ncols
                )),
                Fault::Cell { channel, text, finite } => {
                    cell_error(self.path, row, channel_name(cols, *channel), text, *finite)
                }
                Fault::Time { before, t } => time_error(self.path, row, *before, *t),
                Fault::Long => long_line_error(self.path, row),
            });
        }
        self.row += p.lines;
        self.samples += p.rows;
        for (g, v) in self.magnitudes.iter_mut().zip(&p.magnitudes) {
            *g = g.max(*v);
        }
        if p.rows > 0 {
            self.blocks.push(store.put(p.y, p.u, p.rows)?);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::csvio::read_csv;
    use crate::data::IoData;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    /// Every sample of every experiment of a pass, with the experiment boundaries.
    fn collect(rec: &dyn Record) -> Vec<(Vec<f64>, Vec<f64>)> {
        let mut out = vec![(Vec::new(), Vec::new())];
        rec.pass(&mut |ev| {
            match ev {
                Event::Samples { y, u } => {
                    let last = out.last_mut().unwrap();
                    last.0.extend_from_slice(y);
                    last.1.extend_from_slice(u);
                }
                Event::End => out.push((Vec::new(), Vec::new())),
            }
            Ok(())
        })
        .unwrap();
        out.pop();
        out
    }

    fn rows(d: &IoData) -> (Vec<f64>, Vec<f64>) {
        let mut y = Vec::new();
        let mut u = Vec::new();
        for t in 0..d.len() {
            y.extend(d.y.row(t).iter());
            u.extend(d.u.row(t).iter());
        }
        (y, u)
    }

    fn options(budget: usize, threads: usize, chunk: usize) -> CsvOptions {
        CsvOptions {
            memory_budget: budget,
            threads,
            chunk_bytes: chunk,
        }
    }

    /// Number spellings both parsers must read alike (signs, no integer or no fraction part,
    /// exponents, more digits than a double holds, subnormals, the largest double).
    const SPELLINGS: [&str; 16] = [
        "0",
        "-0",
        "+3.",
        "-.5",
        "1e5",
        "1E-300",
        "4.9e-324",
        "1.7976931348623157e308",
        "2.2250738585072011e-308",
        "0.1000000000000000055511151231257827",
        "123456789012345678901234567890",
        "7",
        "-1.5e+2",
        "1_0x",
        "00012.50",
        "9007199254740993",
    ];

    fn tricky_file(dir: &Path, rows: usize) -> PathBuf {
        // Quoted header names (one with a space), a text column that is not
        // selected, spaces, quoted cells, CRLF line ends, blank lines inside and at the end.
        let mut text = String::from("\"t\",\"u in\",note,\"y\"\r\n");
        for k in 0..rows {
            let sp = SPELLINGS[k % SPELLINGS.len()];
            let sp = if sp == "1_0x" { "1.0" } else { sp };
            let y = format!("{:.17e}", (k as f64 * 0.37).sin() * 10f64.powi((k % 7) as i32 - 3));
            let u = if k % 5 == 0 {
                format!("\"{sp}\"")
            } else {
                format!(" {sp} ")
            };
            text.push_str(&format!("{},{u},n{k},{y}\r\n", k as f64 * 0.25));
            if k % 97 == 3 {
                text.push_str("   \r\n");
            }
        }
        text.push_str("\n\n");
        let p = dir.join("tricky.csv");
        std::fs::write(&p, text).unwrap();
        p
    }

    /// The chunked, threaded reader gives exactly (bitwise) the samples and sampling time of
    /// the line-by-line reader, for tiny and large chunks, one and several threads, all in
    /// memory or all spilled, and a file without a final newline.
    #[test]
    fn same_samples_as_the_line_reader() {
        let dir = tempfile::tempdir().unwrap();
        let p = tricky_file(dir.path(), 3000);
        let want = read_csv(&p, &s(&["u in"]), &s(&["y"]), None).unwrap();
        assert_eq!(want.len(), 3000);
        let want_rows = rows(&want);
        for opts in [
            options(1 << 30, 1, 1 << 20),
            options(1 << 30, 3, 100),
            options(0, 2, 1000),
            options(5000, 2, 37),
        ] {
            let rec = CsvRecord::open_with(std::slice::from_ref(&p), &s(&["u in"]), &s(&["y"]), None, &opts).unwrap();
            assert_eq!(rec.lengths().unwrap(), vec![3000], "{opts:?}");
            assert_eq!(rec.time_steps(), vec![Some(want.dt)], "{opts:?}");
            let got = collect(&rec);
            assert_eq!(got.len(), 1);
            let same =
                |a: &[f64], b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(
                same(&got[0].0, &want_rows.0) && same(&got[0].1, &want_rows.1),
                "{opts:?}"
            );
            let (mem, spilled) = rec.stored_bytes();
            assert!(mem <= opts.memory_budget, "{opts:?}");
            assert_eq!(mem as u64 + spilled, 16 * 3000);
        }
        // No final newline; one thread per line.
        let q = dir.path().join("short.csv");
        std::fs::write(&q, "u,y\n1,2\n3,4").unwrap();
        let rec = CsvRecord::open_with(
            std::slice::from_ref(&q),
            &s(&["u"]),
            &s(&["y"]),
            None,
            &options(0, 4, 1),
        )
        .unwrap();
        assert_eq!(collect(&rec), vec![(vec![2.0, 4.0], vec![1.0, 3.0])]);
        assert_eq!(rec.time_steps(), vec![None]);
    }

    /// Both parsers agree on which spellings are numbers: every accepted spelling gives the same
    /// double, every rejected one the same message.
    #[test]
    fn the_parsers_accept_the_same_numbers() {
        let dir = tempfile::tempdir().unwrap();
        let extra = [
            "inf",
            "-Infinity",
            "NaN",
            "nan",
            "1e",
            "e5",
            ".",
            "+",
            "--1",
            "1.2.3",
            "0x10",
            "1,5",
            "١",
            "1 2",
            "",
            "\"\"",
        ];
        for (i, sp) in SPELLINGS.iter().chain(&extra).enumerate() {
            let p = dir.path().join(format!("n{i}.csv"));
            std::fs::write(&p, format!("u,y\n1,2\n3,{sp}\n")).unwrap();
            let want = read_csv(&p, &s(&["u"]), &s(&["y"]), None).map(|d| d.y[(1, 0)].to_bits());
            let got = CsvRecord::open(std::slice::from_ref(&p), &s(&["u"]), &s(&["y"]), None)
                .map(|r| collect(&r)[0].0[1].to_bits());
            assert_eq!(got, want, "`{sp}`");
        }
    }

    /// The errors of the chunked reader (two threads, chunks of `chunk` bytes) and of the
    /// line-by-line reader on the same file (columns u, y).
    fn both_errors(p: &Path, chunk: usize) -> (IdentError, IdentError) {
        let got =
            CsvRecord::open_with(&[p.to_path_buf()], &s(&["u"]), &s(&["y"]), None, &options(0, 2, chunk)).unwrap_err();
        (got, read_csv(p, &s(&["u"]), &s(&["y"]), None).unwrap_err())
    }

    /// An error in a later chunk names the same row and column as the line-by-line reader —
    /// at every position relative to the chunk boundaries (chunks of 40 bytes, two threads).
    #[test]
    fn errors_name_the_row_and_column_in_any_chunk() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.csv");
        type Fault = (&'static str, fn(usize) -> String);
        let faults: [Fault; 5] = [
            ("not a number", |k| format!("{k},1,x")),
            ("not finite", |k| format!("{k},inf,2")),
            ("fields", |k| format!("{k},1")),
            ("time", |_| "0.5,1,2".to_string()),
            ("bad time cell", |_| "t?,1,2".to_string()),
        ];
        for (what, fault) in faults {
            for at in [3usize, 10, 11, 12, 13, 40, 41, 200] {
                let mut text = String::from("t,u,y\n");
                for k in 0..250 {
                    if k == at {
                        text.push_str(&fault(k));
                    } else {
                        text.push_str(&format!("{k},{},{}", k % 3, k % 7));
                    }
                    text.push('\n');
                    if k == 5 {
                        text.push('\n'); // a blank row still counts
                    }
                }
                std::fs::write(&p, &text).unwrap();
                let (got, want) = both_errors(&p, 40);
                assert_eq!(got, want, "{what} at sample {at}");
                assert!(got.to_string().contains("row "), "{got}");
            }
        }
        // Uneven spacing: the same message (with --dt: accepted, as by the line reader).
        std::fs::write(&p, "t,u,y\n0,1,2\n1,1,3\n3,1,2\n").unwrap();
        let (got, want) = both_errors(&p, 8);
        assert_eq!(got, want);
        assert!(got.to_string().contains("not uniformly spaced"));
        let rec = CsvRecord::open(std::slice::from_ref(&p), &s(&["u"]), &s(&["y"]), Some(0.5)).unwrap();
        assert_eq!(rec.time_steps(), vec![None]);
        // Header problems.
        let e = CsvRecord::open(std::slice::from_ref(&p), &s(&["v"]), &s(&["y"]), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no column `v`") && e.contains("t, u, y"), "{e}");
        std::fs::write(&p, "").unwrap();
        let e = CsvRecord::open(std::slice::from_ref(&p), &s(&["u"]), &s(&["y"]), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("empty or has no header"), "{e}");
    }

    /// Several files are experiments; passes over spilled samples replay exactly the samples
    /// of the in-memory record, every time.
    #[test]
    fn spilled_passes_equal_in_memory_ones() {
        let dir = tempfile::tempdir().unwrap();
        let mut paths = Vec::new();
        for (f, n) in [(0, 5000usize), (1, 0), (2, 1234)] {
            let mut text = String::from("u,y1,y2\n");
            for k in 0..n {
                text.push_str(&format!(
                    "{},{},{}\n",
                    (k * 7 % 11) as f64 - 5.0,
                    k as f64 / 3.0 + f as f64,
                    -(k as f64)
                ));
            }
            let p = dir.path().join(format!("e{f}.csv"));
            std::fs::write(&p, text).unwrap();
            paths.push(p);
        }
        let (u, y) = (s(&["u"]), s(&["y2", "y1"]));
        let mem = CsvRecord::open(&paths, &u, &y, None).unwrap();
        let spill = CsvRecord::open_with(&paths, &u, &y, None, &options(30_000, 2, 4096)).unwrap();
        assert_eq!(mem.stored_bytes(), (24 * 6234, 0));
        let (m, s_) = spill.stored_bytes();
        assert!(m <= 30_000 && s_ > 100_000, "{m} {s_}");
        assert_eq!(mem.channels(), (2, 1));
        assert_eq!(mem.names(), vec!["y2", "y1", "u"]);
        assert_eq!(spill.lengths().unwrap(), vec![5000, 1234]);
        let a = collect(&mem);
        assert_eq!(a.len(), 3);
        assert_eq!((a[0].1.len(), a[1].1.len(), a[2].1.len()), (5000, 0, 1234));
        assert_eq!(&a[2].0[2..4], &[-1.0, 1.0 / 3.0 + 2.0]);
        for _ in 0..2 {
            assert_eq!(collect(&spill), a);
        }
        // Each experiment read back through the line reader.
        for (i, p) in paths.iter().enumerate() {
            let d = read_csv(p, &u, &y, None).unwrap();
            assert_eq!(rows(&d), a[i]);
        }
    }
}
