//! What every view of the k-spectrum shares (docs/physics.md 5b): the
//! default cutoff of the k -> 0 fit and the curve of a fitted form, so that
//! `granflux klimit`, `granflux results`, the figure and the dashboard draw
//! and print the same limit from the same points.

use crate::klimit::{KLimit, KModel, ModelFit};

/// Default cutoff in k~^2 of the k -> 0 fit: points above it are shown but
/// not fitted. At n sigma^2 = 0.01 it keeps shells 1-2 of N = 1000 and
/// shells 1-8 of N = 3000 (k~^2 = 4 pi^2 shell / (N n sigma^2)), where
/// the three forms of [`crate::klimit`] still describe c and nu~.
pub const DEFAULT_K2_MAX: f64 = 12.0;

/// The value of a fitted form at k~^2 (its intercept at k~^2 = 0).
pub fn fitted_value(fit: &ModelFit, k2: f64) -> f64 {
    let (a, p) = (fit.intercept.value, &fit.params);
    let at = |i: usize| p.get(i).copied().unwrap_or(0.0);
    match fit.model {
        KModel::Linear => a + at(0) * k2,
        KModel::Quadratic => a + at(0) * k2 + at(1) * k2 * k2,
        KModel::Bounded => a + at(0) * k2 / (1.0 + at(1) * k2),
    }
}

/// The form the limit chose.
pub fn chosen_fit(limit: &KLimit) -> Option<&ModelFit> {
    limit.fits.iter().find(|f| f.model == limit.chosen)
}

/// The chosen form sampled at `samples + 1` points from k~^2 = 0 to `end`
/// (the largest k~^2 fitted, so that the curve does not run past the data).
pub fn chosen_curve(limit: &KLimit, end: f64, samples: usize) -> Vec<(f64, f64)> {
    let Some(fit) = chosen_fit(limit) else { return Vec::new() };
    let samples = samples.max(1);
    (0..=samples)
        .map(|i| {
            let k2 = end * i as f64 / samples as f64;
            (k2, fitted_value(fit, k2))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::klimit::{KPoint, k_limit};

    /// Exact data of each form: the form's fit passes through every point
    /// (so `fitted_value` is the function `klimit` fitted), starts at its
    /// intercept, and the chosen curve ends where asked.
    #[test]
    fn a_fitted_form_passes_through_its_own_exact_data() {
        let k2 = [0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0];
        let forms: [(KModel, fn(f64) -> f64); 3] = [
            (KModel::Linear, |k| 1.1 + 0.05 * k),
            (KModel::Quadratic, |k| 1.1 + 0.05 * k - 0.004 * k * k),
            (KModel::Bounded, |k| 1.1 + 0.08 * k / (1.0 + 0.3 * k)),
        ];
        for (model, f) in forms {
            let pts: Vec<KPoint> = k2.iter().map(|&k| KPoint { k2: k, value: f(k), err: 0.001 }).collect();
            let limit = k_limit(&pts, 10.0).unwrap();
            let fit = limit.fits.iter().find(|m| m.model == model).unwrap();
            for p in &pts {
                assert!((fitted_value(fit, p.k2) - p.value).abs() < 1e-6, "{model:?} at {}: {fit:?}", p.k2);
            }
            assert_eq!(fitted_value(fit, 0.0), fit.intercept.value);
            let curve = chosen_curve(&limit, 6.0, 30);
            assert_eq!(curve.len(), 31);
            assert_eq!(curve[0], (0.0, limit.value));
            assert_eq!(curve[30].0, 6.0);
        }
    }
}
