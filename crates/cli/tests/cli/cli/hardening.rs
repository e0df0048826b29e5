//! The input and output rules against hostile or careless use (docs/formats.md): model files
//! that cannot be misread, sizes bounded before the work, non-regular files refused, outputs
//! checked together before the work and written all-or-nothing, `--force` for regular files
//! only, and a signal that leaves nothing behind.

use super::{assert_entries, assert_error, entries, example, run_in, Run, GOOD_POLES};
use proptest::prelude::*;
use std::path::Path;
use std::process::Command;
use tempfile::TempDir;

const PLANT: &str =
    r#"{"a": [[1.0862, 0.02], [0.0, 0.9206]], "b": [[0.0], [0.02]], "c": [[1.0, 0.0]], "d": [[0.0]], "dt": 0.02}"#;

fn design_args<'a>(plant: &'a str, out: &'a str) -> Vec<&'a str> {
    let mut v = vec!["design", plant];
    v.extend(GOOD_POLES);
    v.extend(["-o", out]);
    v
}

/// Runs `design plant.json <poles> -o out.json` in a folder holding `plant.json` = `text`.
fn design_text(text: &str) -> (TempDir, Run) {
    let dir = TempDir::new().unwrap();
    std::fs::write(dir.path().join("plant.json"), text).unwrap();
    let r = run_in(Some(dir.path()), design_args("plant.json", "out.json"));
    (dir, r)
}

#[test]
fn unknown_keys_are_refused_with_the_key_that_was_meant() {
    for (key, meant) in [("Ts", "dt"), ("A", "a"), ("noise", "noise_cov"), ("dtt", "dt")] {
        let text = PLANT.replacen("\"dt\"", &format!("\"{key}\""), 1);
        let text = if key == "A" {
            PLANT.replacen("\"a\"", "\"A\"", 1)
        } else if key == "noise" {
            PLANT.replacen('}', ", \"noise\": [[1.0]]}", 1)
        } else {
            text
        };
        let (dir, r) = design_text(&text);
        assert_error(
            &r,
            2,
            &[&format!("unknown key `{key}`"), &format!("did you mean `{meant}`")],
        );
        assert_entries(dir.path(), &["plant.json"], &r);
    }
    let (_, r) = design_text(&PLANT.replacen('}', r#", "margins": {"gm": 2.0}}"#, 1));
    assert_error(&r, 2, &["unknown key `gm` in `margins`"]);
    let (_, r) = design_text(&PLANT.replacen('}', r#", "kind": "pid"}"#, 1));
    assert_error(&r, 2, &["kind"]);
}

#[test]
fn a_plant_needs_inputs_and_outputs() {
    let no_inputs = r#"{"a": [[0.9]], "b": [[]], "c": [[1.0]], "d": [[]], "dt": 0.02}"#;
    let (dir, r) = design_text(no_inputs);
    assert_error(&r, 2, &["0 input(s)", "at least one"]);
    assert_entries(dir.path(), &["plant.json"], &r);
    let nothing = r#"{"a": [], "b": [], "c": [], "d": []}"#;
    let (_, r) = design_text(nothing);
    assert_error(&r, 2, &["0 input(s) and 0 output(s)"]);
    let no_outputs = r#"{"a": [[0.9]], "b": [[1.0]], "c": [], "d": [], "dt": 0.02}"#;
    let (_, r) = design_text(no_outputs);
    assert_error(&r, 2, &["C has 0 columns"]);
}

/// A diagonal stable plant with `n` states, one input, one output.
fn big_plant(n: usize) -> String {
    let row = |i: usize| {
        let v: Vec<&str> = (0..n).map(|j| if i == j { "0.5" } else { "0" }).collect();
        format!("[{}]", v.join(","))
    };
    let a: Vec<String> = (0..n).map(row).collect();
    let b = vec!["[1]"; n].join(",");
    let c = vec!["1"; n].join(",");
    format!(
        r#"{{"dt": 0.02, "a": [{}], "b": [{b}], "c": [[{c}]], "d": [[0]]}}"#,
        a.join(",")
    )
}

#[test]
fn model_size_is_bounded_before_the_work() {
    // n = 3000 made `inspect` run for minutes and `design` for hours: refused while parsing.
    for n in [401, 3000] {
        let dir = TempDir::new().unwrap();
        std::fs::write(dir.path().join("big.json"), big_plant(n)).unwrap();
        let r = run_in(Some(dir.path()), ["inspect", "big.json"]);
        assert_error(&r, 2, &["big.json", "at most 400 states"]);
        let r = run_in(Some(dir.path()), design_args("big.json", "k.json"));
        assert_error(&r, 2, &["at most 400 states"]);
        assert_entries(dir.path(), &["big.json"], &r);
    }
    // Design takes at most 200 states (inspect reads up to 400).
    let dir = TempDir::new().unwrap();
    std::fs::write(dir.path().join("ok.json"), big_plant(201)).unwrap();
    let r = run_in(Some(dir.path()), ["inspect", "ok.json"]);
    assert_eq!(r.code, 0, "{r:?}");
    let r = run_in(Some(dir.path()), design_args("ok.json", "k.json"));
    assert_error(&r, 2, &["201 states; design takes at most 200"]);
    // The file size: 64 MiB of blanks is refused from its metadata.
    let pad = dir.path().join("pad.json");
    let f = std::fs::File::create(&pad).unwrap();
    f.set_len((64 << 20) + 1).unwrap();
    let r = run_in(Some(dir.path()), ["inspect", "pad.json"]);
    assert_error(&r, 2, &["pad.json", "larger than 64 MiB"]);
}

fn mkfifo(path: &Path) {
    let ok = Command::new("mkfifo").arg(path).status().unwrap().success();
    assert!(ok, "mkfifo {}", path.display());
}

#[test]
fn non_regular_input_files_are_refused() {
    let dir = TempDir::new().unwrap();
    let fifo = dir.path().join("fifo.json");
    mkfifo(&fifo);
    for (file, kind) in [("/dev/zero", "device"), ("fifo.json", "FIFO"), (".", "folder")] {
        for argv in [vec!["inspect", file], design_args(file, "k.json")] {
            let r = run_in(Some(dir.path()), &argv);
            assert_error(&r, 2, &["not a regular file", kind]);
        }
        let r = run_in(Some(dir.path()), ["console", "--controller", file, "--port", "0"]);
        assert_error(&r, 2, &["not a regular file"]);
    }
    let none = Run {
        code: 0,
        stdout: String::new(),
        stderr: String::new(),
    };
    assert_entries(dir.path(), &["fifo.json"], &none);
}

#[test]
fn force_replaces_regular_files_only() {
    let dir = TempDir::new().unwrap();
    let plant = example("pendulum.json");
    let plant = plant.to_str().unwrap();
    mkfifo(&dir.path().join("fifo.json"));
    std::os::unix::fs::symlink(dir.path().join("target.json"), dir.path().join("link.json")).unwrap();
    std::fs::write(dir.path().join("target.json"), "keep").unwrap();
    std::fs::create_dir(dir.path().join("sub.json")).unwrap();
    for (out, kind) in [
        ("/dev/null", "device"),
        ("fifo.json", "FIFO"),
        ("link.json", "symbolic link"),
        ("sub.json", "folder"),
    ] {
        let mut argv = design_args(plant, out);
        argv.push("--force");
        let r = run_in(Some(dir.path()), &argv);
        assert_error(&r, 2, &[out, kind, "only regular files are replaced"]);
    }
    assert_eq!(std::fs::read_to_string(dir.path().join("target.json")).unwrap(), "keep");
    let meta = std::fs::metadata("/dev/null").unwrap();
    assert!(!meta.is_file(), "/dev/null is still a device");
    // A regular file is replaced with --force, and only with it.
    std::fs::write(dir.path().join("k.json"), "old").unwrap();
    let r = run_in(Some(dir.path()), design_args(plant, "k.json"));
    assert_error(&r, 2, &["exists; pass --force"]);
    let mut argv = design_args(plant, "k.json");
    argv.push("--force");
    let r = run_in(Some(dir.path()), &argv);
    assert_eq!(r.code, 0, "{r:?}");
    assert!(std::fs::read_to_string(dir.path().join("k.json"))
        .unwrap()
        .contains("\"kind\""));
    assert_entries(
        dir.path(),
        &["fifo.json", "k.json", "link.json", "sub.json", "target.json"],
        &r,
    );
}

/// `identify` on the example data with the given output flags, in a fresh folder holding
/// `data.csv`.
fn identify_outputs(flags: &[&str]) -> (TempDir, Run) {
    let dir = TempDir::new().unwrap();
    std::fs::copy(example("closed_loop.csv"), dir.path().join("data.csv")).unwrap();
    let mut argv = vec!["identify", "data.csv", "--input", "u", "--output", "y", "--order", "2"];
    argv.extend(flags);
    let r = run_in(Some(dir.path()), &argv);
    (dir, r)
}

#[test]
fn outputs_that_collide_or_cannot_be_written_fail_before_the_work_and_leave_nothing() {
    let cases: [(&[&str], &[&str]); 6] = [
        (
            &["-o", "same.json", "--report", "same.json"],
            &["--report same.json is the same file as -o same.json"],
        ),
        (
            &["-o", "m.json", "--plot", "./m.json"],
            &["the extension must be .svg or .png"],
        ),
        (
            &["-o", "m.json", "--plot", "m.png", "--report", "sub/../m.png"],
            &["--plot m.png is the same file as --report sub/../m.png"],
        ),
        (
            &["-o", "m.json", "--plot", "plot.txt"],
            &["--plot plot.txt: the extension must be .svg or .png"],
        ),
        (
            &["-o", "m.json", "--plot", "data.csv/p.svg"],
            &["data.csv is not a folder"],
        ),
        (&["-o", "m.json", "--report", "/proc/washout-report.txt"], &["/proc"]),
    ];
    for (flags, needles) in cases {
        let (dir, r) = identify_outputs(flags);
        assert_error(&r, 2, needles);
        assert!(r.stdout.is_empty(), "nothing is computed or printed\n{r:?}");
        assert_entries(dir.path(), &["data.csv"], &r);
    }
    // Writing over the data is refused, by any name for it.
    let (dir, r) = identify_outputs(&["-o", "m.json", "--report", "data.csv"]);
    assert_error(&r, 2, &["refusing to write over an input file"]);
    std::fs::hard_link(dir.path().join("data.csv"), dir.path().join("alias.txt")).unwrap();
    let r = run_in(
        Some(dir.path()),
        [
            "identify",
            "data.csv",
            "--input",
            "u",
            "--output",
            "y",
            "-o",
            "m.json",
            "--report",
            "alias.txt",
            "--force",
        ],
    );
    assert_error(&r, 2, &["refusing to write over an input file"]);
    // Missing folders are created, and all three outputs appear.
    let (dir, r) = identify_outputs(&["-o", "new/deeper/m.json"]);
    assert_eq!(r.code, 0, "{r:?}");
    assert_eq!(
        entries(&dir.path().join("new/deeper")),
        ["m.json", "m.report.txt", "m.svg"]
            .iter()
            .map(|s| s.to_string())
            .collect()
    );
}

#[test]
fn a_failure_after_the_outputs_are_staged_leaves_no_folder_behind() {
    // The plant has a pole at z = 1: design fails after staging -o new/k.json.
    let dir = TempDir::new().unwrap();
    let integrator = r#"{"a": [[1.0]], "b": [[1.0]], "c": [[1.0]], "d": [[0.0]], "dt": 0.02}"#;
    std::fs::write(dir.path().join("p.json"), integrator).unwrap();
    let r = run_in(Some(dir.path()), design_args("p.json", "new/sub/k.json"));
    assert_error(&r, 1, &["no washout controller exists"]);
    assert_entries(dir.path(), &["p.json"], &r);
}

#[test]
fn experiment_refuses_bad_operators_and_a_busy_folder_before_running() {
    let dir = TempDir::new().unwrap();
    let cases = [
        (r#"{"delay": 1e300}"#, "`delay` = 1e300: must be shorter than the run"),
        (r#"{"delay": -0.1}"#, "`delay` = -0.1: must be >= 0"),
        (r#"{"muscle_lag": -0.01}"#, "`muscle_lag`"),
        (r#"{"remnant_std": -1}"#, "`remnant_std`"),
        (r#"{"obs_std": [0, 0, -1, 0, 0]}"#, "`obs_std`"),
        (r#"{"tremor_band": [12, 8]}"#, "`tremor_band`"),
        (r#"{"tremor_band": [8, 40]}"#, "Nyquist"),
        (r#"{"trim_err": 1.5}"#, "`trim_err`"),
        (r#"{"dealy": 0.2}"#, "unknown field `dealy`"),
        (r#"{"delay": "x"}"#, "op.json"),
    ];
    for (json, needle) in cases {
        std::fs::write(dir.path().join("op.json"), json).unwrap();
        let r = run_in(Some(dir.path()), ["experiment", "--operator", "op.json", "--out", "o"]);
        assert_error(&r, 2, &[needle]);
        assert_entries(dir.path(), &["op.json"], &r);
    }
    for argv in [
        vec!["experiment", "--runs", "0"],
        vec!["experiment", "--runs", "100000"],
        vec!["experiment", "--scatter", "NaN"],
        vec!["experiment", "--effort-weight", "-1"],
        vec!["experiment", "--operator", "/dev/zero"],
        vec!["experiment", "--out", "op.json"],
    ] {
        let r = run_in(Some(dir.path()), &argv);
        assert_error(&r, 2, &[]);
        assert_entries(dir.path(), &["op.json"], &r);
    }
    // A folder with anything in it is written into only with --force.
    std::fs::create_dir(dir.path().join("busy")).unwrap();
    std::fs::write(dir.path().join("busy/notes.txt"), "mine").unwrap();
    let r = run_in(Some(dir.path()), ["experiment", "--out", "busy"]);
    assert_error(&r, 2, &["--out busy is not empty; pass --force"]);
    assert_eq!(entries(&dir.path().join("busy")).len(), 1);
    // With --force, an output name taken by a folder is still refused before running.
    std::fs::create_dir(dir.path().join("busy/fig5.png")).unwrap();
    let r = run_in(Some(dir.path()), ["experiment", "--out", "busy", "--force"]);
    assert_error(&r, 2, &["fig5.png", "only regular files are replaced"]);
}

/// SIGINT or SIGTERM while `experiment` writes its outputs: nothing of them is left.
#[test]
fn a_signal_while_writing_leaves_nothing_behind() {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        let dir = TempDir::new().unwrap();
        let out = dir.path().join("o");
        let mut child = Command::new(env!("CARGO_BIN_EXE_washout"))
            .args(["experiment", "--runs", "1", "--out"])
            .arg(&out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        // Wait until the write phase: a staged file appears in the staging folder.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
        let staging = loop {
            let found = std::fs::read_dir(&out).ok().and_then(|mut it| {
                it.find_map(|e| {
                    let e = e.ok()?;
                    let dir = e.path();
                    (e.file_name().to_string_lossy().starts_with(".washout-staging-")
                        && std::fs::read_dir(&dir).ok()?.next().is_some())
                    .then_some(dir)
                })
            });
            if let Some(d) = found {
                break d;
            }
            assert!(std::time::Instant::now() < deadline, "no write phase seen");
            assert!(
                child.try_wait().unwrap().is_none(),
                "finished before the write phase was seen"
            );
            std::thread::sleep(std::time::Duration::from_millis(2));
        };
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(child.id() as i32, sig) };
        let status = child.wait().unwrap();
        use std::os::unix::process::ExitStatusExt;
        assert!(
            status.code() == Some(128 + sig) || status.signal() == Some(sig),
            "ended by the signal: {status:?}"
        );
        assert!(!staging.exists(), "the staging folder is gone");
        assert!(
            !out.exists(),
            "the output folder it created is gone: {:?}",
            entries(&out)
        );
        assert!(entries(dir.path()).is_empty());
    }
}

// ---------------------------------------------------------------------------------------------
// Property tests: the binary on mutated model files and pole lists
// ---------------------------------------------------------------------------------------------

/// Valid model texts to mutate.
const SEEDS: [&str; 3] = [
    PLANT,
    r#"{"a": [], "b": [], "c": [], "d": [[2.0, 1.0]]}"#,
    r#"{"a": [[0.9, 0.1], [0.0, 0.8]], "b": [[0.0], [1.0]], "c": [[1.0, 0.0]], "d": [[0.0]], "dt": 0.02, "k": [[0.1], [0.2]], "noise_cov": [[0.01]]}"#,
];

fn mutated() -> impl Strategy<Value = Vec<u8>> {
    let edits = prop::collection::vec((0usize..400, 0u8..4, any::<u8>()), 1..6);
    (0usize..SEEDS.len(), edits).prop_map(|(s, edits)| {
        let mut b = SEEDS[s].as_bytes().to_vec();
        for (at, kind, byte) in edits {
            let i = at % (b.len() + 1);
            match kind {
                0 if i < b.len() => {
                    b.remove(i);
                }
                1 => b.insert(i, b"{}[],:\"0123456789.eE-+naNIfdt "[byte as usize % 30]),
                2 if i < b.len() => b[i] = byte,
                _ => b.truncate(i),
            }
        }
        b
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, failure_persistence: None, rng_seed: proptest::test_runner::RngSeed::Fixed(300), ..ProptestConfig::default() })]

    /// Whatever the model file, `design` exits 0, 1 or 2; a failure is one line and leaves
    /// nothing; a success leaves exactly the controller.
    #[test]
    fn design_on_mutated_model_files(text in mutated()) {
        let dir = TempDir::new().unwrap();
        std::fs::write(dir.path().join("plant.json"), &text).unwrap();
        let r = run_in(Some(dir.path()), ["design", "plant.json", "--method", "lqr", "-o", "k.json"]);
        prop_assert!(matches!(r.code, 0..=2), "{r:?}");
        if r.code == 0 {
            prop_assert_eq!(entries(dir.path()).len(), 2, "{:?}", r);
        } else {
            prop_assert_eq!(r.stderr.lines().count(), 1, "{:?}", r);
            prop_assert!(r.stderr.starts_with("error: ") && !r.stderr.contains("panicked"), "{:?}", r);
            prop_assert_eq!(entries(dir.path()).len(), 1, "{:?}", r);
        }
    }

    /// Pole lists made of the characters of pole lists: a design, or one error line and
    /// nothing written.
    #[test]
    fn design_on_arbitrary_pole_lists(list in "[-+0-9.,eEij nafNI]{0,24}") {
        let dir = TempDir::new().unwrap();
        let r = run_in(Some(dir.path()), ["design", example("pendulum.json").to_str().unwrap(),
                     &format!("--state-poles={list}"), "--observer-poles=0.8,0.75", "-o", "k.json"]);
        prop_assert!(matches!(r.code, 0..=2), "{r:?}");
        if r.code != 0 {
            prop_assert_eq!(r.stderr.lines().count(), 1, "{:?}", r);
            prop_assert!(entries(dir.path()).is_empty(), "{:?}", r);
        }
    }
}

/// Design settings that cannot be used are a usage error about the flags (exit 2, one line,
/// the flags as written on the command line, no file blamed, nothing written).
#[test]
fn bad_design_settings_name_their_flags() {
    let dir = TempDir::new().unwrap();
    std::fs::write(dir.path().join("plant.json"), PLANT).unwrap();
    for (args, words) in [
        (
            vec!["--method", "modal", "--state-weight", "0"],
            vec![
                "--state-weight",
                "--input-weight",
                "--process-noise",
                "--measurement-noise",
            ],
        ),
        (vec!["--method", "poles"], vec!["--method poles needs --state-poles"]),
        (vec!["--method", "h2"], vec!["--method h2 needs", "`k`"]),
    ] {
        let mut all = vec!["design", "plant.json", "-o", "out.json"];
        all.extend(&args);
        let r = run_in(Some(dir.path()), all);
        let mut want = words.clone();
        want.push("error:");
        assert_error(&r, 2, &want);
        for bare in ["state_weight", "input_weight", "plant.json"] {
            assert!(!r.stderr.contains(bare), "{args:?}: `{bare}` in {:?}", r.stderr);
        }
        assert_entries(dir.path(), &["plant.json"], &r);
    }
}
