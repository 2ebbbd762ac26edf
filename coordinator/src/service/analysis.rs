//! Point analysis, target decisions and the end of a sweep: the lifecycle's
//! side effects (the rules are pure, in `crate::lifecycle` and `crate::target`).

use super::*;
use crate::record::{DesignEntry, GroupRecord};
use crate::target::ShellAnalyses;
use granflux_analysis::report::{ExtrapolationReport, PointRecord, PointReport};
use granflux_format::RunSpec;

impl Coordinator {
    /// Counts a pending analysis and runs it in the background. Returns a
    /// boxed `Send` future: analyses can schedule analyses (a target's reused
    /// runs), and the named type breaks the cycle in the futures' types.
    pub(super) fn schedule_analysis(
        &self,
        point: PointId,
    ) -> Pin<Box<dyn std::future::Future<Output = ()> + Send + '_>> {
        Box::pin(self.schedule_analysis_inner(point))
    }

    pub(super) async fn schedule_analysis_inner(&self, point: PointId) {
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

    pub(super) async fn analyze(&self, point: PointId) -> Result<(), CoordinatorError> {
        let store = &self.inner.store;
        let (sweep, spec, group_key, group_typed, settings) = {
            let st = self.inner.state.lock().await;
            let p = &st.points[&point];
            (p.sweep, p.spec.clone(), p.group_key.clone(), p.group.clone(), p.settings)
        };
        let paths = store.point_run_paths(point).await?;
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
            let (value, err) = result.as_ref().map(|a| estimate(&a.report, t.quantity)).unwrap_or((f64::NAN, f64::NAN));
            let runs = {
                let mut st = self.inner.state.lock().await;
                let p = st.points.get_mut(&point).expect("analysed points exist");
                p.progress = Some((value, err));
                p.jobs.len() as u32
            };
            self.enact(point, point_decision(&t, runs, value, err)).await?;
        }
        // The group's extrapolation, once every point of it is analysed:
        // the 1/N line of shell 1 (two sizes or more) and the limit k -> 0
        // over every (N, shell) point.
        let group: Vec<_> = store.points(Some(sweep)).await?.into_iter().filter(|p| p.group_key == group_key).collect();
        let records: Vec<(&RunSpec, &PointRecord)> =
            group.iter().filter_map(|p| p.analysis.as_ref().map(|a| (&p.spec, a))).collect();
        if records.len() == group.len() {
            let analysed: Vec<(usize, &PointReport)> = records.iter().map(|(s, a)| (s.n, &a.report)).collect();
            let mut distinct: Vec<usize> = analysed.iter().map(|(n, _)| *n).collect();
            distinct.sort_unstable();
            distinct.dedup();
            let k_limit = data::k_limit_group(&records, &settings);
            let has_k_limit = k_limit.as_ref().is_some_and(|k| k.c_inf.limit.is_some());
            let fit = if distinct.len() >= 2 {
                match data::extrapolate_group(&analysed) {
                    Ok(fit) => Some(fit),
                    Err(e) => {
                        let mut st = self.inner.state.lock().await;
                        if let Some(s) = st.sweeps.get_mut(&sweep) {
                            push_error(s, format!("extrapolation of {group_key}: {e}"));
                        }
                        None
                    }
                }
            } else if has_k_limit {
                // One size with shells: no 1/N line, the k -> 0 limit alone.
                Some(ExtrapolationReport { estimator: settings.estimator.name().to_string(), ..Default::default() })
            } else {
                None
            };
            if let Some(fit) = fit {
                let max_ratio = analysed.iter().map(|(_, a)| a.n_over_n_critical).fold(0.0f64, f64::max);
                let mut v =
                    GroupRecord::new(fit, &spec, group_typed.cells.is_some(), group_typed.fictive_per_cell, max_ratio);
                v.k_limit = k_limit;
                store.set_extrapolation(sweep, &group_key, &v).await?;
                if let Some(s) = self.inner.state.lock().await.sweeps.get_mut(&sweep) {
                    s.extrapolated.insert(group_key.clone());
                }
            }
        }
        Ok(())
    }

    /// Takes the `c_inf` decision of `point`'s group once every point of
    /// the group is done and analysed with all its runs, once per round.
    pub(super) async fn decide_group(&self, point: PointId) -> Result<(), CoordinatorError> {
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
                    let cost = run_cost(s.n, s.tau, s.relax, s.engine.dsmc().map_or(1.0, |d| d.f));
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
        let settings = rows.iter().find(|r| r.group_key == group_key).map(|r| r.settings).unwrap_or_default();
        let group: Vec<GroupPoint<ShellAnalyses>> = members
            .iter()
            .map(|(id, n, runs, cost)| GroupPoint {
                n: *n,
                runs: *runs,
                run_cost: *cost,
                analysis: rows
                    .iter()
                    .find(|r| r.id == *id)
                    .and_then(|r| r.analysis.as_ref().map(|a| data::shell_analyses(&r.spec, a))),
            })
            .collect();
        // The k -> 0 limit with its total error where the group's (N, shell)
        // points allow it, else the 1/N line (`data::target_c_inf`).
        let fit = |pts: &[(usize, &ShellAnalyses)]| data::target_c_inf(pts, settings.estimator, settings.k2_max);
        let analysed: Option<Vec<(usize, &ShellAnalyses)>> =
            group.iter().map(|g| g.analysis.as_ref().map(|a| (g.n, a))).collect();
        let progress = analysed.and_then(|pts| fit(&pts));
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
    pub(super) async fn record_design(
        &self,
        sweep: SweepId,
        group_key: &str,
        group: &[GroupPoint<ShellAnalyses>],
        plan: &Design,
    ) -> Result<(), CoordinatorError> {
        let rows = self.inner.store.extrapolations(sweep).await?;
        let Some((_, mut v)) = rows.into_iter().find(|(k, _)| k == group_key) else { return Ok(()) };
        let sizes: Vec<DesignEntry> = group
            .iter()
            .zip(&plan.sizes)
            .map(|(g, s)| DesignEntry {
                n: g.n,
                runs: g.runs,
                planned_runs: s.planned_runs,
                run_cost: g.run_cost,
                efficiency: s.efficiency,
                role: s.role.as_str().to_string(),
            })
            .collect();
        for (g, s) in group.iter().zip(&plan.sizes).filter(|(_, s)| s.role == crate::target::SizeRole::Costly) {
            tracing::info!(
                "{group_key}: N = {} flagged costly (a CPU-second there buys {:.3} of the best size's information)",
                g.n,
                s.efficiency
            );
        }
        v.design = Some(sizes);
        v.design_projected_err = Some(plan.projected_err);
        v.design_meets_goal = Some(plan.meets_goal);
        v.design_added_cost = Some(plan.added_cost);
        self.inner.store.set_extrapolation(sweep, group_key, &v).await
    }

    /// Applies a target decision to one point: records a stop, or queues the
    /// runs `total` asks for (reusing identical stored jobs unless the sweep
    /// was forced). Nothing is added to a cancelled sweep.
    pub(super) async fn enact(&self, point: PointId, decision: Decision) -> Result<(), CoordinatorError> {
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
                        st.sched.set_check_facts(j.id, j.run_worker, Check::None, Vec::new());
                        st.jobs.insert(j.id, JobInfo { sweep, point, replica: j.replica, spec, quarantined: false });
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

    /// Stores a sweep's final state once the lifecycle says it is finished
    /// (the same rule `status` reports by). A database that refuses is
    /// logged: the stored state is then re-derived at the next restart,
    /// where an unfinished sweep's done points are analysed again.
    pub(super) async fn finish_sweep_if_done(&self, point: PointId) {
        let finished = {
            let st = self.inner.state.lock().await;
            let Some(sweep) = st.points.get(&point).map(|p| p.sweep) else { return };
            let state = sweep_state(&st, sweep);
            (state.is_terminal() && state != SweepState::Cancelled).then_some((sweep, state))
        };
        if let Some((sweep, state)) = finished
            && let Err(e) = self.inner.store.set_sweep_state(sweep, state).await
        {
            tracing::error!("sweep {sweep}: storing its final state {state} failed: {e}");
        }
    }
}
