//! Reading model files, and writing outputs all-or-nothing; and reading the data files of
//! `identify` and `compare`.
//!
//! Outputs go through [`Outputs`]: every path a command will write is checked before any
//! computing (not an input file, not another output, a known extension, a folder that exists or
//! can be created and is writable, an existing file only with `--force` and only if it is a
//! regular file); the contents are written into a private staging folder beside each target
//! and renamed into place together at the end. A failure, SIGINT, SIGTERM or SIGHUP removes
//! the staging folders and any folder the command created, so nothing is left behind.

use crate::fail::{in_file, Failure};
use std::collections::BTreeMap;
use std::io::Read as _;
use std::path::{Component, Path, PathBuf};
use std::sync::Mutex;
use washout_core::format::{ModelFile, MAX_FILE_BYTES};
use washout_ident::csvio::{self, CsvRecord};

/// Opens `path` for reading if it is a regular file (`washout_ident::csvio::open_regular`: a
/// FIFO never blocks), with its length.
pub fn open_regular(path: &Path) -> Result<(std::fs::File, u64), Failure> {
    csvio::open_regular(path).map_err(|e| open_failure(path, e))
}

/// Refuses, without opening them, the `paths` that exist and are not regular files (a missing
/// one is reported when it is read).
pub fn refuse_special_files<'a>(paths: impl IntoIterator<Item = &'a PathBuf>) -> Result<(), Failure> {
    for p in paths {
        if std::fs::metadata(p).is_ok() {
            csvio::check_regular(p).map_err(|e| open_failure(p, e))?;
        }
    }
    Ok(())
}

fn open_failure(path: &Path, e: csvio::OpenError) -> Failure {
    match e {
        csvio::OpenError::Io(e) => Failure::input(format!("cannot read {}: {e}", path.display())),
        e => Failure::input(format!("{} is {e}", path.display())),
    }
}

/// Reads at most `limit` bytes of the regular file `path` as text, refusing a larger one
/// (`what` names it in the message).
pub fn read_capped(path: &Path, limit: u64, what: &str) -> Result<String, Failure> {
    let shown = if limit >= 1 << 20 {
        format!("{} MiB", limit >> 20)
    } else {
        format!("{} KiB", limit >> 10)
    };
    let too_big = || {
        Failure::input(format!(
            "{} is larger than {shown}; {what} is far smaller",
            path.display()
        ))
    };
    let (file, len) = open_regular(path)?;
    if len > limit {
        return Err(too_big());
    }
    let mut bytes = Vec::new();
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| Failure::input(format!("cannot read {}: {e}", path.display())))?;
    if bytes.len() as u64 > limit {
        return Err(too_big());
    }
    String::from_utf8(bytes).map_err(|e| {
        Failure::input(format!(
            "{}: not UTF-8 text (byte {})",
            path.display(),
            e.utf8_error().valid_up_to()
        ))
    })
}

/// Reads and validates a model JSON file: a regular file of at most [`MAX_FILE_BYTES`]
/// (checked before reading, and while reading for a file that grows).
pub fn read_model(path: &Path) -> Result<ModelFile, Failure> {
    let text = read_capped(path, MAX_FILE_BYTES, "a model file")?;
    ModelFile::from_json(&text).map_err(|e| in_file(path, e))
}

/// The absolute, normalized form of `p`, to tell whether two paths name the same file: the
/// longest existing ancestor with symbolic links resolved, then the rest with `.` and `..`
/// applied as written.
fn identity(p: &Path) -> PathBuf {
    let abs = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir().unwrap_or_default().join(p)
    };
    let comps: Vec<Component> = abs.components().collect();
    for split in (1..=comps.len()).rev() {
        let head: PathBuf = comps[..split].iter().collect();
        if let Ok(mut out) = std::fs::canonicalize(&head) {
            for c in &comps[split..] {
                match c {
                    Component::ParentDir => {
                        out.pop();
                    }
                    Component::CurDir => {}
                    c => out.push(c.as_os_str()),
                }
            }
            return out;
        }
    }
    abs
}

/// Device and inode of an existing file (hard links to one file share them).
#[cfg(unix)]
fn inode(p: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(p).ok().map(|m| (m.dev(), m.ino()))
}
#[cfg(not(unix))]
fn inode(_: &Path) -> Option<(u64, u64)> {
    None
}

/// Whether this process may create files in the existing folder `dir`.
#[cfg(unix)]
fn writable(dir: &Path) -> bool {
    use std::os::unix::ffi::OsStrExt;
    let Ok(c) = std::ffi::CString::new(dir.as_os_str().as_bytes()) else {
        return false;
    };
    // SAFETY: access(2) on a NUL-terminated path; it only reads the string.
    unsafe { libc::access(c.as_ptr(), libc::W_OK | libc::X_OK) == 0 }
}
#[cfg(not(unix))]
fn writable(dir: &Path) -> bool {
    std::fs::metadata(dir).is_ok_and(|m| !m.permissions().readonly())
}

/// One planned output.
struct Planned {
    path: PathBuf,
    id: PathBuf,
    flag: String,
    required: bool,
}

/// The outputs of one command, checked together before any computing ([module docs](self)).
pub struct Outputs {
    planned: Vec<Planned>,
    inputs: Vec<(PathBuf, Option<(u64, u64)>)>,
    force: bool,
}

impl Outputs {
    /// Outputs that must not be any of `inputs`; existing files are replaced only with `force`.
    pub fn new(inputs: &[&Path], force: bool) -> Self {
        Outputs {
            planned: Vec::new(),
            inputs: inputs.iter().map(|p| (identity(p), inode(p))).collect(),
            force,
        }
    }

    /// Plans `path` (given by `flag`, for the messages), which must end in one of
    /// `extensions` (any when empty); the command must produce it.
    pub fn plan(&mut self, flag: &str, path: &Path, extensions: &[&str]) -> Result<(), Failure> {
        self.plan_file(flag, path, extensions, true)
    }

    /// Plans `path` as [`plan`](Self::plan) does, for an output the command may not produce.
    pub fn plan_optional(&mut self, flag: &str, path: &Path, extensions: &[&str]) -> Result<(), Failure> {
        self.plan_file(flag, path, extensions, false)
    }

    fn plan_file(&mut self, flag: &str, path: &Path, extensions: &[&str], required: bool) -> Result<(), Failure> {
        let shown = path.display();
        if path.file_name().is_none() || path.as_os_str().to_string_lossy().ends_with(std::path::MAIN_SEPARATOR) {
            return Err(Failure::input(format!("{flag} {shown}: not a file name")));
        }
        if !extensions.is_empty() {
            let ext = path
                .extension()
                .map(|e| e.to_string_lossy().to_ascii_lowercase())
                .unwrap_or_default();
            if !extensions.contains(&ext.as_str()) {
                return Err(Failure::input(format!(
                    "{flag} {shown}: the extension must be {}",
                    extensions
                        .iter()
                        .map(|e| format!(".{e}"))
                        .collect::<Vec<_>>()
                        .join(" or ")
                )));
            }
        }
        let id = identity(path);
        let ino = inode(path);
        if self
            .inputs
            .iter()
            .any(|(i, n)| *i == id || (ino.is_some() && *n == ino))
        {
            return Err(Failure::input(format!(
                "{flag} {shown}: refusing to write over an input file"
            )));
        }
        if let Some(other) = self.planned.iter().find(|o| o.id == id) {
            return Err(Failure::input(format!(
                "{flag} {shown} is the same file as {} {}",
                other.flag,
                other.path.display()
            )));
        }
        match std::fs::symlink_metadata(path) {
            Ok(meta) if !meta.file_type().is_file() => {
                return Err(Failure::input(format!(
                    "{flag} {shown} exists and is a {}; only regular files are replaced",
                    csvio::file_kind(&meta.file_type())
                )));
            }
            Ok(_) if !self.force => {
                return Err(Failure::input(format!("{shown} exists; pass --force to replace it")));
            }
            _ => {}
        }
        // The nearest existing ancestor must be a writable folder.
        let dir = parent(path);
        let mut anc = dir.clone();
        loop {
            match std::fs::metadata(&anc) {
                Ok(m) if m.is_dir() => {
                    if !writable(&anc) {
                        return Err(Failure::input(format!(
                            "{flag} {shown}: the folder {} is not writable",
                            anc.display()
                        )));
                    }
                    break;
                }
                Ok(_) => {
                    return Err(Failure::input(format!(
                        "{flag} {shown}: {} is not a folder",
                        anc.display()
                    )));
                }
                Err(_) => match anc.parent().filter(|p| !p.as_os_str().is_empty()) {
                    Some(p) => anc = p.to_path_buf(),
                    None => anc = PathBuf::from("."),
                },
            }
        }
        self.planned.push(Planned {
            path: path.to_path_buf(),
            id,
            flag: flag.to_string(),
            required,
        });
        Ok(())
    }

    /// Creates the staging folders of the planned outputs (and their folders that do not exist
    /// yet); nothing is visible under the outputs' names until [`Staged::commit`].
    pub fn stage(self) -> Result<Staged, Failure> {
        let mut staged = Staged {
            files: BTreeMap::new(),
            committed: false,
            key: next_key(),
        };
        for p in self.planned {
            // The folder as [`identity`] resolves it (`sub/../x` is `./x`).
            let dir = parent(&p.id);
            let stage_dir = staged.prepare_dir(&dir)?;
            let name = p.path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
            staged.files.insert(
                p.path.clone(),
                Entry {
                    stage: stage_dir.join(name),
                    target: p.id.clone(),
                    required: p.required,
                },
            );
        }
        Ok(staged)
    }
}

fn parent(path: &Path) -> PathBuf {
    path.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_path_buf()
}

/// What a signal handler removes: staging folders and the folders created for outputs, per
/// staging key, in creation order.
static CLEANUP: Mutex<Vec<(u64, PathBuf)>> = Mutex::new(Vec::new());

fn next_key() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

/// Removes `dirs` (newest first): staging folders with their contents, created folders only
/// when empty.
fn remove_all(dirs: &[PathBuf]) {
    for d in dirs.iter().rev() {
        if d.file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with(STAGE_PREFIX))
        {
            // A writer may still be creating a file inside: retry until the folder is gone.
            for _ in 0..50 {
                let _ = std::fs::remove_dir_all(d);
                if !d.exists() {
                    break;
                }
            }
        } else {
            let _ = std::fs::remove_dir(d);
        }
    }
}

const STAGE_PREFIX: &str = ".washout-staging-";

/// Installs, once, the handler that removes every registered folder on SIGINT, SIGTERM or
/// SIGHUP and exits with 128 + the signal number.
fn install_handler() {
    #[cfg(unix)]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
            let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP]) else {
                return;
            };
            std::thread::spawn(move || {
                if let Some(sig) = signals.forever().next() {
                    // Hold the lock to the end: no new staging folder can be registered.
                    let guard = CLEANUP.lock().unwrap_or_else(|e| e.into_inner());
                    let dirs: Vec<PathBuf> = guard.iter().map(|(_, d)| d.clone()).collect();
                    remove_all(&dirs);
                    std::process::exit(128 + sig);
                }
            });
        });
    }
}

/// One staged output.
struct Entry {
    /// Where it is written first.
    stage: PathBuf,
    /// The resolved path it is renamed to ([`identity`] of the path given).
    target: PathBuf,
    required: bool,
}

/// Planned outputs with their staging paths ([`Outputs::stage`]); dropped without
/// [`commit`](Staged::commit), it removes everything it created.
pub struct Staged {
    /// The output as given → its staging.
    files: BTreeMap<PathBuf, Entry>,
    committed: bool,
    key: u64,
}

impl Staged {
    /// The staging folder for outputs in `dir` (created with `dir` if needed).
    fn prepare_dir(&mut self, dir: &Path) -> Result<PathBuf, Failure> {
        install_handler();
        let mut missing = Vec::new();
        let mut d = dir.to_path_buf();
        while !d.exists() {
            missing.push(d.clone());
            match d.parent().filter(|p| !p.as_os_str().is_empty()) {
                Some(p) => d = p.to_path_buf(),
                None => break,
            }
        }
        let stage = dir.join(format!("{STAGE_PREFIX}{}-{}", std::process::id(), self.key));
        let mut reg = CLEANUP.lock().unwrap_or_else(|e| e.into_inner());
        for m in missing.iter().rev() {
            std::fs::create_dir(m)
                .map_err(|e| Failure::input(format!("cannot create the folder {}: {e}", m.display())))?;
            reg.push((self.key, m.clone()));
        }
        if !reg.iter().any(|(k, p)| *k == self.key && *p == stage) {
            std::fs::create_dir(&stage)
                .map_err(|e| Failure::input(format!("cannot write in the folder {}: {e}", dir.display())))?;
            reg.push((self.key, stage.clone()));
        }
        Ok(stage)
    }

    /// Where to write the output `path` (a planned one) before the commit: a file of the same
    /// name (so the same extension) in the staging folder.
    pub fn path(&self, path: &Path) -> PathBuf {
        match self.files.get(path) {
            Some(e) => e.stage.clone(),
            // A programming error, not an input: every caller plans its outputs first.
            None => panic!("{} was not planned", path.display()),
        }
    }

    /// Writes `contents` for the output `path` (a planned one) into the staging folder.
    pub fn write(&self, path: &Path, contents: &[u8]) -> Result<(), Failure> {
        std::fs::write(self.path(path), contents)
            .map_err(|e| Failure::input(format!("cannot write {}: {e}", path.display())))
    }

    /// Moves every staged output into place (renames within each folder) and removes the
    /// outputs that were planned as optional, not produced this time and left from an earlier
    /// run (only `--force` lets those exist); then removes the staging folders. Every required
    /// output must have been written. Files about to be replaced are first hard-linked into
    /// the staging folder, so that a rename failing part-way puts every old file back.
    pub fn commit(mut self) -> Result<Vec<PathBuf>, Failure> {
        if let Some((p, _)) = self.files.iter().find(|(_, e)| e.required && !e.stage.is_file()) {
            return Err(Failure {
                message: format!("{} was not produced", p.display()),
                code: 1,
            });
        }
        let reg = CLEANUP.lock().unwrap_or_else(|e| e.into_inner());
        let entries: Vec<(&PathBuf, &Entry)> = self.files.iter().collect();
        let backups: Vec<Option<PathBuf>> = entries
            .iter()
            .enumerate()
            .map(|(i, (_, e))| {
                std::fs::symlink_metadata(&e.target).ok()?;
                let backup = e.stage.with_file_name(format!(".old-{i}"));
                std::fs::hard_link(&e.target, &backup).ok().map(|_| backup)
            })
            .collect();
        let mut placed: Vec<usize> = Vec::new();
        for (i, (path, e)) in entries.iter().enumerate() {
            let result = if e.stage.is_file() {
                std::fs::rename(&e.stage, &e.target)
            } else if backups[i].is_some() {
                std::fs::remove_file(&e.target)
            } else {
                continue;
            };
            if let Err(err) = result {
                // Put the old files back (or remove the new ones that replaced nothing).
                for &j in placed.iter().rev() {
                    let target = &entries[j].1.target;
                    match &backups[j] {
                        Some(b) => {
                            let _ = std::fs::rename(b, target);
                        }
                        None => {
                            let _ = std::fs::remove_file(target);
                        }
                    }
                }
                drop(reg);
                return Err(Failure::input(format!("cannot write {}: {err}", path.display())));
            }
            placed.push(i);
        }
        let written: Vec<PathBuf> = entries
            .iter()
            .enumerate()
            .filter(|(i, _)| placed.contains(i))
            .filter(|(_, (_, e))| e.target.is_file())
            .map(|(_, (p, _))| (*p).clone())
            .collect();
        // The outputs are in place: forget the created folders, remove the staging ones (under
        // the lock, so that a signal now finds nothing half removed).
        let mut reg = reg;
        let mine: Vec<PathBuf> = reg
            .iter()
            .filter(|(k, p)| {
                *k == self.key
                    && p.file_name()
                        .is_some_and(|n| n.to_string_lossy().starts_with(STAGE_PREFIX))
            })
            .map(|(_, p)| p.clone())
            .collect();
        remove_all(&mine);
        reg.retain(|(k, _)| *k != self.key);
        self.committed = true;
        Ok(written)
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if self.committed {
            return;
        }
        let mut reg = CLEANUP.lock().unwrap_or_else(|e| e.into_inner());
        let mine: Vec<PathBuf> = reg
            .iter()
            .filter(|(k, _)| *k == self.key)
            .map(|(_, p)| p.clone())
            .collect();
        reg.retain(|(k, _)| *k != self.key);
        remove_all(&mine);
    }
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
