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
