//! `washout.design`, `washout.Controller`, `washout.diagnose`, `washout.is_washout`: the
//! washout controllers of Theorems 1/2 (Remark 1 in discrete time) by the methods of
//! `washout design`, through the core's `washout::options` (the same settings, the same
//! acceptance policy).

use crate::convert::{complex, complex_list, core_err, input_err, poles, to_numpy, NumericalError};
use crate::ident::Model;
use crate::lti::{repr, write_atomic, StateSpace};
use numpy::PyArray2;
use pyo3::prelude::*;
use washout_core::format::{MarginRecord, ModelFile};
use washout_core::washout::h2::{Blocking, Disturbance};
use washout_core::washout::options::{self, DesignOptions, Method};
use washout_core::washout::{self, Diagnostics as CoreDiagnostics};

/// The loop of a plant and a controller u = K y (positive feedback): closed-loop poles, the
/// residual of the blocking zero, the controller's poles and the margins at the plant input.
#[pyclass(module = "washout", get_all, frozen)]
#[derive(Clone)]
pub struct Diagnostics {
    /// The poles of the loop (for a design: eig(A + BF) ∪ eig(A + LC), Theorem 1).
    pub closed_loop_poles: Vec<num_complex::Complex64>,
    pub closed_loop_stable: bool,
    /// The poles the design asked for (eig(A + BF) ∪ eig(A + LC)) when F and L are known.
    pub predicted_poles: Option<Vec<num_complex::Complex64>>,
    /// Largest distance of a closed-loop pole from its predicted one (relative).
    pub pole_mismatch: Option<f64>,
    /// |K(1)| (|K(0)| in continuous time), absolute and relative to the controller's size.
    pub blocking_residual: f64,
    pub blocking_residual_rel: f64,
    pub controller_poles: Vec<num_complex::Complex64>,
    /// The controller pole nearest the blocking zero and its time constant (s).
    pub slowest_controller_pole: Option<num_complex::Complex64>,
    pub slowest_time_constant: f64,
    /// The largest controller gain over frequency and where (rad/s).
    pub peak_gain: f64,
    pub peak_gain_freq: f64,
    /// Gain margins above and below 1 (factors), phase margin (degrees) at the crossover
    /// (rad/s), modulus margin min |1 − L(jω)| and where: SISO loops; None where undefined.
    pub gain_margin_upper: Option<f64>,
    pub gain_margin_lower: Option<f64>,
    pub phase_margin_deg: Option<f64>,
    pub crossover_freq: Option<f64>,
    pub modulus_margin: f64,
    pub modulus_margin_freq: f64,
}

impl Diagnostics {
    pub fn from_core(d: &CoreDiagnostics) -> Self {
        let m = &d.margins;
        Diagnostics {
            closed_loop_poles: complex_list(&d.closed_loop_poles),
            closed_loop_stable: d.closed_loop_stable,
            predicted_poles: d.predicted_poles.as_deref().map(complex_list),
            pole_mismatch: d.pole_mismatch,
            blocking_residual: d.blocking_residual,
            blocking_residual_rel: d.blocking_residual_rel,
            controller_poles: complex_list(&d.controller_poles),
            slowest_controller_pole: d.slowest_controller_pole.map(complex),
            slowest_time_constant: d.slowest_time_constant,
            peak_gain: d.peak_gain,
            peak_gain_freq: d.peak_gain_freq,
            gain_margin_upper: m.gain_margin_upper,
            gain_margin_lower: m.gain_margin_lower,
            phase_margin_deg: m.phase_margin_deg,
            crossover_freq: m.crossover_freq,
            modulus_margin: m.modulus_margin,
            modulus_margin_freq: m.modulus_margin_freq,
        }
    }
}

#[pymethods]
impl Diagnostics {
    fn __repr__(&self) -> String {
        format!(
            "Diagnostics(closed_loop_stable={}, blocking_residual={:.3e}, modulus_margin={:.4}, peak_gain={:.4})",
            if self.closed_loop_stable { "True" } else { "False" },
            self.blocking_residual,
            self.modulus_margin,
            self.peak_gain
        )
    }
}

/// One start of the H2 descent and what became of it.
#[pyclass(module = "washout", get_all, frozen)]
#[derive(Clone)]
pub struct H2Start {
    pub name: String,
    /// J at the start and after the descent (None when the start was not used).
    pub start_cost: Option<f64>,
    pub cost: Option<f64>,
    pub iterations: usize,
    /// Why the start was not used.
    pub refused: Option<String>,
}

/// The report of `method="h2"`: J = var y + ρ var u and its parts at the optimum, the start
/// it descended from, every start, and the modal design's J from the same settings.
#[pyclass(module = "washout", get_all, frozen)]
#[derive(Clone)]
pub struct H2Report {
    pub effort_weight: f64,
    /// "single" (K(1) = 0) or "double" (K(1) = K′(1) = 0), as `design(blocking=...)` takes it.
    pub blocking: String,
    pub cost: f64,
    pub output_variance: f64,
    pub effort_variance: f64,
    pub start: String,
    pub starts: Vec<H2Start>,
    pub modal_cost: Option<f64>,
    /// var y and var u of the modal design's loop.
    pub modal_output_variance: Option<f64>,
    pub modal_effort_variance: Option<f64>,
    /// Why the modal design has no J (when it has none).
    pub modal_note: Option<String>,
}

#[pymethods]
impl H2Report {
    fn __repr__(&self) -> String {
        format!(
            "H2Report(cost={:.4e}, output_variance={:.4e}, effort_variance={:.4e}, start={:?})",
            self.cost, self.output_variance, self.effort_variance, self.start
        )
    }
}

/// A washout controller u = K y (a `StateSpace`) with the gains it was built from: F
/// (A + BF stable) and L (A + LC stable), Remark 1's closed form
/// Â = I − (I − A − BF) R⁻¹ (I − A − LC), B̂ = −(I − A − BF) R⁻¹ L, Ĉ = F R⁻¹ (I − A − LC),
/// D̂ = F R⁻¹ L with R = I − A + LDF.
#[pyclass(module = "washout", extends = StateSpace, frozen)]
pub struct Controller {
    f: nalgebra::DMatrix<f64>,
    l: nalgebra::DMatrix<f64>,
    #[pyo3(get)]
    diagnostics: Option<Diagnostics>,
    /// The acceptance policy's warnings (a small modulus margin, a slow mode moved).
    #[pyo3(get)]
    warnings: Vec<String>,
    /// The design method ("poles", "lqr", "modal", "h2"; None for a loaded file).
    #[pyo3(get)]
    method: Option<String>,
    #[pyo3(get)]
    h2: Option<H2Report>,
    margins: Option<MarginRecord>,
}

impl Controller {
    pub fn from_file(py: Python<'_>, file: ModelFile) -> PyResult<Py<PyAny>> {
        let (Some(f), Some(l)) = (file.f, file.l) else {
            return Err(input_err("a controller file needs f and l"));
        };
        let warnings = file.margins.as_ref().map(|m| m.warnings.clone()).unwrap_or_default();
        let c = Controller {
            f,
            l,
            diagnostics: None,
            warnings,
            method: None,
            h2: None,
            margins: file.margins,
        };
        let init = PyClassInitializer::from(StateSpace { sys: file.system }).add_subclass(c);
        Ok(Py::new(py, init)?.into_any())
    }
}

#[pymethods]
impl Controller {
    /// F, the state-feedback gain (inputs × plant states).
    #[getter]
    fn f<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_numpy(py, &self.f)
    }
    /// L, the observer gain (plant states × outputs).
    #[getter]
    fn l<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_numpy(py, &self.l)
    }

    /// Writes the controller file of `washout design` (kind "washout", F, L, margins).
    #[pyo3(signature = (path, overwrite=false))]
    fn save(slf: PyRef<'_, Self>, path: std::path::PathBuf, overwrite: bool) -> PyResult<()> {
        let mut file = ModelFile::new(slf.as_super().sys.clone());
        file.f = Some(slf.f.clone());
        file.l = Some(slf.l.clone());
        file.kind = Some("washout".into());
        file.margins = slf.margins.clone();
        write_atomic(&path, file.to_json().as_bytes(), overwrite)
    }

    fn __repr__(slf: PyRef<'_, Self>) -> String {
        repr("Controller", &slf.as_super().sys)
    }
}

fn method_of(name: Option<&str>) -> PyResult<Option<Method>> {
    name.map(|s| s.parse::<Method>().map_err(core_err)).transpose()
}

fn blocking_of(name: &str) -> PyResult<Blocking> {
    match name {
        "single" => Ok(Blocking::Single),
        "double" => Ok(Blocking::Double),
        _ => Err(input_err(format!(
            "blocking `{name}`: expected \"single\" or \"double\""
        ))),
    }
}

/// A design error as the exception of its kind, with the part of the design it comes from.
fn design_err(e: options::DesignError) -> PyErr {
    let msg = e.to_string();
    if e.error.is_numerical() {
        NumericalError::new_err(msg)
    } else {
        input_err(msg)
    }
}

/// The plant of a design and, for an identified `Model`, its innovation disturbance.
fn plant_of(plant: &Bound<'_, PyAny>) -> PyResult<(washout_core::StateSpace, Option<Disturbance>)> {
    if let Ok(m) = plant.cast::<Model>() {
        let m = m.borrow();
        let dist = m.disturbance();
        return Ok((m.as_super().sys.clone(), dist));
    }
    let s = plant
        .cast::<StateSpace>()
        .map_err(|_| input_err("plant: expected a washout.StateSpace (or a Model from washout.identify)"))?;
    Ok((s.borrow().sys.clone(), None))
}

/// Designs the full-order washout controller of Theorems 1/2 (Remark 1 in discrete time) for
/// `plant`, by the methods of `washout design` with its flags as keywords:
///
/// - `method="poles"` (the default when pole lists are given): A + BF gets `state_poles`,
///   A + LC `observer_poles` (complex, closed under conjugation); the closed loop has exactly
///   these poles;
/// - `method="lqr"` (the default otherwise): F from LQR with Q = state_weight·I +
///   output_weight·CᵀC, R = input_weight·I; L from the Kalman filter with process noise
///   process_noise·I and measurement noise measurement_noise·I;
/// - `method="modal"`: only the lightly damped (below `max_damping`) or unstable modes move,
///   to damping `zeta` or by modal LQR/Kalman; modes within `keep` of z = 1 (s = 0) stay;
/// - `method="h2"`: on an identified `Model` (its `k` and `noise_cov`), F and L minimizing
///   J = var y + effort_weight·var u, single or double blocking zero (`blocking`), inside the
///   experiment's acceptance policy.
///
/// The pole, LQR and modal designs are refused (NumericalError) when numerically ill-posed
/// and warn (`.warnings`) when fragile. Returns a `Controller` with `.f`, `.l`,
/// `.diagnostics` and, for H2, `.h2`.
#[pyfunction]
#[pyo3(signature = (
    plant, state_poles=None, observer_poles=None, *, method=None, state_weight=1.0, output_weight=0.0,
    input_weight=1.0, process_noise=1.0, measurement_noise=1.0, zeta=None, max_damping=None, keep=0.03,
    effort_weight=options::EFFORT_WEIGHT, blocking="single"
))]
#[allow(clippy::too_many_arguments)]
pub fn design(
    py: Python<'_>,
    plant: &Bound<'_, PyAny>,
    state_poles: Option<&Bound<'_, PyAny>>,
    observer_poles: Option<&Bound<'_, PyAny>>,
    method: Option<&str>,
    state_weight: f64,
    output_weight: f64,
    input_weight: f64,
    process_noise: f64,
    measurement_noise: f64,
    zeta: Option<f64>,
    max_damping: Option<f64>,
    keep: f64,
    effort_weight: f64,
    blocking: &str,
) -> PyResult<Py<PyAny>> {
    let (sys, dist) = plant_of(plant)?;
    let mut o = DesignOptions::default();
    o.method = method_of(method)?;
    o.state_poles = state_poles.map(|p| poles(p, "state_poles")).transpose()?;
    o.observer_poles = observer_poles.map(|p| poles(p, "observer_poles")).transpose()?;
    o.state_weight = state_weight;
    o.output_weight = output_weight;
    o.input_weight = input_weight;
    o.process_noise = process_noise;
    o.measurement_noise = measurement_noise;
    o.zeta = zeta;
    o.max_damping = max_damping;
    o.keep = keep;
    o.effort_weight = effort_weight;
    o.blocking = blocking_of(blocking)?;
    let designed = py
        .detach(|| options::design(&sys, dist.as_ref(), &o))
        .map_err(design_err)?;
    let d = &designed.design;
    let h2 = designed.h2.as_ref().map(|h| {
        let c = &h.design.cost;
        H2Report {
            effort_weight: o.effort_weight,
            blocking: blocking.to_string(),
            cost: c.total,
            output_variance: c.output,
            effort_variance: c.effort,
            start: h.design.start.clone(),
            starts: h
                .design
                .starts
                .iter()
                .map(|s| H2Start {
                    name: s.name.clone(),
                    start_cost: s.start_cost.as_ref().map(|c| c.total),
                    cost: s.cost.as_ref().map(|c| c.total),
                    iterations: s.iterations,
                    refused: s.refused.clone(),
                })
                .collect(),
            modal_cost: h.modal.as_ref().ok().map(|c| c.total),
            modal_output_variance: h.modal.as_ref().ok().map(|c| c.output),
            modal_effort_variance: h.modal.as_ref().ok().map(|c| c.effort),
            modal_note: h.modal.as_ref().err().cloned(),
        }
    });
    let c = Controller {
        f: d.f.clone(),
        l: d.l.clone(),
        diagnostics: Some(Diagnostics::from_core(&d.diagnostics)),
        warnings: designed.warnings.clone(),
        method: Some(designed.method.name().to_string()),
        h2,
        margins: Some(MarginRecord::new(
            &d.diagnostics.margins,
            d.diagnostics.peak_gain,
            designed.warnings.clone(),
        )),
    };
    let init = PyClassInitializer::from(StateSpace {
        sys: d.controller.clone(),
    })
    .add_subclass(c);
    Ok(Py::new(py, init)?.into_any())
}

/// Definitions 2/3: does `k` have a steady-state blocking zero, K(0) = 0 (continuous) or
/// K(1) = 0 (discrete)? Judged relative to the controller's size (eqs. 10, 11).
#[pyfunction]
pub fn is_washout(k: PyRef<'_, StateSpace>) -> PyResult<bool> {
    Ok(washout::check(&k.sys).map_err(core_err)?.is_washout)
}

/// The core diagnostics of `plant` with the controller `k`, and F, L when `k` is a Controller
/// designed for a plant of this size.
#[allow(clippy::type_complexity)]
fn loop_of(
    py: Python<'_>,
    plant: &StateSpace,
    k: &Bound<'_, PyAny>,
) -> PyResult<(
    CoreDiagnostics,
    Option<(nalgebra::DMatrix<f64>, nalgebra::DMatrix<f64>)>,
)> {
    let ks = k
        .cast::<StateSpace>()
        .map_err(|_| input_err("k: expected a washout.StateSpace or Controller"))?;
    let gains = k.cast::<Controller>().ok().map(|c| {
        let c = c.get();
        (c.f.clone(), c.l.clone())
    });
    // F and L belong to the plant they were designed for: used only when their shapes fit
    // this one (F is inputs × states, L states × outputs).
    let (n, r, m) = (plant.sys.nstates(), plant.sys.ninputs(), plant.sys.noutputs());
    let gains = gains.filter(|(f, l)| f.shape() == (r, n) && l.shape() == (n, m));
    let (p, kk) = (plant.sys.clone(), ks.borrow().sys.clone());
    let d = py
        .detach(|| washout::diagnostics::diagnose(&p, &kk, gains.as_ref().map(|(f, l)| (f, l))))
        .map_err(core_err)?;
    Ok((d, gains))
}

/// The loop of `plant` with the controller `k` (u = K y): closed-loop poles, blocking-zero
/// residual, controller poles, margins.
#[pyfunction]
pub fn diagnose(py: Python<'_>, plant: PyRef<'_, StateSpace>, k: &Bound<'_, PyAny>) -> PyResult<Diagnostics> {
    Ok(Diagnostics::from_core(&loop_of(py, &plant, k)?.0))
}

/// The verdict of an acceptance policy on a plant and a controller.
#[pyclass(module = "washout", get_all, frozen)]
#[derive(Clone)]
pub struct Assessment {
    /// "numerical" or "apply".
    pub policy: String,
    pub accepted: bool,
    /// Why it is refused (each names the quantity and its size).
    pub rejections: Vec<String>,
    pub warnings: Vec<String>,
}

#[pymethods]
impl Assessment {
    fn __repr__(&self) -> String {
        format!(
            "Assessment(policy={:?}, accepted={}, rejections={:?}, warnings={:?})",
            self.policy,
            if self.accepted { "True" } else { "False" },
            self.rejections,
            self.warnings
        )
    }
}

/// The acceptance policy of `washout design` (`policy="numerical"`: refuse what is numerically
/// wrong, warn when fragile) or the stricter one the experiment and the console apply before a
/// controller acts on the loop (`policy="apply"`: also a modulus margin ≥ 0.3, controller poles
/// inside |z| < 0.995 and a peak gain below 50). `washout=False` drops the blocking-zero check
/// (baselines without one); `keep` adds the warning about moved modes near z = 1.
#[pyfunction]
#[pyo3(signature = (plant, k, policy="apply", *, washout=true, keep=None))]
pub fn assess(
    py: Python<'_>,
    plant: PyRef<'_, StateSpace>,
    k: &Bound<'_, PyAny>,
    policy: &str,
    washout: bool,
    keep: Option<f64>,
) -> PyResult<Assessment> {
    use washout_core::washout::acceptance::{self, Policy};
    let mut p = match policy {
        "numerical" => Policy::numerical(),
        "apply" => Policy::apply(),
        _ => {
            return Err(input_err(format!(
                "policy `{policy}`: expected \"numerical\" or \"apply\""
            )))
        }
    };
    if !washout {
        p = p.without_blocking_zero();
    }
    if let Some(keep) = keep {
        if !(keep.is_finite() && keep >= 0.0) {
            return Err(input_err(format!("keep must be finite and >= 0, got {keep}")));
        }
        p = p.with_keep(keep);
    }
    let (d, gains) = loop_of(py, &plant, k)?;
    let a = acceptance::assess(&plant.sys, &d, gains.as_ref().map(|(f, l)| (f, l)), &p);
    Ok(Assessment {
        policy: policy.to_string(),
        accepted: a.accepted(),
        rejections: a.rejections.iter().map(|r| r.to_string()).collect(),
        warnings: a.warnings.iter().map(|w| w.to_string()).collect(),
    })
}
