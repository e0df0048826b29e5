//! One console session, sample by sample, free of clocks and sockets: the plant of docs/plant.md
//! driven by the person's mouse (or the reference operator of §5), the washout support with its
//! bumpless fade and supervisor, the recording for identification and the per-segment metrics.
//!
//! [`Session::step`] advances one sampling interval h (20 ms) and returns the sample; the
//! real-time thread of [`crate::realtime`] calls it on the clock, tests call it in a loop.
//! Identification and redesign (Section IV.B) run off the real-time path: [`Session::redesign_job`]
//! hands out a [`RedesignJob`] to be run on another thread, and [`Session::apply_redesign`]
//! swaps its result in with a cross-fade.

use crate::metrics::{Condition, SessionMetrics};
use crate::redesign::{ControllerInfo, RedesignJob, RedesignOutcome};
use crate::supervisor::{PerformanceSupervisor, PERF_WINDOW_S};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use washout_core::runtime::ControllerRuntime;
use washout_sim::operator::{Operator, OperatorParams};
use washout_sim::plant::{Actuator, InclinedPendulum, State};
use washout_sim::sampled::{Supervisor, ThetaMean};

/// How the cart is driven from the page.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActuatorKind {
    /// The mouse position is the cart's position command (position servo, docs/plant.md).
    Servo,
    /// The mouse position is a force along the rail (the paper's experiment).
    Force,
}

/// Who operates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Driver {
    /// The person at the mouse.
    Human,
    /// The reference simulated operator of docs/operator.md (force actuator; the mouse is ignored).
    Simulated,
}

/// Position-servo bandwidth ω_s (rad/s) and damping ζ_s: the cart follows the mouse within
/// about 0.1 s, fast against the pendulum's 0.24 s time constant.
pub const SERVO: (f64, f64) = (20.0, 0.7);

/// How close (m, horizontally) the mouse must come to the cart to start a person's trial.
pub const PICK_UP: f64 = 0.05;

/// Settings of a session.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionConfig {
    /// Sampling time (s).
    pub h: f64,
    /// RK4 sub-steps per sample.
    pub substeps: usize,
    pub actuator: ActuatorKind,
    pub driver: Driver,
    /// Initial rail angle α (rad).
    pub alpha: f64,
    /// Seed of every random stream of the session (operator, excitation, random incline).
    pub seed: u64,
    /// White excitation added to u while recording, force actuator (N).
    pub excitation_force: f64,
    /// The same for the position servo (m).
    pub excitation_servo: f64,
    /// Force per metre of mouse travel with the force actuator (N/m).
    pub mouse_force_gain: f64,
    /// Fade time of the support (s).
    pub fade_s: f64,
    /// The pendulum has fallen when |θ − α| exceeds this (rad).
    pub fall_angle: f64,
    pub supervisor: Supervisor,
    /// Longest kept recording (s); older samples are dropped from the front.
    pub max_record_s: f64,
    /// Settings of identification and redesign.
    pub redesign: crate::redesign::RedesignConfig,
    /// Range of the random incline (rad).
    pub random_alpha: (f64, f64),
}

impl Default for SessionConfig {
    fn default() -> Self {
        SessionConfig {
            h: 0.02,
            substeps: 10,
            actuator: ActuatorKind::Servo,
            driver: Driver::Human,
            alpha: 0.18,
            seed: 0,
            excitation_force: 0.05,
            excitation_servo: 0.001,
            mouse_force_gain: 2.0,
            fade_s: 1.0,
            fall_angle: 0.6,
            supervisor: Supervisor::default(),
            max_record_s: 600.0,
            redesign: Default::default(),
            random_alpha: (0.05, 0.3),
        }
    }
}

/// One sample as shown on the page and written to the CSV.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Time since the session started (s).
    pub t: f64,
    /// Trial number (a reset or a change of incline, actuator or driver starts a new one).
    pub trial: u32,
    /// Mouse position (m from the rail centre, horizontal), as last received.
    pub mouse: f64,
    /// Operator command v: cart position command (m, servo) or force (N).
    pub v: f64,
    /// Support input u sent to the cart, including the excitation.
    pub u: f64,
    /// The excitation part of u.
    pub excitation: f64,
    pub theta: f64,
    pub x: f64,
    pub alpha: f64,
    /// Support requested on.
    pub support: bool,
    /// Output gain of the support (0 off … 1 on; in between while fading).
    pub gain: f64,
    pub recording: bool,
    /// Id of the active controller (0 = none).
    pub controller: u32,
    /// The pendulum fell (or the cart hit the end of the rail) during this sample.
    pub fell: bool,
}

/// What the session tells the page besides samples.
#[derive(Debug, Clone, PartialEq)]
pub enum Notice {
    Info(String),
    Warn(String),
}

struct Active {
    info: Arc<ControllerInfo>,
    rt: ControllerRuntime,
}

/// A running console session.
pub struct Session {
    cfg: SessionConfig,
    plant: InclinedPendulum,
    s: State,
    f_applied: f64,
    k: u64,
    trial: u32,
    actuator: ActuatorKind,
    driver: Driver,
    alpha: f64,
    alpha_hidden: bool,
    operator: Option<Operator>,
    mouse: f64,
    waiting: bool,
    fallen: Option<String>,
    support: bool,
    controllers: Vec<Arc<ControllerInfo>>,
    active: Option<Active>,
    retiring: Option<ControllerRuntime>,
    recording: bool,
    record: Vec<(u32, Vec<(f64, f64)>)>,
    record_len: usize,
    redesign_running: bool,
    exc_rng: ChaCha8Rng,
    alpha_rng: ChaCha8Rng,
    metrics: SessionMetrics,
    notices: Vec<Notice>,
    perf: PerformanceSupervisor,
    /// The running mean θ̄ the supervisors judge θ against (α is unknown to the system).
    theta_mean: ThetaMean,
    /// The last measured cart position (for the supervisor's look-ahead).
    x_prev: Option<f64>,
}

impl Session {
    /// A session with the given controllers available (each tagged with its actuator; the
    /// last one given for the session's actuator is active). They are numbered 1, 2, … in order.
    pub fn new(cfg: SessionConfig, controllers: Vec<Arc<ControllerInfo>>) -> Session {
        // Number the given controllers 1, 2, … in the order given.
        let controllers = controllers
            .into_iter()
            .enumerate()
            .map(|(i, c)| {
                let mut c = (*c).clone();
                c.id = i as u32 + 1;
                Arc::new(c)
            })
            .collect();
        let mut s = Session {
            plant: InclinedPendulum::default(),
            s: [0.0; 4],
            f_applied: 0.0,
            k: 0,
            trial: 0,
            actuator: cfg.actuator,
            driver: cfg.driver,
            alpha: cfg.alpha,
            alpha_hidden: false,
            operator: None,
            mouse: 0.0,
            waiting: false,
            fallen: None,
            support: false,
            controllers,
            active: None,
            retiring: None,
            recording: false,
            record: Vec::new(),
            record_len: 0,
            redesign_running: false,
            exc_rng: ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_mul(31).wrapping_add(7)),
            alpha_rng: ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_mul(31).wrapping_add(11)),
            metrics: SessionMetrics::new(2.0, cfg.h),
            notices: Vec::new(),
            perf: PerformanceSupervisor::new(cfg.h),
            theta_mean: ThetaMean::new(cfg.h, cfg.supervisor.mean_time_constant),
            x_prev: None,
            cfg,
        };
        if s.driver == Driver::Simulated {
            s.actuator = ActuatorKind::Force;
        }
        s.new_trial();
        s
    }

    pub fn config(&self) -> &SessionConfig {
        &self.cfg
    }
    pub fn actuator(&self) -> ActuatorKind {
        self.actuator
    }
    pub fn driver(&self) -> Driver {
        self.driver
    }
    pub fn trial(&self) -> u32 {
        self.trial
    }
    /// The rail angle, for drawing (the page does not print it when it was drawn at random).
    pub fn alpha(&self) -> f64 {
        self.alpha
    }
    pub fn alpha_hidden(&self) -> bool {
        self.alpha_hidden
    }
    /// Is the trial waiting for the person to bring the mouse to the cart? (A person's trial
    /// starts when the mouse is within [`PICK_UP`] of the cart, so it neither falls before they
    /// are ready nor jerks toward a far-away mouse.)
    pub fn waiting(&self) -> bool {
        self.waiting
    }
    /// Why the current trial ended, if it did.
    pub fn fallen(&self) -> Option<&str> {
        self.fallen.as_deref()
    }
    pub fn support_requested(&self) -> bool {
        self.support
    }
    pub fn recording(&self) -> bool {
        self.recording
    }
    /// Recorded time available for identification (s).
    pub fn recorded_s(&self) -> f64 {
        self.record_len as f64 * self.cfg.h
    }
    pub fn redesign_running(&self) -> bool {
        self.redesign_running
    }
    /// The active controller.
    pub fn controller(&self) -> Option<&Arc<ControllerInfo>> {
        self.active.as_ref().map(|a| &a.info)
    }
    /// Every controller of the session, oldest first.
    pub fn controllers(&self) -> &[Arc<ControllerInfo>] {
        &self.controllers
    }
    pub fn metrics(&self) -> &SessionMetrics {
        &self.metrics
    }
    /// Time since the session started (s).
    pub fn time(&self) -> f64 {
        self.k as f64 * self.cfg.h
    }
    /// Messages for the page since the last call.
    pub fn take_notices(&mut self) -> Vec<Notice> {
        std::mem::take(&mut self.notices)
    }

    fn plant_actuator(&self) -> Actuator {
        match self.actuator {
            ActuatorKind::Force => Actuator::Force,
            ActuatorKind::Servo => Actuator::PositionServo {
                omega: SERVO.0,
                zeta: SERVO.1,
            },
        }
    }

    /// Starts a new trial: upright pendulum (θ − α = 0.01 rad), cart at the centre, a fresh
    /// simulated operator, the controller re-engaging bumplessly.
    fn new_trial(&mut self) {
        self.trial += 1;
        self.plant.params.alpha = self.alpha;
        self.plant.actuator = self.plant_actuator();
        self.s = [0.0, 0.0, self.alpha + 0.01, 0.0];
        self.f_applied = match self.actuator {
            ActuatorKind::Force => self.plant.holding_force(),
            ActuatorKind::Servo => 0.0,
        };
        self.fallen = None;
        self.theta_mean = ThetaMean::new(self.cfg.h, self.cfg.supervisor.mean_time_constant);
        self.x_prev = None;
        self.waiting = self.driver == Driver::Human;
        self.operator = (self.driver == Driver::Simulated).then(|| {
            let seed = self.cfg.seed.wrapping_mul(1_000_003).wrapping_add(self.trial as u64);
            Operator::new(
                OperatorParams::default(),
                self.cfg.h,
                self.plant.holding_force(),
                ChaCha8Rng::seed_from_u64(seed),
            )
        });
        self.retiring = None;
        self.select_controller();
        self.metrics.break_segment();
        if self.recording {
            // A piece that got no sample is reused: resets in a row add nothing.
            match self.record.last_mut() {
                Some((trial, piece)) if piece.is_empty() => *trial = self.trial,
                _ => self.record.push((self.trial, Vec::new())),
            }
        }
    }

    /// Makes the newest controller for the current actuator active.
    fn select_controller(&mut self) {
        let want = self
            .controllers
            .iter()
            .rev()
            .find(|c| c.actuator == self.actuator)
            .cloned();
        self.active = want.and_then(|info| {
            let mut rt = ControllerRuntime::new(&info.controller, self.cfg.fade_s).ok()?;
            rt.set_support(self.support);
            Some(Active { info, rt })
        });
        if self.active.is_none() && self.support {
            self.support = false;
            self.notices.push(Notice::Warn(format!(
                "no controller for the {} actuator yet: support is off",
                actuator_name(self.actuator)
            )));
        }
    }

    /// The mouse moved to `x` m (horizontal, from the rail centre).
    pub fn set_mouse(&mut self, x: f64) {
        if x.is_finite() {
            self.mouse = x.clamp(-5.0, 5.0);
            if self.waiting && (self.mouse - self.s[0] * self.alpha.cos()).abs() < PICK_UP {
                self.waiting = false;
            }
        }
    }

    /// Switches support on or off (with the fade). Refused when no controller exists.
    pub fn set_support(&mut self, on: bool) -> Result<(), String> {
        match self.active.as_mut() {
            Some(a) => {
                a.rt.set_support(on);
                self.support = on;
                Ok(())
            }
            None if on => Err(format!(
                "no controller for the {} actuator yet: record at least {:.0} s of balancing, then \
                 press Identify and redesign",
                actuator_name(self.actuator),
                self.cfg.redesign.min_record_s
            )),
            None => {
                self.support = false;
                Ok(())
            }
        }
    }

    /// Starts (clearing the previous recording) or stops recording. While recording, a small
    /// white excitation is added to u so that closed-loop data identify the system.
    pub fn set_recording(&mut self, on: bool) {
        if on && !self.recording {
            self.record.clear();
            self.record_len = 0;
            self.record.push((self.trial, Vec::new()));
        }
        self.recording = on;
    }

    /// Ends the current trial and starts a new one.
    pub fn reset(&mut self) {
        self.new_trial();
    }

    /// Sets the rail angle (a new trial); `None` draws it at random and hides it.
    pub fn set_alpha(&mut self, alpha: Option<f64>) -> Result<(), String> {
        match alpha {
            Some(a) if a.is_finite() && a.abs() <= 0.5 => {
                self.alpha = a;
                self.alpha_hidden = false;
            }
            Some(a) => return Err(format!("incline {a} rad is outside ±0.5 rad")),
            None => {
                let (lo, hi) = self.cfg.random_alpha;
                self.alpha = lo + (hi - lo) * self.alpha_rng.random::<f64>();
                self.alpha_hidden = true;
            }
        }
        self.new_trial();
        Ok(())
    }

    /// Switches between the person and the simulated operator (who needs the force actuator).
    pub fn set_driver(&mut self, d: Driver) {
        if d == self.driver {
            return;
        }
        self.driver = d;
        if d == Driver::Simulated && self.actuator != ActuatorKind::Force {
            self.actuator = ActuatorKind::Force;
            self.notices.push(Notice::Info(
                "the simulated operator pushes with a force: actuator switched to force".into(),
            ));
        }
        self.new_trial();
    }

    /// Switches the actuator (a new trial; the controller is the newest for that actuator).
    pub fn set_actuator(&mut self, a: ActuatorKind) -> Result<(), String> {
        if a == self.actuator {
            return Ok(());
        }
        if self.driver == Driver::Simulated && a != ActuatorKind::Force {
            return Err("the simulated operator drives the force actuator only".into());
        }
        self.actuator = a;
        self.new_trial();
        Ok(())
    }

    /// One sampling interval. Returns `None` while the trial waits for the person's mouse
    /// ([`waiting`](Self::waiting)) and after a fall, until [`reset`](Self::reset).
    pub fn step(&mut self) -> Option<Sample> {
        if self.fallen.is_some() || self.waiting {
            return None;
        }
        let h = self.cfg.h;
        let t = self.k as f64 * h;
        let s = self.s;
        let phi = s[2] - self.alpha;
        let v = match self.operator.as_mut() {
            Some(op) => {
                let phidd = self.plant.rhs(&s, self.f_applied)[3];
                op.step([s[0], s[1], phi, s[3], phidd])
            }
            None => match self.actuator {
                ActuatorKind::Servo => {
                    (self.mouse / self.alpha.cos()).clamp(-self.plant.rail * 1.1, self.plant.rail * 1.1)
                }
                ActuatorKind::Force => self.cfg.mouse_force_gain * self.mouse,
            },
        };
        let (mut u, mut gain, mut ctrl_id) = (0.0, 0.0, 0);
        let theta_dev = self.theta_mean.deviation(s[2]);
        let x_ahead = self.cfg.supervisor.predicted_x(s[0], self.x_prev.unwrap_or(s[0]), h);
        self.x_prev = Some(s[0]);
        if let Some(a) = self.active.as_mut() {
            let sup = &self.cfg.supervisor;
            if a.rt.support() && sup.outside(theta_dev, x_ahead) {
                a.rt.set_support(false);
                self.support = false;
                self.notices.push(Notice::Warn(format!(
                    "supervisor: support faded out at t = {t:.1} s (|θ − θ̄| = {:.2} rad against its running mean, |x| = {:.2} m, heading for {:.2} m)",
                    theta_dev.abs(),
                    s[0].abs(),
                    x_ahead.abs()
                )));
            }
            if a.rt.status().gain > 0.0 && sup.must_cut(theta_dev, s[0]) {
                a.rt.set_support(false);
                a.rt.reset();
                self.support = false;
                self.notices.push(Notice::Warn(format!(
                    "supervisor: support cut at t = {t:.1} s (|θ − θ̄| = {:.2} rad, |x| = {:.2} m: a fall or the rail end is imminent)",
                    theta_dev.abs(),
                    s[0].abs()
                )));
            }
            u = a.rt.step(&[s[2]]).map(|u| u[0]).unwrap_or(0.0);
            gain = a.rt.status().gain;
            ctrl_id = a.info.id;
        }
        if let Some(old) = self.retiring.as_mut() {
            u += old.step(&[s[2]]).map(|u| u[0]).unwrap_or(0.0);
            if old.status().gain <= 0.0 {
                self.retiring = None;
            }
        }
        let excitation = if self.recording {
            let e: f64 = StandardNormal.sample(&mut self.exc_rng);
            e * match self.actuator {
                ActuatorKind::Force => self.cfg.excitation_force,
                ActuatorKind::Servo => self.cfg.excitation_servo,
            }
        } else {
            0.0
        };
        u += excitation;
        if self.recording {
            if let Some((_, seg)) = self.record.last_mut() {
                seg.push((u, s[2]));
                self.record_len += 1;
            }
            self.trim_record();
        }
        let settled = self.retiring.is_none();
        let cond = match (gain, settled) {
            (g, true) if g <= 0.0 => Some(Condition::Manual),
            (g, true) if g >= 1.0 => Some(Condition::Supported(ctrl_id)),
            _ => None,
        };
        self.metrics.push(self.trial, t, cond, phi, v, u);
        self.watch_performance(cond, theta_dev, t);
        self.f_applied = v + u;
        self.s = self.plant.step(&s, self.f_applied, h, self.cfg.substeps);
        self.k += 1;
        let phi1 = self.s[2] - self.alpha;
        let mut fell = false;
        if phi1.abs() > self.cfg.fall_angle || self.plant.off_rail(&self.s) || !self.s.iter().all(|v| v.is_finite()) {
            let why = if self.plant.off_rail(&self.s) {
                "the cart hit the end of the rail"
            } else {
                "the pendulum fell"
            };
            self.fallen = Some(format!("{why} at t = {:.2} s", t + h));
            self.notices.push(Notice::Warn(format!("{why}: press Reset")));
            self.metrics.break_segment();
            fell = true;
        }
        Some(Sample {
            t,
            trial: self.trial,
            mouse: self.mouse,
            v,
            u,
            excitation,
            theta: s[2],
            x: s[0],
            alpha: self.alpha,
            support: self.support,
            gain,
            recording: self.recording,
            controller: ctrl_id,
            fell,
        })
    }

    /// Feeds the performance supervisor; fades the support out when it trips.
    fn watch_performance(&mut self, cond: Option<Condition>, theta_dev: f64, t: f64) {
        if cond == Some(Condition::Manual) {
            self.perf.push_manual(theta_dev);
        }
        let Some(Condition::Supported(id)) = cond else {
            self.perf.clear();
            return;
        };
        let Some(rms) = self.perf.push(theta_dev, self.k) else {
            return;
        };
        let Some((manual, secs)) = self.perf.manual_rms() else {
            return;
        };
        if PerformanceSupervisor::trips(rms, manual, secs) {
            if let Some(a) = self.active.as_mut() {
                a.rt.set_support(false);
            }
            self.support = false;
            self.perf.clear();
            self.notices.push(Notice::Warn(format!(
                "performance supervisor: with controller #{id}, RMS(θ − θ̄) over the last {PERF_WINDOW_S:.0} s \
                 is {rms:.4} rad, {:.1}× manual control's {manual:.4} rad: support faded out at t = {t:.1} s. \
                 Record again (support off, or on with care) and identify and redesign",
                rms / manual
            )));
        }
    }

    fn trim_record(&mut self) {
        let max = (self.cfg.max_record_s / self.cfg.h) as usize;
        while self.record_len > max {
            let first = &mut self.record[0].1;
            let drop = (self.record_len - max).min(first.len());
            first.drain(..drop);
            self.record_len -= drop;
            if self.record[0].1.is_empty() && self.record.len() > 1 {
                self.record.remove(0);
            }
        }
    }

    /// The identification job for the recorded data, to be run off the real-time thread, or
    /// why there is none.
    pub fn redesign_job(&mut self) -> Result<RedesignJob, String> {
        if self.redesign_running {
            return Err("an identification is already running".into());
        }
        let min = self.cfg.redesign.min_record_s;
        if self.record_len == 0 {
            return Err(format!(
                "nothing recorded: press Record, balance for at least {min:.0} s, then Identify and redesign"
            ));
        }
        let job = RedesignJob::new(
            &self.record,
            self.cfg.h,
            self.actuator,
            self.active.as_ref().map(|a| a.info.id),
            self.cfg.redesign.clone(),
        )?;
        self.redesign_running = true;
        Ok(job)
    }

    /// Forgets a job that will not report (its thread could not start or died).
    pub fn abandon_redesign(&mut self) {
        self.redesign_running = false;
    }

    /// Applies the outcome of a job: a passed design becomes the active controller, faded in
    /// while the old one fades out (when support is on); a refusal changes nothing.
    pub fn apply_redesign(&mut self, outcome: RedesignOutcome) -> Result<Arc<ControllerInfo>, String> {
        self.redesign_running = false;
        let mut info = match outcome {
            RedesignOutcome::Applied(info) => *info,
            RedesignOutcome::Refused(why) => return Err(why),
        };
        if info.actuator != self.actuator {
            return Err(format!(
                "the design is for the {} actuator, the session now uses the {} actuator: not applied",
                actuator_name(info.actuator),
                actuator_name(self.actuator)
            ));
        }
        info.id = self.controllers.iter().map(|c| c.id).max().unwrap_or(0) + 1;
        let info = Arc::new(info);
        let mut rt = ControllerRuntime::new(&info.controller, self.cfg.fade_s).map_err(|e| e.to_string())?;
        if let Some(mut old) = self.active.take() {
            if old.rt.status().gain > 0.0 {
                old.rt.set_support(false);
                self.retiring = Some(old.rt);
            }
        }
        rt.set_support(self.support);
        self.controllers.push(info.clone());
        self.active = Some(Active { info: info.clone(), rt });
        self.metrics.break_segment();
        Ok(info)
    }
}

/// Lower-case name of an actuator.
pub fn actuator_name(a: ActuatorKind) -> &'static str {
    match a {
        ActuatorKind::Servo => "servo",
        ActuatorKind::Force => "force",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resets_in_a_row_add_neither_recording_pieces_nor_segments() {
        let mut s = Session::new(
            SessionConfig {
                driver: Driver::Simulated,
                ..Default::default()
            },
            Vec::new(),
        );
        s.set_recording(true);
        for _ in 0..10_000 {
            s.reset();
        }
        assert_eq!(s.record.len(), 1, "pieces without samples are reused");
        // A sample between resets: segments within their warm-up are replaced too.
        for _ in 0..10_000 {
            s.reset();
            assert!(s.step().is_some());
        }
        assert!(s.metrics().segments().len() <= 1, "{}", s.metrics().segments().len());
    }
}
