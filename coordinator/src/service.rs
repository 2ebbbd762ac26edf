//! The gRPC services (`Sweeps`, `Workers`) around the scheduler and the
//! store. Protobuf types are converted here and only here; errors become
//! `tonic::Status` here and only here.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use granflux_engine::Sample;
use granflux_engine::dsmc::CollisionScheme;
use granflux_format::{DsmcParams, EngineKind, RunSpec};
use granflux_proto::v1 as pb;
use serde_json::{Value, json};
use tokio::sync::{Mutex, Notify};
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status, Streaming};

use crate::CoordinatorError;
use crate::data;
use crate::ids::{AttemptId, JobId, PointId, SweepId, WorkerId};
use crate::sched::{ChunkVerdict, JobState, Resume, Retry, SchedConfig, Scheduler};
use crate::store::Store;
use crate::sweep::{AnalysisSettings, job_seed, parse_sweep};
use crate::target::{
    Decision, Design, GroupPoint, Target, TargetState, design, estimate, group_decision, point_decision, run_cost,
};

/// Largest number of samples one chunk may carry.
pub const MAX_CHUNK_SAMPLES: usize = 65_536;

/// Coordinator settings.
#[derive(Debug, Clone)]
pub struct CoordinatorConfig {
    /// Lease timeout and retries.
    pub sched: SchedConfig,
    /// Interval workers are asked to heartbeat at.
    pub heartbeat_interval: Duration,
    /// Git revision recorded in the run files.
    pub git_revision: String,
    /// Shared secret every call must carry (none: no check).
    pub token: Option<granflux_proto::auth::Token>,
    /// PEM certificate chain and private key for TLS (none: plain HTTP/2).
    pub tls: Option<(Vec<u8>, Vec<u8>)>,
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
            tls: None,
        }
    }
}

#[derive(Debug, Clone)]
struct JobInfo {
    sweep: SweepId,
    point: PointId,
    replica: u32,
    spec: RunSpec,
}

#[derive(Debug, Clone)]
struct PointInfo {
    sweep: SweepId,
    spec: RunSpec,
    settings: AnalysisSettings,
    group_key: String,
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

struct Inner {
    store: Store,
    state: Mutex<State>,
    cfg: CoordinatorConfig,
    started: Instant,
    changed: Notify,
}

/// The coordinator: cheap to clone, shared by both services.
#[derive(Clone)]
pub struct Coordinator {
    inner: Arc<Inner>,
}

fn unix_now() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs() as i64).unwrap_or(0)
}

impl Coordinator {
    /// Opens the store and rebuilds the in-memory state from it: unfinished
    /// jobs are queued again, finished points not yet analysed are analysed.
    pub async fn open(store: Store, cfg: CoordinatorConfig) -> Result<Self, CoordinatorError> {
        // No attempt survives a restart: their chunks are superseded.
        store.abandon_running_attempts(unix_now()).await?;
        // Their chunks are superseded, except those before an unfinished
        // job's checkpoint: its next attempt resumes after them.
        store.delete_unresumable_chunks().await?;
        let keep = store.referenced_files().await?;
        for sub in ["chunks", "checkpoints"] {
            data::remove_unreferenced(store.dir(), sub, &keep);
        }
        let mut state = State { sched: Scheduler::new(cfg.sched, store.max_attempt_id().await?), ..Default::default() };
        for s in store.sweeps().await? {
            state.sweeps.insert(
                s.id,
                SweepInfo {
                    name: s.name,
                    seed: s.seed,
                    force: s.force,
                    created_at: s.created_at,
                    cancelled: s.state == "cancelled",
                    expected_samples: 0,
                    samples_received: 0,
                    pending_analyses: 0,
                    history: VecDeque::new(),
                    collisions_received: 0,
                    recent_errors: VecDeque::new(),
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
                    group_key: p.group_key,
                    jobs: Vec::new(),
                    // A target still running is re-decided from a fresh
                    // analysis (the process may have died between storing
                    // the analysis and queueing the runs it asked for).
                    analyzed: (p.analysis.is_some() || p.analysis_error.is_some())
                        && p.target_state != Some(TargetState::Running),
                    analyzed_runs: p
                        .analysis
                        .as_ref()
                        .and_then(|a| a.get("n_runs"))
                        .and_then(Value::as_u64)
                        .unwrap_or(0) as u32,
                    target: p.target,
                    target_state: p.target_state,
                    progress: match (p.target, &p.analysis) {
                        (Some(t), Some(a)) if !t.quantity.is_group() => Some(estimate(a, t.quantity)),
                        _ => None,
                    },
                },
            );
        }
        for j in store.jobs(None).await? {
            let Some(point) = state.points.get_mut(&j.point) else { continue };
            point.jobs.push(j.id);
            let mut spec = point.spec.clone();
            spec.seed = j.seed;
            let n_samples = spec.plan().n_samples();
            let js = match j.state.as_str() {
                "done" => JobState::Done,
                "failed" => JobState::Failed,
                "cancelled" => JobState::Cancelled,
                _ => JobState::Queued,
            };
            if let Some(s) = state.sweeps.get_mut(&j.sweep) {
                s.expected_samples += n_samples;
                if js == JobState::Done {
                    s.samples_received += n_samples;
                }
            }
            state.sched.add_job(j.id, j.sweep, j.point, js, j.attempts);
            if js == JobState::Queued
                && let Some((resume, path)) = j.checkpoint.clone()
            {
                state.sched.set_resume(j.id, Some(resume));
                state.checkpoint_files.insert(j.id, path);
            }
            state.jobs.insert(j.id, JobInfo { sweep: j.sweep, point: j.point, replica: j.replica, spec });
        }
        let coordinator = Coordinator {
            inner: Arc::new(Inner {
                store,
                state: Mutex::new(state),
                cfg,
                started: Instant::now(),
                changed: Notify::new(),
            }),
        };
        let to_analyze: Vec<PointId> = {
            let st = coordinator.inner.state.lock().await;
            st.points
                .iter()
                .filter(|(id, p)| !p.analyzed && st.sched.point_done(**id) && !p.jobs.is_empty())
                .map(|(id, _)| *id)
                .collect()
        };
        for p in to_analyze {
            coordinator.schedule_analysis(p).await;
        }
        Ok(coordinator)
    }

    fn now_ms(&self) -> u64 {
        self.inner.started.elapsed().as_millis() as u64
    }

    /// Expires overdue leases (called periodically).
    pub async fn tick(&self) -> Result<(), CoordinatorError> {
        let now = self.now_ms();
        let expired = {
            let mut st = self.inner.state.lock().await;
            let expired = st.sched.expire(now);
            for (a, j, _) in &expired {
                st.attempt_collisions.remove(a);
                let sweep = st.jobs[j].sweep;
                if let Some(s) = st.sweeps.get_mut(&sweep) {
                    push_error(s, format!("job {j}: lease of attempt {a} expired (no heartbeat)"));
                }
            }
            expired
        };
        for (a, j, retry) in expired {
            let job_state = if retry == Retry::Requeued { "queued" } else { "failed" };
            self.inner.store.end_attempt(a, "expired", j, job_state, Some("lease expired"), unix_now()).await?;
        }
        self.inner.changed.notify_waiters();
        Ok(())
    }

    /// Submits a sweep; returns (id, jobs, points, name).
    pub async fn submit(
        &self,
        toml: &str,
        source: &str,
        force: bool,
    ) -> Result<(SweepId, u64, u64, String, u64), CoordinatorError> {
        let sweep = parse_sweep(toml, source)?;
        let seeds: Vec<Vec<u64>> =
            sweep.points.iter().map(|p| (0..p.runs).map(|r| job_seed(sweep.seed, &p.spec, r)).collect()).collect();
        let (sweep_id, ids) = self.inner.store.insert_sweep(&sweep, toml, &seeds, force, unix_now()).await?;
        let mut st = self.inner.state.lock().await;
        let (mut expected, mut received, mut reused) = (0, 0, 0);
        let mut complete_points = Vec::new();
        for (point, (point_id, jobs)) in sweep.points.iter().zip(&ids) {
            let mut info = PointInfo {
                sweep: sweep_id,
                spec: point.spec.clone(),
                settings: point.analysis,
                group_key: point.group.text(),
                jobs: Vec::new(),
                analyzed: false,
                analyzed_runs: 0,
                target: point.target,
                target_state: point.target.map(|_| TargetState::Running),
                progress: None,
            };
            for j in jobs {
                let mut spec = point.spec.clone();
                spec.seed = j.seed;
                let n_samples = spec.plan().n_samples();
                expected += n_samples;
                if j.reused {
                    reused += 1;
                    received += n_samples;
                }
                let state = if j.reused { JobState::Done } else { JobState::Queued };
                st.sched.add_job(j.id, sweep_id, *point_id, state, 0);
                st.jobs.insert(j.id, JobInfo { sweep: sweep_id, point: *point_id, replica: j.replica, spec });
                info.jobs.push(j.id);
            }
            if jobs.iter().all(|j| j.reused) {
                complete_points.push(*point_id);
            }
            st.points.insert(*point_id, info);
        }
        st.sweeps.insert(
            sweep_id,
            SweepInfo {
                name: sweep.name.clone(),
                seed: sweep.seed,
                force,
                created_at: unix_now(),
                cancelled: false,
                expected_samples: expected,
                samples_received: received,
                pending_analyses: 0,
                history: VecDeque::new(),
                collisions_received: 0,
                recent_errors: VecDeque::new(),
            },
        );
        drop(st);
        // Points made entirely of reused jobs are analysed at once.
        for p in complete_points {
            self.schedule_analysis(p).await;
        }
        self.inner.changed.notify_waiters();
        Ok((sweep_id, sweep.n_jobs(), sweep.points.len() as u64, sweep.name, reused))
    }

    /// A sweep's status.
    pub async fn status(&self, sweep: SweepId) -> Result<pb::SweepStatus, CoordinatorError> {
        let st = self.inner.state.lock().await;
        let now = self.now_ms();
        status_of(&st, sweep, now).ok_or(CoordinatorError::NotFound { what: "sweep", id: sweep.0 })
    }

    async fn list(&self) -> Vec<pb::SweepStatus> {
        let st = self.inner.state.lock().await;
        let now = self.now_ms();
        st.sweeps.keys().rev().filter_map(|id| status_of(&st, *id, now)).collect()
    }

    /// Cancels a sweep's unfinished jobs.
    pub async fn cancel(&self, sweep: SweepId) -> Result<pb::SweepStatus, CoordinatorError> {
        let cancelled = {
            let mut st = self.inner.state.lock().await;
            let info = st.sweeps.get_mut(&sweep).ok_or(CoordinatorError::NotFound { what: "sweep", id: sweep.0 })?;
            info.cancelled = true;
            st.sched.cancel_sweep(sweep)
        };
        self.inner.store.set_jobs_state(&cancelled, "cancelled").await?;
        self.inner.store.set_sweep_state(sweep, "cancelled").await?;
        self.inner.changed.notify_waiters();
        self.status(sweep).await
    }

    /// Counts a pending analysis and runs it in the background. Returns a
    /// boxed `Send` future: analyses can schedule analyses (a target's reused
    /// runs), and the named type breaks the cycle in the futures' types.
    fn schedule_analysis(&self, point: PointId) -> Pin<Box<dyn std::future::Future<Output = ()> + Send + '_>> {
        Box::pin(self.schedule_analysis_inner(point))
    }

    async fn schedule_analysis_inner(&self, point: PointId) {
        {
            let mut st = self.inner.state.lock().await;
            let Some(p) = st.points.get(&point) else { return };
            let sweep = p.sweep;
            if let Some(s) = st.sweeps.get_mut(&sweep) {
                s.pending_analyses += 1;
            }
        }
        let this = self.clone();
        let task = Box::pin(async move {
            if let Err(e) = this.analyze(point).await {
                tracing::warn!("analysis of point {point} failed: {e}");
            }
            // The analysed flag must be set before the group decision looks.
            {
                let mut st = this.inner.state.lock().await;
                if let Some(p) = st.points.get_mut(&point) {
                    p.analyzed = true;
                }
            }
            if let Err(e) = this.decide_group(point).await {
                tracing::warn!("target decision for point {point} failed: {e}");
            }
            let mut st = this.inner.state.lock().await;
            if let Some(p) = st.points.get_mut(&point) {
                p.analyzed = true;
                let sweep = p.sweep;
                if let Some(s) = st.sweeps.get_mut(&sweep) {
                    s.pending_analyses = s.pending_analyses.saturating_sub(1);
                }
            }
            drop(st);
            this.finish_sweep_if_done(point).await;
            this.inner.changed.notify_waiters();
        });
        tokio::spawn(task);
    }

    async fn analyze(&self, point: PointId) -> Result<(), CoordinatorError> {
        let store = &self.inner.store;
        let (sweep, spec, group_key, settings) = {
            let st = self.inner.state.lock().await;
            let p = &st.points[&point];
            (p.sweep, p.spec.clone(), p.group_key.clone(), p.settings)
        };
        let paths: Vec<String> = store
            .jobs(Some(sweep))
            .await?
            .into_iter()
            .filter(|j| j.point == point)
            .filter_map(|j| j.run_path)
            .collect();
        let dir = store.dir().to_path_buf();
        let spec2 = spec.clone();
        let n_paths = paths.len() as u32;
        let result = tokio::task::spawn_blocking(move || data::analyze_runs(&dir, &spec2, &settings, &paths))
            .await
            .map_err(|e| CoordinatorError::Storage(format!("analysis task: {e}")))?;
        match &result {
            Ok(v) => store.set_point_analysis(point, Ok(v)).await?,
            Err(e) => {
                store.set_point_analysis(point, Err(&e.to_string())).await?;
                let mut st = self.inner.state.lock().await;
                if let Some(s) = st.sweeps.get_mut(&sweep) {
                    push_error(s, format!("point {point}: {e}"));
                }
            }
        }
        let target = {
            let mut st = self.inner.state.lock().await;
            let p = st.points.get_mut(&point).expect("analysed points exist");
            p.analyzed_runs = n_paths;
            p.target
        };
        if let Some(t) = target.filter(|t| !t.quantity.is_group()) {
            let (value, err) = result.as_ref().map(|a| estimate(a, t.quantity)).unwrap_or((f64::NAN, f64::NAN));
            let runs = {
                let mut st = self.inner.state.lock().await;
                let p = st.points.get_mut(&point).expect("analysed points exist");
                p.progress = Some((value, err));
                p.jobs.len() as u32
            };
            self.enact(point, point_decision(&t, runs, value, err)).await?;
        }
        // The group's extrapolation, once every point of it is analysed.
        let group: Vec<_> = store.points(Some(sweep)).await?.into_iter().filter(|p| p.group_key == group_key).collect();
        let analysed: Vec<(usize, &Value)> =
            group.iter().filter_map(|p| p.analysis.as_ref().map(|a| (p.spec.n, a))).collect();
        let mut distinct: Vec<usize> = analysed.iter().map(|(n, _)| *n).collect();
        distinct.dedup();
        if analysed.len() == group.len() && distinct.len() >= 2 {
            match data::extrapolate_group(&analysed) {
                Ok(mut v) => {
                    v["engine"] = json!(spec.engine.as_str());
                    v["alpha"] = json!(spec.alpha);
                    if let Some(d) = &spec.dsmc {
                        v["f"] = json!(d.f);
                        v["dt"] = json!(d.dt);
                        v["collisions_scheme"] = json!(d.scheme.as_str());
                        if group_key.contains(" cells=") {
                            v["cells"] = json!(d.cells);
                        }
                        if let Some(t) = group_key.split(" fictive_per_cell=").nth(1) {
                            v["fictive_per_cell"] = json!(t.split(' ').next().and_then(|x| x.parse::<f64>().ok()));
                        }
                    }
                    let max_ratio = analysed
                        .iter()
                        .filter_map(|(_, a)| a.get("n_over_n_critical").and_then(Value::as_f64))
                        .fold(0.0f64, f64::max);
                    v["max_n_over_n_critical"] = json!(max_ratio);
                    store.set_extrapolation(sweep, &group_key, &v).await?;
                }
                Err(e) => {
                    let mut st = self.inner.state.lock().await;
                    if let Some(s) = st.sweeps.get_mut(&sweep) {
                        push_error(s, format!("extrapolation of {group_key}: {e}"));
                    }
                }
            }
        }
        Ok(())
    }

    /// Takes the `c_inf` decision of `point`'s group once every point of
    /// the group is done and analysed with all its runs, once per round.
    async fn decide_group(&self, point: PointId) -> Result<(), CoordinatorError> {
        let (sweep, group_key, target, members) = {
            let mut st = self.inner.state.lock().await;
            let p = &st.points[&point];
            let Some(t) = p.target.filter(|t| t.quantity.is_group()) else { return Ok(()) };
            let (sweep, group_key) = (p.sweep, p.group_key.clone());
            let members: Vec<(PointId, usize, u32, f64)> = st
                .points
                .iter()
                .filter(|(_, q)| q.sweep == sweep && q.group_key == group_key)
                .map(|(id, q)| {
                    let s = &q.spec;
                    let cost = run_cost(s.n, s.tau, s.relax, s.dsmc.as_ref().map_or(1.0, |d| d.f));
                    (*id, s.n, q.jobs.len() as u32, cost)
                })
                .collect();
            let settled = members.iter().all(|(id, _, runs, _)| {
                let q = &st.points[id];
                st.sched.point_done_all(q) && q.analyzed_runs == *runs
            });
            let total: u64 = members.iter().map(|(_, _, r, _)| u64::from(*r)).sum();
            let key = (sweep, group_key.clone());
            if !settled || st.group_decided.get(&key) == Some(&total) {
                return Ok(());
            }
            st.group_decided.insert(key, total);
            (sweep, group_key, t, members)
        };
        let rows = self.inner.store.points(Some(sweep)).await?;
        let group: Vec<GroupPoint> = members
            .iter()
            .map(|(id, n, runs, cost)| GroupPoint {
                n: *n,
                runs: *runs,
                run_cost: *cost,
                analysis: rows.iter().find(|r| r.id == *id).and_then(|r| r.analysis.clone()).unwrap_or(Value::Null),
            })
            .collect();
        let fit = |pts: &[(usize, &Value)]| {
            let mut distinct: Vec<usize> = pts.iter().map(|(n, _)| *n).collect();
            distinct.sort_unstable();
            distinct.dedup();
            if distinct.len() < 2 || pts.iter().any(|(_, a)| a.is_null()) {
                return None;
            }
            let x = data::extrapolate_group(pts).ok()?;
            let get = |k: &str| x.get(k).and_then(Value::as_f64);
            Some((get("c_inf")?, get("c_inf_err")?)).filter(|(v, e)| v.is_finite() && e.is_finite())
        };
        let progress = fit(&group.iter().map(|g| (g.n, &g.analysis)).collect::<Vec<_>>());
        if let Some(plan) = design(&target, &group, fit) {
            self.record_design(sweep, &group_key, &group, &plan).await?;
        }
        let decision = group_decision(&target, &group, fit);
        {
            let mut st = self.inner.state.lock().await;
            for (id, _, _, _) in &members {
                if let Some(q) = st.points.get_mut(id) {
                    q.progress = Some(progress.unwrap_or((f64::NAN, f64::NAN)));
                }
            }
        }
        match decision {
            Decision::More { index, total } => self.enact(members[index].0, Decision::More { index: 0, total }).await,
            stop => {
                tracing::info!("target {} of {group_key}: {stop:?}", target.describe());
                for (id, _, _, _) in &members {
                    self.enact(*id, stop).await?;
                }
                Ok(())
            }
        }
    }

    /// Adds a group's design (which sizes grow, and how much information a
    /// CPU-second buys at each) to its stored extrapolation, and logs the
    /// sizes it flags.
    async fn record_design(
        &self,
        sweep: SweepId,
        group_key: &str,
        group: &[GroupPoint],
        plan: &Design,
    ) -> Result<(), CoordinatorError> {
        let rows = self.inner.store.extrapolations(sweep).await?;
        let Some((_, mut v)) = rows.into_iter().find(|(k, _)| k == group_key) else { return Ok(()) };
        let sizes: Vec<Value> = group
            .iter()
            .zip(&plan.sizes)
            .map(|(g, s)| {
                json!({
                    "n": g.n,
                    "runs": g.runs,
                    "planned_runs": s.planned_runs,
                    "run_cost": g.run_cost,
                    "efficiency": if s.efficiency.is_finite() { json!(s.efficiency) } else { Value::Null },
                    "role": s.role.as_str(),
                })
            })
            .collect();
        for (g, s) in group.iter().zip(&plan.sizes).filter(|(_, s)| s.role == crate::target::SizeRole::Costly) {
            tracing::info!(
                "{group_key}: N = {} flagged costly (a CPU-second there buys {:.3} of the best size's information)",
                g.n,
                s.efficiency
            );
        }
        v["design"] = json!(sizes);
        v["design_projected_err"] = json!(plan.projected_err);
        v["design_meets_goal"] = json!(plan.meets_goal);
        v["design_added_cost"] = json!(plan.added_cost);
        self.inner.store.set_extrapolation(sweep, group_key, &v).await
    }

    /// Applies a target decision to one point: records a stop, or queues the
    /// runs `total` asks for (reusing identical stored jobs unless the sweep
    /// was forced). Nothing is added to a cancelled sweep.
    async fn enact(&self, point: PointId, decision: Decision) -> Result<(), CoordinatorError> {
        let state = match decision {
            Decision::Met => TargetState::Met,
            Decision::MaxRuns => TargetState::MaxRuns,
            Decision::More { total, .. } => {
                let (sweep, seed, force, spec, have) = {
                    let st = self.inner.state.lock().await;
                    let p = &st.points[&point];
                    let s = &st.sweeps[&p.sweep];
                    if s.cancelled {
                        return Ok(());
                    }
                    (p.sweep, s.seed, s.force, p.spec.clone(), p.jobs.len() as u32)
                };
                if total <= have {
                    return Ok(());
                }
                let jobs = self.inner.store.add_jobs(sweep, seed, point, &spec, have..total, force).await?;
                let all_reused = jobs.iter().all(|j| j.reused);
                {
                    let mut st = self.inner.state.lock().await;
                    for j in &jobs {
                        let mut spec = spec.clone();
                        spec.seed = j.seed;
                        let n_samples = spec.plan().n_samples();
                        if let Some(s) = st.sweeps.get_mut(&sweep) {
                            s.expected_samples += n_samples;
                            if j.reused {
                                s.samples_received += n_samples;
                            }
                        }
                        let js = if j.reused { JobState::Done } else { JobState::Queued };
                        st.sched.add_job(j.id, sweep, point, js, 0);
                        st.jobs.insert(j.id, JobInfo { sweep, point, replica: j.replica, spec });
                        if let Some(p) = st.points.get_mut(&point) {
                            p.jobs.push(j.id);
                        }
                    }
                }
                tracing::info!("point {point}: target asks for {total} runs (had {have})");
                if all_reused {
                    self.schedule_analysis(point).await;
                }
                self.inner.changed.notify_waiters();
                return Ok(());
            }
        };
        self.inner.store.set_target_state(point, state).await?;
        if let Some(p) = self.inner.state.lock().await.points.get_mut(&point) {
            p.target_state = Some(state);
        }
        Ok(())
    }

    /// Stores a job's newest checkpoint (taken after chunk `seq`, resuming at
    /// sample `samples`): the file first (its own name, written atomically),
    /// then the database row, then the previous file is removed; a crash in
    /// between leaves the older checkpoint in force, never a mismatch.
    async fn store_checkpoint(
        &self,
        attempt: AttemptId,
        seq: u64,
        samples: u64,
        bytes: Vec<u8>,
    ) -> Result<(), CoordinatorError> {
        let Some(job) = self.inner.state.lock().await.sched.lease_of(attempt).map(|l| l.job) else { return Ok(()) };
        let rel = format!("checkpoints/job-{job}-{samples}.ckpt");
        let dir = self.inner.store.dir().to_path_buf();
        let rel2 = rel.clone();
        tokio::task::spawn_blocking(move || data::write_atomic(&dir, &rel2, &bytes))
            .await
            .map_err(|e| CoordinatorError::Storage(format!("checkpoint writer: {e}")))??;
        let resume = Resume { attempt, next_seq: seq + 1, samples };
        self.inner.store.set_checkpoint(job, resume, &rel).await?;
        let old = {
            let mut st = self.inner.state.lock().await;
            st.sched.set_resume(job, Some(resume));
            st.checkpoint_files.insert(job, rel.clone())
        };
        if let Some(old) = old.filter(|o| *o != rel) {
            data::remove_files(self.inner.store.dir(), &[old]);
        }
        Ok(())
    }

    /// Forgets a job's checkpoint (memory, database and file).
    async fn drop_checkpoint(&self, job: JobId) -> Result<(), CoordinatorError> {
        let file = {
            let mut st = self.inner.state.lock().await;
            st.sched.set_resume(job, None);
            st.checkpoint_files.remove(&job)
        };
        self.inner.store.clear_checkpoint(job).await?;
        if let Some(f) = file {
            data::remove_files(self.inner.store.dir(), &[f]);
        }
        Ok(())
    }

    async fn finish_sweep_if_done(&self, point: PointId) {
        let done = {
            let st = self.inner.state.lock().await;
            let Some(sweep) = st.points.get(&point).map(|p| p.sweep) else { return };
            let c = st.sched.counts(sweep);
            let s = &st.sweeps[&sweep];
            (c.finished() && s.pending_analyses == 0 && !s.cancelled && !target_running(&st, sweep))
                .then_some((sweep, c.failed > 0))
        };
        if let Some((sweep, failed)) = done {
            let _ = self.inner.store.set_sweep_state(sweep, if failed { "failed" } else { "done" }).await;
        }
    }

    /// The data directory's store.
    pub fn store(&self) -> &Store {
        &self.inner.store
    }
}

fn push_error(s: &mut SweepInfo, msg: String) {
    s.recent_errors.push_front(msg);
    s.recent_errors.truncate(5);
}

fn status_of(st: &State, sweep: SweepId, now_ms: u64) -> Option<pb::SweepStatus> {
    let s = st.sweeps.get(&sweep)?;
    let c = st.sched.counts(sweep);
    let with_ids: Vec<(&PointId, &PointInfo)> = st.points.iter().filter(|(_, p)| p.sweep == sweep).collect();
    let points: Vec<&PointInfo> = with_ids.iter().map(|(_, p)| *p).collect();
    let analyzed = points.iter().filter(|p| p.analyzed).count() as u64;
    let state = if s.cancelled {
        "cancelled"
    } else if c.finished()
        && s.pending_analyses == 0
        && !target_running(st, sweep)
        && analyzed == points.iter().filter(|p| st.sched.point_done_all(p)).count() as u64
    {
        if c.failed > 0 { "failed" } else { "done" }
    } else {
        "running"
    };
    // Rates over the last 10 s of history.
    let (mut rate_c, mut rate_s) = (0.0, 0.0);
    if let (Some(first), Some(last)) = (s.history.front(), s.history.back())
        && last.0 > first.0
    {
        let dt = (last.0 - first.0) as f64 / 1000.0;
        rate_c = (last.1 - first.1) as f64 / dt;
        rate_s = (last.2 - first.2) as f64 / dt;
    }
    let _ = now_ms;
    let remaining = s.expected_samples.saturating_sub(s.samples_received) as f64;
    let eta = if remaining == 0.0 {
        0.0
    } else if rate_s > 0.0 {
        remaining / rate_s
    } else {
        -1.0
    };
    Some(pb::SweepStatus {
        sweep_id: sweep.0,
        name: s.name.clone(),
        state: state.into(),
        jobs_total: c.total,
        jobs_queued: c.queued,
        jobs_running: c.running,
        jobs_done: c.done,
        jobs_failed: c.failed,
        jobs_cancelled: c.cancelled,
        samples_received: s.samples_received,
        collisions_per_second: rate_c,
        eta_seconds: eta,
        points_total: points.len() as u64,
        points_analyzed: analyzed,
        extrapolations: 0,
        created_at: s.created_at,
        recent_errors: s.recent_errors.iter().cloned().collect(),
        targets: target_progress(&with_ids),
    })
}

/// True while a point of the sweep has a precision target still deciding:
/// between the last job of a round and the decision on the next one, every
/// job is done but the sweep is not.
/// A point with a job failed for good cannot go on (its sweep ends failed).
fn target_running(st: &State, sweep: SweepId) -> bool {
    st.points.values().any(|p| {
        p.sweep == sweep
            && p.target_state == Some(TargetState::Running)
            && !p
                .jobs
                .iter()
                .any(|j| st.sched.job(*j).is_some_and(|e| matches!(e.state, JobState::Failed | JobState::Cancelled)))
    })
}

/// Short label of a point for `watch`.
fn point_label(spec: &RunSpec) -> String {
    let mut s = format!("{} alpha={} n={}", spec.engine.as_str(), spec.alpha, spec.n);
    if let Some(d) = &spec.dsmc {
        s.push_str(&format!(" f={} cells={} dt={} {}", d.f, d.cells, d.dt, d.scheme.as_str()));
    }
    s
}

fn target_progress(points: &[(&PointId, &PointInfo)]) -> Vec<pb::TargetProgress> {
    let mut out: Vec<pb::TargetProgress> = Vec::new();
    let mut groups: BTreeMap<&str, usize> = BTreeMap::new();
    for (id, p) in points {
        let Some(t) = p.target else { continue };
        let (value, error) = p.progress.unwrap_or((f64::NAN, f64::NAN));
        let state = p.target_state.unwrap_or(TargetState::Running).as_str().to_string();
        let runs = p.jobs.len() as u32;
        if t.quantity.is_group() {
            if let Some(&i) = groups.get(p.group_key.as_str()) {
                out[i].runs += runs;
                out[i].max_runs += t.max_runs;
                continue;
            }
            groups.insert(&p.group_key, out.len());
        }
        out.push(pb::TargetProgress {
            point_id: if t.quantity.is_group() { 0 } else { id.0 },
            label: if t.quantity.is_group() { p.group_key.clone() } else { point_label(&p.spec) },
            quantity: t.quantity.as_str().into(),
            value,
            error,
            goal_error: if value.is_finite() { t.goal_error(value) } else { f64::NAN },
            runs,
            max_runs: t.max_runs,
            state,
        });
    }
    out
}

impl Scheduler {
    fn point_done_all(&self, p: &PointInfo) -> bool {
        p.jobs.iter().all(|j| self.job(*j).map(|e| e.state == JobState::Done).unwrap_or(false))
    }
}

fn spec_to_pb(job: JobId, info: &JobInfo) -> pb::JobSpec {
    let s = &info.spec;
    let d = s.dsmc.as_ref();
    pb::JobSpec {
        job_id: job.0,
        engine: s.engine.as_str().into(),
        alpha: s.alpha,
        n: s.n as u64,
        density: s.density,
        tau: s.tau,
        sample_interval: s.sample_interval,
        relax: s.relax,
        seed: s.seed,
        f: d.map_or(0.0, |d| d.f),
        cells: d.map_or(0, |d| d.cells as u64),
        dt: d.map_or(0.0, |d| d.dt),
        collisions_scheme: d.map_or(String::new(), |d| d.scheme.as_str().into()),
        sweep_id: info.sweep.0,
        point_id: info.point.0,
        replica: info.replica,
    }
}

/// A job specification from its protobuf form (the worker's side).
pub fn spec_from_pb(j: &pb::JobSpec) -> Result<RunSpec, String> {
    let engine: EngineKind = j.engine.parse().map_err(|e: granflux_engine::EngineError| e.to_string())?;
    let dsmc = match engine {
        EngineKind::Md => None,
        EngineKind::Dsmc => {
            let scheme: CollisionScheme =
                j.collisions_scheme.parse().map_err(|_| format!("collisions_scheme {:?}", j.collisions_scheme))?;
            Some(DsmcParams { f: j.f, cells: j.cells as usize, dt: j.dt, scheme, force: false })
        }
    };
    Ok(RunSpec {
        engine,
        alpha: j.alpha,
        n: j.n as usize,
        density: j.density,
        tau: j.tau,
        sample_interval: j.sample_interval,
        relax: j.relax,
        seed: j.seed,
        dsmc,
    })
}

fn chunk_samples(c: &pb::Chunk) -> Result<Vec<Sample>, CoordinatorError> {
    let n = c.tau.len();
    if n == 0 {
        return Err(CoordinatorError::InvalidData(format!("chunk {} of attempt {}: no samples", c.seq, c.attempt_id)));
    }
    if n > MAX_CHUNK_SAMPLES {
        return Err(CoordinatorError::InvalidData(format!(
            "chunk {} of attempt {}: {n} samples (at most {MAX_CHUNK_SAMPLES})",
            c.seq, c.attempt_id
        )));
    }
    for (name, len) in [
        ("w_re", c.w_re.len()),
        ("w_im", c.w_im.len()),
        ("wy_re", c.wy_re.len()),
        ("wy_im", c.wy_im.len()),
        ("temperature", c.temperature.len()),
        ("collisions", c.collisions.len()),
        ("momentum", c.momentum.len()),
    ] {
        if len != n {
            return Err(CoordinatorError::InvalidData(format!(
                "chunk {} of attempt {}: column {name} has {len} values, tau has {n}",
                c.seq, c.attempt_id
            )));
        }
    }
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let s = Sample {
            tau: c.tau[k],
            w_re: c.w_re[k],
            w_im: c.w_im[k],
            wy_re: c.wy_re[k],
            wy_im: c.wy_im[k],
            temperature: c.temperature[k],
            collisions: c.collisions[k],
            momentum: c.momentum[k],
        };
        if ![s.tau, s.w_re, s.w_im, s.wy_re, s.wy_im, s.temperature, s.momentum].iter().all(|x| x.is_finite()) {
            return Err(CoordinatorError::InvalidData(format!(
                "chunk {} of attempt {}: sample {k} is not finite",
                c.seq, c.attempt_id
            )));
        }
        out.push(s);
    }
    Ok(out)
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

#[tonic::async_trait]
impl pb::sweeps_server::Sweeps for Coordinator {
    async fn submit_sweep(
        &self,
        req: Request<pb::SubmitSweepRequest>,
    ) -> Result<Response<pb::SubmitSweepReply>, Status> {
        let this = self.clone();
        detached(async move { this.submit_sweep_body(req).await }).await
    }

    async fn get_sweep(&self, req: Request<pb::GetSweepRequest>) -> Result<Response<pb::SweepStatus>, Status> {
        Ok(Response::new(self.status(SweepId(req.into_inner().sweep_id)).await?))
    }

    async fn list_sweeps(&self, _req: Request<pb::ListSweepsRequest>) -> Result<Response<pb::ListSweepsReply>, Status> {
        Ok(Response::new(pb::ListSweepsReply { sweeps: self.list().await }))
    }

    type WatchSweepStream = BoxStream<pb::SweepStatus>;

    async fn watch_sweep(
        &self,
        req: Request<pb::WatchSweepRequest>,
    ) -> Result<Response<Self::WatchSweepStream>, Status> {
        let sweep = SweepId(req.into_inner().sweep_id);
        self.status(sweep).await?;
        let this = self.clone();
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        tokio::spawn(async move {
            loop {
                let notified = this.inner.changed.notified();
                let status = match this.status(sweep).await {
                    Ok(s) => s,
                    Err(e) => {
                        let _ = tx.send(Err(Status::from(e))).await;
                        return;
                    }
                };
                let terminal = status.state != "running";
                if tx.send(Ok(status)).await.is_err() || terminal {
                    return;
                }
                let _ = tokio::time::timeout(Duration::from_millis(500), notified).await;
            }
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))))
    }

    async fn cancel_sweep(&self, req: Request<pb::CancelSweepRequest>) -> Result<Response<pb::SweepStatus>, Status> {
        let this = self.clone();
        detached(async move { this.cancel_sweep_body(req).await }).await
    }

    type PullTableStream = BoxStream<pb::TablePiece>;

    async fn pull_table(&self, req: Request<pb::PullTableRequest>) -> Result<Response<Self::PullTableStream>, Status> {
        let r = req.into_inner();
        let sweep = SweepId(r.sweep_id);
        self.status(sweep).await?;
        let bytes = crate::tables::build_table(&self.inner.store, sweep, &r.table).await?;
        let pieces: Vec<Result<pb::TablePiece, Status>> =
            bytes.chunks(1 << 20).map(|c| Ok(pb::TablePiece { data: c.to_vec() })).collect();
        Ok(Response::new(Box::pin(tokio_stream::iter(pieces))))
    }

    async fn get_cluster(&self, _req: Request<pb::GetClusterRequest>) -> Result<Response<pb::ClusterStatus>, Status> {
        let c = self.inner.state.lock().await.sched.cluster(self.now_ms());
        Ok(Response::new(pb::ClusterStatus {
            jobs_queued: c.jobs_queued,
            jobs_running: c.jobs_running,
            workers_live: c.workers_live,
            slots_live: c.slots_live,
            slots_free: c.slots_free,
        }))
    }
}

#[tonic::async_trait]
impl pb::workers_server::Workers for Coordinator {
    async fn register_worker(
        &self,
        req: Request<pb::RegisterWorkerRequest>,
    ) -> Result<Response<pb::RegisterWorkerReply>, Status> {
        let this = self.clone();
        detached(async move { this.register_worker_body(req).await }).await
    }

    async fn lease_job(&self, req: Request<pb::LeaseJobRequest>) -> Result<Response<pb::LeaseJobReply>, Status> {
        let this = self.clone();
        detached(async move { this.lease_job_body(req).await }).await
    }

    async fn heartbeat(&self, req: Request<pb::HeartbeatRequest>) -> Result<Response<pb::HeartbeatReply>, Status> {
        let r = req.into_inner();
        let attempts: Vec<AttemptId> = r.attempt_ids.iter().map(|a| AttemptId(*a)).collect();
        let now = self.now_ms();
        let abandon = {
            let mut st = self.inner.state.lock().await;
            st.sched.worker_seen(WorkerId(r.worker_id), now);
            st.sched.heartbeat(WorkerId(r.worker_id), &attempts, now)
        };
        Ok(Response::new(pb::HeartbeatReply { abandon_attempt_ids: abandon.iter().map(|a| a.0).collect() }))
    }

    async fn upload_chunks(&self, req: Request<Streaming<pb::Chunk>>) -> Result<Response<pb::UploadReply>, Status> {
        let mut stream = req.into_inner();
        let (mut chunks, mut samples) = (0u64, 0u64);
        while let Some(chunk) = stream.next().await {
            let chunk = chunk?;
            let this = self.clone();
            if let Some(rows) = detached(async move { this.store_chunk(chunk).await }).await? {
                chunks += 1;
                samples += rows;
            }
        }
        Ok(Response::new(pb::UploadReply { chunks_accepted: chunks, samples_accepted: samples }))
    }

    async fn complete_job(
        &self,
        req: Request<pb::CompleteJobRequest>,
    ) -> Result<Response<pb::CompleteJobReply>, Status> {
        let this = self.clone();
        detached(async move { this.complete_job_body(req).await }).await
    }

    async fn unregister_worker(
        &self,
        req: Request<pb::UnregisterWorkerRequest>,
    ) -> Result<Response<pb::UnregisterWorkerReply>, Status> {
        let worker = WorkerId(req.into_inner().worker_id);
        self.inner.state.lock().await.sched.worker_gone(worker);
        Ok(Response::new(pb::UnregisterWorkerReply {}))
    }

    async fn fail_job(&self, req: Request<pb::FailJobRequest>) -> Result<Response<pb::FailJobReply>, Status> {
        let this = self.clone();
        detached(async move { this.fail_job_body(req).await }).await
    }
}

/// The bodies of the calls that change state, run by [`detached`].
impl Coordinator {
    /// Stores one chunk (and its checkpoint): reserves its sequence number,
    /// writes the file, records it. Returns its rows, or None for a
    /// duplicate of a chunk already stored.
    async fn store_chunk(&self, chunk: pb::Chunk) -> Result<Option<u64>, Status> {
        let attempt = AttemptId(chunk.attempt_id);
        let rows = chunk_samples(&chunk)?;
        // A checkpoint must decode and resume exactly after this chunk.
        let checkpoint_ok = if chunk.checkpoint.is_empty() {
            false
        } else {
            let ckpt = granflux_engine::Checkpoint::from_bytes(&chunk.checkpoint)
                .map_err(|e| Status::invalid_argument(format!("chunk {}: checkpoint: {e}", chunk.seq)))?;
            let after = chunk.first_sample + rows.len() as u64;
            if ckpt.samples_emitted() != after {
                return Err(Status::invalid_argument(format!(
                    "chunk {}: checkpoint resumes at sample {} but the chunk ends at {after}",
                    chunk.seq,
                    ckpt.samples_emitted()
                )));
            }
            true
        };
        // Check and reserve the sequence number in one step, so two
        // streams replaying the same attempt cannot both store a chunk.
        // If storing then fails, the attempt has a hole and its
        // completion is refused (the job is retried).
        let verdict = {
            let mut st = self.inner.state.lock().await;
            let v = st.sched.check_chunk(attempt, chunk.seq, chunk.first_sample);
            if v == Ok(ChunkVerdict::Accept) {
                st.sched.chunk_stored(attempt, rows.len() as u64, self.now_ms());
            }
            v
        };
        match verdict {
            Err(refusal) => return Err(Status::failed_precondition(refusal.to_string())),
            Ok(ChunkVerdict::Duplicate) => return Ok(None),
            Ok(ChunkVerdict::Accept) => {}
        }
        let seq = chunk.seq;
        let dir = self.inner.store.dir().to_path_buf();
        let rows_for_file = rows.clone();
        let rel = tokio::task::spawn_blocking(move || data::write_chunk(&dir, attempt, seq, &rows_for_file))
            .await
            .map_err(|e| Status::internal(format!("chunk writer: {e}")))??;
        self.inner.store.insert_chunk(attempt, seq, chunk.first_sample, rows.len() as u64, &rel).await?;
        if checkpoint_ok {
            self.store_checkpoint(attempt, seq, chunk.first_sample + rows.len() as u64, chunk.checkpoint).await?;
        }
        let now = self.now_ms();
        let mut st = self.inner.state.lock().await;
        let last_collisions = rows.last().map(|s| s.collisions).unwrap_or(0);
        let prev = st.attempt_collisions.insert(attempt, last_collisions).unwrap_or(0);
        let job = st.sched.lease_of(attempt).map(|l| l.job);
        if let Some(sweep) = job.and_then(|j| st.jobs.get(&j)).map(|i| i.sweep)
            && let Some(s) = st.sweeps.get_mut(&sweep)
        {
            s.samples_received += rows.len() as u64;
            s.collisions_received += last_collisions.saturating_sub(prev);
            s.history.push_back((now, s.collisions_received, s.samples_received));
            while s.history.front().is_some_and(|h| now.saturating_sub(h.0) > 10_000) && s.history.len() > 2 {
                s.history.pop_front();
            }
        }
        drop(st);
        self.inner.changed.notify_waiters();
        Ok(Some(rows.len() as u64))
    }

    async fn submit_sweep_body(
        &self,
        req: Request<pb::SubmitSweepRequest>,
    ) -> Result<Response<pb::SubmitSweepReply>, Status> {
        let r = req.into_inner();
        let source = if r.source_name.is_empty() { "sweep" } else { r.source_name.as_str() };
        let (id, jobs, points, name, reused) = self.submit(&r.toml, source, r.force).await?;
        Ok(Response::new(pb::SubmitSweepReply { sweep_id: id.0, jobs, points, name, reused }))
    }

    async fn cancel_sweep_body(
        &self,
        req: Request<pb::CancelSweepRequest>,
    ) -> Result<Response<pb::SweepStatus>, Status> {
        Ok(Response::new(self.cancel(SweepId(req.into_inner().sweep_id)).await?))
    }

    async fn register_worker_body(
        &self,
        req: Request<pb::RegisterWorkerRequest>,
    ) -> Result<Response<pb::RegisterWorkerReply>, Status> {
        let r = req.into_inner();
        let id = self.inner.store.insert_worker(&r.hostname, r.slots, &r.version, unix_now()).await?;
        self.inner.state.lock().await.sched.worker_registered(id, r.slots, self.now_ms());
        Ok(Response::new(pb::RegisterWorkerReply {
            worker_id: id.0,
            heartbeat_interval_ms: self.inner.cfg.heartbeat_interval_for_workers().as_millis() as u64,
            lease_timeout_ms: self.inner.cfg.sched.lease_timeout_ms,
        }))
    }

    async fn lease_job_body(&self, req: Request<pb::LeaseJobRequest>) -> Result<Response<pb::LeaseJobReply>, Status> {
        let worker = WorkerId(req.into_inner().worker_id);
        let now = self.now_ms();
        let leased = {
            let mut st = self.inner.state.lock().await;
            st.sched.worker_seen(worker, now);
            match st.sched.lease(worker, now) {
                Some((job, attempt)) => {
                    let entry = st.sched.job(job);
                    let attempts = entry.map(|e| e.attempts).unwrap_or(1);
                    let resume = entry.and_then(|e| e.resume);
                    let file = st.checkpoint_files.get(&job).cloned();
                    Some((job, attempt, attempts, spec_to_pb(job, &st.jobs[&job]), resume.zip(file)))
                }
                None => None,
            }
        };
        let Some((job, attempt, attempts, spec, resume)) = leased else {
            let drained = self.inner.state.lock().await.sched.queue_empty();
            return Ok(Response::new(pb::LeaseJobReply { drained, ..Default::default() }));
        };
        self.inner.store.start_attempt(attempt, job, worker, attempts, unix_now()).await?;
        let mut reply = pb::LeaseJobReply { job: Some(spec), attempt_id: attempt.0, ..Default::default() };
        if let Some((r, file)) = resume {
            // The chunks before the checkpoint become this attempt's; the
            // dead attempt's later chunks are dropped.
            let dropped = self.inner.store.hand_over_chunks(job, r, attempt).await?;
            data::remove_files(self.inner.store.dir(), &dropped);
            match std::fs::read(self.inner.store.dir().join(&file)) {
                Ok(bytes) => {
                    self.inner.state.lock().await.sched.set_resume(job, Some(Resume { attempt, ..r }));
                    tracing::info!("job {job}: attempt {attempt} resumes at sample {}", r.samples);
                    reply.checkpoint = bytes;
                    reply.resume_seq = r.next_seq;
                    reply.resume_sample = r.samples;
                }
                Err(e) => {
                    tracing::warn!("job {job}: checkpoint {file} unreadable ({e}); attempt {attempt} starts from zero");
                    self.drop_checkpoint(job).await?;
                    self.inner.state.lock().await.sched.restart_from_zero(attempt);
                    let moved = self.inner.store.delete_chunks_of(attempt).await?;
                    data::remove_files(self.inner.store.dir(), &moved);
                }
            }
        }
        self.inner.changed.notify_waiters();
        Ok(Response::new(reply))
    }

    async fn complete_job_body(
        &self,
        req: Request<pb::CompleteJobRequest>,
    ) -> Result<Response<pb::CompleteJobReply>, Status> {
        let r = req.into_inner();
        let attempt = AttemptId(r.attempt_id);
        let (job, info, stored) = {
            let st = self.inner.state.lock().await;
            let lease = st.sched.lease_of(attempt).ok_or_else(|| {
                Status::failed_precondition(format!(
                    "attempt {attempt} holds no lease (expired, cancelled or finished)"
                ))
            })?;
            (lease.job, st.jobs[&lease.job].clone(), lease.samples)
        };
        let expected = info.spec.plan().n_samples();
        if stored != expected || r.samples != expected {
            return Err(Status::failed_precondition(format!(
                "attempt {attempt}: {stored} samples stored, worker reports {}, the job needs {expected}",
                r.samples
            )));
        }
        let chunks = self.inner.store.chunks_of(attempt).await?;
        let meta = {
            let mut m = info.spec.metadata(&self.inner.cfg.git_revision);
            m.insert("job_id".into(), job.to_string());
            m.insert("sweep_id".into(), info.sweep.to_string());
            m.insert("point_id".into(), info.point.to_string());
            m.insert("replica".into(), info.replica.to_string());
            m
        };
        let dir = self.inner.store.dir().to_path_buf();
        let sweep = info.sweep;
        let (rel, t_mean, rows) =
            tokio::task::spawn_blocking(move || data::assemble_run(&dir, sweep, job, &chunks, &meta))
                .await
                .map_err(|e| Status::internal(format!("run assembler: {e}")))??;
        let summary = json!({
            "samples": rows,
            "temperature_mean": t_mean,
            "collisions": r.collisions,
            "wall_seconds": r.wall_seconds,
            "tau_relax": r.tau_relax,
            "relax_collisions": r.relax_collisions,
            "momentum_max": r.momentum_max,
            "overlaps": r.overlaps,
            "overhead_seconds": r.overhead_seconds,
            "resumed_from_sample": r.resumed_from_sample,
        });
        let point = {
            let mut st = self.inner.state.lock().await;
            st.sched.complete(attempt).map_err(|e| Status::failed_precondition(e.to_string()))?;
            st.attempt_collisions.remove(&attempt);
            *st.completing.entry(info.point).or_default() += 1;
            info.point
        };
        let stored = self.inner.store.finish_job(attempt, job, &summary, &rel, unix_now()).await;
        // The point is analysed once its last job's row is stored: two jobs
        // of a point completing together must not let the analysis read the
        // database before the other's run file is recorded.
        let (last_stored, reopened) = {
            let mut st = self.inner.state.lock().await;
            // The database did not take the completion: the job is not
            // done after all. It goes back to the queue (from zero: its
            // chunks stay with this attempt until a completion is stored).
            let reopened = stored.is_err().then(|| st.sched.reopen(job));
            let n = st.completing.entry(point).or_default();
            *n = n.saturating_sub(1);
            (*n == 0 && st.sched.point_done(point), reopened)
        };
        if let (Some(retry), Err(e)) = (reopened, &stored) {
            let job_state = if retry == Retry::Requeued { "queued" } else { "failed" };
            let msg = format!("completion not stored: {e}");
            tracing::warn!("job {job}: attempt {attempt}: {msg}");
            let _ = self.inner.store.end_attempt(attempt, "failed", job, job_state, Some(&msg), unix_now()).await;
            let _ = self.drop_checkpoint(job).await;
            if retry == Retry::GaveUp {
                self.finish_sweep_if_done(point).await;
            }
            self.inner.changed.notify_waiters();
        }
        let attempts = stored?;
        // The chunk directories of every attempt at the job: this one's, and
        // the dead attempts' (chunks handed over to this attempt still live
        // there, and so might a chunk a dying worker's stream stored after
        // its lease had gone).
        for a in attempts.iter().chain(std::iter::once(&attempt)) {
            data::remove_chunks(self.inner.store.dir(), *a);
        }
        if let Some(f) = self.inner.state.lock().await.checkpoint_files.remove(&job) {
            data::remove_files(self.inner.store.dir(), &[f]);
        }
        if last_stored {
            self.schedule_analysis(point).await;
        }
        self.inner.changed.notify_waiters();
        Ok(Response::new(pb::CompleteJobReply {}))
    }

    async fn fail_job_body(&self, req: Request<pb::FailJobRequest>) -> Result<Response<pb::FailJobReply>, Status> {
        let r = req.into_inner();
        let attempt = AttemptId(r.attempt_id);
        let (job, retry) = {
            let mut st = self.inner.state.lock().await;
            let (job, retry) =
                st.sched.fail(attempt, r.retryable).map_err(|e| Status::failed_precondition(e.to_string()))?;
            st.attempt_collisions.remove(&attempt);
            let sweep = st.jobs[&job].sweep;
            if let Some(s) = st.sweeps.get_mut(&sweep) {
                push_error(s, format!("job {job}: {}", r.message));
            }
            (job, retry)
        };
        let job_state = if retry == Retry::Requeued { "queued" } else { "failed" };
        self.inner.store.end_attempt(attempt, "failed", job, job_state, Some(&r.message), unix_now()).await?;
        self.drop_checkpoint(job).await?;
        if retry == Retry::GaveUp {
            let point = self.inner.state.lock().await.jobs[&job].point;
            self.finish_sweep_if_done(point).await;
        }
        self.inner.changed.notify_waiters();
        Ok(Response::new(pb::FailJobReply {}))
    }
}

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

#[cfg(test)]
mod tests {
    //! Property-based fuzzing of the chunk decoder: any chunk either decodes
    //! to finite samples of consistent length or is refused, never a panic.
    use super::*;
    use proptest::prelude::*;

    /// The fixed proptest seed of this block (granflux_testkit's policy).
    const SEED: u64 = 0x6368_756e;

    fn vec_f64() -> impl Strategy<Value = Vec<f64>> {
        proptest::collection::vec(any::<f64>(), 0..8)
    }

    proptest! {
        #![proptest_config(granflux_testkit::proptest_config(512, SEED))]
        #[test]
        fn chunk_decoder_never_panics(
            tau in vec_f64(), w_re in vec_f64(), w_im in vec_f64(), wy_re in vec_f64(), wy_im in vec_f64(),
            temperature in vec_f64(), momentum in vec_f64(),
            collisions in proptest::collection::vec(any::<u64>(), 0..8),
            seq in any::<u64>(), attempt in any::<u64>(),
        ) {
            let c = pb::Chunk { attempt_id: attempt, seq, first_sample: 0, tau, w_re, w_im, wy_re, wy_im, temperature, collisions, momentum, checkpoint: Vec::new() };
            if let Ok(samples) = chunk_samples(&c) {
                prop_assert_eq!(samples.len(), c.tau.len());
                prop_assert!(!samples.is_empty());
                prop_assert!(samples.iter().all(|s| s.tau.is_finite() && s.w_re.is_finite() && s.temperature.is_finite()));
            }
        }
    }

    #[test]
    fn oversized_chunks_are_refused() {
        let n = MAX_CHUNK_SAMPLES + 1;
        let c = pb::Chunk {
            tau: vec![0.0; n],
            w_re: vec![0.0; n],
            w_im: vec![0.0; n],
            wy_re: vec![0.0; n],
            wy_im: vec![0.0; n],
            temperature: vec![1.0; n],
            collisions: vec![0; n],
            momentum: vec![0.0; n],
            ..Default::default()
        };
        assert!(chunk_samples(&c).unwrap_err().to_string().contains("at most"));
    }
}
