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

use crate::protocol::{controller_json, file_text, metrics_body, notice_json, state_json, tagged, ClientMsg};
use crate::recorder::Recorder;
use crate::redesign::RedesignOutcome;
use crate::session::{ActuatorKind, Driver, Notice, Session};
use crate::timing::{plan, round3, LoopStats, DEGRADED_LATE_MS, MAX_CATCH_UP};
use serde_json::{json, Value};
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::mpsc::{Sender, UnboundedSender};

/// What the server's connection task passes to the loop.
#[derive(Debug)]
pub enum Command {
    Client(ClientMsg),
    /// The page went away or the server is shutting down.
    Close,
}

/// Channels and files of a loop.
pub struct LoopIo {
    pub commands: Receiver<Command>,
    /// Sample rows for the page (bounded: dropped and counted when the page lags).
    pub samples: Sender<Value>,
    /// Everything else for the page (never dropped).
    pub events: UnboundedSender<Value>,
    pub recorder: Recorder,
    pub metrics_path: PathBuf,
    pub stats: Arc<Mutex<LoopStats>>,
    /// Session id and CSV URL, for the metrics file.
    pub id: String,
}

/// Runs the loop until [`Command::Close`] or until the command channel closes. Returns the
/// session (for tests and for the final metrics).
pub fn run_loop(mut session: Session, mut io: LoopIo) -> Session {
    let h = Duration::from_secs_f64(session.config().h);
    let ev = io.events.clone();
    let send = |v: Value| {
        let _ = ev.send(v);
    };
    send(controller_json(session.controller().map(|c| c.as_ref())));
    send(state_json(&session));
    let mut next = Instant::now() + h;
    let mut pending: Option<Receiver<RedesignOutcome>> = None;
    let mut last_state = Instant::now();
    let mut last_metrics = Instant::now();
    let mut rows: Vec<Value> = Vec::with_capacity(MAX_CATCH_UP + 1);
    let mut io_failed = false;
    let stats = io.stats.clone();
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
        loop {
            match io.commands.try_recv() {
                Ok(Command::Close) | Err(TryRecvError::Disconnected) => break 'outer,
                Ok(Command::Client(m)) => {
                    changed |= handle(&mut session, m, &mut pending, &send);
                }
                Err(TryRecvError::Empty) => break,
            }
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
        for _ in 0..p.steps {
            let Some(s) = session.step() else { break };
            st.samples += 1;
            if !io_failed {
                if let Err(e) = io.recorder.write(&s, sim, force, late_ms) {
                    io_failed = true;
                    send(notice_json(
                        "error",
                        &format!("cannot write the session file {}: {e}", io.recorder.path().display()),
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
        if changed || last_metrics.elapsed() >= Duration::from_secs(2) {
            let m = metrics_body(&session, &io.id, io.recorder.path(), io.recorder.rows(), &st);
            drop(st);
            let path = io.metrics_path.clone();
            io.recorder.write_metrics(&path, file_text(&m));
            send(tagged("metrics", m));
            last_metrics = Instant::now();
        }
    }
    let st = io.stats.lock().map(|s| s.clone()).unwrap_or_default();
    let last = file_text(&metrics_body(
        &session,
        &io.id,
        io.recorder.path(),
        io.recorder.rows(),
        &st,
    ));
    let path = io.metrics_path.clone();
    let _ = io.recorder.finish(Some((&path, last)));
    session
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
