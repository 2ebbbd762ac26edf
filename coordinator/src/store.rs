//! Durable state in SQLite (sqlx): sweeps, points, jobs, attempts, workers,
//! stored chunks, point analyses and extrapolations. WAL mode; versioned
//! migrations in `coordinator/migrations/`. One data directory holds the
//! database and the Parquet files (`chunks/`, `runs/`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use granflux_format::RunSpec;
use sqlx::Row;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous};

use crate::CoordinatorError;
use crate::ids::{AttemptId, JobId, PointId, SweepId, WorkerId};
use crate::lifecycle::{AttemptState, CheckState, JobStatus, SweepState};
use crate::record::{GroupRecord, JobSummary, SpecRecord};
use crate::sched::Resume;
use crate::sweep::{AnalysisSettings, Sweep, job_seed};
use crate::target::{Target, TargetState};
use granflux_analysis::report::PointRecord;

mod spot_checks;

pub(crate) use spot_checks::{CheckCounts, RunOrigin, Settled};

static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations");

/// The columns of [`PointSql`], as a literal (sqlx takes only static SQL).
macro_rules! point_cols {
    () => {
        "id, sweep_id, spec, group_key, analysis, analysis_error, target, target_state, analysis_settings"
    };
}

/// The columns of [`JobSql`].
macro_rules! job_cols {
    () => {
        "id, sweep_id, point_id, replica, seed, state, attempts, summary, error, run_path, \
         checkpoint_attempt, checkpoint_seq, checkpoint_samples, checkpoint_path, run_sha256, run_job_id, \
         run_worker_id, samples_sha256, check_state"
    };
}

/// A `points` row as SQLite holds it.
#[derive(sqlx::FromRow)]
struct PointSql {
    id: i64,
    sweep_id: i64,
    spec: String,
    group_key: String,
    analysis: Option<String>,
    analysis_error: Option<String>,
    target: Option<String>,
    target_state: Option<String>,
    analysis_settings: Option<String>,
}

impl TryFrom<PointSql> for PointRow {
    type Error = CoordinatorError;
    fn try_from(r: PointSql) -> Result<Self, CoordinatorError> {
        let what = |k: &str| format!("stored {k} of point {}", r.id);
        let settings = match &r.analysis_settings {
            None => AnalysisSettings::legacy(),
            Some(text) => AnalysisSettings::from_json(text, &what("analysis_settings"))?,
        };
        let target_state = match r.target_state.as_deref() {
            None => None,
            Some(t) => Some(
                TargetState::parse(t)
                    .ok_or_else(|| CoordinatorError::Storage(format!("{}: {t:?}", what("target_state"))))?,
            ),
        };
        Ok(PointRow {
            id: PointId(r.id as u64),
            sweep: SweepId(r.sweep_id as u64),
            spec: from_json::<SpecRecord>(&r.spec, &what("spec"))?.to_spec()?,
            group_key: r.group_key,
            analysis: r.analysis.as_deref().map(|a| from_json(a, &what("analysis"))).transpose()?,
            analysis_error: r.analysis_error,
            target: r.target.as_deref().map(|t| from_json(t, &what("target"))).transpose()?,
            target_state,
            settings,
        })
    }
}

/// A `jobs` row as SQLite holds it.
#[derive(sqlx::FromRow)]
struct JobSql {
    id: i64,
    sweep_id: i64,
    point_id: i64,
    replica: i64,
    seed: i64,
    state: String,
    attempts: i64,
    summary: Option<String>,
    error: Option<String>,
    run_path: Option<String>,
    checkpoint_attempt: Option<i64>,
    checkpoint_seq: Option<i64>,
    checkpoint_samples: Option<i64>,
    checkpoint_path: Option<String>,
    run_sha256: Option<String>,
    run_job_id: Option<i64>,
    run_worker_id: Option<i64>,
    samples_sha256: Option<String>,
    check_state: Option<String>,
}

impl TryFrom<JobSql> for JobRow {
    type Error = CoordinatorError;
    fn try_from(r: JobSql) -> Result<Self, CoordinatorError> {
        let checkpoint = match (r.checkpoint_attempt, r.checkpoint_seq, r.checkpoint_samples, r.checkpoint_path) {
            (Some(a), Some(seq), Some(samples), Some(path)) => {
                Some((Resume { attempt: AttemptId(a as u64), next_seq: seq as u64 + 1, samples: samples as u64 }, path))
            }
            _ => None,
        };
        Ok(JobRow {
            id: JobId(r.id as u64),
            sweep: SweepId(r.sweep_id as u64),
            point: PointId(r.point_id as u64),
            replica: r.replica as u32,
            seed: r.seed as u64,
            state: r.state.parse()?,
            attempts: r.attempts as u32,
            summary: r
                .summary
                .as_deref()
                .map(|s| from_json(s, &format!("stored summary of job {}", r.id)))
                .transpose()?,
            error: r.error,
            run_path: r.run_path,
            run_sha256: r.run_sha256,
            run_job: r.run_job_id.map(|j| JobId(j as u64)),
            checkpoint,
            run_worker: r.run_worker_id.map(|w| WorkerId(w as u64)),
            samples_sha256: r.samples_sha256,
            check: r.check_state.as_deref().map(str::parse).transpose()?,
        })
    }
}

/// A `sweeps` row as SQLite holds it.
#[derive(sqlx::FromRow)]
struct SweepSql {
    id: i64,
    name: String,
    state: String,
    created_at: i64,
    seed: i64,
    force: bool,
    verify_fraction: f64,
}

/// The database and the data directory.
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
    dir: PathBuf,
    /// A reader's private copy of the database, when it reads one
    /// ([`Store::open_reader`]); kept as long as the pool.
    _snapshot: Option<std::sync::Arc<crate::reader::Snapshot>>,
}

/// A job row as loaded at start-up or for tables.
#[derive(Debug, Clone)]
pub struct JobRow {
    /// Id.
    pub id: JobId,
    /// Sweep.
    pub sweep: SweepId,
    /// Point.
    pub point: PointId,
    /// Replica index within the point.
    pub replica: u32,
    /// Seed.
    pub seed: u64,
    /// State.
    pub state: JobStatus,
    /// Attempts so far.
    pub attempts: u32,
    /// Completion summary when done.
    pub summary: Option<JobSummary>,
    /// Last error.
    pub error: Option<String>,
    /// Stored time series, relative to the data directory.
    pub run_path: Option<String>,
    /// SHA-256 of the run file, recorded when it was assembled (None for
    /// files stored before checksums were recorded).
    pub run_sha256: Option<String>,
    /// The job the run file was written for (its metadata's `job_id`; a
    /// reused job shares an earlier job's file).
    pub run_job: Option<JobId>,
    /// The checkpoint its next attempt resumes from, with its file.
    pub checkpoint: Option<(Resume, String)>,
    /// The worker that produced its run (None before spot checks existed).
    pub run_worker: Option<WorkerId>,
    /// The digest of its run's samples (lowercase hex; None before spot
    /// checks existed).
    pub samples_sha256: Option<String>,
    /// Where its spot check stands, if it was selected for one.
    pub check: Option<CheckState>,
}

/// Where and when a job's successful attempt ran.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JobHost {
    /// The worker's host name.
    pub hostname: Option<String>,
    /// Unix seconds.
    pub started_at: i64,
    /// Unix seconds.
    pub ended_at: Option<i64>,
}

/// A point row.
#[derive(Debug, Clone)]
pub struct PointRow {
    /// Id.
    pub id: PointId,
    /// Sweep.
    pub sweep: SweepId,
    /// The run specification (seed 0).
    pub spec: RunSpec,
    /// Extrapolation group text.
    pub group_key: String,
    /// Analysis result, when computed.
    pub analysis: Option<PointRecord>,
    /// Why the analysis failed, when it did.
    pub analysis_error: Option<String>,
    /// Precision target, when the point has one.
    pub target: Option<Target>,
    /// Where the target stands.
    pub target_state: Option<TargetState>,
    /// How its runs are analysed ([`AnalysisSettings::legacy`] for points
    /// stored before the settings were recorded).
    pub settings: AnalysisSettings,
}

/// A sweep row.
#[derive(Debug, Clone)]
pub struct SweepRow {
    /// Id.
    pub id: SweepId,
    /// Name.
    pub name: String,
    /// State.
    pub state: SweepState,
    /// Unix seconds.
    pub created_at: i64,
    /// Sweep seed (job seeds derive from it).
    pub seed: u64,
    /// Submitted with --force (runs added by targets are recomputed too).
    pub force: bool,
    /// The fraction of its jobs spot-checked (0 for sweeps stored before
    /// spot checks existed).
    pub verify_fraction: f64,
}

/// A stored chunk.
#[derive(Debug, Clone)]
pub struct ChunkRow {
    /// Sequence number.
    pub seq: u64,
    /// First sample index.
    pub first_sample: u64,
    /// Samples.
    pub rows: u64,
    /// File, relative to the data directory.
    pub path: String,
}

/// Inserts one job at (sweep, point, replica), reusing a finished identical
/// job (same [`job_key`]) unless `force`. The reused run file is verified
/// first ([`crate::integrity::verify_run`]); one that fails is refused,
/// naming the file.
async fn insert_job(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    dir: &Path,
    (sweep_id, point_id, replica): (i64, i64, u32),
    spec: &RunSpec,
    seed: u64,
    force: bool,
) -> Result<NewJob, CoordinatorError> {
    let key = job_key(spec, seed);
    let stored = if force { None } else { stored_twin(tx, &key).await? };
    if let Some(t) = &stored {
        verify_blocking(dir, &t.run_path, t.run_sha256.clone(), t.run_job).await?;
    }
    let reused = stored.is_some();
    let run_worker = stored.as_ref().and_then(|t| t.run_worker);
    let digest = stored.as_ref().and_then(|t| t.samples_sha256.clone());
    let (state, run_path, summary, sha, run_job) = match stored {
        Some(t) => (JobStatus::Done, Some(t.run_path), t.summary, t.run_sha256, Some(t.run_job.0 as i64)),
        None => (JobStatus::Queued, None, None, None, None),
    };
    let job_id: i64 = sqlx::query(
        "INSERT INTO jobs (sweep_id, point_id, replica, seed, state, job_key, run_path, summary, run_sha256, run_job_id, run_worker_id, samples_sha256) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
    )
    .bind(sweep_id)
    .bind(point_id)
    .bind(i64::from(replica))
    .bind(seed as i64)
    .bind(state.as_str())
    .bind(&key)
    .bind(run_path)
    .bind(summary)
    .bind(sha)
    .bind(run_job)
    .bind(run_worker.map(|w| w.0 as i64))
    .bind(digest)
    .fetch_one(&mut **tx)
    .await?
    .get(0);
    Ok(NewJob { id: JobId(job_id as u64), replica, seed, reused, run_worker })
}

/// A finished job's stored run, as another job with the same key may reuse it.
#[derive(Debug, Clone)]
pub struct StoredRun {
    /// The job whose row holds it.
    pub job: JobId,
    /// Run file, relative to the data directory.
    pub run_path: String,
    /// Completion summary (JSON text).
    pub summary: Option<String>,
    /// Its SHA-256, when recorded.
    pub run_sha256: Option<String>,
    /// The job the file was written for.
    pub run_job: JobId,
    /// The worker that produced it, when recorded.
    pub run_worker: Option<WorkerId>,
    /// Its samples' digest (hex), when recorded.
    pub samples_sha256: Option<String>,
}

async fn stored_twin(conn: &mut sqlx::SqliteConnection, key: &str) -> Result<Option<StoredRun>, CoordinatorError> {
    Ok(sqlx::query(
        "SELECT id, run_path, summary, run_sha256, COALESCE(run_job_id, id), run_worker_id, samples_sha256 FROM jobs WHERE job_key = ? AND state = 'done' AND run_path IS NOT NULL AND (check_state IS NULL OR check_state != 'pending') ORDER BY id LIMIT 1",
    )
    .bind(key)
    .fetch_optional(conn)
    .await?
    .map(|r| StoredRun {
        job: JobId(r.get::<i64, _>(0) as u64),
        run_path: r.get(1),
        summary: r.get(2),
        run_sha256: r.get(3),
        run_job: JobId(r.get::<i64, _>(4) as u64),
        run_worker: r.get::<Option<i64>, _>(5).map(|w| WorkerId(w as u64)),
        samples_sha256: r.get(6),
    }))
}

/// [`crate::integrity::verify_run`] on a blocking thread.
pub(crate) async fn verify_blocking(
    dir: &Path,
    rel: &str,
    sha256: Option<String>,
    job: JobId,
) -> Result<(), CoordinatorError> {
    let (dir, rel) = (dir.to_path_buf(), rel.to_string());
    tokio::task::spawn_blocking(move || crate::integrity::verify_run(&dir, &rel, sha256.as_deref(), job))
        .await
        .map_err(|e| CoordinatorError::Storage(format!("run-file check: {e}")))?
}

/// JSON form of a run specification (the seed is stored per job).
pub(crate) fn spec_to_json(spec: &RunSpec) -> String {
    serde_json::to_string(&SpecRecord::from(spec)).expect("a spec serialises")
}

/// Decodes a JSON column, naming what it holds when it cannot.
fn from_json<T: serde::de::DeserializeOwned>(text: &str, what: &str) -> Result<T, CoordinatorError> {
    serde_json::from_str(text).map_err(|e| CoordinatorError::Storage(format!("{what}: {e}")))
}

/// A job created with a new sweep.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NewJob {
    /// Id.
    pub id: JobId,
    /// Replica index within its point.
    pub replica: u32,
    /// Seed.
    pub seed: u64,
    /// True when an identical stored job's data was taken instead of a run.
    pub reused: bool,
    /// The worker that produced the reused run, when recorded.
    pub run_worker: Option<WorkerId>,
}

/// Ids created for a new sweep: per point, its jobs.
pub(crate) type SweepIds = (SweepId, Vec<(PointId, Vec<NewJob>)>);

/// What makes two jobs identical: every parameter, the seed and the engine
/// version (a new engine version recomputes).
/// The shells sampled are part of it (a shell-1 run file lacks the other
/// modes), but not of [`crate::sweep::canonical`], so that a job's seed,
/// and with it its dynamics, does not depend on which modes it samples.
pub(crate) fn job_key(spec: &RunSpec, seed: u64) -> String {
    let shells = match spec.shells.get() {
        1 => String::new(),
        s => format!(" shells={s}"),
    };
    format!("{}{shells} seed={seed} engine_version={}", crate::sweep::canonical(spec), granflux_engine::ENGINE_VERSION)
}

/// The database's file name inside the data directory.
pub const DB_FILE: &str = "granflux.sqlite";

/// Run files (`*.parquet`) under `dir`, at any depth.
fn count_run_files(dir: &Path) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else { return 0 };
    entries
        .flatten()
        .map(|e| {
            let p = e.path();
            if p.is_dir() { count_run_files(&p) } else { usize::from(p.extension().is_some_and(|x| x == "parquet")) }
        })
        .sum()
}

fn lost_database(dir: &Path, runs: usize, what: &str) -> CoordinatorError {
    CoordinatorError::InUse(format!(
        "data directory {}: {runs} run files are stored under runs/, but the database {DB_FILE} {what}; granflux \
         will not start over on top of them (the next sweep would reuse stored sweep and job ids). Restore {DB_FILE} \
         (with its -wal file) from a backup, or move runs/ away to start a new directory",
        dir.display()
    ))
}

impl Store {
    /// Opens (creating if needed) the data directory and its database, and
    /// applies the migrations.
    ///
    /// A directory that holds run files but no database, or an empty one, is
    /// refused: its sweeps' records are lost, and starting over would hand
    /// out sweep and job ids that name the stored files of other sweeps.
    pub async fn open(dir: &Path) -> Result<Self, CoordinatorError> {
        let db = dir.join(DB_FILE);
        let had_db = db.metadata().is_ok_and(|m| m.len() > 0);
        let runs = count_run_files(&dir.join("runs"));
        if !had_db && runs > 0 {
            return Err(lost_database(dir, runs, "is missing or empty"));
        }
        std::fs::create_dir_all(dir.join("chunks"))
            .and_then(|_| std::fs::create_dir_all(dir.join("runs")))
            .map_err(|e| CoordinatorError::Storage(format!("{}: {e}", dir.display())))?;
        let opts = SqliteConnectOptions::new()
            .filename(&db)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(std::time::Duration::from_secs(10));
        let pool = SqlitePoolOptions::new().max_connections(4).connect_with(opts).await?;
        MIGRATOR.run(&pool).await?;
        let sweeps: i64 = sqlx::query("SELECT COUNT(*) FROM sweeps").fetch_one(&pool).await?.get(0);
        if sweeps == 0 && runs > 0 {
            return Err(lost_database(dir, runs, "holds no sweeps"));
        }
        Ok(Store { pool, dir: dir.to_path_buf(), _snapshot: None })
    }

    /// Opens a data directory's database for reading only, writing nothing
    /// to the directory (`crate::reader`): beside a live coordinator, after
    /// a clean stop, and after a coordinator was killed with transactions
    /// left in its write-ahead log. Applies no migration: check
    /// [`crate::schema_versions`] first.
    pub async fn open_reader(dir: &Path) -> Result<Self, CoordinatorError> {
        let (opts, snapshot) = crate::reader::reader_options(dir)?;
        let pool = SqlitePoolOptions::new().max_connections(2).connect_with(opts).await?;
        Ok(Store { pool, dir: dir.to_path_buf(), _snapshot: snapshot.map(std::sync::Arc::new) })
    }

    /// The data directory.
    /// A write transaction that takes SQLite's write lock at BEGIN
    /// (IMMEDIATE), waiting up to the busy timeout for it. A deferred
    /// transaction that reads first and writes later fails at once with
    /// "database is locked" when another writer committed in between (WAL
    /// cannot upgrade a stale read snapshot); that failed a completion under
    /// load (tests/e2e/faults.rs).
    async fn write_tx(&self) -> Result<sqlx::Transaction<'static, sqlx::Sqlite>, CoordinatorError> {
        Ok(self.pool.begin_with("BEGIN IMMEDIATE").await?)
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// A small real write to the data directory (a 64 KiB file, synced and
    /// removed) and to SQLite (its `user_version` written back unchanged,
    /// which commits a page), to learn whether both can be written again
    /// after a storage error.
    pub async fn probe_write(&self) -> Result<(), CoordinatorError> {
        let path = self.dir.join(".storage-probe");
        tokio::task::spawn_blocking(move || {
            use std::io::Write;
            let written =
                std::fs::File::create(&path).and_then(|mut f| f.write_all(&[0u8; 1 << 16]).and_then(|_| f.sync_all()));
            let _ = std::fs::remove_file(&path);
            written.map_err(|e| CoordinatorError::Storage(format!("{}: {e}", path.display())))
        })
        .await
        .map_err(|e| CoordinatorError::Storage(format!("storage probe: {e}")))??;
        let version: i64 = sqlx::query("PRAGMA user_version").fetch_one(&self.pool).await?.get(0);
        sqlx::query(sqlx::AssertSqlSafe(format!("PRAGMA user_version = {version}"))).execute(&self.pool).await?;
        Ok(())
    }

    /// Ends a handed-back attempt (`lost`: its worker stopped) and queues
    /// its job with `attempts` counted.
    pub async fn hand_back(
        &self,
        attempt: AttemptId,
        job: JobId,
        attempts: u32,
        note: &str,
        now: i64,
    ) -> Result<(), CoordinatorError> {
        let mut tx = self.write_tx().await?;
        sqlx::query("UPDATE attempts SET state = 'lost', ended_at = ? WHERE id = ?")
            .bind(now)
            .bind(attempt.0 as i64)
            .execute(&mut *tx)
            .await?;
        sqlx::query("UPDATE jobs SET state = 'queued', attempts = ?, error = ? WHERE id = ?")
            .bind(attempts as i64)
            .bind(note)
            .bind(job.0 as i64)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(())
    }

    /// Queues failed jobs again with their attempt counts reset, and marks
    /// their sweep running.
    pub async fn retry_jobs(&self, sweep: SweepId, jobs: &[JobId]) -> Result<(), CoordinatorError> {
        let mut tx = self.write_tx().await?;
        for j in jobs {
            sqlx::query("UPDATE jobs SET state = 'queued', attempts = 0, checkpoint_attempt = NULL, checkpoint_seq = NULL, checkpoint_samples = NULL, checkpoint_path = NULL WHERE id = ? AND state = 'failed'")
                .bind(j.0 as i64)
                .execute(&mut *tx)
                .await?;
        }
        sqlx::query("UPDATE sweeps SET state = 'running' WHERE id = ? AND state != 'cancelled'")
            .bind(sweep.0 as i64)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(())
    }

    /// A done job other than `job` with the key `key` and a stored run.
    pub async fn done_twin(&self, key: &str, job: JobId) -> Result<Option<StoredRun>, CoordinatorError> {
        let mut conn = self.pool.acquire().await?;
        Ok(stored_twin(&mut conn, key).await?.filter(|t| t.job != job))
    }

    /// Marks a queued job done with its twin's stored run (no attempt ran).
    pub async fn adopt_twin(&self, job: JobId, twin: &StoredRun) -> Result<(), CoordinatorError> {
        sqlx::query(
            "UPDATE jobs SET state = 'done', run_path = ?, summary = ?, run_sha256 = ?, run_job_id = ?, run_worker_id = ?, samples_sha256 = ?, error = NULL WHERE id = ?",
        )
        .bind(&twin.run_path)
        .bind(&twin.summary)
        .bind(&twin.run_sha256)
        .bind(twin.run_job.0 as i64)
        .bind(twin.run_worker.map(|w| w.0 as i64))
        .bind(&twin.samples_sha256)
        .bind(job.0 as i64)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Verifies a job's run file, if it has one, before it is served
    /// ([`crate::integrity::verify_run`]; the error names the file).
    pub async fn verify_job_run(&self, job: &JobRow) -> Result<(), CoordinatorError> {
        match &job.run_path {
            Some(rel) => verify_blocking(&self.dir, rel, job.run_sha256.clone(), job.run_job.unwrap_or(job.id)).await,
            None => Ok(()),
        }
    }

    /// Stores a sweep with its points and jobs in one transaction.
    pub async fn insert_sweep(
        &self,
        sweep: &Sweep,
        toml: &str,
        seeds: &[Vec<u64>],
        force: bool,
        now: i64,
    ) -> Result<SweepIds, CoordinatorError> {
        let mut tx = self.write_tx().await?;
        let sweep_id: i64 = sqlx::query(
            "INSERT INTO sweeps (name, toml, state, seed, created_at, force, verify_fraction) VALUES (?, ?, 'running', ?, ?, ?, ?) RETURNING id",
        )
        .bind(&sweep.name)
        .bind(toml)
        .bind(sweep.seed as i64)
        .bind(now)
        .bind(force)
        .bind(sweep.verify_fraction)
        .fetch_one(&mut *tx)
        .await?
        .get(0);
        let mut out = Vec::with_capacity(sweep.points.len());
        for (idx, (point, point_seeds)) in sweep.points.iter().zip(seeds).enumerate() {
            let point_id: i64 = sqlx::query(
                "INSERT INTO points (sweep_id, idx, spec, group_key, n, target, target_state, analysis_settings) VALUES (?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
            )
            .bind(sweep_id)
            .bind(idx as i64)
            .bind(spec_to_json(&point.spec))
            .bind(point.group.text())
            .bind(point.spec.n as i64)
            .bind(point.target.map(|t| serde_json::to_string(&t).expect("a target serialises")))
            .bind(point.target.map(|_| TargetState::Running.as_str()))
            .bind(point.analysis.to_json())
            .fetch_one(&mut *tx)
            .await?
            .get(0);
            let mut jobs = Vec::with_capacity(point_seeds.len());
            for (replica, &seed) in point_seeds.iter().enumerate() {
                let place = (sweep_id, point_id, replica as u32);
                jobs.push(insert_job(&mut tx, &self.dir, place, &point.spec, seed, force).await?);
            }
            out.push((PointId(point_id as u64), jobs));
        }
        tx.commit().await?;
        Ok((SweepId(sweep_id as u64), out))
    }

    /// Adds replicas `from..to` to a point (a precision target asked for
    /// them), with the seeds `granflux` derives for those replicas, reusing
    /// identical stored jobs unless `force`. One transaction.
    pub async fn add_jobs(
        &self,
        sweep: SweepId,
        sweep_seed: u64,
        point: PointId,
        spec: &RunSpec,
        replicas: std::ops::Range<u32>,
        force: bool,
    ) -> Result<Vec<NewJob>, CoordinatorError> {
        let mut tx = self.write_tx().await?;
        let mut jobs = Vec::with_capacity(replicas.len());
        for replica in replicas {
            let seed = job_seed(sweep_seed, spec, replica);
            let place = (sweep.0 as i64, point.0 as i64, replica);
            jobs.push(insert_job(&mut tx, &self.dir, place, spec, seed, force).await?);
        }
        tx.commit().await?;
        Ok(jobs)
    }

    /// Records where a point's target stands.
    pub async fn set_target_state(&self, point: PointId, state: TargetState) -> Result<(), CoordinatorError> {
        sqlx::query("UPDATE points SET target_state = ? WHERE id = ?")
            .bind(state.as_str())
            .bind(point.0 as i64)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Registers a worker.
    pub async fn insert_worker(
        &self,
        hostname: &str,
        slots: u32,
        version: &str,
        now: i64,
    ) -> Result<WorkerId, CoordinatorError> {
        let id: i64 = sqlx::query(
            "INSERT INTO workers (hostname, slots, version, registered_at) VALUES (?, ?, ?, ?) RETURNING id",
        )
        .bind(hostname)
        .bind(slots as i64)
        .bind(version)
        .bind(now)
        .fetch_one(&self.pool)
        .await?
        .get(0);
        Ok(WorkerId(id as u64))
    }

    /// Records a new attempt and the job's state.
    pub async fn start_attempt(
        &self,
        attempt: AttemptId,
        job: JobId,
        worker: WorkerId,
        attempts: u32,
        now: i64,
    ) -> Result<(), CoordinatorError> {
        let mut tx = self.write_tx().await?;
        sqlx::query("INSERT INTO attempts (id, job_id, worker_id, state, started_at) VALUES (?, ?, ?, 'running', ?)")
            .bind(attempt.0 as i64)
            .bind(job.0 as i64)
            .bind(worker.0 as i64)
            .bind(now)
            .execute(&mut *tx)
            .await?;
        sqlx::query("UPDATE jobs SET state = 'running', attempts = ? WHERE id = ?")
            .bind(attempts as i64)
            .bind(job.0 as i64)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(())
    }

    /// The attempts of each job that ended in an expired lease (a job
    /// retried by a user keeps those of before the retry here; the
    /// scheduler counts at most its `attempts` of them).
    pub async fn expired_attempts(&self) -> Result<HashMap<JobId, u32>, CoordinatorError> {
        let rows = sqlx::query("SELECT job_id, COUNT(*) FROM attempts WHERE state = 'expired' GROUP BY job_id")
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.iter().map(|r| (JobId(r.get::<i64, _>(0) as u64), r.get::<i64, _>(1) as u32)).collect())
    }

    /// Ends an attempt and sets its job's state (and error, if any).
    pub async fn end_attempt(
        &self,
        attempt: AttemptId,
        attempt_state: AttemptState,
        job: JobId,
        job_state: JobStatus,
        error: Option<&str>,
        now: i64,
    ) -> Result<(), CoordinatorError> {
        let mut tx = self.write_tx().await?;
        sqlx::query("UPDATE attempts SET state = ?, ended_at = ? WHERE id = ?")
            .bind(attempt_state.as_str())
            .bind(now)
            .bind(attempt.0 as i64)
            .execute(&mut *tx)
            .await?;
        sqlx::query("UPDATE jobs SET state = ?, error = COALESCE(?, error) WHERE id = ?")
            .bind(job_state.as_str())
            .bind(error)
            .bind(job.0 as i64)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(())
    }

    /// Marks a job done with its summary and stored file, and forgets the
    /// chunks of every attempt at it (the run file now holds the series).
    /// Returns the ids of those attempts, whose chunk directories go next.
    pub async fn finish_job(
        &self,
        attempt: AttemptId,
        job: JobId,
        summary: &JobSummary,
        run_path: &str,
        run_sha256: &str,
        now: i64,
    ) -> Result<Vec<AttemptId>, CoordinatorError> {
        let mut tx = self.write_tx().await?;
        let attempts = finish_job_tx(&mut tx, attempt, job, summary, (run_path, run_sha256), now).await?;
        tx.commit().await?;
        Ok(attempts)
    }

    /// Records a job's newest checkpoint: `resume` (its chunks are those of
    /// `resume.attempt` below `resume.next_seq`) and its file.
    pub async fn set_checkpoint(&self, job: JobId, resume: Resume, path: &str) -> Result<(), CoordinatorError> {
        sqlx::query("UPDATE jobs SET checkpoint_attempt = ?, checkpoint_seq = ?, checkpoint_samples = ?, checkpoint_path = ? WHERE id = ?")
            .bind(resume.attempt.0 as i64)
            .bind(resume.next_seq as i64 - 1)
            .bind(resume.samples as i64)
            .bind(path)
            .bind(job.0 as i64)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Forgets a job's checkpoint (its next attempt starts from zero).
    pub async fn clear_checkpoint(&self, job: JobId) -> Result<(), CoordinatorError> {
        sqlx::query("UPDATE jobs SET checkpoint_attempt = NULL, checkpoint_seq = NULL, checkpoint_samples = NULL, checkpoint_path = NULL WHERE id = ?")
            .bind(job.0 as i64)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Hands the chunks before a job's checkpoint from the attempt that
    /// stored them to the attempt resuming it, and drops that attempt's later
    /// chunks, in one transaction. Returns the paths of the dropped chunks.
    pub async fn hand_over_chunks(
        &self,
        job: JobId,
        resume: Resume,
        to: AttemptId,
    ) -> Result<Vec<String>, CoordinatorError> {
        let mut tx = self.write_tx().await?;
        sqlx::query("UPDATE chunks SET attempt_id = ? WHERE attempt_id = ? AND seq < ?")
            .bind(to.0 as i64)
            .bind(resume.attempt.0 as i64)
            .bind(resume.next_seq as i64)
            .execute(&mut *tx)
            .await?;
        let dropped: Vec<String> = sqlx::query("SELECT path FROM chunks WHERE attempt_id = ?")
            .bind(resume.attempt.0 as i64)
            .fetch_all(&mut *tx)
            .await?
            .iter()
            .map(|r| r.get(0))
            .collect();
        sqlx::query("DELETE FROM chunks WHERE attempt_id = ?").bind(resume.attempt.0 as i64).execute(&mut *tx).await?;
        sqlx::query("UPDATE jobs SET checkpoint_attempt = ? WHERE id = ?")
            .bind(to.0 as i64)
            .bind(job.0 as i64)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(dropped)
    }

    /// Drops every chunk of `attempt` (a resumed attempt restarting from zero).
    pub async fn delete_chunks_of(&self, attempt: AttemptId) -> Result<Vec<String>, CoordinatorError> {
        let mut tx = self.write_tx().await?;
        let paths = spot_checks::take_chunk_rows(&mut tx, attempt).await?;
        tx.commit().await?;
        Ok(paths)
    }

    /// Every file (relative path) the database still refers to under
    /// `chunks/` and `checkpoints/`.
    pub async fn referenced_files(&self) -> Result<std::collections::HashSet<String>, CoordinatorError> {
        let mut out = std::collections::HashSet::new();
        for r in sqlx::query("SELECT path FROM chunks").fetch_all(&self.pool).await? {
            out.insert(r.get::<String, _>(0));
        }
        for r in sqlx::query("SELECT checkpoint_path FROM jobs WHERE checkpoint_path IS NOT NULL")
            .fetch_all(&self.pool)
            .await?
        {
            out.insert(r.get::<String, _>(0));
        }
        Ok(out)
    }

    /// Sets the state of jobs (e.g. cancelled).
    pub async fn set_jobs_state(&self, jobs: &[JobId], state: JobStatus) -> Result<(), CoordinatorError> {
        let mut tx = self.write_tx().await?;
        for j in jobs {
            sqlx::query("UPDATE jobs SET state = ? WHERE id = ?")
                .bind(state.as_str())
                .bind(j.0 as i64)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Sets a sweep's state.
    pub async fn set_sweep_state(&self, sweep: SweepId, state: SweepState) -> Result<(), CoordinatorError> {
        sqlx::query("UPDATE sweeps SET state = ? WHERE id = ?")
            .bind(state.as_str())
            .bind(sweep.0 as i64)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Records a stored chunk file (idempotent on (attempt, seq)).
    pub async fn insert_chunk(
        &self,
        attempt: AttemptId,
        seq: u64,
        first: u64,
        rows: u64,
        path: &str,
    ) -> Result<(), CoordinatorError> {
        sqlx::query("INSERT OR IGNORE INTO chunks (attempt_id, seq, first_sample, rows, path) VALUES (?, ?, ?, ?, ?)")
            .bind(attempt.0 as i64)
            .bind(seq as i64)
            .bind(first as i64)
            .bind(rows as i64)
            .bind(path)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Forgets every stored chunk (at start-up, when no attempt is live).
    pub async fn delete_all_chunks(&self) -> Result<(), CoordinatorError> {
        sqlx::query("DELETE FROM chunks").execute(&self.pool).await?;
        Ok(())
    }

    /// At start-up: drops every chunk except those before an unfinished
    /// job's checkpoint (its next attempt resumes after them).
    pub async fn delete_unresumable_chunks(&self) -> Result<(), CoordinatorError> {
        sqlx::query(
            "DELETE FROM chunks WHERE NOT EXISTS (SELECT 1 FROM jobs WHERE jobs.state != 'done' \
             AND jobs.checkpoint_attempt = chunks.attempt_id AND chunks.seq <= jobs.checkpoint_seq)",
        )
        .execute(&self.pool)
        .await?;
        sqlx::query("UPDATE jobs SET checkpoint_attempt = NULL, checkpoint_seq = NULL, checkpoint_samples = NULL, checkpoint_path = NULL WHERE state = 'done'")
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// An attempt's chunks in sequence order.
    pub async fn chunks_of(&self, attempt: AttemptId) -> Result<Vec<ChunkRow>, CoordinatorError> {
        let rows = sqlx::query("SELECT seq, first_sample, rows, path FROM chunks WHERE attempt_id = ? ORDER BY seq")
            .bind(attempt.0 as i64)
            .fetch_all(&self.pool)
            .await?;
        Ok(rows
            .iter()
            .map(|r| ChunkRow {
                seq: r.get::<i64, _>(0) as u64,
                first_sample: r.get::<i64, _>(1) as u64,
                rows: r.get::<i64, _>(2) as u64,
                path: r.get(3),
            })
            .collect())
    }

    /// Largest attempt id used so far.
    pub async fn max_attempt_id(&self) -> Result<u64, CoordinatorError> {
        let v: Option<i64> = sqlx::query("SELECT MAX(id) FROM attempts").fetch_one(&self.pool).await?.get(0);
        Ok(v.unwrap_or(0) as u64)
    }

    /// A sweep's name and the sweep file it was submitted as.
    pub async fn sweep_source(&self, sweep: SweepId) -> Result<Option<(String, String)>, CoordinatorError> {
        Ok(sqlx::query_as("SELECT name, toml FROM sweeps WHERE id = ?")
            .bind(sweep.0 as i64)
            .fetch_optional(&self.pool)
            .await?)
    }

    /// Where and when each finished job of a sweep ran: its successful
    /// attempt's worker host and times; for a job that reused a stored run,
    /// those of the attempt that produced the run (`run_job_id`, the job
    /// the file was written for). Of several done attempts (a spot check's),
    /// the last of the run's worker (`run_worker_id`) wins.
    pub async fn job_hosts(&self, sweep: SweepId) -> Result<HashMap<JobId, JobHost>, CoordinatorError> {
        let rows: Vec<(i64, Option<String>, i64, Option<i64>)> = sqlx::query_as(
            "SELECT j.id, w.hostname, a.started_at, a.ended_at FROM jobs j \
             JOIN attempts a ON a.job_id = COALESCE(j.run_job_id, j.id) \
             LEFT JOIN workers w ON w.id = a.worker_id WHERE j.sweep_id = ? AND a.state = 'done' \
             ORDER BY j.id, a.worker_id IS j.run_worker_id, a.id",
        )
        .bind(sweep.0 as i64)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows
            .into_iter()
            .map(|(job, hostname, started_at, ended_at)| {
                (JobId(job as u64), JobHost { hostname, started_at, ended_at })
            })
            .collect())
    }

    /// Every sweep, newest first.
    pub async fn sweeps(&self) -> Result<Vec<SweepRow>, CoordinatorError> {
        let rows: Vec<SweepSql> = sqlx::query_as(
            "SELECT id, name, state, created_at, seed, force, verify_fraction FROM sweeps ORDER BY id DESC",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter()
            .map(|r| {
                Ok(SweepRow {
                    id: SweepId(r.id as u64),
                    name: r.name,
                    state: r.state.parse()?,
                    created_at: r.created_at,
                    seed: r.seed as u64,
                    force: r.force,
                    verify_fraction: r.verify_fraction,
                })
            })
            .collect()
    }

    /// Points of a sweep (all sweeps with `None`), in order.
    pub async fn points(&self, sweep: Option<SweepId>) -> Result<Vec<PointRow>, CoordinatorError> {
        let rows: Vec<PointSql> = match sweep {
            Some(s) => {
                sqlx::query_as(concat!("SELECT ", point_cols!(), " FROM points WHERE sweep_id = ? ORDER BY idx"))
                    .bind(s.0 as i64)
                    .fetch_all(&self.pool)
                    .await?
            }
            None => {
                sqlx::query_as(concat!("SELECT ", point_cols!(), " FROM points ORDER BY id"))
                    .fetch_all(&self.pool)
                    .await?
            }
        };
        rows.into_iter().map(PointRow::try_from).collect()
    }

    /// Jobs of a sweep (all with `None`), in id order.
    pub async fn jobs(&self, sweep: Option<SweepId>) -> Result<Vec<JobRow>, CoordinatorError> {
        let rows: Vec<JobSql> = match sweep {
            Some(s) => {
                sqlx::query_as(concat!("SELECT ", job_cols!(), " FROM jobs WHERE sweep_id = ? ORDER BY id"))
                    .bind(s.0 as i64)
                    .fetch_all(&self.pool)
                    .await?
            }
            None => {
                sqlx::query_as(concat!("SELECT ", job_cols!(), " FROM jobs ORDER BY id")).fetch_all(&self.pool).await?
            }
        };
        rows.into_iter().map(JobRow::try_from).collect()
    }

    /// The run files of a point's stored jobs, in job id order (what its
    /// analysis reads; only the point's rows leave the database, not the
    /// sweep's).
    pub(crate) async fn point_run_paths(&self, point: PointId) -> Result<Vec<String>, CoordinatorError> {
        let rows: Vec<(String,)> =
            sqlx::query_as("SELECT run_path FROM jobs WHERE point_id = ? AND run_path IS NOT NULL ORDER BY id")
                .bind(point.0 as i64)
                .fetch_all(&self.pool)
                .await?;
        Ok(rows.into_iter().map(|(p,)| p).collect())
    }

    /// Stores a point's analysis (or why it failed).
    pub async fn set_point_analysis(
        &self,
        point: PointId,
        result: Result<&PointRecord, &str>,
    ) -> Result<(), CoordinatorError> {
        let (a, e) = match result {
            Ok(v) => (Some(serde_json::to_string(v).expect("a point record serialises")), None),
            Err(e) => (None, Some(e.to_string())),
        };
        sqlx::query("UPDATE points SET analysis = ?, analysis_error = ? WHERE id = ?")
            .bind(a)
            .bind(e)
            .bind(point.0 as i64)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Stores (replacing) a group's extrapolation.
    pub async fn set_extrapolation(
        &self,
        sweep: SweepId,
        group_key: &str,
        result: &GroupRecord,
    ) -> Result<(), CoordinatorError> {
        sqlx::query("INSERT INTO extrapolations (sweep_id, group_key, result) VALUES (?, ?, ?) ON CONFLICT (sweep_id, group_key) DO UPDATE SET result = excluded.result")
            .bind(sweep.0 as i64)
            .bind(group_key)
            .bind(serde_json::to_string(result).expect("a group record serialises"))
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Extrapolations of a sweep: (group key, result).
    pub async fn extrapolations(&self, sweep: SweepId) -> Result<Vec<(String, GroupRecord)>, CoordinatorError> {
        let rows: Vec<(String, String)> =
            sqlx::query_as("SELECT group_key, result FROM extrapolations WHERE sweep_id = ? ORDER BY id")
                .bind(sweep.0 as i64)
                .fetch_all(&self.pool)
                .await?;
        rows.into_iter()
            .map(|(k, v)| {
                let record = from_json(&v, &format!("stored extrapolation of sweep {sweep} group {k}"))?;
                Ok((k, record))
            })
            .collect()
    }

    /// Attempts left running by a previous coordinator process (their
    /// workers will find their leases gone).
    pub async fn abandon_running_attempts(&self, now: i64) -> Result<u64, CoordinatorError> {
        let r = sqlx::query("UPDATE attempts SET state = 'lost', ended_at = ? WHERE state = 'running'")
            .bind(now)
            .execute(&self.pool)
            .await?;
        sqlx::query("UPDATE jobs SET state = 'queued' WHERE state = 'running'").execute(&self.pool).await?;
        Ok(r.rows_affected())
    }
}

/// [`Store::finish_job`] inside a transaction: the attempt done, the job
/// done with its summary and run file, its chunks and checkpoint
/// forgotten. Returns the ids of every attempt at the job.
async fn finish_job_tx(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    attempt: AttemptId,
    job: JobId,
    summary: &JobSummary,
    (run_path, run_sha256): (&str, &str),
    now: i64,
) -> Result<Vec<AttemptId>, CoordinatorError> {
    let attempts: Vec<AttemptId> = sqlx::query("SELECT id FROM attempts WHERE job_id = ?")
        .bind(job.0 as i64)
        .fetch_all(&mut **tx)
        .await?
        .iter()
        .map(|r| AttemptId(r.get::<i64, _>(0) as u64))
        .collect();
    sqlx::query("UPDATE attempts SET state = 'done', ended_at = ? WHERE id = ?")
        .bind(now)
        .bind(attempt.0 as i64)
        .execute(&mut **tx)
        .await?;
    sqlx::query("UPDATE jobs SET state = 'done', summary = ?, run_path = ?, run_sha256 = ?, run_job_id = ?, error = NULL WHERE id = ?")
        .bind(serde_json::to_string(summary).expect("a summary serialises"))
        .bind(run_path)
        .bind(run_sha256)
        .bind(job.0 as i64)
        .bind(job.0 as i64)
        .execute(&mut **tx)
        .await?;
    sqlx::query("DELETE FROM chunks WHERE attempt_id IN (SELECT id FROM attempts WHERE job_id = ?)")
        .bind(job.0 as i64)
        .execute(&mut **tx)
        .await?;
    sqlx::query("UPDATE jobs SET checkpoint_attempt = NULL, checkpoint_seq = NULL, checkpoint_samples = NULL, checkpoint_path = NULL WHERE id = ?")
        .bind(job.0 as i64)
        .execute(&mut **tx)
        .await?;
    Ok(attempts)
}
