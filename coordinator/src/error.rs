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
}

impl From<granflux_format::FormatError> for CoordinatorError {
    fn from(e: granflux_format::FormatError) -> Self {
        CoordinatorError::Storage(e.to_string())
    }
}

impl From<CoordinatorError> for tonic::Status {
    fn from(e: CoordinatorError) -> Self {
        match &e {
            CoordinatorError::InvalidSweep(_) | CoordinatorError::InvalidData(_) => {
                tonic::Status::invalid_argument(e.to_string())
            }
            CoordinatorError::NotFound { .. } => tonic::Status::not_found(e.to_string()),
            CoordinatorError::Rejected(_) => tonic::Status::failed_precondition(e.to_string()),
            CoordinatorError::InUse(_) => tonic::Status::failed_precondition(e.to_string()),
            CoordinatorError::Database(_) | CoordinatorError::Migration(_) | CoordinatorError::Storage(_) => {
                tonic::Status::internal(e.to_string())
            }
        }
    }
}
