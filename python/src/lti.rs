//! `washout.StateSpace`: x⁺ = A x + B u, y = C x + D u (ẋ = … in continuous time), its poles,
//! steady-state gain, frequency response and simulation, the model file and python-control.

use crate::convert::{complex_list, core_err, input_err, matrix, to_numpy};
use crate::design::Controller;
use crate::ident::Model;
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3};
use pyo3::prelude::*;
use std::path::{Path, PathBuf};
use washout_core::format::ModelFile;
use washout_core::{Domain, C64};

/// A linear time-invariant system x⁺ = A x + B u, y = C x + D u with sampling time `dt`
/// seconds, or ẋ = A x + B u, y = C x + D u when `dt` is None (paper eq. 1 / Section III).
#[pyclass(module = "washout", subclass)]
#[derive(Clone)]
pub struct StateSpace {
    pub sys: washout_core::StateSpace,
}

impl StateSpace {
    pub fn domain(dt: Option<f64>) -> PyResult<Domain> {
        match dt {
            None => Ok(Domain::Continuous),
            Some(dt) => Domain::discrete(dt).map_err(core_err),
        }
    }
}

#[pymethods]
impl StateSpace {
    #[new]
    #[pyo3(signature = (a, b, c, d, dt=None))]
    fn new(
        a: &Bound<'_, PyAny>,
        b: &Bound<'_, PyAny>,
        c: &Bound<'_, PyAny>,
        d: &Bound<'_, PyAny>,
        dt: Option<f64>,
    ) -> PyResult<Self> {
        let sys = washout_core::StateSpace::new(
            matrix(a, "a", false)?,
            matrix(b, "b", true)?,
            matrix(c, "c", false)?,
            matrix(d, "d", false)?,
            Self::domain(dt)?,
        )
        .map_err(core_err)?;
        Ok(StateSpace { sys })
    }

    #[getter]
    fn a<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_numpy(py, self.sys.a())
    }
    #[getter]
    fn b<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_numpy(py, self.sys.b())
    }
    #[getter]
    fn c<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_numpy(py, self.sys.c())
    }
    #[getter]
    fn d<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        to_numpy(py, self.sys.d())
    }
    /// Sampling time in seconds, None for continuous time.
    #[getter]
    fn dt(&self) -> Option<f64> {
        self.sys.dt()
    }
    #[getter]
    fn nstates(&self) -> usize {
        self.sys.nstates()
    }
    #[getter]
    fn ninputs(&self) -> usize {
        self.sys.ninputs()
    }
    #[getter]
    fn noutputs(&self) -> usize {
        self.sys.noutputs()
    }

    /// The poles: the eigenvalues of A, sorted.
    fn poles<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<num_complex::Complex64>>> {
        let p = self.sys.poles().map_err(core_err)?;
        Ok(complex_list(&p).into_pyarray(py))
    }

    /// Asymptotic stability (all poles in the open left half plane / inside the unit circle).
    fn is_stable(&self) -> PyResult<bool> {
        self.sys.is_stable().map_err(core_err)
    }

    /// The steady-state gain P(0) (continuous time) or P(1) (discrete time), the quantity
    /// Definitions 2/3 ask to vanish for a controller.
    fn dc_gain<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(to_numpy(py, &self.sys.dc_gain().map_err(core_err)?))
    }

    /// The frequency response at the angular frequencies `w` (rad/s): P(jω) or P(e^{jω dt}),
    /// an array of shape (outputs, inputs, len(w)) as python-control's.
    fn freqresp<'py>(
        &self,
        py: Python<'py>,
        w: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray3<num_complex::Complex64>>> {
        let w: Vec<f64> = matrix(w, "w", true)?.iter().copied().collect();
        if let Some(bad) = w.iter().find(|x| !x.is_finite()) {
            return Err(input_err(format!("w: frequencies must be finite, got {bad}")));
        }
        let (m, r) = (self.sys.noutputs(), self.sys.ninputs());
        let mut out = Array3::<num_complex::Complex64>::zeros((m, r, w.len()));
        for (k, g) in self.sys.freqresp_grid(&w).map_err(core_err)?.into_iter().enumerate() {
            let g = g.map_err(core_err)?;
            for i in 0..m {
                for j in 0..r {
                    let z: C64 = g[(i, j)];
                    out[(i, j, k)] = num_complex::Complex64::new(z.re, z.im);
                }
            }
        }
        Ok(out.into_pyarray(py))
    }

    /// Simulates a discrete-time system for the input `u` (shape (N, inputs); a 1-D array for
    /// one input) from the state `x0` (zero when None); returns y of shape (N, outputs).
    #[pyo3(signature = (u, x0=None))]
    fn simulate<'py>(
        &self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        x0: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let u = matrix(u, "u", true)?;
        let x0 = x0
            .map(|x| matrix(x, "x0", true).map(|m| nalgebra::DVector::from_iterator(m.len(), m.iter().copied())))
            .transpose()?;
        let (y, _) = py.detach(|| self.sys.simulate(&u, x0.as_ref())).map_err(core_err)?;
        Ok(to_numpy(py, &y))
    }

    /// Reads a model or controller file (the JSON the command line writes): a `Controller`
    /// when it holds F and L, a `Model` when it holds the innovation gain `k`, else a
    /// `StateSpace`.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Py<PyAny>> {
        let file = read_model(&path)?;
        if file.f.is_some() && file.l.is_some() {
            return Controller::from_file(py, file);
        }
        if file.k.is_some() {
            return Model::from_file(py, file);
        }
        Ok(Py::new(py, StateSpace { sys: file.system })?.into_any())
    }

    /// Writes the JSON of the command line, at full precision, all or nothing; an existing
    /// file is replaced only with `overwrite=True`.
    #[pyo3(signature = (path, overwrite=false))]
    fn save(&self, path: PathBuf, overwrite: bool) -> PyResult<()> {
        write_atomic(&path, ModelFile::new(self.sys.clone()).to_json().as_bytes(), overwrite)
    }

    /// From a python-control `StateSpace` (`dt` 0 or None: continuous time; a sampling time in
    /// seconds: discrete time).
    #[staticmethod]
    fn from_control(sys: &Bound<'_, PyAny>) -> PyResult<Self> {
        let get = |name: &str| {
            sys.getattr(name).map_err(|_| {
                input_err(format!(
                    "from_control: the object has no `{name}` (a python-control StateSpace has A, B, C, D, dt)"
                ))
            })
        };
        let dt_obj = get("dt")?;
        let dt = if dt_obj.is_none() {
            None
        } else if dt_obj.is_instance_of::<pyo3::types::PyBool>() {
            if dt_obj.extract::<bool>()? {
                return Err(input_err("from_control: dt = True (discrete, sampling time unspecified): give the system a sampling time in seconds"));
            }
            None
        } else {
            let dt: f64 = dt_obj
                .extract()
                .map_err(|_| input_err("from_control: dt is not a number"))?;
            (dt != 0.0).then_some(dt)
        };
        Self::new(&get("A")?, &get("B")?, &get("C")?, &get("D")?, dt)
    }

    /// As a python-control `StateSpace` (needs the `control` package).
    fn to_control(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let control = py
            .import("control")
            .map_err(|e| pyo3::exceptions::PyImportError::new_err(format!("to_control needs python-control ({e})")))?;
        let dt = self.sys.dt().unwrap_or(0.0);
        Ok(control
            .call_method1("ss", (self.a(py), self.b(py), self.c(py), self.d(py), dt))?
            .unbind())
    }

    fn __repr__(&self) -> String {
        repr("StateSpace", &self.sys)
    }
}

pub fn repr(name: &str, sys: &washout_core::StateSpace) -> String {
    let dt = sys.dt().map_or("None".to_string(), |dt| dt.to_string());
    format!(
        "{name}(states={}, inputs={}, outputs={}, dt={dt})",
        sys.nstates(),
        sys.ninputs(),
        sys.noutputs()
    )
}

/// Reads a model file with the limits of the command line (a regular file, at most
/// `MAX_FILE_BYTES`, counted while reading).
pub fn read_model(path: &Path) -> PyResult<ModelFile> {
    use std::io::Read;
    let cannot = |e: std::io::Error| input_err(format!("cannot read {}: {e}", path.display()));
    let meta = std::fs::metadata(path).map_err(cannot)?;
    if !meta.is_file() {
        return Err(input_err(format!("{}: not a regular file", path.display())));
    }
    let limit = washout_core::format::MAX_FILE_BYTES;
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .map_err(cannot)?
        .take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(cannot)?;
    if bytes.len() as u64 > limit {
        return Err(input_err(format!(
            "{}: more than {limit} bytes, more than a model file may have",
            path.display()
        )));
    }
    let text = String::from_utf8(bytes).map_err(|_| input_err(format!("{}: not UTF-8 text", path.display())))?;
    ModelFile::from_json(&text).map_err(|e| input_err(format!("{}: {e}", path.display())))
}

/// Writes `bytes` to `path` all or nothing: a temporary file beside it (a name of this
/// process, a counter and the clock, created exclusively), synced, then renamed over the name
/// (`overwrite`) or hard-linked to it, which fails when the name exists; the folder is synced.
pub fn write_atomic(path: &Path, bytes: &[u8], overwrite: bool) -> PyResult<()> {
    use std::io::Write;
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let exists = || input_err(format!("{} exists (pass overwrite=True to replace it)", path.display()));
    let io = |e: std::io::Error| input_err(format!("cannot write {}: {e}", path.display()));
    if !overwrite && std::fs::symlink_metadata(path).is_ok() {
        return Err(exists());
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| input_err(format!("{}: not a file name", path.display())))?;
    let (tmp, mut file) = (0..16)
        .find_map(|_| {
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.subsec_nanos());
            let tmp = dir.join(format!(
                ".{}.tmp-{}-{}-{nanos}",
                name.to_string_lossy(),
                std::process::id(),
                COUNTER.fetch_add(1, Ordering::Relaxed)
            ));
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp) {
                Ok(f) => Some(Ok((tmp, f))),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => None,
                Err(e) => Some(Err(e)),
            }
        })
        .unwrap_or_else(|| Err(std::io::Error::other("no free temporary name")))
        .map_err(io)?;
    let written = file.write_all(bytes).and_then(|_| file.sync_all());
    drop(file);
    let placed = written.and_then(|_| {
        if overwrite {
            std::fs::rename(&tmp, path)
        } else {
            std::fs::hard_link(&tmp, path).and_then(|_| std::fs::remove_file(&tmp))
        }
    });
    if let Err(e) = placed {
        let _ = std::fs::remove_file(&tmp);
        return Err(match e.kind() {
            std::io::ErrorKind::AlreadyExists if !overwrite => exists(),
            _ => io(e),
        });
    }
    // The new name is durable once the folder is synced (a no-op where folders cannot be).
    if let Ok(d) = std::fs::File::open(&dir) {
        let _ = d.sync_all();
    }
    Ok(())
}
