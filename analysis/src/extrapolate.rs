//! N -> infinity: weighted least squares of nu~ and nu~' against 1/N and
//! c_inf = nu~'_inf / nu~_inf (physics.md section 5, the paper's Figs. 4-6).
//!
//! Weights are 1 / err^2. The intercept of a weighted straight line is a
//! linear combination sum_i u_i y_i of the data, so its variance is
//! sum_i u_i^2 err_i^2 and the covariance of the two intercepts (nu~ and
//! nu~', fitted with their own weights u and v) is sum_i u_i v_i cov_i, where
//! cov_i is the covariance of nu~ and nu~' at point i (the jackknife gives it;
//! points at different N are independent). The c_inf error propagates both
//! variances and that covariance to first order.

use crate::AnalysisError;
use crate::jackknife::Estimate;

/// A straight line y = intercept + slope x fitted by weighted least squares.
#[derive(Debug, Clone, PartialEq)]
pub struct LineFit {
    /// Intercept (the value at x = 1/N = 0) with its standard error.
    pub intercept: Estimate,
    /// Slope with its standard error.
    pub slope: Estimate,
    /// Covariance of intercept and slope.
    pub cov_intercept_slope: f64,
    /// Weighted sum of squared residuals, sum ((y - fit) / err)^2.
    pub chi2: f64,
    /// Degrees of freedom, points - 2.
    pub dof: usize,
    /// Coefficients u_i with intercept = sum_i u_i y_i.
    pub intercept_coefficients: Vec<f64>,
}

impl LineFit {
    /// chi2 / dof, or `None` with no degrees of freedom. The standard errors
    /// are from the input errors alone (not rescaled by this).
    pub fn chi2_per_dof(&self) -> Option<f64> {
        (self.dof > 0).then(|| self.chi2 / self.dof as f64)
    }
}

/// Weighted least-squares line through (x_i, y_i +- err_i).
///
/// ```
/// use granflux_analysis::extrapolate::weighted_line_fit;
/// let x = [1.0 / 1000.0, 1.0 / 2000.0, 1.0 / 3000.0];
/// let y: Vec<f64> = x.iter().map(|x| 0.2 + 50.0 * x).collect();
/// let fit = weighted_line_fit(&x, &y, &[0.01, 0.01, 0.01]).unwrap();
/// assert!((fit.intercept.value - 0.2).abs() < 1e-12 && (fit.slope.value - 50.0).abs() < 1e-9);
/// assert!(fit.chi2 < 1e-20 && fit.dof == 1);
/// ```
pub fn weighted_line_fit(x: &[f64], y: &[f64], err: &[f64]) -> Result<LineFit, AnalysisError> {
    if y.len() != x.len() {
        return Err(AnalysisError::LengthMismatch { what: "y", expected: x.len(), found: y.len() });
    }
    if err.len() != x.len() {
        return Err(AnalysisError::LengthMismatch { what: "err", expected: x.len(), found: err.len() });
    }
    for (k, ((xi, yi), ei)) in x.iter().zip(y).zip(err).enumerate() {
        if !(xi.is_finite() && yi.is_finite()) {
            return Err(AnalysisError::NonFinite { what: format!("point {k}") });
        }
        if !(ei.is_finite() && *ei > 0.0) {
            return Err(AnalysisError::invalid("err", ei, format!("point {k}: errors must be finite and > 0")));
        }
    }
    let mut distinct: Vec<f64> = x.to_vec();
    distinct.sort_by(f64::total_cmp);
    distinct.dedup();
    if distinct.len() < 2 {
        return Err(AnalysisError::TooFewSizes { found: distinct.len() });
    }
    let w: Vec<f64> = err.iter().map(|e| 1.0 / (e * e)).collect();
    let s: f64 = w.iter().sum();
    let sx: f64 = w.iter().zip(x).map(|(w, x)| w * x).sum();
    let sxx: f64 = w.iter().zip(x).map(|(w, x)| w * x * x).sum();
    let sy: f64 = w.iter().zip(y).map(|(w, y)| w * y).sum();
    let sxy: f64 = w.iter().zip(x).zip(y).map(|((w, x), y)| w * x * y).sum();
    let delta = s * sxx - sx * sx;
    let intercept = (sxx * sy - sx * sxy) / delta;
    let slope = (s * sxy - sx * sy) / delta;
    let chi2 = x.iter().zip(y).zip(&w).map(|((x, y), w)| w * (y - intercept - slope * x).powi(2)).sum();
    let intercept_coefficients = w.iter().zip(x).map(|(w, x)| w * (sxx - sx * x) / delta).collect();
    Ok(LineFit {
        intercept: Estimate { value: intercept, err: (sxx / delta).sqrt() },
        slope: Estimate { value: slope, err: (s / delta).sqrt() },
        cov_intercept_slope: -sx / delta,
        chi2,
        dof: x.len() - 2,
        intercept_coefficients,
    })
}

/// Ratio a / b with the first-order propagated error, given cov(a, b):
/// var(a/b) = (a/b)^2 (var a / a^2 + var b / b^2 - 2 cov / (a b)).
pub fn ratio(a: Estimate, b: Estimate, cov: f64) -> Estimate {
    let r = a.value / b.value;
    let rel = (a.err / a.value).powi(2) + (b.err / b.value).powi(2) - 2.0 * cov / (a.value * b.value);
    Estimate { value: r, err: r.abs() * rel.max(0.0).sqrt() }
}

/// One system size of an extrapolation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SizePoint {
    /// Number of particles N.
    pub n_particles: f64,
    /// nu~ at this N.
    pub nu_tilde: Estimate,
    /// nu~' at this N.
    pub nu_tilde_prime: Estimate,
    /// Covariance of nu~ and nu~' at this N, when known.
    pub cov: Option<f64>,
}

/// N -> infinity limits of one series of sizes.
#[derive(Debug, Clone, PartialEq)]
pub struct Extrapolation {
    /// nu~ against 1/N.
    pub nu_tilde: LineFit,
    /// nu~' against 1/N.
    pub nu_tilde_prime: LineFit,
    /// Covariance of the two intercepts (from the points' covariances;
    /// points without one count as uncorrelated).
    pub cov_intercepts: f64,
    /// Points whose nu~, nu~' covariance was known and used.
    pub points_with_covariance: usize,
    /// c_inf = nu~'_inf / nu~_inf with its propagated error.
    pub c_inf: Estimate,
}

/// Fits nu~ and nu~' linearly in 1/N and forms c_inf.
pub fn extrapolate(points: &[SizePoint]) -> Result<Extrapolation, AnalysisError> {
    if let Some(p) = points.iter().find(|p| !(p.n_particles.is_finite() && p.n_particles >= 1.0)) {
        return Err(AnalysisError::invalid("n", p.n_particles, "must be a finite number >= 1"));
    }
    let x: Vec<f64> = points.iter().map(|p| 1.0 / p.n_particles).collect();
    let fit_of = |f: fn(&SizePoint) -> Estimate| -> Result<LineFit, AnalysisError> {
        let y: Vec<f64> = points.iter().map(|p| f(p).value).collect();
        let e: Vec<f64> = points.iter().map(|p| f(p).err).collect();
        weighted_line_fit(&x, &y, &e)
    };
    let nu_tilde = fit_of(|p| p.nu_tilde)?;
    let nu_tilde_prime = fit_of(|p| p.nu_tilde_prime)?;
    let cov_intercepts = points
        .iter()
        .zip(&nu_tilde.intercept_coefficients)
        .zip(&nu_tilde_prime.intercept_coefficients)
        .map(|((p, u), v)| u * v * p.cov.unwrap_or(0.0))
        .sum();
    let points_with_covariance = points.iter().filter(|p| p.cov.is_some()).count();
    let c_inf = ratio(nu_tilde_prime.intercept, nu_tilde.intercept, cov_intercepts);
    Ok(Extrapolation { nu_tilde, nu_tilde_prime, cov_intercepts, points_with_covariance, c_inf })
}
