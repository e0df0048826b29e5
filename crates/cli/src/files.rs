//! Reading model files and writing outputs atomically (temp file in the same folder, then
//! rename), never over a file the user gave as input, and never over an existing file unless
//! `--force` was given; and reading the data files of `identify` and `compare`.

use crate::fail::{in_file, Failure};
use std::path::{Path, PathBuf};
use washout_core::format::ModelFile;
use washout_ident::csvio::CsvRecord;

/// Reads and validates a model JSON file.
pub fn read_model(path: &Path) -> Result<ModelFile, Failure> {
    let text =
        std::fs::read_to_string(path).map_err(|e| Failure::input(format!("cannot read {}: {e}", path.display())))?;
    ModelFile::from_json(&text).map_err(|e| in_file(path, e))
}

/// Checks that `out` may be written: not one of `inputs`, not an existing file without `force`.
pub fn check_output(out: &Path, inputs: &[&Path], force: bool) -> Result<(), Failure> {
    let canon = |p: &Path| std::fs::canonicalize(p).ok();
    if let Some(o) = canon(out) {
        if inputs.iter().any(|i| canon(i).as_ref() == Some(&o)) {
            return Err(Failure::input(format!(
                "refusing to write over the input file {}",
                out.display()
            )));
        }
        if !force {
            return Err(Failure::input(format!(
                "{} exists; pass --force to replace it",
                out.display()
            )));
        }
    }
    Ok(())
}

/// Writes `contents` to `path` atomically (temp file beside it, synced, renamed), creating the
/// folder first if needed.
pub fn write_atomic(path: &Path, contents: &str) -> Result<(), Failure> {
    if path.file_name().is_none() {
        return Err(Failure::input(format!("{} is not a file name", path.display())));
    }
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !dir.exists() {
        std::fs::create_dir_all(dir)
            .map_err(|e| Failure::input(format!("cannot create the folder {}: {e}", dir.display())))?;
    }
    washout_console::recorder::write_atomic(path, contents)
        .map_err(|e| Failure::input(format!("cannot write {}: {e}", path.display())))
}

/// The experiments (a [`CsvRecord`], one experiment per file, each file read once), and the
/// sampling time their `t` columns give (if they have one).
pub struct Experiments {
    pub record: CsvRecord,
    pub dt_from_t: Option<(f64, PathBuf)>,
}

/// Reads one experiment per file with the named columns (`csvio::CsvRecord`: parsed once, in
/// parallel chunks; memory bounded whatever the length); the files with a `t` column must
/// agree on the sampling time. The one place the commands read data files.
pub fn read_experiments(
    paths: &[PathBuf],
    inputs: &[String],
    outputs: &[String],
    dt: Option<f64>,
) -> Result<Experiments, Failure> {
    let record = CsvRecord::open(paths, inputs, outputs, dt).map_err(crate::fail::ident)?;
    let mut dt_from_t: Option<(f64, PathBuf)> = None;
    for (p, step) in paths.iter().zip(record.time_steps()) {
        let Some(step) = step else { continue };
        if let Some((d0, p0)) = &dt_from_t {
            if (step - d0).abs() > 1e-6 * d0 {
                return Err(Failure::input(format!(
                    "{}: sampling time {step} s differs from {d0} s of {}",
                    p.display(),
                    p0.display()
                )));
            }
        } else {
            dt_from_t = Some((step, p.clone()));
        }
    }
    Ok(Experiments { record, dt_from_t })
}
