//! What every view of the k-spectrum shares (docs/physics.md 5b): the
//! default cutoff of the k -> 0 fit and the curve of a fitted form, so that
//! `granflux klimit`, `granflux results`, the figure and the dashboard draw
//! and print the same limit from the same points.

#[cfg(test)]
use crate::klimit::KModel;
use crate::klimit::{KLimit, ModelFit};

pub use crate::klimit::DEFAULT_K2_MAX;

/// The value of a fitted form at k~^2 (its intercept at k~^2 = 0); a form
/// joint in (N, k) is drawn in a box far from the instability (N / N_c -> 0),
/// so points of boxes near it may lie above the curve.
pub fn fitted_value(fit: &ModelFit, k2: f64) -> f64 {
    fit.value_at(k2, 0.0)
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
        type Truth = fn(f64) -> f64;
        let forms: [(KModel, Truth); 3] = [
            (KModel::Linear, |k| 1.1 + 0.05 * k),
            (KModel::Quadratic, |k| 1.1 + 0.05 * k - 0.004 * k * k),
            (KModel::Bounded, |k| 1.1 + 0.08 * k / (1.0 + 0.3 * k)),
        ];
        for (model, f) in forms {
            let pts: Vec<KPoint> =
                k2.iter().map(|&k| KPoint { k2: k, value: f(k), err: 0.001, box_ratio: 0.0 }).collect();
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
