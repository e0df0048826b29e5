//! A record that can be passed over more than once: the data source of every estimator and
//! check that needs several passes (prediction-error refinement, held-out validation), without
//! holding the samples in memory when they live in a file.
//!
//! A pass delivers [`Event`]s in time order: blocks of consecutive samples of one experiment
//! (row-major, `rows × m` outputs and `rows × r` inputs) and the end of each experiment.
//! In-memory experiments ([`IoData`]) and CSV files (`crate::csvio`) both implement
//! [`Record`]; [`Segment`] restricts a record to a range of samples (estimation head,
//! held-out tail).

use crate::data::IoData;
use crate::error::{IdentError, Result};

/// What a pass delivers.
#[derive(Debug, Clone, Copy)]
pub enum Event<'a> {
    /// Consecutive samples of the current experiment: `y` holds rows × m outputs and `u`
    /// rows × r inputs, row-major.
    Samples { y: &'a [f64], u: &'a [f64] },
    /// The current experiment ended; the next samples start a new one.
    End,
}

/// A data source that can be passed over repeatedly, always delivering the same samples.
pub trait Record: Sync {
    /// Outputs m and inputs r per sample.
    fn channels(&self) -> (usize, usize);
    /// Delivers every sample, experiment by experiment, to `sink`; stops at the first error
    /// (of the source or of the sink).
    fn pass(&self, sink: &mut dyn FnMut(Event<'_>) -> Result<()>) -> Result<()>;
    /// Samples per experiment (default: counted by a pass; in-memory records know them).
    fn lengths(&self) -> Result<Vec<usize>> {
        counted_lengths(self)
    }
    /// A memo of window factors, for records whose samples never change (default: none):
    /// [`crate::cov::accumulate_record`] then accumulates each (past, future) factor once
    /// however often the estimators ask for it.
    fn factor_memo(&self) -> Option<&crate::cov::FactorMemo> {
        None
    }
    /// The largest |value| of each channel [outputs…, inputs…] (non-finite values ignored; 0
    /// for a channel without samples): what [`crate::scaling::Scaling`] scales by. Default:
    /// one pass; records that know them say so without one. An upper bound is enough (a
    /// [`Segment`] gives its record's).
    fn magnitudes(&self) -> Result<Vec<f64>> {
        counted_magnitudes(self)
    }
    /// Channel names [outputs…, inputs…] for messages (default y1…, u1…).
    fn names(&self) -> Vec<String> {
        let (m, r) = self.channels();
        (1..=m)
            .map(|i| format!("y{i}"))
            .chain((1..=r).map(|j| format!("u{j}")))
            .collect()
    }
}

/// Rows per block of the in-memory pass.
const BLOCK: usize = 1024;

impl Record for [IoData] {
    fn channels(&self) -> (usize, usize) {
        self.first().map_or((0, 0), |d| (d.noutputs(), d.ninputs()))
    }
    fn magnitudes(&self) -> Result<Vec<f64>> {
        let (m, r) = self.channels();
        let mut mags = vec![0.0f64; m + r];
        for e in self {
            for (c, g) in mags.iter_mut().enumerate() {
                let (x, j) = if c < m { (&e.y, c) } else { (&e.u, c - m) };
                *g = g.max(largest_finite(&x.as_slice()[j * x.nrows()..(j + 1) * x.nrows()]));
            }
        }
        Ok(mags)
    }
    fn lengths(&self) -> Result<Vec<usize>> {
        Ok(self.iter().map(|e| e.len()).filter(|&n| n > 0).collect())
    }
    fn names(&self) -> Vec<String> {
        self.first()
            .map(|d| d.output_names.iter().chain(&d.input_names).cloned().collect())
            .unwrap_or_default()
    }
    fn pass(&self, sink: &mut dyn FnMut(Event<'_>) -> Result<()>) -> Result<()> {
        let (m, r) = self.channels();
        let (mut y, mut u) = (Vec::with_capacity(BLOCK * m), Vec::with_capacity(BLOCK * r));
        for e in self {
            if e.noutputs() != m || e.ninputs() != r {
                return Err(IdentError::Dimension(
                    "experiments have different numbers of channels".into(),
                ));
            }
            let mut from = 0;
            while from < e.len() {
                let to = (from + BLOCK).min(e.len());
                rows_of(&e.y, from, to, &mut y);
                rows_of(&e.u, from, to, &mut u);
                sink(Event::Samples { y: &y, u: &u })?;
                from = to;
            }
            sink(Event::End)?;
        }
        Ok(())
    }
}

/// Rows `from..to` of the column-major `x`, row-major into `out` (column by column: each
/// column of an nalgebra matrix is contiguous).
fn rows_of(x: &nalgebra::DMatrix<f64>, from: usize, to: usize, out: &mut Vec<f64>) {
    let (n, c) = (x.nrows(), x.ncols());
    out.clear();
    out.resize((to - from) * c, 0.0);
    let all = x.as_slice();
    for j in 0..c {
        let col = &all[j * n + from..j * n + to];
        if c == 1 {
            out.copy_from_slice(col);
        } else {
            for (k, v) in col.iter().enumerate() {
                out[k * c + j] = *v;
            }
        }
    }
}

/// The largest finite |v| of `col` (0 when there is none): eight independent maxima, so that
/// the loop vectorizes (NaN and ±∞ fail `< ∞` and are skipped).
fn largest_finite(col: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let chunks = col.chunks_exact(8);
    let rest = chunks.remainder();
    for ch in chunks {
        for (a, v) in acc.iter_mut().zip(ch) {
            let x = v.abs();
            *a = if x < f64::INFINITY && x > *a { x } else { *a };
        }
    }
    for v in rest {
        let x = v.abs();
        if x < f64::INFINITY && x > acc[0] {
            acc[0] = x;
        }
    }
    acc.iter().fold(0.0, |a, b| a.max(*b))
}

/// In-memory experiments that keep what estimators ask for repeatedly: the window factors
/// ([`Record::factor_memo`], so that the feedthrough check and the final estimate share one
/// accumulation, as for a CSV file) and the channel magnitudes (computed once here).
#[derive(Debug)]
pub struct Experiments {
    data: Vec<IoData>,
    magnitudes: Vec<f64>,
    memo: crate::cov::FactorMemo,
}

impl Experiments {
    /// Fails when the experiments do not all have the same channels.
    pub fn new(data: Vec<IoData>) -> Result<Self> {
        let (m, r) = data.as_slice().channels();
        if let Some(i) = data.iter().position(|d| (d.noutputs(), d.ninputs()) != (m, r)) {
            return Err(IdentError::Dimension(format!(
                "experiment {i} has {} input(s) and {} output(s), experiment 0 {r} and {m}",
                data[i].ninputs(),
                data[i].noutputs()
            )));
        }
        let magnitudes = data.as_slice().magnitudes()?;
        Ok(Experiments {
            data,
            magnitudes,
            memo: Default::default(),
        })
    }

    /// The experiments.
    pub fn data(&self) -> &[IoData] {
        &self.data
    }
}

impl Record for Experiments {
    fn channels(&self) -> (usize, usize) {
        self.data.as_slice().channels()
    }
    fn names(&self) -> Vec<String> {
        self.data.as_slice().names()
    }
    fn lengths(&self) -> Result<Vec<usize>> {
        self.data.as_slice().lengths()
    }
    fn magnitudes(&self) -> Result<Vec<f64>> {
        Ok(self.magnitudes.clone())
    }
    fn factor_memo(&self) -> Option<&crate::cov::FactorMemo> {
        Some(&self.memo)
    }
    fn pass(&self, sink: &mut dyn FnMut(Event<'_>) -> Result<()>) -> Result<()> {
        self.data.as_slice().pass(sink)
    }
}

impl Record for &[IoData] {
    fn channels(&self) -> (usize, usize) {
        (**self).channels()
    }
    fn names(&self) -> Vec<String> {
        (**self).names()
    }
    fn lengths(&self) -> Result<Vec<usize>> {
        (**self).lengths()
    }
    fn magnitudes(&self) -> Result<Vec<f64>> {
        (**self).magnitudes()
    }
    fn pass(&self, sink: &mut dyn FnMut(Event<'_>) -> Result<()>) -> Result<()> {
        (**self).pass(sink)
    }
}

impl Record for Vec<IoData> {
    fn channels(&self) -> (usize, usize) {
        self.as_slice().channels()
    }
    fn names(&self) -> Vec<String> {
        self.as_slice().names()
    }
    fn lengths(&self) -> Result<Vec<usize>> {
        self.as_slice().lengths()
    }
    fn magnitudes(&self) -> Result<Vec<f64>> {
        self.as_slice().magnitudes()
    }
    fn pass(&self, sink: &mut dyn FnMut(Event<'_>) -> Result<()>) -> Result<()> {
        self.as_slice().pass(sink)
    }
}

/// Samples `from..to` of a record, counted over all its experiments in order (experiment
/// boundaries inside the range are kept).
pub struct Segment<'a> {
    pub record: &'a dyn Record,
    pub from: usize,
    pub to: usize,
}

impl Record for Segment<'_> {
    fn channels(&self) -> (usize, usize) {
        self.record.channels()
    }
    fn names(&self) -> Vec<String> {
        self.record.names()
    }
    /// The record's (an upper bound), without a pass.
    fn magnitudes(&self) -> Result<Vec<f64>> {
        self.record.magnitudes()
    }
    /// From the record's lengths, without a pass.
    fn lengths(&self) -> Result<Vec<usize>> {
        let mut out = Vec::new();
        let mut at = 0usize;
        for n in self.record.lengths()? {
            let (a, b) = (at.max(self.from), (at + n).min(self.to));
            if a < b {
                out.push(b - a);
            }
            at += n;
        }
        Ok(out)
    }
    fn pass(&self, sink: &mut dyn FnMut(Event<'_>) -> Result<()>) -> Result<()> {
        let (m, r) = self.channels();
        let mut at = 0usize;
        let mut open = false;
        self.record.pass(&mut |ev| match ev {
            Event::Samples { y, u } => {
                let rows = y.len() / m.max(1);
                let (a, b) = (at.max(self.from), (at + rows).min(self.to));
                at += rows;
                if a < b {
                    open = true;
                    let (i, j) = (a - (at - rows), b - (at - rows));
                    sink(Event::Samples {
                        y: &y[i * m..j * m],
                        u: &u[i * r..j * r],
                    })?;
                }
                Ok(())
            }
            Event::End => {
                if open {
                    open = false;
                    sink(Event::End)?;
                }
                Ok(())
            }
        })
    }
}

/// Per-experiment sample counts by a pass (the default of [`Record::lengths`]).
fn counted_lengths<R: Record + ?Sized>(record: &R) -> Result<Vec<usize>> {
    let m = record.channels().0.max(1);
    let mut out = Vec::new();
    let mut cur = 0usize;
    record.pass(&mut |ev| {
        match ev {
            Event::Samples { y, .. } => cur += y.len() / m,
            Event::End => {
                if cur > 0 {
                    out.push(cur);
                }
                cur = 0;
            }
        }
        Ok(())
    })?;
    if cur > 0 {
        out.push(cur);
    }
    Ok(out)
}

/// The largest finite |value| per channel by a pass (the default of [`Record::magnitudes`]).
fn counted_magnitudes<R: Record + ?Sized>(record: &R) -> Result<Vec<f64>> {
    let (m, r) = record.channels();
    let mut mags = vec![0.0f64; m + r];
    record.pass(&mut |ev| {
        if let Event::Samples { y, u } = ev {
            let rows = whole_samples(y, u, m, r)?;
            for t in 0..rows {
                let sample = y[t * m..(t + 1) * m].iter().chain(&u[t * r..(t + 1) * r]);
                for (g, v) in mags.iter_mut().zip(sample) {
                    if v.is_finite() {
                        *g = g.max(v.abs());
                    }
                }
            }
        }
        Ok(())
    })?;
    Ok(mags)
}

/// A consumer of a pass, one sample at a time.
pub trait Sink {
    /// One sample: outputs y (m), inputs u (r).
    fn sample(&mut self, y: &[f64], u: &[f64]) -> Result<()>;
    /// The end of the current experiment.
    fn end(&mut self) -> Result<()>;
}

/// The samples in a block of `y` (rows × m) and `u` (rows × r), or a
/// [`IdentError::Dimension`] error when they are not whole samples.
pub(crate) fn whole_samples(y: &[f64], u: &[f64], m: usize, r: usize) -> Result<usize> {
    let rows = y.len().checked_div(m).unwrap_or(0);
    if y.len() != rows * m || u.len() != rows * r {
        return Err(IdentError::Dimension(format!(
            "a block of {} outputs and {} inputs is not whole samples of {m} outputs and {r} inputs",
            y.len(),
            u.len()
        )));
    }
    Ok(rows)
}

/// Feeds every sample of a pass to `sink`, and the end of each experiment; a block that is
/// not whole samples is a [`IdentError::Dimension`] error.
pub fn feed(record: &dyn Record, sink: &mut dyn Sink) -> Result<()> {
    let (m, r) = record.channels();
    record.pass(&mut |ev| match ev {
        Event::Samples { y, u } => {
            let rows = whole_samples(y, u, m, r)?;
            for t in 0..rows {
                sink.sample(&y[t * m..(t + 1) * m], &u[t * r..(t + 1) * r])?;
            }
            Ok(())
        }
        Event::End => sink.end(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    fn exp(n: usize, off: f64) -> IoData {
        IoData::new(
            DMatrix::from_fn(n, 1, |i, _| off + i as f64),
            DMatrix::from_fn(n, 2, |i, j| off + (10 * i + j) as f64),
            1.0,
        )
        .unwrap()
    }

    /// Collects the first input of every sample and checks the output layout.
    struct Inputs(Vec<f64>);
    impl Sink for Inputs {
        fn sample(&mut self, y: &[f64], u: &[f64]) -> Result<()> {
            assert_eq!(y.len(), 2);
            assert_eq!(y[0], u[0] * 10.0 - 9.0 * if u[0] >= 1e5 { 1e5 } else { 0.0 });
            self.0.push(u[0]);
            Ok(())
        }
        fn end(&mut self) -> Result<()> {
            Ok(())
        }
    }

    #[test]
    fn segments_cut_across_experiments_and_blocks() {
        let data = vec![exp(1500, 0.0), exp(700, 1e5)];
        assert_eq!(data.lengths().unwrap(), vec![1500, 700]);
        assert_eq!(counted_lengths(&data).unwrap(), vec![1500, 700]);
        let seg = Segment {
            record: &data,
            from: 1200,
            to: 1800,
        };
        // The lengths derived without a pass are the ones a pass counts.
        assert_eq!(seg.lengths().unwrap(), vec![300, 300]);
        assert_eq!(counted_lengths(&seg).unwrap(), vec![300, 300]);
        let mut us = Inputs(Vec::new());
        feed(&seg, &mut us).unwrap();
        let us = us.0;
        assert_eq!(us.first(), Some(&1200.0));
        assert_eq!(us[299], 1499.0);
        assert_eq!(us[300], 1e5);
        assert_eq!(us.last(), Some(&(1e5 + 299.0)));
        let empty = Segment {
            record: &data,
            from: 5000,
            to: 6000,
        };
        assert!(empty.lengths().unwrap().is_empty());
        assert!(counted_lengths(&empty).unwrap().is_empty());
    }
}
