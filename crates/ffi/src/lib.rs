//! # washout-ffi
//!
//! The C ABI of washout, for the loops where support controllers actually run (real-time
//! threads, S-functions, firmware): a washout controller loaded from the JSON file of
//! `washout design`, or built from its matrices, stepped once per sample by
//! [`washout_core::runtime::ControllerRuntime`] (u = Ĉ w + D̂ y, w ← Â w + B̂ y, bumpless
//! engagement from the washout steady state, raised-cosine fades, u = 0 on a non-finite
//! measurement).
//!
//! The header `include/washout.h` is generated from this file by cbindgen and committed; a
//! test checks that it is up to date (`WASHOUT_BLESS=1 cargo test -p washout-ffi` rewrites
//! it). Rules, as the header states them:
//!
//! * Every function checks its pointers; none unwinds into C (each body runs under
//!   `catch_unwind`, and a panic becomes an error return).
//! * `washout_controller_step` does not allocate.
//! * A controller is not thread-safe: one thread at a time may call functions on it (moving
//!   it between threads is fine). Distinct controllers are independent.

use std::ffi::{c_char, c_int, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};
use washout_core::format::ModelFile;
use washout_core::runtime::ControllerRuntime;
use washout_core::{Domain, StateSpace};

/// The longest controller file read (the CLI's model-file limit).
const MAX_FILE_BYTES: u64 = washout_core::format::MAX_FILE_BYTES;

/// A running washout controller (opaque).
#[allow(non_camel_case_types)]
pub struct washout_controller {
    runtime: ControllerRuntime,
}

/// Copies `msg` into the caller's buffer `err` of `err_len` bytes, truncated at a character
/// boundary and NUL-terminated (nothing when `err` is NULL or `err_len` is 0).
fn report(err: *mut c_char, err_len: usize, msg: &str) {
    if err.is_null() || err_len == 0 {
        return;
    }
    let mut n = msg.len().min(err_len - 1);
    while !msg.is_char_boundary(n) {
        n -= 1;
    }
    // SAFETY: the caller guarantees `err` points to `err_len` writable bytes; n < err_len.
    unsafe {
        std::ptr::copy_nonoverlapping(msg.as_ptr(), err.cast::<u8>(), n);
        *err.add(n) = 0;
    }
}

/// Runs `f`, turning an error or a panic into NULL and a message.
fn construct(
    err: *mut c_char,
    err_len: usize,
    f: impl FnOnce() -> Result<ControllerRuntime, String>,
) -> *mut washout_controller {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(runtime)) => Box::into_raw(Box::new(washout_controller { runtime })),
        Ok(Err(msg)) => {
            report(err, err_len, &msg);
            std::ptr::null_mut()
        }
        Err(_) => {
            report(err, err_len, "internal error (a bug in washout; please report it)");
            std::ptr::null_mut()
        }
    }
}

/// The runtime of a discrete-time controller with a 1 s fade.
fn runtime(controller: &StateSpace) -> Result<ControllerRuntime, String> {
    if controller.dt().is_none() {
        return Err("the controller is continuous-time (no dt); the runtime needs a discrete-time one".into());
    }
    ControllerRuntime::new(controller, 1.0).map_err(|e| e.to_string())
}

fn load(path: *const c_char) -> Result<ControllerRuntime, String> {
    use std::io::Read as _;
    if path.is_null() {
        return Err("json_path is NULL".into());
    }
    // SAFETY: the caller passes a NUL-terminated string.
    let path = unsafe { CStr::from_ptr(path) };
    let path = std::path::Path::new(path.to_str().map_err(|_| "json_path is not UTF-8".to_string())?);
    let shown = path.display();
    let meta = std::fs::metadata(path).map_err(|e| format!("cannot read {shown}: {e}"))?;
    if !meta.is_file() {
        return Err(format!("{shown} is not a regular file"));
    }
    let mut text = String::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_FILE_BYTES + 1).read_to_string(&mut text))
        .map_err(|e| format!("cannot read {shown}: {e}"))?;
    if text.len() as u64 > MAX_FILE_BYTES {
        return Err(format!("{shown} is larger than {} MiB", MAX_FILE_BYTES >> 20));
    }
    let file = ModelFile::from_json(&text).map_err(|e| format!("{shown}: {e}"))?;
    runtime(&file.system).map_err(|e| format!("{shown}: {e}"))
}

/// Loads a controller from a JSON file of `washout design` (docs/formats.md). Support starts
/// off, with a 1 s fade. Returns NULL on error, with a one-line message in `err` (`err_len`
/// bytes, NUL-terminated; `err` may be NULL).
///
/// # Safety
/// `json_path` is a NUL-terminated string; `err` is NULL or points to `err_len` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn washout_controller_load(
    json_path: *const c_char,
    err: *mut c_char,
    err_len: usize,
) -> *mut washout_controller {
    construct(err, err_len, || load(json_path))
}

/// A matrix of `rows`×`cols` from a row-major array (NULL allowed when it is empty).
///
/// # Safety
/// `p` is NULL or points to `rows * cols` doubles.
unsafe fn matrix(p: *const f64, rows: usize, cols: usize, name: &str) -> Result<nalgebra::DMatrix<f64>, String> {
    let len = rows
        .checked_mul(cols)
        .ok_or_else(|| format!("{name}: {rows}x{cols} is too large"))?;
    if len == 0 {
        return Ok(nalgebra::DMatrix::zeros(rows, cols));
    }
    if p.is_null() {
        return Err(format!("{name} is NULL but {rows}x{cols}"));
    }
    // SAFETY: the caller guarantees `len` readable doubles at `p`.
    let s = unsafe { std::slice::from_raw_parts(p, len) };
    Ok(nalgebra::DMatrix::from_row_slice(rows, cols, s))
}

/// Builds a controller from its matrices, for firmware without a file system: `n` states,
/// `m` measurements (inputs y), `r` support inputs (outputs u); `a` (n×n), `b` (n×m), `c`
/// (r×n) and `d` (r×m) row-major; sampling time `dt` > 0 s. Support starts off, with a 1 s
/// fade. Returns NULL on error, with a one-line message in `err`.
///
/// # Safety
/// Each matrix pointer is NULL (only for an empty matrix) or points to its rows×cols doubles;
/// `err` is NULL or points to `err_len` writable bytes.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn washout_controller_new(
    n: usize,
    m: usize,
    r: usize,
    a: *const f64,
    b: *const f64,
    c: *const f64,
    d: *const f64,
    dt: f64,
    err: *mut c_char,
    err_len: usize,
) -> *mut washout_controller {
    construct(err, err_len, || {
        const MAX: usize = washout_core::format::MAX_STATES;
        if n > MAX || m > MAX || r > MAX || m == 0 || r == 0 {
            return Err(format!(
                "sizes n = {n}, m = {m}, r = {r}: at most {MAX} each, and at least one input and one output"
            ));
        }
        // SAFETY: forwarded from the caller's contract.
        let (a, b, c, d) = unsafe {
            (
                matrix(a, n, n, "a")?,
                matrix(b, n, m, "b")?,
                matrix(c, r, n, "c")?,
                matrix(d, r, m, "d")?,
            )
        };
        let domain = Domain::discrete(dt).map_err(|e| e.to_string())?;
        let sys = StateSpace::new(a, b, c, d, domain).map_err(|e| e.to_string())?;
        runtime(&sys)
    })
}

/// One sample: reads `inputs()` measurements from `y`, writes `outputs()` support inputs to
/// `u`. Returns 0 when u was computed; 1 when a measurement was not finite (u = 0 for this
/// sample, the controller re-engages bumplessly on the next finite one); -1 for a NULL
/// pointer or an internal error (u = 0 when `u` is not NULL). Allocates nothing.
///
/// # Safety
/// `k` comes from a constructor and was not freed; `y` points to `inputs()` doubles and `u` to
/// `outputs()` writable doubles.
#[no_mangle]
pub unsafe extern "C" fn washout_controller_step(k: *mut washout_controller, y: *const f64, u: *mut f64) -> c_int {
    if k.is_null() || y.is_null() || u.is_null() {
        if !k.is_null() && !u.is_null() {
            // SAFETY: k is valid; u has outputs() doubles.
            unsafe {
                let r = (*k).runtime.noutputs();
                std::slice::from_raw_parts_mut(u, r).fill(0.0);
            }
        }
        return -1;
    }
    // SAFETY: the caller's contract; the runtime's sizes bound the slices.
    let k = unsafe { &mut *k };
    let (m, r) = (k.runtime.ninputs(), k.runtime.noutputs());
    let (y, u) = unsafe { (std::slice::from_raw_parts(y, m), std::slice::from_raw_parts_mut(u, r)) };
    let result = catch_unwind(AssertUnwindSafe(|| match k.runtime.step(y) {
        Ok(out) => {
            u.copy_from_slice(out);
            c_int::from(k.runtime.status().fault)
        }
        Err(_) => -1,
    }));
    match result {
        Ok(code) => {
            if code < 0 {
                u.fill(0.0);
            }
            code
        }
        Err(_) => {
            u.fill(0.0);
            -1
        }
    }
}

/// Switches support on (`on` ≠ 0: a bumpless start from the washout steady state, then a fade
/// in) or off (fade out, then u = 0).
///
/// # Safety
/// `k` is NULL (ignored) or a live controller.
#[no_mangle]
pub unsafe extern "C" fn washout_controller_set_support(k: *mut washout_controller, on: c_int) {
    // SAFETY: the caller's contract.
    if let Some(k) = unsafe { k.as_mut() } {
        k.runtime.set_support(on != 0);
    }
}

/// Sets the fade time in seconds (0 switches at once). Returns 0, or -1 for a NULL controller
/// or a time that is negative or not finite (the fade is then unchanged).
///
/// # Safety
/// `k` is NULL or a live controller.
#[no_mangle]
pub unsafe extern "C" fn washout_controller_set_fade(k: *mut washout_controller, seconds: f64) -> c_int {
    // SAFETY: the caller's contract.
    match unsafe { k.as_mut() }.map(|k| k.runtime.set_fade(seconds)) {
        Some(Ok(())) => 0,
        _ => -1,
    }
}

/// The output gain of the last step: 0 off, 1 fully on, in between while fading (0 for NULL).
///
/// # Safety
/// `k` is NULL or a live controller.
#[no_mangle]
pub unsafe extern "C" fn washout_controller_gain(k: *const washout_controller) -> f64 {
    // SAFETY: the caller's contract.
    unsafe { k.as_ref() }.map_or(0.0, |k| k.runtime.status().gain)
}

/// Number of measurements y the controller takes (0 for NULL).
///
/// # Safety
/// `k` is NULL or a live controller.
#[no_mangle]
pub unsafe extern "C" fn washout_controller_inputs(k: *const washout_controller) -> usize {
    // SAFETY: the caller's contract.
    unsafe { k.as_ref() }.map_or(0, |k| k.runtime.ninputs())
}

/// Number of support inputs u the controller produces (0 for NULL).
///
/// # Safety
/// `k` is NULL or a live controller.
#[no_mangle]
pub unsafe extern "C" fn washout_controller_outputs(k: *const washout_controller) -> usize {
    // SAFETY: the caller's contract.
    unsafe { k.as_ref() }.map_or(0, |k| k.runtime.noutputs())
}

/// Frees a controller (NULL is ignored).
///
/// # Safety
/// `k` is NULL or a live controller, not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn washout_controller_free(k: *mut washout_controller) {
    if !k.is_null() {
        // SAFETY: k came from Box::into_raw in a constructor.
        drop(unsafe { Box::from_raw(k) });
    }
}
