//! One owner per data directory: the coordinator (standalone or embedded in
//! `granflux run`) holds an exclusive advisory lock on `granflux.lock` in the
//! data directory for as long as it serves. A second coordinator on the same
//! directory is refused with the holder's pid and address instead of
//! deleting its chunks and colliding on attempt ids. The operating system
//! releases the lock when the holder exits, however it exits (SIGKILL
//! included), so a stale lock file never blocks a restart.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use crate::CoordinatorError;

/// The lock file's name inside the data directory.
pub(crate) const LOCK_FILE: &str = "granflux.lock";

/// The held lock; dropping it releases the directory.
#[derive(Debug)]
pub struct DataDirLock {
    _file: File,
    path: PathBuf,
}

impl DataDirLock {
    /// Takes the lock on `dir` (created if needed) for a coordinator that
    /// serves at `address`, and records the holder (pid, address) in the
    /// lock file for whoever is refused next.
    pub fn acquire(dir: &Path, address: &str) -> Result<DataDirLock, CoordinatorError> {
        std::fs::create_dir_all(dir).map_err(|e| CoordinatorError::Storage(format!("{}: {e}", dir.display())))?;
        let path = dir.join(LOCK_FILE);
        let io = |e: std::io::Error| CoordinatorError::Storage(format!("{}: {e}", path.display()));
        let mut file =
            OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = holder.trim();
                return Err(CoordinatorError::InUse(format!(
                    "data directory {} is in use by another granflux coordinator ({}); stop it first, or use \
                     another --data directory (lock file {})",
                    dir.display(),
                    if holder.is_empty() { "holder unknown" } else { holder },
                    path.display()
                )));
            }
            Err(TryLockError::Error(e)) => return Err(io(e)),
        }
        file.set_len(0).map_err(io)?;
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        write!(file, "pid {} serving at {address}", std::process::id()).map_err(io)?;
        file.flush().map_err(io)?;
        Ok(DataDirLock { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_owner_is_refused_with_the_holder_and_the_lock_is_free_again_after_release() {
        let dir = tempfile::tempdir().unwrap();
        let first = DataDirLock::acquire(dir.path(), "http://127.0.0.1:7070").unwrap();
        let err = DataDirLock::acquire(dir.path(), "http://127.0.0.1:7071").unwrap_err().to_string();
        assert!(err.contains("in use by another granflux coordinator"), "{err}");
        assert!(err.contains(&format!("pid {} serving at http://127.0.0.1:7070", std::process::id())), "{err}");
        assert!(err.contains(LOCK_FILE), "{err}");
        drop(first);
        let again = DataDirLock::acquire(dir.path(), "http://127.0.0.1:7072").unwrap();
        let text = std::fs::read_to_string(again.path()).unwrap();
        assert_eq!(text, format!("pid {} serving at http://127.0.0.1:7072", std::process::id()));
    }
}
