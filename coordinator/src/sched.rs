//! The job state machine: lease, heartbeat, expire, retry, complete, fail,
//! cancel. Plain functions over in-memory state with the clock passed in
//! (milliseconds), so every decision is testable without a network, a
//! database or a real clock. The service persists each transition.

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use crate::ids::{AttemptId, JobId, PointId, SweepId, WorkerId};
use crate::spot_check::{Produced, RunDigest};

/// Scheduler limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SchedConfig {
    /// A lease without heartbeat or chunk for this long expires.
    pub lease_timeout_ms: u64,
    /// Attempts that end in a failure (reported by the worker, or a
    /// completion refused) before a job is failed for good. An expired
    /// lease (its worker died or lost the network) is not one.
    pub max_attempts: u32,
    /// Expired leases before a job is failed for good: a job whose workers
    /// keep dying (it kills them: memory, a node's time limit) is given up
    /// eventually, but many crashes are needed, since a worker's death is
    /// not the job's failure.
    pub max_expiries: u32,
}

/// The default lease timeout (ms): with heartbeats every 3 s, four may be
/// lost or late before a live worker's lease expires.
pub const DEFAULT_LEASE_TIMEOUT_MS: u64 = 15_000;

/// The default number of failed attempts before a job fails for good.
pub const DEFAULT_MAX_ATTEMPTS: u32 = 5;

/// The default number of expired leases before a job fails for good.
pub const DEFAULT_MAX_EXPIRIES: u32 = 100;

impl Default for SchedConfig {
    fn default() -> Self {
        SchedConfig {
            lease_timeout_ms: DEFAULT_LEASE_TIMEOUT_MS,
            max_attempts: DEFAULT_MAX_ATTEMPTS,
            max_expiries: DEFAULT_MAX_EXPIRIES,
        }
    }
}

/// Bytes of an attempt secret and of a worker credential (128 bits).
pub(crate) const SECRET_BYTES: usize = 16;

/// An unguessable capability: an attempt's secret, shown with every call
/// for the attempt, or a worker's credential, shown with every call naming
/// the worker. The service draws it from the operating system's CSPRNG;
/// the scheduler only stores and compares it (in constant time).
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) struct Secret(pub [u8; SECRET_BYTES]);

impl Secret {
    /// Whether `shown` is this secret, compared in constant time.
    pub(crate) fn matches(&self, shown: &[u8]) -> bool {
        granflux_proto::wire::same_secret(&self.0, shown)
    }
}

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Secret(..)")
    }
}

/// Where a job is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobState {
    /// Waiting for a worker.
    Queued,
    /// Leased as this attempt.
    Running(AttemptId),
    /// Finished; its data is stored.
    Done,
    /// Failed for good.
    Failed,
    /// Cancelled with its sweep.
    Cancelled,
}

impl JobState {
    /// Name stored in SQLite and shown to users.
    pub fn as_str(&self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::Running(_) => "running",
            JobState::Done => "done",
            JobState::Failed => "failed",
            JobState::Cancelled => "cancelled",
        }
    }
}

/// One job as the scheduler sees it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct JobEntry {
    /// Its sweep.
    pub sweep: SweepId,
    /// Its point.
    pub point: PointId,
    /// State.
    pub state: JobState,
    /// Attempts counted toward [`SchedConfig::max_attempts`]: those
    /// started, less those that expired or were handed back.
    pub attempts: u32,
    /// Leases that expired (in this process: a restart forgets them).
    pub expiries: u32,
    /// Where the next attempt resumes, when a checkpoint is stored.
    pub resume: Option<Resume>,
    /// The worker that produced its stored run (a done job's).
    pub produced_by: Option<WorkerId>,
    /// Its spot check, when its run awaits one.
    pub check: Check,
    /// Runs of the job whose checks disagreed, quarantined: the job's next
    /// run is compared with each, and is never leased to their workers.
    pub disputed: Vec<Produced>,
    /// Spot-check attempts that failed (the worker reported a failure).
    pub check_failures: u32,
}

/// Where a done job's spot check stands.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) enum Check {
    /// No check to run (not selected, confirmed, skipped or given up).
    #[default]
    None,
    /// The run `0` produced waits for a worker other than `0.worker`.
    Pending(Produced),
    /// It is being re-run as this attempt.
    Running(Produced, AttemptId),
}

impl Check {
    /// A check still to run or running.
    pub(crate) fn is_open(&self) -> bool {
        !matches!(self, Check::None)
    }
}

/// What a completed run means for its job, judged by
/// [`Scheduler::judge_run`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum RunOutcome {
    /// Stored as the job's run; no check follows.
    Accepted,
    /// Stored as the job's run; a spot check on another worker follows
    /// (the job is done and served meanwhile).
    AwaitsCheck,
    /// The job was disputed and this run agrees with the disputed run of
    /// `agrees_with`: stored as the job's run, confirmed. `odd` are the
    /// workers whose disputed runs disagree with both.
    Settles {
        /// The worker whose quarantined run this one reproduces.
        agrees_with: WorkerId,
        /// The workers found odd.
        odd: Vec<WorkerId>,
    },
    /// The job was disputed and this run agrees with none of its disputed
    /// runs: quarantined with them, and the job queued again for a worker
    /// that ran none of them.
    StillDisputed,
}

/// What a spot check's completion decides, by [`Scheduler::complete_check`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum CheckOutcome {
    /// Bit for bit the stored run: confirmed.
    Confirmed {
        /// The stored run's.
        original: Produced,
        /// The check's.
        check: Produced,
    },
    /// The digests differ: both runs are quarantined and the job is queued
    /// again, for a worker that ran neither.
    Mismatch {
        /// The stored run's.
        original: Produced,
        /// The check's.
        check: Produced,
    },
}

/// What finding a worker odd changed, by [`Scheduler::distrust`].
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct Distrusted {
    /// Done jobs whose run the worker produced: queued again (their runs
    /// to be quarantined).
    pub requeued: Vec<JobId>,
    /// Done jobs of cancelled sweeps whose run the worker produced: their
    /// runs to be quarantined, the jobs cancelled.
    pub withdrawn: Vec<JobId>,
    /// Attempts the worker held, taken back: (attempt, job, whether it was
    /// a spot check).
    pub leases: Vec<(AttemptId, JobId, bool)>,
}

impl JobEntry {
    /// Attempts that ran (counted ones and expired ones; hand-backs and
    /// attempts not counted while storage was paused excluded): what the
    /// database's `jobs.attempts` and the runs table say.
    pub(crate) fn attempts_run(&self) -> u32 {
        self.attempts.saturating_add(self.expiries)
    }
}

/// A stored checkpoint a job's next attempt resumes from: the attempt whose
/// chunks `0..next_seq` hold the samples `0..samples` before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Resume {
    /// The attempt holding the chunks.
    pub attempt: AttemptId,
    /// Chunks kept (sequence numbers below this).
    pub next_seq: u64,
    /// Samples kept (the checkpoint resumes at this index).
    pub samples: u64,
}

/// A live lease.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Lease {
    /// The job.
    pub job: JobId,
    /// The worker holding it.
    pub worker: WorkerId,
    /// Expiry time (ms).
    pub deadline_ms: u64,
    /// Next chunk sequence number expected.
    pub next_seq: u64,
    /// Samples accepted so far.
    pub samples: u64,
    /// The sample this attempt computes from (its resume point's, or 0):
    /// the samples before it were computed by an earlier attempt.
    pub first_sample: u64,
    /// The attempt's secret: a lease exists only together with it, so no
    /// call for the attempt is accepted without it.
    pub secret: Secret,
    /// The attempt re-runs a done job to check its run (its samples are
    /// compared, not kept; it never resumes from a checkpoint).
    pub checks: bool,
}

/// What to do with an incoming chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ChunkVerdict {
    /// The next chunk: store it.
    Accept,
    /// Already stored (a replay): acknowledge, store nothing.
    Duplicate,
}

/// Why a request was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Refusal {
    /// The attempt is not (or no longer) leased.
    NoLease(AttemptId),
    /// The chunk skips ahead of the expected sequence number.
    OutOfOrder {
        /// The attempt.
        attempt: AttemptId,
        /// Expected sequence number.
        expected: u64,
        /// Received sequence number.
        got: u64,
    },
    /// The caller named a live attempt without its secret.
    NotHolder(AttemptId),
    /// The caller named a worker id without that worker's credential (or
    /// one this coordinator process never registered).
    NotWorker(WorkerId),
    /// The attempt is held by another worker than the caller.
    OtherWorker {
        /// The attempt.
        attempt: AttemptId,
        /// The worker that called.
        caller: WorkerId,
    },
    /// The chunk's first sample does not continue the stored ones.
    Gap {
        /// The attempt.
        attempt: AttemptId,
        /// Samples stored so far.
        stored: u64,
        /// The chunk's first sample index.
        first: u64,
    },
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::NoLease(a) => write!(f, "attempt {a} holds no lease (expired, cancelled or finished)"),
            Refusal::OutOfOrder { attempt, expected, got } => {
                write!(f, "attempt {attempt}: chunk seq {got} out of order (expected {expected})")
            }
            Refusal::NotHolder(a) => {
                write!(f, "attempt {a}: missing or wrong attempt secret; this caller does not hold the attempt")
            }
            Refusal::NotWorker(w) => write!(
                f,
                "worker {w}: not registered with this coordinator process, or the worker credential is missing or \
                 wrong; register again"
            ),
            Refusal::OtherWorker { attempt, caller } => {
                write!(f, "attempt {attempt} is not held by worker {caller}")
            }
            Refusal::Gap { attempt, stored, first } => {
                write!(f, "attempt {attempt}: chunk starts at sample {first} but {stored} are stored")
            }
        }
    }
}

/// The outcome of a failure report or an expiry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Retry {
    /// Back in the queue.
    Requeued,
    /// Failed for good (not retryable, or too many attempts).
    GaveUp,
}

/// Counters of one sweep's jobs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Counts {
    /// All jobs.
    pub total: u64,
    /// Queued.
    pub queued: u64,
    /// Running.
    pub running: u64,
    /// Done.
    pub done: u64,
    /// Failed.
    pub failed: u64,
    /// Cancelled.
    pub cancelled: u64,
    /// Done jobs whose spot check is still to run or running.
    pub checking: u64,
}

impl Counts {
    /// No job is queued or running.
    pub(crate) fn finished(&self) -> bool {
        self.queued == 0 && self.running == 0
    }
}

/// What a cluster allocator needs to know: queued work against free slots.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct ClusterCounts {
    /// Jobs waiting for a worker, over all sweeps.
    pub jobs_queued: u64,
    /// Jobs leased right now.
    pub jobs_running: u64,
    /// Workers seen (registration, lease request or heartbeat) within the
    /// lease timeout.
    pub workers_live: u64,
    /// Slots of the live workers.
    pub slots_live: u64,
    /// Slots of the live workers not holding a lease.
    pub slots_free: u64,
}

/// A registered worker: its credential and slot count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Registered {
    credential: Secret,
    slots: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct WorkerSeen {
    slots: u32,
    last_seen_ms: u64,
}

/// One live worker, as `granflux workers` lists it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct LiveWorker {
    /// Id.
    pub id: WorkerId,
    /// Host name it registered with; empty for a worker registered with an
    /// earlier coordinator process that has not registered again.
    pub hostname: String,
    /// Slots.
    pub slots: u32,
    /// Attempts it holds now.
    pub running: u64,
    /// Milliseconds since it last called in.
    pub last_seen_ms_ago: u64,
}

/// The scheduler state.
#[derive(Debug, Clone, Default)]
pub(crate) struct Scheduler {
    cfg: SchedConfig,
    jobs: BTreeMap<JobId, JobEntry>,
    queue: VecDeque<JobId>,
    leases: BTreeMap<AttemptId, Lease>,
    next_attempt: u64,
    workers: BTreeMap<WorkerId, WorkerSeen>,
    /// Host names of registered workers (descriptive only; never scheduled on).
    hostnames: BTreeMap<WorkerId, String>,
    /// Every worker registered with this process and not unregistered
    /// (kept when it falls silent: its credential stays valid).
    registered: BTreeMap<WorkerId, Registered>,
    /// Done jobs whose spot check waits for a worker, oldest first.
    checks: VecDeque<JobId>,
    /// Workers found odd (their runs disagreed with two others'): given
    /// nothing more to run.
    distrusted: BTreeSet<WorkerId>,
}

impl Scheduler {
    /// An empty scheduler; attempt ids start after `last_attempt`.
    pub(crate) fn new(cfg: SchedConfig, last_attempt: u64) -> Self {
        Scheduler { cfg, next_attempt: last_attempt + 1, ..Default::default() }
    }

    /// Adds a job in `state` (queued jobs join the back of the queue;
    /// running is not allowed here: a restarted coordinator requeues them).
    pub(crate) fn add_job(&mut self, id: JobId, sweep: SweepId, point: PointId, state: JobState, attempts: u32) {
        let state = if matches!(state, JobState::Running(_)) { JobState::Queued } else { state };
        if state == JobState::Queued {
            self.queue.push_back(id);
        }
        self.jobs.insert(
            id,
            JobEntry {
                sweep,
                point,
                state,
                attempts,
                expiries: 0,
                resume: None,
                produced_by: None,
                check: Check::None,
                disputed: Vec::new(),
                check_failures: 0,
            },
        );
    }

    /// Sets the expiries of a job loaded from the store: `expired` of its
    /// `attempts_run` ended in an expiry (at most all of them; the rest
    /// count toward `max_attempts`).
    pub(crate) fn set_expiries(&mut self, job: JobId, expired: u32) {
        if let Some(e) = self.jobs.get_mut(&job) {
            e.expiries = expired.min(e.attempts);
            e.attempts -= e.expiries;
        }
    }

    /// Records a checkpoint a job's next attempt may resume from.
    pub(crate) fn set_resume(&mut self, job: JobId, resume: Option<Resume>) {
        if let Some(e) = self.jobs.get_mut(&job) {
            e.resume = resume;
        }
    }

    /// Takes back a resume point given with a lease (its checkpoint could
    /// not be read): the attempt starts from sample 0.
    pub(crate) fn restart_from_zero(&mut self, attempt: AttemptId) {
        if let Some(l) = self.leases.get_mut(&attempt) {
            l.next_seq = 0;
            l.samples = 0;
            l.first_sample = 0;
            if let Some(e) = self.jobs.get_mut(&l.job) {
                e.resume = None;
            }
        }
    }

    /// A job's entry.
    pub(crate) fn job(&self, id: JobId) -> Option<&JobEntry> {
        self.jobs.get(&id)
    }

    /// A live lease.
    pub(crate) fn lease_of(&self, attempt: AttemptId) -> Option<&Lease> {
        self.leases.get(&attempt)
    }

    /// The live lease of `attempt`, if the caller shows its secret:
    /// [`Refusal::NoLease`] without a lease, [`Refusal::NotHolder`] with a
    /// missing or wrong secret. Every worker call about an attempt passes
    /// here first and changes nothing when refused.
    pub(crate) fn holder(&self, attempt: AttemptId, secret: &[u8]) -> Result<&Lease, Refusal> {
        let lease = self.leases.get(&attempt).ok_or(Refusal::NoLease(attempt))?;
        if !lease.secret.matches(secret) {
            return Err(Refusal::NotHolder(attempt));
        }
        Ok(lease)
    }

    /// Checks that a caller naming `worker` shows its credential.
    pub(crate) fn check_worker(&self, worker: WorkerId, credential: &[u8]) -> Result<(), Refusal> {
        match self.registered.get(&worker) {
            Some(r) if r.credential.matches(credential) => Ok(()),
            _ => Err(Refusal::NotWorker(worker)),
        }
    }

    /// Gives the next queued job `worker` may run to it, as an attempt
    /// that exists only together with `secret` (the caller draws it); with
    /// none, the oldest spot check it may run (a worker never checks its
    /// own run, nor re-runs a job whose disputed runs include its own). A
    /// job with a resume point starts its chunks at the point's sequence
    /// number and sample index. A worker found odd is given nothing.
    pub(crate) fn lease(&mut self, worker: WorkerId, now_ms: u64, secret: Secret) -> Option<(JobId, AttemptId)> {
        if self.distrusted.contains(&worker) {
            return None;
        }
        let mut i = 0;
        while i < self.queue.len() {
            let job = self.queue[i];
            let Some(entry) = self.jobs.get(&job) else {
                self.queue.remove(i);
                continue;
            };
            if entry.state != JobState::Queued {
                self.queue.remove(i);
                continue;
            }
            if entry.disputed.iter().any(|p| p.worker == worker) {
                i += 1;
                continue;
            }
            self.queue.remove(i);
            let attempt = self.new_attempt();
            let entry = self.jobs.get_mut(&job).expect("listed above");
            entry.state = JobState::Running(attempt);
            entry.attempts += 1;
            let (next_seq, samples) = entry.resume.map_or((0, 0), |r| (r.next_seq, r.samples));
            let deadline_ms = now_ms + self.cfg.lease_timeout_ms;
            self.leases.insert(
                attempt,
                Lease { job, worker, deadline_ms, next_seq, samples, first_sample: samples, secret, checks: false },
            );
            return Some((job, attempt));
        }
        let mut i = 0;
        while i < self.checks.len() {
            let job = self.checks[i];
            let pending = match self.jobs.get(&job) {
                Some(e) if e.state == JobState::Done => match e.check {
                    Check::Pending(p) => Some(p),
                    _ => None,
                },
                _ => None,
            };
            let Some(original) = pending else {
                self.checks.remove(i);
                continue;
            };
            if original.worker == worker {
                i += 1;
                continue;
            }
            self.checks.remove(i);
            let attempt = self.new_attempt();
            self.jobs.get_mut(&job).expect("listed above").check = Check::Running(original, attempt);
            let deadline_ms = now_ms + self.cfg.lease_timeout_ms;
            self.leases.insert(
                attempt,
                Lease { job, worker, deadline_ms, next_seq: 0, samples: 0, first_sample: 0, secret, checks: true },
            );
            return Some((job, attempt));
        }
        None
    }

    fn new_attempt(&mut self) -> AttemptId {
        let attempt = AttemptId(self.next_attempt);
        self.next_attempt += 1;
        attempt
    }

    /// The samples each live lease has stored so far (those handed over
    /// from a checkpoint included), by attempt.
    pub(crate) fn lease_samples(&self) -> BTreeMap<AttemptId, u64> {
        self.leases.iter().map(|(a, l)| (*a, l.samples)).collect()
    }

    /// True when nothing is queued.
    pub(crate) fn queue_empty(&self) -> bool {
        self.queue.is_empty()
    }

    /// Renews the leases `worker` reports; returns those it must abandon
    /// (unknown, expired, cancelled or held by another worker).
    pub(crate) fn heartbeat(&mut self, worker: WorkerId, attempts: &[AttemptId], now_ms: u64) -> Vec<AttemptId> {
        let mut abandon = Vec::new();
        for a in attempts {
            match self.leases.get_mut(a) {
                Some(l) if l.worker == worker => l.deadline_ms = now_ms + self.cfg.lease_timeout_ms,
                _ => abandon.push(*a),
            }
        }
        abandon
    }

    /// Expires overdue leases. An expiry is counted apart from failures
    /// (the attempt is not counted toward `max_attempts`): the job goes
    /// back to the front of the queue, and is failed only after
    /// `max_expiries` expiries.
    pub(crate) fn expire(&mut self, now_ms: u64) -> Vec<(AttemptId, JobId, Retry)> {
        let overdue = self.overdue_runs(now_ms);
        overdue
            .into_iter()
            .map(|a| {
                let lease = self.leases.remove(&a).expect("listed above");
                let entry = self.jobs.get_mut(&lease.job).expect("leased jobs exist");
                entry.expiries += 1;
                entry.attempts = entry.attempts.saturating_sub(1);
                let retry = if entry.expiries >= self.cfg.max_expiries {
                    entry.state = JobState::Failed;
                    Retry::GaveUp
                } else {
                    entry.state = JobState::Queued;
                    self.queue.push_front(lease.job);
                    Retry::Requeued
                };
                (a, lease.job, retry)
            })
            .collect()
    }

    /// Overdue leases of runs (spot checks expire by
    /// [`Scheduler::expire_checks`]).
    fn overdue_runs(&self, now_ms: u64) -> Vec<AttemptId> {
        self.leases.iter().filter(|(_, l)| l.deadline_ms <= now_ms && !l.checks).map(|(a, _)| *a).collect()
    }

    /// Expires overdue spot-check leases: each check waits again for a
    /// worker (at the front); the job, done, is not touched.
    pub(crate) fn expire_checks(&mut self, now_ms: u64) -> Vec<(AttemptId, JobId)> {
        let overdue: Vec<AttemptId> =
            self.leases.iter().filter(|(_, l)| l.deadline_ms <= now_ms && l.checks).map(|(a, _)| *a).collect();
        overdue
            .into_iter()
            .map(|a| {
                let lease = self.leases.remove(&a).expect("listed above");
                self.reopen_check(lease.job, a);
                (a, lease.job)
            })
            .collect()
    }

    /// A running check of `job` as `attempt` waits for a worker again.
    fn reopen_check(&mut self, job: JobId, attempt: AttemptId) {
        if let Some(e) = self.jobs.get_mut(&job)
            && let Check::Running(p, a) = e.check
            && a == attempt
        {
            e.check = Check::Pending(p);
            self.checks.push_front(job);
        }
    }

    fn retry(&mut self, job: JobId, retryable: bool) -> Retry {
        let entry = self.jobs.get_mut(&job).expect("leased jobs exist");
        if retryable && entry.attempts < self.cfg.max_attempts {
            entry.state = JobState::Queued;
            self.queue.push_front(job);
            Retry::Requeued
        } else {
            entry.state = JobState::Failed;
            Retry::GaveUp
        }
    }

    /// Checks a chunk against the attempt's lease.
    pub(crate) fn check_chunk(&self, attempt: AttemptId, seq: u64, first_sample: u64) -> Result<ChunkVerdict, Refusal> {
        let lease = self.leases.get(&attempt).ok_or(Refusal::NoLease(attempt))?;
        if seq < lease.next_seq {
            return Ok(ChunkVerdict::Duplicate);
        }
        if seq > lease.next_seq {
            return Err(Refusal::OutOfOrder { attempt, expected: lease.next_seq, got: seq });
        }
        if first_sample != lease.samples {
            return Err(Refusal::Gap { attempt, stored: lease.samples, first: first_sample });
        }
        Ok(ChunkVerdict::Accept)
    }

    /// Takes back the reservation of chunk `seq` (`rows` samples) whose file
    /// or row could not be stored, so the attempt expects it again and
    /// nothing of it counts. Returns false when a later chunk of the
    /// attempt was reserved meanwhile (a second stream): then the attempt
    /// keeps a hole, and its completion, checked against the store, is
    /// refused.
    pub(crate) fn chunk_not_stored(&mut self, attempt: AttemptId, seq: u64, rows: u64) -> bool {
        match self.leases.get_mut(&attempt) {
            Some(l) if l.next_seq == seq + 1 && l.samples >= rows => {
                l.next_seq = seq;
                l.samples -= rows;
                true
            }
            _ => false,
        }
    }

    /// Reserves an accepted chunk's sequence number and samples before it
    /// is stored (and renews the lease: data is liveness); see
    /// [`Scheduler::chunk_not_stored`] for a store that fails.
    pub(crate) fn chunk_stored(&mut self, attempt: AttemptId, rows: u64, now_ms: u64) {
        if let Some(l) = self.leases.get_mut(&attempt) {
            l.next_seq += 1;
            l.samples += rows;
            l.deadline_ms = now_ms + self.cfg.lease_timeout_ms;
        }
    }

    /// Ends the lease of a run (not a spot check's: those end by
    /// [`Scheduler::complete_check`] and [`Scheduler::check_ended`]).
    fn take_run_lease(&mut self, attempt: AttemptId) -> Result<Lease, Refusal> {
        match self.leases.get(&attempt) {
            Some(l) if !l.checks => Ok(self.leases.remove(&attempt).expect("checked above")),
            _ => Err(Refusal::NoLease(attempt)),
        }
    }

    /// Finishes an attempt successfully.
    pub(crate) fn complete(&mut self, attempt: AttemptId) -> Result<(JobId, Lease), Refusal> {
        let lease = self.take_run_lease(attempt)?;
        if let Some(e) = self.jobs.get_mut(&lease.job) {
            e.state = JobState::Done;
        }
        Ok((lease.job, lease))
    }

    /// Judges a run that has just completed its job ([`Scheduler::complete`]):
    /// a disputed job's run is compared with each of its disputed runs; a
    /// job `selected` for a spot check awaits one by another worker. The
    /// job keeps `produced` as its run's origin unless the run is itself
    /// disputed (then the job is queued again, for a worker that ran none
    /// of its runs).
    pub(crate) fn judge_run(&mut self, job: JobId, produced: Produced, selected: bool) -> RunOutcome {
        let Some(e) = self.jobs.get_mut(&job) else { return RunOutcome::Accepted };
        if !e.disputed.is_empty() {
            if let Some(agree) = e.disputed.iter().find(|p| p.digest == produced.digest).copied() {
                let mut odd: Vec<WorkerId> =
                    e.disputed.iter().filter(|p| p.digest != agree.digest).map(|p| p.worker).collect();
                odd.sort();
                odd.dedup();
                e.disputed.clear();
                e.produced_by = Some(produced.worker);
                e.check = Check::None;
                return RunOutcome::Settles { agrees_with: agree.worker, odd };
            }
            e.disputed.push(produced);
            e.state = JobState::Queued;
            e.produced_by = None;
            e.resume = None;
            self.queue.push_front(job);
            return RunOutcome::StillDisputed;
        }
        e.produced_by = Some(produced.worker);
        if selected {
            e.check = Check::Pending(produced);
            e.check_failures = 0;
            self.checks.push_back(job);
            RunOutcome::AwaitsCheck
        } else {
            e.check = Check::None;
            RunOutcome::Accepted
        }
    }

    /// Completes a spot check whose samples have `digest`: equal to the
    /// stored run's, the run is confirmed; otherwise both runs are disputed
    /// and the job is queued again (at the front) for a worker that ran
    /// neither.
    pub(crate) fn complete_check(
        &mut self,
        attempt: AttemptId,
        digest: RunDigest,
    ) -> Result<(JobId, CheckOutcome), Refusal> {
        match self.leases.get(&attempt) {
            Some(l) if l.checks => {}
            _ => return Err(Refusal::NoLease(attempt)),
        }
        let lease = self.leases.remove(&attempt).expect("checked above");
        let check = Produced { worker: lease.worker, digest };
        let e = self.jobs.get_mut(&lease.job).ok_or(Refusal::NoLease(attempt))?;
        let original = match e.check {
            Check::Running(p, a) if a == attempt && e.state == JobState::Done => p,
            _ => return Err(Refusal::NoLease(attempt)),
        };
        e.check = Check::None;
        if original.digest == digest {
            return Ok((lease.job, CheckOutcome::Confirmed { original, check }));
        }
        e.disputed = vec![original, check];
        e.state = JobState::Queued;
        e.produced_by = None;
        e.resume = None;
        self.queue.push_front(lease.job);
        Ok((lease.job, CheckOutcome::Mismatch { original, check }))
    }

    /// A spot-check attempt that ended without a digest: failed (`failed`,
    /// counted: after `max_attempts` failures the check is given up and
    /// `Retry::GaveUp` returned), or handed back, or not counted. The job,
    /// done, is not touched.
    pub(crate) fn check_ended(&mut self, attempt: AttemptId, failed: bool) -> Result<(JobId, Retry), Refusal> {
        match self.leases.get(&attempt) {
            Some(l) if l.checks => {}
            _ => return Err(Refusal::NoLease(attempt)),
        }
        let lease = self.leases.remove(&attempt).expect("checked above");
        let max = self.cfg.max_attempts;
        let give_up = self.jobs.get_mut(&lease.job).is_some_and(|e| {
            if failed {
                e.check_failures += 1;
            }
            let give_up = e.check_failures >= max && matches!(e.check, Check::Running(_, a) if a == attempt);
            if give_up {
                e.check = Check::None;
            }
            give_up
        });
        if give_up {
            return Ok((lease.job, Retry::GaveUp));
        }
        self.reopen_check(lease.job, attempt);
        Ok((lease.job, Retry::Requeued))
    }

    /// Finds `worker` odd (its run disagreed with two other workers'):
    /// it is given nothing more; every done job whose run it produced is
    /// queued again (a job of a cancelled sweep, in `cancelled`, is
    /// withdrawn: cancelled); the attempts it holds are taken back (a run's
    /// job queued again, uncounted; a check waits for another worker).
    pub(crate) fn distrust(&mut self, worker: WorkerId, cancelled: &BTreeSet<SweepId>) -> Distrusted {
        let mut out = Distrusted::default();
        if !self.distrusted.insert(worker) {
            return out;
        }
        let held: Vec<(AttemptId, JobId, bool)> =
            self.leases.iter().filter(|(_, l)| l.worker == worker).map(|(a, l)| (*a, l.job, l.checks)).collect();
        for &(a, job, checks) in &held {
            self.leases.remove(&a);
            if checks {
                self.reopen_check(job, a);
            } else {
                // Its checkpoint is the odd worker's too.
                self.set_resume(job, None);
                self.requeue_uncounted(job);
            }
        }
        out.leases = held;
        for (id, e) in self.jobs.iter_mut() {
            if e.state != JobState::Done || e.produced_by != Some(worker) {
                continue;
            }
            if let Check::Running(_, a) = e.check {
                self.leases.remove(&a);
                out.leases.push((a, *id, true));
            }
            e.check = Check::None;
            e.produced_by = None;
            if cancelled.contains(&e.sweep) {
                e.state = JobState::Cancelled;
                out.withdrawn.push(*id);
            } else {
                e.state = JobState::Queued;
                e.resume = None;
                self.queue.push_back(*id);
                out.requeued.push(*id);
            }
        }
        out
    }

    /// Whether `worker` was found odd.
    pub(crate) fn is_distrusted(&self, worker: WorkerId) -> bool {
        self.distrusted.contains(&worker)
    }

    /// Restores a job's spot-check facts loaded from the store: the worker
    /// of its run, a check still to run, the disputed runs.
    pub(crate) fn set_check_facts(
        &mut self,
        job: JobId,
        produced_by: Option<WorkerId>,
        check: Check,
        disputed: Vec<Produced>,
    ) {
        if let Some(e) = self.jobs.get_mut(&job) {
            e.produced_by = produced_by;
            e.disputed = disputed;
            if e.state == JobState::Done && matches!(check, Check::Pending(_)) {
                e.check = check;
                self.checks.push_back(job);
            }
        }
    }

    /// The open spot checks of `sweep` that no live worker may take (each
    /// live worker that is not distrusted produced the run), over all its
    /// open checks; workers not seen for a lease timeout do not count.
    pub(crate) fn checks_waiting(&self, sweep: SweepId, now_ms: u64) -> (u64, u64) {
        let live: Vec<WorkerId> = self
            .workers
            .iter()
            .filter(|(id, w)| {
                now_ms.saturating_sub(w.last_seen_ms) < self.cfg.lease_timeout_ms && !self.distrusted.contains(id)
            })
            .map(|(id, _)| *id)
            .collect();
        let (mut blocked, mut open) = (0, 0);
        for e in self.jobs.values().filter(|e| e.sweep == sweep && e.state == JobState::Done) {
            if let Check::Pending(p) = e.check {
                open += 1;
                if live.iter().all(|w| *w == p.worker) {
                    blocked += 1;
                }
            } else if e.check.is_open() {
                open += 1;
            }
        }
        (blocked, open)
    }

    /// The spot-check attempts running for `sweep`'s jobs.
    pub(crate) fn check_attempts_of(&self, sweep: SweepId) -> Vec<AttemptId> {
        self.jobs
            .values()
            .filter(|e| e.sweep == sweep)
            .filter_map(|e| match e.check {
                Check::Running(_, a) => Some(a),
                _ => None,
            })
            .collect()
    }

    /// A completed job whose completion could not be stored: back to the
    /// queue (from zero) or failed after too many attempts, like a
    /// retryable failure.
    pub(crate) fn reopen(&mut self, job: JobId) -> Retry {
        self.set_resume(job, None);
        self.retry(job, true)
    }

    /// An attempt failed; retryable failures go back to the queue.
    /// A failure the worker reported also drops the job's resume point: the
    /// next attempt starts from zero (the checkpoint may be what failed).
    pub(crate) fn fail(&mut self, attempt: AttemptId, retryable: bool) -> Result<(JobId, Retry), Refusal> {
        let lease = self.take_run_lease(attempt)?;
        self.set_resume(lease.job, None);
        Ok((lease.job, self.retry(lease.job, retryable)))
    }

    /// A worker stopping (SIGTERM) hands its attempt back: the job goes to
    /// the front of the queue, its resume point kept, and the attempt does
    /// not count toward the limit (the worker did not fail).
    pub(crate) fn hand_back(&mut self, attempt: AttemptId) -> Result<JobId, Refusal> {
        let lease = self.take_run_lease(attempt)?;
        if let Some(e) = self.jobs.get_mut(&lease.job) {
            e.attempts = e.attempts.saturating_sub(1);
            e.state = JobState::Queued;
            self.queue.push_front(lease.job);
        }
        Ok(lease.job)
    }

    /// A lease the coordinator could not record (its storage refused the
    /// write), or a job taken from a twin whose adoption could not be
    /// stored: undone as if it never happened. The job goes back to the
    /// front of the queue with the attempt taken back.
    pub(crate) fn take_back(&mut self, job: JobId, attempt: AttemptId) {
        self.leases.remove(&attempt);
        let undo =
            self.jobs.get(&job).is_some_and(|e| e.state == JobState::Running(attempt) || e.state == JobState::Done);
        if undo {
            self.requeue_uncounted(job);
        }
    }

    /// [`Scheduler::expire`] while the coordinator cannot write (leasing
    /// paused for storage): the overdue jobs are queued again at the front
    /// and the attempts do not count toward the limit (their workers may
    /// have given up because the coordinator refused their chunks).
    pub(crate) fn expire_uncounted(&mut self, now_ms: u64) -> Vec<(AttemptId, JobId)> {
        let overdue = self.overdue_runs(now_ms);
        overdue
            .into_iter()
            .map(|a| {
                let lease = self.leases.remove(&a).expect("listed above");
                self.requeue_uncounted(lease.job);
                (a, lease.job)
            })
            .collect()
    }

    /// A retryable failure reported while the coordinator cannot write: as
    /// [`Scheduler::fail`] (the resume point dropped), but the attempt does
    /// not count toward the limit.
    pub(crate) fn fail_uncounted(&mut self, attempt: AttemptId) -> Result<JobId, Refusal> {
        let lease = self.take_run_lease(attempt)?;
        self.set_resume(lease.job, None);
        self.requeue_uncounted(lease.job);
        Ok(lease.job)
    }

    /// [`Scheduler::reopen`] of a completion refused by storage that cannot
    /// be written: back to the queue, the attempt not counted.
    pub(crate) fn reopen_uncounted(&mut self, job: JobId) {
        self.set_resume(job, None);
        self.requeue_uncounted(job);
    }

    fn requeue_uncounted(&mut self, job: JobId) {
        if let Some(e) = self.jobs.get_mut(&job) {
            e.attempts = e.attempts.saturating_sub(1);
            e.state = JobState::Queued;
            self.queue.push_front(job);
        }
    }

    /// Queues failed jobs again with their attempt counts reset (a user's
    /// retry): those of `sweep` among `jobs`, or all of the sweep's with
    /// `None`. Returns the jobs queued; jobs not failed are left alone.
    pub(crate) fn retry_failed(&mut self, sweep: SweepId, jobs: Option<&[JobId]>) -> Vec<JobId> {
        let mut queued = Vec::new();
        for (id, e) in self.jobs.iter_mut() {
            if e.sweep != sweep || e.state != JobState::Failed || jobs.is_some_and(|j| !j.contains(id)) {
                continue;
            }
            e.state = JobState::Queued;
            e.attempts = 0;
            e.expiries = 0;
            e.resume = None;
            self.queue.push_back(*id);
            queued.push(*id);
        }
        queued
    }

    /// Cancels every unfinished job of `sweep`; running attempts lose their
    /// leases (their workers learn it at the next heartbeat). Returns the
    /// cancelled jobs.
    pub(crate) fn cancel_sweep(&mut self, sweep: SweepId) -> Vec<JobId> {
        let mut cancelled = Vec::new();
        for (id, e) in self.jobs.iter_mut() {
            if e.sweep != sweep {
                continue;
            }
            match e.state {
                JobState::Queued => {}
                JobState::Running(a) => {
                    self.leases.remove(&a);
                }
                JobState::Done => {
                    // Its check is dropped with the sweep.
                    if let Check::Running(_, a) = e.check {
                        self.leases.remove(&a);
                    }
                    e.check = Check::None;
                    continue;
                }
                _ => continue,
            }
            e.state = JobState::Cancelled;
            cancelled.push(*id);
        }
        cancelled
    }

    /// Records a worker's registration with its slot count and the
    /// credential its calls must show from now on.
    pub(crate) fn worker_registered(&mut self, worker: WorkerId, slots: u32, now_ms: u64, credential: Secret) {
        self.workers.insert(worker, WorkerSeen { slots, last_seen_ms: now_ms });
        self.registered.insert(worker, Registered { credential, slots });
    }

    /// Records that a registered worker called in (lease request or
    /// heartbeat); a worker id never registered with this process is not
    /// counted (callers check the credential first).
    pub(crate) fn worker_seen(&mut self, worker: WorkerId, now_ms: u64) {
        let Some(r) = self.registered.get(&worker) else { return };
        self.workers.entry(worker).or_insert(WorkerSeen { slots: r.slots, last_seen_ms: now_ms }).last_seen_ms = now_ms;
    }

    /// Forgets a worker that said goodbye (its leases expire as usual); its
    /// credential stops being valid. Returns the host name it registered
    /// with (None for an id not known).
    pub(crate) fn worker_gone(&mut self, worker: WorkerId) -> Option<String> {
        self.workers.remove(&worker);
        self.registered.remove(&worker);
        self.hostnames.remove(&worker)
    }

    /// Forgets the workers not seen for a lease timeout, returning each
    /// with its host name (empty when unknown). Their credentials and host
    /// names stay: a worker cut off for a while and back calls in as before.
    pub(crate) fn forget_silent_workers(&mut self, now_ms: u64) -> Vec<(WorkerId, String)> {
        let timeout = self.cfg.lease_timeout_ms;
        let silent: Vec<WorkerId> = self
            .workers
            .iter()
            .filter(|(_, w)| now_ms.saturating_sub(w.last_seen_ms) >= timeout)
            .map(|(id, _)| *id)
            .collect();
        silent
            .into_iter()
            .map(|id| {
                self.workers.remove(&id);
                (id, self.hostnames.get(&id).cloned().unwrap_or_default())
            })
            .collect()
    }

    /// Records the host name a worker registered with, for listings.
    pub(crate) fn worker_host(&mut self, worker: WorkerId, hostname: &str) {
        self.hostnames.insert(worker, hostname.to_string());
    }

    /// The live workers (seen within the lease timeout), by id, with the
    /// attempts each holds (the others are forgotten by
    /// [`Scheduler::forget_silent_workers`]).
    pub(crate) fn live_workers(&mut self, now_ms: u64) -> Vec<LiveWorker> {
        let timeout = self.cfg.lease_timeout_ms;
        self.workers
            .iter()
            .filter(|(_, w)| now_ms.saturating_sub(w.last_seen_ms) < timeout)
            .map(|(id, w)| LiveWorker {
                id: *id,
                hostname: self.hostnames.get(id).cloned().unwrap_or_default(),
                slots: w.slots,
                running: self.leases.values().filter(|l| l.worker == *id).count() as u64,
                last_seen_ms_ago: now_ms.saturating_sub(w.last_seen_ms),
            })
            .collect()
    }

    /// Queued work against live capacity, for cluster allocators (workers
    /// not seen for a lease timeout are not counted).
    pub(crate) fn cluster(&mut self, now_ms: u64) -> ClusterCounts {
        let timeout = self.cfg.lease_timeout_ms;
        let mut c = ClusterCounts {
            jobs_queued: self.jobs.values().filter(|e| e.state == JobState::Queued).count() as u64,
            jobs_running: self.leases.len() as u64,
            ..Default::default()
        };
        for (id, w) in self.workers.iter().filter(|(_, w)| now_ms.saturating_sub(w.last_seen_ms) < timeout) {
            let held = self.leases.values().filter(|l| l.worker == *id).count() as u64;
            c.workers_live += 1;
            c.slots_live += u64::from(w.slots);
            c.slots_free += u64::from(w.slots).saturating_sub(held);
        }
        c
    }

    /// Counters of one sweep.
    pub(crate) fn counts(&self, sweep: SweepId) -> Counts {
        let mut c = Counts::default();
        for e in self.jobs.values().filter(|e| e.sweep == sweep) {
            c.total += 1;
            match e.state {
                JobState::Queued => c.queued += 1,
                JobState::Running(_) => c.running += 1,
                JobState::Done => {
                    c.done += 1;
                    c.checking += u64::from(e.check.is_open());
                }
                JobState::Failed => c.failed += 1,
                JobState::Cancelled => c.cancelled += 1,
            }
        }
        c
    }

    /// Jobs of a point and whether all are done.
    pub(crate) fn point_done(&self, point: PointId) -> bool {
        self.jobs.values().filter(|e| e.point == point).all(|e| e.state == JobState::Done)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SECRET: Secret = Secret([7; SECRET_BYTES]);

    fn produced(worker: u64, digest: u8) -> Produced {
        Produced { worker: WorkerId(worker), digest: [digest; 32] }
    }

    /// The path of a worker that alters its samples: its run is checked on
    /// another worker, the digests differ, both runs are disputed, a third
    /// worker's run settles it, the odd worker is given nothing more and
    /// its other runs are queued again.
    #[test]
    fn a_spot_check_runs_elsewhere_and_a_third_run_finds_the_odd_worker() {
        let mut s = Scheduler::new(SchedConfig::default(), 0);
        for j in 1..=3 {
            s.add_job(JobId(j), SweepId(1), PointId(1), JobState::Queued, 0);
        }
        for w in 1..=3 {
            s.worker_registered(WorkerId(w), 1, 0, SECRET);
        }
        // Worker 1 (the odd one) runs jobs 1 and 3, worker 2 job 2.
        let (j1, a1) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        let (j2, a2) = s.lease(WorkerId(2), 0, SECRET).unwrap();
        s.complete(a1).unwrap();
        assert_eq!(s.judge_run(j1, produced(1, 0xbb), true), RunOutcome::AwaitsCheck);
        s.complete(a2).unwrap();
        assert_eq!(s.judge_run(j2, produced(2, 0xaa), false), RunOutcome::Accepted);
        let (j3, a3) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        s.complete(a3).unwrap();
        assert_eq!(s.judge_run(j3, produced(1, 0xcc), false), RunOutcome::Accepted);
        let c = s.counts(SweepId(1));
        assert_eq!((c.done, c.checking, c.finished()), (3, 1, true), "done while its check waits");
        // Worker 1 may not check its own run; a check lease is no run's.
        assert_eq!(s.lease(WorkerId(1), 0, SECRET), None);
        let (jc, ac) = s.lease(WorkerId(2), 0, SECRET).unwrap();
        assert!(jc == j1 && s.lease_of(ac).unwrap().checks);
        assert_eq!(s.complete(ac), Err(Refusal::NoLease(ac)));
        assert_eq!(s.fail(ac, true), Err(Refusal::NoLease(ac)));
        let (_, out) = s.complete_check(ac, [0xaa; 32]).unwrap();
        assert_eq!(out, CheckOutcome::Mismatch { original: produced(1, 0xbb), check: produced(2, 0xaa) });
        assert_eq!(s.complete_check(ac, [0xaa; 32]), Err(Refusal::NoLease(ac)), "decided once");
        assert_eq!(s.job(j1).unwrap().state, JobState::Queued);
        // Neither worker of the dispute re-runs it; a third does, and
        // agrees with worker 2.
        assert_eq!(s.lease(WorkerId(1), 0, SECRET), None);
        assert_eq!(s.lease(WorkerId(2), 0, SECRET), None);
        let (j, a4) = s.lease(WorkerId(3), 0, SECRET).unwrap();
        assert_eq!(j, j1);
        s.complete(a4).unwrap();
        let settled = s.judge_run(j1, produced(3, 0xaa), true);
        assert_eq!(settled, RunOutcome::Settles { agrees_with: WorkerId(2), odd: vec![WorkerId(1)] });
        assert_eq!(s.counts(SweepId(1)).checking, 0, "a settled run needs no further check");
        // Worker 1 found odd: its other run (job 3) is queued again, and it
        // is given nothing more.
        let d = s.distrust(WorkerId(1), &BTreeSet::new());
        assert_eq!((d.requeued, d.withdrawn, d.leases), (vec![j3], vec![], vec![]));
        assert!(s.is_distrusted(WorkerId(1)));
        assert_eq!(s.lease(WorkerId(1), 0, SECRET), None);
        let (j, _) = s.lease(WorkerId(2), 0, SECRET).unwrap();
        assert_eq!(j, j3);
        assert_eq!(s.distrust(WorkerId(1), &BTreeSet::new()), Distrusted::default(), "once");
    }

    /// A third run that agrees with neither disputed run is disputed too,
    /// and the job waits for a fourth worker.
    #[test]
    fn a_run_agreeing_with_no_disputed_run_joins_the_dispute() {
        let mut s = Scheduler::new(SchedConfig::default(), 0);
        s.add_job(JobId(1), SweepId(1), PointId(1), JobState::Queued, 0);
        let (j, a) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        s.complete(a).unwrap();
        s.judge_run(j, produced(1, 1), true);
        let (_, a) = s.lease(WorkerId(2), 0, SECRET).unwrap();
        assert!(matches!(s.complete_check(a, [2; 32]), Ok((_, CheckOutcome::Mismatch { .. }))));
        let (_, a) = s.lease(WorkerId(3), 0, SECRET).unwrap();
        s.complete(a).unwrap();
        assert_eq!(s.judge_run(j, produced(3, 3), true), RunOutcome::StillDisputed);
        assert_eq!(s.job(j).unwrap().state, JobState::Queued);
        for w in 1..=3 {
            assert_eq!(s.lease(WorkerId(w), 0, SECRET), None, "worker {w} ran it");
        }
        let (_, a) = s.lease(WorkerId(4), 0, SECRET).unwrap();
        s.complete(a).unwrap();
        let odd = vec![WorkerId(1), WorkerId(3)];
        assert_eq!(s.judge_run(j, produced(4, 2), false), RunOutcome::Settles { agrees_with: WorkerId(2), odd });
    }

    /// A check waits (it is not lost) while only its run's worker is live;
    /// it expires, fails and is cancelled without touching its done job.
    #[test]
    fn a_check_waits_for_a_second_worker_and_ends_without_touching_its_job() {
        let cfg = SchedConfig { lease_timeout_ms: 1000, max_attempts: 2, max_expiries: 5 };
        let mut s = Scheduler::new(cfg, 0);
        s.add_job(JobId(1), SweepId(1), PointId(1), JobState::Queued, 0);
        s.worker_registered(WorkerId(1), 1, 0, SECRET);
        let (j, a) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        s.complete(a).unwrap();
        s.judge_run(j, produced(1, 9), true);
        assert_eq!(s.checks_waiting(SweepId(1), 10), (1, 1), "needs a second worker");
        assert_eq!(s.lease(WorkerId(1), 10, SECRET), None);
        s.worker_registered(WorkerId(2), 1, 10, SECRET);
        assert_eq!(s.checks_waiting(SweepId(1), 20), (0, 1));
        // Expired: waits again; the job stays done with its attempts.
        let (_, a) = s.lease(WorkerId(2), 20, SECRET).unwrap();
        assert_eq!(s.expire(5_000), vec![], "a check's lease is not a run's");
        assert_eq!(s.expire_checks(5_000), vec![(a, j)]);
        assert_eq!((s.job(j).unwrap().state, s.job(j).unwrap().attempts), (JobState::Done, 1));
        // Failed twice (max_attempts = 2): given up, the job still done.
        let (_, a) = s.lease(WorkerId(2), 6_000, SECRET).unwrap();
        assert_eq!(s.check_ended(a, true), Ok((j, Retry::Requeued)));
        let (_, a) = s.lease(WorkerId(2), 6_000, SECRET).unwrap();
        assert_eq!(s.check_ended(a, true), Ok((j, Retry::GaveUp)));
        assert_eq!((s.job(j).unwrap().state, s.counts(SweepId(1)).checking), (JobState::Done, 0));
        // A cancel drops a running check and leaves the done job done.
        s.add_job(JobId(2), SweepId(1), PointId(1), JobState::Queued, 0);
        let (j2, a) = s.lease(WorkerId(1), 7_000, SECRET).unwrap();
        s.complete(a).unwrap();
        s.judge_run(j2, produced(1, 5), true);
        let (_, ac) = s.lease(WorkerId(2), 7_000, SECRET).unwrap();
        assert_eq!(s.check_attempts_of(SweepId(1)), vec![ac]);
        assert_eq!(s.cancel_sweep(SweepId(1)), vec![]);
        assert!(s.lease_of(ac).is_none());
        assert_eq!((s.job(j2).unwrap().state, s.counts(SweepId(1)).checking), (JobState::Done, 0));
    }

    #[test]
    fn a_handed_back_attempt_does_not_count_and_a_retry_resets_failed_jobs() {
        let mut s = Scheduler::new(SchedConfig { lease_timeout_ms: 1000, max_attempts: 1, max_expiries: 1 }, 0);
        s.add_job(JobId(1), SweepId(1), PointId(1), JobState::Queued, 0);
        s.add_job(JobId(2), SweepId(1), PointId(1), JobState::Queued, 0);
        // Handed back three times, and still runnable with a limit of one.
        for _ in 0..3 {
            let (j, a) = s.lease(WorkerId(1), 0, SECRET).unwrap();
            assert_eq!(j, JobId(1), "a handed-back job goes first");
            assert_eq!(s.hand_back(a), Ok(JobId(1)));
            assert_eq!(s.job(j).unwrap().attempts, 0);
            assert_eq!(s.hand_back(a), Err(Refusal::NoLease(a)));
        }
        // Failing uses the one attempt; a retry queues the job afresh.
        let (j, a) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        assert_eq!(s.fail(a, true), Ok((j, Retry::GaveUp)));
        assert_eq!(s.retry_failed(SweepId(2), None), vec![]);
        assert_eq!(s.retry_failed(SweepId(1), Some(&[JobId(2)])), vec![], "job 2 is not failed");
        assert_eq!(s.retry_failed(SweepId(1), None), vec![JobId(1)]);
        assert_eq!(s.job(JobId(1)).unwrap().state, JobState::Queued);
        assert_eq!(s.job(JobId(1)).unwrap().attempts, 0);
    }

    /// While the coordinator cannot write: a lease it could not record is
    /// taken back, and expiries, failures and refused completions do not
    /// count, so no job is failed for good however long the pause lasts.
    #[test]
    fn nothing_counts_while_storage_cannot_be_written() {
        let mut s = Scheduler::new(SchedConfig { lease_timeout_ms: 1000, max_attempts: 1, max_expiries: 1 }, 0);
        s.add_job(JobId(1), SweepId(1), PointId(1), JobState::Queued, 0);
        s.add_job(JobId(2), SweepId(1), PointId(1), JobState::Queued, 0);
        for round in 0..3u64 {
            let (j, a) = s.lease(WorkerId(1), round * 10_000, SECRET).unwrap();
            assert_eq!(j, JobId(1), "a taken-back job goes first");
            s.take_back(j, a);
            assert_eq!((s.job(j).unwrap().state, s.job(j).unwrap().attempts), (JobState::Queued, 0));
            assert!(s.lease_of(a).is_none());
            let (j, a) = s.lease(WorkerId(1), round * 10_000, SECRET).unwrap();
            assert_eq!(s.expire_uncounted(round * 10_000 + 1000), vec![(a, j)]);
            assert_eq!(s.job(j).unwrap().attempts, 0);
            let (j, a) = s.lease(WorkerId(1), round * 10_000 + 1000, SECRET).unwrap();
            s.set_resume(j, Some(Resume { attempt: a, next_seq: 1, samples: 8 }));
            assert_eq!(s.fail_uncounted(a), Ok(j));
            assert_eq!((s.job(j).unwrap().attempts, s.job(j).unwrap().resume), (0, None));
            let (j, a) = s.lease(WorkerId(1), round * 10_000 + 2000, SECRET).unwrap();
            s.complete(a).unwrap();
            s.reopen_uncounted(j);
            assert_eq!((s.job(j).unwrap().state, s.job(j).unwrap().attempts), (JobState::Queued, 0));
        }
        assert_eq!(s.counts(SweepId(1)).failed, 0);
        // Once storage is back, an expiry counts again (toward max_expiries = 1).
        let (j, _) = s.lease(WorkerId(1), 100_000, SECRET).unwrap();
        assert_eq!(s.expire(101_000)[0].2, Retry::GaveUp);
        assert_eq!(s.job(j).unwrap().state, JobState::Failed);
    }

    /// A worker dying is not the job failing: expiries are counted apart
    /// and do not use up its attempts; only `max_expiries` of them fail it.
    #[test]
    fn expiries_are_counted_apart_from_failures() {
        let mut s = Scheduler::new(SchedConfig { lease_timeout_ms: 1000, max_attempts: 1, max_expiries: 5 }, 0);
        s.add_job(JobId(1), SweepId(1), PointId(1), JobState::Queued, 0);
        for k in 1..5u64 {
            let (j, _) = s.lease(WorkerId(1), k * 10_000, SECRET).unwrap();
            assert_eq!(s.expire(k * 10_000 + 1000)[0].2, Retry::Requeued, "expiry {k}");
            assert_eq!((s.job(j).unwrap().attempts, s.job(j).unwrap().expiries), (0, k as u32));
            assert_eq!(s.job(j).unwrap().attempts_run(), k as u32, "the runs table counts the attempt");
        }
        // Loaded from the store with 6 attempts run, 4 of them expired: 2
        // count toward max_attempts; more expiries than attempts are capped.
        let mut t = Scheduler::new(SchedConfig::default(), 0);
        t.add_job(JobId(7), SweepId(1), PointId(1), JobState::Queued, 6);
        t.set_expiries(JobId(7), 4);
        assert_eq!((t.job(JobId(7)).unwrap().attempts, t.job(JobId(7)).unwrap().expiries), (2, 4));
        t.add_job(JobId(8), SweepId(1), PointId(1), JobState::Queued, 1);
        t.set_expiries(JobId(8), 9);
        assert_eq!((t.job(JobId(8)).unwrap().attempts, t.job(JobId(8)).unwrap().attempts_run()), (0, 1));
        // The fifth expiry gives up; a user's retry resets both counts.
        let (j, _) = s.lease(WorkerId(1), 100_000, SECRET).unwrap();
        assert_eq!(s.expire(101_000)[0].2, Retry::GaveUp);
        assert_eq!(s.retry_failed(SweepId(1), None), vec![j]);
        assert_eq!((s.job(j).unwrap().attempts, s.job(j).unwrap().expiries), (0, 0));
        // A reported failure still uses the one attempt.
        let (_, a) = s.lease(WorkerId(1), 200_000, SECRET).unwrap();
        assert_eq!(s.fail(a, true), Ok((j, Retry::GaveUp)));
    }

    fn sched() -> Scheduler {
        let mut s = Scheduler::new(SchedConfig { lease_timeout_ms: 1000, max_attempts: 2, max_expiries: 2 }, 0);
        for j in 1..=3 {
            s.add_job(JobId(j), SweepId(1), PointId(1), JobState::Queued, 0);
        }
        s
    }

    #[test]
    fn lease_complete_in_order() {
        let mut s = sched();
        let (j, a) = s.lease(WorkerId(7), 0, SECRET).unwrap();
        assert_eq!((j, a), (JobId(1), AttemptId(1)));
        assert_eq!(s.counts(SweepId(1)).running, 1);
        assert_eq!(s.check_chunk(a, 0, 0), Ok(ChunkVerdict::Accept));
        s.chunk_stored(a, 10, 10);
        assert_eq!(s.check_chunk(a, 0, 0), Ok(ChunkVerdict::Duplicate));
        assert!(matches!(s.check_chunk(a, 2, 10), Err(Refusal::OutOfOrder { expected: 1, got: 2, .. })));
        assert!(matches!(s.check_chunk(a, 1, 11), Err(Refusal::Gap { stored: 10, first: 11, .. })));
        s.complete(a).unwrap();
        assert_eq!(s.job(JobId(1)).unwrap().state, JobState::Done);
        assert!(matches!(s.complete(a), Err(Refusal::NoLease(_))));
        assert!(matches!(s.check_chunk(a, 1, 10), Err(Refusal::NoLease(_))));
    }

    #[test]
    fn expired_lease_requeues_at_front_then_gives_up() {
        let mut s = sched();
        let (j, a) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        assert!(s.heartbeat(WorkerId(1), &[a], 900).is_empty());
        assert!(s.expire(1500).is_empty(), "heartbeat at 900 extends to 1900");
        assert_eq!(s.expire(1900), vec![(a, j, Retry::Requeued)]);
        // The dead attempt is gone: its chunks and heartbeats are refused.
        assert_eq!(s.heartbeat(WorkerId(1), &[a], 2000), vec![a]);
        assert!(s.check_chunk(a, 0, 0).is_err());
        let (j2, a2) = s.lease(WorkerId(2), 2000, SECRET).unwrap();
        assert_eq!(j2, j, "requeued job goes first");
        assert_ne!(a2, a);
        assert_eq!(s.expire(3000), vec![(a2, j, Retry::GaveUp)], "max_attempts = 2");
        assert_eq!(s.job(j).unwrap().state, JobState::Failed);
    }

    /// A lease exists only with its secret: the secret it was created with
    /// is the only one accepted, and none is accepted once it has ended. A
    /// worker's credential is checked the same way, and stops working once
    /// the worker unregisters.
    #[test]
    fn a_lease_and_a_worker_are_held_only_with_their_secrets() {
        let mut s = sched();
        let other = Secret([8; SECRET_BYTES]);
        let (_, a) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        assert_eq!(s.holder(a, &SECRET.0).map(|l| l.worker), Ok(WorkerId(1)));
        assert_eq!(s.holder(a, &other.0), Err(Refusal::NotHolder(a)));
        assert_eq!(s.holder(a, &[]), Err(Refusal::NotHolder(a)));
        assert_eq!(s.holder(a, &SECRET.0[..15]), Err(Refusal::NotHolder(a)));
        assert_eq!(s.holder(AttemptId(a.0 + 1), &SECRET.0), Err(Refusal::NoLease(AttemptId(a.0 + 1))));
        s.complete(a).unwrap();
        assert_eq!(s.holder(a, &SECRET.0), Err(Refusal::NoLease(a)));

        assert_eq!(s.check_worker(WorkerId(3), &SECRET.0), Err(Refusal::NotWorker(WorkerId(3))));
        s.worker_registered(WorkerId(3), 1, 0, other);
        assert_eq!(s.check_worker(WorkerId(3), &other.0), Ok(()));
        assert_eq!(s.check_worker(WorkerId(3), &SECRET.0), Err(Refusal::NotWorker(WorkerId(3))));
        s.worker_gone(WorkerId(3));
        assert_eq!(s.check_worker(WorkerId(3), &other.0), Err(Refusal::NotWorker(WorkerId(3))));
    }

    /// A chunk whose storing failed is taken back: the same chunk is
    /// accepted again; once a later chunk is reserved it cannot be.
    #[test]
    fn a_chunk_not_stored_is_expected_again() {
        let mut s = sched();
        let (_, a) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        assert_eq!(s.check_chunk(a, 0, 0), Ok(ChunkVerdict::Accept));
        s.chunk_stored(a, 5, 1);
        assert_eq!(s.check_chunk(a, 1, 5), Ok(ChunkVerdict::Accept));
        s.chunk_stored(a, 5, 2);
        assert!(s.chunk_not_stored(a, 1, 5));
        assert_eq!((s.lease_of(a).unwrap().next_seq, s.lease_of(a).unwrap().samples), (1, 5));
        assert_eq!(s.check_chunk(a, 1, 5), Ok(ChunkVerdict::Accept));
        s.chunk_stored(a, 5, 3);
        s.chunk_stored(a, 5, 4);
        assert!(!s.chunk_not_stored(a, 1, 5), "chunk 2 was reserved after it");
        assert_eq!(s.lease_of(a).unwrap().samples, 15);
    }

    #[test]
    fn heartbeat_from_wrong_worker_is_refused() {
        let mut s = sched();
        let (_, a) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        assert_eq!(s.heartbeat(WorkerId(2), &[a], 10), vec![a]);
    }

    /// A completion the database refused: the job is queued again (no
    /// resume point) and can be leased and completed by a new attempt.
    #[test]
    fn reopened_job_is_leased_again() {
        let mut s = sched();
        let (j, a) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        s.complete(a).unwrap();
        assert_eq!(s.job(j).unwrap().state, JobState::Done);
        assert_eq!(s.reopen(j), Retry::Requeued);
        assert_eq!(s.job(j).unwrap().state, JobState::Queued);
        let (j2, a2) = s.lease(WorkerId(1), 10, SECRET).unwrap();
        assert_eq!((j2, s.job(j).unwrap().resume), (j, None));
        assert_ne!(a2, a);
        s.complete(a2).unwrap();
        assert_eq!(s.job(j).unwrap().state, JobState::Done);
    }

    #[test]
    fn fail_retryable_or_not() {
        let mut s = sched();
        let (j, a) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        assert_eq!(s.fail(a, true).unwrap(), (j, Retry::Requeued));
        let (j, a) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        assert_eq!(s.fail(a, false).unwrap(), (j, Retry::GaveUp));
    }

    #[test]
    fn cancel_stops_queued_and_running() {
        let mut s = sched();
        s.add_job(JobId(9), SweepId(2), PointId(2), JobState::Queued, 0);
        let (_, a) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        let cancelled = s.cancel_sweep(SweepId(1));
        assert_eq!(cancelled.len(), 3);
        assert_eq!(s.heartbeat(WorkerId(1), &[a], 1), vec![a]);
        let (j, _) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        assert_eq!(j, JobId(9), "other sweeps continue");
        assert!(s.lease(WorkerId(1), 0, SECRET).is_none());
        let c = s.counts(SweepId(1));
        assert_eq!((c.cancelled, c.running, c.queued), (3, 0, 0));
        assert!(c.finished());
    }

    #[test]
    fn cluster_counts_live_workers_and_free_slots() {
        let mut s = sched();
        s.worker_registered(WorkerId(1), 2, 0, SECRET);
        s.worker_registered(WorkerId(2), 4, 0, SECRET);
        let _ = s.lease(WorkerId(1), 10, SECRET).unwrap();
        let c = s.cluster(100);
        assert_eq!(c, ClusterCounts { jobs_queued: 2, jobs_running: 1, workers_live: 2, slots_live: 6, slots_free: 5 });
        // Worker 2 goes silent; worker 1 keeps calling in.
        s.worker_seen(WorkerId(1), 900);
        let c = s.cluster(1500);
        assert_eq!((c.workers_live, c.slots_live, c.slots_free), (1, 2, 1));
        // A worker id never registered does not count, even if it calls in.
        s.worker_seen(WorkerId(7), 1500);
        assert_eq!(s.cluster(1600).slots_live, 2);
        // A registered worker that falls silent and calls in again counts
        // its registered slots.
        s.worker_seen(WorkerId(2), 1600);
        assert_eq!(s.cluster(1600).slots_live, 6);
        // One that unregisters stops counting at once.
        s.worker_gone(WorkerId(2));
        assert_eq!(s.cluster(1600).slots_live, 2);
    }

    #[test]
    fn silent_workers_are_forgotten_once_and_a_returning_one_counts_again() {
        let mut s = sched();
        s.worker_registered(WorkerId(1), 2, 0, SECRET);
        s.worker_host(WorkerId(1), "node-a");
        s.worker_registered(WorkerId(2), 4, 0, SECRET);
        s.worker_seen(WorkerId(2), 900);
        // The lease timeout of `sched()` is 1000 ms.
        assert_eq!(s.forget_silent_workers(999), vec![]);
        assert_eq!(s.forget_silent_workers(1000), vec![(WorkerId(1), "node-a".to_string())]);
        assert_eq!(s.forget_silent_workers(1001), vec![], "forgotten once");
        assert_eq!(s.cluster(1001).workers_live, 1);
        s.worker_seen(WorkerId(1), 1100);
        assert_eq!(s.cluster(1100).slots_live, 6);
        assert_eq!(s.live_workers(1100)[0].hostname, "node-a");
        assert_eq!(s.worker_gone(WorkerId(1)), Some("node-a".to_string()));
        assert_eq!(s.worker_gone(WorkerId(1)), None);
    }

    #[test]
    fn live_workers_list_host_slots_running_and_silence() {
        let mut s = sched();
        s.worker_registered(WorkerId(1), 2, 0, SECRET);
        s.worker_host(WorkerId(1), "node-a");
        s.worker_registered(WorkerId(2), 4, 0, SECRET);
        s.worker_host(WorkerId(2), "node-b");
        let _ = s.lease(WorkerId(1), 10, SECRET).unwrap();
        let _ = s.lease(WorkerId(1), 20, SECRET).unwrap();
        let live = s.live_workers(100);
        assert_eq!(
            live,
            vec![
                LiveWorker { id: WorkerId(1), hostname: "node-a".into(), slots: 2, running: 2, last_seen_ms_ago: 100 },
                LiveWorker { id: WorkerId(2), hostname: "node-b".into(), slots: 4, running: 0, last_seen_ms_ago: 100 },
            ]
        );
        // Worker 2 goes silent past the lease timeout and is no longer
        // listed; an id never registered is not listed although it called.
        s.worker_seen(WorkerId(1), 900);
        s.worker_seen(WorkerId(7), 1400);
        let live = s.live_workers(1500);
        let ids: Vec<_> = live.iter().map(|w| (w.id, w.hostname.as_str(), w.slots)).collect();
        assert_eq!(ids, vec![(WorkerId(1), "node-a", 2)]);
        s.worker_gone(WorkerId(1));
        assert_eq!(s.live_workers(1500).len(), 0);
    }

    #[test]
    fn expired_job_resumes_from_its_checkpoint_and_a_failure_drops_it() {
        let mut s = Scheduler::new(SchedConfig { lease_timeout_ms: 1000, max_attempts: 10, max_expiries: 10 }, 0);
        s.add_job(JobId(1), SweepId(1), PointId(1), JobState::Queued, 0);
        let (j, a) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        for seq in 0..3 {
            assert_eq!(s.check_chunk(a, seq, seq * 10), Ok(ChunkVerdict::Accept));
            s.chunk_stored(a, 10, 10);
        }
        // A checkpoint after the second chunk (20 samples).
        s.set_resume(j, Some(Resume { attempt: a, next_seq: 2, samples: 20 }));
        assert_eq!(s.expire(5_000).len(), 1);
        let (j2, b) = s.lease(WorkerId(2), 5_000, SECRET).unwrap();
        assert_eq!(j2, j);
        // The new attempt continues at chunk 2, sample 20.
        assert!(matches!(s.check_chunk(b, 0, 0), Ok(ChunkVerdict::Duplicate)));
        assert!(matches!(s.check_chunk(b, 3, 20), Err(Refusal::OutOfOrder { expected: 2, .. })));
        assert_eq!(s.check_chunk(b, 2, 20), Ok(ChunkVerdict::Accept));
        s.chunk_stored(b, 30, 5_001);
        assert_eq!(s.lease_of(b).unwrap().samples, 50);
        // A reported failure starts the next attempt from zero.
        assert_eq!(s.fail(b, true).unwrap(), (j, Retry::Requeued));
        let (_, c) = s.lease(WorkerId(2), 6_000, SECRET).unwrap();
        assert_eq!((s.lease_of(c).unwrap().next_seq, s.lease_of(c).unwrap().samples), (0, 0));
        // So does a checkpoint that cannot be read.
        s.set_resume(j, Some(Resume { attempt: c, next_seq: 1, samples: 10 }));
        assert_eq!(s.expire(60_000).len(), 1);
        let (_, d) = s.lease(WorkerId(2), 60_000, SECRET).unwrap();
        assert_eq!(s.lease_of(d).unwrap().next_seq, 1);
        s.restart_from_zero(d);
        assert_eq!((s.lease_of(d).unwrap().next_seq, s.job(j).unwrap().resume), (0, None));
    }

    #[test]
    fn restart_requeues_running_jobs() {
        let mut s = Scheduler::new(SchedConfig::default(), 41);
        s.add_job(JobId(1), SweepId(1), PointId(1), JobState::Running(AttemptId(40)), 1);
        s.add_job(JobId(2), SweepId(1), PointId(1), JobState::Done, 1);
        let (j, a) = s.lease(WorkerId(1), 0, SECRET).unwrap();
        assert_eq!((j, a), (JobId(1), AttemptId(42)));
        assert_eq!(s.job(j).unwrap().attempts, 2);
    }
}
