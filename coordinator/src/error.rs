use thiserror::Error;

/// Errors of the coordinator library.
#[derive(Debug, Error)]
pub enum CoordinatorError {
    /// A sweep file is malformed or out of range (the message names the
    /// file, the key, the value and what is allowed).
    #[error("{0}")]
    InvalidSweep(String),
    /// A request names something that does not exist.
    #[error("{what} {id} not found")]
    NotFound {
        /// Kind of thing (`sweep`, `job`, `attempt`).
        what: &'static str,
        /// Its id.
        id: u64,
    },
    /// A request is not valid in the current state (e.g. a chunk for an
    /// attempt the worker does not hold, or out of sequence).
    #[error("{0}")]
    Rejected(String),
    /// A chunk or request carries malformed data.
    #[error("{0}")]
    InvalidData(String),
    /// SQLite failed.
    #[error("database: {0}")]
    Database(#[from] sqlx::Error),
    /// Migrations failed.
    #[error("database migration: {0}")]
    Migration(#[from] sqlx::migrate::MigrateError),
    /// A data file could not be written or read.
    #[error("storage: {0}")]
    Storage(String),
    /// The data directory belongs to another coordinator, or holds data this
    /// one must not start on top of (the message says what and what to do).
    #[error("{0}")]
    InUse(String),
    /// A stored file is not what was stored: its checksum or its own
    /// metadata disagrees with the database (the message names the file).
    #[error("{0}")]
    Corrupt(String),
}

/// SQLite's primary result codes that mean the data directory cannot be
/// written now: SQLITE_PERM, SQLITE_READONLY, SQLITE_IOERR, SQLITE_FULL,
/// SQLITE_CANTOPEN.
const SQLITE_CANNOT_WRITE: [i64; 5] = [3, 8, 10, 13, 14];

/// The operating system's errors that mean the data directory cannot be
/// written now, as Rust prints them: EPERM, EIO, EACCES, EROFS, ENOSPC,
/// EDQUOT. A path blocked by a file (ENOTDIR, EEXIST) is not among them:
/// waiting does not mend it.
const OS_CANNOT_WRITE: [&str; 6] =
    ["(os error 1)", "(os error 5)", "(os error 13)", "(os error 30)", "(os error 28)", "(os error 122)"];

impl CoordinatorError {
    /// True when the error says the data directory (SQLite or its files)
    /// cannot be written now (disk full, quota, read-only, I/O error, no
    /// permission): a condition that may pass, during which the coordinator
    /// pauses leasing instead of burning attempts.
    pub fn cannot_write(&self) -> bool {
        match self {
            CoordinatorError::Database(sqlx::Error::Database(d)) => {
                d.code().and_then(|c| c.parse::<i64>().ok()).is_some_and(|c| SQLITE_CANNOT_WRITE.contains(&(c & 0xff)))
            }
            CoordinatorError::Database(sqlx::Error::Io(e)) => os_cannot_write(&e.to_string()),
            CoordinatorError::Storage(msg) => os_cannot_write(msg),
            _ => false,
        }
    }
}

fn os_cannot_write(message: &str) -> bool {
    OS_CANNOT_WRITE.iter().any(|code| message.contains(code))
}

impl From<granflux_format::FormatError> for CoordinatorError {
    fn from(e: granflux_format::FormatError) -> Self {
        CoordinatorError::Storage(e.to_string())
    }
}

/// The most bytes of an error message sent in a gRPC status. The message
/// travels in an HTTP/2 header (percent-encoded, so up to three times
/// longer); a message over ~8 KB broke the connection ("h2 protocol error")
/// instead of reaching the user.
pub(crate) const MAX_STATUS_MESSAGE_BYTES: usize = 2048;

/// `message` cut to [`MAX_STATUS_MESSAGE_BYTES`] (at a character boundary),
/// saying how much was left out.
pub(crate) fn bounded_message(message: &str) -> String {
    if message.len() <= MAX_STATUS_MESSAGE_BYTES {
        return message.to_string();
    }
    let mut cut = MAX_STATUS_MESSAGE_BYTES - 100;
    while !message.is_char_boundary(cut) {
        cut -= 1;
    }
    let rest = &message[cut..];
    format!(
        "{}... ({} more bytes, {} more lines, left out)",
        &message[..cut],
        rest.len(),
        rest.lines().count().saturating_sub(1)
    )
}

impl From<CoordinatorError> for tonic::Status {
    fn from(e: CoordinatorError) -> Self {
        use tonic::Code;
        if e.cannot_write() {
            // The caller may try again once the data directory can be
            // written; the message says storage whatever layer failed.
            let text = e.to_string();
            let text = if text.starts_with("storage") { text } else { format!("storage: {text}") };
            return tonic::Status::new(Code::Unavailable, bounded_message(&text));
        }
        let code = match &e {
            CoordinatorError::InvalidSweep(_) | CoordinatorError::InvalidData(_) => Code::InvalidArgument,
            CoordinatorError::NotFound { .. } => Code::NotFound,
            CoordinatorError::Rejected(_) | CoordinatorError::InUse(_) => Code::FailedPrecondition,
            CoordinatorError::Corrupt(_) => Code::DataLoss,
            CoordinatorError::Database(_) | CoordinatorError::Migration(_) | CoordinatorError::Storage(_) => {
                Code::Internal
            }
        };
        tonic::Status::new(code, bounded_message(&e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_message_is_cut_and_says_what_was_left_out() {
        let short = "sweep.toml: name: too long";
        assert_eq!(tonic::Status::from(CoordinatorError::InvalidSweep(short.into())).message(), short);
        let long = format!("sweep.toml: name {:?}: must be 1 to 200 characters", "é".repeat(20_000));
        let s = tonic::Status::from(CoordinatorError::InvalidSweep(long.clone()));
        assert_eq!(s.code(), tonic::Code::InvalidArgument);
        assert!(s.message().len() <= MAX_STATUS_MESSAGE_BYTES, "{}", s.message().len());
        assert!(s.message().starts_with("sweep.toml: name"));
        let left = long.len() - (s.message().find("...").unwrap());
        assert!(s.message().ends_with(&format!("({left} more bytes, 0 more lines, left out)")), "{}", s.message());
    }
}
