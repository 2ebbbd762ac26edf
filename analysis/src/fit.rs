//! Exponential fit C(tau) = C0 exp(-tau / tau0) by least squares on ln C
//! over a window of lags (docs/physics.md section 5).
//!
//! At small lags C is not a pure exponential (the paper's Figs. 2, 3), so the
//! fit uses a window: by default the lags where C has fallen to between 0.8
//! and 0.2 of C(0) ([`FitWindow::Fractions`]), or an explicit lag range in
//! t* ([`FitWindow::Lags`]). Every lag in the window counts equally (plain,
//! unweighted least squares on ln C, as in the paper).

use crate::AnalysisError;
use crate::error::lag_text;

/// Fewest lags a window may hold: a line has two parameters, and a third
/// point is the least that leaves a residual to look at.
pub const MIN_WINDOW_LAGS: usize = 3;

/// Which lags enter the fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FitWindow {
    /// The first contiguous stretch of lags from the first lag where
    /// C / C(0) <= `upper` up to (not including) the first later lag where
    /// C / C(0) < `lower`.
    Fractions {
        /// Upper fraction of C(0), in (0, 1].
        upper: f64,
        /// Lower fraction of C(0), in (0, upper).
        lower: f64,
    },
    /// Every lag in [start, end], both in t*.
    Lags {
        /// First lag, t* (>= 0).
        start: f64,
        /// Last lag, t* (> start).
        end: f64,
    },
}

impl Default for FitWindow {
    /// The paper's choice: 0.8 to 0.2 of C(0).
    fn default() -> Self {
        FitWindow::Fractions { upper: 0.8, lower: 0.2 }
    }
}

impl FitWindow {
    /// A fraction window, checked: 0 < lower < upper <= 1.
    pub fn fractions(upper: f64, lower: f64) -> Result<Self, AnalysisError> {
        if !(upper.is_finite() && lower.is_finite() && 0.0 < lower && lower < upper && upper <= 1.0) {
            return Err(AnalysisError::invalid(
                "fit-window",
                format!("{upper}:{lower}"),
                "must be UPPER:LOWER fractions of C(0) with 0 < LOWER < UPPER <= 1 (e.g. 0.8:0.2)",
            ));
        }
        Ok(FitWindow::Fractions { upper, lower })
    }

    /// A lag-range window in t*, checked: 0 <= start < end.
    pub fn lags(start: f64, end: f64) -> Result<Self, AnalysisError> {
        if !(start.is_finite() && end.is_finite() && 0.0 <= start && start < end) {
            return Err(AnalysisError::invalid(
                "fit-lags",
                format!("{start}:{end}"),
                "must be START:END lags in t* with 0 <= START < END (e.g. 1.0:5.0)",
            ));
        }
        Ok(FitWindow::Lags { start, end })
    }

    /// The window as the user writes it: `0.8:0.2` or `lags 1:5`.
    pub fn describe(&self) -> String {
        match self {
            FitWindow::Fractions { upper, lower } => format!("{upper}:{lower}"),
            FitWindow::Lags { start, end } => format!("lags {start}:{end} t*"),
        }
    }

    /// The largest lag (in samples) this window can need, when it is known
    /// in advance (explicit lags); `None` for fractions.
    pub fn last_lag_hint(&self, sample_interval: f64) -> Option<usize> {
        match self {
            FitWindow::Fractions { .. } => None,
            FitWindow::Lags { end, .. } => Some((end / sample_interval).round() as usize),
        }
    }
}

/// Result of one exponential fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpFit {
    /// Decay time tau0 = -1 / slope, in t*.
    pub tau0: f64,
    /// Extrapolated amplitude C0 = exp(intercept).
    pub c0_fit: f64,
    /// The measured C(0) (lag 0, no fit).
    pub c0_raw: f64,
    /// First lag of the window, in samples.
    pub first_lag: usize,
    /// Last lag of the window (inclusive), in samples.
    pub last_lag: usize,
    /// Root-mean-square residual of ln C over the window (a shape
    /// diagnostic: 0 for a pure exponential).
    pub residual_rms: f64,
}

impl ExpFit {
    /// Lags in the window.
    pub fn n_points(&self) -> usize {
        self.last_lag - self.first_lag + 1
    }
}

/// Lag indices [first, last] of the window for correlation `c`.
fn window_lags(c: &[f64], sample_interval: f64, window: &FitWindow) -> Result<(usize, usize), AnalysisError> {
    let c0 = c[0];
    match *window {
        FitWindow::Fractions { upper, lower } => {
            let hint = "sample more finely (smaller --sample-interval), widen the window, or use --fit-lags";
            let Some(first) = c.iter().position(|&x| x <= upper * c0) else {
                return Err(AnalysisError::WindowTooShort {
                    window: window.describe(),
                    found: 0,
                    needed: MIN_WINDOW_LAGS,
                    hint: format!("C never falls below {upper} C(0) within {} lags; raise --max-lag", c.len() - 1),
                });
            };
            // The stretch ends just before the first lag (after `first`) where
            // C drops below lower C(0); noise may lift a point inside it
            // slightly above upper C(0) again, which does not end it.
            let Some(end) = (first + 1..c.len()).find(|&k| c[k].is_nan() || c[k] < lower * c0) else {
                return Err(AnalysisError::WindowTooShort {
                    window: window.describe(),
                    found: c.len() - first,
                    needed: MIN_WINDOW_LAGS,
                    hint: format!(
                        "C does not fall below {lower} C(0) within {} lags; raise --max-lag or run longer",
                        c.len() - 1
                    ),
                });
            };
            let last = end - 1;
            let found = if c[first] >= lower * c0 { end - first } else { 0 };
            if found < MIN_WINDOW_LAGS {
                return Err(AnalysisError::WindowTooShort {
                    window: window.describe(),
                    found,
                    needed: MIN_WINDOW_LAGS,
                    hint: hint.into(),
                });
            }
            Ok((first, last))
        }
        FitWindow::Lags { start, end } => {
            let first = (start / sample_interval).round() as usize;
            let last = (end / sample_interval).round() as usize;
            if last >= c.len() {
                return Err(AnalysisError::invalid(
                    "fit-lags",
                    format!("{start}:{end}"),
                    format!(
                        "the end lag must not exceed the largest lag computed, {} t*",
                        lag_text(c.len() - 1, sample_interval)
                    ),
                ));
            }
            let found = last.saturating_sub(first) + 1;
            if last < first || found < MIN_WINDOW_LAGS {
                return Err(AnalysisError::WindowTooShort {
                    window: window.describe(),
                    found,
                    needed: MIN_WINDOW_LAGS,
                    hint: format!("the sample interval is {sample_interval} t*; widen the lag range"),
                });
            }
            if let Some(k) = (first..=last).find(|&k| c[k].is_nan() || c[k] <= 0.0) {
                return Err(AnalysisError::NonPositiveInWindow {
                    window: window.describe(),
                    lag_tau: k as f64 * sample_interval,
                    value: c[k],
                });
            }
            Ok((first, last))
        }
    }
}

/// Fits ln C(l dt) = ln C0 - l dt / tau0 over the window.
///
/// ```
/// use granflux_analysis::fit::{FitWindow, fit_exponential};
/// let c: Vec<f64> = (0..100).map(|l| 3.0 * (-(l as f64) * 0.1 / 2.0).exp()).collect();
/// let fit = fit_exponential(&c, 0.1, &FitWindow::default()).unwrap();
/// assert!((fit.tau0 - 2.0).abs() < 1e-9 && (fit.c0_fit - 3.0).abs() < 1e-9);
/// ```
pub fn fit_exponential(c: &[f64], sample_interval: f64, window: &FitWindow) -> Result<ExpFit, AnalysisError> {
    if !(sample_interval.is_finite() && sample_interval > 0.0) {
        return Err(AnalysisError::invalid("sample-interval", sample_interval, "must be a finite number > 0 (t*)"));
    }
    if c.len() < MIN_WINDOW_LAGS {
        return Err(AnalysisError::TooShort { what: "correlation".into(), found: c.len(), needed: MIN_WINDOW_LAGS });
    }
    let c0 = c[0];
    if !c0.is_finite() {
        return Err(AnalysisError::NonFinite { what: "C(0)".into() });
    }
    if c0 <= 0.0 {
        return Err(AnalysisError::NonPositiveC0 { c0 });
    }
    let (first, last) = window_lags(c, sample_interval, window)?;
    let xs: Vec<f64> = (first..=last).map(|k| k as f64 * sample_interval).collect();
    let ys: Vec<f64> = (first..=last).map(|k| c[k].ln()).collect();
    let (slope, intercept) = decaying_line(&xs, &ys, |_| 1.0)?;
    let m = xs.len() as f64;
    let residual_rms = (xs.iter().zip(&ys).map(|(x, y)| (y - intercept - slope * x).powi(2)).sum::<f64>() / m).sqrt();
    Ok(ExpFit {
        tau0: -1.0 / slope,
        c0_fit: intercept.exp(),
        c0_raw: c0,
        first_lag: first,
        last_lag: last,
        residual_rms,
    })
}

/// Integrated correlation time tau_int = int_0^inf C(tau) d tau / C(0), from
/// the measured C up to the last lag of the fit window (trapezoid rule) and
/// the fitted exponential beyond it: int_{t_e}^inf C0 e^{-tau/tau0} =
/// C0 tau0 e^{-t_e/tau0}.
///
/// Why this cut: beyond the window C has fallen below its lower fraction
/// (0.2 C(0) by default) and its relative noise grows, so integrating the
/// measured C further adds mostly noise (the integral's variance grows
/// linearly with the cut), while the exponential tail is what the fit
/// describes well. Below the cut the non-exponential short-time part enters
/// as measured, which is the point: for a pure exponential tau_int = tau0
/// (to the trapezoid error, relative (dt / tau0)^2 / 12), and where the start
/// is flatter than an exponential tau_int exceeds the fitted tau0 and the raw
/// C(0) replaces the extrapolated one.
///
/// ```
/// use granflux_analysis::fit::{FitWindow, fit_exponential, integrated_time};
/// let dt = 0.01;
/// let c: Vec<f64> = (0..2000).map(|l| 3.0 * (-(l as f64) * dt / 2.0).exp()).collect();
/// let fit = fit_exponential(&c, dt, &FitWindow::default()).unwrap();
/// // Trapezoid error (dt / tau0)^2 / 12 = 2e-6 relative.
/// assert!((integrated_time(&c, dt, &fit) - 2.0).abs() < 1e-5);
/// ```
pub fn integrated_time(c: &[f64], sample_interval: f64, fit: &ExpFit) -> f64 {
    let last = fit.last_lag.min(c.len() - 1);
    let mut area = 0.5 * (c[0] + c[last]);
    for x in &c[1..last] {
        area += x;
    }
    area *= sample_interval;
    let t_end = last as f64 * sample_interval;
    let tail = fit.c0_fit * fit.tau0 * (-t_end / fit.tau0).exp();
    (area + tail) / c[0]
}

/// Decay time from the same window as `fit`, with each lag of ln C weighted
/// by the inverse of its variance: the route [`crate::pipeline::Estimator::Weighted`].
///
/// Why these weights. For a long average over time origins, Bartlett's
/// formula gives var C^(tau) ~ (1/T) sum_k [C(k)^2 + C(k + tau) C(k - tau)]:
/// the absolute error of C^ changes by at most a factor 2 across lags (the
/// second sum falls from sum C^2 to 0 beyond tau0), so the error of ln C^,
/// var C^ / C^2, grows as 1 / C(tau)^2, a factor 25 across the default
/// window (0.8 to 0.2 of C(0)). The paper's unweighted fit gives the noisy end
/// of the window the same say as the precise start; weights w(tau) = C(tau)^2
/// are the diagonal of the inverse covariance up to that factor 2 (including
/// it changed nothing measurable: docs/benchmarks-log.md, "A weighted fit of
/// tau0"). The weights are taken from the unweighted fit's exponential,
/// w = exp(-2 tau / tau0), not from the noisy C^ itself, so that no weight is
/// correlated with the noise of the point it weights. The full generalised
/// least squares (Bartlett's off-diagonal covariance too) was tried and
/// rejected: C is not exactly exponential at the start of the window, and
/// GLS then follows the local slope there and moved tau0 by up to 50 % at
/// N = 1000.
///
/// For an exact exponential both fits return the same tau0; on noisy
/// data they estimate the same decay, the weighted one with ~12 % less
/// error at alpha = 0.8 (tests: `analysis/tests/estimators.rs`).
///
/// ```
/// use granflux_analysis::fit::{FitWindow, fit_exponential, weighted_decay_time};
/// let c: Vec<f64> = (0..100).map(|l| 3.0 * (-(l as f64) * 0.1 / 2.0).exp()).collect();
/// let fit = fit_exponential(&c, 0.1, &FitWindow::default()).unwrap();
/// assert!((weighted_decay_time(&c, 0.1, &fit).unwrap() - 2.0).abs() < 1e-9);
/// ```
pub fn weighted_decay_time(c: &[f64], sample_interval: f64, fit: &ExpFit) -> Result<f64, AnalysisError> {
    // The window's lags all hold C > 0: `fit_exponential` checked them.
    let xs: Vec<f64> = (fit.first_lag..=fit.last_lag).map(|k| k as f64 * sample_interval).collect();
    let ys: Vec<f64> = (fit.first_lag..=fit.last_lag).map(|k| c[k].ln()).collect();
    let x_first = xs[0];
    let (slope, _) = decaying_line(&xs, &ys, |x| (-2.0 * (x - x_first) / fit.tau0).exp())?;
    Ok(-1.0 / slope)
}

/// Weighted least squares of the line y = intercept + slope x, centred
/// (slope = sum w dx dy / sum w dx^2), with weight `w(x)` at each point;
/// (slope, intercept), or the error when the slope is not negative. With
/// unit weights the sums are those of plain least squares, to the bit.
fn decaying_line(xs: &[f64], ys: &[f64], w: impl Fn(f64) -> f64) -> Result<(f64, f64), AnalysisError> {
    let ws: Vec<f64> = xs.iter().map(|&x| w(x)).collect();
    let s: f64 = ws.iter().sum();
    let x_mean = ws.iter().zip(xs).map(|(w, x)| w * x).sum::<f64>() / s;
    let y_mean = ws.iter().zip(ys).map(|(w, y)| w * y).sum::<f64>() / s;
    let sxx: f64 = ws.iter().zip(xs).map(|(w, x)| w * (x - x_mean).powi(2)).sum();
    let sxy: f64 = ws.iter().zip(xs).zip(ys).map(|((w, x), y)| w * (x - x_mean) * (y - y_mean)).sum();
    let slope = sxy / sxx;
    if slope.is_nan() || slope >= 0.0 {
        return Err(AnalysisError::NotDecaying { slope });
    }
    Ok((slope, y_mean - slope * x_mean))
}
