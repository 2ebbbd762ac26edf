//! The dashboard's one error type.

/// What can go wrong serving the dashboard.
#[derive(Debug, thiserror::Error)]
pub enum DashboardError {
    /// The coordinator refused or failed a call (its gRPC status, as text).
    #[error("coordinator: {0}")]
    Coordinator(String),
    /// The coordinator has no sweep with this id.
    #[error("sweep {0}: no such sweep")]
    NoSuchSweep(u64),
    /// A pulled table did not decode as Parquet.
    #[error("table {table}: {message}")]
    Table {
        /// Which table (`runs`, `points`, ...).
        table: String,
        /// The decoder's message.
        message: String,
    },
    /// The HTTP listener failed.
    #[error("http server: {0}")]
    Http(String),
    /// A bad setting (the coordinator URL, the TLS CA).
    #[error("{0}")]
    Config(String),
}

impl From<tonic::Status> for DashboardError {
    fn from(s: tonic::Status) -> Self {
        DashboardError::Coordinator(format!("{} ({:?})", s.message(), s.code()))
    }
}
