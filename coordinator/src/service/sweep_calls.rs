//! The user calls' logic (submit, status, list, cancel, retry), behind
//! the `Sweeps` tonic service of `sweeps_api.rs`.

use super::*;

impl Coordinator {
    /// Submits a sweep; returns (id, jobs, points, name).
    pub(crate) async fn submit(
        &self,
        toml: &str,
        source: &str,
        force: bool,
    ) -> Result<(SweepId, u64, u64, String, u64), CoordinatorError> {
        let sweep = parse_sweep_limited(toml, source, &self.inner.cfg.limits)?;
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
                group: point.group.clone(),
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
                st.sched.set_check_facts(j.id, j.run_worker, Check::None, Vec::new());
                st.jobs.insert(
                    j.id,
                    JobInfo { sweep: sweep_id, point: *point_id, replica: j.replica, spec, quarantined: false },
                );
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
                extrapolated: Default::default(),
                verify_fraction: sweep.verify_fraction,
                checks: Default::default(),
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
    pub(crate) async fn status(&self, sweep: SweepId) -> Result<pb::SweepStatus, CoordinatorError> {
        let now = self.now_ms();
        let st = self.inner.state.lock().await;
        status_of(&st, sweep, now).ok_or(CoordinatorError::NotFound { what: "sweep", id: sweep.0 })
    }

    pub(super) async fn list(&self) -> Vec<pb::SweepStatus> {
        let now = self.now_ms();
        let st = self.inner.state.lock().await;
        st.sweeps.keys().rev().filter_map(|id| status_of(&st, *id, now)).collect()
    }

    /// Cancels a sweep's unfinished jobs, removes the chunks and checkpoints
    /// of its running attempts, and analyses the points that have finished
    /// runs (returning once those analyses are stored).
    pub(crate) async fn cancel(&self, sweep: SweepId) -> Result<pb::SweepStatus, CoordinatorError> {
        let (cancelled, running, checks) = {
            let mut st = self.inner.state.lock().await;
            let info = st.sweeps.get_mut(&sweep).ok_or(CoordinatorError::NotFound { what: "sweep", id: sweep.0 })?;
            info.cancelled = true;
            let running: Vec<AttemptId> = st
                .jobs
                .iter()
                .filter(|(_, i)| i.sweep == sweep)
                .filter_map(|(j, _)| match st.sched.job(*j).map(|e| e.state) {
                    Some(JobState::Running(a)) => Some(a),
                    _ => None,
                })
                .collect();
            // Its spot checks are dropped with it.
            let checks: Vec<(AttemptId, JobId)> = st
                .sched
                .check_attempts_of(sweep)
                .into_iter()
                .filter_map(|a| st.sched.lease_of(a).map(|l| (a, l.job)))
                .collect();
            for a in running.iter().chain(checks.iter().map(|(a, _)| a)) {
                st.attempt_collisions.remove(a);
            }
            (st.sched.cancel_sweep(sweep), running, checks)
        };
        self.inner.store.set_jobs_state(&cancelled, JobStatus::Cancelled).await?;
        self.inner.store.set_sweep_state(sweep, SweepState::Cancelled).await?;
        self.inner.store.drop_pending_checks(sweep).await?;
        // The cancelled attempts' files: their chunks (rows and directory)
        // and the jobs' checkpoints. A chunk still in flight is refused (no
        // lease) and never written.
        for a in running {
            let paths = self.inner.store.delete_chunks_of(a).await?;
            data::remove_files(self.inner.store.dir(), &paths);
            data::remove_chunks(self.inner.store.dir(), a);
        }
        for j in &cancelled {
            self.drop_checkpoint(*j).await?;
        }
        for (a, j) in checks {
            let files = self.inner.store.end_check_attempt((a, j), AttemptState::Lost, false, unix_now()).await?;
            data::remove_files(self.inner.store.dir(), &files);
            data::remove_chunks(self.inner.store.dir(), a);
        }
        self.inner.changed.notify_waiters();
        self.analyse_cancelled(sweep).await;
        self.status(sweep).await
    }

    /// Queues a sweep's failed jobs again (or the one given), their attempt
    /// counts reset. A cancelled sweep, a job of another sweep and a job not
    /// failed are refused, naming them.
    pub(crate) async fn retry(&self, sweep: SweepId, job: Option<JobId>) -> Result<pb::SweepStatus, CoordinatorError> {
        let queued = {
            let mut st = self.inner.state.lock().await;
            let info = st.sweeps.get(&sweep).ok_or(CoordinatorError::NotFound { what: "sweep", id: sweep.0 })?;
            if info.cancelled {
                return Err(CoordinatorError::Rejected(format!("sweep {sweep} is cancelled; submit it again instead")));
            }
            if let Some(j) = job {
                let entry = st.sched.job(j).filter(|e| e.sweep == sweep);
                let entry = entry
                    .ok_or_else(|| CoordinatorError::Rejected(format!("job {j} is not a job of sweep {sweep}")))?;
                if entry.state != JobState::Failed {
                    return Err(CoordinatorError::Rejected(format!(
                        "job {j} of sweep {sweep} is {}, not failed; only failed jobs are retried",
                        entry.state.as_str()
                    )));
                }
            }
            let only = job.map(|j| vec![j]);
            st.sched.retry_failed(sweep, only.as_deref())
        };
        for j in &queued {
            self.drop_checkpoint(*j).await?;
        }
        self.inner.store.retry_jobs(sweep, &queued).await?;
        tracing::info!("sweep {sweep}: {} failed jobs queued again", queued.len());
        self.inner.changed.notify_waiters();
        self.status(sweep).await
    }

    /// Analyses the points of a cancelled sweep that have finished runs and
    /// no analysis yet, and waits for those analyses (a minute at most).
    async fn analyse_cancelled(&self, sweep: SweepId) {
        let points: Vec<PointId> = {
            let st = self.inner.state.lock().await;
            st.points
                .iter()
                .filter(|(_, p)| p.sweep == sweep && !p.analyzed)
                .filter(|(_, p)| p.jobs.iter().any(|j| st.sched.job(*j).is_some_and(|e| e.state == JobState::Done)))
                .map(|(id, _)| *id)
                .collect()
        };
        for p in points {
            self.schedule_analysis(p).await;
        }
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let notified = self.inner.changed.notified();
            let pending = self.inner.state.lock().await.sweeps.get(&sweep).map_or(0, |s| s.pending_analyses);
            if pending == 0 || Instant::now() >= deadline {
                return;
            }
            let _ = tokio::time::timeout(Duration::from_millis(200), notified).await;
        }
    }
}

/// Points of cancelled sweeps with finished runs and no stored analysis
/// (the coordinator stopped before it analysed them).
pub(super) fn cancelled_unanalysed(st: &State) -> Vec<PointId> {
    st.points
        .iter()
        .filter(|(id, p)| !p.analyzed && !st.sched.point_done(**id))
        .filter(|(_, p)| st.sweeps.get(&p.sweep).is_some_and(|s| s.cancelled))
        .filter(|(_, p)| p.jobs.iter().any(|j| st.sched.job(*j).is_some_and(|e| e.state == JobState::Done)))
        .map(|(id, _)| *id)
        .collect()
}
