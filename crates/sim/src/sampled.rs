//! The sampled loop of the experiment: plant (RK4 sub-steps, input held), operator, and an
//! optional support controller running in real time, with an excitation added to u and a
//! supervisor that fades the support out when the pendulum or the cart leaves a safe envelope
//! (judged from the measured θ and x only: α is unknown to the system).
//!
//! Per sample k: the encoder reads θ(k); the operator perceives the state it sees and outputs
//! v(k); the support controller outputs u(k) = K(z) θ (plus the excitation); the cart gets
//! F = v + u over the next interval.

use crate::operator::Operator;
use crate::plant::{InclinedPendulum, State};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use washout_core::runtime::ControllerRuntime;

/// Safe envelope of the supervisor. It sees only what the system measures: θ from the
/// encoder and the cart position x. The incline α is unknown (the paper's premise), so θ is
/// judged against its own running mean θ̄ ([`ThetaMean`]), not against α.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Supervisor {
    /// |θ − θ̄| beyond which support is faded out (rad).
    pub theta_limit: f64,
    /// |x| beyond which support is faded out (m).
    pub x_limit: f64,
    /// Time constant of the running mean θ̄ (s).
    pub mean_time_constant: f64,
    /// The cart limit applies to x + lookahead · ẋ, with ẋ from the last two measured
    /// positions (s): the fade takes time, and a cart running at the rail must be caught early.
    pub lookahead: f64,
    /// The hard envelope: |θ − θ̄| or |x| beyond these (rad, m) cuts the support at once (no
    /// fade), when the soft fade above has not been enough and a fall or the rail end is
    /// imminent (the fall is at 0.6 rad from upright, the rail ends at 1 m).
    pub cut_theta: f64,
    pub cut_x: f64,
}

impl Default for Supervisor {
    fn default() -> Self {
        Supervisor {
            theta_limit: 0.25,
            x_limit: 0.8,
            mean_time_constant: 10.0,
            lookahead: 0.25,
            cut_theta: 0.45,
            cut_x: 0.92,
        }
    }
}

impl Supervisor {
    /// Is the loop outside the envelope: |θ − θ̄| or |x| beyond the limits? `x` is the
    /// position the limit applies to ([`Supervisor::predicted_x`]).
    pub fn outside(&self, theta_dev: f64, x: f64) -> bool {
        !(theta_dev.abs() <= self.theta_limit && x.abs() <= self.x_limit)
    }

    /// Is the loop outside the hard envelope (cut the support at once)?
    pub fn must_cut(&self, theta_dev: f64, x: f64) -> bool {
        !(theta_dev.abs() <= self.cut_theta && x.abs() <= self.cut_x)
    }

    /// x + lookahead · (x − x_prev) / h: where the cart will be if it keeps its speed.
    pub fn predicted_x(&self, x: f64, x_prev: f64, h: f64) -> f64 {
        x + self.lookahead * (x - x_prev) / h
    }
}

/// The running mean θ̄ of the measured angle: first-order low pass θ̄ ← θ̄ + (h/τ)(θ − θ̄),
/// started at the first measurement. Near the operating point θ̄ ≈ ỹ = α, which the system can
/// form without knowing α; a fall leaves it behind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThetaMean {
    mean: Option<f64>,
    gain: f64,
}

impl ThetaMean {
    /// For sampling time `h` and time constant `tau` (s).
    pub fn new(h: f64, tau: f64) -> Self {
        ThetaMean {
            mean: None,
            gain: (h / tau.max(h)).clamp(0.0, 1.0),
        }
    }

    /// Adds a measurement and returns θ − θ̄ (against the mean before this sample).
    pub fn deviation(&mut self, theta: f64) -> f64 {
        let m = *self.mean.get_or_insert(theta);
        let dev = theta - m;
        if theta.is_finite() {
            self.mean = Some(m + self.gain * dev);
        }
        dev
    }
}

/// Settings of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// Duration (s).
    pub duration: f64,
    /// Sampling time (s).
    pub h: f64,
    /// RK4 sub-steps per sample.
    pub substeps: usize,
    /// Standard deviation of the white excitation added to u (N).
    pub excitation_std: f64,
    /// The pendulum falls when |θ − α| exceeds this (rad).
    pub fall_angle: f64,
    pub supervisor: Supervisor,
    /// Seed of the excitation stream.
    pub seed: u64,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            duration: 60.0,
            h: 0.02,
            substeps: 10,
            excitation_std: 0.0,
            fall_angle: 0.6,
            supervisor: Supervisor::default(),
            seed: 0,
        }
    }
}

/// The recorded run: one entry per sample.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    pub t: Vec<f64>,
    pub theta: Vec<f64>,
    pub x: Vec<f64>,
    /// Operator force v (N).
    pub v: Vec<f64>,
    /// Support input u including the excitation (N).
    pub u: Vec<f64>,
    /// Rail angle α at that time (rad).
    pub alpha: Vec<f64>,
    /// Support gain of the runtime (0 = off).
    pub gain: Vec<f64>,
}

/// The result of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    pub trace: Trace,
    /// Time of the fall, if the pendulum fell or the cart hit the end of the rail.
    pub fell: Option<f64>,
    /// Times the supervisor faded the support out.
    pub interventions: usize,
    /// The run ended (fall or rail end) while the support gain was above zero.
    pub fell_with_support: bool,
}

/// The manual control system of Section V, advanced one sample at a time: the pendulum on the
/// inclined rail (RK4 sub-steps, input held over the interval) and the simulated operator, with
/// room for a support input u that the caller computes from [`theta`](Self::theta). This is the
/// plant-and-operator half of [`run`], for a driver (such as the Python binding) that runs the
/// support controller itself. Per sample: [`set_alpha`](Self::set_alpha) (if the incline
/// drifts), [`operator_input`](Self::operator_input) for v, the caller's u from θ,
/// [`advance`](Self::advance) with F = v + u, [`fallen`](Self::fallen).
#[derive(Debug, Clone)]
pub struct ManualLoop {
    plant: InclinedPendulum,
    op: Operator,
    s: State,
    /// The force held over the last interval (N): what the cart feels at the sample instant.
    f_applied: f64,
    h: f64,
    substeps: usize,
}

impl ManualLoop {
    /// Starts upright with θ(0) − α = `theta0` (α the plant's own), at rest, with the holding
    /// force (M+m) g sin α applied; sampling time `h` (s), `substeps` RK4 steps per sample.
    pub fn new(plant: InclinedPendulum, op: Operator, theta0: f64, h: f64, substeps: usize) -> Self {
        let s = [0.0, 0.0, plant.params.alpha + theta0, 0.0];
        let f_applied = plant.holding_force();
        ManualLoop {
            plant,
            op,
            s,
            f_applied,
            h,
            substeps,
        }
    }

    /// The plant state [x, ẋ, θ, θ̇] at this sample.
    pub fn state(&self) -> State {
        self.s
    }

    /// The measured angle θ (rad), what the encoder reads and the support controller sees.
    pub fn theta(&self) -> f64 {
        self.s[2]
    }

    /// The rail angle α now (rad).
    pub fn alpha(&self) -> f64 {
        self.plant.params.alpha
    }

    /// Sets the rail angle α (rad) for this sample and the interval after it (a drifting
    /// incline); the state is kept.
    pub fn set_alpha(&mut self, alpha: f64) {
        self.plant.params.alpha = alpha;
    }

    /// The operator's force v (N) for this sample: they perceive [x, ẋ, φ, φ̇, φ̈] with
    /// φ = θ − α and φ̈ from the plant under the force held over the last interval. Advances
    /// the operator one sample: call it once per sample.
    pub fn operator_input(&mut self) -> f64 {
        let s = &self.s;
        let phi = s[2] - self.plant.params.alpha;
        let phidd = self.plant.rhs(s, self.f_applied)[3];
        self.op.step([s[0], s[1], phi, s[3], phidd])
    }

    /// Applies F = v + u (operator plus support, N) to the cart over the next interval.
    pub fn advance(&mut self, v: f64, u: f64) {
        self.f_applied = v + u;
        self.s = self.plant.step(&self.s, self.f_applied, self.h, self.substeps);
    }

    /// Has the run ended: |θ − α| above `fall_angle` (rad), the cart at the end of the rail, or
    /// a non-finite state?
    pub fn fallen(&self, fall_angle: f64) -> bool {
        let s = &self.s;
        (s[2] - self.plant.params.alpha).abs() > fall_angle
            || self.plant.off_rail(s)
            || !s.iter().all(|v| v.is_finite())
    }

    /// The operator, as advanced so far.
    pub fn into_operator(self) -> Operator {
        self.op
    }
}

/// Runs the loop from the upright state with θ(0) − α = `theta0`; `support` is the real-time
/// controller (switched on at the start, with its fade) or `None` for manual control only;
/// `alpha(t)` gives the rail angle (constant, or drifting), and the plant's own α is the initial
/// one. The plant and operator are a [`ManualLoop`]; `op` is left advanced as it was by the run.
pub fn run(
    plant: &InclinedPendulum,
    op: &mut Operator,
    mut support: Option<&mut ControllerRuntime>,
    cfg: &RunConfig,
    theta0: f64,
    alpha: &dyn Fn(f64) -> f64,
) -> RunResult {
    let steps = (cfg.duration / cfg.h).round() as usize;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut lp = ManualLoop::new(*plant, op.clone(), theta0, cfg.h, cfg.substeps);
    let mut tr = Trace::default();
    let mut theta_mean = ThetaMean::new(cfg.h, cfg.supervisor.mean_time_constant);
    let mut x_prev = lp.state()[0];
    let (mut fell, mut interventions, mut fell_with_support) = (None, 0usize, false);
    if let Some(rt) = support.as_deref_mut() {
        rt.set_support(true);
    }
    for k in 0..steps {
        let t = k as f64 * cfg.h;
        lp.set_alpha(alpha(t));
        let v = lp.operator_input();
        let [x, ..] = lp.state();
        let theta = lp.theta();
        let mut u = 0.0;
        let mut gain = 0.0;
        let theta_dev = theta_mean.deviation(theta);
        let x_ahead = cfg.supervisor.predicted_x(x, x_prev, cfg.h);
        x_prev = x;
        if let Some(rt) = support.as_deref_mut() {
            if rt.support() && cfg.supervisor.outside(theta_dev, x_ahead) {
                rt.set_support(false);
                interventions += 1;
            }
            if rt.status().gain > 0.0 && cfg.supervisor.must_cut(theta_dev, x) {
                rt.set_support(false);
                rt.reset();
            }
            u = rt.step(&[theta]).map(|u| u[0]).unwrap_or(0.0);
            gain = rt.status().gain;
        }
        if cfg.excitation_std > 0.0 {
            let e: f64 = StandardNormal.sample(&mut rng);
            u += cfg.excitation_std * e;
        }
        tr.t.push(t);
        tr.theta.push(theta);
        tr.x.push(x);
        tr.v.push(v);
        tr.u.push(u);
        tr.alpha.push(lp.alpha());
        tr.gain.push(gain);
        lp.advance(v, u);
        if lp.fallen(cfg.fall_angle) {
            fell = Some(t + cfg.h);
            fell_with_support = tr.gain.last().is_some_and(|g| *g > 0.0);
            break;
        }
    }
    *op = lp.into_operator();
    RunResult {
        trace: tr,
        fell,
        interventions,
        fell_with_support,
    }
}
