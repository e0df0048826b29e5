//! `washout.Runtime`: the controller at the sampling rate, as `washout_core::runtime` runs it
//! in the console and the C ABI (no allocation in the core's step; bumpless fades).

use crate::convert::{core_err, input_err};
use crate::lti::StateSpace;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use washout_core::runtime::ControllerRuntime;

/// The status after the last step.
#[pyclass(module = "washout", get_all, frozen)]
#[derive(Clone, Copy)]
pub struct Status {
    /// The last measurement was not finite: u was set to 0 and the state re-initialized.
    pub fault: bool,
    /// The output gain applied (0 off, 1 on, in between while fading).
    pub gain: f64,
    /// Faulty samples since construction.
    pub faults: u64,
    /// Whether support is switched on (the gain is fading towards 1).
    pub support: bool,
}

#[pymethods]
impl Status {
    fn __repr__(&self) -> String {
        let b = |v: bool| if v { "True" } else { "False" };
        format!(
            "Status(fault={}, gain={}, faults={}, support={})",
            b(self.fault),
            self.gain,
            self.faults,
            b(self.support)
        )
    }
}

/// A discrete-time controller u = K y run one sample at a time: `step(y) -> u`, support
/// switched on and off with raised-cosine fades of `fade_s` seconds (bumpless: the state is
/// initialized so that u starts at 0), u = 0 on a non-finite measurement.
#[pyclass(module = "washout")]
pub struct Runtime {
    rt: ControllerRuntime,
    y: Vec<f64>,
}

#[pymethods]
impl Runtime {
    #[new]
    #[pyo3(signature = (controller, fade_s=1.0))]
    fn new(controller: PyRef<'_, StateSpace>, fade_s: f64) -> PyResult<Self> {
        let rt = ControllerRuntime::new(&controller.sys, fade_s).map_err(core_err)?;
        let y = vec![0.0; rt.ninputs()];
        Ok(Runtime { rt, y })
    }

    /// Switches support on (fade in) or off (fade out).
    fn set_support(&mut self, on: bool) {
        self.rt.set_support(on);
    }

    /// Changes the fade time (seconds, ≥ 0).
    fn set_fade(&mut self, fade_s: f64) -> PyResult<()> {
        self.rt.set_fade(fade_s).map_err(core_err)
    }

    /// Zeroes the controller state.
    fn reset(&mut self) {
        self.rt.reset();
    }

    /// One sample: the measurement y (a float for one measurement, else a sequence or array
    /// of length `ninputs`) → the support input u (an array of length `noutputs`).
    fn step<'py>(&mut self, py: Python<'py>, y: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let n = self.y.len();
        let wrong = |got: usize| input_err(format!("y: the controller takes {n} measurements, got {got}"));
        // Cheapest first: a float64 array is copied as it is (no conversion, no failed
        // extraction on the way), a Python float or number is one measurement, anything else
        // is read as a sequence.
        if let Ok(a) = y.cast::<PyArray1<f64>>() {
            let a = a.readonly();
            let a = a.as_array();
            if a.len() != n {
                return Err(wrong(a.len()));
            }
            self.y.iter_mut().zip(a.iter()).for_each(|(d, s)| *d = *s);
        } else if let Ok(v) = y.extract::<f64>() {
            if n != 1 {
                return Err(wrong(1));
            }
            self.y[0] = v;
        } else {
            let v: Vec<f64> = y
                .extract()
                .map_err(|_| input_err("y: expected a float or a 1-D sequence of floats"))?;
            if v.len() != n {
                return Err(wrong(v.len()));
            }
            self.y.copy_from_slice(&v);
        }
        let u = self.rt.step(&self.y).map_err(core_err)?;
        Ok(PyArray1::from_slice(py, u))
    }

    /// The status after the last step.
    #[getter]
    fn status(&self) -> Status {
        let s = self.rt.status();
        Status {
            fault: s.fault,
            gain: s.gain,
            faults: s.faults,
            support: self.rt.support(),
        }
    }

    /// Measurements per step (the controller's inputs, the plant's outputs).
    #[getter]
    fn ninputs(&self) -> usize {
        self.rt.ninputs()
    }
    /// Support inputs per step.
    #[getter]
    fn noutputs(&self) -> usize {
        self.rt.noutputs()
    }
}
