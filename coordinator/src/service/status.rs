//! The status of a sweep as users see it (`GetSweep`, `WatchSweep`, `ListSweeps`).

use super::*;

pub(super) fn status_of(st: &State, sweep: SweepId, now_ms: u64) -> Option<pb::SweepStatus> {
    let s = st.sweeps.get(&sweep)?;
    let c = st.sched.counts(sweep);
    let with_ids: Vec<(&PointId, &PointInfo)> = st.points.iter().filter(|(_, p)| p.sweep == sweep).collect();
    let points: Vec<&PointInfo> = with_ids.iter().map(|(_, p)| *p).collect();
    let analyzed = points.iter().filter(|p| p.analyzed).count() as u64;
    let state = sweep_state(st, sweep);
    // Rates over the last 10 s of history.
    let (mut rate_c, mut rate_s) = (0.0, 0.0);
    if let (Some(first), Some(last)) = (s.history.front(), s.history.back())
        && last.0 > first.0
    {
        let dt = (last.0 - first.0) as f64 / 1000.0;
        rate_c = (last.1 - first.1) as f64 / dt;
        rate_s = (last.2 - first.2) as f64 / dt;
    }
    let remaining = s.expected_samples.saturating_sub(s.samples_received) as f64;
    // An ended sweep has no rate and nothing to wait for: a cancelled or
    // failed one will never receive what it lacks (no ETA), a done one none.
    let eta = if state != SweepState::Running {
        rate_c = 0.0;
        if state == SweepState::Done { 0.0 } else { -1.0 }
    } else if remaining == 0.0 {
        0.0
    } else if rate_s > 0.0 {
        remaining / rate_s
    } else {
        -1.0
    };
    let (blocked, open) = st.sched.checks_waiting(sweep, now_ms);
    let checks_waiting = if blocked > 0 {
        format!(
            "verification pending: {blocked} of {open} spot checks need a second worker (a live worker other than \
             the one that produced the run); the runs are served meanwhile"
        )
    } else {
        String::new()
    };
    Some(pb::SweepStatus {
        sweep_id: sweep.0,
        name: s.name.clone(),
        state: pb::SweepState::from(state).into(),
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
        extrapolations: s.extrapolated.len() as u64,
        created_at: s.created_at,
        recent_errors: s.recent_errors.iter().cloned().collect(),
        targets: target_progress(&with_ids),
        checks_pending: c.checking,
        checks_confirmed: s.checks.confirmed,
        check_mismatches: s.checks.mismatches,
        runs_quarantined: s.checks.quarantined,
        checks_waiting,
    })
}

/// A sweep's state by the lifecycle's rule, from the in-memory state.
pub(super) fn sweep_state(st: &State, sweep: SweepId) -> SweepState {
    let Some(s) = st.sweeps.get(&sweep) else { return SweepState::Running };
    let c = st.sched.counts(sweep);
    let points = st.points.values().filter(|p| p.sweep == sweep);
    SweepState::of(SweepFacts {
        cancelled: s.cancelled,
        jobs_finished: c.finished(),
        jobs_failed: c.failed,
        pending_analyses: s.pending_analyses,
        target_deciding: target_running(st, sweep),
        unanalysed_done_points: points.filter(|p| !p.analyzed && st.sched.point_done_all(p)).count() as u64,
    })
}

/// True while a point of the sweep has a precision target still deciding:
/// between the last job of a round and the decision on the next one, every
/// job is done but the sweep is not.
/// A point with a job failed for good cannot go on (its sweep ends failed).
pub(super) fn target_running(st: &State, sweep: SweepId) -> bool {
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
pub(super) fn point_label(spec: &RunSpec) -> String {
    let mut s = format!("{} alpha={} n={}", spec.engine.as_str(), spec.alpha, spec.n);
    if let Some(d) = spec.engine.dsmc() {
        s.push_str(&format!(" f={} cells={} dt={} {}", d.f, d.cells, d.dt, d.scheme.as_str()));
    }
    s
}

pub(super) fn target_progress(points: &[(&PointId, &PointInfo)]) -> Vec<pb::TargetProgress> {
    let mut out: Vec<pb::TargetProgress> = Vec::new();
    let mut groups: BTreeMap<&str, usize> = BTreeMap::new();
    for (id, p) in points {
        let Some(t) = p.target else { continue };
        let (value, error) = p.progress.unwrap_or((f64::NAN, f64::NAN));
        let state = pb::TargetState::from(p.target_state.unwrap_or(TargetState::Running)).into();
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
