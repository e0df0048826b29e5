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
use washout_ident::csvio::CsvRecord;

/// Opens `path` for reading if it is a regular file (not a folder, FIFO, device or socket),
/// with its length. On Unix the file is opened without blocking and checked through the open
/// descriptor, so a FIFO never blocks the command and nothing can swap the file in between.
pub fn open_regular(path: &Path) -> Result<(std::fs::File, u64), Failure> {
    let cannot = |e: std::io::Error| Failure::input(format!("cannot read {}: {e}", path.display()));
    // Refuse what is visibly not a file before opening it.
    let meta = std::fs::metadata(path).map_err(cannot)?;
    if !meta.is_file() {
        return Err(not_regular(path, &meta));
    }
    let mut opts = std::fs::OpenOptions::new();
    opts.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.custom_flags(libc::O_NONBLOCK);
    }
    let file = opts.open(path).map_err(cannot)?;
    let meta = file.metadata().map_err(cannot)?;
    if !meta.is_file() {
        return Err(not_regular(path, &meta));
    }
    Ok((file, meta.len()))
}

/// Checks, without opening it, that `path` is a regular file, and returns its length.
pub fn regular_input(path: &Path) -> Result<u64, Failure> {
    let meta = std::fs::metadata(path).map_err(|e| Failure::input(format!("cannot read {}: {e}", path.display())))?;
    if !meta.is_file() {
        return Err(not_regular(path, &meta));
    }
    Ok(meta.len())
}

fn not_regular(path: &Path, meta: &std::fs::Metadata) -> Failure {
    Failure::input(format!(
        "{} is not a regular file (a {})",
        path.display(),
        file_kind(&meta.file_type())
    ))
}

fn file_kind(t: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "FIFO";
        }
        if t.is_char_device() || t.is_block_device() {
            return "device";
        }
        if t.is_socket() {
            return "socket";
        }
    }
    if t.is_dir() {
        "folder"
    } else if t.is_symlink() {
        "symbolic link"
    } else {
        "special file"
    }
}

/// Reads and validates a model JSON file: a regular file of at most
/// [`MAX_FILE_BYTES`] (checked before reading, and while reading for a file that grows).
pub fn read_model(path: &Path) -> Result<ModelFile, Failure> {
    let too_big = || {
        Failure::input(format!(
            "{} is larger than {} MiB; a model file is far smaller",
            path.display(),
            MAX_FILE_BYTES >> 20
        ))
    };
    let (file, len) = open_regular(path)?;
    if len > MAX_FILE_BYTES {
        return Err(too_big());
    }
    let mut bytes = Vec::new();
    file.take(MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| Failure::input(format!("cannot read {}: {e}", path.display())))?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(too_big());
    }
    let text = String::from_utf8(bytes).map_err(|e| {
        Failure::input(format!(
            "{}: not UTF-8 text (byte {})",
            path.display(),
            e.utf8_error().valid_up_to()
        ))
    })?;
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
                    file_kind(&meta.file_type())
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
            staged.files.insert(p.path.clone(), (stage_dir.join(name), p.required));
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

/// Planned outputs with their staging paths ([`Outputs::stage`]); dropped without
/// [`commit`](Staged::commit), it removes everything it created.
pub struct Staged {
    /// Final path → staging path, and whether the output is required.
    files: BTreeMap<PathBuf, (PathBuf, bool)>,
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
            Some((stage, _)) => stage.clone(),
            // A programming error, not an input: every caller plans its outputs first.
            None => panic!("{} was not planned", path.display()),
        }
    }

    /// Writes `contents` for the output `path` (a planned one) into the staging folder.
    pub fn write(&self, path: &Path, contents: &[u8]) -> Result<(), Failure> {
        std::fs::write(self.path(path), contents)
            .map_err(|e| Failure::input(format!("cannot write {}: {e}", path.display())))
    }

    /// Moves every staged output into place (renames in the same folder), then removes the
    /// staging folders. Every output must have been written.
    pub fn commit(mut self) -> Result<Vec<PathBuf>, Failure> {
        if let Some((p, _)) = self.files.iter().find(|(_, (s, required))| *required && !s.is_file()) {
            return Err(Failure {
                message: format!("{} was not produced", p.display()),
                code: 1,
            });
        }
        let mut reg = CLEANUP.lock().unwrap_or_else(|e| e.into_inner());
        let mut done = Vec::new();
        for (path, (stage, _)) in &self.files {
            if !stage.is_file() {
                continue;
            }
            let fresh = std::fs::symlink_metadata(path).is_err();
            if let Err(e) = std::fs::rename(stage, path) {
                // Undo what can be undone: the outputs that did not exist before.
                for (p, was_fresh) in &done {
                    if *was_fresh {
                        let _ = std::fs::remove_file(p);
                    }
                }
                drop(reg);
                return Err(Failure::input(format!("cannot write {}: {e}", path.display())));
            }
            done.push((path.clone(), fresh));
        }
        // The outputs are in place: forget the created folders, remove the staging ones.
        let mine: Vec<PathBuf> = reg
            .iter()
            .filter(|(k, p)| {
                *k == self.key
                    && p.file_name()
                        .is_some_and(|n| n.to_string_lossy().starts_with(STAGE_PREFIX))
            })
            .map(|(_, p)| p.clone())
            .collect();
        reg.retain(|(k, _)| *k != self.key);
        drop(reg);
        remove_all(&mine);
        self.committed = true;
        Ok(done.into_iter().map(|(p, _)| p).collect())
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
