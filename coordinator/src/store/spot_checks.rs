//! The store's side of spot checks: each decision of the scheduler
//! (`sched.rs`: a run kept, a check's outcome, a dispute, a worker found
//! odd) is written in one transaction with the job state it changes, so
//! no reader ever sees a quarantined run served or a verdict without its
//! quarantine. Quarantined run files stay where they are (never
//! overwritten or moved); the rows that pointed to them are cleared, so
//! analysis, `pull` and twin reuse no longer see them.

use std::collections::{HashMap, HashSet};

use sqlx::Row;

use super::{Store, finish_job_tx};
use crate::CoordinatorError;
use crate::ids::{AttemptId, JobId, SweepId, WorkerId};
use crate::lifecycle::{AttemptState, CheckState, JobStatus, QuarantineCause};
use crate::record::JobSummary;
use crate::sched::{CheckOutcome, Distrusted};
use crate::spot_check::{Produced, from_hex, hex};

/// How a run kept as its job's run is recorded.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RunOrigin {
    /// The run's worker and samples' digest.
    pub produced: Produced,
    /// Where its check stands (None: not selected).
    pub check: Option<CheckState>,
}

/// A run that settled a dispute: the worker whose disputed run it
/// reproduced, and what finding the others odd changed.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Settled<'a> {
    /// The worker of the disputed run it agrees with.
    pub agrees_with: WorkerId,
    /// The odd workers' runs and leases, taken back.
    pub distrusted: &'a Distrusted,
}

/// Spot-check figures of one sweep, as stored.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct CheckCounts {
    /// Checks that agreed (or settled a dispute).
    pub confirmed: u64,
    /// Checks whose digests differed.
    pub mismatches: u64,
    /// Quarantined runs.
    pub quarantined: u64,
}

/// The job's run fields cleared and its state set: its run is no longer
/// its own.
const CLEAR_RUN: &str = "UPDATE jobs SET state = ?, error = ?, run_path = NULL, run_sha256 = NULL, run_job_id = NULL, \
     summary = NULL, run_worker_id = NULL, samples_sha256 = NULL, check_state = NULL, checkpoint_attempt = NULL, \
     checkpoint_seq = NULL, checkpoint_samples = NULL, checkpoint_path = NULL WHERE id = ?";

type Tx<'c> = sqlx::Transaction<'c, sqlx::Sqlite>;

async fn clear_run(tx: &mut Tx<'_>, job: JobId, state: JobStatus, why: &str) -> Result<(), CoordinatorError> {
    sqlx::query(CLEAR_RUN).bind(state.as_str()).bind(why).bind(job.0 as i64).execute(&mut **tx).await?;
    Ok(())
}

/// Quarantines the run the job's row holds now (file and digest), as
/// `produced` computed it.
async fn quarantine_stored(
    tx: &mut Tx<'_>,
    job: JobId,
    produced: Option<Produced>,
    (cause, open): (QuarantineCause, bool),
    now: i64,
) -> Result<(), CoordinatorError> {
    sqlx::query(
        "INSERT INTO quarantined_runs (job_id, sweep_id, worker_id, samples_sha256, run_path, run_sha256, cause, open, created_at) \
         SELECT id, sweep_id, COALESCE(?, run_worker_id, 0), COALESCE(?, samples_sha256, ''), run_path, run_sha256, ?, ?, ? \
         FROM jobs WHERE id = ?",
    )
    .bind(produced.map(|p| p.worker.0 as i64))
    .bind(produced.map(|p| hex(&p.digest)))
    .bind(cause.as_str())
    .bind(open)
    .bind(now)
    .bind(job.0 as i64)
    .execute(&mut **tx)
    .await?;
    Ok(())
}

/// Quarantines a run no job row holds (a check's, or a disputed job's new
/// run): its worker, digest and file, if one was stored.
async fn quarantine_new(
    tx: &mut Tx<'_>,
    (job, sweep): (JobId, SweepId),
    produced: Produced,
    file: Option<(&str, &str)>,
    now: i64,
) -> Result<(), CoordinatorError> {
    sqlx::query(
        "INSERT INTO quarantined_runs (job_id, sweep_id, worker_id, samples_sha256, run_path, run_sha256, cause, open, created_at) \
         VALUES (?, ?, ?, ?, ?, ?, ?, 1, ?)",
    )
    .bind(job.0 as i64)
    .bind(sweep.0 as i64)
    .bind(produced.worker.0 as i64)
    .bind(hex(&produced.digest))
    .bind(file.map(|f| f.0))
    .bind(file.map(|f| f.1))
    .bind(QuarantineCause::CheckMismatch.as_str())
    .bind(now)
    .execute(&mut **tx)
    .await?;
    Ok(())
}

async fn record_outcome(
    tx: &mut Tx<'_>,
    (job, sweep, attempt): (JobId, SweepId, AttemptId),
    (worker, against): (WorkerId, WorkerId),
    outcome: &str,
    now: i64,
) -> Result<(), CoordinatorError> {
    sqlx::query(
        "INSERT INTO spot_checks (job_id, sweep_id, attempt_id, worker_id, against_worker_id, outcome, created_at) \
         VALUES (?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(job.0 as i64)
    .bind(sweep.0 as i64)
    .bind(attempt.0 as i64)
    .bind(worker.0 as i64)
    .bind(against.0 as i64)
    .bind(outcome)
    .bind(now)
    .execute(&mut **tx)
    .await?;
    Ok(())
}

/// The job's sweep runs again (a job of it is queued again), unless a
/// user cancelled it.
async fn reopen_sweep_of(tx: &mut Tx<'_>, job: JobId) -> Result<(), CoordinatorError> {
    sqlx::query(
        "UPDATE sweeps SET state = 'running' WHERE state != 'cancelled' AND id = (SELECT sweep_id FROM jobs WHERE id = ?)",
    )
    .bind(job.0 as i64)
    .execute(&mut **tx)
    .await?;
    Ok(())
}

async fn end_attempt_only(
    tx: &mut Tx<'_>,
    attempt: AttemptId,
    state: AttemptState,
    now: i64,
) -> Result<(), CoordinatorError> {
    sqlx::query("UPDATE attempts SET state = ?, ended_at = ? WHERE id = ?")
        .bind(state.as_str())
        .bind(now)
        .bind(attempt.0 as i64)
        .execute(&mut **tx)
        .await?;
    Ok(())
}

async fn delete_chunk_rows(tx: &mut Tx<'_>, attempt: AttemptId) -> Result<(), CoordinatorError> {
    sqlx::query("DELETE FROM chunks WHERE attempt_id = ?").bind(attempt.0 as i64).execute(&mut **tx).await?;
    Ok(())
}

/// Forgets every chunk row of `attempt` and returns the files they named
/// (for the caller to remove once the transaction has committed).
pub(super) async fn take_chunk_rows(tx: &mut Tx<'_>, attempt: AttemptId) -> Result<Vec<String>, CoordinatorError> {
    let paths: Vec<String> = sqlx::query("SELECT path FROM chunks WHERE attempt_id = ?")
        .bind(attempt.0 as i64)
        .fetch_all(&mut **tx)
        .await?
        .iter()
        .map(|r| r.get(0))
        .collect();
    delete_chunk_rows(tx, attempt).await?;
    Ok(paths)
}

/// Every run of the odd workers quarantined (closed), their jobs queued
/// again (or cancelled, in a cancelled sweep), the attempts they held
/// ended as lost.
async fn withdraw(tx: &mut Tx<'_>, d: &Distrusted, now: i64) -> Result<(), CoordinatorError> {
    let why = "its run was quarantined: its worker's runs disagreed with two other workers'";
    for (jobs, state) in [(&d.requeued, JobStatus::Queued), (&d.withdrawn, JobStatus::Cancelled)] {
        for &job in jobs {
            quarantine_stored(tx, job, None, (QuarantineCause::OddWorker, false), now).await?;
            clear_run(tx, job, state, why).await?;
            reopen_sweep_of(tx, job).await?;
        }
    }
    for &(attempt, job, checks) in &d.leases {
        end_attempt_only(tx, attempt, AttemptState::Lost, now).await?;
        delete_chunk_rows(tx, attempt).await?;
        if !checks {
            sqlx::query("UPDATE jobs SET state = 'queued' WHERE id = ? AND state = 'running'")
                .bind(job.0 as i64)
                .execute(&mut **tx)
                .await?;
        }
    }
    Ok(())
}

impl Store {
    /// Records a completed run kept as its job's run ([`Store::finish_job`])
    /// with its origin, in one transaction with what judging it decided:
    /// for a run that settles a dispute, the dispute closed, the outcome
    /// recorded and the odd workers' runs quarantined.
    #[allow(clippy::too_many_arguments)]
    pub(crate) async fn finish_checked_job(
        &self,
        (attempt, job, sweep): (AttemptId, JobId, SweepId),
        summary: &JobSummary,
        run: (&str, &str),
        origin: RunOrigin,
        settled: Option<Settled<'_>>,
        now: i64,
    ) -> Result<Vec<AttemptId>, CoordinatorError> {
        let mut tx = self.write_tx().await?;
        let attempts = finish_job_tx(&mut tx, attempt, job, summary, run, now).await?;
        sqlx::query("UPDATE jobs SET run_worker_id = ?, samples_sha256 = ?, check_state = ? WHERE id = ?")
            .bind(origin.produced.worker.0 as i64)
            .bind(hex(&origin.produced.digest))
            .bind(origin.check.map(CheckState::as_str))
            .bind(job.0 as i64)
            .execute(&mut *tx)
            .await?;
        if let Some(s) = settled {
            sqlx::query("UPDATE quarantined_runs SET open = 0 WHERE job_id = ? AND open = 1")
                .bind(job.0 as i64)
                .execute(&mut *tx)
                .await?;
            record_outcome(&mut tx, (job, sweep, attempt), (origin.produced.worker, s.agrees_with), "settled", now)
                .await?;
            withdraw(&mut tx, s.distrusted, now).await?;
        }
        tx.commit().await?;
        Ok(attempts)
    }

    /// Records a disputed job's run that agrees with none of its disputed
    /// runs: quarantined (open) with its file, the job queued again.
    pub(crate) async fn quarantine_disputed_run(
        &self,
        (attempt, job, sweep): (AttemptId, JobId, SweepId),
        produced: Produced,
        run: (&str, &str),
        now: i64,
    ) -> Result<(), CoordinatorError> {
        let mut tx = self.write_tx().await?;
        end_attempt_only(&mut tx, attempt, AttemptState::Done, now).await?;
        quarantine_new(&mut tx, (job, sweep), produced, Some(run), now).await?;
        let why = "its run agrees with none of the job's disputed runs: quarantined, queued again";
        clear_run(&mut tx, job, JobStatus::Queued, why).await?;
        sqlx::query("DELETE FROM chunks WHERE attempt_id IN (SELECT id FROM attempts WHERE job_id = ?)")
            .bind(job.0 as i64)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(())
    }

    /// Records a spot-check attempt leased for a done job (the job's row
    /// is not touched).
    pub(crate) async fn start_check_attempt(
        &self,
        attempt: AttemptId,
        job: JobId,
        worker: WorkerId,
        now: i64,
    ) -> Result<(), CoordinatorError> {
        sqlx::query(
            "INSERT INTO attempts (id, job_id, worker_id, state, started_at, checks) VALUES (?, ?, ?, 'running', ?, 1)",
        )
        .bind(attempt.0 as i64)
        .bind(job.0 as i64)
        .bind(worker.0 as i64)
        .bind(now)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Ends a spot-check attempt that gave no verdict (failed, expired,
    /// handed back, cancelled) and forgets its chunks; `gave_up` records
    /// that the job's check is given up.
    pub(crate) async fn end_check_attempt(
        &self,
        (attempt, job): (AttemptId, JobId),
        state: AttemptState,
        gave_up: bool,
        now: i64,
    ) -> Result<Vec<String>, CoordinatorError> {
        let mut tx = self.write_tx().await?;
        end_attempt_only(&mut tx, attempt, state, now).await?;
        let paths = take_chunk_rows(&mut tx, attempt).await?;
        if gave_up {
            sqlx::query("UPDATE jobs SET check_state = ? WHERE id = ?")
                .bind(CheckState::GaveUp.as_str())
                .bind(job.0 as i64)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(paths)
    }

    /// Records a spot check's verdict with its consequence, in one
    /// transaction: agreeing, the job's run confirmed; differing, the
    /// stored run and the check's quarantined (open: the dispute) and the
    /// job queued again with its sweep running. The check's chunks are
    /// forgotten either way (its run is compared, not kept).
    pub(crate) async fn record_check(
        &self,
        (attempt, job, sweep): (AttemptId, JobId, SweepId),
        outcome: CheckOutcome,
        now: i64,
    ) -> Result<(), CoordinatorError> {
        let mut tx = self.write_tx().await?;
        end_attempt_only(&mut tx, attempt, AttemptState::Done, now).await?;
        delete_chunk_rows(&mut tx, attempt).await?;
        let ids = (job, sweep, attempt);
        match outcome {
            CheckOutcome::Confirmed { original, check } => {
                sqlx::query("UPDATE jobs SET check_state = ? WHERE id = ?")
                    .bind(CheckState::Confirmed.as_str())
                    .bind(job.0 as i64)
                    .execute(&mut *tx)
                    .await?;
                record_outcome(&mut tx, ids, (check.worker, original.worker), "confirmed", now).await?;
            }
            CheckOutcome::Mismatch { original, check } => {
                record_outcome(&mut tx, ids, (check.worker, original.worker), "mismatch", now).await?;
                quarantine_stored(&mut tx, job, Some(original), (QuarantineCause::CheckMismatch, true), now).await?;
                quarantine_new(&mut tx, (job, sweep), check, None, now).await?;
                let why = format!(
                    "spot check: worker {}'s run differs from worker {}'s; both quarantined, queued again for \
                     another worker",
                    check.worker, original.worker
                );
                clear_run(&mut tx, job, JobStatus::Queued, &why).await?;
                reopen_sweep_of(&mut tx, job).await?;
            }
        }
        tx.commit().await?;
        Ok(())
    }

    /// Drops the pending checks of a cancelled sweep's done jobs (their
    /// runs stay unconfirmed, and reusable like any run never selected).
    pub(crate) async fn drop_pending_checks(&self, sweep: SweepId) -> Result<(), CoordinatorError> {
        sqlx::query("UPDATE jobs SET check_state = NULL WHERE sweep_id = ? AND check_state = ?")
            .bind(sweep.0 as i64)
            .bind(CheckState::Pending.as_str())
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// The open disputes: each disputed job's quarantined runs (worker and
    /// digest), which its next run is compared with.
    pub(crate) async fn open_disputes(&self) -> Result<HashMap<JobId, Vec<Produced>>, CoordinatorError> {
        let rows =
            sqlx::query("SELECT job_id, worker_id, samples_sha256 FROM quarantined_runs WHERE open = 1 ORDER BY id")
                .fetch_all(&self.pool)
                .await?;
        let mut out: HashMap<JobId, Vec<Produced>> = HashMap::new();
        for r in rows {
            let job = JobId(r.get::<i64, _>(0) as u64);
            let text: String = r.get(2);
            let digest = from_hex(&text).ok_or_else(|| {
                CoordinatorError::Storage(format!(
                    "quarantined run of job {job}: samples_sha256 {text:?} is not 64 hex digits"
                ))
            })?;
            out.entry(job).or_default().push(Produced { worker: WorkerId(r.get::<i64, _>(1) as u64), digest });
        }
        Ok(out)
    }

    /// Jobs with a quarantined run (their next run file is stored under a
    /// name of its own).
    pub(crate) async fn jobs_with_quarantined_runs(&self) -> Result<HashSet<JobId>, CoordinatorError> {
        let rows = sqlx::query("SELECT DISTINCT job_id FROM quarantined_runs").fetch_all(&self.pool).await?;
        Ok(rows.iter().map(|r| JobId(r.get::<i64, _>(0) as u64)).collect())
    }

    /// Each sweep's spot-check figures.
    pub(crate) async fn check_counts(&self) -> Result<HashMap<SweepId, CheckCounts>, CoordinatorError> {
        let mut out: HashMap<SweepId, CheckCounts> = HashMap::new();
        for r in sqlx::query("SELECT sweep_id, outcome, COUNT(*) FROM spot_checks GROUP BY sweep_id, outcome")
            .fetch_all(&self.pool)
            .await?
        {
            let c = out.entry(SweepId(r.get::<i64, _>(0) as u64)).or_default();
            let n = r.get::<i64, _>(2) as u64;
            match r.get::<String, _>(1).as_str() {
                "mismatch" => c.mismatches += n,
                _ => c.confirmed += n,
            }
        }
        for r in sqlx::query("SELECT sweep_id, COUNT(*) FROM quarantined_runs GROUP BY sweep_id")
            .fetch_all(&self.pool)
            .await?
        {
            out.entry(SweepId(r.get::<i64, _>(0) as u64)).or_default().quarantined = r.get::<i64, _>(1) as u64;
        }
        Ok(out)
    }
}
