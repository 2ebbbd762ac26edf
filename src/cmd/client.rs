//! Reaching a coordinator, shared by the client commands (`submit`,
//! `watch`, `status`, `cancel`, `retry`, `pull`, `workers`, `alloc`) and
//! `run`: the connection flags, the client, errors as users see them, and
//! the small helpers they share.

use std::path::PathBuf;

use anyhow::Context;
use granflux_proto::auth::{BearerToken, Token};
use granflux_proto::v1 as pb;
use granflux_proto::v1::sweeps_client::SweepsClient;
use tokio_stream::StreamExt;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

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

/// The multi-threaded tokio runtime every client command runs on.
pub(crate) fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread().enable_all().build().context("starting the async runtime")
}

/// Threads of the blocking pool for a coordinator's own work (chunk files,
/// run-file assembly, checksums, analyses), per core, at least
/// [`COORDINATOR_BLOCKING_MIN`]. tokio's default pool grows to 512 threads:
/// under 1,000 workers the coordinator ran ~90, and glibc malloc gave
/// each its own arena, so its RSS was 2-3x its live heap (BENCHMARKS.md,
/// "Coordinator at scale"). The work is disk-bound (each file is
/// fsynced): a few threads per core keep the disk busy.
const COORDINATOR_BLOCKING_PER_CORE: usize = 2;
const COORDINATOR_BLOCKING_MIN: usize = 4;

/// The runtime of a coordinator (`granflux coordinator`, and `granflux
/// run`'s embedded one): the blocking pool bounded as above, plus one
/// thread for each of `engines` local engine tasks (`run`'s workers).
pub(crate) fn coordinator_runtime(engines: usize) -> anyhow::Result<tokio::runtime::Runtime> {
    let own = (COORDINATOR_BLOCKING_PER_CORE * cores()).max(COORDINATOR_BLOCKING_MIN);
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .max_blocking_threads(own + engines)
        .build()
        .context("starting the async runtime")
}

/// The default number of slots or local workers: the cores available.
pub(crate) fn cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// A `Sweeps` client carrying the token.
pub(crate) type Client = SweepsClient<InterceptedService<Channel, BearerToken>>;

/// Connects to `url`; a failure names the URL and its causes, with a hint
/// on the scheme when TLS may be the problem.
pub(crate) async fn connect_with(url: &str, token: Option<&Token>, ca: Option<&[u8]>) -> anyhow::Result<Client> {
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

/// Connects as the flags say.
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

/// This machine's name, as a worker registers with it.
pub(crate) fn hostname() -> String {
    std::fs::read_to_string("/etc/hostname").map(|s| s.trim().to_string()).unwrap_or_else(|_| "unknown".into())
}

/// `text` with control characters escaped (`\u{1b}`), for a terminal: a
/// sweep name is whatever its submitter wrote, escape sequences included.
pub(crate) fn printable(text: &str) -> String {
    text.chars().map(|c| if c.is_control() { c.escape_unicode().to_string() } else { c.to_string() }).collect()
}

/// One table of a sweep as the coordinator sends it (Parquet bytes).
pub(crate) async fn pull_bytes(client: &mut Client, id: u64, table: &str) -> anyhow::Result<Vec<u8>> {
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
