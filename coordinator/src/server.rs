//! Serving both services with gRPC health and server reflection on a
//! listener the caller binds (tests and `granflux run` bind 127.0.0.1:0).

use std::future::Future;
use std::time::Duration;

use granflux_proto::auth::RequireToken;
use granflux_proto::v1 as pb;
use tokio::net::TcpListener;
use tokio_stream::wrappers::TcpListenerStream;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Identity, ServerTlsConfig};

use crate::CoordinatorError;
use crate::lock::DataDirLock;
use crate::service::{Coordinator, CoordinatorConfig};
use crate::store::Store;

pub(crate) use granflux_proto::wire::MAX_MESSAGE_BYTES;

/// Checks that a PEM certificate chain and private key make a TLS server
/// identity, exactly as serving will load them (rustls through tonic: the
/// chain parses, the key parses and matches the certificate), so a start-up
/// can refuse them before it binds or announces anything. The error says
/// what failed, with its causes.
pub fn check_tls(cert: &[u8], key: &[u8]) -> Result<(), CoordinatorError> {
    tls_builder(cert, key).map(|_| ())
}

fn tls_builder(cert: &[u8], key: &[u8]) -> Result<tonic::transport::Server, CoordinatorError> {
    tonic::transport::Server::builder()
        .tls_config(ServerTlsConfig::new().identity(Identity::from_pem(cert, key)))
        .map_err(|e| {
            let mut msg = String::from("TLS certificate and key");
            let mut cause: Option<&dyn std::error::Error> = Some(&e);
            while let Some(c) = cause {
                msg.push_str(&format!(": {c}"));
                cause = c.source();
            }
            CoordinatorError::Rejected(msg)
        })
}

/// Takes the data directory's lock ([`DataDirLock`]), opens it and serves
/// until `shutdown` resolves.
pub async fn serve(
    data_dir: &std::path::Path,
    cfg: CoordinatorConfig,
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), CoordinatorError> {
    let address = listener
        .local_addr()
        .map(|a| format!("{}://{a}", if cfg.tls.is_some() { "https" } else { "http" }))
        .unwrap_or_else(|_| "an unknown address".into());
    let lock = DataDirLock::acquire(data_dir, &address)?;
    serve_locked(lock, data_dir, cfg, listener, shutdown).await
}

/// [`serve`] with the data directory's lock already taken (by a caller that
/// announces its address only once it owns the directory). The lock is held
/// until serving ends.
pub async fn serve_locked(
    lock: DataDirLock,
    data_dir: &std::path::Path,
    cfg: CoordinatorConfig,
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), CoordinatorError> {
    serve_announced(lock, data_dir, cfg, listener, shutdown, || Ok(())).await
}

/// [`serve_locked`] that calls `announce` once the database is open and
/// the state rebuilt, just before serving: a coordinator says "listening"
/// (and writes its address file) only when it can answer. An error from
/// `announce` stops it.
pub async fn serve_announced(
    lock: DataDirLock,
    data_dir: &std::path::Path,
    cfg: CoordinatorConfig,
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
    announce: impl FnOnce() -> Result<(), CoordinatorError>,
) -> Result<(), CoordinatorError> {
    let _lock = lock;
    if cfg.worker_token.is_some() && (cfg.token.is_none() || cfg.token == cfg.worker_token) {
        return Err(CoordinatorError::Rejected(
            "a worker token needs a user token (--token-file) that differs from it: otherwise the user calls \
             would be open or the two tokens one"
                .into(),
        ));
    }
    let user_auth = RequireToken::for_sweeps(cfg.token.clone(), cfg.worker_token.clone());
    let worker_auth = RequireToken::for_workers(cfg.token.clone(), cfg.worker_token.clone());
    let tls = cfg.tls.clone();
    let store = Store::open(data_dir).await?;
    let coordinator = Coordinator::open(store, cfg).await?;
    let ticker = coordinator.clone();
    let tick = tokio::spawn(async move {
        let mut interval = tokio::time::interval(Duration::from_millis(500));
        loop {
            interval.tick().await;
            if let Err(e) = ticker.tick().await {
                tracing::warn!("lease expiry failed: {e}");
            }
        }
    });
    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter.set_serving::<pb::sweeps_server::SweepsServer<Coordinator>>().await;
    health_reporter.set_serving::<pb::workers_server::WorkersServer<Coordinator>>().await;
    // Reflection in both versions: v1, and v1alpha for the clients that
    // still speak only it (grpcio-reflection's Python client, older grpcurl).
    let reflection = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(granflux_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection_err = |e: tonic_reflection::server::Error| CoordinatorError::Storage(format!("reflection: {e}"));
    let reflection_v1 = reflection().build_v1().map_err(reflection_err)?;
    let reflection_v1alpha = reflection().build_v1alpha().map_err(reflection_err)?;
    let mut builder = match tls {
        Some((cert, key)) => tls_builder(&cert, &key)?,
        None => tonic::transport::Server::builder(),
    };
    if let Err(e) = announce() {
        tick.abort();
        return Err(e);
    }
    // Health and reflection stay open (liveness probes, tool discovery);
    // both granflux services require the token when one is configured (the
    // user token for Sweeps, the worker token, if separate, for Workers).
    let result = builder
        .add_service(health_service)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(InterceptedService::new(
            pb::sweeps_server::SweepsServer::new(coordinator.clone()).max_decoding_message_size(MAX_MESSAGE_BYTES),
            user_auth,
        ))
        .add_service(InterceptedService::new(
            pb::workers_server::WorkersServer::new(coordinator).max_decoding_message_size(MAX_MESSAGE_BYTES),
            worker_auth,
        ))
        .serve_with_incoming_shutdown(TcpListenerStream::new(listener), shutdown)
        .await;
    tick.abort();
    result.map_err(|e| CoordinatorError::Storage(format!("server: {e}")))
}
