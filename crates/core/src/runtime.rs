//! The real-time controller: `step(y) -> u` at the sampling rate, allocating nothing.
//!
//! [`ControllerRuntime`] holds a discrete controller (Â, B̂, Ĉ, D̂) in flat row-major buffers
//! and preallocated state, so [`ControllerRuntime::step`] performs only multiply–adds
//! (u = Ĉ w + D̂ y, then w ← Â w + B̂ y). Around that it provides what a support loop needs:
//!
//! * **bumpless engagement**: when support is switched on, the state is set to the washout
//!   steady state for the current measurement, w = (I − Â)⁻¹ B̂ y, where u = K(1) y = 0 for a
//!   washout controller, and the output is faded in over a configurable time (raised-cosine
//!   ramp); switching off fades it out the same way, then the controller idles;
//! * **non-finite measurements**: a NaN/Inf in y gives u = 0 for that sample, raises a flag,
//!   holds the state, and counts the fault; the next finite sample re-engages bumplessly.

use crate::error::{Error, Result};
use crate::linalg;
use crate::lti::StateSpace;
use nalgebra::DMatrix;

/// What happened in the last [`ControllerRuntime::step`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepStatus {
    /// The measurement of this step was not finite; u was set to 0.
    pub fault: bool,
    /// Output gain applied (0 = off, 1 = fully on; in between while fading).
    pub gain: f64,
    /// Total number of faulty samples since construction.
    pub faults: u64,
    /// Number of times the state was re-initialized after a fault or on engagement.
    pub reinits: u64,
}

/// An allocation-free real-time implementation of a discrete-time controller.
#[derive(Debug, Clone)]
pub struct ControllerRuntime {
    /// Sampling time of the controller (s).
    dt: f64,
    n: usize,
    m: usize,
    r: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: Vec<f64>,
    /// (I − Â)⁻¹ B̂, n×m: the steady state for a constant measurement.
    w_ss: Vec<f64>,
    w: Vec<f64>,
    w_next: Vec<f64>,
    u: Vec<f64>,
    /// Fade position in [0, 1] and its per-sample increment.
    fade: f64,
    fade_step: f64,
    support_on: bool,
    active: bool,
    needs_init: bool,
    status: StepStatus,
}

/// Dot product with four independent accumulators: a sequential sum is bound by the
/// floating-point add latency (4 cycles per term); four chains let the CPU overlap them.
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let chunks = n / 4;
    for k in 0..chunks {
        let i = 4 * k;
        acc[0] += a[i] * b[i];
        acc[1] += a[i + 1] * b[i + 1];
        acc[2] += a[i + 2] * b[i + 2];
        acc[3] += a[i + 3] * b[i + 3];
    }
    let mut tail = 0.0;
    for i in 4 * chunks..n {
        tail += a[i] * b[i];
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

fn flat(m: &DMatrix<f64>) -> Vec<f64> {
    let mut v = Vec::with_capacity(m.len());
    for i in 0..m.nrows() {
        v.extend(m.row(i).iter().copied());
    }
    v
}

impl ControllerRuntime {
    /// Runtime for a discrete-time controller with a fade time of `fade_s` seconds (0 for an
    /// immediate switch). Support starts **off**; call [`set_support`](Self::set_support).
    pub fn new(controller: &StateSpace, fade_s: f64) -> Result<Self> {
        let dt = controller
            .dt()
            .ok_or_else(|| Error::Domain("the real-time runtime needs a discrete-time controller".into()))?;
        if !(fade_s >= 0.0 && fade_s.is_finite()) {
            return Err(Error::Invalid(format!("fade time must be >= 0 s, got {fade_s}")));
        }
        let (n, m, r) = (controller.nstates(), controller.ninputs(), controller.noutputs());
        let w_ss = if n == 0 {
            DMatrix::zeros(0, m)
        } else {
            let ima = DMatrix::identity(n, n) - controller.a();
            // A controller with a pole at z = 1 has no steady state to start from: start at 0.
            linalg::solve(&ima, controller.b(), "I - Â").unwrap_or_else(|_| DMatrix::zeros(n, m))
        };
        let fade_step = if fade_s == 0.0 { 1.0 } else { (dt / fade_s).min(1.0) };
        Ok(ControllerRuntime {
            dt,
            n,
            m,
            r,
            a: flat(controller.a()),
            b: flat(controller.b()),
            c: flat(controller.c()),
            d: flat(controller.d()),
            w_ss: flat(&w_ss),
            w: vec![0.0; n],
            w_next: vec![0.0; n],
            u: vec![0.0; r],
            fade: 0.0,
            fade_step,
            support_on: false,
            active: false,
            needs_init: true,
            status: StepStatus::default(),
        })
    }

    /// Number of measurements the controller takes (m).
    pub fn ninputs(&self) -> usize {
        self.m
    }
    /// Number of support inputs it produces (r).
    pub fn noutputs(&self) -> usize {
        self.r
    }
    /// Controller state w.
    pub fn state(&self) -> &[f64] {
        &self.w
    }
    /// Status of the last step.
    pub fn status(&self) -> StepStatus {
        self.status
    }
    /// Is support requested on?
    pub fn support(&self) -> bool {
        self.support_on
    }

    /// Sets the fade time (s) of the next fades in and out (0 switches at once); a fade under
    /// way continues at the new rate.
    pub fn set_fade(&mut self, fade_s: f64) -> Result<()> {
        if !(fade_s >= 0.0 && fade_s.is_finite()) {
            return Err(Error::Invalid(format!("fade time must be >= 0 s, got {fade_s}")));
        }
        self.fade_step = if fade_s == 0.0 {
            1.0
        } else {
            (self.dt / fade_s).min(1.0)
        };
        Ok(())
    }

    /// Switches support on (fade in from a bumpless start) or off (fade out, then idle).
    pub fn set_support(&mut self, on: bool) {
        if on && !self.active {
            self.needs_init = true;
        }
        self.support_on = on;
    }

    /// Resets the state to zero and the output gain to 0 (support stays as requested and
    /// re-engages bumplessly on the next step).
    pub fn reset(&mut self) {
        self.w.iter_mut().for_each(|v| *v = 0.0);
        self.fade = 0.0;
        self.active = false;
        self.needs_init = true;
    }

    /// Sets w = (I − Â)⁻¹ B̂ y, the steady state for a constant y: a washout controller then
    /// outputs u = K(1) y = 0, so engaging from here is bumpless.
    fn init_from(&mut self, y: &[f64]) {
        for i in 0..self.n {
            let row = &self.w_ss[i * self.m..(i + 1) * self.m];
            self.w[i] = dot(row, y);
        }
        self.needs_init = false;
        self.status.reinits += 1;
    }

    /// One sample: takes the measurement y (m values) and returns the support input u
    /// (r values). Allocates nothing. Fails only when `y` has the wrong length.
    pub fn step(&mut self, y: &[f64]) -> Result<&[f64]> {
        if y.len() != self.m {
            return Err(Error::Dimension(format!(
                "step: {} measurements given, controller takes {}",
                y.len(),
                self.m
            )));
        }
        self.status.fault = false;
        if y.iter().any(|v| !v.is_finite()) {
            self.status.fault = true;
            self.status.faults += 1;
            self.u.iter_mut().for_each(|v| *v = 0.0);
            // Hold the state; re-initialize and fade in again once measurements recover.
            self.fade = 0.0;
            self.active = false;
            self.needs_init = true;
            self.status.gain = 0.0;
            return Ok(&self.u);
        }
        if self.support_on && !self.active {
            if self.needs_init {
                self.init_from(y);
            }
            self.active = true;
        }
        if !self.active {
            self.u.iter_mut().for_each(|v| *v = 0.0);
            self.status.gain = 0.0;
            return Ok(&self.u);
        }
        // u = Ĉ w + D̂ y
        for i in 0..self.r {
            self.u[i] =
                dot(&self.c[i * self.n..(i + 1) * self.n], &self.w) + dot(&self.d[i * self.m..(i + 1) * self.m], y);
        }
        // w ← Â w + B̂ y
        for i in 0..self.n {
            self.w_next[i] =
                dot(&self.a[i * self.n..(i + 1) * self.n], &self.w) + dot(&self.b[i * self.m..(i + 1) * self.m], y);
        }
        std::mem::swap(&mut self.w, &mut self.w_next);
        if self.w.iter().any(|v| !v.is_finite()) {
            // Overflow of an unstable controller: count it as a fault and start over.
            self.status.fault = true;
            self.status.faults += 1;
            self.reset();
            self.u.iter_mut().for_each(|v| *v = 0.0);
            self.status.gain = 0.0;
            return Ok(&self.u);
        }
        // Fade: linear position, raised-cosine gain (zero slope at both ends). Fully on, the
        // gain is exactly 1 and nothing is computed.
        let on_steady = self.support_on && self.fade >= 1.0;
        if !on_steady {
            self.fade = if self.support_on {
                (self.fade + self.fade_step).min(1.0)
            } else {
                (self.fade - self.fade_step).max(0.0)
            };
            let g = 0.5 - 0.5 * (std::f64::consts::PI * self.fade).cos();
            let g = if self.fade >= 1.0 { 1.0 } else { g };
            for v in self.u.iter_mut() {
                *v *= g;
            }
            self.status.gain = g;
        }
        if !self.support_on && self.fade == 0.0 {
            self.active = false;
            self.needs_init = true;
        }
        Ok(&self.u)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn first_order_washout() -> StateSpace {
        // K(z) = 2 (z − 1)/(z − 0.5): w⁺ = 0.5 w + y, u = −w + 2 y ... K(1) = 2 − 1/(0.5)·1 = 0.
        StateSpace::discrete(
            DMatrix::from_element(1, 1, 0.5),
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, -1.0),
            DMatrix::from_element(1, 1, 2.0),
            0.02,
        )
        .unwrap()
    }

    #[test]
    fn matches_state_space_recursion_when_fully_on() {
        let k = first_order_washout();
        let mut rt = ControllerRuntime::new(&k, 0.0).unwrap();
        rt.set_support(true);
        let ys = [0.3, -0.1, 0.7, 0.2, 0.0, 1.5];
        let mut w = 0.3 / 0.5; // bumpless init: (1 − 0.5)⁻¹ · 1 · y0
        for (i, &y) in ys.iter().enumerate() {
            let u = rt.step(&[y]).unwrap()[0];
            let expect = -w + 2.0 * y;
            assert!((u - expect).abs() < 1e-14, "step {i}: {u} vs {expect}");
            w = 0.5 * w + y;
        }
    }

    #[test]
    fn engagement_is_bumpless_and_fades() {
        let k = first_order_washout();
        let mut rt = ControllerRuntime::new(&k, 0.2).unwrap();
        assert_eq!(rt.step(&[0.18]).unwrap()[0], 0.0, "off by default");
        rt.set_support(true);
        // Constant operating point: a washout controller outputs 0 from its steady state.
        for _ in 0..50 {
            assert!(rt.step(&[0.18]).unwrap()[0].abs() < 1e-14);
        }
        assert!((rt.status().gain - 1.0).abs() < 1e-12);
        rt.set_support(false);
        let mut gains = vec![];
        for _ in 0..12 {
            rt.step(&[0.2]).unwrap();
            gains.push(rt.status().gain);
        }
        assert!(gains.windows(2).all(|g| g[1] <= g[0]), "monotone fade out {gains:?}");
        assert_eq!(*gains.last().unwrap(), 0.0);
    }

    #[test]
    fn non_finite_measurement_is_flagged_and_recovers() {
        let k = first_order_washout();
        let mut rt = ControllerRuntime::new(&k, 0.0).unwrap();
        rt.set_support(true);
        rt.step(&[0.1]).unwrap();
        assert_eq!(rt.step(&[f64::NAN]).unwrap()[0], 0.0);
        assert!(rt.status().fault);
        assert_eq!(rt.step(&[f64::INFINITY]).unwrap()[0], 0.0);
        assert_eq!(rt.status().faults, 2);
        let u = rt.step(&[0.1]).unwrap()[0];
        assert!(u.is_finite() && !rt.status().fault);
        assert!(rt.state().iter().all(|v| v.is_finite()));
        assert!(rt.step(&[0.1, 0.2]).is_err());
    }
}
