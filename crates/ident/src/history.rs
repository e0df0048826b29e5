//! The recent past of a multichannel stream, newest first and contiguous per channel, so that
//! lagged products over the last L samples are plain slice operations (no modulo indexing).

const SLACK: usize = 4096;

/// The last `len` samples of `channels` channels.
#[derive(Debug, Clone)]
pub(crate) struct History {
    channels: usize,
    len: usize,
    buf: Vec<f64>,
    idx: usize,
    filled: usize,
}

impl History {
    pub(crate) fn new(channels: usize, len: usize) -> Self {
        History {
            channels,
            len,
            buf: vec![0.0; channels * (len + SLACK)],
            idx: len + SLACK,
            filled: 0,
        }
    }

    /// Numbers stored (independent of how many samples were pushed).
    pub(crate) fn stored_len(&self) -> usize {
        self.buf.len()
    }

    /// Forgets everything (a new experiment).
    pub(crate) fn clear(&mut self) {
        self.idx = self.len + SLACK;
        self.filled = 0;
    }

    /// Adds a sample (one value per channel).
    pub(crate) fn push(&mut self, sample: &[f64]) {
        let hb = self.len + SLACK;
        if self.idx == 0 {
            for c in 0..self.channels {
                self.buf
                    .copy_within(c * hb..c * hb + self.len.saturating_sub(1), c * hb + SLACK + 1);
            }
            self.idx = SLACK + 1;
        }
        self.idx -= 1;
        for (c, v) in sample.iter().enumerate().take(self.channels) {
            self.buf[c * hb + self.idx] = *v;
        }
        self.filled = (self.filled + 1).min(self.len);
    }

    /// Channel `c`, newest first: element τ is the sample τ steps before the newest
    /// (at most `len` of them, fewer at the start).
    pub(crate) fn recent(&self, c: usize) -> &[f64] {
        let start = c * (self.len + SLACK) + self.idx;
        &self.buf[start..start + self.filled]
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn keeps_the_last_samples_newest_first() {
        let mut h = super::History::new(2, 3);
        for t in 0..10_000 {
            h.push(&[t as f64, -(t as f64)]);
            let r = h.recent(0);
            assert_eq!(r.len(), (t + 1).min(3));
            for (tau, v) in r.iter().enumerate() {
                assert_eq!(*v, (t - tau) as f64);
                assert_eq!(h.recent(1)[tau], -v);
            }
        }
    }
}
