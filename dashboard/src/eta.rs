//! A sweep's remaining time from the CPU its finished jobs measured, with
//! its uncertainty, and a smoother that keeps the shown estimate steady.
//!
//! The coordinator's own `eta_seconds` divides the samples still to come by
//! the sample rate of the last 10 s, which jumps whenever a job starts,
//! ends or changes size. Here the cost of a job is its work, `n * tau` for
//! MD (collisions grow with N times the run length) and `f * n * tau / dt`
//! for DSMC (particle steps), and every finished job measures seconds per
//! unit of work. Per engine, the ratio estimator k = sum(wall) / sum(cost)
//! gives the rate, with the standard error of a ratio estimate,
//! se(k) = sqrt(sum (w_j - k c_j)^2 / (m (m - 1))) / mean(c), over the m
//! finished jobs of that engine. The remaining work is the cost of the
//! unfinished jobs less the share of their samples already received, run
//! `parallel` at a time. The error states only the rate's uncertainty
//! (how many jobs at once is taken as it is now).
//!
//! Two or three finished jobs say little about how much one job's rate
//! scatters: two that happen to agree would give an error of zero. So the
//! rate's relative error is never taken below [`RATE_SCATTER`] / sqrt(m),
//! the error of a mean of m rates that each scatter by that much (a shared
//! machine's load alone moves a job's rate by more). A finished job whose
//! wall time is missing or zero (a run reused from an earlier sweep, timed
//! there) measures no rate but counts as finished.

/// One job as the `runs` table describes it.
#[derive(Debug, Clone, PartialEq)]
pub struct JobCost {
    /// `md` or `dsmc` (rates are measured per engine).
    pub engine: String,
    /// Its work in the engine's unit (see the module doc).
    pub cost: f64,
    /// Samples a complete run has (tau / sample_interval).
    pub expected_samples: f64,
    /// For a finished job: the engine's wall seconds and its samples.
    pub done: Option<(f64, f64)>,
    /// Failed or cancelled: no work remains and no rate is measured.
    pub ended_without_result: bool,
}

/// A remaining-time estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Eta {
    /// Seconds to the end of the sweep's jobs.
    pub seconds: f64,
    /// One standard error of `seconds` (NaN with one measured job per engine).
    pub sigma: f64,
    /// Finished jobs the rate was measured on.
    pub measured_jobs: usize,
}

/// The least relative scatter of one job's rate assumed (see the module doc).
pub const RATE_SCATTER: f64 = 0.1;

/// A finished job's wall seconds and cost, when it measured a rate.
fn measured(j: &JobCost) -> Option<(f64, f64)> {
    j.done.map(|d| (d.0, j.cost)).filter(|(w, c)| *w > 0.0 && *c > 0.0)
}

/// The estimate, or None when it cannot be made (an engine with work left
/// has no finished job yet, or nothing runs).
pub fn estimate(jobs: &[JobCost], samples_received: f64, parallel: f64) -> Option<Eta> {
    let unfinished: Vec<&JobCost> = jobs.iter().filter(|j| j.done.is_none() && !j.ended_without_result).collect();
    // The basis: every finished job that measured a rate, of any engine.
    let measured_jobs = jobs.iter().filter(|j| measured(j).is_some()).count();
    if unfinished.is_empty() {
        return Some(Eta { seconds: 0.0, sigma: 0.0, measured_jobs });
    }
    if parallel.is_nan() || parallel < 1.0 {
        return None;
    }
    let done_samples: f64 = jobs.iter().filter_map(|j| j.done.map(|d| d.1)).sum();
    let expected_left: f64 = unfinished.iter().map(|j| j.expected_samples).sum();
    let share_done =
        if expected_left > 0.0 { ((samples_received - done_samples) / expected_left).clamp(0.0, 1.0) } else { 0.0 };
    let mut engines: Vec<&str> = unfinished.iter().map(|j| j.engine.as_str()).collect();
    engines.sort_unstable();
    engines.dedup();
    let (mut seconds, mut variance) = (0.0, 0.0);
    for engine in engines {
        let finished: Vec<(f64, f64)> = jobs.iter().filter(|j| j.engine == engine).filter_map(measured).collect();
        let m = finished.len();
        let cost_sum: f64 = finished.iter().map(|f| f.1).sum();
        if m == 0 || cost_sum.is_nan() || cost_sum <= 0.0 {
            return None;
        }
        let k = finished.iter().map(|f| f.0).sum::<f64>() / cost_sum;
        let se = if m >= 2 {
            let ss: f64 = finished.iter().map(|(w, c)| (w - k * c).powi(2)).sum();
            let ratio_se = (ss / (m * (m - 1)) as f64).sqrt() / (cost_sum / m as f64);
            ratio_se.max(RATE_SCATTER * k / (m as f64).sqrt())
        } else {
            f64::NAN
        };
        let left: f64 =
            unfinished.iter().filter(|j| j.engine == engine).map(|j| j.cost).sum::<f64>() * (1.0 - share_done);
        seconds += left * k / parallel;
        variance += (left * se / parallel).powi(2);
    }
    Some(Eta { seconds, sigma: variance.sqrt(), measured_jobs })
}

/// Time constant of [`Smoother`], in seconds: long against the jumps of
/// a job starting or ending, short against a sweep's length.
pub const SMOOTHING_SECONDS: f64 = 20.0;

/// Exponential smoothing of the predicted finishing time (not of the
/// remaining seconds, which fall by themselves as time passes): a steady
/// prediction stays put, a jump moves it by 1 - exp(-dt / tau) of the way.
#[derive(Debug, Clone, Copy, Default)]
pub struct Smoother {
    last: Option<(f64, f64, f64)>,
}

impl Smoother {
    /// Feeds the estimate `eta` made at `now` (seconds on any steady
    /// clock); returns the smoothed estimate at `now`.
    pub fn update(&mut self, now: f64, eta: Eta) -> Eta {
        let finish = now + eta.seconds;
        let (at, sigma) = match self.last {
            Some((t, f, s)) if now >= t && f.is_finite() => {
                let a = 1.0 - (-(now - t) / SMOOTHING_SECONDS).exp();
                let s = if s.is_finite() && eta.sigma.is_finite() { s + a * (eta.sigma - s) } else { eta.sigma };
                (f + a * (finish - f), s)
            }
            _ => (finish, eta.sigma),
        };
        self.last = Some((now, at, sigma));
        Eta { seconds: (at - now).max(0.0), sigma, ..eta }
    }
}

/// `1 h 05 min`, `3 min 20 s`, `45 s`: a duration as a person reads it.
pub fn human(seconds: f64) -> String {
    if !seconds.is_finite() {
        return "?".into();
    }
    let s = seconds.max(0.0).round() as u64;
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, (s % 3600) / 60),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(cost: f64, done: Option<f64>) -> JobCost {
        JobCost {
            engine: "md".into(),
            cost,
            expected_samples: 100.0,
            done: done.map(|w| (w, 100.0)),
            ended_without_result: false,
        }
    }

    #[test]
    fn remaining_work_times_the_measured_rate_over_the_parallel_jobs() {
        // Two finished jobs at exactly 2 s per unit; three unfinished of
        // cost 10, 10 and 20, nothing of theirs received yet, 2 at a time:
        // 40 units * 2 s / 2 = 40 s, and no spread in the rate.
        let jobs = [job(1.0, Some(2.0)), job(3.0, Some(6.0)), job(10.0, None), job(10.0, None), job(20.0, None)];
        let eta = estimate(&jobs, 200.0, 2.0).unwrap();
        assert!((eta.seconds - 40.0).abs() < 1e-12, "{eta:?}");
        assert_eq!(eta.measured_jobs, 2);
        // Two jobs that agree exactly: the error of two rates that scatter
        // by RATE_SCATTER each, 40 s * 0.1 / sqrt(2), not zero.
        assert!((eta.sigma - 40.0 * RATE_SCATTER / 2f64.sqrt()).abs() < 1e-9, "{eta:?}");
        // Half the unfinished samples received: half the time.
        let eta = estimate(&jobs, 200.0 + 150.0, 2.0).unwrap();
        assert!((eta.seconds - 20.0).abs() < 1e-12, "{eta:?}");
    }

    #[test]
    fn the_error_is_the_ratio_estimators_standard_error() {
        // Rates 1 and 3 s per unit on cost 1 each: k = 2, residuals -1 and
        // +1, se = sqrt(2 / 2) / 1 = 1; 10 units left on 1 slot: 20 +- 10 s.
        let jobs = [job(1.0, Some(1.0)), job(1.0, Some(3.0)), job(10.0, None)];
        let eta = estimate(&jobs, 200.0, 1.0).unwrap();
        assert!((eta.seconds - 20.0).abs() < 1e-12 && (eta.sigma - 10.0).abs() < 1e-12, "{eta:?}");
        // One measured job: a value, and an unknown error.
        let eta = estimate(&[job(1.0, Some(1.0)), job(1.0, None)], 100.0, 1.0).unwrap();
        assert!(eta.seconds == 1.0 && eta.sigma.is_nan(), "{eta:?}");
    }

    /// Every finished job is in the basis, also those of an engine with
    /// no work left; a finished job without a wall time (reused) counts as
    /// finished, measures nothing and leaves no work.
    #[test]
    fn the_basis_counts_every_finished_job() {
        let mut dsmc = job(1.0, Some(5.0));
        dsmc.engine = "dsmc".into();
        let reused = job(1.0, Some(0.0));
        let jobs = [dsmc, job(1.0, Some(2.0)), job(1.0, Some(2.2)), reused, job(1.0, None)];
        let eta = estimate(&jobs, 400.0, 1.0).unwrap();
        assert_eq!(eta.measured_jobs, 3, "{eta:?}");
        // The MD rate from its two timed jobs only: 2.1 s per unit.
        assert!((eta.seconds - 2.1).abs() < 1e-12, "{eta:?}");
    }

    #[test]
    fn no_estimate_without_a_measured_job_of_each_engine_or_without_workers() {
        assert_eq!(estimate(&[job(1.0, None)], 0.0, 1.0), None);
        let mut dsmc = job(1.0, None);
        dsmc.engine = "dsmc".into();
        assert_eq!(estimate(&[job(1.0, Some(1.0)), dsmc], 100.0, 1.0), None);
        assert_eq!(estimate(&[job(1.0, Some(1.0)), job(1.0, None)], 100.0, 0.0), None);
        // Nothing left: zero, whatever runs.
        assert_eq!(estimate(&[job(1.0, Some(1.0))], 100.0, 0.0).unwrap().seconds, 0.0);
    }

    #[test]
    fn the_smoother_holds_a_steady_prediction_and_damps_jumps() {
        let e = |s| Eta { seconds: s, sigma: 1.0, measured_jobs: 3 };
        let mut sm = Smoother::default();
        assert_eq!(sm.update(0.0, e(100.0)).seconds, 100.0);
        // The same finishing time predicted later: the countdown, exactly.
        assert!((sm.update(10.0, e(90.0)).seconds - 90.0).abs() < 1e-9);
        // A jump to 200 s two seconds later moves it by 1 - e^(-2/20),
        // about 10 % of the way (88 + 0.095 * 112 = 98.7 s left), not to 200.
        let s = sm.update(12.0, e(200.0)).seconds;
        let expected = 88.0 + (1.0 - (-0.1f64).exp()) * 112.0;
        assert!((s - expected).abs() < 1e-9, "{s} vs {expected}");
    }

    #[test]
    fn durations_read_like_a_person_writes_them() {
        assert_eq!(human(45.4), "45 s");
        assert_eq!(human(200.0), "3 min 20 s");
        assert_eq!(human(3900.0), "1 h 05 min");
        assert_eq!(human(f64::NAN), "?");
    }
}
