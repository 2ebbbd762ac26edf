//! The distributed runner's commands: `coordinator`, `worker`, `submit`,
//! `watch`, `status`, `cancel`, `pull`, and `run` (an embedded coordinator
//! on 127.0.0.1:0 plus local workers, through the same gRPC code paths).

use std::io::IsTerminal;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use granflux_coordinator::CoordinatorConfig;
use granflux_coordinator::sweep::SweepLimits;
use granflux_proto::auth::{BearerToken, Token};
use granflux_proto::v1 as pb;
use granflux_proto::v1::sweeps_client::SweepsClient;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{Value, json};
use tokio::net::TcpListener;
use tokio_stream::StreamExt;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

use crate::cmd::logs::{self, LogArgs};
use crate::cmd::results::{Out, out_for, print_results, table_rows, write_table};
use crate::cmd::simulate::GIT_REVISION;
use crate::usage::usage;

/// Default coordinator URL.
const DEFAULT_URL: &str = "http://127.0.0.1:7070";

/// How to reach a coordinator.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct Conn {
    /// Coordinator URL (`http://` or `https://`).
    #[arg(long, env = "GRANFLUX_COORDINATOR", default_value = DEFAULT_URL)]
    pub(crate) coordinator: String,
    /// File holding the shared-secret token (default: the token in
    /// $GRANFLUX_TOKEN, if set).
    #[arg(long, env = "GRANFLUX_TOKEN_FILE")]
    pub(crate) token_file: Option<PathBuf>,
    /// CA certificate (PEM) that signed an https:// coordinator's certificate.
    #[arg(long)]
    pub(crate) ca_cert: Option<PathBuf>,
}

impl Conn {
    pub(crate) fn token(&self) -> anyhow::Result<Option<Token>> {
        Token::from_file_or_env(self.token_file.as_deref()).map_err(|e| usage(e.to_string()))
    }
    pub(crate) fn ca(&self) -> anyhow::Result<Option<Vec<u8>>> {
        self.ca_cert
            .as_ref()
            .map(|p| std::fs::read(p).map_err(|e| usage(format!("--ca-cert {}: {e}", p.display()))))
            .transpose()
    }
}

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
    #[arg(long, default_value_t = granflux_coordinator::sched::DEFAULT_LEASE_TIMEOUT_MS as f64 / 1000.0)]
    lease_timeout: f64,
    /// Attempts a job gets before it fails for good (a lease that expired
    /// because its worker died counts as one).
    #[arg(long, default_value_t = granflux_coordinator::sched::DEFAULT_MAX_ATTEMPTS)]
    max_attempts: u32,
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

/// Arguments of `granflux worker`.
#[derive(Debug, clap::Args)]
pub(crate) struct WorkerArgs {
    #[command(flatten)]
    conn: Conn,
    /// File holding the worker token, when the coordinator has one apart
    /// from the user token (default: $GRANFLUX_WORKER_TOKEN, if set; else
    /// the --token-file token).
    #[arg(long, env = "GRANFLUX_WORKER_TOKEN_FILE")]
    worker_token_file: Option<PathBuf>,
    /// Jobs run at once (default: the number of cores).
    #[arg(long)]
    slots: Option<usize>,
    /// Exit after this many seconds without work (default: never).
    #[arg(long)]
    idle_timeout: Option<f64>,
    /// Samples per streamed chunk.
    #[arg(long, default_value_t = granflux_worker::DEFAULT_CHUNK_SAMPLES)]
    chunk_samples: usize,
    /// Seconds between the engine checkpoints sent with chunks (a re-leased
    /// job resumes from its last one); 0 sends one with every chunk.
    #[arg(long, default_value_t = granflux_worker::DEFAULT_CHECKPOINT_INTERVAL.as_secs_f64())]
    checkpoint_interval: f64,
    #[command(flatten)]
    log: LogArgs,
}

/// Arguments of `granflux submit`.
#[derive(Debug, clap::Args)]
pub(crate) struct SubmitArgs {
    /// The sweep file (TOML).
    sweep: PathBuf,
    /// Recompute jobs identical to stored ones (same engine version,
    /// parameters and seed) instead of reusing their data.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    conn: Conn,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Arguments of `granflux watch`.
#[derive(Debug, clap::Args)]
pub(crate) struct WatchArgs {
    /// Sweep id.
    id: u64,
    #[command(flatten)]
    conn: Conn,
    /// One JSON object per progress event.
    #[arg(long)]
    json: bool,
}

/// Arguments of `granflux status`.
#[derive(Debug, clap::Args)]
pub(crate) struct StatusArgs {
    /// Sweep id (all sweeps if omitted).
    id: Option<u64>,
    #[command(flatten)]
    conn: Conn,
    /// JSON output.
    #[arg(long)]
    json: bool,
}

/// Arguments of `granflux cancel`.
#[derive(Debug, clap::Args)]
pub(crate) struct CancelArgs {
    /// Sweep id.
    id: u64,
    #[command(flatten)]
    conn: Conn,
}

/// Arguments of `granflux retry`.
#[derive(Debug, clap::Args)]
pub(crate) struct RetryArgs {
    /// Sweep id.
    id: u64,
    /// Only this failed job (default: every failed job of the sweep).
    #[arg(long)]
    job: Option<u64>,
    #[command(flatten)]
    conn: Conn,
}

/// Arguments of `granflux pull`.
#[derive(Debug, clap::Args)]
pub(crate) struct PullArgs {
    /// Sweep id.
    id: u64,
    #[command(flatten)]
    conn: Conn,
    /// Read the tables from this data directory instead of asking a
    /// coordinator (a coordinator serving it may keep running).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Which table (repeat for several).
    #[arg(long, required = true, value_parser = ["runs", "points", "correlations", "extrapolations", "timeseries"])]
    table: Vec<String>,
    /// Output file, written atomically: Parquet for `.parquet`, CSV for
    /// `.csv`, `-` for CSV on stdout; with several tables the path holds
    /// `{table}` (e.g. `{table}.parquet`).
    #[arg(long)]
    out: String,
}

/// Arguments of `granflux run`.
#[derive(Debug, clap::Args)]
pub(crate) struct RunArgs {
    /// The sweep file (TOML).
    sweep: PathBuf,
    /// Local workers (one job each at a time; default: the number of cores).
    #[arg(long)]
    workers: Option<usize>,
    /// Data directory; results stay there and can be served later with
    /// `granflux coordinator --data DIR`.
    #[arg(long, default_value = "granflux-data")]
    data: PathBuf,
    /// Progress and results as JSON lines.
    #[arg(long)]
    json: bool,
    /// Recompute jobs identical to ones already stored in DIR.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    log: LogArgs,
    /// Also serve the read-only dashboard and /metrics over HTTP on this
    /// loopback address while the sweep runs (e.g. 127.0.0.1:8080).
    #[arg(long)]
    http: Option<String>,
}

pub(crate) fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread().enable_all().build().context("starting the async runtime")
}

fn cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

pub(crate) type Client = SweepsClient<InterceptedService<Channel, BearerToken>>;

async fn connect_with(url: &str, token: Option<&Token>, ca: Option<&[u8]>) -> anyhow::Result<Client> {
    let endpoint = granflux_proto::auth::endpoint(url, ca).map_err(|e| usage(format!("--coordinator {url}: {e}")))?;
    let channel = endpoint.connect().await.map_err(|e| {
        let causes = granflux_proto::error_chain(&e);
        // A refused connection is not a scheme problem; anything else
        // (a TLS handshake against plain HTTP/2, a certificate) may be.
        let hint = if causes.to_lowercase().contains("refused") { "" } else { scheme_hint(url) };
        anyhow::anyhow!("cannot reach the coordinator at {url}: {causes}{hint}")
    })?;
    Ok(SweepsClient::with_interceptor(channel, BearerToken::new(token))
        .max_decoding_message_size(granflux_proto::wire::MAX_MESSAGE_BYTES))
}

pub(crate) async fn connect(conn: &Conn) -> anyhow::Result<Client> {
    let token = conn.token()?;
    let ca = conn.ca()?;
    connect_with(&conn.coordinator, token.as_ref(), ca.as_deref()).await
}

/// What to check when a connection to `url` fails below gRPC.
fn scheme_hint(url: &str) -> &'static str {
    if url.starts_with("https://") {
        " (does the coordinator serve TLS? a plain one needs http://; and --ca-cert must name the CA that signed its certificate)"
    } else {
        " (does the coordinator serve TLS? then use https:// with --ca-cert)"
    }
}

/// gRPC errors: a refused request (bad sweep, unknown id) is a usage error.
pub(crate) fn status_err(s: tonic::Status) -> anyhow::Error {
    // A transport failure after connecting (HTTP/2 spoken to a TLS port)
    // says only "transport error": give its causes and what to check.
    // (A status the coordinator sent has no source; one made on this side
    // from an HTTP/2 or connection error has.)
    if std::error::Error::source(&s).is_some() {
        return anyhow::anyhow!(
            "the coordinator did not answer: {}{}",
            granflux_proto::error_chain(&s),
            " (does the coordinator serve TLS? then use https:// with --ca-cert; a plain one needs http://)"
        );
    }
    match s.code() {
        tonic::Code::InvalidArgument | tonic::Code::NotFound => usage(s.message().to_string()),
        tonic::Code::Unauthenticated => {
            usage(format!("the coordinator refused the call: {} (check --token-file / GRANFLUX_TOKEN)", s.message()))
        }
        // The other service's token: the message says which one is needed.
        tonic::Code::PermissionDenied => usage(format!("the coordinator refused the call: {}", s.message())),
        _ => anyhow::anyhow!("coordinator: {} ({:?})", s.message(), s.code()),
    }
}

/// The coordinator's configuration: what the flags set, the rest default.
fn coordinator_config(
    sched: granflux_coordinator::sched::SchedConfig,
    limits: SweepLimits,
    token: Option<Token>,
    tls: Option<(Vec<u8>, Vec<u8>)>,
) -> CoordinatorConfig {
    CoordinatorConfig { sched, limits, git_revision: GIT_REVISION.to_string(), token, tls, ..Default::default() }
}

async fn serve_on(
    lock: granflux_coordinator::lock::DataDirLock,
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
    if !(args.lease_timeout.is_finite() && args.lease_timeout > 0.0) {
        return Err(usage(format!("--lease-timeout {}: must be > 0 seconds", args.lease_timeout)));
    }
    if !(1..=100).contains(&args.max_attempts) {
        return Err(usage(format!("--max-attempts {}: must be 1 to 100", args.max_attempts)));
    }
    if args.max_samples_per_run == 0 {
        return Err(usage("--max-samples-per-run 0: must be at least 1"));
    }
    if !(args.max_sweep_gib.is_finite() && args.max_sweep_gib > 0.0) {
        return Err(usage(format!("--max-sweep-gib {}: must be a number of GiB > 0", args.max_sweep_gib)));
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
    let scheme = if tls.is_some() { "https" } else { "http" };
    runtime()?.block_on(async move {
        let listener = TcpListener::bind(addr).await.map_err(|e| usage(format!("--listen {addr}: {e}")))?;
        let local = listener.local_addr()?;
        // Own the data directory before announcing anything: a second
        // coordinator on it must not overwrite the first's address file.
        let lock = granflux_coordinator::lock::DataDirLock::acquire(&args.data, &format!("{scheme}://{local}"))?;
        let shutdown = async {
            let _ = tokio::signal::ctrl_c().await;
        };
        let sched = granflux_coordinator::sched::SchedConfig {
            lease_timeout_ms: (args.lease_timeout * 1000.0) as u64,
            max_attempts: args.max_attempts,
        };
        if let Some(listen) = &args.http {
            let http = crate::cmd::http::Http {
                listen,
                address_file: args.http_address_file.as_deref(),
                grpc: local,
                tls_cert: tls.as_ref().map(|t| t.0.clone()),
                token: token.clone(),
                allow_no_token: args.allow_no_token,
                data_dir: args.data.clone(),
            };
            crate::cmd::http::start(http).await?;
        }
        let token_note = match (&token, &worker_token) {
            (Some(_), Some(_)) => "required: a user token and a worker token",
            (Some(_), None) => "required",
            _ => "not required",
        };
        let cfg = CoordinatorConfig { worker_token, ..coordinator_config(sched, limits, token, tls) };
        // Announced once the database is open and the state rebuilt: a
        // script that waits for the address file finds a coordinator that
        // answers (or none, with the reason on stderr).
        let announce = || {
            println!(
                "granflux coordinator listening on {scheme}://{local} (data: {}, token {token_note})",
                args.data.display()
            );
            match &args.address_file {
                Some(f) => std::fs::write(f, format!("{scheme}://{local}\n")).map_err(|e| {
                    granflux_coordinator::CoordinatorError::Storage(format!("--address-file {}: {e}", f.display()))
                }),
                None => Ok(()),
            }
        };
        granflux_coordinator::server::serve_announced(lock, &args.data, cfg, listener, shutdown, announce)
            .await
            .with_context(|| format!("coordinator on data directory {}", args.data.display()))
    })
}

pub(crate) fn worker(args: WorkerArgs) -> anyhow::Result<()> {
    logs::init("info", args.log.log_format)?;
    let slots = args.slots.unwrap_or_else(cores);
    if slots == 0 || slots > granflux_proto::wire::MAX_WORKER_SLOTS as usize {
        return Err(usage(format!(
            "--slots {slots}: must be 1 to {} (run several workers on a bigger node)",
            granflux_proto::wire::MAX_WORKER_SLOTS
        )));
    }
    if args.chunk_samples == 0 || args.chunk_samples > granflux_proto::wire::MAX_CHUNK_SAMPLES {
        return Err(usage(format!(
            "--chunk-samples {}: must be in [1, {}]",
            args.chunk_samples,
            granflux_proto::wire::MAX_CHUNK_SAMPLES
        )));
    }
    if !(args.checkpoint_interval.is_finite() && args.checkpoint_interval >= 0.0) {
        return Err(usage(format!(
            "--checkpoint-interval {}: must be a number of seconds >= 0",
            args.checkpoint_interval
        )));
    }
    if let Some(t) = args.idle_timeout
        && !(t.is_finite() && t >= 0.0)
    {
        return Err(usage(format!("--idle-timeout {t}: must be a number of seconds >= 0")));
    }
    let cfg = granflux_worker::WorkerConfig {
        coordinator: args.conn.coordinator.clone(),
        slots,
        chunk_samples: args.chunk_samples,
        idle_timeout: args.idle_timeout.map(Duration::from_secs_f64),
        hostname: hostname(),
        // The worker token when there is one, else the one token.
        token: match Token::worker_from_file_or_env(args.worker_token_file.as_deref())
            .map_err(|e| usage(e.to_string()))?
        {
            Some(t) => Some(t),
            None => args.conn.token()?,
        },
        ca_cert: args.conn.ca()?,
        checkpoint_interval: Some(Duration::from_secs_f64(args.checkpoint_interval)),
    };
    runtime()?.block_on(async move {
        // Ctrl-C: lease nothing more, finish the running jobs. SIGTERM (a
        // cluster's preemption): stop the running jobs at their next
        // checkpoint and hand them back, not counted as attempts.
        let (tx, rx) = tokio::sync::watch::channel(false);
        let hand_back = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .context("installing the SIGTERM handler")?;
        let flag = hand_back.clone();
        tokio::spawn(async move {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => flag.store(true, std::sync::atomic::Ordering::Relaxed),
            }
            let _ = tx.send(true);
        });
        let report = granflux_worker::run_worker_handing_back(cfg, rx, hand_back)
            .await
            .map_err(|e| usage(format!("--coordinator {}: {e}", args.conn.coordinator)))?;
        eprintln!("worker done: {} jobs completed, {} failed", report.jobs_done, report.jobs_failed);
        Ok(())
    })
}

fn hostname() -> String {
    std::fs::read_to_string("/etc/hostname").map(|s| s.trim().to_string()).unwrap_or_else(|_| "unknown".into())
}

fn read_sweep(path: &Path) -> anyhow::Result<String> {
    let cannot = |e: std::io::Error| usage(format!("{}: cannot read the sweep file ({e})", path.display()));
    let bytes = std::fs::metadata(path).map_err(cannot)?.len();
    if bytes > granflux_coordinator::sweep::MAX_SWEEP_FILE_BYTES {
        return Err(usage(granflux_coordinator::sweep::sweep_file_too_big(&path.display().to_string(), bytes)));
    }
    std::fs::read_to_string(path).map_err(cannot)
}

/// `text` with control characters escaped (`\u{1b}`), for a terminal: a
/// sweep name is whatever its submitter wrote, escape sequences included.
fn printable(text: &str) -> String {
    text.chars().map(|c| if c.is_control() { c.escape_unicode().to_string() } else { c.to_string() }).collect()
}

async fn submit_text(
    client: &mut Client,
    toml: String,
    path: &Path,
    force: bool,
) -> anyhow::Result<pb::SubmitSweepReply> {
    let request = pb::SubmitSweepRequest { toml, source_name: path.display().to_string(), force };
    Ok(client.submit_sweep(request).await.map_err(status_err)?.into_inner())
}

/// The `--json` object of a submission (`run` adds the data directory).
fn submitted_json(reply: &pb::SubmitSweepReply) -> Value {
    json!({"sweep_id": reply.sweep_id, "jobs": reply.jobs, "points": reply.points, "name": reply.name, "reused": reply.reused})
}

pub(crate) fn submit(args: SubmitArgs) -> anyhow::Result<()> {
    let text = read_sweep(&args.sweep)?;
    runtime()?.block_on(async move {
        let mut client = connect(&args.conn).await?;
        let reply = submit_text(&mut client, text, &args.sweep, args.force).await?;
        if args.json {
            println!("{}", submitted_json(&reply));
        } else {
            println!("{}", reply.sweep_id);
            eprintln!(
                "sweep {} ({}): {} points, {} jobs ({} reused from stored identical jobs)",
                reply.sweep_id,
                printable(&reply.name),
                reply.points,
                reply.jobs,
                reply.reused
            );
        }
        Ok(())
    })
}

fn status_json(s: &pb::SweepStatus) -> Value {
    json!({
        "sweep_id": s.sweep_id,
        "name": s.name,
        "state": s.state,
        "jobs_total": s.jobs_total,
        "jobs_queued": s.jobs_queued,
        "jobs_running": s.jobs_running,
        "jobs_done": s.jobs_done,
        "jobs_failed": s.jobs_failed,
        "jobs_cancelled": s.jobs_cancelled,
        "samples_received": s.samples_received,
        "collisions_per_second": s.collisions_per_second,
        "eta_seconds": if s.eta_seconds >= 0.0 { json!(s.eta_seconds) } else { Value::Null },
        "points_total": s.points_total,
        "points_analyzed": s.points_analyzed,
        "extrapolations": s.extrapolations,
        "recent_errors": s.recent_errors,
        "targets": s.targets.iter().map(|t| json!({
            "point_id": t.point_id,
            "label": t.label,
            "quantity": t.quantity,
            "value": finite_or_null(t.value),
            "error": finite_or_null(t.error),
            "goal_error": finite_or_null(t.goal_error),
            "runs": t.runs,
            "max_runs": t.max_runs,
            "state": t.state,
        })).collect::<Vec<_>>(),
    })
}

fn finite_or_null(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

/// One line per precision target: value, error against the goal, runs.
fn target_lines(s: &pb::SweepStatus) -> Vec<String> {
    s.targets
        .iter()
        .map(|t| {
            let est = if t.value.is_finite() {
                format!("{} = {:.5} +- {:.5} (goal {:.5})", t.quantity, t.value, t.error, t.goal_error)
            } else {
                format!("{} = (no estimate yet)", t.quantity)
            };
            format!("  target {}: {est}, runs {}/{} max, {}", t.label, t.runs, t.max_runs, t.state)
        })
        .collect()
}

/// Follows a sweep to its end, printing progress; returns the last status.
async fn follow(client: &mut Client, id: u64, json_lines: bool) -> anyhow::Result<pb::SweepStatus> {
    let mut stream = client.watch_sweep(pb::WatchSweepRequest { sweep_id: id }).await.map_err(status_err)?.into_inner();
    let bar = if !json_lines && std::io::stderr().is_terminal() {
        let b = ProgressBar::new(0);
        b.set_style(
            ProgressStyle::with_template("{spinner} {elapsed_precise} [{bar:30}] {pos}/{len} jobs {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        b
    } else {
        ProgressBar::hidden()
    };
    let mut last = None;
    let mut last_line = std::time::Instant::now() - Duration::from_secs(60);
    while let Some(s) = stream.next().await {
        let s = s.map_err(status_err)?;
        if json_lines {
            println!("{}", status_json(&s));
        } else {
            bar.set_length(s.jobs_total);
            bar.set_position(s.jobs_done + s.jobs_failed + s.jobs_cancelled);
            let eta = if s.eta_seconds >= 0.0 { format!("{:.0}s", s.eta_seconds) } else { "?".into() };
            let targets = if s.targets.is_empty() {
                String::new()
            } else {
                let met = s.targets.iter().filter(|t| t.state == "met").count();
                let worst = s
                    .targets
                    .iter()
                    .filter(|t| t.state == "running" && t.goal_error > 0.0)
                    .map(|t| t.error / t.goal_error)
                    .fold(f64::NAN, f64::max);
                format!(", targets {met}/{} met (worst error/goal {worst:.2})", s.targets.len())
            };
            bar.set_message(format!(
                "{} running, {} failed, {:.2e} coll/s, ETA {eta}, points {}/{}{targets}",
                s.jobs_running, s.jobs_failed, s.collisions_per_second, s.points_analyzed, s.points_total
            ));
            if bar.is_hidden() && (last_line.elapsed() > Duration::from_secs(5) || s.state != "running") {
                eprintln!(
                    "sweep {} {}: {}/{} jobs done, {} running, {} failed, points analysed {}/{}",
                    s.sweep_id,
                    s.state,
                    s.jobs_done,
                    s.jobs_total,
                    s.jobs_running,
                    s.jobs_failed,
                    s.points_analyzed,
                    s.points_total
                );
                for line in target_lines(&s) {
                    eprintln!("{line}");
                }
                last_line = std::time::Instant::now();
            }
        }
        last = Some(s);
    }
    bar.finish_and_clear();
    last.ok_or_else(|| anyhow::anyhow!("the coordinator closed the watch without a status"))
}

fn finished_ok(s: &pb::SweepStatus) -> anyhow::Result<()> {
    match s.state.as_str() {
        "done" => Ok(()),
        other => {
            let errors = printable(&s.recent_errors.join("; "));
            Err(anyhow::anyhow!(
                "sweep {} ended {other} ({} jobs failed){}",
                s.sweep_id,
                s.jobs_failed,
                if errors.is_empty() { String::new() } else { format!(": {errors}") }
            ))
        }
    }
}

pub(crate) fn watch(args: WatchArgs) -> anyhow::Result<()> {
    runtime()?.block_on(async move {
        let mut client = connect(&args.conn).await?;
        let last = follow(&mut client, args.id, args.json).await?;
        if !args.json && last.state == "done" {
            print_pulled_results(&mut client, args.id).await?;
        }
        finished_ok(&last)
    })
}

pub(crate) fn status(args: StatusArgs) -> anyhow::Result<()> {
    runtime()?.block_on(async move {
        let mut client = connect(&args.conn).await?;
        let list = match args.id {
            Some(id) => {
                vec![client.get_sweep(pb::GetSweepRequest { sweep_id: id }).await.map_err(status_err)?.into_inner()]
            }
            None => client.list_sweeps(pb::ListSweepsRequest {}).await.map_err(status_err)?.into_inner().sweeps,
        };
        for s in &list {
            if args.json {
                println!("{}", status_json(s));
            } else {
                println!(
                    "{:>4} {:<24} {:<9} jobs {}/{} done, {} running, {} queued, {} failed; points analysed {}/{}",
                    s.sweep_id,
                    printable(&s.name),
                    s.state,
                    s.jobs_done,
                    s.jobs_total,
                    s.jobs_running,
                    s.jobs_queued,
                    s.jobs_failed,
                    s.points_analyzed,
                    s.points_total
                );
                if args.id.is_some() {
                    for line in target_lines(s) {
                        println!("{line}");
                    }
                    if s.state == "done" {
                        print_pulled_results(&mut client, s.sweep_id).await?;
                    }
                }
            }
        }
        Ok(())
    })
}

pub(crate) fn cancel(args: CancelArgs) -> anyhow::Result<()> {
    runtime()?.block_on(async move {
        let mut client = connect(&args.conn).await?;
        let s =
            client.cancel_sweep(pb::CancelSweepRequest { sweep_id: args.id }).await.map_err(status_err)?.into_inner();
        println!("sweep {} {}: {} jobs cancelled, {} done", s.sweep_id, s.state, s.jobs_cancelled, s.jobs_done);
        Ok(())
    })
}

pub(crate) fn retry(args: RetryArgs) -> anyhow::Result<()> {
    if args.job == Some(0) {
        return Err(usage("--job 0: job ids start at 1"));
    }
    runtime()?.block_on(async move {
        let mut client = connect(&args.conn).await?;
        let request = pb::RetrySweepRequest { sweep_id: args.id, job_id: args.job.unwrap_or(0) };
        let s = client.retry_sweep(request).await.map_err(status_err)?.into_inner();
        println!(
            "sweep {} {}: {} jobs queued, {} failed, {} done",
            s.sweep_id, s.state, s.jobs_queued, s.jobs_failed, s.jobs_done
        );
        Ok(())
    })
}

async fn pull_bytes(client: &mut Client, id: u64, table: &str) -> anyhow::Result<Vec<u8>> {
    let mut stream = client
        .pull_table(pb::PullTableRequest { sweep_id: id, table: table.into() })
        .await
        .map_err(status_err)?
        .into_inner();
    let mut bytes = Vec::new();
    while let Some(piece) = stream.next().await {
        bytes.extend_from_slice(&piece.map_err(status_err)?.data);
    }
    Ok(bytes)
}

pub(crate) fn pull(args: PullArgs) -> anyhow::Result<()> {
    let several = args.table.len() > 1;
    // Every output is checked before anything is fetched or written.
    let outs = args.table.iter().map(|t| out_for(&args.out, t, several)).collect::<anyhow::Result<Vec<Out>>>()?;
    let tables = match &args.data {
        Some(dir) => crate::cmd::results::local_tables(dir, args.id, &args.table)?,
        None => runtime()?.block_on(async {
            let mut client = connect(&args.conn).await?;
            let mut tables = Vec::new();
            for t in &args.table {
                tables.push(pull_bytes(&mut client, args.id, t).await?);
            }
            anyhow::Ok(tables)
        })?,
    };
    for ((table, bytes), out) in args.table.iter().zip(tables).zip(&outs) {
        let written = write_table(bytes, out)?;
        let to = match out {
            Out::Parquet(p) | Out::Csv(p) => p.display().to_string(),
            Out::Stdout => "stdout".into(),
        };
        eprintln!("{table} of sweep {}: {written} bytes -> {to}", args.id);
    }
    Ok(())
}

/// The results table of a finished sweep, pulled from the coordinator.
async fn print_pulled_results(client: &mut Client, id: u64) -> anyhow::Result<()> {
    let points = table_rows(pull_bytes(client, id, "points").await?)?;
    let extrapolations = table_rows(pull_bytes(client, id, "extrapolations").await?)?;
    print_results(&points, &extrapolations);
    Ok(())
}

pub(crate) fn run(args: RunArgs) -> anyhow::Result<()> {
    // Warnings only by default: the progress bar and the results are the output.
    logs::init("warn", args.log.log_format)?;
    let text = read_sweep(&args.sweep)?;
    // Validate before starting anything, so a bad file fails fast with exit 2.
    granflux_coordinator::sweep::parse_sweep(&text, &args.sweep.display().to_string())
        .map_err(|e| usage(e.to_string()))?;
    let n_workers = args.workers.unwrap_or_else(cores);
    if n_workers == 0 || n_workers > granflux_proto::wire::MAX_WORKER_SLOTS as usize {
        return Err(usage(format!("--workers {n_workers}: must be 1 to {}", granflux_proto::wire::MAX_WORKER_SLOTS)));
    }
    std::fs::create_dir_all(&args.data).map_err(|e| usage(format!("--data {}: {e}", args.data.display())))?;
    runtime()?.block_on(async move {
        let listener = TcpListener::bind("127.0.0.1:0").await?;
        let url = format!("http://{}", listener.local_addr()?);
        // The embedded coordinator owns the data directory like any other:
        // refused at once (naming the holder) next to a live coordinator.
        let lock = granflux_coordinator::lock::DataDirLock::acquire(&args.data, &format!("{url} (granflux run)"))?;
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        let mut server_stop = stop_rx.clone();
        let data = args.data.clone();
        let server = tokio::spawn(async move {
            serve_on(
                lock,
                listener,
                &data,
                coordinator_config(Default::default(), SweepLimits::default(), None, None),
                async move {
                let _ = server_stop.changed().await;
            })
            .await
        });
        let mut workers = Vec::new();
        for _ in 0..n_workers {
            let cfg = granflux_worker::WorkerConfig {
                coordinator: url.clone(),
                slots: 1,
                chunk_samples: granflux_worker::DEFAULT_CHUNK_SAMPLES,
                idle_timeout: None,
                hostname: hostname(),
                token: None,
                ca_cert: None,
                checkpoint_interval: Some(granflux_worker::DEFAULT_CHECKPOINT_INTERVAL),
            };
            workers.push(tokio::spawn(granflux_worker::run_worker(cfg, stop_rx.clone())));
        }
        if let Some(listen) = &args.http {
            let grpc = url.trim_start_matches("http://").parse()?;
            let http = crate::cmd::http::Http {
                listen,
                address_file: None,
                grpc,
                tls_cert: None,
                token: None,
                allow_no_token: false,
                data_dir: args.data.clone(),
            };
            crate::cmd::http::start(http).await?;
        }
        let mut client = connect_with(&url, None, None).await?;
        let reply = submit_text(&mut client, text, &args.sweep, args.force).await?;
        if args.json {
            let mut v = submitted_json(&reply);
            v["data"] = json!(args.data);
            v["coordinator"] = json!(url);
            println!("{v}");
        } else {
            eprintln!(
                "sweep {} ({}): {} points, {} jobs ({} reused from stored identical jobs) on {n_workers} local workers; data in {}; coordinator at {url} (status, pull, cancel)",
                reply.sweep_id, printable(&reply.name), reply.points, reply.jobs, reply.reused, args.data.display()
            );
        }
        // Ctrl-C cancels the sweep (its finished runs are analysed and kept:
        // running the same file again reuses them) and stops.
        let mut watcher = client.clone();
        let followed = tokio::select! {
            last = follow(&mut watcher, reply.sweep_id, args.json) => Some(last?),
            _ = tokio::signal::ctrl_c() => None,
        };
        let last = match followed {
            Some(last) => last,
            None => {
                let s = client
                    .cancel_sweep(pb::CancelSweepRequest { sweep_id: reply.sweep_id })
                    .await
                    .map_err(status_err)?
                    .into_inner();
                let _ = stop_tx.send(true);
                for w in workers {
                    let _ = w.await;
                }
                let _ = server.await;
                return Err(anyhow::anyhow!(
                    "interrupted: sweep {} cancelled ({} jobs done and kept, {} cancelled, {} of {} points analysed); \
                     running the same sweep file again with --data {} reuses the finished runs",
                    s.sweep_id,
                    s.jobs_done,
                    s.jobs_cancelled,
                    s.points_analyzed,
                    s.points_total,
                    args.data.display()
                ));
            }
        };
        let points = table_rows(pull_bytes(&mut client, reply.sweep_id, "points").await?)?;
        let extrapolations = table_rows(pull_bytes(&mut client, reply.sweep_id, "extrapolations").await?)?;
        let _ = stop_tx.send(true);
        for w in workers {
            let _ = w.await;
        }
        let _ = server.await;
        if args.json {
            println!("{}", json!({"sweep_id": reply.sweep_id, "state": last.state, "points": points, "extrapolations": extrapolations}));
        } else {
            print_results(&points, &extrapolations);
            eprintln!(
                "results stay in {}; print them again with `granflux results {}`, tables with `granflux pull {} --data {} --table points --out points.parquet` (or .csv)",
                args.data.display(),
                args.data.display(),
                reply.sweep_id,
                args.data.display()
            );
        }
        finished_ok(&last)
    })
}
