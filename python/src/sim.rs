//! `washout.ManualControlSystem`: the paper's Section V experiment, the inverted pendulum on a
//! rail inclined at an unknown angle α balanced by a simulated operator, advanced one sample
//! at a time (`washout_sim::sampled::ManualLoop`, the loop of `washout experiment`), so that
//! a support controller can be run on it from Python through `Runtime`.

use crate::convert::{core_err, input_err, opt_count, unsigned};
use crate::lti::StateSpace;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use washout_sim::operator::{Operator, OperatorParams};
use washout_sim::plant::InclinedPendulum;
use washout_sim::sampled::ManualLoop;

/// Operator + pendulum with the support input u added to the operator's force v: each
/// `step(u)` lets the operator act on what it perceives, applies F = v + u over one sample
/// (RK4 sub-steps, input held) and returns the measured angle θ (rad).
#[pyclass(module = "washout")]
pub struct ManualControlSystem {
    sys: ManualLoop,
    dt: f64,
    v: f64,
    fall_angle: f64,
}

#[pymethods]
impl ManualControlSystem {
    /// `alpha`: the rail's incline (rad), unknown to the controller; `seed`: the operator's
    /// random stream (ChaCha8, default 0); `operator`: a dict with any subset of the operator's
    /// parameters (docs/operator.md); `theta0`: θ(0) − α (rad); `dt`: sampling time (s); `substeps`: RK4 sub-steps per
    /// sample (default 10); `fall_angle`: |θ − α| at which the pendulum has fallen (rad).
    #[new]
    #[pyo3(signature = (alpha=0.0, seed=None, operator=None, theta0=0.0, dt=0.02, substeps=None, fall_angle=0.6))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        alpha: f64,
        seed: Option<&Bound<'_, PyAny>>,
        operator: Option<&Bound<'_, PyDict>>,
        theta0: f64,
        dt: f64,
        substeps: Option<&Bound<'_, PyAny>>,
        fall_angle: f64,
    ) -> PyResult<Self> {
        let seed = seed.map(|s| unsigned(s, "seed")).transpose()?.unwrap_or(0);
        let substeps = opt_count(substeps, "substeps")?.unwrap_or(10);
        for (name, v) in [("alpha", alpha), ("theta0", theta0), ("fall_angle", fall_angle)] {
            if !v.is_finite() {
                return Err(input_err(format!("{name} must be finite, got {v}")));
            }
        }
        if !(dt.is_finite() && dt > 0.0 && dt <= 1.0) {
            return Err(input_err(format!("dt must be in (0, 1] s, got {dt}")));
        }
        if !(1..=1000).contains(&substeps) {
            return Err(input_err(format!(
                "substeps must be between 1 and 1000, got {substeps}"
            )));
        }
        let params: OperatorParams = match operator {
            None => OperatorParams::default(),
            Some(d) => operator_params(py, d)?,
        };
        // No run length here: the delay is bounded by the operator's buffer only.
        params
            .validate(dt, washout_sim::operator::MAX_DELAY_SAMPLES as f64 * dt)
            .map_err(|e| input_err(format!("operator: {e}")))?;
        let mut plant = InclinedPendulum::default();
        plant.params.alpha = alpha;
        let op = Operator::new(params, dt, plant.holding_force(), ChaCha8Rng::seed_from_u64(seed));
        Ok(ManualControlSystem {
            sys: ManualLoop::new(plant, op, theta0, dt, substeps),
            dt,
            v: 0.0,
            fall_angle,
        })
    }

    /// One sample with the support input `u` (N): returns θ after it.
    #[pyo3(signature = (u=0.0))]
    fn step(&mut self, u: f64) -> PyResult<f64> {
        if !u.is_finite() {
            return Err(input_err(format!("u must be finite, got {u}")));
        }
        self.v = self.sys.operator_input();
        self.sys.advance(self.v, u);
        Ok(self.sys.theta())
    }

    /// The measured angle θ (rad).
    #[getter]
    fn theta(&self) -> f64 {
        self.sys.theta()
    }
    /// The rail's incline α (rad); settable (a drifting operating point).
    #[getter]
    fn alpha(&self) -> f64 {
        self.sys.alpha()
    }
    #[setter]
    fn set_alpha(&mut self, alpha: f64) -> PyResult<()> {
        if !alpha.is_finite() {
            return Err(input_err(format!("alpha must be finite, got {alpha}")));
        }
        self.sys.set_alpha(alpha);
        Ok(())
    }
    /// [x, ẋ, θ, θ̇]: cart position (m) and speed, pendulum angle (rad) and rate.
    #[getter]
    fn state(&self) -> [f64; 4] {
        self.sys.state()
    }
    /// The operator's force v of the last step (N).
    #[getter]
    fn v(&self) -> f64 {
        self.v
    }
    #[getter]
    fn dt(&self) -> f64 {
        self.dt
    }
    /// |θ − α| beyond the fall angle, the cart off the rail, or a non-finite state.
    #[getter]
    fn fallen(&self) -> bool {
        self.sys.fallen(self.fall_angle)
    }

    /// The cart and pendulum linearized upright: states [x, ẋ, θ − α, θ̇], force on the cart →
    /// θ − α, continuous time (docs/plant.md).
    #[staticmethod]
    fn pendulum() -> PyResult<StateSpace> {
        Ok(StateSpace {
            sys: InclinedPendulum::default().linearize().map_err(core_err)?,
        })
    }
}

/// The operator's parameters from a dict with any subset of them: each key read on its own
/// first, so that an error names it (an unknown key, a value of the wrong type or length, a
/// non-finite number).
fn operator_params(py: Python<'_>, d: &Bound<'_, PyDict>) -> PyResult<OperatorParams> {
    let dumps = py.import("json")?.getattr("dumps")?;
    let kwargs = PyDict::new(py);
    kwargs.set_item("allow_nan", false)?;
    let mut whole = serde_json::Map::new();
    for (key, value) in d.iter() {
        let key: String = key
            .extract()
            .map_err(|_| input_err(format!("operator: keys must be strings, got {key}")))?;
        let json: String = dumps
            .call((&value,), Some(&kwargs))
            .map_err(|_| input_err(format!("operator `{key}` = {value}: must be finite numbers")))?
            .extract()?;
        let v: serde_json::Value =
            serde_json::from_str(&json).map_err(|e| input_err(format!("operator `{key}`: {e}")))?;
        let one = serde_json::Value::Object([(key.clone(), v.clone())].into_iter().collect());
        serde_json::from_value::<OperatorParams>(one).map_err(|e| input_err(format!("operator `{key}`: {e}")))?;
        whole.insert(key, v);
    }
    serde_json::from_value(serde_json::Value::Object(whole)).map_err(|e| input_err(format!("operator: {e}")))
}
