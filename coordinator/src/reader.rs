//! Reading a data directory without a server (`granflux results`, `pull
//! --data`, `figures`), without writing a byte of it: no migration, no
//! directory created, and SQLite's `-wal` and `-shm` files neither created,
//! changed, folded into the database nor deleted.
//!
//! Three cases, told apart by the data directory's lock (`lock.rs`) and
//! the write-ahead log:
//!
//! - a live coordinator holds the lock: a read-only connection beside it
//!   (its WAL and SHM are its own; the reader only reads through them);
//! - no coordinator, and no WAL content: the database file is opened
//!   `immutable` (no locks, no SHM: SQLite touches nothing);
//! - no coordinator, but a WAL with content (the coordinator was killed
//!   before it folded its log in): the database and its log are copied to
//!   a private directory and read there, so the last transactions are seen
//!   and the data directory stays as the coordinator left it; the next
//!   coordinator recovers it as usual.

use std::path::{Path, PathBuf};

use sqlx::sqlite::SqliteConnectOptions;

use crate::CoordinatorError;
use crate::lock::LOCK_FILE;
use crate::store::DB_FILE;

/// A private copy of a database and its write-ahead log, removed when
/// dropped.
#[derive(Debug)]
pub(crate) struct Snapshot {
    dir: PathBuf,
}

impl Drop for Snapshot {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Whether another process (a coordinator) holds the data directory's lock.
/// Takes a shared lock for a moment, on a file opened for reading only (a
/// missing lock file means no coordinator ever served here).
fn coordinator_live(dir: &Path) -> bool {
    let Ok(file) = std::fs::File::open(dir.join(LOCK_FILE)) else { return false };
    match file.try_lock_shared() {
        Ok(()) => {
            let _ = file.unlock();
            false
        }
        Err(std::fs::TryLockError::WouldBlock) => true,
        // Locks not supported here: assume a live writer (the read-only
        // connection is then correct either way).
        Err(std::fs::TryLockError::Error(_)) => true,
    }
}

/// The connection options that read `dir`'s database without writing to
/// the directory, with the private copy they read when one is needed
/// (keep it alive as long as the connections).
pub(crate) fn reader_options(dir: &Path) -> Result<(SqliteConnectOptions, Option<Snapshot>), CoordinatorError> {
    let db = dir.join(DB_FILE);
    let wal = dir.join(format!("{DB_FILE}-wal"));
    let base = |file: &Path| {
        SqliteConnectOptions::new()
            .filename(file)
            .create_if_missing(false)
            .busy_timeout(std::time::Duration::from_secs(10))
    };
    if coordinator_live(dir) {
        return Ok((base(&db).read_only(true), None));
    }
    let wal_has_content = wal.metadata().is_ok_and(|m| m.len() > 0);
    if !wal_has_content {
        return Ok((base(&db).read_only(true).immutable(true), None));
    }
    let private =
        std::env::temp_dir().join(format!("granflux-reader-{}-{:016x}", std::process::id(), rand::random::<u64>()));
    let io = |what: &Path, e: std::io::Error| CoordinatorError::Storage(format!("{}: {e}", what.display()));
    std::fs::create_dir(&private).map_err(|e| io(&private, e))?;
    let snapshot = Snapshot { dir: private.clone() };
    let copy = private.join(DB_FILE);
    std::fs::copy(&db, &copy).map_err(|e| io(&db, e))?;
    std::fs::copy(&wal, private.join(format!("{DB_FILE}-wal"))).map_err(|e| io(&wal, e))?;
    // The copy is ours: SQLite may recover the log into it and build its
    // SHM there.
    Ok((base(&copy), Some(snapshot)))
}
