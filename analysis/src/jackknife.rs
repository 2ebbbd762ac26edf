//! Delete-one jackknife over independent groups (runs, or contiguous blocks
//! of one run).
//!
//! With G groups and theta_(g) the estimate recomputed without group g, the
//! jackknife variance is (G - 1) / G * sum_g (theta_(g) - mean_g theta_(g))^2
//! (Efron and Stein; for the mean of G independent groups it is exactly the
//! squared standard error s^2 / G). The reported value is the all-group
//! estimate, not the bias-corrected one, so that a table of values and a
//! table of errors come from the same estimator.

use crate::AnalysisError;

/// A value with its standard error.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Estimate {
    /// Best estimate (all groups).
    pub value: f64,
    /// One standard error.
    pub err: f64,
}

/// Jackknife standard error from the delete-one estimates.
///
/// ```
/// use granflux_analysis::jackknife::jackknife_error;
/// // Mean of x = [1, 2, 3, 4]: delete-one means, and the error is s / sqrt(G).
/// let x = [1.0, 2.0, 3.0, 4.0];
/// let loo: Vec<f64> = (0..4).map(|g| (10.0 - x[g]) / 3.0).collect();
/// let s = (x.iter().map(|v| (v - 2.5f64).powi(2)).sum::<f64>() / 3.0).sqrt();
/// assert!((jackknife_error(&loo).unwrap() - s / 2.0).abs() < 1e-12);
/// ```
pub fn jackknife_error(delete_one: &[f64]) -> Result<f64, AnalysisError> {
    Ok(jackknife_covariance(delete_one, delete_one)?.max(0.0).sqrt())
}

/// Jackknife covariance of two estimates from their delete-one values
/// (same groups, same order): (G - 1) / G * sum (a_g - a_mean)(b_g - b_mean).
pub fn jackknife_covariance(a: &[f64], b: &[f64]) -> Result<f64, AnalysisError> {
    if a.len() != b.len() {
        return Err(AnalysisError::LengthMismatch { what: "delete-one estimates", expected: a.len(), found: b.len() });
    }
    let g = a.len();
    if g < 2 {
        return Err(AnalysisError::TooFewGroups { what: "jackknife", found: g });
    }
    let gf = g as f64;
    let a_mean = a.iter().sum::<f64>() / gf;
    let b_mean = b.iter().sum::<f64>() / gf;
    let s: f64 = a.iter().zip(b).map(|(x, y)| (x - a_mean) * (y - b_mean)).sum();
    Ok((gf - 1.0) / gf * s)
}
