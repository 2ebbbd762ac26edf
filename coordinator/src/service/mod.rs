//! The gRPC services (`Sweeps`, `Workers`) around the scheduler and the
//! store. Protobuf types are converted here (through `granflux_proto::wire`)
//! and only here; errors become `tonic::Status` here and only here.
//!
//! - this file: the configuration, the in-memory state, its rebuild from
//!   the store at start-up, lease expiry, the storage pause;
//! - `analysis.rs`: point analysis, target decisions, the end of a sweep (the
//!   rules are pure: `crate::lifecycle`, `crate::target`, `crate::sched`);
//! - `sweep_calls.rs`: submit, status, list, cancel and retry of sweeps
//!   (the user calls behind `sweeps_api.rs`);
//! - `status.rs`: what users see of a sweep;
//! - `sweeps_api.rs`, `workers_api.rs`: the two tonic services.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use granflux_format::RunSpec;
use granflux_proto::v1 as pb;
use granflux_proto::wire;
use tokio::sync::{Mutex, Notify};
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status, Streaming};

use crate::CoordinatorError;
use crate::data;
use crate::ids::{AttemptId, JobId, PointId, SweepId, WorkerId};
use crate::lifecycle::{self, AttemptState, JobStatus, SweepFacts, SweepState};
use crate::pause::{PROBE_EVERY_MS, Paused, StoragePause};
use crate::sched::{
    Check, ChunkVerdict, Distrusted, JobState, Refusal, Resume, Retry, RunOutcome, SchedConfig, Scheduler, Secret,
};
use crate::spot_check::Produced;
use crate::store::CheckCounts;
use crate::store::Store;
use crate::sweep::{AnalysisSettings, GroupKey, SweepLimits, job_seed, parse_sweep_limited};
mod analysis;
mod status;
mod sweep_calls;
mod sweeps_api;
mod workers_api;

use sweep_calls::cancelled_unanalysed;

use crate::target::{
    Decision, Design, GroupPoint, Target, TargetState, design, estimate, group_decision, point_decision, run_cost,
};
use status::{status_of, sweep_state};

/// Coordinator settings.
#[derive(Debug, Clone)]
pub struct CoordinatorConfig {
    /// Lease timeout and retries.
    pub sched: SchedConfig,
    /// Interval workers are asked to heartbeat at.
    pub heartbeat_interval: Duration,
    /// Git revision recorded in the run files.
    pub git_revision: String,
    /// Shared secret every call must carry (none: no check); with
    /// `worker_token`, only the `Sweeps` service's calls.
    pub token: Option<granflux_proto::auth::Token>,
    /// A separate token for the `Workers` service (register, lease, upload,
    /// complete, fail, heartbeat); none: `token` admits both services.
    pub worker_token: Option<granflux_proto::auth::Token>,
    /// PEM certificate chain and private key for TLS (none: plain HTTP/2).
    pub tls: Option<(Vec<u8>, Vec<u8>)>,
    /// What one sweep may ask to compute and store.
    pub limits: SweepLimits,
    /// Whether jobs selected by their sweep's `verify_fraction` are
    /// re-run on a second worker and compared bit for bit. `granflux run`
    /// with one local worker turns this off (no second worker will ever
    /// come): the selected jobs are recorded as `skipped`.
    pub spot_checks: bool,
}

impl CoordinatorConfig {
    /// The interval workers are told to heartbeat at: the configured one,
    /// but at most a third of the lease timeout, so that two heartbeats may
    /// be lost or late before a live worker's lease expires. (Before
    /// 2026-12-16 a `--lease-timeout 2` kept the 3 s default: leases then
    /// lived only as long as chunks kept coming, and on a loaded machine a
    /// live worker's job burnt its five attempts; seen in the flake census.)
    pub fn heartbeat_interval_for_workers(&self) -> Duration {
        let third = Duration::from_millis(self.sched.lease_timeout_ms / 3);
        self.heartbeat_interval.min(third).max(Duration::from_millis(100))
    }
}

impl Default for CoordinatorConfig {
    fn default() -> Self {
        CoordinatorConfig {
            sched: SchedConfig::default(),
            heartbeat_interval: Duration::from_secs(3),
            git_revision: "unknown".into(),
            token: None,
            worker_token: None,
            tls: None,
            limits: SweepLimits::default(),
            spot_checks: true,
        }
    }
}

#[derive(Debug, Clone)]
struct JobInfo {
    sweep: SweepId,
    point: PointId,
    replica: u32,
    spec: RunSpec,
    /// A run of it was quarantined: its next run file takes a name of its
    /// own (the quarantined file stays where it is).
    quarantined: bool,
}

#[derive(Debug, Clone)]
struct PointInfo {
    sweep: SweepId,
    spec: RunSpec,
    settings: AnalysisSettings,
    group_key: String,
    /// The same key, typed.
    group: GroupKey,
    jobs: Vec<JobId>,
    analyzed: bool,
    /// Runs in the last stored analysis.
    analyzed_runs: u32,
    target: Option<Target>,
    target_state: Option<TargetState>,
    /// The target quantity's (value, err) at the last analysis.
    progress: Option<(f64, f64)>,
}

#[derive(Debug, Clone)]
struct SweepInfo {
    name: String,
    seed: u64,
    force: bool,
    created_at: i64,
    cancelled: bool,
    expected_samples: u64,
    samples_received: u64,
    pending_analyses: u64,
    /// (ms, cumulative collisions, cumulative samples) for rates.
    history: VecDeque<(u64, u64, u64)>,
    collisions_received: u64,
    recent_errors: VecDeque<String>,
    /// Groups whose N -> infinity extrapolation is stored.
    extrapolated: std::collections::BTreeSet<String>,
    /// The fraction of its jobs spot-checked.
    verify_fraction: f64,
    /// Its spot checks' figures.
    checks: CheckCounts,
}

#[derive(Debug, Default)]
struct State {
    sched: Scheduler,
    jobs: HashMap<JobId, JobInfo>,
    points: BTreeMap<PointId, PointInfo>,
    sweeps: BTreeMap<SweepId, SweepInfo>,
    /// Last cumulative collision count seen per attempt.
    attempt_collisions: HashMap<AttemptId, u64>,
    /// Per (sweep, group) with a c_inf target: the group's run count at its
    /// last decision (a decision is taken once per round).
    group_decided: HashMap<(SweepId, String), u64>,
    /// The newest checkpoint file (relative path) of each unfinished job.
    checkpoint_files: HashMap<JobId, String>,
    /// Completions whose job row is still being stored, per point.
    completing: HashMap<PointId, u32>,
}

/// A fresh secret (an attempt's or a worker's credential): 128 bits from
/// the thread's CSPRNG (ChaCha, seeded by the operating system), so no
/// caller can guess one from the ids or from other secrets.
fn fresh_secret() -> Secret {
    Secret(rand::random())
}

/// A refusal of the scheduler as the caller sees it: nothing changed,
/// FAILED_PRECONDITION with the reason.
fn refused(r: Refusal) -> Status {
    Status::failed_precondition(r.to_string())
}

impl State {
    /// Takes back from the job's sweep the samples an attempt had stored
    /// (`sent`, counted in `samples_received` as they came) that the job's
    /// next attempt will send again: all of them but those before the
    /// job's resume point, when it keeps one. Call it after the scheduler
    /// has ended the attempt (so the resume point is the one in force).
    fn uncount_resent(&mut self, job: JobId, sent: u64) {
        let kept = self.sched.job(job).and_then(|e| e.resume).map_or(0, |r| r.samples);
        let Some(sweep) = self.jobs.get(&job).map(|i| i.sweep) else { return };
        if let Some(s) = self.sweeps.get_mut(&sweep) {
            s.samples_received = s.samples_received.saturating_sub(sent.saturating_sub(kept));
        }
    }

    /// Refuses a call for an attempt that is not leased, or whose caller
    /// does not show the attempt's secret (the lease and its secret exist
    /// only together, so there is no moment when a lease lacks one).
    fn check_holder(&self, attempt: AttemptId, secret: &[u8]) -> Result<&crate::sched::Lease, Status> {
        self.sched.holder(attempt, secret).map_err(refused)
    }

    /// Finds the `odd` workers odd ([`Scheduler::distrust`]) and applies
    /// it to the service's view: the samples of the runs taken back
    /// uncounted, their points to be analysed again once re-run, their
    /// runs counted as quarantined, their next run files named apart.
    fn distrust(&mut self, odd: &[WorkerId]) -> Distrusted {
        let cancelled: std::collections::BTreeSet<SweepId> =
            self.sweeps.iter().filter(|(_, s)| s.cancelled).map(|(id, _)| *id).collect();
        let sent = self.sched.lease_samples();
        let mut all = Distrusted::default();
        for w in odd {
            let d = self.sched.distrust(*w, &cancelled);
            all.requeued.extend(d.requeued);
            all.withdrawn.extend(d.withdrawn);
            all.leases.extend(d.leases);
        }
        for &(a, j, checks) in &all.leases {
            self.attempt_collisions.remove(&a);
            if !checks {
                self.uncount_resent(j, sent.get(&a).copied().unwrap_or(0));
            }
        }
        for (jobs, requeued) in [(&all.requeued, true), (&all.withdrawn, false)] {
            for j in jobs {
                let Some(info) = self.jobs.get_mut(j) else { continue };
                info.quarantined = true;
                let (sweep, point, n) = (info.sweep, info.point, info.spec.plan().n_samples());
                if requeued && let Some(p) = self.points.get_mut(&point) {
                    p.analyzed = false;
                }
                if let Some(s) = self.sweeps.get_mut(&sweep) {
                    s.samples_received = s.samples_received.saturating_sub(n);
                    s.checks.quarantined += 1;
                }
            }
        }
        all
    }

    /// Refuses a call naming a worker id without that worker's credential.
    fn check_worker(&self, worker: WorkerId, credential: &[u8]) -> Result<(), Status> {
        self.sched.check_worker(worker, credential).map_err(refused)
    }
}

struct Inner {
    store: Store,
    state: Mutex<State>,
    cfg: CoordinatorConfig,
    started: Instant,
    changed: Notify,
    /// Leasing paused while the data directory cannot be written (a plain
    /// lock: taken briefly, never across an await).
    pause: std::sync::Mutex<StoragePause>,
}

/// The coordinator: cheap to clone, shared by both services.
#[derive(Clone)]
pub(crate) struct Coordinator {
    inner: Arc<Inner>,
}

fn unix_now() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs() as i64).unwrap_or(0)
}

impl Coordinator {
    /// Opens the store and rebuilds the in-memory state from it: unfinished
    /// jobs are queued again, finished points not yet analysed are analysed.
    pub(crate) async fn open(store: Store, cfg: CoordinatorConfig) -> Result<Self, CoordinatorError> {
        crate::metrics::register();
        // No attempt survives a restart: their chunks are superseded.
        let abandoned = store.abandon_running_attempts(unix_now()).await?;
        // Their chunks are superseded, except those before an unfinished
        // job's checkpoint: its next attempt resumes after them.
        store.delete_unresumable_chunks().await?;
        let keep = store.referenced_files().await?;
        for sub in ["chunks", "checkpoints"] {
            data::remove_unreferenced(store.dir(), sub, &keep);
        }
        let mut state = State { sched: Scheduler::new(cfg.sched, store.max_attempt_id().await?), ..Default::default() };
        let check_counts = store.check_counts().await?;
        for s in store.sweeps().await? {
            let extrapolated = store.extrapolations(s.id).await?.into_iter().map(|(k, _)| k).collect();
            state.sweeps.insert(
                s.id,
                SweepInfo {
                    name: s.name,
                    seed: s.seed,
                    force: s.force,
                    created_at: s.created_at,
                    cancelled: s.state == SweepState::Cancelled,
                    expected_samples: 0,
                    samples_received: 0,
                    pending_analyses: 0,
                    history: VecDeque::new(),
                    collisions_received: 0,
                    recent_errors: VecDeque::new(),
                    extrapolated,
                    verify_fraction: s.verify_fraction,
                    checks: check_counts.get(&s.id).copied().unwrap_or_default(),
                },
            );
        }
        for p in store.points(None).await? {
            state.points.insert(
                p.id,
                PointInfo {
                    sweep: p.sweep,
                    spec: p.spec,
                    settings: p.settings,
                    group: p.group_key.parse()?,
                    group_key: p.group_key,
                    jobs: Vec::new(),
                    // A target still running is re-decided from a fresh
                    // analysis (the process may have died between storing
                    // the analysis and queueing the runs it asked for).
                    analyzed: (p.analysis.is_some() || p.analysis_error.is_some())
                        && p.target_state != Some(TargetState::Running),
                    analyzed_runs: p.analysis.as_ref().map_or(0, |a| a.report.n_runs) as u32,
                    target: p.target,
                    target_state: p.target_state,
                    progress: match (p.target, &p.analysis) {
                        (Some(t), Some(a)) if !t.quantity.is_group() => Some(estimate(&a.report, t.quantity)),
                        _ => None,
                    },
                },
            );
        }
        // What is recovered, for the start-up log line.
        let (mut jobs_done, mut jobs_queued, mut jobs_resuming) = (0u64, 0u64, 0u64);
        let expired = store.expired_attempts().await?;
        let mut disputes = store.open_disputes().await?;
        let quarantined = store.jobs_with_quarantined_runs().await?;
        for j in store.jobs(None).await? {
            let Some(point) = state.points.get_mut(&j.point) else { continue };
            point.jobs.push(j.id);
            let mut spec = point.spec.clone();
            spec.seed = j.seed;
            let n_samples = spec.plan().n_samples();
            let js = lifecycle::job_state_on_restart(j.state);
            jobs_done += u64::from(js == JobState::Done);
            jobs_queued += u64::from(js == JobState::Queued);
            jobs_resuming += u64::from(js == JobState::Queued && j.checkpoint.is_some());
            if let Some(s) = state.sweeps.get_mut(&j.sweep) {
                s.expected_samples += n_samples;
                if js == JobState::Done {
                    s.samples_received += n_samples;
                }
            }
            state.sched.add_job(j.id, j.sweep, j.point, js, j.attempts);
            // Its expiries count apart from its failed attempts.
            state.sched.set_expiries(j.id, expired.get(&j.id).copied().unwrap_or(0));
            if js == JobState::Queued
                && let Some((resume, path)) = j.checkpoint.clone()
            {
                state.sched.set_resume(j.id, Some(resume));
                state.checkpoint_files.insert(j.id, path);
                // The samples before the checkpoint are kept (its next
                // attempt resumes after them): they count as received.
                if let Some(s) = state.sweeps.get_mut(&j.sweep) {
                    s.samples_received += resume.samples;
                }
            }
            // Its spot check: who produced its run, a check still to run
            // (not for a cancelled sweep's job), the disputed runs its next
            // run is compared with.
            let cancelled = state.sweeps.get(&j.sweep).is_none_or(|s| s.cancelled);
            let pending =
                match (j.check, j.run_worker, j.samples_sha256.as_deref().and_then(crate::spot_check::from_hex)) {
                    (Some(lifecycle::CheckState::Pending), Some(worker), Some(digest)) if !cancelled => {
                        Check::Pending(Produced { worker, digest })
                    }
                    _ => Check::None,
                };
            state.sched.set_check_facts(j.id, j.run_worker, pending, disputes.remove(&j.id).unwrap_or_default());
            let quarantined = quarantined.contains(&j.id);
            state.jobs.insert(j.id, JobInfo { sweep: j.sweep, point: j.point, replica: j.replica, spec, quarantined });
        }
        let coordinator = Coordinator {
            inner: Arc::new(Inner {
                store,
                state: Mutex::new(state),
                cfg,
                started: Instant::now(),
                changed: Notify::new(),
                pause: Default::default(),
            }),
        };
        let to_analyze: Vec<PointId> = {
            let st = coordinator.inner.state.lock().await;
            st.points
                .iter()
                .filter(|(id, p)| !p.analyzed && st.sched.point_done(**id) && !p.jobs.is_empty())
                .map(|(id, _)| *id)
                .chain(cancelled_unanalysed(&st))
                .collect()
        };
        {
            let st = coordinator.inner.state.lock().await;
            let running = st.sweeps.keys().filter(|id| sweep_state(&st, **id) == SweepState::Running).count();
            if st.sweeps.is_empty() {
                tracing::info!("data directory {}: nothing stored yet", coordinator.inner.store.dir().display());
            } else {
                tracing::info!(
                    "recovered from {}: {} sweeps ({running} running), {} jobs ({jobs_done} done, {jobs_queued} \
                     queued, {jobs_resuming} of them resuming from a checkpoint), {abandoned} attempts of the last \
                     process abandoned (their jobs queued again), {} points to analyse",
                    coordinator.inner.store.dir().display(),
                    st.sweeps.len(),
                    st.jobs.len(),
                    to_analyze.len()
                );
            }
        }
        for p in to_analyze {
            coordinator.schedule_analysis(p).await;
        }
        Ok(coordinator)
    }

    fn now_ms(&self) -> u64 {
        self.inner.started.elapsed().as_millis() as u64
    }

    /// Expires overdue leases (called periodically), and while leasing is
    /// paused for storage, probes whether the data directory can be written
    /// again (every [`PROBE_EVERY_MS`]). Leases that expire while paused do
    /// not count toward their jobs' limits.
    pub(crate) async fn tick(&self) -> Result<(), CoordinatorError> {
        self.probe_storage_if_due().await;
        let now = self.now_ms();
        let paused = self.storage_paused().is_some();
        let silent = self.inner.state.lock().await.sched.forget_silent_workers(now);
        for (worker, host) in silent {
            tracing::info!(
                "worker {worker} (host {}) left: no call within the lease timeout ({:.1} s); its leases expire, \
                 it counts again if it calls in",
                if host.is_empty() { "unknown" } else { &host },
                self.inner.cfg.sched.lease_timeout_ms as f64 / 1000.0
            );
        }
        let checks_expired = self.inner.state.lock().await.sched.expire_checks(now);
        for (a, j) in checks_expired {
            tracing::warn!(
                "job {j}: spot check attempt {a} expired (no heartbeat); the check waits for a worker again"
            );
            self.inner.state.lock().await.attempt_collisions.remove(&a);
            let files = self
                .inner
                .store
                .end_check_attempt((a, j), AttemptState::Expired, false, unix_now())
                .await
                .map_err(|e| self.storage_failed(e))?;
            data::remove_files(self.inner.store.dir(), &files);
            data::remove_chunks(self.inner.store.dir(), a);
        }
        let expired = {
            let mut st = self.inner.state.lock().await;
            let sent = st.sched.lease_samples();
            let expired: Vec<(AttemptId, JobId, Option<Retry>)> = if paused {
                st.sched.expire_uncounted(now).into_iter().map(|(a, j)| (a, j, None)).collect()
            } else {
                st.sched.expire(now).into_iter().map(|(a, j, r)| (a, j, Some(r))).collect()
            };
            for (a, j, retry) in &expired {
                st.uncount_resent(*j, sent.get(a).copied().unwrap_or(0));
                st.attempt_collisions.remove(a);
                let sweep = st.jobs[j].sweep;
                let expiries = st.sched.job(*j).map_or(0, |e| e.expiries);
                let msg = match retry {
                    Some(Retry::Requeued) => format!(
                        "job {j}: lease of attempt {a} expired (no heartbeat): expiry {expiries} of at most {}; \
                         queued again, not counted as a failed attempt",
                        self.inner.cfg.sched.max_expiries
                    ),
                    Some(Retry::GaveUp) => format!(
                        "job {j}: lease of attempt {a} expired (no heartbeat): {expiries} expiries reached \
                         --max-expiries {}: the job is failed",
                        self.inner.cfg.sched.max_expiries
                    ),
                    None => format!(
                        "job {j}: lease of attempt {a} expired while the data directory could not be written; \
                         not counted as an attempt"
                    ),
                };
                tracing::warn!("{msg}");
                if let Some(s) = st.sweeps.get_mut(&sweep) {
                    push_error(s, msg);
                }
            }
            expired
        };
        for (a, j, retry) in expired {
            let stored = match retry {
                Some(retry) => {
                    let job_state = lifecycle::job_status_after(retry);
                    let r = self
                        .inner
                        .store
                        .end_attempt(a, AttemptState::Expired, j, job_state, Some("lease expired"), unix_now())
                        .await;
                    if retry == Retry::GaveUp {
                        metrics::counter!(crate::metrics::JOBS_FAILED).increment(1);
                        let point = self.inner.state.lock().await.jobs[&j].point;
                        self.finish_sweep_if_done(point).await;
                    }
                    r
                }
                None => {
                    let attempts = self.inner.state.lock().await.sched.job(j).map_or(0, |e| e.attempts_run());
                    let note = "lease expired while the data directory could not be written; not counted";
                    self.inner.store.hand_back(a, j, attempts, note, unix_now()).await
                }
            };
            // The in-memory state is the one in force; a restart re-derives
            // the rows (a job stored as running is queued again).
            stored.map_err(|e| self.storage_failed(e))?;
        }
        self.inner.changed.notify_waiters();
        Ok(())
    }

    /// Why leasing is paused (the data directory cannot be written), if it is.
    pub(crate) fn storage_paused(&self) -> Option<Paused> {
        self.inner.pause.lock().unwrap_or_else(|e| e.into_inner()).paused().cloned()
    }

    /// Notes a failed write: an error saying the data directory cannot be
    /// written ([`CoordinatorError::cannot_write`]) pauses leasing, logged
    /// once. Returns the error, for `map_err`.
    pub(crate) fn storage_failed(&self, e: CoordinatorError) -> CoordinatorError {
        if e.cannot_write() {
            let newly =
                self.inner.pause.lock().unwrap_or_else(|p| p.into_inner()).write_failed(&e.to_string(), self.now_ms());
            if newly {
                tracing::warn!(
                    "storage: the data directory cannot be written ({e}); leasing paused, jobs stay queued; \
                     probing every {} s and resuming by itself",
                    PROBE_EVERY_MS / 1000
                );
                metrics::counter!(crate::metrics::STORAGE_PAUSES).increment(1);
            }
        }
        e
    }

    async fn probe_storage_if_due(&self) {
        let due = self.inner.pause.lock().unwrap_or_else(|e| e.into_inner()).probe_due(self.now_ms());
        if !due {
            return;
        }
        let probe = self.inner.store.probe_write().await;
        let mut pause = self.inner.pause.lock().unwrap_or_else(|e| e.into_inner());
        match probe {
            Ok(()) => {
                if let Some(ms) = pause.probe_succeeded(self.now_ms()) {
                    tracing::info!(
                        "storage: the data directory can be written again; leasing resumed after {:.1} s paused",
                        ms as f64 / 1000.0
                    );
                }
            }
            Err(e) => pause.probe_failed(&e.to_string(), self.now_ms()),
        }
    }
}

fn push_error(s: &mut SweepInfo, msg: String) {
    s.recent_errors.push_front(msg);
    s.recent_errors.truncate(5);
}

impl Scheduler {
    fn point_done_all(&self, p: &PointInfo) -> bool {
        p.jobs.iter().all(|j| self.job(*j).map(|e| e.state == JobState::Done).unwrap_or(false))
    }
}

fn job_spec_pb(job: JobId, info: &JobInfo) -> pb::JobSpec {
    let place = wire::JobPlace { job: job.0, sweep: info.sweep.0, point: info.point.0, replica: info.replica };
    wire::spec_to_pb(place, &info.spec)
}

/// Runs a call's body as a task of its own, so that a client vanishing
/// mid-call cannot cancel it half-way. hyper drops the future of a stream
/// whose client resets it (a worker killed with SIGKILL); dropped between
/// writing a chunk file and recording it, or between the scheduler's and the
/// database's view of a completion, the future would leave the data
/// directory inconsistent (an unrecorded file that nothing removes). A task
/// runs to the end whatever happens to the caller.
async fn detached<T: Send + 'static>(
    body: impl std::future::Future<Output = Result<T, Status>> + Send + 'static,
) -> Result<T, Status> {
    tokio::spawn(body).await.map_err(|e| Status::internal(format!("call task: {e}")))?
}

type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send + 'static>>;

#[cfg(test)]
mod heartbeat_tests {
    use super::*;

    #[test]
    fn workers_heartbeat_at_most_a_third_of_the_lease() {
        let with_lease = |ms| CoordinatorConfig {
            sched: SchedConfig { lease_timeout_ms: ms, ..Default::default() },
            ..Default::default()
        };
        // The default lease (15 s) keeps the configured 3 s.
        assert_eq!(with_lease(15_000).heartbeat_interval_for_workers(), Duration::from_secs(3));
        // A short lease shortens the heartbeat: 2 s -> 666 ms.
        assert_eq!(with_lease(2_000).heartbeat_interval_for_workers(), Duration::from_millis(666));
        // Never below the worker's own floor of 100 ms.
        assert_eq!(with_lease(60).heartbeat_interval_for_workers(), Duration::from_millis(100));
    }
}
