//! One writer per results folder: `silo run` holds an advisory lock (`flock`) on
//! `.silo-lock` in the experiment's folder while it writes there — exclusive for a whole
//! experiment, shared on the experiment plus exclusive on the point's folder for `--point K`
//! (so the points of a job array run side by side, but never beside a whole-sweep run into the
//! same folder). The lock file holds the holder's PID, host and start time, so a refused run
//! can say who holds it. The kernel releases the lock when its process dies, however it dies:
//! a lock file left by a dead process is detected (its record is not empty but nobody holds it)
//! and taken over with a note.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// The lock file's name inside a results folder.
pub const LOCK_FILE: &str = ".silo-lock";

/// A held lock; released (and its record cleared) when dropped.
pub struct FolderLock {
    file: File,
    /// A note when the lock file was left by a process that died holding it.
    pub taken_over: Option<String>,
}

/// Exclusive (one writer) or shared (writers of different points).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Nobody else may write in the folder.
    Exclusive,
    /// Others may hold it shared (each on its own point), nobody exclusively.
    Shared,
}

fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .ok()
        .filter(|h| !h.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown host".into())
}

fn record() -> String {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    format!(
        "pid {} on {} since unix time {now}\n",
        std::process::id(),
        host()
    )
}

impl FolderLock {
    /// Takes the lock of `dir` (created if missing). Refuses, naming the holder, when another
    /// process holds it in a conflicting mode.
    pub fn acquire(dir: &Path, mode: Mode) -> Result<FolderLock, String> {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let path: PathBuf = dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let got = match mode {
            Mode::Exclusive => file.try_lock(),
            Mode::Shared => file.try_lock_shared(),
        };
        let mut previous = String::new();
        let _ = file.read_to_string(&mut previous);
        match got {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let who = previous.lines().last().unwrap_or("another process").trim();
                return Err(format!(
                    "{} is being written by another silo run ({who}); wait for it to finish, \
                     or give this run another --out",
                    dir.display()
                ));
            }
            Err(TryLockError::Error(e)) => {
                return Err(format!("cannot lock {}: {e}", path.display()));
            }
        }
        let taken_over = (mode == Mode::Exclusive && !previous.trim().is_empty()).then(|| {
            format!(
                "note: {} was left by a run that no longer holds it ({}); taking it over",
                path.display(),
                previous.lines().last().unwrap_or("").trim()
            )
        });
        let mine = record();
        let write = |file: &mut File| -> std::io::Result<()> {
            if mode == Mode::Exclusive {
                file.set_len(0)?;
                file.rewind()?;
            } else {
                file.seek(std::io::SeekFrom::End(0))?;
            }
            file.write_all(mine.as_bytes())?;
            file.flush()
        };
        write(&mut file).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(FolderLock { file, taken_over })
    }
}

/// Whether a `silo run` holds `dir`'s lock exclusively now (a point being written), and its
/// record if so. Read-only: creates and writes nothing (for `silo status`).
pub fn held(dir: &Path) -> Option<String> {
    let file = File::open(dir.join(LOCK_FILE)).ok()?;
    match file.try_lock_shared() {
        Ok(()) => {
            let _ = file.unlock();
            None
        }
        Err(TryLockError::WouldBlock) => {
            let mut rec = String::new();
            let _ = (&file).read_to_string(&mut rec);
            Some(
                rec.lines()
                    .last()
                    .unwrap_or("another process")
                    .trim()
                    .to_string(),
            )
        }
        Err(TryLockError::Error(_)) => None,
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        // Clear the record (not the file: unlinking a lock file races with its next opener),
        // then let the lock go. A shared holder leaves the record to the others.
        if self.file.try_lock().is_ok() {
            let _ = self.file.set_len(0);
        }
        let _ = self.file.unlock();
    }
}
