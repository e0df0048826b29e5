//! The C ABI through its own functions: the committed header is what cbindgen generates, a
//! loaded controller is the file's controller, the loop with an unknown offset ends with u = 0,
//! fades, faults and every error path.

use std::ffi::{c_char, CStr, CString};
use washout_core::format::ModelFile;
use washout_core::washout::{self, DesignSpec, ObserverChoice, StateFeedbackChoice};
use washout_core::C64;
use washout_ffi::*;

#[test]
fn the_committed_header_is_what_cbindgen_generates() {
    let dir = env!("CARGO_MANIFEST_DIR");
    let config = cbindgen::Config::from_file(format!("{dir}/cbindgen.toml")).unwrap();
    let bindings = cbindgen::Builder::new()
        .with_crate(dir)
        .with_config(config)
        .generate()
        .expect("cbindgen generates the header");
    let mut generated = Vec::new();
    bindings.write(&mut generated);
    let path = format!("{dir}/include/washout.h");
    if std::env::var_os("WASHOUT_BLESS").is_some() {
        std::fs::write(&path, &generated).unwrap();
    }
    let committed = std::fs::read(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "{path} is out of date: run WASHOUT_BLESS=1 cargo test -p washout-ffi"
    );
    let text = String::from_utf8(generated).unwrap();
    for f in [
        "washout_controller *washout_controller_load(const char *json_path, char *err, size_t err_len);",
        "int washout_controller_step(washout_controller *k, const double *y, double *u);",
        "void washout_controller_set_support(washout_controller *k, int on);",
        "size_t washout_controller_inputs(const washout_controller *k);",
        "void washout_controller_free(washout_controller *k);",
    ] {
        assert!(text.contains(f), "the header declares `{f}`");
    }
}

/// The README's pendulum and its washout controller (poles 0.9, 0.85 / 0.8, 0.75).
fn pendulum_and_controller() -> (washout_core::StateSpace, washout_core::StateSpace) {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../examples/pendulum.json")).unwrap();
    let plant = ModelFile::from_json(&text).unwrap().system;
    let real = |v: &[f64]| v.iter().map(|&x| C64::new(x, 0.0)).collect::<Vec<_>>();
    let spec = DesignSpec {
        state_feedback: StateFeedbackChoice::Poles(real(&[0.9, 0.85])),
        observer: ObserverChoice::Poles(real(&[0.8, 0.75])),
    };
    let d = washout::design(&plant, &spec).unwrap();
    (plant, d.controller)
}

fn row_major(m: &nalgebra::DMatrix<f64>) -> Vec<f64> {
    (0..m.nrows())
        .flat_map(|i| m.row(i).iter().copied().collect::<Vec<_>>())
        .collect()
}

fn error_text(buf: &[c_char]) -> String {
    // SAFETY: the functions NUL-terminate the buffer.
    unsafe { CStr::from_ptr(buf.as_ptr()) }.to_string_lossy().into_owned()
}

/// A controller file written by the core's own writer, and the controller loaded from it.
fn loaded(k: &washout_core::StateSpace) -> (tempfile::TempDir, *mut washout_controller) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("k.json");
    std::fs::write(&path, ModelFile::new(k.clone()).to_json()).unwrap();
    let c = CString::new(path.to_str().unwrap()).unwrap();
    let mut err = [0 as c_char; 256];
    // SAFETY: valid strings and buffer.
    let h = unsafe { washout_controller_load(c.as_ptr(), err.as_mut_ptr(), err.len()) };
    assert!(!h.is_null(), "{}", error_text(&err));
    (dir, h)
}

#[test]
fn a_loop_with_an_unknown_offset_ends_with_no_support_input_and_fades_work() {
    let (plant, k) = pendulum_and_controller();
    let (_dir, h) = loaded(&k);
    // SAFETY: h is live until freed at the end; y and u have the controller's sizes.
    unsafe {
        assert_eq!((washout_controller_inputs(h), washout_controller_outputs(h)), (1, 1));
        assert_eq!(washout_controller_set_fade(h, 0.5), 0);
        washout_controller_set_support(h, 1);
        // The operator's constant force v and an unknown angle offset in the measurement.
        let (a, b, c) = (plant.a(), plant.b(), plant.c());
        let (v, offset) = (0.05, 0.1);
        let mut x = nalgebra::DVector::zeros(2);
        let mut u = [f64::NAN];
        let mut first = None;
        for step in 0..3000 {
            let y = [(c * &x)[0] + offset];
            assert_eq!(washout_controller_step(h, y.as_ptr(), u.as_mut_ptr()), 0);
            first.get_or_insert(u[0]);
            if step == 10 {
                // Fading in: the gain rises over 0.5 s = 25 samples.
                let g = washout_controller_gain(h);
                assert!(g > 0.0 && g < 1.0, "gain {g} while fading in");
            }
            x = a * &x + b * (u[0] + v);
        }
        // Bumpless: the first output is K(1) y = 0 for a washout controller.
        assert!(first.unwrap().abs() < 1e-12, "first u {}", first.unwrap());
        assert!(u[0].abs() < 1e-9, "u → 0 at steady state, got {}", u[0]);
        assert_eq!(washout_controller_gain(h), 1.0);
        // Fade out: u is exactly 0 once the 0.5 s have passed.
        washout_controller_set_support(h, 0);
        for _ in 0..26 {
            let y = [(c * &x)[0] + offset];
            washout_controller_step(h, y.as_ptr(), u.as_mut_ptr());
            x = a * &x + b * (u[0] + v);
        }
        assert_eq!((u[0], washout_controller_gain(h)), (0.0, 0.0));
        // A non-finite measurement: status 1 and u = 0.
        washout_controller_set_support(h, 1);
        let bad = [f64::NAN];
        u[0] = 1.0;
        assert_eq!(washout_controller_step(h, bad.as_ptr(), u.as_mut_ptr()), 1);
        assert_eq!(u[0], 0.0);
        washout_controller_free(h);
    }
}

#[test]
fn a_controller_built_from_matrices_is_the_loaded_one() {
    let (_, k) = pendulum_and_controller();
    let (_dir, loaded) = loaded(&k);
    let (a, b, c, d) = (row_major(k.a()), row_major(k.b()), row_major(k.c()), row_major(k.d()));
    let mut err = [0 as c_char; 256];
    // SAFETY: the matrices have the sizes passed; the handles are freed at the end.
    unsafe {
        let built = washout_controller_new(
            k.nstates(),
            1,
            1,
            a.as_ptr(),
            b.as_ptr(),
            c.as_ptr(),
            d.as_ptr(),
            0.02,
            err.as_mut_ptr(),
            err.len(),
        );
        assert!(!built.is_null(), "{}", error_text(&err));
        for h in [loaded, built] {
            washout_controller_set_fade(h, 0.0);
            washout_controller_set_support(h, 1);
        }
        let (mut u1, mut u2) = ([0.0], [0.0]);
        for kk in 0..200 {
            let y = [(kk as f64 * 0.1).sin()];
            washout_controller_step(loaded, y.as_ptr(), u1.as_mut_ptr());
            washout_controller_step(built, y.as_ptr(), u2.as_mut_ptr());
            assert_eq!(u1, u2, "sample {kk}");
        }
        washout_controller_free(loaded);
        washout_controller_free(built);
    }
}

#[test]
fn errors_are_one_line_and_null_is_never_dereferenced() {
    let mut err = [0 as c_char; 128];
    let dir = tempfile::tempdir().unwrap();
    let continuous = dir.path().join("ct.json");
    std::fs::write(
        &continuous,
        r#"{"a": [[-1.0]], "b": [[1.0]], "c": [[1.0]], "d": [[0.0]]}"#,
    )
    .unwrap();
    let bad_json = dir.path().join("bad.json");
    std::fs::write(
        &bad_json,
        r#"{"a": [[0.5]], "b": [[1.0]], "c": [[1.0]], "d": [[0.0]], "Ts": 0.02}"#,
    )
    .unwrap();
    let cases = [
        (dir.path().join("missing.json"), "cannot read"),
        (dir.path().to_path_buf(), "not a regular file"),
        (continuous, "continuous-time"),
        (bad_json, "did you mean `dt`"),
    ];
    for (path, needle) in cases {
        let c = CString::new(path.to_str().unwrap()).unwrap();
        // SAFETY: valid string and buffer.
        let h = unsafe { washout_controller_load(c.as_ptr(), err.as_mut_ptr(), err.len()) };
        assert!(h.is_null());
        let msg = error_text(&err);
        assert!(msg.contains(needle) && !msg.contains('\n'), "{msg}");
    }
    // A message longer than the buffer is cut, still NUL-terminated.
    let long = CString::new(format!("/{}", "x".repeat(300))).unwrap();
    let mut small = [0x7f as c_char; 16];
    // SAFETY: valid string and buffer.
    let h = unsafe { washout_controller_load(long.as_ptr(), small.as_mut_ptr(), small.len()) };
    assert!(h.is_null() && small[15] == 0 && error_text(&small).len() == 15);
    // SAFETY: NULL pointers and sizes that do not fit are refused, not dereferenced.
    unsafe {
        assert!(washout_controller_load(std::ptr::null(), std::ptr::null_mut(), 0).is_null());
        let one = [0.5];
        // A 1-state SISO controller: `a` given or NULL, `m` measurements, sampling time `dt`.
        let (e, e_len) = (err.as_mut_ptr(), err.len());
        let build = |a: *const f64, m: usize, dt: f64| {
            washout_controller_new(1, m, 1, a, one.as_ptr(), one.as_ptr(), one.as_ptr(), dt, e, e_len)
        };
        let h = build(std::ptr::null(), 1, 0.02);
        assert!(h.is_null() && error_text(&err).contains("a is NULL"));
        let h = build(one.as_ptr(), 0, 0.02);
        assert!(h.is_null() && error_text(&err).contains("at least one input"));
        let h = build(one.as_ptr(), 1, -1.0);
        assert!(h.is_null() && error_text(&err).contains("sampling time"));
        let h = build(one.as_ptr(), 1, 0.02);
        assert!(!h.is_null());
        let mut u = [1.0];
        assert_eq!(washout_controller_step(h, std::ptr::null(), u.as_mut_ptr()), -1);
        assert_eq!(u[0], 0.0);
        assert_eq!(
            washout_controller_step(std::ptr::null_mut(), one.as_ptr(), u.as_mut_ptr()),
            -1
        );
        assert_eq!(washout_controller_set_fade(h, f64::NAN), -1);
        assert_eq!(washout_controller_set_fade(std::ptr::null_mut(), 1.0), -1);
        washout_controller_set_support(std::ptr::null_mut(), 1);
        assert_eq!(washout_controller_inputs(std::ptr::null()), 0);
        washout_controller_free(std::ptr::null_mut());
        washout_controller_free(h);
    }
}
