//! The granflux worker: registers with a coordinator, leases jobs, runs
//! each on a blocking thread (one per slot), streams its samples back in
//! numbered chunks through a bounded channel (so a slow network slows the
//! engine instead of filling memory), heartbeats, and completes or fails
//! the job. It reconnects with exponential backoff when the coordinator is
//! unreachable, and warns, naming the URL, when it has not reached it for
//! [`UNREACHABLE_WARNING`].

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use granflux_engine::{Engine, EngineError, Sample};
use granflux_proto::auth::BearerToken;
use granflux_proto::v1 as pb;
use granflux_proto::v1::workers_client::WorkersClient;
use granflux_proto::wire;
use thiserror::Error;
use tokio::sync::{Mutex, watch};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

/// Errors that stop a worker.
#[derive(Debug, Error)]
pub enum WorkerError {
    /// The coordinator URL is malformed.
    #[error("coordinator URL {url:?}: {message}")]
    BadUrl {
        /// The URL given.
        url: String,
        /// Why it is unusable.
        message: String,
    },
    /// The coordinator refused this worker (e.g. a missing or wrong token).
    #[error("the coordinator refused the worker: {0} (check --token-file / GRANFLUX_TOKEN)")]
    Refused(String),
    /// The worker stopped (idle timeout or shutdown) without ever
    /// registering: nothing listening, a TLS failure, a wrong scheme.
    #[error("never reached the coordinator at {url}: {cause}{hint}")]
    NeverConnected {
        /// The URL given.
        url: String,
        /// The last connection or registration error, with its causes.
        cause: String,
        /// What to check when the failure may be the scheme (HTTP/2 spoken
        /// to a TLS port, or TLS to a plain one); empty when the connection
        /// was refused (nothing listens there).
        hint: &'static str,
    },
}

/// How long a worker tries to reach its coordinator before it warns that
/// the URL may be wrong (a minute: far longer than a coordinator restart,
/// far shorter than a wasted allocation).
pub const UNREACHABLE_WARNING: Duration = Duration::from_secs(60);

/// One stretch of failed attempts to reach the coordinator, for the
/// warning after [`UNREACHABLE_WARNING`] (once per stretch).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Outage {
    since: Option<Instant>,
    warned: bool,
}

impl Outage {
    /// An attempt that failed at `now`; true when the warning is due.
    fn failed(&mut self, now: Instant) -> bool {
        let since = *self.since.get_or_insert(now);
        let due = !self.warned && now.saturating_duration_since(since) >= UNREACHABLE_WARNING;
        self.warned |= due;
        due
    }

    /// The coordinator answered: the stretch is over.
    fn reached(&mut self) {
        *self = Outage::default();
    }
}

/// The warning of a worker that has not reached `url` since `since`.
fn unreachable_warning(url: &str, since: Instant) -> String {
    format!(
        "coordinator {url} not reached for {:.0} s: is the URL right? (--coordinator or GRANFLUX_COORDINATOR; \
         the address `granflux coordinator` printed, with its scheme); still retrying",
        since.elapsed().as_secs_f64()
    )
}

/// Worker settings.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// Coordinator URL, e.g. `http://127.0.0.1:7070`.
    pub coordinator: String,
    /// Jobs run at once.
    pub slots: usize,
    /// Samples per chunk.
    pub chunk_samples: usize,
    /// Exit after this long without work (None: never).
    pub idle_timeout: Option<Duration>,
    /// Reported host name.
    pub hostname: String,
    /// Shared secret sent with every call.
    pub token: Option<granflux_proto::auth::Token>,
    /// CA certificate (PEM) for `https://` coordinators.
    pub ca_cert: Option<Vec<u8>>,
    /// Send an engine checkpoint with a chunk at most this often (None:
    /// never). A re-leased job resumes from its last one.
    pub checkpoint_interval: Option<Duration>,
    /// A fault for the spot-check tests only: flip the lowest bit of the
    /// second sample's `w_re` of every job before it is digested and sent,
    /// as broken hardware or a lying worker would (its digest agrees with
    /// what it sends, so only a second worker's run can tell). Off in
    /// every real use.
    pub fault_alter_sample: bool,
}

/// The default number of samples per streamed chunk (8 columns of 8 bytes:
/// 256 KiB a chunk).
pub const DEFAULT_CHUNK_SAMPLES: usize = 4096;

/// The default interval between the engine checkpoints sent with chunks.
pub const DEFAULT_CHECKPOINT_INTERVAL: Duration = Duration::from_secs(60);

/// What a worker did before it stopped.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WorkerReport {
    /// Jobs completed.
    pub jobs_done: u64,
    /// Jobs reported failed.
    pub jobs_failed: u64,
    /// Seconds the engine threads spent outside the engine (chunking, waiting
    /// on the channel).
    pub overhead_seconds: f64,
    /// Seconds of engine thread time in total.
    pub busy_seconds: f64,
}

/// The attempts this worker runs: (id) -> (abandon flag, the attempt's secret).
type Active = Arc<Mutex<HashMap<u64, (Arc<AtomicBool>, Vec<u8>)>>>;

/// This worker as the coordinator registered it: its id and the credential
/// every call naming the id must show.
#[derive(Clone)]
struct Me {
    id: u64,
    credential: Vec<u8>,
}

/// A leased attempt: its id and the secret that proves this worker holds it
/// (sent with every chunk, heartbeat, completion and failure).
#[derive(Clone)]
struct Attempt {
    id: u64,
    secret: Vec<u8>,
}

impl std::fmt::Display for Attempt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.id)
    }
}

/// Runs until `shutdown` turns true (or the idle timeout passes); jobs
/// running then are finished first.
pub async fn run_worker(cfg: WorkerConfig, shutdown: watch::Receiver<bool>) -> Result<WorkerReport, WorkerError> {
    run_worker_handing_back(cfg, shutdown, Arc::new(AtomicBool::new(false))).await
}

/// [`run_worker`], where `hand_back` turning true (with `shutdown`: a
/// SIGTERM) stops the running jobs instead of finishing them: each sends
/// its samples up to the engine's next checkpoint with that checkpoint,
/// then hands its attempt back (`FailJob` with `hand_back`), so another
/// worker resumes it and the attempt does not count toward the limit.
pub async fn run_worker_handing_back(
    cfg: WorkerConfig,
    mut shutdown: watch::Receiver<bool>,
    hand_back: Arc<AtomicBool>,
) -> Result<WorkerReport, WorkerError> {
    let endpoint = granflux_proto::auth::endpoint(&cfg.coordinator, cfg.ca_cert.as_deref())
        .map_err(|message| WorkerError::BadUrl { url: cfg.coordinator.clone(), message })?;
    let bearer = BearerToken::new(cfg.token.as_ref());
    let report = Arc::new(Mutex::new(WorkerReport::default()));
    let mut backoff = Duration::from_millis(100);
    let last_work = Arc::new(Mutex::new(Instant::now()));
    // Why the worker has not registered yet (None once it has), and
    // whether the scheme may be the reason.
    let mut never_connected: Option<(String, &'static str)> = Some(("stopped before the first attempt".into(), ""));
    let mut outage = Outage::default();
    loop {
        if *shutdown.borrow() {
            break;
        }
        let channel = match endpoint.connect().await {
            Ok(c) => c,
            Err(e) => {
                let cause = granflux_proto::error_chain(&e);
                tracing::warn!("coordinator {} unreachable ({cause}); retrying in {backoff:?}", cfg.coordinator);
                if outage.failed(Instant::now()) {
                    tracing::warn!(
                        "{}",
                        unreachable_warning(&cfg.coordinator, outage.since.unwrap_or_else(Instant::now))
                    );
                }
                if never_connected.is_some() {
                    let hint = if granflux_proto::connection_refused(&e) { "" } else { scheme_hint(&cfg.coordinator) };
                    never_connected = Some((cause, hint));
                }
                if wait_or_shutdown(&mut shutdown, backoff).await {
                    break;
                }
                backoff = (backoff * 2).min(Duration::from_secs(5));
                if idle_expired(&cfg, &last_work).await {
                    break;
                }
                continue;
            }
        };
        let mut client = client_of(channel, bearer.clone());
        let reg = match client
            .register_worker(pb::RegisterWorkerRequest {
                hostname: cfg.hostname.clone(),
                slots: cfg.slots as u32,
                version: env!("CARGO_PKG_VERSION").into(),
            })
            .await
        {
            Ok(r) => r.into_inner(),
            Err(e) if e.code() == tonic::Code::Unauthenticated || e.code() == tonic::Code::PermissionDenied => {
                return Err(WorkerError::Refused(e.message().to_string()));
            }
            Err(e) => {
                let cause = granflux_proto::error_chain(&e);
                tracing::warn!("registration failed ({cause}); retrying in {backoff:?}");
                if outage.failed(Instant::now()) {
                    tracing::warn!(
                        "{}",
                        unreachable_warning(&cfg.coordinator, outage.since.unwrap_or_else(Instant::now))
                    );
                }
                if never_connected.is_some() {
                    // A status made on this side from an HTTP/2 or
                    // connection failure has a source (one the coordinator
                    // sent has none): the scheme may be wrong.
                    let below_grpc = std::error::Error::source(&e).is_some();
                    let hint = if below_grpc && !granflux_proto::connection_refused(&e) {
                        scheme_hint(&cfg.coordinator)
                    } else {
                        ""
                    };
                    never_connected = Some((cause, hint));
                }
                if idle_expired(&cfg, &last_work).await {
                    break;
                }
                if wait_or_shutdown(&mut shutdown, backoff).await {
                    break;
                }
                backoff = (backoff * 2).min(Duration::from_secs(5));
                continue;
            }
        };
        backoff = Duration::from_millis(100);
        never_connected = None;
        outage.reached();
        let me = Me { id: reg.worker_id, credential: reg.worker_secret };
        let worker_id = me.id;
        tracing::info!("registered with {} as worker {worker_id} ({} slots)", cfg.coordinator, cfg.slots);
        let active: Active = Arc::new(Mutex::new(HashMap::new()));
        let hb = tokio::spawn(heartbeat_loop(
            client.clone(),
            me.clone(),
            Duration::from_millis(reg.heartbeat_interval_ms.max(100)),
            active.clone(),
        ));
        let mut slots = Vec::new();
        for _ in 0..cfg.slots.max(1) {
            slots.push(tokio::spawn(slot_loop(
                client.clone(),
                me.clone(),
                cfg.clone(),
                active.clone(),
                report.clone(),
                last_work.clone(),
                (shutdown.clone(), hand_back.clone()),
            )));
        }
        let mut lost = false;
        for s in slots {
            if let Ok(SlotEnd::Disconnected) = s.await {
                lost = true;
            }
        }
        hb.abort();
        if !lost {
            // Say goodbye, so allocators stop counting this worker's slots
            // at once (best effort: a lease timeout does it otherwise).
            let _ = client
                .unregister_worker(pb::UnregisterWorkerRequest { worker_id, worker_secret: me.credential.clone() })
                .await;
            break;
        }
        tracing::warn!("lost the coordinator; reconnecting");
    }
    if let Some((cause, hint)) = never_connected
        && !*shutdown.borrow()
    {
        return Err(WorkerError::NeverConnected { url: cfg.coordinator.clone(), cause, hint });
    }
    let r = *report.lock().await;
    Ok(r)
}

type Client = WorkersClient<InterceptedService<Channel, BearerToken>>;

/// What to check when a connection to `url` fails below gRPC.
fn scheme_hint(url: &str) -> &'static str {
    if url.starts_with("https://") {
        " (does the coordinator serve TLS? a plain one needs http://; and --ca-cert must name the CA that signed \
         its certificate)"
    } else {
        " (does the coordinator serve TLS? then use https:// with --ca-cert)"
    }
}

fn client_of(channel: Channel, bearer: BearerToken) -> Client {
    WorkersClient::with_interceptor(channel, bearer)
        .max_decoding_message_size(wire::MAX_MESSAGE_BYTES)
        .max_encoding_message_size(wire::MAX_MESSAGE_BYTES)
}

async fn wait_or_shutdown(shutdown: &mut watch::Receiver<bool>, d: Duration) -> bool {
    tokio::select! {
        _ = tokio::time::sleep(d) => *shutdown.borrow(),
        _ = shutdown.changed() => true,
    }
}

async fn idle_expired(cfg: &WorkerConfig, last_work: &Mutex<Instant>) -> bool {
    match cfg.idle_timeout {
        Some(t) => last_work.lock().await.elapsed() > t,
        None => false,
    }
}

async fn heartbeat_loop(mut client: Client, me: Me, every: Duration, active: Active) {
    let mut interval = tokio::time::interval(every);
    loop {
        interval.tick().await;
        let (ids, secrets): (Vec<u64>, Vec<Vec<u8>>) =
            active.lock().await.iter().map(|(a, (_, secret))| (*a, secret.clone())).unzip();
        if ids.is_empty() {
            continue;
        }
        let req = pb::HeartbeatRequest {
            worker_id: me.id,
            attempt_ids: ids,
            attempt_secrets: secrets,
            worker_secret: me.credential.clone(),
        };
        match client.heartbeat(req).await {
            Ok(r) => {
                let map = active.lock().await;
                for a in r.into_inner().abandon_attempt_ids {
                    if let Some((flag, _)) = map.get(&a) {
                        tracing::info!("abandoning attempt {a} (lease lost or sweep cancelled)");
                        flag.store(true, Ordering::Relaxed);
                    }
                }
            }
            Err(e) => tracing::debug!("heartbeat failed: {e}"),
        }
    }
}

enum SlotEnd {
    Shutdown,
    Idle,
    Disconnected,
}

async fn slot_loop(
    mut client: Client,
    me: Me,
    cfg: WorkerConfig,
    active: Active,
    report: Arc<Mutex<WorkerReport>>,
    last_work: Arc<Mutex<Instant>>,
    (mut shutdown, hand_back): (watch::Receiver<bool>, Arc<AtomicBool>),
) -> SlotEnd {
    let mut idle_wait = Duration::from_millis(50);
    let mut storage_wait = Duration::from_millis(500);
    loop {
        if *shutdown.borrow() {
            return SlotEnd::Shutdown;
        }
        let req = pb::LeaseJobRequest { worker_id: me.id, worker_secret: me.credential.clone() };
        let reply = match client.lease_job(req).await {
            Ok(r) => r.into_inner(),
            // The coordinator cannot write its data directory (disk full):
            // it leases nothing until it can, and says so. Wait and ask again.
            Err(e) if e.code() == tonic::Code::Unavailable && e.message().starts_with("storage") => {
                tracing::warn!("lease refused: {}; asking again in {storage_wait:?}", e.message());
                if let Some(t) = cfg.idle_timeout
                    && last_work.lock().await.elapsed() > t
                {
                    return SlotEnd::Idle;
                }
                if wait_or_shutdown(&mut shutdown, storage_wait).await {
                    return SlotEnd::Shutdown;
                }
                storage_wait = (storage_wait * 2).min(Duration::from_secs(5));
                continue;
            }
            Err(e) => {
                tracing::warn!("lease failed: {e}");
                return SlotEnd::Disconnected;
            }
        };
        let Some(job) = reply.job else {
            if let Some(t) = cfg.idle_timeout
                && last_work.lock().await.elapsed() > t
            {
                return SlotEnd::Idle;
            }
            if wait_or_shutdown(&mut shutdown, idle_wait).await {
                return SlotEnd::Shutdown;
            }
            idle_wait = (idle_wait * 2).min(Duration::from_secs(1));
            continue;
        };
        idle_wait = Duration::from_millis(50);
        storage_wait = Duration::from_millis(500);
        let attempt = Attempt { id: reply.attempt_id, secret: reply.attempt_secret };
        tracing::info!("attempt {attempt}: leased job {} (seed {})", job.job_id, job.seed);
        let abandon = Arc::new(AtomicBool::new(false));
        active.lock().await.insert(attempt.id, (abandon.clone(), attempt.secret.clone()));
        let resume = (!reply.checkpoint.is_empty()).then_some(Resume {
            checkpoint: reply.checkpoint,
            seq: reply.resume_seq,
            sample: reply.resume_sample,
        });
        let opts = JobOptions {
            chunk_samples: cfg.chunk_samples,
            checkpoint_interval: cfg.checkpoint_interval,
            hand_back: hand_back.clone(),
            fault_alter_sample: cfg.fault_alter_sample,
        };
        let outcome = run_job(&mut client, (&me, &attempt), &job, abandon, opts, resume).await;
        active.lock().await.remove(&attempt.id);
        *last_work.lock().await = Instant::now();
        let mut r = report.lock().await;
        match outcome {
            JobOutcome::Done { overhead, busy } => {
                r.jobs_done += 1;
                r.overhead_seconds += overhead;
                r.busy_seconds += busy;
            }
            JobOutcome::Failed => r.jobs_failed += 1,
            JobOutcome::Abandoned | JobOutcome::HandedBack => {}
            JobOutcome::Disconnected => return SlotEnd::Disconnected,
        }
    }
}

enum JobOutcome {
    Done {
        overhead: f64,
        busy: f64,
    },
    Failed,
    Abandoned,
    /// Stopped at a checkpoint and handed back (SIGTERM).
    HandedBack,
    Disconnected,
}

struct EngineResult {
    summary: granflux_engine::RunSummary,
    overlaps: u64,
    wall: f64,
    overhead: f64,
    digest: [u8; wire::SAMPLES_DIGEST_BYTES],
}

/// Where a re-leased job resumes: the coordinator's stored checkpoint.
struct Resume {
    checkpoint: Vec<u8>,
    seq: u64,
    sample: u64,
}

#[derive(Clone)]
struct JobOptions {
    chunk_samples: usize,
    checkpoint_interval: Option<Duration>,
    /// Set when the worker is told to stop now (SIGTERM).
    hand_back: Arc<AtomicBool>,
    /// [`WorkerConfig::fault_alter_sample`].
    fault_alter_sample: bool,
}

/// A batch of samples for the uploader, with the checkpoint taken right
/// after its last sample (if one is due).
struct Batch {
    samples: Vec<Sample>,
    checkpoint: Vec<u8>,
}

/// The engine-thread side of a job: buffers samples into chunks, sends a
/// chunk early with a checkpoint when one is due, stops when abandoned or
/// when the uploader has gone.
struct ChunkObserver {
    tx: tokio::sync::mpsc::Sender<Batch>,
    buf: Vec<Sample>,
    chunk_samples: usize,
    abandon: Arc<AtomicBool>,
    overhead: Duration,
    checkpoint_interval: Option<Duration>,
    last_checkpoint: Instant,
    closed: bool,
    hand_back: Arc<AtomicBool>,
    /// The final checkpoint went (handing back): stop at the next sample.
    handed_back: bool,
    /// The digest of every sample computed, sent with the completion.
    digest: wire::SampleDigest,
    /// The test-only fault ([`WorkerConfig::fault_alter_sample`]) and the
    /// samples seen so far.
    fault_alter_sample: bool,
    seen: u64,
}

impl ChunkObserver {
    fn send(&mut self, checkpoint: Vec<u8>) -> bool {
        let t = Instant::now();
        let samples = std::mem::replace(&mut self.buf, Vec::with_capacity(self.chunk_samples));
        let ok = self.tx.blocking_send(Batch { samples, checkpoint }).is_ok();
        self.overhead += t.elapsed();
        self.closed |= !ok;
        ok
    }
}

impl granflux_engine::Observer for ChunkObserver {
    fn on_sample(&mut self, s: &Sample) -> ControlFlow<()> {
        if self.closed || self.handed_back || self.abandon.load(Ordering::Relaxed) {
            return ControlFlow::Break(());
        }
        // Handing back without checkpoints: stop at once (the next attempt
        // starts from zero).
        if self.checkpoint_interval.is_none() && self.hand_back.load(Ordering::Relaxed) {
            return ControlFlow::Break(());
        }
        // A full buffer goes when the next sample arrives, so a checkpoint
        // offered right after a chunk's last sample can still travel with it.
        if self.buf.len() >= self.chunk_samples && !self.send(Vec::new()) {
            return ControlFlow::Break(());
        }
        let mut s = *s;
        if self.fault_alter_sample && self.seen == 1 {
            s.w_re = f64::from_bits(s.w_re.to_bits() ^ 1);
        }
        self.seen += 1;
        self.buf.push(s);
        self.digest.push(&s);
        ControlFlow::Continue(())
    }

    fn checkpoint(&mut self, _samples_emitted: u64, checkpoint: &granflux_engine::Checkpoint) {
        // A checkpoint travels with the chunk that ends at it; with an empty
        // buffer (a chunk just went) the next one is taken instead.
        let Some(every) = self.checkpoint_interval else { return };
        let final_one = self.hand_back.load(Ordering::Relaxed);
        if self.closed || self.buf.is_empty() || (self.last_checkpoint.elapsed() < every && !final_one) {
            return;
        }
        let bytes = checkpoint.to_bytes();
        if bytes.len() > wire::MAX_CHECKPOINT_BYTES {
            // Too big to send: hand back without one.
            self.handed_back |= final_one;
            return;
        }
        self.last_checkpoint = Instant::now();
        self.send(bytes);
        self.handed_back |= final_one;
    }
}

async fn run_job(
    client: &mut Client,
    (me, attempt): (&Me, &Attempt),
    job: &pb::JobSpec,
    abandon: Arc<AtomicBool>,
    opts: JobOptions,
    resume: Option<Resume>,
) -> JobOutcome {
    let spec = match wire::spec_from_pb(job) {
        Ok(s) => s,
        Err(e) => return fail(client, attempt, format!("bad job specification: {e}"), false).await,
    };
    let chunk_samples = opts.chunk_samples.clamp(1, wire::MAX_CHUNK_SAMPLES);
    // A checkpoint that does not decode, or does not resume where the
    // coordinator says, fails the attempt; the coordinator then drops it and
    // the next attempt starts from zero.
    let checkpoint = match &resume {
        None => None,
        Some(r) => match granflux_engine::Checkpoint::from_bytes(&r.checkpoint) {
            Ok(c) if c.samples_emitted() == r.sample => Some(c),
            Ok(c) => {
                let msg = format!("checkpoint resumes at sample {}, lease says {}", c.samples_emitted(), r.sample);
                return fail(client, attempt, msg, true).await;
            }
            Err(e) => return fail(client, attempt, format!("checkpoint: {e}"), true).await,
        },
    };
    let (first_seq, first_sample) = resume.as_ref().map_or((0, 0), |r| (r.seq, r.sample));
    if first_sample > 0 {
        tracing::info!("attempt {attempt}: resuming job {} at sample {first_sample}", job.job_id);
    }
    let (tx, rx) = tokio::sync::mpsc::channel::<Batch>(4);
    let abandon2 = abandon.clone();
    let hand_back = opts.hand_back.clone();
    let engine_task = tokio::task::spawn_blocking(move || -> Result<EngineResult, EngineError> {
        let started = Instant::now();
        let mut engine = spec.build_engine()?;
        let plan = spec.plan();
        let mut observer = ChunkObserver {
            tx,
            buf: Vec::with_capacity(chunk_samples),
            chunk_samples,
            abandon: abandon2,
            overhead: Duration::ZERO,
            checkpoint_interval: opts.checkpoint_interval,
            last_checkpoint: Instant::now(),
            closed: false,
            hand_back: opts.hand_back.clone(),
            handed_back: false,
            digest: wire::SampleDigest::new(),
            fault_alter_sample: opts.fault_alter_sample,
            seen: 0,
        };
        // Offer checkpoints about once per chunk; the observer keeps one per
        // checkpoint interval.
        let every = if opts.checkpoint_interval.is_some() { chunk_samples as u64 } else { 0 };
        let summary = match &checkpoint {
            None => granflux_engine::run_checkpointed(&mut engine, &plan, every, &mut observer)?,
            Some(c) => granflux_engine::resume(&mut engine, &plan, every, c, &mut observer)?,
        };
        if !observer.buf.is_empty() && !summary.stopped_early {
            observer.send(Vec::new());
        }
        Ok(EngineResult {
            summary,
            overlaps: engine.overlaps(),
            wall: started.elapsed().as_secs_f64(),
            overhead: observer.overhead.as_secs_f64(),
            digest: observer.digest.finish(),
        })
    });
    let mut upload_client = client.clone();
    let upload = upload_client.upload_chunks(chunk_stream(attempt.clone(), first_seq, first_sample, rx));
    let (upload, engine) = tokio::join!(upload, engine_task);
    if abandon.load(Ordering::Relaxed) {
        return JobOutcome::Abandoned;
    }
    if hand_back.load(Ordering::Relaxed)
        && engine.as_ref().is_ok_and(|r| r.as_ref().is_ok_and(|r| r.summary.stopped_early))
    {
        if let Err(status) = &upload {
            tracing::warn!("attempt {attempt}: the last chunks were not stored ({status}); handing back anyway");
        }
        let req = pb::FailJobRequest {
            attempt_id: attempt.id,
            attempt_secret: attempt.secret.clone(),
            message: "worker stopping (SIGTERM)".into(),
            retryable: true,
            hand_back: true,
            worker_id: me.id,
            worker_secret: me.credential.clone(),
        };
        return match client.fail_job(req).await {
            Ok(_) => {
                tracing::info!("attempt {attempt}: handed back to the coordinator");
                JobOutcome::HandedBack
            }
            Err(status) if is_transport(&status) => JobOutcome::Disconnected,
            Err(status) => {
                tracing::warn!("attempt {attempt}: hand-back refused: {status}");
                JobOutcome::HandedBack
            }
        };
    }
    let result = match engine {
        Ok(Ok(r)) => r,
        Ok(Err(e)) => {
            // Bad parameters, a failed placement and an inelastic collapse or
            // lost homogeneity repeat with the same seed: not retried.
            return fail(client, attempt, e.to_string(), e.retryable()).await;
        }
        Err(e) => return fail(client, attempt, format!("engine thread panicked: {e}"), true).await,
    };
    let upload = match upload {
        Ok(u) => u.into_inner(),
        Err(status) if is_transport(&status) => return JobOutcome::Disconnected,
        Err(status) if lease_gone(&status) => return abandoned(attempt, &status),
        Err(status) => return fail(client, attempt, format!("upload refused: {}", status.message()), true).await,
    };
    let req = pb::CompleteJobRequest {
        attempt_id: attempt.id,
        attempt_secret: attempt.secret.clone(),
        samples: result.summary.samples,
        chunks: upload.chunks_accepted,
        wall_seconds: result.wall,
        collisions: result.summary.collisions,
        tau_relax: result.summary.tau_relax,
        relax_collisions: result.summary.relax_collisions,
        momentum_max: result.summary.momentum_max,
        overlaps: result.overlaps,
        overhead_seconds: result.overhead,
        resumed_from_sample: first_sample,
        samples_sha256: result.digest.to_vec(),
    };
    match client.complete_job(req).await {
        Ok(_) => {
            tracing::info!(
                "attempt {attempt}: job {} completed ({} samples, {:.1} s)",
                job.job_id,
                result.summary.samples,
                result.wall
            );
            JobOutcome::Done { overhead: result.overhead, busy: result.wall }
        }
        Err(status) if is_transport(&status) => JobOutcome::Disconnected,
        Err(status) if lease_gone(&status) => abandoned(attempt, &status),
        // A refused completion (e.g. the coordinator could not store the
        // run) is reported as a retryable failure, so the job is tried
        // again and, after too many attempts, fails with this message.
        Err(status) => fail(client, attempt, format!("completion refused: {}", status.message()), true).await,
    }
}

/// The chunks of one attempt as a request stream, numbered from `first_seq`
/// (0, or the resume point's) and starting at sample `first_sample`.
fn chunk_stream(
    attempt: Attempt,
    first_seq: u64,
    first_sample: u64,
    rx: tokio::sync::mpsc::Receiver<Batch>,
) -> impl tokio_stream::Stream<Item = pb::Chunk> + Send + 'static {
    use tokio_stream::StreamExt;
    let (mut seq, mut first) = (first_seq, first_sample);
    tokio_stream::wrappers::ReceiverStream::new(rx).map(move |batch| {
        let mut c = wire::chunk_from_samples(attempt.id, &attempt.secret, seq, first, &batch.samples);
        c.checkpoint = batch.checkpoint;
        seq += 1;
        first += batch.samples.len() as u64;
        c
    })
}

fn is_transport(status: &tonic::Status) -> bool {
    matches!(status.code(), tonic::Code::Unavailable | tonic::Code::Unknown | tonic::Code::Cancelled)
}

/// The coordinator no longer leases the attempt to us: its sweep was
/// cancelled or its lease expired (and the job went to another attempt).
/// Nothing to report back: the coordinator refuses a failure of an attempt
/// without a lease too.
fn lease_gone(status: &tonic::Status) -> bool {
    status.code() == tonic::Code::FailedPrecondition && status.message().contains("holds no lease")
}

/// An attempt whose lease went away (an ordinary cancel among them): logged
/// as information, not as a failure.
fn abandoned(attempt: &Attempt, status: &tonic::Status) -> JobOutcome {
    tracing::info!("abandoning attempt {attempt}: {}", status.message());
    JobOutcome::Abandoned
}

async fn fail(client: &mut Client, attempt: &Attempt, message: String, retryable: bool) -> JobOutcome {
    tracing::warn!("attempt {attempt} failed: {message}");
    let req = pb::FailJobRequest {
        attempt_id: attempt.id,
        attempt_secret: attempt.secret.clone(),
        message,
        retryable,
        hand_back: false,
        ..Default::default()
    };
    match client.fail_job(req).await {
        Ok(_) => JobOutcome::Failed,
        Err(status) if is_transport(&status) => JobOutcome::Disconnected,
        Err(_) => JobOutcome::Failed,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unreachable_coordinator_is_warned_about_once_a_minute_into_each_outage() {
        let t0 = Instant::now();
        let at = |s: u64| t0 + Duration::from_secs(s);
        let mut o = Outage::default();
        assert!(!o.failed(at(0)) && !o.failed(at(30)) && !o.failed(at(59)));
        assert!(o.failed(at(60)), "due a minute after the first failure");
        assert!(!o.failed(at(61)) && !o.failed(at(600)), "once per outage");
        o.reached();
        assert!(!o.failed(at(700)) && !o.failed(at(759)));
        assert!(o.failed(at(760)), "a new outage warns again");
        let text = unreachable_warning("http://nowhere:7070", t0);
        assert!(text.contains("http://nowhere:7070") && text.contains("is the URL right?"), "{text}");
    }
}
