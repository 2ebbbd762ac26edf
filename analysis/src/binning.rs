//! Ensemble means over independent runs: the mean and its standard error,
//! and a time series averaged in time bins and then over runs (the T_g(tau)
//! curves of `granflux figures`).

/// Mean of `values` and its standard error (sample standard deviation over
/// sqrt(n)); the error is 0 for fewer than two values, NaN for none.
pub fn mean_and_sem(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// One time bin of [`binned_mean`]: its centre, the mean over runs of each
/// run's bin average, and the standard error of that mean.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bin {
    /// Centre of the bin, in the units of the input times.
    pub time: f64,
    /// Mean over the runs that have samples in the bin.
    pub mean: f64,
    /// Standard error of `mean` over those runs (0 with one run).
    pub sem: f64,
}

/// Bins each run's `(times, values)` into `bins` equal intervals of the time
/// all runs cover, averages each run within a bin, and returns per bin the
/// mean over runs and its standard error. Runs are independent, so the
/// spread of their bin averages is the honest error; samples within one run
/// are correlated and are not counted separately. Non-finite values are
/// skipped; bins without samples are left out. Empty when the runs share no
/// time interval or `bins` is 0.
pub fn binned_mean(runs: &[(Vec<f64>, Vec<f64>)], bins: usize) -> Vec<Bin> {
    let start = runs.iter().filter_map(|(t, _)| t.first().copied()).fold(f64::NEG_INFINITY, f64::max);
    let end = runs.iter().filter_map(|(t, _)| t.last().copied()).fold(f64::INFINITY, f64::min);
    if runs.is_empty() || bins == 0 || end.partial_cmp(&start) != Some(std::cmp::Ordering::Greater) {
        return Vec::new();
    }
    let width = (end - start) / bins as f64;
    let per_run: Vec<Vec<Option<f64>>> = runs
        .iter()
        .map(|(times, values)| {
            let mut sum = vec![0.0; bins];
            let mut count = vec![0usize; bins];
            for (&t, &v) in times.iter().zip(values) {
                if t < start || t > end || !v.is_finite() {
                    continue;
                }
                let b = (((t - start) / width) as usize).min(bins - 1);
                sum[b] += v;
                count[b] += 1;
            }
            sum.iter().zip(&count).map(|(&s, &c)| (c > 0).then(|| s / c as f64)).collect()
        })
        .collect();
    (0..bins)
        .filter_map(|b| {
            let vals: Vec<f64> = per_run.iter().filter_map(|r| r[b]).collect();
            (!vals.is_empty()).then(|| {
                let (mean, sem) = mean_and_sem(&vals);
                Bin { time: start + (b as f64 + 0.5) * width, mean, sem }
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The standard error of 1, 2, 3, 4: sd = sqrt(5/3), sem = sd / 2.
    #[test]
    fn sem_of_four_values() {
        let (m, e) = mean_and_sem(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        assert!((e - (5.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-15);
        assert_eq!(mean_and_sem(&[7.0]), (7.0, 0.0));
    }

    /// Two runs, one +1 and one -1 off a ramp (times exact integers, so no
    /// sample sits on a bin edge): each bin's mean is the ramp's bin average
    /// (within half a sample spacing of the centre) and its error is
    /// sd(+1, -1) / sqrt(2) = 1; only the time both runs cover is binned.
    #[test]
    fn bins_average_within_runs_then_over_runs() {
        let t: Vec<f64> = (0..100).map(f64::from).collect();
        let late: Vec<f64> = (20..120).map(f64::from).collect();
        let up: Vec<f64> = t.iter().map(|x| x + 1.0).collect();
        let down: Vec<f64> = late.iter().map(|x| x - 1.0).collect();
        let bins = binned_mean(&[(t.clone(), up), (late, down)], 4);
        assert_eq!(bins.len(), 4);
        assert!(bins[0].time > 20.0 && bins[3].time < 99.0, "{bins:?}");
        for b in &bins {
            assert!((b.mean - b.time).abs() <= 0.5, "{b:?}");
            assert!((b.sem - 1.0).abs() < 1e-12, "{b:?}");
        }
        assert!(binned_mean(&[(t.clone(), t.clone())], 0).is_empty());
        assert!(binned_mean(&[(vec![0.0, 1.0], vec![1.0, 1.0]), (vec![2.0, 3.0], vec![1.0, 1.0])], 3).is_empty());
    }
}
