//! The real-time loop of a session: its own OS thread, woken every h = 20 ms on absolute
//! deadlines (no drift), so the simulation keeps its period whatever the async runtime is doing.
//!
//! Per tick: sleep to the deadline, measure the lateness, apply the page's commands, step the
//! session, append the sample to the CSV (flushed) and only then send it to the page. When the
//! thread wakes more than a period late it steps the missed samples back to back (up to
//! [`MAX_CATCH_UP`]); beyond that it drops them, counts them as lost and rebases the clock. Both
//! show on the page (the `stats` message and the status line turn red) and in the CSV
//! (`late_ms`): the loop degrades visibly, never silently. Identification runs on a separate
//! thread and never blocks a tick.
//!
//! Nothing a page sends can make its loop late: commands wait in an [`Inbox`] (the latest
//! mouse position, and a short queue of the rest), of which a tick applies a bounded number;
//! everything the loop sends goes through bounded channels it never waits on. The session
//! files are created when the session starts recording or balancing (its first sample), so a
//! page that connects and goes leaves nothing behind.

use crate::protocol::{controller_json, file_text, metrics_body, notice_json, state_json, tagged, ClientMsg};
use crate::recorder::Recorder;
use crate::redesign::RedesignOutcome;
use crate::session::{ActuatorKind, Driver, Notice, Session};
use crate::timing::{plan, round3, LoopStats, DEGRADED_LATE_MS, MAX_CATCH_UP};
use serde_json::{json, Value};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::mpsc::Sender;

/// Most page commands other than mouse moves waiting for the loop; more are dropped
/// ([`Queued::Full`]).
pub const MAX_QUEUED_COMMANDS: usize = 32;

/// Most queued commands a tick applies; the rest wait for the next tick.
pub const MAX_COMMANDS_PER_TICK: usize = 4;

/// Messages for the page waiting to be sent, besides samples; when the page stops reading,
/// further ones are dropped and counted until the server gives up on it.
pub const EVENTS_CAPACITY: usize = 256;

/// What became of a command given to [`Inbox::push`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Queued {
    /// Waiting for the loop.
    Queued,
    /// A mouse position that replaced one the loop had not read yet.
    Coalesced,
    /// The queue was full: dropped.
    Full,
}

#[derive(Debug, Default)]
struct InboxState {
    mouse: Option<f64>,
    queue: VecDeque<ClientMsg>,
    closed: bool,
}

/// The page's commands on their way to the loop: only the latest mouse position is kept, and
/// at most [`MAX_QUEUED_COMMANDS`] others. The connection task pushes, the loop takes once a
/// tick; neither waits for the other longer than a few copies.
#[derive(Debug, Default)]
pub struct Inbox {
    state: Mutex<InboxState>,
}

impl Inbox {
    fn lock(&self) -> std::sync::MutexGuard<'_, InboxState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Hands a command to the loop.
    pub fn push(&self, m: ClientMsg) -> Queued {
        let mut st = self.lock();
        match m {
            ClientMsg::Mouse { x } => match st.mouse.replace(x) {
                Some(_) => Queued::Coalesced,
                None => Queued::Queued,
            },
            m if st.queue.len() < MAX_QUEUED_COMMANDS => {
                st.queue.push_back(m);
                Queued::Queued
            }
            _ => Queued::Full,
        }
    }

    /// Ends the loop (the page went away or the server is shutting down).
    pub fn close(&self) {
        self.lock().closed = true;
    }

    /// Moves up to [`MAX_COMMANDS_PER_TICK`] queued commands to `batch`; returns the latest
    /// mouse position, or `Err` once closed.
    fn take(&self, batch: &mut Vec<ClientMsg>) -> Result<Option<f64>, ()> {
        let mut st = self.lock();
        if st.closed {
            return Err(());
        }
        let n = st.queue.len().min(MAX_COMMANDS_PER_TICK);
        batch.extend(st.queue.drain(..n));
        Ok(st.mouse.take())
    }
}

/// Channels and files of a loop.
pub struct LoopIo {
    pub commands: Arc<Inbox>,
    /// Sample rows for the page (bounded: dropped and counted when the page lags).
    pub samples: Sender<Value>,
    /// Everything else for the page (bounded by [`EVENTS_CAPACITY`]: dropped and counted only
    /// when the page has stopped reading).
    pub events: Sender<Value>,
    /// Folder of the session files, created with them.
    pub sessions_dir: PathBuf,
    pub stats: Arc<Mutex<LoopStats>>,
    /// Session id, for the file names and the metrics file.
    pub id: String,
}

/// Runs the loop until its inbox is closed ([`Inbox::close`]). Returns the session (for tests
/// and for the final metrics).
pub fn run_loop(mut session: Session, io: LoopIo) -> Session {
    let h = Duration::from_secs_f64(session.config().h);
    let stats = io.stats.clone();
    let ev = io.events.clone();
    // Counted apart: `send` is called with the stats locked.
    let dropped_events = std::cell::Cell::new(0u64);
    let send = |v: Value| {
        if ev.try_send(v).is_err() {
            dropped_events.set(dropped_events.get() + 1);
        }
    };
    let csv_path = io.sessions_dir.join(format!("{}.csv", io.id));
    let metrics_path = io.sessions_dir.join(format!("{}-metrics.json", io.id));
    let mut recorder: Option<Recorder> = None;
    send(controller_json(session.controller().map(|c| c.as_ref())));
    send(state_json(&session));
    let mut next = Instant::now() + h;
    let mut pending: Option<Receiver<RedesignOutcome>> = None;
    let mut last_state = Instant::now();
    let mut last_metrics = Instant::now();
    let mut rows: Vec<Value> = Vec::with_capacity(MAX_CATCH_UP + 1);
    let mut batch: Vec<ClientMsg> = Vec::with_capacity(MAX_COMMANDS_PER_TICK);
    let mut io_failed = false;
    // A change not yet in the metrics (rewritten at most every METRICS_MIN_INTERVAL).
    let mut metrics_due = false;
    // Worst lateness and missed samples since the last `stats` message.
    let (mut win_late, mut win_behind) = (0.0f64, 0usize);
    'outer: loop {
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
        let woke = Instant::now();
        let late = woke.saturating_duration_since(next);
        let late_ms = late.as_secs_f64() * 1e3;
        let p = plan(late, h);
        let work_start = Instant::now();
        let mut changed = false;
        let Ok(mouse) = io.commands.take(&mut batch) else {
            break 'outer;
        };
        for m in batch.drain(..) {
            changed |= handle(&mut session, m, &mut pending, &send);
        }
        // The latest position, after the commands: where the mouse is now.
        if let Some(x) = mouse {
            changed |= handle(&mut session, ClientMsg::Mouse { x }, &mut pending, &send);
        }
        if let Some(rx) = &pending {
            match rx.try_recv() {
                Ok(outcome) => {
                    pending = None;
                    match session.apply_redesign(outcome) {
                        Ok(info) => {
                            send(notice_json(
                                "info",
                                &format!("controller #{} applied: {}", info.id, info.label),
                            ));
                            send(controller_json(Some(&info)));
                        }
                        Err(why) => send(notice_json("warn", &why)),
                    }
                    changed = true;
                }
                Err(TryRecvError::Disconnected) => {
                    pending = None;
                    session.abandon_redesign();
                    send(notice_json(
                        "error",
                        "the identification thread failed; nothing applied",
                    ));
                    changed = true;
                }
                Err(TryRecvError::Empty) => {}
            }
        }
        win_late = win_late.max(late_ms);
        win_behind += p.caught_up + p.lost;
        let mut st = stats.lock().unwrap_or_else(|e| e.into_inner());
        st.record(late_ms);
        st.lost += p.lost as u64;
        st.caught_up += p.caught_up as u64;
        if p.lost > 0 {
            next = woke + h;
        } else {
            next += h * p.steps as u32;
        }
        rows.clear();
        let (sim, force) = (
            session.driver() == Driver::Simulated,
            session.actuator() == ActuatorKind::Force,
        );
        if session.recording() && recorder.is_none() && !io_failed {
            recorder = open_files(&io, &mut io_failed, &send);
        }
        for _ in 0..p.steps {
            let Some(s) = session.step() else { break };
            st.samples += 1;
            if recorder.is_none() && !io_failed {
                recorder = open_files(&io, &mut io_failed, &send);
            }
            if let Some(r) = recorder.as_mut().filter(|_| !io_failed) {
                if let Err(e) = r.write(&s, sim, force, late_ms) {
                    io_failed = true;
                    send(notice_json(
                        "error",
                        &format!("cannot write the session file {}: {e}", r.path().display()),
                    ));
                }
            }
            let flags = (s.support as u8) | (s.recording as u8) << 1 | (s.fell as u8) << 2;
            rows.push(json!([
                s.t,
                s.theta - s.alpha,
                s.v,
                s.u,
                s.x,
                s.theta,
                s.alpha,
                s.gain,
                flags
            ]));
            if s.fell {
                changed = true;
            }
        }
        if !rows.is_empty() {
            let msg = json!({"type": "samples", "rows": std::mem::take(&mut rows)});
            if io.samples.try_send(msg).is_err() {
                st.dropped_frames += 1;
            }
        }
        for n in session.take_notices() {
            changed = true;
            match n {
                Notice::Info(t) => send(notice_json("info", &t)),
                Notice::Warn(t) => send(notice_json("warn", &t)),
            }
        }
        st.work(work_start.elapsed().as_secs_f64() * 1e6);
        st.dropped_events = dropped_events.get();
        if changed || last_state.elapsed() >= Duration::from_millis(500) {
            send(state_json(&session));
            let mut sj = st.to_json();
            if let Some(o) = sj.as_object_mut() {
                o.insert("type".into(), "stats".into());
                o.insert(
                    "degraded".into(),
                    (win_late > DEGRADED_LATE_MS || win_behind > 0).into(),
                );
                o.insert("window_late_max_ms".into(), round3(win_late).into());
                o.insert("window_missed".into(), win_behind.into());
            }
            (win_late, win_behind) = (0.0, 0);
            send(sj);
            last_state = Instant::now();
        }
        metrics_due |= changed;
        let since = last_metrics.elapsed();
        if metrics_due && since >= METRICS_MIN_INTERVAL || since >= Duration::from_secs(2) {
            let rows_written = recorder.as_ref().map_or(0, Recorder::rows);
            let m = metrics_body(&session, &io.id, &csv_path, rows_written, &st);
            drop(st);
            if let Some(r) = recorder.as_mut() {
                r.write_metrics(&metrics_path, file_text(&m));
            }
            send(tagged("metrics", m));
            last_metrics = Instant::now();
            metrics_due = false;
        }
    }
    if let Some(mut r) = recorder {
        let st = io.stats.lock().map(|s| s.clone()).unwrap_or_default();
        let last = file_text(&metrics_body(&session, &io.id, &csv_path, r.rows(), &st));
        let _ = r.finish(Some((&metrics_path, last)));
    }
    session
}

/// Shortest time between two metrics updates (a burst of changes makes one update).
const METRICS_MIN_INTERVAL: Duration = Duration::from_millis(100);

/// Creates the session files; on failure tells the page once (the session goes on unrecorded).
fn open_files(io: &LoopIo, failed: &mut bool, send: &dyn Fn(Value)) -> Option<Recorder> {
    match Recorder::create(&io.sessions_dir, &io.id) {
        Ok(r) => Some(r),
        Err(e) => {
            *failed = true;
            let path = io.sessions_dir.join(format!("{}.csv", io.id));
            send(notice_json(
                "error",
                &format!(
                    "cannot create the session file {}: {e}; this session is not recorded",
                    path.display()
                ),
            ));
            None
        }
    }
}

/// Applies a page command; returns whether the state changed.
fn handle(
    s: &mut Session,
    m: ClientMsg,
    pending: &mut Option<Receiver<RedesignOutcome>>,
    send: &dyn Fn(Value),
) -> bool {
    let refuse = |why: String| send(notice_json("warn", &why));
    match m {
        ClientMsg::Mouse { x } => {
            let was = s.waiting();
            s.set_mouse(x);
            return was != s.waiting();
        }
        ClientMsg::Support { on } => {
            if let Err(why) = s.set_support(on) {
                refuse(why);
            }
        }
        ClientMsg::Record { on } => s.set_recording(on),
        ClientMsg::Reset {} => s.reset(),
        ClientMsg::Driver { value } => {
            s.set_driver(value);
            send(controller_json(s.controller().map(|c| c.as_ref())));
        }
        ClientMsg::Actuator { value } => {
            match s.set_actuator(value) {
                Ok(()) => {}
                Err(why) => refuse(why),
            }
            send(controller_json(s.controller().map(|c| c.as_ref())));
        }
        ClientMsg::Alpha { value } => {
            if let Err(why) = s.set_alpha(value) {
                refuse(why);
            }
        }
        ClientMsg::Redesign {} => match s.redesign_job() {
            Ok(job) => {
                let (tx, rx) = std::sync::mpsc::channel();
                let secs = job.seconds();
                let spawned = std::thread::Builder::new()
                    .name("washout-redesign".into())
                    .spawn(move || {
                        let _ = tx.send(job.run());
                    });
                match spawned {
                    Ok(_) => {
                        *pending = Some(rx);
                        send(notice_json(
                            "info",
                            &format!("identifying from {secs:.1} s of recorded data (SSARX) and redesigning…"),
                        ));
                    }
                    Err(e) => {
                        s.abandon_redesign();
                        refuse(format!("cannot start the identification: {e}"));
                    }
                }
            }
            Err(why) => refuse(format!("identify and redesign refused: {why}")),
        },
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_inbox_keeps_the_latest_mouse_bounds_the_rest_and_hands_out_a_few_a_tick() {
        let inbox = Inbox::default();
        assert_eq!(inbox.push(ClientMsg::Mouse { x: 0.1 }), Queued::Queued);
        assert_eq!(inbox.push(ClientMsg::Mouse { x: 0.2 }), Queued::Coalesced);
        for _ in 0..MAX_QUEUED_COMMANDS {
            assert_eq!(inbox.push(ClientMsg::Reset {}), Queued::Queued);
        }
        assert_eq!(inbox.push(ClientMsg::Redesign {}), Queued::Full);
        assert_eq!(
            inbox.push(ClientMsg::Mouse { x: 0.3 }),
            Queued::Coalesced,
            "mouse moves are never refused"
        );
        let mut batch = Vec::new();
        assert_eq!(inbox.take(&mut batch), Ok(Some(0.3)));
        assert_eq!(batch.len(), MAX_COMMANDS_PER_TICK);
        batch.clear();
        assert_eq!(inbox.take(&mut batch), Ok(None), "a position is handed out once");
        assert_eq!(inbox.push(ClientMsg::Redesign {}), Queued::Queued, "room again");
        inbox.close();
        assert_eq!(inbox.take(&mut batch), Err(()));
    }
}
