//! End-to-end tests of the `washout` binary against the contract of docs/formats.md:
//! `washout design` and `washout inspect`, their outputs (checked with `washout-core`, not
//! against recorded text), their one-line errors and exit statuses (2 bad usage or input,
//! 1 numerical failure), and the file rules (atomic writes, no overwrite without --force,
//! never over an input).

use nalgebra::DMatrix;
use std::collections::BTreeSet;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;
use tempfile::TempDir;
use washout_core::format::ModelFile;
use washout_core::{washout, Domain, StateSpace, C64};

mod hardening;

// ---------------------------------------------------------------------------------------------
// Running the binary
// ---------------------------------------------------------------------------------------------

struct Run {
    code: i32,
    stdout: String,
    stderr: String,
}

impl std::fmt::Debug for Run {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "exit {}\n--- stdout\n{}--- stderr\n{}---",
            self.code, self.stdout, self.stderr
        )
    }
}

fn run_in<I, S>(dir: Option<&Path>, args: I) -> Run
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_washout"));
    cmd.args(args).env_remove("RUST_BACKTRACE").env("NO_COLOR", "1");
    if let Some(d) = dir {
        cmd.current_dir(d);
    }
    let out = cmd.output().expect("the washout binary runs");
    Run {
        // A signal (no exit code) is never a valid outcome.
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8(out.stdout).expect("stdout is UTF-8"),
        stderr: String::from_utf8(out.stderr).expect("stderr is UTF-8"),
    }
}

fn run<I, S>(args: I) -> Run
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    run_in(None, args)
}

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples").join(name)
}

fn read_model(path: &Path) -> ModelFile {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    ModelFile::from_json(&text).unwrap_or_else(|e| panic!("{} does not parse: {e}", path.display()))
}

/// Names of all entries of `dir` (hidden ones included: a leftover temp file is one).
fn entries(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect()
}

fn assert_entries(dir: &Path, expected: &[&str], r: &Run) {
    let want: BTreeSet<String> = expected.iter().map(|s| s.to_string()).collect();
    assert_eq!(entries(dir), want, "files in the output folder after the run\n{r:?}");
}

/// The error contract: the exit status, exactly one line on stderr starting with `error: `,
/// no panic, and each of `needles` in that line.
fn assert_error(r: &Run, code: i32, needles: &[&str]) {
    assert_eq!(r.code, code, "exit status\n{r:?}");
    assert!(!r.stderr.contains("panicked"), "panic\n{r:?}");
    let lines: Vec<&str> = r.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "stderr must be one line\n{r:?}");
    assert!(r.stderr.ends_with('\n'), "stderr line must be terminated\n{r:?}");
    assert!(
        lines[0].starts_with("error: "),
        "stderr must start with `error: `\n{r:?}"
    );
    assert!(lines[0].len() > "error: ".len() + 5, "the error says nothing\n{r:?}");
    for n in needles {
        assert!(lines[0].contains(n), "the error should mention `{n}`\n{r:?}");
    }
}

// ---------------------------------------------------------------------------------------------
// Poles
// ---------------------------------------------------------------------------------------------

fn c(re: f64, im: f64) -> C64 {
    C64::new(re, im)
}

fn real(ps: &[f64]) -> Vec<C64> {
    ps.iter().map(|&p| c(p, 0.0)).collect()
}

/// Asserts that `got` and `want` are the same multiset of poles to `tol` (relative to
/// max(1, |p|)), by greedy nearest matching.
fn assert_same_poles(got: &[C64], want: &[C64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: got {got:?}, want {want:?}");
    let mut used = vec![false; got.len()];
    for w in want {
        let best = (0..got.len())
            .filter(|&i| !used[i])
            .min_by(|&i, &j| (got[i] - w).norm().total_cmp(&(got[j] - w).norm()))
            .unwrap();
        let err = (got[best] - w).norm();
        assert!(
            err <= tol * w.norm().max(1.0),
            "{what}: pole {w} missing (nearest {}, error {err:.3e}); got {got:?}",
            got[best]
        );
        used[best] = true;
    }
}

/// Parses a pole as the report prints it: `0.9`, `-3.5`, `0.9+0.1i`, `0.9-0.1i`.
fn parse_pole(s: &str) -> C64 {
    let s = s.trim();
    match s.strip_suffix('i') {
        None => c(s.parse().unwrap_or_else(|_| panic!("bad pole `{s}`")), 0.0),
        Some(body) => {
            let b = body.as_bytes();
            let k = (1..b.len())
                .rev()
                .find(|&i| (b[i] == b'+' || b[i] == b'-') && !matches!(b[i - 1], b'e' | b'E'))
                .unwrap_or_else(|| panic!("bad pole `{s}`"));
            c(body[..k].parse().unwrap(), body[k..].parse().unwrap())
        }
    }
}

/// The poles printed on the stdout line that starts with `label` (e.g. `closed-loop poles:`);
/// each entry may carry a ` |magnitude|` suffix.
fn printed_poles(stdout: &str, label: &str) -> Vec<C64> {
    let line = stdout
        .lines()
        .find(|l| l.starts_with(label))
        .unwrap_or_else(|| panic!("no line `{label}` in\n{stdout}"));
    let rest = line[label.len()..].trim();
    if rest.is_empty() || rest == "none" {
        return Vec::new();
    }
    rest.split(", ")
        .map(|e| parse_pole(e.split(" |").next().unwrap()))
        .collect()
}

/// The number after `key` on the stdout line that contains `key`.
fn printed_number(stdout: &str, key: &str) -> f64 {
    let line = stdout
        .lines()
        .find(|l| l.contains(key))
        .unwrap_or_else(|| panic!("no `{key}` in\n{stdout}"));
    let rest = &line[line.find(key).unwrap() + key.len()..];
    let tok: String = rest
        .trim_start()
        .chars()
        .take_while(|ch| ch.is_ascii_digit() || matches!(ch, '.' | 'e' | 'E' | '-' | '+'))
        .collect();
    tok.parse()
        .unwrap_or_else(|_| panic!("`{key}` is not followed by a number in `{line}`"))
}

fn eig(m: &DMatrix<f64>) -> Vec<C64> {
    let n = m.nrows();
    StateSpace::new(
        m.clone(),
        DMatrix::zeros(n, 0),
        DMatrix::zeros(0, n),
        DMatrix::zeros(0, 0),
        Domain::Continuous,
    )
    .unwrap()
    .poles()
    .unwrap()
}

// ---------------------------------------------------------------------------------------------
// A successful design and the properties every designed controller must have
// ---------------------------------------------------------------------------------------------

struct Designed {
    dir: TempDir,
    run: Run,
    plant: StateSpace,
    ctrl: ModelFile,
    /// Poles of the plant closed with the controller from the file.
    closed_loop: Vec<C64>,
}

/// Runs `washout design PLANT ARGS… -o DIR/controller.json` and checks what every washout
/// design must satisfy: exit 0, only the controller in the output folder, a file that
/// parses with `kind: washout`, F (r×n) and L (n×m), the plant's time domain, the washout
/// check, a stable closed loop whose poles are eig(A+BF) ∪ eig(A+LC) of the F, L in the file,
/// and a report with the closed-loop poles (as computed here) and a tiny blocking-zero residual.
fn design_ok(plant_path: &Path, args: &[&str]) -> Designed {
    let dir = TempDir::new().unwrap();
    let out = dir.path().join("controller.json");
    let mut argv: Vec<&OsStr> = vec![OsStr::new("design"), plant_path.as_os_str()];
    argv.extend(args.iter().map(OsStr::new));
    argv.extend([OsStr::new("-o"), out.as_os_str()]);
    let r = run(&argv);
    assert_eq!(r.code, 0, "design must succeed\n{r:?}");
    assert!(
        r.stderr.lines().all(|l| l.starts_with("warning: ")),
        "only warnings on stderr on success\n{r:?}"
    );
    assert_entries(dir.path(), &["controller.json"], &r);

    let plant = read_model(plant_path).system;
    let text = std::fs::read_to_string(&out).unwrap();
    let raw: serde_json::Value = serde_json::from_str(&text).expect("the controller file is JSON");
    assert_eq!(raw["kind"], "washout", "kind field\n{text}");
    assert!(raw["f"].is_array() && raw["l"].is_array(), "f and l fields\n{text}");
    let ctrl = ModelFile::from_json(&text).expect("the controller file parses as a model");
    assert_eq!(ctrl.kind.as_deref(), Some("washout"));
    let (n, r_in, m_out) = (plant.nstates(), plant.ninputs(), plant.noutputs());
    let f = ctrl.f.clone().expect("f present");
    let l = ctrl.l.clone().expect("l present");
    assert_eq!(f.shape(), (r_in, n), "F is inputs x states");
    assert_eq!(l.shape(), (n, m_out), "L is states x outputs");
    let k = &ctrl.system;
    assert_eq!(
        k.domain(),
        plant.domain(),
        "the controller lives in the plant's time domain"
    );
    assert_eq!(
        (k.ninputs(), k.noutputs()),
        (m_out, r_in),
        "u = K y: K is inputs x outputs"
    );
    assert_eq!(k.nstates(), n, "full-order controller");

    let check = washout::check(k).unwrap();
    assert!(
        check.is_washout,
        "the written controller must be a washout controller: {check:?}"
    );

    let cl = plant.closed_loop_with(k).expect("the loop is well posed");
    let closed_loop = cl.poles().unwrap();
    assert!(
        closed_loop.iter().all(|&p| plant.domain().is_stable_pole(p)),
        "closed loop unstable: {closed_loop:?}"
    );
    let mut sep = eig(&(plant.a() + plant.b() * &f));
    sep.extend(eig(&(plant.a() + &l * plant.c())));
    // Repeated poles (modal designs) are sensitive: 1e-6 relative is still a strong check.
    assert_same_poles(&closed_loop, &sep, 1e-6, "closed loop vs eig(A+BF) ∪ eig(A+LC)");

    // The report: closed-loop poles (six decimals) and the blocking-zero residual.
    let printed = printed_poles(&r.stdout, "closed-loop poles:");
    assert_same_poles(&printed, &closed_loop, 2e-6, "printed closed-loop poles");
    let unit = if plant.is_discrete() { "|K(1)| =" } else { "|K(0)| =" };
    assert!(r.stdout.contains("blocking-zero residual"), "report\n{r:?}");
    let residual = printed_number(&r.stdout, unit);
    let relative = printed_number(&r.stdout, "(relative");
    assert!(
        residual.is_finite() && relative <= 1e-9,
        "blocking-zero residual {residual} (relative {relative})\n{r:?}"
    );
    assert!(r.stdout.contains("closed loop stable: yes"), "report\n{r:?}");
    check_recorded_margins(&plant, &ctrl, &r);
    Designed {
        dir,
        run: r,
        plant,
        ctrl,
        closed_loop,
    }
}

/// The margins recorded in the controller file against a modulus margin computed here on a
/// grid of its own (uniform in frequency up to Nyquist, from the transfer matrices at
/// e^{jωh}), and the warnings: printed on stderr and recorded in the file, one for a modulus
/// margin below 0.2 and only then.
fn check_recorded_margins(plant: &StateSpace, ctrl: &ModelFile, r: &Run) {
    let rec = ctrl.margins.as_ref().expect("the controller file records the margins");
    let warnings: Vec<&str> = r.stderr.lines().map(|l| l.trim_start_matches("warning: ")).collect();
    assert_eq!(rec.warnings, warnings, "the file records the printed warnings\n{r:?}");
    let mm = rec.modulus_margin.expect("modulus margin recorded");
    if let Domain::Discrete(h) = plant.domain() {
        let k = &ctrl.system;
        let nyq = std::f64::consts::PI / h;
        let mut low = f64::INFINITY;
        for i in 1..=20000 {
            let w = nyq * i as f64 / 20000.0;
            let z = C64::from_polar(1.0, w * h);
            let (Ok(pz), Ok(kz)) = (plant.eval(z), k.eval(z)) else {
                continue;
            };
            let m = pz.nrows();
            let rd = DMatrix::<C64>::identity(m, m) - &pz * &kz;
            let s = rd.svd(false, false).singular_values.min();
            low = low.min(s);
        }
        // Both are minima over finite grids: they agree where the minimum is not too sharp.
        assert!(
            (mm - low).abs() <= 0.05 * low.max(0.05),
            "recorded modulus margin {mm} vs {low} on a uniform grid"
        );
    }
    let warned = warnings.iter().any(|w| w.starts_with("modulus margin"));
    assert_eq!(
        warned,
        mm < 0.2,
        "modulus-margin warning iff the margin is below 0.2 ({mm})\n{r:?}"
    );
}

// ---------------------------------------------------------------------------------------------
// design: successes
// ---------------------------------------------------------------------------------------------

#[test]
fn design_pendulum_poles_equals_form() {
    let d = design_ok(
        &example("pendulum.json"),
        &["--state-poles=0.9,0.85", "--observer-poles", "0.8,0.75"],
    );
    assert_same_poles(&d.closed_loop, &real(&[0.9, 0.85, 0.8, 0.75]), 1e-8, "closed loop");
    // The gains do what they were asked, separately.
    let (f, l) = (d.ctrl.f.unwrap(), d.ctrl.l.unwrap());
    assert_same_poles(
        &eig(&(d.plant.a() + d.plant.b() * f)),
        &real(&[0.9, 0.85]),
        1e-8,
        "eig(A+BF)",
    );
    assert_same_poles(
        &eig(&(d.plant.a() + l * d.plant.c())),
        &real(&[0.8, 0.75]),
        1e-8,
        "eig(A+LC)",
    );
    assert_eq!(d.ctrl.system.dt(), Some(0.02));
}

#[test]
fn design_pendulum_poles_space_form() {
    let d = design_ok(
        &example("pendulum.json"),
        &["--state-poles", "0.9,0.85", "--observer-poles=0.8,0.75"],
    );
    assert_same_poles(&d.closed_loop, &real(&[0.9, 0.85, 0.8, 0.75]), 1e-8, "closed loop");
}

#[test]
fn design_pendulum_complex_poles() {
    let d = design_ok(
        &example("pendulum.json"),
        &["--state-poles=0.9+0.1i,0.9-0.1i", "--observer-poles", "0.8,0.75"],
    );
    let want = vec![c(0.9, 0.1), c(0.9, -0.1), c(0.8, 0.0), c(0.75, 0.0)];
    assert_same_poles(&d.closed_loop, &want, 1e-8, "closed loop");
    // Complex observer poles as well, in the space form.
    let d = design_ok(
        &example("pendulum.json"),
        &["--state-poles", "0.9,0.85", "--observer-poles", "0.7-0.2i,0.7+0.2i"],
    );
    assert_same_poles(
        &d.closed_loop,
        &[c(0.9, 0.0), c(0.85, 0.0), c(0.7, 0.2), c(0.7, -0.2)],
        1e-8,
        "closed loop",
    );
}

#[test]
fn design_pendulum_with_feedthrough() {
    // D ≠ 0 exercises R = I − A + LDF of Remark 1.
    let dir = TempDir::new().unwrap();
    let plant = dir.path().join("plant_d.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(example("pendulum.json")).unwrap()).unwrap();
    v["d"] = serde_json::json!([[0.1]]);
    std::fs::write(&plant, v.to_string()).unwrap();
    let d = design_ok(&plant, &["--state-poles=0.9,0.85", "--observer-poles=0.8,0.75"]);
    assert_same_poles(&d.closed_loop, &real(&[0.9, 0.85, 0.8, 0.75]), 1e-8, "closed loop");
}

#[test]
fn design_continuous_pendulum_negative_poles() {
    for args in [
        &["--state-poles=-3,-4", "--observer-poles=-5,-6"][..],
        &["--state-poles", "-3,-4", "--observer-poles", "-5,-6"][..],
        &["--state-poles=-3+1i,-3-1i", "--observer-poles", "-5,-6"][..],
    ] {
        let d = design_ok(&example("pendulum_ct.json"), args);
        assert_eq!(d.ctrl.system.domain(), Domain::Continuous);
        let want = if args[0].contains('i') {
            vec![c(-3.0, 1.0), c(-3.0, -1.0), c(-5.0, 0.0), c(-6.0, 0.0)]
        } else {
            real(&[-3.0, -4.0, -5.0, -6.0])
        };
        assert_same_poles(&d.closed_loop, &want, 1e-8, "closed loop");
        assert!(
            d.run.stdout.contains("|K(0)|"),
            "continuous report names K(0)\n{:?}",
            d.run
        );
    }
}

#[test]
fn design_mimo_poles() {
    let d = design_ok(
        &example("mimo.json"),
        &[
            "--state-poles=0.9,0.85,0.8+0.1i,0.8-0.1i",
            "--observer-poles",
            "0.7,0.65,0.6,0.55",
        ],
    );
    let want = vec![
        c(0.9, 0.0),
        c(0.85, 0.0),
        c(0.8, 0.1),
        c(0.8, -0.1),
        c(0.7, 0.0),
        c(0.65, 0.0),
        c(0.6, 0.0),
        c(0.55, 0.0),
    ];
    assert_same_poles(&d.closed_loop, &want, 1e-8, "closed loop");
}

/// F must be the DLQR gain for (A, B, Q, R) (u = F x, A + BF stable): with P the closed-loop
/// cost, P = (A+BF)ᵀ P (A+BF) + Q + Fᵀ R F, optimality is F = −(R + Bᵀ P B)⁻¹ Bᵀ P A.
fn assert_dlqr(a: &DMatrix<f64>, b: &DMatrix<f64>, f: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>, what: &str) {
    // P = Σ (A+BF)ᵏᵀ (Q + FᵀRF) (A+BF)ᵏ by doubling (Smith): 2^64 terms.
    let mut ak = a + b * f;
    let mut p = q + f.transpose() * r * f;
    for _ in 0..64 {
        p = &p + ak.transpose() * &p * &ak;
        ak = &ak * &ak;
    }
    let opt = -(r + b.transpose() * &p * b).try_inverse().unwrap() * b.transpose() * &p * a;
    let err = (&opt - f).norm() / f.norm().max(1e-300);
    assert!(
        err < 1e-7,
        "{what} is not the optimal gain: relative error {err:.3e}\nF = {f}\noptimal = {opt}"
    );
}

#[test]
fn design_pendulum_lqr_default_weights() {
    let d = design_ok(&example("pendulum.json"), &["--method", "lqr"]);
    let (a, b, cm) = (d.plant.a(), d.plant.b(), d.plant.c());
    let (f, l) = (d.ctrl.f.clone().unwrap(), d.ctrl.l.clone().unwrap());
    assert_dlqr(
        a,
        b,
        &f,
        &DMatrix::identity(2, 2),
        &DMatrix::identity(1, 1),
        "F (Q = I, R = 1)",
    );
    // The Kalman predictor gain is the dual LQR gain: Lᵀ for (Aᵀ, Cᵀ, Qn, Rn).
    assert_dlqr(
        &a.transpose(),
        &cm.transpose(),
        &l.transpose(),
        &DMatrix::identity(2, 2),
        &DMatrix::identity(1, 1),
        "Lᵀ (Qn = I, Rn = 1)",
    );
}

#[test]
fn design_lqr_weights_are_used() {
    let d = design_ok(
        &example("mimo.json"),
        &[
            "--method=lqr",
            "--state-weight",
            "2",
            "--output-weight",
            "3",
            "--input-weight",
            "0.5",
            "--process-noise",
            "0.1",
            "--measurement-noise",
            "0.01",
        ],
    );
    let (a, b, cm) = (d.plant.a(), d.plant.b(), d.plant.c());
    let q = DMatrix::identity(4, 4) * 2.0 + cm.transpose() * cm * 3.0;
    assert_dlqr(
        a,
        b,
        d.ctrl.f.as_ref().unwrap(),
        &q,
        &(DMatrix::identity(2, 2) * 0.5),
        "F",
    );
    assert_dlqr(
        &a.transpose(),
        &cm.transpose(),
        &d.ctrl.l.as_ref().unwrap().transpose(),
        &(DMatrix::identity(4, 4) * 0.1),
        &(DMatrix::identity(2, 2) * 0.01),
        "Lᵀ",
    );
}

/// Damping ratio and natural frequency of a discrete pole (s = ln z / dt).
fn damping(p: C64, dt: f64) -> (f64, f64) {
    let s = p.ln() / dt;
    (-s.re / s.norm(), s.norm())
}

#[test]
fn design_mimo_modal_zeta() {
    let d = design_ok(&example("mimo.json"), &["--method", "modal", "--zeta", "0.5"]);
    let dt = d.plant.dt().unwrap();
    let plant_wn: Vec<f64> = d.plant.poles().unwrap().iter().map(|&p| damping(p, dt).1).collect();
    // Every plant mode is lightly damped and far enough from z = 1 to be moved: eig(A+BF)
    // and eig(A+LC) have damping ≥ 0.5, each at one of the plant's natural frequencies.
    let (f, l) = (d.ctrl.f.clone().unwrap(), d.ctrl.l.clone().unwrap());
    for (m, what) in [
        (d.plant.a() + d.plant.b() * f, "A+BF"),
        (d.plant.a() + l * d.plant.c(), "A+LC"),
    ] {
        for p in eig(&m) {
            let (zeta, wn) = damping(p, dt);
            assert!(zeta >= 0.5 - 1e-8, "{what}: pole {p} has damping {zeta}");
            assert!(
                plant_wn.iter().any(|&w| (w - wn).abs() <= 1e-8 * w),
                "{what}: pole {p}: natural frequency {wn} is not a plant's {plant_wn:?}"
            );
        }
    }
}

#[test]
fn design_mimo_modal_keep_leaves_slow_modes() {
    // The slow modes of the MIMO example are 0.0432 from z = 1: --keep 0.05 must leave them
    // where they are, in A + BF and in A + LC (so twice in the closed loop).
    let d = design_ok(&example("mimo.json"), &["--method=modal", "--keep", "0.05"]);
    let slow: Vec<C64> = d
        .plant
        .poles()
        .unwrap()
        .into_iter()
        .filter(|p| (p - c(1.0, 0.0)).norm() < 0.05)
        .collect();
    assert_eq!(slow.len(), 2, "the example has two slow poles");
    let (f, l) = (d.ctrl.f.clone().unwrap(), d.ctrl.l.clone().unwrap());
    for (m, what) in [
        (d.plant.a() + d.plant.b() * f, "A+BF"),
        (d.plant.a() + l * d.plant.c(), "A+LC"),
    ] {
        let e = eig(&m);
        for s in &slow {
            assert!(
                e.iter().any(|p| (p - s).norm() < 1e-8),
                "{what} moved the slow plant pole {s}: {e:?}"
            );
        }
    }
    assert_eq!(
        d.closed_loop
            .iter()
            .filter(|p| slow.iter().any(|s| (*p - s).norm() < 1e-6))
            .count(),
        4
    );
}

#[test]
fn design_uncontrollable_mode_left_in_place_is_fine() {
    // Mode 0.5 cannot be moved by B; asking for it where it is must work.
    let dir = TempDir::new().unwrap();
    let plant = write_plant(
        &dir,
        "p.json",
        r#"{"a": [[0.5, 0.0], [0.0, 0.9]], "b": [[0.0], [1.0]], "c": [[1.0, 1.0]], "d": [[0.0]], "dt": 0.02}"#,
    );
    let d = design_ok(&plant, &["--state-poles=0.5,0.85", "--observer-poles=0.8,0.75"]);
    assert_same_poles(&d.closed_loop, &real(&[0.5, 0.85, 0.8, 0.75]), 1e-8, "closed loop");
}

// ---------------------------------------------------------------------------------------------
// inspect
// ---------------------------------------------------------------------------------------------

#[test]
fn inspect_plant() {
    let path = example("pendulum.json");
    let r = run([OsStr::new("inspect"), path.as_os_str()]);
    assert_eq!(r.code, 0, "{r:?}");
    assert!(r.stderr.is_empty(), "{r:?}");
    let plant = read_model(&path).system;
    assert_same_poles(
        &printed_poles(&r.stdout, "poles:"),
        &plant.poles().unwrap(),
        2e-6,
        "printed plant poles",
    );
    // The pendulum is unstable and, as any plant with P(1) ≠ 0, not a washout controller.
    assert!(r.stdout.contains("stable: no"), "{r:?}");
    assert!(r.stdout.contains("washout controller (Definition 3): no"), "{r:?}");
    // DC gain P(1) = C (I − A)⁻¹ B.
    let p1 = plant.c() * (DMatrix::identity(2, 2) - plant.a()).try_inverse().unwrap() * plant.b();
    let printed = printed_number(&r.stdout, "dc gain: [");
    assert!(
        (printed - p1[(0, 0)]).abs() <= 1e-6 * p1[(0, 0)].abs(),
        "dc gain {printed} vs {}",
        p1[(0, 0)]
    );
}

#[test]
fn inspect_controller_with_plant() {
    for (plant, args, def, want) in [
        (
            "pendulum.json",
            ["--state-poles=0.9,0.85", "--observer-poles=0.8,0.75"],
            "Definition 3",
            real(&[0.9, 0.85, 0.8, 0.75]),
        ),
        (
            "pendulum_ct.json",
            ["--state-poles=-3,-4", "--observer-poles=-5,-6"],
            "Definition 2",
            real(&[-3.0, -4.0, -5.0, -6.0]),
        ),
    ] {
        let plant = example(plant);
        let d = design_ok(&plant, &args);
        let ctrl = d.dir.path().join("controller.json");
        let r = run([
            OsStr::new("inspect"),
            ctrl.as_os_str(),
            OsStr::new("--plant"),
            plant.as_os_str(),
        ]);
        assert_eq!(r.code, 0, "{r:?}");
        assert!(r.stderr.is_empty(), "{r:?}");
        assert!(r.stdout.contains("kind: washout"), "{r:?}");
        assert!(r.stdout.contains(&format!("washout controller ({def}): yes")), "{r:?}");
        assert_same_poles(
            &printed_poles(&r.stdout, "poles:"),
            &d.ctrl.system.poles().unwrap(),
            2e-6,
            "printed controller poles",
        );
        assert_same_poles(
            &printed_poles(&r.stdout, "closed-loop poles:"),
            &want,
            2e-6,
            "printed closed-loop poles",
        );
        assert!(r.stdout.contains("closed loop stable: yes"), "{r:?}");
        assert!(printed_number(&r.stdout, "(relative") <= 1e-9, "{r:?}");
        // The controller file is unchanged by inspect and still the only file.
        assert_entries(d.dir.path(), &["controller.json"], &r);
    }
}

#[test]
fn inspect_controller_with_mismatched_plant() {
    let d = design_ok(
        &example("pendulum.json"),
        &["--state-poles=0.9,0.85", "--observer-poles=0.8,0.75"],
    );
    let ctrl = d.dir.path().join("controller.json");
    // 2×2 plant for a 1×1 controller.
    let mimo = example("mimo.json");
    let r = run([
        OsStr::new("inspect"),
        ctrl.as_os_str(),
        OsStr::new("--plant"),
        mimo.as_os_str(),
    ]);
    assert_error(&r, 2, &["mimo.json"]);
    // Another sampling time.
    let other = d.dir.path().join("dt01.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(example("pendulum.json")).unwrap()).unwrap();
    v["dt"] = serde_json::json!(0.01);
    std::fs::write(&other, v.to_string()).unwrap();
    let r = run([
        OsStr::new("inspect"),
        ctrl.as_os_str(),
        OsStr::new("--plant"),
        other.as_os_str(),
    ]);
    assert_error(&r, 2, &["dt01.json"]);
}

#[test]
fn inspect_bad_files() {
    let dir = TempDir::new().unwrap();
    let missing = dir.path().join("nope.json");
    assert_error(&run([OsStr::new("inspect"), missing.as_os_str()]), 2, &["nope.json"]);
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"a\": [[0.9]], ").unwrap();
    assert_error(&run([OsStr::new("inspect"), bad.as_os_str()]), 2, &["bad.json"]);
    assert_error(&run(["inspect"]), 2, &[]);
}

// ---------------------------------------------------------------------------------------------
// design: bad input and numerical failures
// ---------------------------------------------------------------------------------------------

const GOOD_POLES: [&str; 2] = ["--state-poles=0.9,0.85", "--observer-poles=0.8,0.75"];
const PENDULUM_OK: &str = r#"{"a": [[1.003422866060608, 0.02002281390419343], [0.3424817393847223, 1.003422866060608]], "b": [[-0.0011796522886694828], [-0.11803247937225296]], "c": [[1.0, 0.0]], "d": [[0.0]], "dt": 0.02}"#;

/// Writes `text` to DIR/`name` and returns its path.
fn write_plant(dir: &TempDir, name: &str, text: &str) -> PathBuf {
    let path = dir.path().join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// Writes `plant_text` to a new DIR/plant.json and runs design on it with `args` and
/// `-o DIR/out.json`.
fn design_in_tempdir(plant_text: &str, args: &[&str]) -> (TempDir, PathBuf, Run) {
    let dir = TempDir::new().unwrap();
    let plant = write_plant(&dir, "plant.json", plant_text);
    let out = dir.path().join("out.json");
    let mut argv: Vec<&OsStr> = vec![OsStr::new("design"), plant.as_os_str()];
    argv.extend(args.iter().map(OsStr::new));
    argv.extend([OsStr::new("-o"), out.as_os_str()]);
    let r = run(&argv);
    (dir, plant, r)
}

/// Writes `plant_text` to DIR/plant.json, runs design on it with `args` and `-o DIR/out.json`,
/// and checks the error contract, that nothing was printed on stdout and that the folder
/// holds only the plant (no output, no leftover temp file).
fn design_fails(plant_text: &str, args: &[&str], code: i32, needles: &[&str]) -> Run {
    let (dir, plant, r) = design_in_tempdir(plant_text, args);
    assert_error(&r, code, needles);
    assert!(r.stdout.is_empty(), "nothing on stdout on failure\n{r:?}");
    assert_entries(dir.path(), &["plant.json"], &r);
    assert_eq!(
        std::fs::read_to_string(&plant).unwrap(),
        plant_text,
        "the input is untouched"
    );
    r
}

#[test]
fn design_rejects_malformed_json() {
    design_fails(&PENDULUM_OK[..PENDULUM_OK.len() - 1], &GOOD_POLES, 2, &["plant.json"]);
    design_fails("", &GOOD_POLES, 2, &["plant.json"]);
    design_fails("[1, 2]", &GOOD_POLES, 2, &["plant.json"]);
    design_fails(
        r#"{"a": "x", "b": [[0]], "c": [[1]], "d": [[0]]}"#,
        &GOOD_POLES,
        2,
        &["plant.json"],
    );
    // JSON has no NaN literal.
    design_fails(
        &PENDULUM_OK.replace("0.3424817393847223", "NaN"),
        &GOOD_POLES,
        2,
        &["plant.json"],
    );
}

#[test]
fn design_rejects_missing_field() {
    let text = PENDULUM_OK.replace(r#""d": [[0.0]], "#, "");
    assert!(!text.contains("\"d\""));
    design_fails(&text, &GOOD_POLES, 2, &["plant.json", "`d`", "missing"]);
}

#[test]
fn design_rejects_ragged_rows() {
    let text = PENDULUM_OK.replace("[0.3424817393847223, 1.003422866060608]", "[0.3424817393847223]");
    design_fails(&text, &GOOD_POLES, 2, &["plant.json", "`a`", "row 2"]);
}

#[test]
fn design_rejects_wrong_shapes() {
    // B has 3 rows, A has 2.
    let text = PENDULUM_OK.replace(
        "[[-0.0011796522886694828], [-0.11803247937225296]]",
        "[[-0.001], [-0.1], [0.0]]",
    );
    design_fails(&text, &GOOD_POLES, 2, &["plant.json", "B", "3"]);
    // C has 3 columns.
    let text = PENDULUM_OK.replace(r#""c": [[1.0, 0.0]]"#, r#""c": [[1.0, 0.0, 0.0]]"#);
    design_fails(&text, &GOOD_POLES, 2, &["plant.json", "C"]);
    // D is 1x2 for 1 input.
    let text = PENDULUM_OK.replace(r#""d": [[0.0]]"#, r#""d": [[0.0, 0.0]]"#);
    design_fails(&text, &GOOD_POLES, 2, &["plant.json", "D"]);
    // A not square.
    let text = r#"{"a": [[0.9, 0.1]], "b": [[1.0]], "c": [[1.0, 0.0]], "d": [[0.0]], "dt": 0.02}"#;
    design_fails(text, &GOOD_POLES, 2, &["plant.json", "A"]);
}

#[test]
fn design_rejects_huge_numbers() {
    // 1e999 is valid JSON syntax but no f64: it must be reported, not read as infinity.
    let text = PENDULUM_OK.replace("0.3424817393847223", "1e999");
    let r = design_fails(&text, &GOOD_POLES, 2, &["plant.json"]);
    assert!(
        r.stderr.contains("out of range") || r.stderr.contains("finite"),
        "say why 1e999 is refused\n{r:?}"
    );
    let text = PENDULUM_OK.replace("\"dt\": 0.02", "\"dt\": -1e999");
    let r = design_fails(&text, &GOOD_POLES, 2, &["plant.json"]);
    assert!(
        r.stderr.contains("out of range") || r.stderr.contains("finite") || r.stderr.contains("dt"),
        "{r:?}"
    );
}

#[test]
fn design_rejects_bad_sampling_time() {
    design_fails(
        &PENDULUM_OK.replace("\"dt\": 0.02", "\"dt\": 0"),
        &GOOD_POLES,
        2,
        &["plant.json", "dt"],
    );
    design_fails(
        &PENDULUM_OK.replace("\"dt\": 0.02", "\"dt\": -0.02"),
        &GOOD_POLES,
        2,
        &["plant.json", "dt"],
    );
}

#[test]
fn design_rejects_non_conjugate_poles() {
    design_fails(
        PENDULUM_OK,
        &["--state-poles=0.5+0.2i,0.4", "--observer-poles=0.8,0.75"],
        2,
        &["conjugat"],
    );
    design_fails(
        PENDULUM_OK,
        &["--state-poles=0.9,0.85", "--observer-poles", "0.5+0.2i,0.5+0.2i"],
        2,
        &[],
    );
}

#[test]
fn design_rejects_unstable_poles() {
    design_fails(
        PENDULUM_OK,
        &["--state-poles=1.2,0.85", "--observer-poles=0.8,0.75"],
        2,
        &["1.2", "stable"],
    );
    design_fails(
        PENDULUM_OK,
        &["--state-poles=0.9,0.85", "--observer-poles=0.8,-1.0"],
        2,
        &["stable"],
    );
    design_fails(
        PENDULUM_OK,
        &["--state-poles=0.9+0.5i,0.9-0.5i", "--observer-poles=0.8,0.75"],
        2,
        &["stable"],
    );
    // A continuous pole in a discrete design is unstable there too (|z| = 3).
    design_fails(
        PENDULUM_OK,
        &["--state-poles=-3,-4", "--observer-poles=0.8,0.75"],
        2,
        &["stable"],
    );
    // And a positive pole for a continuous plant.
    let ct = std::fs::read_to_string(example("pendulum_ct.json")).unwrap();
    design_fails(&ct, &["--state-poles=0.5,-4", "--observer-poles=-5,-6"], 2, &["stable"]);
}

#[test]
fn design_rejects_pole_list_of_wrong_length() {
    design_fails(
        PENDULUM_OK,
        &["--state-poles=0.9", "--observer-poles=0.8,0.75"],
        2,
        &["poles"],
    );
    design_fails(
        PENDULUM_OK,
        &["--state-poles=0.9,0.85,0.8", "--observer-poles=0.8,0.75"],
        2,
        &["poles"],
    );
    design_fails(
        PENDULUM_OK,
        &["--state-poles=0.9,0.85", "--observer-poles=0.8,0.75,0.7"],
        2,
        &["poles"],
    );
}

#[test]
fn design_rejects_unparsable_poles() {
    design_fails(
        PENDULUM_OK,
        &["--state-poles=0.5+x,0.5", "--observer-poles=0.8,0.75"],
        2,
        &["--state-poles", "0.5+x"],
    );
    design_fails(
        PENDULUM_OK,
        &["--state-poles=0.9,0.85", "--observer-poles", "abc,0.75"],
        2,
        &["--observer-poles", "abc"],
    );
    design_fails(
        PENDULUM_OK,
        &["--state-poles=0.9,,0.85", "--observer-poles=0.8,0.75"],
        2,
        &["--state-poles"],
    );
    design_fails(
        PENDULUM_OK,
        &["--state-poles=", "--observer-poles=0.8,0.75"],
        2,
        &["--state-poles"],
    );
    design_fails(
        PENDULUM_OK,
        &["--state-poles=inf,0.5", "--observer-poles=0.8,0.75"],
        2,
        &["--state-poles"],
    );
    design_fails(
        PENDULUM_OK,
        &["--state-poles=NaN,0.5", "--observer-poles=0.8,0.75"],
        2,
        &["--state-poles"],
    );
}

#[test]
fn design_rejects_bad_options() {
    design_fails(
        PENDULUM_OK,
        &["--method", "poles", "--state-poles=0.9,0.85"],
        2,
        &["--observer-poles"],
    );
    design_fails(PENDULUM_OK, &["--method", "bogus"], 2, &["bogus"]);
    design_fails(
        PENDULUM_OK,
        &["--method=lqr", "--input-weight", "0"],
        2,
        &["--input-weight"],
    );
    design_fails(
        PENDULUM_OK,
        &["--method=lqr", "--state-weight=-1"],
        2,
        &["--state-weight"],
    );
    design_fails(
        PENDULUM_OK,
        &["--method=lqr", "--measurement-noise=nan"],
        2,
        &["--measurement-noise"],
    );
    design_fails(PENDULUM_OK, &["--method=modal", "--zeta", "1.5"], 2, &["--zeta"]);
    design_fails(PENDULUM_OK, &["--method=modal", "--zeta", "0"], 2, &["--zeta"]);
    design_fails(PENDULUM_OK, &["--method=modal", "--zeta", "abc"], 2, &["--zeta"]);
    design_fails(PENDULUM_OK, &["--method=modal", "--keep=-0.1"], 2, &["--keep"]);
}

#[test]
fn design_rejects_unknown_flag() {
    design_fails(
        PENDULUM_OK,
        &["--state-poles=0.9,0.85", "--observer-poles=0.8,0.75", "--bogus"],
        2,
        &["--bogus"],
    );
    design_fails(
        PENDULUM_OK,
        &["--state-poles=0.9,0.85", "--observer-poles=0.8,0.75", "extra.json"],
        2,
        &["extra.json"],
    );
}

#[test]
fn design_requires_output() {
    let dir = TempDir::new().unwrap();
    let plant = dir.path().join("plant.json");
    std::fs::write(&plant, PENDULUM_OK).unwrap();
    let r = run_in(
        Some(dir.path()),
        [
            "design",
            "plant.json",
            "--state-poles=0.9,0.85",
            "--observer-poles=0.8,0.75",
        ],
    );
    // The message must say what is missing.
    assert_error(&r, 2, &["--output"]);
    assert_entries(dir.path(), &["plant.json"], &r);
    let r = run_in(
        Some(dir.path()),
        [
            "design",
            "plant.json",
            "--state-poles=0.9,0.85",
            "--observer-poles=0.8,0.75",
            "-o",
        ],
    );
    assert_error(&r, 2, &[]);
    assert_entries(dir.path(), &["plant.json"], &r);
    let r = run_in(Some(dir.path()), ["design"]);
    assert_error(&r, 2, &[]);
}

#[test]
fn design_rejects_nonexistent_input() {
    let dir = TempDir::new().unwrap();
    let r = run_in(
        Some(dir.path()),
        [
            "design",
            "no_such_plant.json",
            "--state-poles=0.9,0.85",
            "--observer-poles=0.8,0.75",
            "-o",
            "out.json",
        ],
    );
    assert_error(&r, 2, &["no_such_plant.json"]);
    assert_entries(dir.path(), &[], &r);
}

#[test]
fn design_output_folder() {
    let dir = TempDir::new().unwrap();
    std::fs::write(dir.path().join("plant.json"), PENDULUM_OK).unwrap();
    // An output "folder" that is a file: nothing can be written.
    let r = run_in(
        Some(dir.path()),
        [
            "design",
            "plant.json",
            "--state-poles=0.9,0.85",
            "--observer-poles=0.8,0.75",
            "-o",
            "plant.json/out.json",
        ],
    );
    assert_error(&r, 2, &["plant.json"]);
    assert_entries(dir.path(), &["plant.json"], &r);
    assert_eq!(
        std::fs::read_to_string(dir.path().join("plant.json")).unwrap(),
        PENDULUM_OK
    );
    // A folder that does not exist yet: either created and written, or a clean refusal.
    let r = run_in(
        Some(dir.path()),
        [
            "design",
            "plant.json",
            "--state-poles=0.9,0.85",
            "--observer-poles=0.8,0.75",
            "-o",
            "new_dir/out.json",
        ],
    );
    if r.code == 0 {
        assert_entries(dir.path(), &["new_dir", "plant.json"], &r);
        assert_entries(&dir.path().join("new_dir"), &["out.json"], &r);
        assert!(
            washout::check(&read_model(&dir.path().join("new_dir/out.json")).system)
                .unwrap()
                .is_washout
        );
        std::fs::remove_dir_all(dir.path().join("new_dir")).unwrap();
    } else {
        assert_error(&r, 2, &["new_dir"]);
        assert_entries(dir.path(), &["plant.json"], &r);
    }
    // A directory as the output, even with --force.
    std::fs::create_dir(dir.path().join("sub")).unwrap();
    let r = run_in(
        Some(dir.path()),
        [
            "design",
            "plant.json",
            "--state-poles=0.9,0.85",
            "--observer-poles=0.8,0.75",
            "-o",
            "sub",
            "--force",
        ],
    );
    assert_error(&r, 2, &["sub"]);
    assert_entries(dir.path(), &["plant.json", "sub"], &r);
    assert_entries(&dir.path().join("sub"), &[], &r);
}

/// The nearest-pole distance printed in a "no washout controller" error.
fn printed_distance(r: &Run) -> f64 {
    printed_number(&r.stderr, "distance")
}

#[test]
fn design_plant_with_pole_at_one_fails() {
    let text = r#"{"a": [[1.0, 0.02], [0.0, 0.9]], "b": [[0.0], [1.0]], "c": [[1.0, 0.0]], "d": [[0.0]], "dt": 0.02}"#;
    let r = design_fails(text, &GOOD_POLES, 1, &["plant.json", "z = 1", "distance"]);
    assert!(printed_distance(&r) <= 1e-12, "the pole is exactly at 1\n{r:?}");
    // Also with LQR weights: the theorem, not the method, says no.
    design_fails(text, &["--method", "lqr"], 1, &["z = 1", "distance"]);
    // Continuous time: a pole at s = 0.
    let text = r#"{"a": [[0.0, 1.0], [0.0, -2.0]], "b": [[0.0], [1.0]], "c": [[1.0, 0.0]], "d": [[0.0]]}"#;
    design_fails(
        text,
        &["--state-poles=-1,-2", "--observer-poles=-3,-4"],
        1,
        &["s = 0", "distance"],
    );
}

#[test]
fn design_plant_with_pole_near_one_fails() {
    for (a00, dist) in [("0.99999999995", 5e-11), ("1.00000000008", 8e-11)] {
        let text = format!(
            r#"{{"a": [[{a00}, 0.02], [0.0, 0.9]], "b": [[0.0], [1.0]], "c": [[1.0, 0.0]], "d": [[0.0]], "dt": 0.02}}"#
        );
        let r = design_fails(&text, &GOOD_POLES, 1, &["z = 1", "distance"]);
        let d = printed_distance(&r);
        assert!(
            (d - dist).abs() <= 0.01 * dist,
            "reported distance {d}, the pole is {dist} from z = 1\n{r:?}"
        );
    }
}

#[test]
fn design_uncontrollable_mode_that_must_move_fails() {
    let text = r#"{"a": [[0.5, 0.0], [0.0, 0.9]], "b": [[0.0], [1.0]], "c": [[1.0, 1.0]], "d": [[0.0]], "dt": 0.02}"#;
    design_fails(text, &GOOD_POLES, 1, &["uncontrollable", "0.5"]);
    let text = r#"{"a": [[0.5, 0.0], [0.0, 0.9]], "b": [[1.0], [1.0]], "c": [[0.0, 1.0]], "d": [[0.0]], "dt": 0.02}"#;
    design_fails(text, &GOOD_POLES, 1, &["unobservable", "0.5"]);
}

#[test]
fn design_absurdly_fast_poles_fail_cleanly() {
    // No such design is computable in f64; whatever the core does, the tool must answer with
    // one line and exit 1, not a panic (exit 101).
    let ct = std::fs::read_to_string(example("pendulum_ct.json")).unwrap();
    for p in ["1e12", "1e100", "1e200", "1e300"] {
        design_fails(
            &ct,
            &[&format!("--state-poles=-{p},-2{p}"), "--observer-poles=-5,-6"],
            1,
            &[],
        );
        design_fails(
            &ct,
            &["--state-poles=-3,-4", &format!("--observer-poles=-{p},-2{p}")],
            1,
            &[],
        );
    }
}

/// A plant with valid (finite) but extreme entries: the design may succeed (then it must be a
/// correct washout design) or fail as a numerical failure, with one line and exit 1 — never a
/// panic.
fn design_succeeds_or_fails_cleanly(plant_text: &str, args: &[&str]) {
    let (dir, plant, r) = design_in_tempdir(plant_text, args);
    if r.code == 0 {
        design_ok(&plant, args);
    } else {
        assert_error(&r, 1, &[]);
        assert_entries(dir.path(), &["plant.json"], &r);
    }
}

#[test]
fn design_extreme_entries_fail_cleanly() {
    let osc_b =
        r#"{"a": [[0.5, 1.0], [-1.0, 0.5]], "b": [[1e-200], [1e200]], "c": [[1.0, 0.0]], "d": [[0.0]], "dt": 0.02}"#;
    let osc_c =
        r#"{"a": [[0.5, 1.0], [-1.0, 0.5]], "b": [[0.0], [1.0]], "c": [[1e-200, 1e200]], "d": [[0.0]], "dt": 0.02}"#;
    for plant in [osc_b, osc_c] {
        for args in [
            &["--method", "lqr"][..],
            &["--method", "modal"][..],
            &["--method", "modal", "--zeta", "0.7"][..],
            &GOOD_POLES[..],
        ] {
            design_succeeds_or_fails_cleanly(plant, args);
        }
    }
}

#[test]
fn design_accepts_badly_scaled_plant() {
    // A = [[0.9, 1e4], [0, 0.5]] is diag(1, 1e-4)-similar to [[0.9, 1], [0, 0.5]]: poles 0.9
    // and 0.5, det(I − A) = 0.05, cond(I − A) ≈ 2e9. Theorem 2 applies; the state scaling of a
    // model file must not turn it into "a pole at z = 1".
    let dir = TempDir::new().unwrap();
    let plant = write_plant(
        &dir,
        "scaled.json",
        r#"{"a": [[0.9, 1e4], [0.0, 0.5]], "b": [[0.0], [1.0]], "c": [[1.0, 0.0]], "d": [[0.0]], "dt": 0.02}"#,
    );
    let d = design_ok(&plant, &["--state-poles=0.8,0.7", "--observer-poles=0.6,0.4"]);
    assert_same_poles(&d.closed_loop, &real(&[0.8, 0.7, 0.6, 0.4]), 1e-6, "closed loop");
}

// ---------------------------------------------------------------------------------------------
// Files
// ---------------------------------------------------------------------------------------------

fn design_args<'a>(plant: &'a str, out: &'a str) -> Vec<&'a str> {
    vec![
        "design",
        plant,
        "--state-poles=0.9,0.85",
        "--observer-poles=0.8,0.75",
        "-o",
        out,
    ]
}

#[test]
fn design_refuses_to_overwrite_without_force() {
    let dir = TempDir::new().unwrap();
    std::fs::write(dir.path().join("plant.json"), PENDULUM_OK).unwrap();
    std::fs::write(dir.path().join("out.json"), "precious").unwrap();
    let r = run_in(Some(dir.path()), design_args("plant.json", "out.json"));
    assert_error(&r, 2, &["out.json", "--force"]);
    assert!(r.stdout.is_empty(), "{r:?}");
    assert_eq!(
        std::fs::read_to_string(dir.path().join("out.json")).unwrap(),
        "precious"
    );
    assert_entries(dir.path(), &["out.json", "plant.json"], &r);

    // --force replaces it with a controller, atomically (no temp file left).
    let mut args = design_args("plant.json", "out.json");
    args.push("--force");
    let r = run_in(Some(dir.path()), &args);
    assert_eq!(r.code, 0, "{r:?}");
    assert_entries(dir.path(), &["out.json", "plant.json"], &r);
    let ctrl = read_model(&dir.path().join("out.json"));
    assert_eq!(ctrl.kind.as_deref(), Some("washout"));
    assert!(washout::check(&ctrl.system).unwrap().is_washout);
    assert_eq!(
        std::fs::read_to_string(dir.path().join("plant.json")).unwrap(),
        PENDULUM_OK
    );

    // A failing design with --force leaves the existing output alone.
    let before = std::fs::read_to_string(dir.path().join("out.json")).unwrap();
    let r = run_in(
        Some(dir.path()),
        [
            "design",
            "plant.json",
            "--state-poles=1.5,0.85",
            "--observer-poles=0.8,0.75",
            "-o",
            "out.json",
            "--force",
        ],
    );
    assert_error(&r, 2, &[]);
    assert_eq!(std::fs::read_to_string(dir.path().join("out.json")).unwrap(), before);
    assert_entries(dir.path(), &["out.json", "plant.json"], &r);
}

#[test]
fn design_refuses_output_equal_to_input() {
    let dir = TempDir::new().unwrap();
    std::fs::write(dir.path().join("plant.json"), PENDULUM_OK).unwrap();
    let plant_abs = dir.path().join("plant.json");
    let abs = plant_abs.to_str().unwrap();
    let dotted = format!("{}/./plant.json", dir.path().display());
    let mut cases: Vec<(&str, String)> = vec![
        ("plant.json", "plant.json".into()),
        ("plant.json", "./plant.json".into()),
        (abs, dotted),
    ];
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink("plant.json", dir.path().join("link.json")).unwrap();
        cases.push(("plant.json", "link.json".into()));
        cases.push(("link.json", "plant.json".into()));
    }
    for (input, out) in &cases {
        for force in [false, true] {
            let mut args = design_args(input, out);
            if force {
                args.push("--force");
            }
            let r = run_in(Some(dir.path()), &args);
            assert_error(&r, 2, &["input"]);
            assert_eq!(
                std::fs::read_to_string(&plant_abs).unwrap(),
                PENDULUM_OK,
                "the input must be unchanged ({input} -> {out}, force {force})"
            );
            let mut want = vec!["plant.json"];
            if cfg!(unix) {
                want.push("link.json");
            }
            assert_entries(dir.path(), &want, &r);
        }
    }
}

#[test]
fn design_writes_relative_output_in_current_folder() {
    let dir = TempDir::new().unwrap();
    std::fs::write(dir.path().join("plant.json"), PENDULUM_OK).unwrap();
    let r = run_in(Some(dir.path()), design_args("plant.json", "ctrl.json"));
    assert_eq!(r.code, 0, "{r:?}");
    assert!(r.stdout.contains("ctrl.json"), "the report says where it wrote\n{r:?}");
    assert_entries(dir.path(), &["ctrl.json", "plant.json"], &r);
    assert!(
        washout::check(&read_model(&dir.path().join("ctrl.json")).system)
            .unwrap()
            .is_washout
    );
}

// ---------------------------------------------------------------------------------------------
// Help
// ---------------------------------------------------------------------------------------------

#[test]
fn help_of_each_subcommand() {
    let r = run(["design", "--help"]);
    assert_eq!(r.code, 0, "{r:?}");
    for flag in [
        "--state-poles",
        "--observer-poles",
        "--output",
        "--method",
        "--force",
        "--zeta",
        "--keep",
        "--state-weight",
    ] {
        assert!(r.stdout.contains(flag), "design --help lists {flag}\n{r:?}");
    }
    let r = run(["inspect", "--help"]);
    assert_eq!(r.code, 0, "{r:?}");
    assert!(r.stdout.contains("--plant"), "{r:?}");
    let r = run(["--help"]);
    assert_eq!(r.code, 0, "{r:?}");
    assert!(r.stdout.contains("design") && r.stdout.contains("inspect"), "{r:?}");
    let r = run(["help", "design"]);
    assert_eq!(r.code, 0, "{r:?}");
    assert!(r.stdout.contains("--state-poles"), "{r:?}");
}

#[test]
fn unknown_subcommand() {
    assert_error(&run(["frobnicate"]), 2, &["frobnicate"]);
}

// ---------------------------------------------------------------------------------------------
// design: the acceptance policy (refusals with exit 1, warnings recorded in the file)
// ---------------------------------------------------------------------------------------------

/// A first-order discrete plant x⁺ = a x + u, y = x + d u (dt = 0.02) as JSON.
fn first_order(a: f64, d: f64) -> String {
    format!(r#"{{"a": [[{a:e}]], "b": [[1.0]], "c": [[1.0]], "d": [[{d:e}]], "dt": 0.02}}"#)
}

#[test]
fn design_refuses_nearly_singular_i_plus_qd() {
    // With one state, placement gives F = 0.2 − a and L = 0.3 − a, so Q′ = F L / (1 − a);
    // D = (−1 − 1e-11)/Q′ makes 1 + Q′D = −1e-11: a single-input plant, where a ratio of
    // singular values could never tell.
    let a = 0.5;
    let q = (0.2 - a) * (0.3 - a) / (1.0 - a);
    let r = design_fails(
        &first_order(a, (-1.0 - 1e-11) / q),
        &["--state-poles=0.2", "--observer-poles=0.3"],
        1,
        &["I + Q'D", "σ_min", "limit 1e-8"],
    );
    let sigma: f64 = printed_number(&r.stderr, "σ_min(I + Q'D) =");
    assert!((sigma - 1e-11).abs() < 1e-13, "σ_min reported as {sigma}\n{r:?}");
}

#[test]
fn design_refuses_loop_whose_poles_miss_near_z1_with_feedthrough() {
    // A pole 1e-7 from z = 1 and D = 0.2: D̂D ≈ 1 − 2e-6, so (I − D̂D)⁻¹ ≈ 6e5 inflates the
    // loop matrix to a norm of ~6e6 around poles of size 1, and its computed poles land ~6e-3
    // from the 0.5 and 0.4 the gains place.
    design_fails(
        &first_order(1.0 - 1e-7, 0.2),
        &["--state-poles=0.5", "--observer-poles=0.4"],
        1,
        &[
            "design refused",
            "closed-loop poles cannot be verified",
            "limit 1e-6",
            "norm",
        ],
    );
}

#[test]
fn design_accepts_equal_state_and_observer_poles() {
    // A pole shared by A + BF and A + LC is a double eigenvalue of the loop that no routine
    // resolves beyond √ε (the computed pairs split by ~3e-5 here); the design is fine and
    // must not be refused for it. The mean of each computed pair is well conditioned.
    let (dir, _, r) = design_in_tempdir(
        &std::fs::read_to_string(example("pendulum.json")).unwrap(),
        &["--state-poles=0.3,0.2", "--observer-poles=0.3,0.2"],
    );
    assert_eq!(r.code, 0, "{r:?}");
    let plant = read_model(&example("pendulum.json")).system;
    let k = read_model(&dir.path().join("out.json")).system;
    assert!(washout::check(&k).unwrap().is_washout);
    let mut cl = plant.closed_loop_with(&k).unwrap().poles().unwrap();
    cl.sort_by(|a, b| a.re.total_cmp(&b.re));
    for (pair, want) in cl.chunks(2).zip([0.2, 0.3]) {
        let mean = (pair[0] + pair[1]) / 2.0;
        assert!((mean - c(want, 0.0)).norm() < 1e-7, "pair {pair:?} around {want}");
    }
}

#[test]
fn design_warns_about_a_small_modulus_margin() {
    // Fast state feedback on the pendulum leaves a thin margin: written, with a warning.
    let d = design_ok(
        &example("pendulum.json"),
        &["--state-poles=0.5,0.4", "--observer-poles=0.3,0.2"],
    );
    let mm = d.ctrl.margins.as_ref().unwrap().modulus_margin.unwrap();
    assert!(mm < 0.2, "this design has a small margin, got {mm}");
    assert!(d.run.stderr.contains("warning: modulus margin"), "{:?}", d.run);
}

#[test]
fn design_warns_when_a_slow_mode_is_moved() {
    // A mode 0.01 from z = 1: LQR moves it (warning), the modal design keeps it (no warning).
    let dir = TempDir::new().unwrap();
    let plant = write_plant(
        &dir,
        "slow.json",
        r#"{"a": [[0.99, 0.0], [0.0, 0.5]], "b": [[1.0], [1.0]], "c": [[1.0, 1.0]], "d": [[0.0]], "dt": 0.02}"#,
    );
    let d = design_ok(&plant, &["--method", "lqr"]);
    let w: Vec<&str> = d
        .run
        .stderr
        .lines()
        .filter(|l| l.contains("moves the plant mode"))
        .collect();
    assert_eq!(w.len(), 1, "{:?}", d.run);
    assert!(w[0].contains("0.990000") && w[0].contains("--keep 0.03"), "{}", w[0]);
    let d = design_ok(&plant, &["--method", "modal"]);
    assert!(!d.run.stderr.contains("moves the plant mode"), "{:?}", d.run);
    assert!(
        d.closed_loop
            .iter()
            .filter(|p| (*p - c(0.99, 0.0)).norm() < 1e-9)
            .count()
            == 2,
        "the modal design keeps 0.99 in A + BF and A + LC: {:?}",
        d.closed_loop
    );
}

#[test]
fn inspect_states_the_policies_verdict() {
    let inspect = |poles: [&str; 2]| {
        let d = design_ok(&example("pendulum.json"), &poles);
        let ctrl = d.dir.path().join("controller.json");
        run([
            OsStr::new("inspect"),
            ctrl.as_os_str(),
            OsStr::new("--plant"),
            example("pendulum.json").as_os_str(),
        ])
    };
    // The thin-margin design of `design_warns_about_a_small_modulus_margin`: accepted with a
    // warning by the design policy, refused by the stricter policy for applying it.
    let r = inspect(["--state-poles=0.5,0.4", "--observer-poles=0.3,0.2"]);
    assert_eq!(r.code, 0, "{r:?}");
    assert!(
        r.stdout
            .contains("design policy: accepted, with warnings: modulus margin"),
        "{r:?}"
    );
    let apply = r
        .stdout
        .lines()
        .find(|l| l.starts_with("apply policy:"))
        .expect("apply verdict");
    assert!(apply.contains("refused") && apply.contains("below 0.3"), "{apply}");
    // A good design passes the design policy without a warning.
    let r = inspect(["--state-poles=0.95,0.94", "--observer-poles=0.95,0.9"]);
    assert!(r.stdout.contains("design policy: accepted\n"), "{r:?}");
}

#[test]
fn design_refuses_unstabilizable_and_undetectable_plants_naming_the_mode() {
    // An unstable mode (1.2, resp. 0.7 in continuous time) that u cannot reach, or y cannot
    // see: every method refuses with exit 1 and names the mode.
    let cases = [
        (
            r#"{"a": [[1.2, 0.0], [0.0, 0.5]], "b": [[0.0], [1.0]], "c": [[1.0, 1.0]], "d": [[0.0]], "dt": 0.02}"#,
            "1.200000",
            "uncontrollable",
        ),
        (
            r#"{"a": [[1.2, 0.0], [0.0, 0.5]], "b": [[1.0], [1.0]], "c": [[0.0, 1.0]], "d": [[0.0]], "dt": 0.02}"#,
            "1.200000",
            "unobservable",
        ),
        (
            r#"{"a": [[0.7, 0.0], [0.0, -2.0]], "b": [[0.0], [1.0]], "c": [[1.0, 1.0]], "d": [[0.0]]}"#,
            "0.700000",
            "uncontrollable",
        ),
    ];
    for (plant, mode, what) in cases {
        for args in [
            &["--method", "lqr"][..],
            &["--method", "modal"],
            &["--state-poles=-0.5,-0.4", "--observer-poles=-0.3,-0.2"],
        ] {
            let args: Vec<&str> = if plant.contains("dt") && args[0].starts_with("--state") {
                vec!["--state-poles=0.5,0.4", "--observer-poles=0.3,0.2"]
            } else {
                args.to_vec()
            };
            design_fails(plant, &args, 1, &["plant mode", mode, what, "not stable"]);
        }
    }
}

/// A 6-state discrete plant in states scaled by T = diag(logspace(−k, k)), as JSON: the
/// tridiagonal A (poles inside the unit circle, one unstable pair) becomes T A T⁻¹.
fn scaled_six_state(k: f64) -> String {
    let n = 6;
    let t: Vec<f64> = (0..n)
        .map(|i| 10f64.powf(-k + 2.0 * k * i as f64 / (n - 1) as f64))
        .collect();
    let a = DMatrix::from_fn(n, n, |i, j| match i as i64 - j as i64 {
        0 => 0.9 - 0.05 * i as f64,
        1 => 0.3,
        -1 => -0.35,
        _ => 0.0,
    });
    let b = DMatrix::from_fn(n, 1, |i, _| if i == n - 1 { 1.0 } else { 0.1 });
    let c = DMatrix::from_fn(1, n, |_, j| if j == 0 { 1.0 } else { 0.2 });
    let rows = |m: &DMatrix<f64>| {
        let r: Vec<String> = (0..m.nrows())
            .map(|i| {
                format!(
                    "[{}]",
                    (0..m.ncols())
                        .map(|j| format!("{:e}", m[(i, j)]))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })
            .collect();
        format!("[{}]", r.join(", "))
    };
    let ts = DMatrix::from_fn(n, n, |i, j| a[(i, j)] * t[i] / t[j]);
    let bs = DMatrix::from_fn(n, 1, |i, _| b[(i, 0)] * t[i]);
    let cs = DMatrix::from_fn(1, n, |_, j| c[(0, j)] / t[j]);
    format!(
        r#"{{"a": {}, "b": {}, "c": {}, "d": [[0.0]], "dt": 0.02}}"#,
        rows(&ts),
        rows(&bs),
        rows(&cs)
    )
}

#[test]
fn design_lqr_on_badly_scaled_cheap_and_noise_free_plants() {
    // The cases that used to fail with "eigenvalue at z = −1": states scaled by 10^±3 and
    // 10^±4, cheap control r = 1e-12, measurement noise 1e-10. Each is designed and passes every
    // check of `design_ok` (the weights q·I are those of the scaled states, so the designs
    // differ between scalings; the invariance of the Riccati solution itself is tested in
    // washout-core with consistently transformed weights).
    let dir = TempDir::new().unwrap();
    for k in [0.0, 3.0, 4.0] {
        let plant = write_plant(&dir, &format!("p{k}.json"), &scaled_six_state(k));
        for extra in [&[][..], &["--input-weight", "1e-12"], &["--measurement-noise", "1e-10"]] {
            let mut args = vec!["--method", "lqr"];
            args.extend_from_slice(extra);
            design_ok(&plant, &args);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// design --method h2
// ---------------------------------------------------------------------------------------------

#[test]
fn design_h2_needs_an_identified_model_and_a_valid_weight() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("k.json");
    let r = run([
        "design",
        example("pendulum.json").to_str().unwrap(),
        "--method",
        "h2",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_error(&r, 2, &["--method h2 needs an identified model", "noise_cov"]);
    assert!(!out.exists());
}

/// On the identified example record, H2 lowers J = var y + ρ var u below the modal design's
/// (both printed), the written controller is a washout controller (K(1) = 0 evaluated from the
/// file), and J recomputed from the file through the generic loop equals the printed J.
#[test]
fn design_h2_beats_the_modal_design_on_an_identified_model() {
    let dir = tempfile::tempdir().unwrap();
    let m = dir.path().join("m.json");
    let r = run([
        "identify",
        example("closed_loop.csv").to_str().unwrap(),
        "--input",
        "u",
        "--output",
        "y",
        "--order",
        "4",
        "-o",
        m.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 0, "{r:?}");
    let k = dir.path().join("k.json");
    let r = run([
        "design",
        m.to_str().unwrap(),
        "--method",
        "h2",
        "--effort-weight",
        "0.1",
        "-o",
        k.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 0, "{r:?}");
    let j_h2 = printed_number(&r.stdout, "J = var y + rho var u =");
    let j_modal = printed_number(
        &r.stdout,
        "modal washout design, K(1) = 0 (the command's modal options): J =",
    );
    assert!(j_h2 < j_modal, "H2 {j_h2} against modal {j_modal}\n{}", r.stdout);
    let model = read_model(&m);
    let ctrl = read_model(&k).system;
    let k1 = ctrl.dc_gain().unwrap();
    assert!(k1.norm() < 1e-9 * (1.0 + ctrl.d().norm()), "K(1) = {k1}");
    let dist = washout_core::washout::h2::Disturbance {
        k: model.k.clone().unwrap(),
        noise_cov: model.noise_cov.clone().unwrap(),
    };
    let j = washout_core::washout::h2::loop_cost(&model.system, &dist, 0.1, &ctrl).unwrap();
    assert!(
        (j.total - j_h2).abs() <= 1e-3 * j_h2,
        "recomputed {} against printed {j_h2}",
        j.total
    );
    let r = run([
        "design",
        m.to_str().unwrap(),
        "--method",
        "h2",
        "--effort-weight=-1",
        "-o",
        k.to_str().unwrap(),
        "--force",
    ]);
    assert_error(&r, 2, &["--effort-weight"]);
    // The double zero: n + 1 states, K(1) = 0 and K(1 + d) ~ d² (evaluated from the file).
    let k2 = dir.path().join("k2.json");
    let r = run([
        "design",
        m.to_str().unwrap(),
        "--method",
        "h2",
        "--blocking",
        "double",
        "-o",
        k2.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 0, "{r:?}");
    let c2 = read_model(&k2).system;
    assert_eq!(c2.nstates(), model.system.nstates() + 1);
    let at = |z: f64| c2.eval(C64::new(z, 0.0)).unwrap()[(0, 0)].norm();
    let order = (at(1.0 + 2e-4) / at(1.0 + 1e-4)).log2();
    assert!((order - 2.0).abs() < 0.05, "K(1 + d) ~ d^{order}");
}
