//! `washout.identify`, `washout.Model`, `washout.compare`: closed-loop subspace identification
//! (SSARX, paper Section IV.A) with the refinement, automatic choices and validation of
//! `washout identify`, from numpy arrays, and the held-out comparison of `washout compare`.

use crate::convert::{complex_list, count, ident_err, input_err, matrix_unchecked, opt_count, to_numpy};
use crate::lti::{repr, write_atomic, StateSpace};
use numpy::PyArray2;
use pyo3::prelude::*;
use pyo3::types::{PyList, PyTuple};
use washout_core::format::ModelFile;
use washout_core::washout::h2::Disturbance;
use washout_ident::estimate::{self, Estimate, EstimateOptions, Feedthrough};
use washout_ident::pem::{Focus, Status};
use washout_ident::subspace::Method;
use washout_ident::validate::Validation;
use washout_ident::{IoData, Record};

/// What `identify` chose and how the model validates on the estimation data.
#[pyclass(module = "washout", get_all, frozen)]
#[derive(Clone)]
pub struct IdentificationReport {
    pub samples: usize,
    pub experiments: usize,
    pub dt: f64,
    /// "ssarx", "cva" or "moesp".
    pub method: String,
    pub order: usize,
    pub order_choice: String,
    pub past: usize,
    pub past_choice: String,
    pub future: usize,
    pub windows: usize,
    pub canonical_correlations: Vec<f64>,
    /// Whether D was estimated, and why.
    pub feedthrough: bool,
    pub feedthrough_choice: String,
    /// "prediction" or "simulation", and why.
    pub focus: String,
    pub focus_choice: String,
    /// The refinement in words ("none" without it).
    pub refinement: String,
    /// Per output, % on the estimation data (zero initial state).
    pub fit_prediction: Vec<f64>,
    /// Per output, % (NaN for an unstable model).
    pub fit_simulation: Vec<f64>,
    pub model_stable: bool,
    pub predictor_stable: bool,
    pub poles: Vec<num_complex::Complex64>,
    /// Per output, Ljung–Box Q and its 99 % critical value; all within: residual_white.
    pub ljung_box: Vec<(f64, f64)>,
    pub residual_white: bool,
    /// No past input predicts the residual (closed-loop consistency check).
    pub cross_ok: bool,
    /// ±2.576/√N, the band of the residual correlations.
    pub band: f64,
    /// Per output, the residual autocorrelation r_e(τ), τ = 1…lags.
    pub residual_acf: Vec<Vec<f64>>,
    pub warnings: Vec<String>,
}

#[pymethods]
impl IdentificationReport {
    fn __repr__(&self) -> String {
        format!(
            "IdentificationReport(method={:?}, order={}, past={}, future={}, focus={:?}, fit_prediction={:?}, residual_white={})",
            self.method,
            self.order,
            self.past,
            self.future,
            self.focus,
            self.fit_prediction,
            if self.residual_white { "True" } else { "False" }
        )
    }
}

fn focus_name(f: Focus) -> &'static str {
    match f {
        Focus::Prediction => "prediction",
        Focus::Simulation => "simulation",
    }
}

impl IdentificationReport {
    fn new(est: &Estimate, v: &Validation, dt: f64) -> Self {
        let id = &est.subspace;
        let (model, _, _) = est.model();
        let predictor_stable = est.predictor_stable();
        let mut warnings = Vec::new();
        if let Some(rc) = id.input_rcond.filter(|rc| *rc < 1e-8) {
            warnings.push(format!(
                "the input is not persistently exciting of order {} (rcond of its covariance {rc:.1e}); the estimate may be unreliable",
                id.past + id.future
            ));
        }
        let refinement = match &est.refined {
            None => "none: the subspace estimate".to_string(),
            Some(r) => {
                if let Some(w) = &r.feedback_warning {
                    warnings.push(w.clone());
                }
                match &r.status {
                    Status::Kept(why) => format!("kept the subspace model: {why}"),
                    st => format!(
                        "{} focus, {} iterations ({} passes){}",
                        focus_name(r.focus),
                        r.iterations,
                        r.passes,
                        if *st == Status::IterationLimit {
                            ", iteration limit reached"
                        } else {
                            ""
                        }
                    ),
                }
            }
        };
        IdentificationReport {
            samples: v.samples,
            experiments: id.means.len(),
            dt,
            method: match id.method {
                Method::Ssarx => "ssarx",
                Method::Cva => "cva",
                Method::Moesp => "moesp",
            }
            .into(),
            order: id.order,
            order_choice: id.order_choice.explanation.clone(),
            past: id.past,
            past_choice: id.past_choice.explanation.clone(),
            future: id.future,
            windows: id.windows,
            canonical_correlations: id.canonical_correlations.clone(),
            feedthrough: est.feedthrough,
            feedthrough_choice: est.choice.feedthrough.clone(),
            focus: focus_name(est.focus).into(),
            focus_choice: est.choice.focus.clone(),
            refinement,
            fit_prediction: v.fit_prediction.clone(),
            fit_simulation: v.fit_simulation.clone(),
            model_stable: v.model_stable,
            predictor_stable,
            poles: complex_list(&model.poles().unwrap_or_default()),
            ljung_box: v.tests.ljung_box.clone(),
            residual_white: v.tests.residual_white,
            cross_ok: v.tests.cross_ok,
            band: v.tests.band,
            residual_acf: v.tests.residual_acf.clone(),
            warnings,
        }
    }
}

/// An identified innovation model x⁺ = A x + B u + K e, y = C x + D u + e (a `StateSpace`)
/// with its innovation gain `k`, covariance `noise_cov` = E[e eᵀ] and the report.
#[pyclass(module = "washout", extends = StateSpace, frozen)]
pub struct Model {
    k: nalgebra::DMatrix<f64>,
    noise_cov: Option<nalgebra::DMatrix<f64>>,
    #[pyo3(get)]
    report: Option<IdentificationReport>,
}

impl Model {
    /// The innovation disturbance of `design(method="h2")`.
    pub fn disturbance(&self) -> Option<Disturbance> {
        self.noise_cov.as_ref().map(|n| Disturbance {
            k: self.k.clone(),
            noise_cov: n.clone(),
        })
    }

    pub fn from_file(py: Python<'_>, file: ModelFile) -> PyResult<Py<PyAny>> {
        let k = file.k.ok_or_else(|| input_err("a model file needs k"))?;
        let m = Model {
            k,
            noise_cov: file.noise_cov,
            report: None,
        };
        Ok(Py::new(
            py,
            PyClassInitializer::from(StateSpace { sys: file.system }).add_subclass(m),
        )?
        .into_any())
    }
}

#[pymethods]
impl Model {
    /// K, the innovation (Kalman predictor) gain: states × outputs.
    #[getter]
    fn k<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_numpy(py, &self.k)
    }
    /// E[e eᵀ], the innovation covariance (None when beyond the range of doubles).
    #[getter]
    fn noise_cov<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        self.noise_cov.as_ref().map(|n| to_numpy(py, n))
    }

    /// Writes the model file of `washout identify` (with `k` and `noise_cov`).
    #[pyo3(signature = (path, overwrite=false))]
    fn save(slf: PyRef<'_, Self>, path: std::path::PathBuf, overwrite: bool) -> PyResult<()> {
        let mut file = ModelFile::new(slf.as_super().sys.clone());
        file.k = Some(slf.k.clone());
        file.noise_cov = slf.noise_cov.clone();
        write_atomic(&path, file.to_json().as_bytes(), overwrite)
    }

    fn __repr__(slf: PyRef<'_, Self>) -> String {
        repr("Model", &slf.as_super().sys)
    }
}

/// The experiments of `identify`/`compare`: (u, y) arrays or a list of (u, y) pairs.
fn experiments(u: &Bound<'_, PyAny>, y: Option<&Bound<'_, PyAny>>, dt: f64) -> PyResult<Vec<IoData>> {
    let one = |u: &Bound<'_, PyAny>, y: &Bound<'_, PyAny>, i: Option<usize>| -> PyResult<IoData> {
        let name = |s: &str| i.map_or(s.to_string(), |i| format!("experiment {i}: {s}"));
        let y = matrix_unchecked(y, &name("y"), true)?;
        // u with no columns: a time-series model; a 1-D u is one input.
        let u = if u.is_none() {
            nalgebra::DMatrix::zeros(y.nrows(), 0)
        } else {
            matrix_unchecked(u, &name("u"), true)?
        };
        IoData::new(u, y, dt).map_err(|e| match i {
            Some(i) => input_err(format!("experiment {i}: {e}")),
            None => ident_err(e),
        })
    };
    match y {
        Some(y) => Ok(vec![one(u, y, None)?]),
        None => {
            let list = u
                .cast::<PyList>()
                .map_err(|_| input_err("give u and y, or a list of (u, y) pairs as the first argument"))?;
            if list.is_empty() {
                return Err(input_err("the list of experiments is empty"));
            }
            list.iter()
                .enumerate()
                .map(|(i, pair)| {
                    let pair = pair
                        .cast::<PyTuple>()
                        .ok()
                        .filter(|t| t.len() == 2)
                        .ok_or_else(|| input_err(format!("experiment {i}: expected a (u, y) pair")))?;
                    one(&pair.get_item(0)?, &pair.get_item(1)?, Some(i))
                })
                .collect()
        }
    }
}

/// Closed-loop subspace identification of an innovation model x⁺ = A x + B u + K e,
/// y = C x + D u + e: SSARX (Jansson 2003; the paper's Section IV.A, consistent on data
/// recorded while a controller runs) by default, `method="cva"`/`"moesp"` as open-loop
/// comparators; as `washout identify` does it.
///
/// `u` of shape (N, r) and `y` of shape (N, m) (1-D arrays: one channel; `u=None`: a
/// time-series model), or a list of (u, y) pairs as `u` for separate experiments. `order`
/// (else chosen on held-out data from the canonical correlations, up to `max_order`),
/// `past`/`future` horizons (else chosen from the data), `dt` in seconds; `feedthrough`
/// True/False estimates D or sets D = 0 (None: chosen from the data); `refine="pem"` refines
/// by prediction-error minimization with `focus` "prediction" (closed-loop data), "simulation"
/// (open-loop) or "auto"; `holdout` is the fraction of a single record held out for the
/// automatic choices; `ridge` regularizes the least squares; `max_order` (default 10) bounds the
/// automatic order; `lags` (default 25) are those of the residual tests. Returns a `Model` with `.k`, `.noise_cov` and `.report`.
#[pyfunction]
#[pyo3(signature = (
    u, y=None, order=None, past=None, future=None, dt=1.0, method="ssarx", *, feedthrough=None,
    focus="auto", refine="pem", holdout=1.0/3.0, ridge=0.0, max_order=None, lags=None
))]
#[allow(clippy::too_many_arguments)]
pub fn identify(
    py: Python<'_>,
    u: &Bound<'_, PyAny>,
    y: Option<&Bound<'_, PyAny>>,
    order: Option<&Bound<'_, PyAny>>,
    past: Option<&Bound<'_, PyAny>>,
    future: Option<&Bound<'_, PyAny>>,
    dt: f64,
    method: &str,
    feedthrough: Option<bool>,
    focus: &str,
    refine: &str,
    holdout: f64,
    ridge: f64,
    max_order: Option<&Bound<'_, PyAny>>,
    lags: Option<&Bound<'_, PyAny>>,
) -> PyResult<Py<PyAny>> {
    let (order, past, future) = (
        opt_count(order, "order")?,
        opt_count(past, "past")?,
        opt_count(future, "future")?,
    );
    let max_order = opt_count(max_order, "max_order")?.unwrap_or(10);
    let lags = opt_count(lags, "lags")?.unwrap_or(25);
    let mut opts = EstimateOptions::default();
    opts.subspace.method = match method {
        "ssarx" => Method::Ssarx,
        "cva" => Method::Cva,
        "moesp" => Method::Moesp,
        _ => {
            return Err(input_err(format!(
                "method `{method}`: expected \"ssarx\", \"cva\" or \"moesp\""
            )))
        }
    };
    opts.subspace.order = order;
    opts.subspace.past = past;
    opts.subspace.future = future;
    opts.subspace.ridge = ridge;
    opts.subspace.max_order = max_order;
    opts.feedthrough = match feedthrough {
        None => Feedthrough::Auto,
        Some(true) => Feedthrough::Estimate,
        Some(false) => Feedthrough::Zero,
    };
    opts.focus = match focus {
        "auto" => None,
        "prediction" => Some(Focus::Prediction),
        "simulation" => Some(Focus::Simulation),
        _ => {
            return Err(input_err(format!(
                "focus `{focus}`: expected \"auto\", \"prediction\" or \"simulation\""
            )))
        }
    };
    opts.refine = match refine {
        "pem" => true,
        "none" => false,
        _ => return Err(input_err(format!("refine `{refine}`: expected \"pem\" or \"none\""))),
    };
    opts.holdout = holdout;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(input_err(format!("dt must be finite and > 0, got {dt}")));
    }
    if !(ridge.is_finite() && ridge >= 0.0) {
        return Err(input_err(format!("ridge must be finite and >= 0, got {ridge}")));
    }
    let record = experiments(u, y, dt)?;
    let record = washout_ident::record::Experiments::new(record).map_err(ident_err)?;
    let (m, r) = record.channels();
    washout_ident::subspace::check_options(m, r, &opts.subspace).map_err(ident_err)?;
    washout_ident::validate::check_lags(lags).map_err(ident_err)?;
    let (est, v) = py
        .detach(|| {
            let est = estimate::estimate(&record, dt, &opts)?;
            let v = est.validation(&record, lags, estimate::REPORT_TAIL)?;
            Ok::<_, washout_ident::IdentError>((est, v))
        })
        .map_err(ident_err)?;
    let report = IdentificationReport::new(&est, &v, dt);
    let (model, k, _) = est.model();
    let m = Model {
        k: k.clone(),
        noise_cov: est.representable_noise_cov().cloned(),
        report: Some(report),
    };
    Ok(Py::new(
        py,
        PyClassInitializer::from(StateSpace { sys: model.clone() }).add_subclass(m),
    )?
    .into_any())
}

/// The comparison of a model with (held-out) data: `washout compare`'s fits and residual tests.
#[pyclass(module = "washout", get_all, frozen)]
#[derive(Clone)]
pub struct Comparison {
    pub samples: usize,
    pub lengths: Vec<usize>,
    /// ρ(A) and ρ(A − KC).
    pub spectral_radius: f64,
    pub model_stable: bool,
    pub predictor_spectral_radius: f64,
    pub predictor_stable: bool,
    /// Per output, % of the free run from the estimated initial state (None: unstable model).
    pub simulation_fit: Vec<Option<f64>>,
    /// {K: per output, % of the K-step prediction} for each horizon asked.
    pub prediction_fit: std::collections::BTreeMap<usize, Vec<Option<f64>>>,
    pub residual_white: Option<bool>,
    pub cross_ok: Option<bool>,
    pub ljung_box: Option<Vec<(f64, f64)>>,
}

#[pymethods]
impl Comparison {
    fn __repr__(&self) -> String {
        let fits = |f: &[Option<f64>]| {
            let items: Vec<String> = f
                .iter()
                .map(|v| v.map_or("None".into(), |v| format!("{v:.2}")))
                .collect();
            format!("[{}]", items.join(", "))
        };
        let pred: Vec<String> = self
            .prediction_fit
            .iter()
            .map(|(h, f)| format!("{h}: {}", fits(f)))
            .collect();
        format!(
            "Comparison(samples={}, simulation_fit={}, prediction_fit={{{}}})",
            self.samples,
            fits(&self.simulation_fit),
            pred.join(", ")
        )
    }
}

/// Validates `model` on data it was not estimated from (`washout compare`): u, y arrays or a
/// list of (u, y) pairs; K-step prediction fits for each of `horizons`, the free-run fit and
/// the residual tests (`horizons` default [1], `lags` default 25). A `Model`'s K is used; for
/// any other StateSpace K = 0.
#[pyfunction]
#[pyo3(signature = (model, u, y=None, horizons=None, lags=None))]
pub fn compare(
    py: Python<'_>,
    model: &Bound<'_, PyAny>,
    u: &Bound<'_, PyAny>,
    y: Option<&Bound<'_, PyAny>>,
    horizons: Option<Vec<Bound<'_, PyAny>>>,
    lags: Option<&Bound<'_, PyAny>>,
) -> PyResult<Comparison> {
    let horizons = match horizons {
        None => vec![1],
        Some(h) => h.iter().map(|k| count(k, "horizons")).collect::<PyResult<_>>()?,
    };
    let lags = opt_count(lags, "lags")?.unwrap_or(25);
    let base = model
        .cast::<StateSpace>()
        .map_err(|_| input_err("model: expected a washout.StateSpace or Model"))?;
    let sys = base.borrow().sys.clone();
    let k = model.cast::<Model>().ok().map(|m| m.get().k.clone());
    let dt = sys
        .dt()
        .ok_or_else(|| input_err("compare needs a discrete-time model"))?;
    let record = washout_ident::record::Experiments::new(experiments(u, y, dt)?).map_err(ident_err)?;
    let opts = washout_ident::compare::CompareOptions {
        horizons,
        lags,
        ..Default::default()
    };
    let c = py
        .detach(|| washout_ident::compare::compare(&sys, k.as_ref(), &record, &opts))
        .map_err(ident_err)?;
    Ok(Comparison {
        samples: c.samples,
        lengths: c.lengths.clone(),
        spectral_radius: c.spectral_radius,
        model_stable: c.model_stable,
        predictor_spectral_radius: c.predictor_spectral_radius,
        predictor_stable: c.predictor_stable,
        simulation_fit: c.simulation_fit.clone(),
        prediction_fit: c.prediction_fit.iter().map(|h| (h.horizon, h.fit.clone())).collect(),
        residual_white: c.residuals.as_ref().map(|t| t.residual_white),
        cross_ok: c.residuals.as_ref().map(|t| t.cross_ok),
        ljung_box: c.residuals.as_ref().map(|t| t.ljung_box.clone()),
    })
}
