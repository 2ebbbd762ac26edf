//! The granflux coordinator: splits sweeps into independent-seed jobs,
//! leases them to workers, stores the chunks they stream in Parquet, keeps
//! sweeps, points, jobs, attempts, fits and extrapolations in SQLite, and
//! aggregates finished points (correlation, fit, nu~, c) and groups
//! (N -> infinity).
//!
//! - [`sweep`]: the TOML sweep format, validation, seeds.
//! - [`sched`]: the lease/expire/retry state machine (pure, no I/O).
//! - [`pause`]: leasing paused while the data directory cannot be written.
//! - [`store`]: SQLite (sqlx), migrations in `migrations/`.
//! - [`data`]: Parquet chunks and run files, aggregation.
//! - [`integrity`]: run-file checksums, create-new placement, verification.
//! - [`tables`]: the tables users pull.
//! - [`service`], [`server`]: the gRPC edge.

pub mod data;
mod error;
pub mod ids;
pub mod integrity;
pub mod lifecycle;
pub mod lock;
pub mod pause;
pub mod record;
pub mod sched;
pub mod server;
pub mod service;
pub mod store;
pub mod sweep;
pub mod tables;
pub mod target;

pub use error::CoordinatorError;
pub use server::{serve, serve_locked};
pub use service::{Coordinator, CoordinatorConfig};
