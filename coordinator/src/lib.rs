//! The granflux coordinator: splits sweeps into independent-seed jobs,
//! leases them to workers, stores the chunks they stream in Parquet, keeps
//! sweeps, points, jobs, attempts, fits and extrapolations in SQLite, and
//! aggregates finished points (correlation, fit, nu~, c) and groups
//! (N -> infinity).
//!
//! # The API boundary
//!
//! What the crate root re-exports is the whole public API (the binary, the
//! tests and the examples use nothing else); every module is private, so
//! the scheduler, the lifecycle, the records and the service can change
//! without a caller noticing:
//!
//! - serving: [`serve`], [`serve_locked`], [`serve_announced`] with a
//!   [`CoordinatorConfig`] ([`SchedConfig`] and its defaults
//!   [`DEFAULT_LEASE_TIMEOUT_MS`], [`DEFAULT_MAX_ATTEMPTS`], [`DEFAULT_MAX_EXPIRIES`];
//!   [`SweepLimits`]), on a data directory owned through [`DataDirLock`];
//! - checking a sweep file before submitting it: [`parse_sweep`],
//!   [`MAX_SWEEP_FILE_BYTES`], [`sweep_file_too_big`];
//! - reading a data directory without a server: [`schema_versions`],
//!   [`Store`] (with [`SweepRow`], [`PointRow`], [`DB_FILE`]) and the
//!   public tables from [`build_table_with`] and a [`TableContext`];
//! - [`CoordinatorError`], [`SweepId`], [`SweepState`].
//!
//! Inside (see ARCHITECTURE.md): `sweep` (the TOML sweep format,
//! validation, seeds), `sched` (the lease/expire/retry state machine, pure),
//! `lifecycle` (the stored states and the sweep lifecycle, pure), `pause`
//! (leasing paused while the data directory cannot be written), `target`
//! (precision targets, pure), `store` (SQLite via sqlx, migrations in
//! `migrations/`), `record` (the typed records stored as JSON), `data`
//! (Parquet chunks and run files, aggregation), `integrity` (run-file
//! checksums, create-new placement, verification), `spot_check` (which
//! jobs a second worker runs again, pure), `tables` (the tables
//! users pull), `metrics` (the Prometheus counters and histograms, named
//! and described once), `service` and `server` (the gRPC edge).

mod data;
mod error;
mod ids;
mod integrity;
mod lifecycle;
mod lock;
mod metrics;
mod pause;
mod reader;
mod record;
mod sched;
mod server;
mod service;
mod spot_check;
mod store;
mod sweep;
mod tables;
mod target;

pub use error::CoordinatorError;
pub use ids::SweepId;
pub use lifecycle::{CheckState, SweepState};
pub use lock::DataDirLock;
pub use sched::{DEFAULT_LEASE_TIMEOUT_MS, DEFAULT_MAX_ATTEMPTS, DEFAULT_MAX_EXPIRIES, SchedConfig};
pub use server::{check_tls, serve, serve_announced, serve_locked};
pub use service::CoordinatorConfig;
pub use spot_check::DEFAULT_VERIFY_FRACTION;
pub use store::{DB_FILE, PointRow, Store, SweepRow};
pub use sweep::{MAX_SWEEP_FILE_BYTES, SweepLimits, parse_sweep, sweep_file_too_big};
pub use tables::{TableContext, build_table_with, schema_versions};
