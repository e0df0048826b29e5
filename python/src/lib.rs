//! The native module `washout._washout` behind the `washout` Python package: a thin shell over
//! `washout-core` (models, the washout design of Theorems 1/2 and Remark 1 by the methods of
//! `washout design`, diagnostics, the real-time runtime), `washout-ident` (SSARX with the
//! refinement and validation of `washout identify`, `washout compare`) and `washout-sim` (the
//! paper's Section V manual control system), taking and returning numpy arrays. Errors become
//! `washout.InputError` (a `ValueError`) for bad input and `washout.NumericalError` (an
//! `ArithmeticError`) when the mathematics says no, with the command line's messages; nothing
//! panics across the boundary (a Rust panic would surface as pyo3's `PanicException`).

mod convert;
mod design;
mod ident;
mod lti;
mod runtime;
mod sim;

use pyo3::prelude::*;

#[pymodule]
fn _washout(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<lti::StateSpace>()?;
    m.add_class::<design::Controller>()?;
    m.add_class::<design::Diagnostics>()?;
    m.add_class::<design::H2Report>()?;
    m.add_class::<design::Assessment>()?;
    m.add_class::<design::H2Start>()?;
    m.add_class::<ident::Model>()?;
    m.add_class::<ident::IdentificationReport>()?;
    m.add_class::<ident::Comparison>()?;
    m.add_class::<runtime::Runtime>()?;
    m.add_class::<runtime::Status>()?;
    m.add_class::<sim::ManualControlSystem>()?;
    m.add_function(wrap_pyfunction!(design::design, m)?)?;
    m.add_function(wrap_pyfunction!(design::is_washout, m)?)?;
    m.add_function(wrap_pyfunction!(design::diagnose, m)?)?;
    m.add_function(wrap_pyfunction!(design::assess, m)?)?;
    m.add_function(wrap_pyfunction!(ident::identify, m)?)?;
    m.add_function(wrap_pyfunction!(ident::compare, m)?)?;
    m.add("InputError", m.py().get_type::<convert::InputError>())?;
    m.add("NumericalError", m.py().get_type::<convert::NumericalError>())?;
    m.add("EFFORT_WEIGHT", washout_core::washout::options::EFFORT_WEIGHT)?;
    Ok(())
}
