//! N -> infinity: weighted least squares of nu~ and nu~' against 1/N and
//! c_inf = nu~'_inf / nu~_inf (docs/physics.md section 5, the paper's Figs. 4-6).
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
    // Centred sums, with the centring done in two steps. With the raw sums,
    // s sxx - sx^2 cancels catastrophically when the 1/N values are close
    // (N = 5529 and 5690 missed an exact line's intercept by more than 1e-9
    // relative). Centring on the weighted mean alone is not enough when one
    // weight dominates: x_i - xbar of the heavy point is then below the
    // rounding of xbar, and the intercept coefficients u_i lost 7e-6 (sum u_i
    // = 1.0000069). So the deviations are taken from the heaviest point
    // first (d_i = x_i - x_ref, one rounding), then from their weighted mean,
    // which is small. Both cases were found by the line-fit property under
    // other seeds; its bound, 1e-9 relative, holds here with margin (worst
    // 1e-12 over 20,000 random cases with 1e-4 and O(1) errors mixed).
    let w: Vec<f64> = err.iter().map(|e| 1.0 / (e * e)).collect();
    let s: f64 = w.iter().sum();
    let heaviest = (0..w.len()).fold(0, |k, i| if w[i] > w[k] { i } else { k });
    let x_ref = x[heaviest];
    let dbar = w.iter().zip(x).map(|(w, x)| w * (x - x_ref)).sum::<f64>() / s;
    let dev: Vec<f64> = x.iter().map(|x| (x - x_ref) - dbar).collect();
    let xbar = x_ref + dbar;
    let ybar = w.iter().zip(y).map(|(w, y)| w * y).sum::<f64>() / s;
    let sxx: f64 = w.iter().zip(&dev).map(|(w, d)| w * d * d).sum();
    let sxy: f64 = w.iter().zip(&dev).zip(y).map(|((w, d), y)| w * d * (y - ybar)).sum();
    let slope = sxy / sxx;
    let intercept = ybar - slope * xbar;
    let chi2 = x.iter().zip(y).zip(&w).map(|((x, y), w)| w * (y - intercept - slope * x).powi(2)).sum();
    // intercept = sum_i u_i y_i with u_i = w_i / s - w_i xbar (x_i - xbar) / sxx.
    let intercept_coefficients = w.iter().zip(&dev).map(|(w, d)| w / s - w * xbar * d / sxx).collect();
    Ok(LineFit {
        intercept: Estimate { value: intercept, err: (1.0 / s + xbar * xbar / sxx).sqrt() },
        slope: Estimate { value: slope, err: (1.0 / sxx).sqrt() },
        cov_intercept_slope: -xbar / sxx,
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
