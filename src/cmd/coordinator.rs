//! `granflux coordinator`: serves the gRPC coordinator on a data directory.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use anyhow::Context;
use granflux_coordinator::{CoordinatorConfig, SweepLimits};
use granflux_proto::auth::Token;
use tokio::net::TcpListener;

use crate::cmd::client::coordinator_runtime;
use crate::cmd::logs::{self, LogArgs};
use crate::cmd::simulate::GIT_REVISION;
use crate::usage::usage;

/// Arguments of `granflux coordinator`.
#[derive(Debug, clap::Args)]
pub(crate) struct CoordinatorArgs {
    /// Address to listen on (port 0 picks a free one; the address is printed).
    #[arg(long, default_value = "127.0.0.1:7070")]
    listen: String,
    /// Data directory (SQLite database and Parquet files).
    #[arg(long, default_value = "granflux-data")]
    data: PathBuf,
    /// Seconds without heartbeat before a lease expires.
    #[arg(long, default_value_t = granflux_coordinator::DEFAULT_LEASE_TIMEOUT_MS as f64 / 1000.0)]
    lease_timeout: f64,
    /// Failed attempts a job gets before it fails for good (reported
    /// failures and refused completions; a lease that expired because its
    /// worker died is not one: see --max-expiries).
    #[arg(long, default_value_t = granflux_coordinator::DEFAULT_MAX_ATTEMPTS)]
    max_attempts: u32,
    /// Expired leases (workers dead or cut off) a job may have before it
    /// fails for good.
    #[arg(long, default_value_t = granflux_coordinator::DEFAULT_MAX_EXPIRIES)]
    max_expiries: u32,
    /// Write the listening address to this file once bound (for scripts).
    #[arg(long)]
    address_file: Option<PathBuf>,
    /// File holding the shared-secret token every call must carry (default:
    /// $GRANFLUX_TOKEN, if set). Required on a non-loopback address.
    #[arg(long, env = "GRANFLUX_TOKEN_FILE")]
    token_file: Option<PathBuf>,
    /// File holding a separate token for the workers (default:
    /// $GRANFLUX_WORKER_TOKEN, if set; needs --token-file). It admits only
    /// the workers' calls (register, lease, upload, complete, fail,
    /// heartbeat), and the --token-file token then only the users' (submit,
    /// cancel, status, pull, ...).
    #[arg(long, env = "GRANFLUX_WORKER_TOKEN_FILE")]
    worker_token_file: Option<PathBuf>,
    /// Serve a non-loopback address without a token (not recommended).
    #[arg(long)]
    allow_no_token: bool,
    /// TLS certificate chain (PEM); with --tls-key, serve https://.
    #[arg(long, requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// TLS private key (PEM).
    #[arg(long, requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// Most samples (tau / sample_interval) one run of a submitted sweep may have.
    #[arg(long, default_value_t = SweepLimits::default().max_samples_per_run)]
    max_samples_per_run: u64,
    /// Most samples one submitted sweep may store, in GiB (64 bytes a sample;
    /// targets counted at max_runs).
    #[arg(long, default_value_t = (SweepLimits::default().max_sweep_bytes >> 30) as f64)]
    max_sweep_gib: f64,
    #[command(flatten)]
    log: LogArgs,
    /// Also serve the read-only dashboard and /metrics over HTTP here
    /// (e.g. 127.0.0.1:8080; a non-loopback address needs the token).
    #[arg(long)]
    http: Option<String>,
    /// Write the dashboard's URL to this file once bound (for scripts).
    #[arg(long, requires = "http")]
    http_address_file: Option<PathBuf>,
}

/// The shortest lease timeout accepted, in seconds: workers heartbeat at a
/// third of it, at least every 100 ms.
const MIN_LEASE_TIMEOUT_S: f64 = 0.3;

/// The longest lease timeout accepted, in seconds (a day): a dead worker's
/// job waits this long before it is leased again.
const MAX_LEASE_TIMEOUT_S: f64 = 86_400.0;

/// The coordinator's configuration: what the flags set, the rest default.
pub(crate) fn coordinator_config(
    sched: granflux_coordinator::SchedConfig,
    limits: SweepLimits,
    token: Option<Token>,
    tls: Option<(Vec<u8>, Vec<u8>)>,
) -> CoordinatorConfig {
    CoordinatorConfig { sched, limits, git_revision: GIT_REVISION.to_string(), token, tls, ..Default::default() }
}

pub(crate) async fn serve_on(
    lock: granflux_coordinator::DataDirLock,
    listener: TcpListener,
    data: &Path,
    cfg: CoordinatorConfig,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    granflux_coordinator::serve_locked(lock, data, cfg, listener, shutdown)
        .await
        .with_context(|| format!("coordinator on data directory {}", data.display()))
}

pub(crate) fn coordinator(args: CoordinatorArgs) -> anyhow::Result<()> {
    logs::init("info", args.log.log_format)?;
    let addr: SocketAddr = args
        .listen
        .parse()
        .map_err(|_| usage(format!("--listen {}: expected HOST:PORT, e.g. 127.0.0.1:7070", args.listen)))?;
    if !(args.lease_timeout.is_finite() && (MIN_LEASE_TIMEOUT_S..=MAX_LEASE_TIMEOUT_S).contains(&args.lease_timeout)) {
        return Err(usage(format!(
            "--lease-timeout {}: must be {MIN_LEASE_TIMEOUT_S} to {MAX_LEASE_TIMEOUT_S} seconds",
            args.lease_timeout
        )));
    }
    if !(1..=100).contains(&args.max_attempts) {
        return Err(usage(format!("--max-attempts {}: must be 1 to 100", args.max_attempts)));
    }
    if !(1..=100_000).contains(&args.max_expiries) {
        return Err(usage(format!("--max-expiries {}: must be 1 to 100000", args.max_expiries)));
    }
    if args.max_samples_per_run == 0 {
        return Err(usage("--max-samples-per-run 0: must be at least 1"));
    }
    if !(args.max_sweep_gib.is_finite() && args.max_sweep_gib > 0.0) {
        return Err(usage(format!("--max-sweep-gib {}: must be a number of GiB > 0", args.max_sweep_gib)));
    }
    // The address files are written once the coordinator can answer; a
    // directory that is not there would fail only then, after "listening".
    for (flag, file) in [("--address-file", &args.address_file), ("--http-address-file", &args.http_address_file)] {
        if let Some(f) = file {
            let parent = f.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
            if !parent.is_dir() {
                return Err(usage(format!("{flag} {}: no such directory {}", f.display(), parent.display())));
            }
        }
    }
    let limits = SweepLimits {
        max_samples_per_run: args.max_samples_per_run,
        max_sweep_bytes: (args.max_sweep_gib * f64::from(1u32 << 30)).min(u64::MAX as f64) as u64,
    };
    let token = Token::from_file_or_env(args.token_file.as_deref()).map_err(|e| usage(e.to_string()))?;
    let worker_token =
        Token::worker_from_file_or_env(args.worker_token_file.as_deref()).map_err(|e| usage(e.to_string()))?;
    if worker_token.is_some() && token.is_none() {
        return Err(usage(
            "--worker-token-file: a worker token needs a user token too (--token-file F or GRANFLUX_TOKEN), \
             or the user calls would need none",
        ));
    }
    if worker_token.is_some() && worker_token == token {
        return Err(usage("--worker-token-file: the worker token must differ from the user token (--token-file)"));
    }
    if token.is_none() && !addr.ip().is_loopback() && !args.allow_no_token {
        return Err(usage(format!(
            "--listen {addr}: a non-loopback address needs a token (--token-file F or GRANFLUX_TOKEN), or --allow-no-token"
        )));
    }
    let tls = match (&args.tls_cert, &args.tls_key) {
        (Some(c), Some(k)) => Some((
            std::fs::read(c).map_err(|e| usage(format!("--tls-cert {}: {e}", c.display())))?,
            std::fs::read(k).map_err(|e| usage(format!("--tls-key {}: {e}", k.display())))?,
        )),
        _ => None,
    };
    // Parsed and matched here, as serving will load them: a certificate or
    // key that cannot serve is refused before anything listens.
    if let (Some((cert, key)), Some(c), Some(k)) = (&tls, &args.tls_cert, &args.tls_key) {
        granflux_coordinator::check_tls(cert, key).map_err(|e| {
            usage(format!(
                "--tls-cert {} --tls-key {}: {e}; expected PEM files: the certificate chain and its private key \
                 (PKCS#8, PKCS#1 or SEC1)",
                c.display(),
                k.display()
            ))
        })?;
    }
    let scheme = if tls.is_some() { "https" } else { "http" };
    coordinator_runtime(0)?.block_on(async move {
        let listener = TcpListener::bind(addr).await.map_err(|e| usage(format!("--listen {addr}: {e}")))?;
        let local = listener.local_addr()?;
        // Own the data directory before announcing anything: a second
        // coordinator on it must not overwrite the first's address file.
        let lock = granflux_coordinator::DataDirLock::acquire(&args.data, &format!("{scheme}://{local}"))?;
        let data_dir = args.data.display().to_string();
        let stop = crate::cmd::logs::stop_signal(move |_| {
            format!(
                "stopping; running attempts are abandoned and their jobs queued again at the next start \
                 (state kept in {data_dir})"
            )
        })?;
        let shutdown = async {
            stop.await;
        };
        let sched = granflux_coordinator::SchedConfig {
            lease_timeout_ms: (args.lease_timeout * 1000.0) as u64,
            max_attempts: args.max_attempts,
            max_expiries: args.max_expiries,
        };
        let dashboard = if let Some(listen) = &args.http {
            let http = crate::cmd::http::Http {
                listen,
                address_file: args.http_address_file.as_deref(),
                grpc: local,
                tls_cert: tls.as_ref().map(|t| t.0.clone()),
                token: token.clone(),
                allow_no_token: args.allow_no_token,
                data_dir: args.data.clone(),
            };
            Some(crate::cmd::http::bind(http).await?)
        } else {
            None
        };
        let token_note = match (&token, &worker_token) {
            (Some(_), Some(_)) => "required: a user token and a worker token",
            (Some(_), None) => "required",
            _ => "not required",
        };
        let cfg = CoordinatorConfig { worker_token, ..coordinator_config(sched, limits, token, tls) };
        // Announced once the database is open and the state rebuilt (the
        // dashboard too, bound but silent until then): a script that waits
        // for the address file finds a coordinator that answers (or none,
        // with the reason on stderr).
        let announce = || {
            if let Some(d) = dashboard {
                d.announce_and_serve()
                    .map_err(|e| granflux_coordinator::CoordinatorError::Storage(format!("--http: {e:#}")))?;
            }
            if let Some(f) = &args.address_file {
                std::fs::write(f, format!("{scheme}://{local}\n")).map_err(|e| {
                    granflux_coordinator::CoordinatorError::Storage(format!("--address-file {}: {e}", f.display()))
                })?;
            }
            // Last: "listening" only once nothing can fail any more.
            println!(
                "granflux coordinator listening on {scheme}://{local} (data: {}, token {token_note})",
                args.data.display()
            );
            Ok(())
        };
        granflux_coordinator::serve_announced(lock, &args.data, cfg, listener, shutdown, announce)
            .await
            .with_context(|| format!("coordinator on data directory {}", args.data.display()))
    })
}
