//! How a sweep's points are analysed: the settings a sweep file gives
//! (`modes`, `estimator`, `fit_window` or `fit_lags`, `k2_max`), validated,
//! and their stored form.

use granflux_analysis::fit::FitWindow;
use granflux_analysis::pipeline::{Estimator, Modes};
use serde::{Deserialize, Serialize};

use super::{MAX_K2, bad};
use crate::CoordinatorError;

/// How a sweep's points are analysed (issue 14). Not part of any job's
/// identity: changing it re-analyses stored runs, never re-simulates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalysisSettings {
    /// Modes pooled.
    pub modes: Modes,
    /// Route to c_inf (all routes are computed and stored).
    pub estimator: Estimator,
    /// Fit window.
    pub window: FitWindow,
    /// The cutoff in k~^2 of the k -> 0 limit (`analysis::klimit`).
    pub k2_max: f64,
}

impl Default for AnalysisSettings {
    /// Both modes, the weighted estimator (raw C(0), weighted-fit tau0),
    /// window 0.8:0.2, k~^2 <= 12 in the k -> 0 limit.
    fn default() -> Self {
        AnalysisSettings {
            modes: Modes::default(),
            estimator: Estimator::default(),
            window: FitWindow::default(),
            k2_max: granflux_analysis::klimit::DEFAULT_K2_MAX,
        }
    }
}

impl AnalysisSettings {
    /// What points stored before the settings existed were analysed with:
    /// the x mode only, the fitted C(0), window 0.8:0.2.
    pub fn legacy() -> Self {
        AnalysisSettings { modes: Modes::X, estimator: Estimator::Paper, ..AnalysisSettings::default() }
    }

    /// JSON as stored with a point: `{"modes", "estimator", "fit_window"}`
    /// or `"fit_lags"` (the sweep file's spelling).
    pub fn to_json(self) -> String {
        let (fit_window, fit_lags) = match self.window {
            FitWindow::Fractions { upper, lower } => (Some(format!("{upper}:{lower}")), None),
            FitWindow::Lags { start, end } => (None, Some(format!("{start}:{end}"))),
        };
        let record = SettingsRecord {
            modes: Some(self.modes.name().to_string()),
            estimator: Some(self.estimator.name().to_string()),
            fit_window,
            fit_lags,
            k2_max: Some(self.k2_max).filter(|k| *k != granflux_analysis::klimit::DEFAULT_K2_MAX),
        };
        serde_json::to_string(&record).expect("settings serialise")
    }

    /// Inverse of [`AnalysisSettings::to_json`]; `source` names the origin in errors.
    pub fn from_json(text: &str, source: &str) -> Result<Self, CoordinatorError> {
        let r: SettingsRecord =
            serde_json::from_str(text).map_err(|e| CoordinatorError::Storage(format!("{source}: {e}")))?;
        settings(source, r.modes, r.estimator, (r.fit_window, r.fit_lags), r.k2_max)
    }
}

/// [`AnalysisSettings`] as stored: the sweep file's keys, as text.
#[derive(Serialize, Deserialize)]
pub(super) struct SettingsRecord {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    modes: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    estimator: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fit_window: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fit_lags: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    k2_max: Option<f64>,
}

fn pair(text: &str) -> Option<(f64, f64)> {
    let (a, b) = text.split_once(':')?;
    Some((a.trim().parse().ok()?, b.trim().parse().ok()?))
}

/// Validated settings from the sweep file's (or the store's) strings.
pub(super) fn settings(
    source: &str,
    modes: Option<String>,
    estimator: Option<String>,
    (fit_window, fit_lags): (Option<String>, Option<String>),
    k2_max: Option<f64>,
) -> Result<AnalysisSettings, CoordinatorError> {
    let mut out = AnalysisSettings::default();
    if let Some(m) = modes {
        out.modes = Modes::parse(&m)
            .ok_or_else(|| bad(source, "modes", format!("{m:?}"), &format!("must be {}", Modes::NAMES)))?;
    }
    if let Some(e) = estimator {
        out.estimator = Estimator::parse(&e)
            .ok_or_else(|| bad(source, "estimator", format!("{e:?}"), &format!("must be {}", Estimator::NAMES)))?;
    }
    match (fit_window, fit_lags) {
        (Some(_), Some(_)) => {
            return Err(bad(source, "fit_lags", "(given with fit_window)", "give fit_window or fit_lags, not both"));
        }
        (Some(w), None) => {
            let allowed = "must be \"UPPER:LOWER\" fractions of C(0) with 0 < LOWER < UPPER <= 1 (e.g. \"0.8:0.2\")";
            let (u, l) = pair(&w).ok_or_else(|| bad(source, "fit_window", format!("{w:?}"), allowed))?;
            out.window =
                FitWindow::fractions(u, l).map_err(|_| bad(source, "fit_window", format!("{w:?}"), allowed))?;
        }
        (None, Some(w)) => {
            let allowed = "must be \"START:END\" lags in t* with 0 <= START < END (e.g. \"1.0:5.0\")";
            let (a, b) = pair(&w).ok_or_else(|| bad(source, "fit_lags", format!("{w:?}"), allowed))?;
            out.window = FitWindow::lags(a, b).map_err(|_| bad(source, "fit_lags", format!("{w:?}"), allowed))?;
        }
        (None, None) => {}
    }
    if let Some(k) = k2_max {
        if !(k.is_finite() && k > 0.0 && k <= MAX_K2) {
            return Err(bad(
                source,
                "k2_max",
                k,
                &format!("must be a number > 0 and at most {MAX_K2} (units of k~^2 = (|k| lambda0)^2)"),
            ));
        }
        out.k2_max = k;
    }
    Ok(out)
}
