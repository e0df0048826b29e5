//! numpy ↔ nalgebra and the two exception types (the command line's exit statuses 2 and 1).

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{PyArithmeticError, PyValueError};
use pyo3::prelude::*;
use washout_core::Error;

create_exception!(
    _washout,
    InputError,
    PyValueError,
    "Bad input: the numbers, arrays or files given cannot be used (the command line's exit status 2)."
);
create_exception!(
    _washout,
    NumericalError,
    PyArithmeticError,
    "The mathematics says no: no washout controller exists, a design is refused, an iteration failed (exit status 1)."
);

/// A core error as the Python exception of its kind.
pub fn core_err(e: Error) -> PyErr {
    // Values from Python are checked finite on the way in (`matrix`, `poles`), so a NaN the
    // core reports is an overflow in the computation, as for the command line.
    if e.is_numerical() {
        NumericalError::new_err(e.to_string())
    } else {
        InputError::new_err(e.to_string())
    }
}

/// An identification error: a singular covariance is the mathematics saying no; everything
/// else is about the input; core errors keep their own kind.
pub fn ident_err(e: washout_ident::IdentError) -> PyErr {
    match e {
        washout_ident::IdentError::Core(c) => core_err(c),
        e if e.is_numerical() => NumericalError::new_err(e.to_string()),
        e => InputError::new_err(e.to_string()),
    }
}

pub fn input_err(message: impl Into<String>) -> PyErr {
    InputError::new_err(message.into())
}

/// Any array-like of numbers as a matrix: a 2-D array as it is, a 1-D one as a column
/// (`vector_as_column`) or a row, a scalar as 1×1. Named in errors.
pub fn matrix(obj: &Bound<'_, PyAny>, name: &str, vector_as_column: bool) -> PyResult<nalgebra::DMatrix<f64>> {
    let m = matrix_unchecked(obj, name, vector_as_column)?;
    if let Some((i, j)) = (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| (i, j)))
        .find(|&(i, j)| !m[(i, j)].is_finite())
    {
        return Err(input_err(format!(
            "non-finite value (NaN or Inf) in {name} at row {i}, column {j}: {}",
            m[(i, j)]
        )));
    }
    Ok(m)
}

/// [`matrix`] without the finiteness check, for data whose reader names the channel and the
/// sample of a non-finite value itself.
pub fn matrix_unchecked(
    obj: &Bound<'_, PyAny>,
    name: &str,
    vector_as_column: bool,
) -> PyResult<nalgebra::DMatrix<f64>> {
    let np = obj.py().import("numpy")?;
    let arr = np
        .call_method1("asarray", (obj, "float64"))
        .map_err(|e| input_err(format!("{name}: not an array of numbers ({e})")))?;
    let ndim: usize = arr.getattr("ndim")?.extract()?;
    let arr = match ndim {
        0 => arr.call_method1("reshape", ((1, 1),))?,
        1 if vector_as_column => arr.call_method1("reshape", ((-1, 1),))?,
        1 => arr.call_method1("reshape", ((1, -1),))?,
        2 => arr,
        d => return Err(input_err(format!("{name}: expected at most 2 dimensions, got {d}"))),
    };
    let a: PyReadonlyArray2<'_, f64> = arr.extract()?;
    Ok(from_numpy(&a))
}

/// Refuses NaN and ±∞ in what the user gives (bad input, unlike a NaN the core computes).
pub fn finite(values: impl IntoIterator<Item = f64>, name: &str) -> PyResult<()> {
    match values.into_iter().find(|v| !v.is_finite()) {
        Some(v) => Err(input_err(format!("non-finite value (NaN or Inf) in {name}: {v}"))),
        None => Ok(()),
    }
}

/// A non-negative integer setting, named in the error (pyo3 alone would raise OverflowError,
/// an ArithmeticError, for a negative one).
pub fn unsigned(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<u64> {
    if let Ok(v) = obj.extract::<u64>() {
        return Ok(v);
    }
    match obj.extract::<i64>() {
        Ok(v) => Err(input_err(format!("{name} must be >= 0, got {v}"))),
        Err(_) => Err(input_err(format!("{name} must be a non-negative integer, got {obj}"))),
    }
}

/// [`unsigned`] as a count (`usize`).
pub fn count(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<usize> {
    let v = unsigned(obj, name)?;
    usize::try_from(v).map_err(|_| input_err(format!("{name} is too large: {v}")))
}

/// An optional count.
pub fn opt_count(obj: Option<&Bound<'_, PyAny>>, name: &str) -> PyResult<Option<usize>> {
    obj.filter(|o| !o.is_none()).map(|o| count(o, name)).transpose()
}

pub fn from_numpy(a: &PyReadonlyArray2<'_, f64>) -> nalgebra::DMatrix<f64> {
    let v = a.as_array();
    let (r, c) = (a.shape()[0], a.shape()[1]);
    match v.as_slice() {
        // C order: row-major rows straight into nalgebra's column-major storage.
        Some(s) => nalgebra::DMatrix::from_row_slice(r, c, s),
        None => nalgebra::DMatrix::from_fn(r, c, |i, j| v[(i, j)]),
    }
}

pub fn to_numpy<'py>(py: Python<'py>, m: &nalgebra::DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

pub fn complex(z: washout_core::C64) -> num_complex::Complex64 {
    num_complex::Complex64::new(z.re, z.im)
}

pub fn complex_list(v: &[washout_core::C64]) -> Vec<num_complex::Complex64> {
    v.iter().copied().map(complex).collect()
}

/// A sequence of complex numbers (or reals) as poles.
pub fn poles(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<washout_core::C64>> {
    let np = obj.py().import("numpy")?;
    let arr = np
        .call_method1("asarray", (obj, "complex128"))
        .and_then(|a| a.call_method1("reshape", (-1,)))
        .map_err(|e| input_err(format!("{name}: not a list of numbers ({e})")))?;
    let v: Vec<num_complex::Complex64> = arr.call_method0("tolist")?.extract()?;
    finite(v.iter().flat_map(|z| [z.re, z.im]), name)?;
    Ok(v.into_iter().map(|z| washout_core::C64::new(z.re, z.im)).collect())
}
