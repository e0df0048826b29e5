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

use crate::protocol::{controller_json, ClientMsg};
use crate::recorder::Recorder;
use crate::redesign::RedesignOutcome;
use crate::session::{ActuatorKind, Driver, Notice, Session};
use serde_json::{json, Value};
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::mpsc::{Sender, UnboundedSender};

/// Missed samples stepped back to back before the loop gives up and drops them.
pub const MAX_CATCH_UP: usize = 5;

/// Bins of the lateness histogram (0.05 ms each, up to 50 ms; later ticks fall in the last).
const BINS: usize = 1000;
const BIN_MS: f64 = 0.05;

/// Timing statistics of a loop.
#[derive(Debug, Clone)]
pub struct LoopStats {
    /// Ticks measured.
    pub ticks: u64,
    /// Samples stepped.
    pub samples: u64,
    hist: Vec<u64>,
    pub max_late_ms: f64,
    sum_late_ms: f64,
    /// Ticks more than 2 ms late.
    pub late_2ms: u64,
    /// Samples stepped late, back to back, to catch up.
    pub caught_up: u64,
    /// Samples dropped because the loop was more than [`MAX_CATCH_UP`] periods behind.
    pub lost: u64,
    /// Longest compute time of a tick (µs).
    pub max_work_us: f64,
    sum_work_us: f64,
    /// Display messages dropped because the page did not keep up (the CSV has every sample).
    pub dropped_frames: u64,
}

impl Default for LoopStats {
    fn default() -> Self {
        LoopStats {
            ticks: 0,
            samples: 0,
            hist: vec![0; BINS],
            max_late_ms: 0.0,
            sum_late_ms: 0.0,
            late_2ms: 0,
            caught_up: 0,
            lost: 0,
            max_work_us: 0.0,
            sum_work_us: 0.0,
            dropped_frames: 0,
        }
    }
}

impl LoopStats {
    /// Records a tick that woke `late_ms` after its deadline.
    pub fn record(&mut self, late_ms: f64) {
        self.ticks += 1;
        let late_ms = late_ms.max(0.0);
        self.hist[((late_ms / BIN_MS) as usize).min(BINS - 1)] += 1;
        self.max_late_ms = self.max_late_ms.max(late_ms);
        self.sum_late_ms += late_ms;
        if late_ms > 2.0 {
            self.late_2ms += 1;
        }
    }

    fn work(&mut self, us: f64) {
        self.max_work_us = self.max_work_us.max(us);
        self.sum_work_us += us;
    }

    /// Lateness quantile (ms), to the histogram's resolution (upper bin edge).
    pub fn quantile_ms(&self, q: f64) -> f64 {
        if self.ticks == 0 {
            return 0.0;
        }
        let target = (q * self.ticks as f64).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (i, &c) in self.hist.iter().enumerate() {
            acc += c;
            if acc >= target {
                return ((i + 1) as f64 * BIN_MS).min(self.max_late_ms.max(BIN_MS));
            }
        }
        self.max_late_ms
    }

    pub fn mean_late_ms(&self) -> f64 {
        self.sum_late_ms / self.ticks.max(1) as f64
    }

    /// Adds another loop's statistics (for the server-wide figures).
    pub fn merge(&mut self, o: &LoopStats) {
        self.ticks += o.ticks;
        self.samples += o.samples;
        for (a, b) in self.hist.iter_mut().zip(&o.hist) {
            *a += b;
        }
        self.max_late_ms = self.max_late_ms.max(o.max_late_ms);
        self.sum_late_ms += o.sum_late_ms;
        self.late_2ms += o.late_2ms;
        self.caught_up += o.caught_up;
        self.lost += o.lost;
        self.max_work_us = self.max_work_us.max(o.max_work_us);
        self.sum_work_us += o.sum_work_us;
        self.dropped_frames += o.dropped_frames;
    }

    pub fn to_json(&self) -> Value {
        json!({
            "ticks": self.ticks,
            "samples": self.samples,
            "late_p50_ms": round3(self.quantile_ms(0.5)),
            "late_p99_ms": round3(self.quantile_ms(0.99)),
            "late_p999_ms": round3(self.quantile_ms(0.999)),
            "late_mean_ms": round3(self.mean_late_ms()),
            "late_max_ms": round3(self.max_late_ms),
            "late_over_2ms": self.late_2ms,
            "caught_up": self.caught_up,
            "lost": self.lost,
            "work_mean_us": round3(self.sum_work_us / self.ticks.max(1) as f64),
            "work_max_us": round3(self.max_work_us),
            "dropped_frames": self.dropped_frames,
        })
    }
}

fn round3(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}

/// A tick later than this (ms), or any missed sample, marks the loop degraded on the page.
pub const DEGRADED_LATE_MS: f64 = 5.0;

/// What a tick does when it wakes `late` after its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickPlan {
    /// Samples to step now.
    pub steps: usize,
    /// Of those, the missed ones stepped back to back.
    pub caught_up: usize,
    /// Missed samples dropped (the clock is rebased to now).
    pub lost: usize,
}

/// The catch-up policy: up to [`MAX_CATCH_UP`] missed periods are stepped at once, keeping
/// simulated time equal to wall-clock time; beyond that they are dropped and counted.
pub fn plan(late: Duration, h: Duration) -> TickPlan {
    let behind = (late.as_secs_f64() / h.as_secs_f64()) as usize;
    if behind > MAX_CATCH_UP {
        TickPlan {
            steps: 1,
            caught_up: 0,
            lost: behind,
        }
    } else {
        TickPlan {
            steps: 1 + behind,
            caught_up: behind,
            lost: 0,
        }
    }
}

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

fn state_json(s: &Session) -> Value {
    json!({
        "type": "state",
        "t": s.time(),
        "trial": s.trial(),
        "driver": s.driver(),
        "actuator": s.actuator(),
        "support": s.support_requested(),
        "recording": s.recording(),
        "recorded_s": s.recorded_s(),
        "min_record_s": s.config().redesign.min_record_s,
        "redesign_running": s.redesign_running(),
        "fallen": s.fallen(),
        "waiting": s.waiting(),
        "alpha": s.alpha(),
        "alpha_hidden": s.alpha_hidden(),
        "controller": s.controller().map(|c| c.id).unwrap_or(0),
    })
}

fn metrics_json(s: &Session, io: &LoopIo, stats: &LoopStats) -> Value {
    let controllers: Vec<Value> = s
        .controllers()
        .iter()
        .map(|c| {
            let mut v = controller_json(Some(c));
            v.as_object_mut().map(|o| o.remove("type"));
            v
        })
        .collect();
    json!({
        "type": "metrics",
        "session": io.id,
        "csv": io.recorder.path().display().to_string(),
        "duration_s": s.time(),
        "rows": io.recorder.rows(),
        "conditions": s.metrics().summary(),
        "segments": s.metrics().segment_summaries(),
        "controllers": controllers,
        "loop": stats.to_json(),
        "units": {
            "v": if s.actuator() == ActuatorKind::Servo { "m" } else { "N" },
            "theta": "rad"
        },
    })
}

fn notice_json(level: &str, text: &str) -> Value {
    json!({"type": "notice", "level": level, "text": text})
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
                    let _ = session.apply_redesign(RedesignOutcome::Refused("identification thread failed".into()));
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
            let m = metrics_json(&session, &io, &st);
            drop(st);
            let path = io.metrics_path.clone();
            io.recorder.write_metrics(&path, pretty(&m));
            send(m);
            last_metrics = Instant::now();
        }
    }
    let st = io.stats.lock().map(|s| s.clone()).unwrap_or_default();
    let last = pretty(&metrics_json(&session, &io, &st));
    let path = io.metrics_path.clone();
    let _ = io.recorder.finish(Some((&path, last)));
    session
}

fn pretty(v: &Value) -> String {
    let mut v = v.clone();
    v.as_object_mut().map(|o| o.remove("type"));
    serde_json::to_string_pretty(&v).unwrap_or_default() + "\n"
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
                        let _ = s.apply_redesign(RedesignOutcome::Refused(String::new()));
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
    fn late_ticks_catch_up_then_drop_and_the_histogram_quantiles_bound_the_data() {
        let h = Duration::from_millis(20);
        assert_eq!(
            plan(Duration::from_micros(300), h),
            TickPlan {
                steps: 1,
                caught_up: 0,
                lost: 0
            }
        );
        assert_eq!(
            plan(Duration::from_millis(45), h),
            TickPlan {
                steps: 3,
                caught_up: 2,
                lost: 0
            }
        );
        assert_eq!(plan(Duration::from_millis(20 * MAX_CATCH_UP as u64 + 5), h).lost, 0);
        assert_eq!(
            plan(Duration::from_millis(250), h),
            TickPlan {
                steps: 1,
                caught_up: 0,
                lost: 12
            }
        );
        let mut st = LoopStats::default();
        for k in 0..1000 {
            st.record(if k % 100 == 0 { 7.3 } else { 0.12 });
        }
        assert!(st.quantile_ms(0.5) >= 0.12 && st.quantile_ms(0.5) <= 0.15 + 1e-9);
        assert!(st.quantile_ms(0.999) >= 7.3 && st.quantile_ms(0.999) <= 7.35 + 1e-9);
        assert_eq!(st.late_2ms, 10);
        assert!((st.max_late_ms - 7.3).abs() < 1e-12);
    }
}
