//! Time-origin averaged autocorrelation C(l) = Re <W(t) W*(t + l)> of a
//! complex series, by FFT (docs/physics.md section 5).
//!
//! The primitive is [`LagSums`]: for the time origins t of one stretch of a
//! series, the sums S(l) = sum_t Re[W(t) W*(t + l)] and the pair counts
//! P(l) (origins with t + l inside the series), for l = 0..=max_lag. Sums
//! and counts add over stretches, modes and runs, so pooled correlations and
//! delete-one (jackknife) correlations are differences of sums, and each lag
//! is normalised by its own number of pairs: C(l) = S(l) / P(l).
//!
//! The mean of W is not subtracted: the k != 0 mode has zero mean by
//! symmetry, and subtracting the sample mean would bias C by O(tau0 / T).
//!
//! FFT and zero padding: the linear (not circular) correlation for lags up to
//! M needs a transform of length >= n + M, the minimum that keeps every
//! product W(t) W*(t + l) from wrapping around (2n for all lags). Rather than
//! one transform of the whole series (memory O(n)), the origins are cut into
//! segments of length s and each segment is correlated with the stretch
//! [t0, t0 + s + M) in a zero-padded transform of length p >= s + M, which
//! computes the same sums exactly (up to rounding) in O(n log p) time and
//! O(p) memory. [`lag_sums_direct`] is the O(n M) reference it is tested
//! against.

use rustfft::FftPlanner;
use rustfft::num_complex::Complex64;

use crate::AnalysisError;

/// Lagged-product sums and pair counts of one stretch of time origins.
#[derive(Debug, Clone, PartialEq)]
pub struct LagSums {
    /// S(l) = sum over origins t of Re[W(t) W*(t + l)], l = 0..=max_lag.
    pub sums: Vec<f64>,
    /// P(l): number of origins t with t + l inside the series.
    pub pairs: Vec<u64>,
}

impl LagSums {
    /// All-zero sums for lags 0..=max_lag.
    pub fn zeros(max_lag: usize) -> Self {
        LagSums { sums: vec![0.0; max_lag + 1], pairs: vec![0; max_lag + 1] }
    }

    /// Largest lag held.
    pub fn max_lag(&self) -> usize {
        self.sums.len() - 1
    }

    /// Adds `other` (same max lag) scaled by `weight` to the sums; pair
    /// counts add unscaled. Used for pooling and for the measured-T
    /// normalisation, where a run's sums are divided by its mean T.
    pub fn add_scaled(&mut self, other: &LagSums, weight: f64) {
        debug_assert_eq!(self.sums.len(), other.sums.len());
        for (s, o) in self.sums.iter_mut().zip(&other.sums) {
            *s += weight * o;
        }
        for (p, o) in self.pairs.iter_mut().zip(&other.pairs) {
            *p += o;
        }
    }

    /// C(l) = S(l) / P(l); NaN where no pair exists.
    pub fn correlation(&self) -> Vec<f64> {
        self.sums.iter().zip(&self.pairs).map(|(s, &p)| if p == 0 { f64::NAN } else { s / p as f64 }).collect()
    }
}

fn check_series(re: &[f64], im: &[f64], start: usize, end: usize) -> Result<(), AnalysisError> {
    if im.len() != re.len() {
        return Err(AnalysisError::LengthMismatch { what: "imaginary part", expected: re.len(), found: im.len() });
    }
    if re.is_empty() {
        return Err(AnalysisError::TooShort { what: "series".into(), found: 0, needed: 1 });
    }
    if start >= end || end > re.len() {
        return Err(AnalysisError::invalid(
            "origins",
            format!("{start}..{end}"),
            format!("must be a non-empty range inside 0..{}", re.len()),
        ));
    }
    Ok(())
}

/// Pairs with origin in [start, end) and partner t + l < n.
fn pair_count(start: usize, end: usize, n: usize, lag: usize) -> u64 {
    let last = end.min(n.saturating_sub(lag));
    last.saturating_sub(start) as u64
}

/// Lag sums of origins t in [start, end) of the series re + i im, with
/// partners anywhere in the series, for lags 0..=max_lag, by zero-padded FFT.
///
/// ```
/// use granflux_analysis::correlation::lag_sums;
/// let re = [1.0, 0.0, -1.0, 0.0];
/// let im = [0.0, 1.0, 0.0, -1.0];
/// let s = lag_sums(&re, &im, 0, 4, 2).unwrap();
/// // W = i^t, so Re W(t) W*(t + l) = cos(pi l / 2).
/// assert!((s.sums[0] - 4.0).abs() < 1e-12 && s.sums[1].abs() < 1e-12);
/// assert!((s.sums[2] + 2.0).abs() < 1e-12);
/// assert_eq!(s.pairs, vec![4, 3, 2]);
/// ```
pub fn lag_sums(re: &[f64], im: &[f64], start: usize, end: usize, max_lag: usize) -> Result<LagSums, AnalysisError> {
    check_series(re, im, start, end)?;
    let n = re.len();
    let mut out = LagSums::zeros(max_lag);
    for (lag, p) in out.pairs.iter_mut().enumerate() {
        *p = pair_count(start, end, n, lag);
    }
    // Transform length p = s + M rounded up to a power of two, with segments
    // s of at least 3 M so that the padding costs at most a factor 4 / 3.
    let fft_len = (4 * (max_lag + 1)).max(4096).next_power_of_two();
    let seg_len = fft_len - max_lag;
    let mut planner = FftPlanner::<f64>::new();
    let forward = planner.plan_fft_forward(fft_len);
    let inverse = planner.plan_fft_inverse(fft_len);
    let mut scratch =
        vec![Complex64::default(); forward.get_inplace_scratch_len().max(inverse.get_inplace_scratch_len())];
    let mut a = vec![Complex64::default(); fft_len];
    let mut b = vec![Complex64::default(); fft_len];
    let scale = 1.0 / fft_len as f64;
    let mut seg_start = start;
    while seg_start < end {
        let seg_end = (seg_start + seg_len).min(end);
        let partner_end = (seg_end + max_lag).min(n);
        for (k, slot) in a.iter_mut().enumerate() {
            let t = seg_start + k;
            *slot = if t < seg_end { Complex64::new(re[t], im[t]) } else { Complex64::default() };
        }
        for (k, slot) in b.iter_mut().enumerate() {
            let t = seg_start + k;
            *slot = if t < partner_end { Complex64::new(re[t], im[t]) } else { Complex64::default() };
        }
        forward.process_with_scratch(&mut a, &mut scratch);
        forward.process_with_scratch(&mut b, &mut scratch);
        // IFFT(conj(A) B)(l) = sum_t conj(a_t) b_{t+l}; its real part equals
        // Re sum_t W(t) W*(t + l). No wrap-around: t + l < s + M <= p.
        for (x, y) in a.iter_mut().zip(&b) {
            *x = x.conj() * y;
        }
        inverse.process_with_scratch(&mut a, &mut scratch);
        for (s, x) in out.sums.iter_mut().zip(&a) {
            *s += x.re * scale;
        }
        seg_start = seg_end;
    }
    Ok(out)
}

/// The O(n max_lag) direct sums, same contract as [`lag_sums`]: the
/// reference the FFT is tested against, and faster for very few lags.
pub fn lag_sums_direct(
    re: &[f64],
    im: &[f64],
    start: usize,
    end: usize,
    max_lag: usize,
) -> Result<LagSums, AnalysisError> {
    check_series(re, im, start, end)?;
    let n = re.len();
    let mut out = LagSums::zeros(max_lag);
    for lag in 0..=max_lag {
        let last = end.min(n.saturating_sub(lag));
        let mut sum = 0.0;
        for t in start..last {
            // Re[(a + ib)(c - id)] = ac + bd.
            sum += re[t] * re[t + lag] + im[t] * im[t + lag];
        }
        out.sums[lag] = sum;
        out.pairs[lag] = pair_count(start, end, n, lag);
    }
    Ok(out)
}

/// C(l) = Re <W(t) W*(t + l)> of a whole series for lags 0..=max_lag, each
/// lag divided by its number of pairs n - l.
///
/// ```
/// use granflux_analysis::correlation::autocorrelation;
/// let re = [1.0, 2.0, 3.0];
/// let im = [0.0, 0.0, 1.0];
/// let c = autocorrelation(&re, &im, 1).unwrap();
/// assert!((c[0] - 15.0 / 3.0).abs() < 1e-12); // mean square
/// assert!((c[1] - (2.0 + 6.0) / 2.0).abs() < 1e-12);
/// ```
pub fn autocorrelation(re: &[f64], im: &[f64], max_lag: usize) -> Result<Vec<f64>, AnalysisError> {
    if max_lag >= re.len() {
        return Err(AnalysisError::invalid(
            "max-lag",
            max_lag,
            format!("must be below the series length {}", re.len()),
        ));
    }
    Ok(lag_sums(re, im, 0, re.len(), max_lag)?.correlation())
}
