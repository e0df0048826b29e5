//! A small pool of accumulating threads: jobs go round-robin to the workers, each folds its
//! jobs into a state of its own, and [`Pool::take`] hands back every worker's state, in worker
//! order, and starts them anew. The results depend only on the number of workers, never on
//! timing. Used by the square-root accumulator ([`crate::cov`], partial triangular factors)
//! and the Gram route ([`crate::gram`], partial lagged sums).

use crate::error::{IdentError, Result};
use std::sync::mpsc::{channel, sync_channel, Receiver, SyncSender};
use std::thread::JoinHandle;

enum Msg<J> {
    Job(J),
    Take,
}

struct Worker<J, S> {
    jobs: Option<SyncSender<Msg<J>>>,
    states: Receiver<S>,
    handle: Option<JoinHandle<()>>,
}

/// Workers folding jobs `J` into states `S`; `what` names them in errors.
pub(crate) struct Pool<J, S> {
    workers: Vec<Worker<J, S>>,
    next: usize,
    what: &'static str,
}

impl<J: Send + 'static, S: Send + 'static> Pool<J, S> {
    /// `threads` workers (at least one), each starting from `fresh()` and adding a job to its
    /// state with `fold`.
    pub(crate) fn new<F, G>(threads: usize, what: &'static str, fresh: F, fold: G) -> Self
    where
        F: Fn() -> S + Clone + Send + 'static,
        G: Fn(&mut S, J) + Clone + Send + 'static,
    {
        let workers = (0..threads.max(1))
            .map(|_| {
                let (jobs, rx) = sync_channel::<Msg<J>>(2);
                let (tx, states) = channel();
                let (fresh, fold) = (fresh.clone(), fold.clone());
                let handle = std::thread::spawn(move || {
                    let mut state = fresh();
                    for msg in rx {
                        match msg {
                            Msg::Job(job) => fold(&mut state, job),
                            Msg::Take => {
                                if tx.send(std::mem::replace(&mut state, fresh())).is_err() {
                                    return;
                                }
                            }
                        }
                    }
                });
                Worker {
                    jobs: Some(jobs),
                    states,
                    handle: Some(handle),
                }
            })
            .collect();
        Pool { workers, next: 0, what }
    }

    fn stopped(&self) -> IdentError {
        IdentError::Internal(format!("a {} thread stopped", self.what))
    }

    /// Gives `job` to the next worker in turn.
    pub(crate) fn send(&mut self, job: J) -> Result<()> {
        let w = &self.workers[self.next];
        self.next = (self.next + 1) % self.workers.len();
        match w.jobs.as_ref().map(|j| j.send(Msg::Job(job))) {
            Some(Ok(())) => Ok(()),
            _ => Err(self.stopped()),
        }
    }

    /// Every worker's state (worker order) since the last call; the workers start anew, and the
    /// next job goes to the first.
    pub(crate) fn take(&mut self) -> Result<Vec<S>> {
        for w in &self.workers {
            if !matches!(w.jobs.as_ref().map(|j| j.send(Msg::Take)), Some(Ok(()))) {
                return Err(self.stopped());
            }
        }
        let mut out = Vec::with_capacity(self.workers.len());
        for w in &self.workers {
            out.push(w.states.recv().map_err(|_| self.stopped())?);
        }
        self.next = 0;
        Ok(out)
    }

    pub(crate) fn threads(&self) -> usize {
        self.workers.len()
    }
}

impl<J, S> Drop for Pool<J, S> {
    fn drop(&mut self) {
        for w in &mut self.workers {
            w.jobs = None;
        }
        for w in &mut self.workers {
            if let Some(h) = w.handle.take() {
                let _ = h.join();
            }
        }
    }
}
