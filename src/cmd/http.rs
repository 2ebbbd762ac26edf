//! `--http ADDR` of `coordinator` and `run`: the dashboard and `/metrics`
//! (crate `granflux-dashboard`) on the same runtime as gRPC, a client of
//! the coordinator's gRPC API on loopback. Installs the process's `metrics`
//! recorder, which the coordinator's counters and histograms report to.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use anyhow::Context;
use granflux_dashboard::{DashboardConfig, PrometheusHandle};
use granflux_proto::auth::Token;
use tokio::net::TcpListener;

use crate::usage::usage;

/// Histogram buckets of the call latencies, in seconds (a lease takes
/// about a millisecond, a completion assembles a run file: up to seconds).
const LATENCY_BUCKETS: &[f64] = &[0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0];

/// The Prometheus recorder, installed once for the process, with
/// `granflux_build_info`. Called before the coordinator opens its data
/// directory: the coordinator describes its families and creates its
/// counters at zero then, and before a recorder exists those calls go
/// nowhere.
pub(crate) fn recorder() -> Option<PrometheusHandle> {
    static HANDLE: std::sync::OnceLock<Option<PrometheusHandle>> = std::sync::OnceLock::new();
    HANDLE
        .get_or_init(|| {
            let built = metrics_exporter_prometheus::PrometheusBuilder::new()
                .set_buckets(LATENCY_BUCKETS)
                .and_then(|b| b.install_recorder());
            let handle = built.map_err(|e| tracing::warn!("metrics recorder not installed: {e}")).ok()?;
            metrics::describe_gauge!(
                "granflux_build_info",
                "Always 1; the labels name the granflux version and the git revision it was built from."
            );
            metrics::gauge!(
                "granflux_build_info",
                "version" => env!("CARGO_PKG_VERSION"),
                "git_revision" => crate::cmd::simulate::GIT_REVISION
            )
            .set(1.0);
            Some(handle)
        })
        .clone()
}

/// Where the dashboard listens and what it may serve.
pub(crate) struct Http<'a> {
    /// `--http`.
    pub(crate) listen: &'a str,
    /// `--http-address-file`.
    pub(crate) address_file: Option<&'a Path>,
    /// The gRPC listener's address, and whether it serves TLS.
    pub(crate) grpc: SocketAddr,
    pub(crate) tls_cert: Option<Vec<u8>>,
    pub(crate) token: Option<Token>,
    /// `--allow-no-token` (a non-loopback address without a token).
    pub(crate) allow_no_token: bool,
    pub(crate) data_dir: PathBuf,
}

/// Parses `--http`, refusing a non-loopback address without a token.
pub(crate) fn parse_listen(listen: &str, token: bool, allow_no_token: bool) -> anyhow::Result<SocketAddr> {
    let addr: SocketAddr =
        listen.parse().map_err(|_| usage(format!("--http {listen}: expected HOST:PORT, e.g. 127.0.0.1:8080")))?;
    if !token && !addr.ip().is_loopback() && !allow_no_token {
        return Err(usage(format!(
            "--http {addr}: a non-loopback address needs a token (--token-file F or GRANFLUX_TOKEN), or --allow-no-token"
        )));
    }
    Ok(addr)
}

/// Binds `--http`, announces the URL (stdout and the address file) and
/// serves in the background until the process ends.
pub(crate) async fn start(h: Http<'_>) -> anyhow::Result<()> {
    bind(h).await?.announce_and_serve()
}

/// A dashboard bound to its address, not yet announced nor serving (the
/// coordinator announces it with its own address, once every start-up
/// check has passed).
pub(crate) struct BoundDashboard {
    listener: TcpListener,
    serve: Box<dyn FnOnce(TcpListener) -> ServeFuture + Send>,
    address_file: Option<PathBuf>,
}

type ServeFuture = std::pin::Pin<Box<dyn std::future::Future<Output = ()> + Send>>;

impl BoundDashboard {
    /// Prints the URL, writes the address file and serves in the
    /// background until the process ends.
    pub(crate) fn announce_and_serve(self) -> anyhow::Result<()> {
        let local = self.listener.local_addr()?;
        if let Some(f) = &self.address_file {
            std::fs::write(f, format!("http://{local}\n"))
                .with_context(|| format!("--http-address-file {}", f.display()))?;
        }
        eprintln!("granflux dashboard on http://{local} (read-only; /metrics for Prometheus)");
        tokio::spawn((self.serve)(self.listener));
        Ok(())
    }
}

/// Binds `--http` and builds the dashboard, checking everything that can
/// be checked before serving.
pub(crate) async fn bind(h: Http<'_>) -> anyhow::Result<BoundDashboard> {
    let addr = parse_listen(h.listen, h.token.is_some(), h.allow_no_token)?;
    let listener = TcpListener::bind(addr).await.map_err(|e| usage(format!("--http {addr}: {e}")))?;
    // The dashboard reaches gRPC on loopback; with TLS under the name
    // `localhost`, trusting the served certificate chain.
    let port = h.grpc.port();
    let (coordinator, ca_cert) = match h.tls_cert {
        Some(cert) => (format!("https://localhost:{port}"), Some(cert)),
        None if h.grpc.ip().is_unspecified() || h.grpc.ip().is_loopback() => (
            format!(
                "http://{}",
                SocketAddr::new(if h.grpc.is_ipv6() { "::1".parse()? } else { [127, 0, 0, 1].into() }, port)
            ),
            None,
        ),
        None => (format!("http://{}", h.grpc), None),
    };
    let cfg = DashboardConfig { coordinator, token: h.token, ca_cert, metrics: recorder(), data_dir: Some(h.data_dir) };
    let app = granflux_dashboard::router(cfg).map_err(|e| usage(format!("--http: {e}")))?;
    let serve = move |listener: TcpListener| -> ServeFuture {
        Box::pin(async move {
            if let Err(e) = granflux_dashboard::serve(listener, app, std::future::pending()).await {
                tracing::error!("dashboard: {e}");
            }
        })
    };
    Ok(BoundDashboard { listener, serve: Box::new(serve), address_file: h.address_file.map(Path::to_path_buf) })
}
