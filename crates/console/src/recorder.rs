//! The session files: every sample appended to `<dir>/<id>.csv` and handed to the operating
//! system (one `write` per row, no user-space buffer) before it is shown on the page, so a
//! closed tab, a dropped connection, Ctrl-C or a crash of the server lose nothing already
//! shown; and the metrics summary `<dir>/<id>-metrics.json`, replaced atomically (temp file +
//! rename).
//!
//! What may block for milliseconds (fsync of the CSV once a second, writing the metrics file)
//! happens on a disk thread of the recorder, never on the real-time loop. A session file is
//! created new (`create_new`): an existing file is never overwritten.

use crate::session::Sample;
use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use thiserror::Error;

/// CSV header; one row per sample, every cell a number (docs/formats.md time-series format, so
/// `washout identify` reads it directly). `t` is the session's simulated time (s), which
/// pauses while a trial waits for the mouse or after a fall; `simulated` is 1 when the
/// simulated operator drives, `force` 1 for the force actuator (0: position servo); `support`,
/// `recording`, `fell` are 0/1; `controller` is the active controller's id (0: none);
/// `late_ms` is how late the loop woke for that sample.
pub const HEADER: &str =
    "t,trial,simulated,force,mouse,v,u,excitation,theta,x,alpha,support,gain,recording,controller,fell,late_ms";

enum DiskJob {
    Sync,
    Metrics(PathBuf, String),
    Stop,
}

/// Appends samples to a session CSV.
pub struct Recorder {
    path: PathBuf,
    file: File,
    line: String,
    rows: u64,
    last_sync: Instant,
    disk: SyncSender<DiskJob>,
    worker: Option<JoinHandle<()>>,
    /// Jobs the disk thread could not take (it was busy); the next one catches up.
    pub skipped: u64,
}

impl Recorder {
    /// Creates `<dir>/<id>.csv` (and `dir`), failing if the file exists.
    pub fn create(dir: &Path, id: &str) -> io::Result<Recorder> {
        std::fs::create_dir_all(dir)?;
        let path = dir.join(format!("{id}.csv"));
        let mut file = OpenOptions::new().write(true).create_new(true).open(&path)?;
        writeln!(file, "{HEADER}")?;
        let synced = file.try_clone()?;
        let (disk, jobs) = sync_channel::<DiskJob>(4);
        let worker = std::thread::Builder::new().name("washout-disk".into()).spawn(move || {
            for job in jobs {
                match job {
                    DiskJob::Sync => {
                        let _ = synced.sync_data();
                    }
                    DiskJob::Metrics(path, text) => {
                        let _ = write_atomic(&path, &text);
                    }
                    DiskJob::Stop => break,
                }
            }
            let _ = synced.sync_all();
        })?;
        Ok(Recorder {
            path,
            file,
            line: String::with_capacity(256),
            rows: 0,
            last_sync: Instant::now(),
            disk,
            worker: Some(worker),
            skipped: 0,
        })
    }

    fn job(&mut self, j: DiskJob) {
        if let Err(TrySendError::Full(_)) = self.disk.try_send(j) {
            self.skipped += 1;
        }
    }

    /// Replaces the metrics file `path` with `text` (atomically, on the disk thread).
    pub fn write_metrics(&mut self, path: &Path, text: String) {
        self.job(DiskJob::Metrics(path.to_path_buf(), text));
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Rows written.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Writes one row with a single `write` call (no user-space buffer is left holding it).
    pub fn write(&mut self, s: &Sample, simulated: bool, force: bool, late_ms: f64) -> io::Result<()> {
        use std::fmt::Write as _;
        self.line.clear();
        let b = |v: bool| if v { 1 } else { 0 };
        let _ = writeln!(
            self.line,
            "{:.2},{},{},{},{:.6},{:.6},{:.6},{:.6},{:.7},{:.6},{:.6},{},{:.4},{},{},{},{:.3}",
            s.t,
            s.trial,
            b(simulated),
            b(force),
            s.mouse,
            s.v,
            s.u,
            s.excitation,
            s.theta,
            s.x,
            s.alpha,
            b(s.support),
            s.gain,
            b(s.recording),
            s.controller,
            b(s.fell),
            late_ms
        );
        self.file.write_all(self.line.as_bytes())?;
        self.rows += 1;
        if self.last_sync.elapsed() >= Duration::from_secs(1) {
            self.job(DiskJob::Sync);
            self.last_sync = Instant::now();
        }
        Ok(())
    }

    /// Writes the final metrics (blocking: the session is over), syncs the CSV and stops the
    /// disk thread.
    pub fn finish(&mut self, metrics: Option<(&Path, String)>) -> io::Result<()> {
        if let Some((path, text)) = metrics {
            let _ = self.disk.send(DiskJob::Metrics(path.to_path_buf(), text));
        }
        let _ = self.disk.send(DiskJob::Stop);
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
        self.file.sync_all()
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = self.disk.send(DiskJob::Stop);
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

/// Writes `text` to `path` atomically: a temp file beside it, synced, then renamed over it; the
/// temp file is removed when anything fails. (The `washout` CLI writes its outputs with this
/// too.)
pub fn write_atomic(path: &Path, text: &str) -> io::Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "not a file name"))?;
    let tmp = dir.join(format!(".{}.{}.tmp", name.to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// A session id from the wall clock and a counter: `YYYYMMDD-HHMMSS-N` (UTC).
pub fn session_id(counter: u64) -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}-{counter}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Proleptic Gregorian date of a day count since 1970-01-01 (Howard Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

/// Why the sessions folder cannot be used.
#[derive(Debug, Error)]
pub enum DirError {
    #[error("not a folder")]
    NotAFolder,
    #[error("cannot create the folder: {0}")]
    Create(io::Error),
    #[error("cannot write in the folder: {0}")]
    NotWritable(io::Error),
}

/// Makes sure `dir` is a folder the server can write session files in: creates it when it is
/// missing, then creates and removes a probe file in it.
pub fn prepare_dir(dir: &Path) -> Result<(), DirError> {
    if dir.exists() && !dir.is_dir() {
        return Err(DirError::NotAFolder);
    }
    std::fs::create_dir_all(dir).map_err(|e| match e.kind() {
        io::ErrorKind::NotADirectory | io::ErrorKind::AlreadyExists => DirError::NotAFolder,
        _ => DirError::Create(e),
    })?;
    if !dir.is_dir() {
        return Err(DirError::NotAFolder);
    }
    let probe = dir.join(format!(".washout-probe-{}", std::process::id()));
    OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .map_err(DirError::NotWritable)?;
    std::fs::remove_file(&probe).map_err(DirError::NotWritable)
}

/// Is `id` a session id this server could have made (no path separators, no dots)?
pub fn valid_id(id: &str) -> bool {
    !id.is_empty() && id.len() <= 64 && id.bytes().all(|c| c.is_ascii_alphanumeric() || c == b'-')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_match_known_days() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        // 2000-03-01 is day 11017; 2026-12-14 is day 20801.
        assert_eq!(civil_from_days(11_017), (2000, 3, 1));
        assert_eq!(civil_from_days(20_801), (2026, 12, 14));
        assert_eq!(civil_from_days(-1), (1969, 12, 31));
    }

    #[test]
    fn rows_are_on_disk_as_soon_as_written_and_files_are_never_overwritten() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = Recorder::create(dir.path(), "s-1").unwrap();
        let s = Sample {
            t: 0.02,
            theta: 0.19,
            ..Default::default()
        };
        r.write(&s, false, false, 0.1).unwrap();
        let text = std::fs::read_to_string(r.path()).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(lines[0].split(',').count(), lines[1].split(',').count());
        assert!(Recorder::create(dir.path(), "s-1").is_err());
        assert!(valid_id("20261214-205500-3") && !valid_id("../x") && !valid_id("a.csv"));
    }

    #[test]
    fn the_sessions_folder_is_created_and_a_file_or_a_path_through_one_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let new = dir.path().join("a/b");
        prepare_dir(&new).unwrap();
        assert!(new.is_dir());
        assert_eq!(std::fs::read_dir(&new).unwrap().count(), 0, "the probe is removed");
        let file = dir.path().join("file");
        std::fs::write(&file, "x").unwrap();
        assert!(matches!(prepare_dir(&file), Err(DirError::NotAFolder)));
        assert!(matches!(prepare_dir(&file.join("sub")), Err(DirError::NotAFolder)));
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "x");
    }
}
