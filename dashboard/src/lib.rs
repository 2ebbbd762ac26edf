//! The granflux dashboard: a read-only web view of a coordinator and its
//! Prometheus metrics, served beside gRPC by `granflux coordinator --http
//! ADDR` and `granflux run --http ADDR`.
//!
//! It is a client of the coordinator like `granflux status`: everything it
//! shows comes through the public gRPC API (`ListSweeps`, `GetSweep`,
//! `GetCluster`, `PullTable`, decoded with arrow), on loopback, with the
//! coordinator's token. It never sees the coordinator's state and calls
//! nothing that changes it.
//!
//! - `/`: sweeps with progress and remaining time, jobs by state, the
//!   cluster, failures; `/sweeps/{id}`: points (nu~, c, c_raw, T_g with
//!   errors, runs, target) and three plots drawn here as SVG: C_perp(tau)
//!   of a point, nu~ and nu~' against 1/N with the fits, c_inf against
//!   alpha with the theory curves, and the error of c_inf against the CPU
//!   spent as the dashboard saw the sweep run ([`history`]) ([`plots`]). A small script embedded in
//!   the binary polls the JSON API and reloads the page's live part; the
//!   page works offline and without the script (it is then static).
//! - `/api/...`: the JSON API (`/api` lists it); `/metrics`: Prometheus.
//! - Security ([`auth`]): the coordinator's token, as a bearer header or a
//!   session cookie set by `/login`; without a token, loopback host names
//!   only. Every outside string is escaped ([`escape`]).
//!
//! ```
//! # use granflux_dashboard::{DashboardConfig, router};
//! # let runtime = tokio::runtime::Runtime::new().unwrap();
//! # let _inside = runtime.enter();
//! let cfg = DashboardConfig { coordinator: "http://127.0.0.1:7070".into(), ..Default::default() };
//! let app = router(cfg).unwrap(); // connects lazily, on the first request
//! # drop(app);
//! ```

mod app;
pub mod auth;
mod error;
pub mod escape;
pub mod eta;
pub mod history;
pub mod pages;
pub mod plots;
pub mod prom;
pub mod svg;
pub mod table;

use std::future::Future;
use std::path::PathBuf;

pub use error::DashboardError;
use granflux_proto::auth::Token;
pub use metrics_exporter_prometheus::PrometheusHandle;
use tokio::net::TcpListener;

/// What the dashboard talks to and how.
#[derive(Debug, Clone, Default)]
pub struct DashboardConfig {
    /// The coordinator's gRPC URL (`http://127.0.0.1:7070`).
    pub coordinator: String,
    /// Its token: sent on every call, and required from HTTP clients.
    pub token: Option<Token>,
    /// For an `https://` coordinator, the CA (PEM) that signed its certificate.
    pub ca_cert: Option<Vec<u8>>,
    /// The process's `metrics` recorder, rendered at `/metrics`.
    pub metrics: Option<PrometheusHandle>,
    /// The data directory, for the SQLite and disk gauges (file sizes only).
    pub data_dir: Option<PathBuf>,
}

/// The router (for tests and for serving on a listener of one's own).
pub fn router(cfg: DashboardConfig) -> Result<axum::Router, DashboardError> {
    app::router(cfg)
}

/// Serves a [`router`] on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    app: axum::Router,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), DashboardError> {
    axum::serve(listener, app).with_graceful_shutdown(shutdown).await.map_err(|e| DashboardError::Http(e.to_string()))
}
