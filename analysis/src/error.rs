//! The one error type of the analysis crate.

use thiserror::Error;

/// Why an analysis step could not produce a number. Messages are lowercase,
/// name the quantity concerned, and say what was expected and what was found.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum AnalysisError {
    /// A parameter is outside its allowed range (e.g. a fit-window fraction
    /// not in (0, 1], a non-positive sample interval).
    #[error("{name} {value}: {allowed}")]
    InvalidParameter {
        /// Name of the parameter, as the user would write it.
        name: &'static str,
        /// The offending value, formatted.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// A series is shorter than the analysis needs.
    #[error("{what} has {found} samples; at least {needed} are needed")]
    TooShort {
        /// Which series.
        what: String,
        /// Samples present.
        found: usize,
        /// Samples required.
        needed: usize,
    },
    /// Two slices that must have the same length do not.
    #[error("{what}: length {found}, expected {expected}")]
    LengthMismatch {
        /// Which slice.
        what: &'static str,
        /// Length expected (that of the first slice).
        expected: usize,
        /// Length found.
        found: usize,
    },
    /// A value that must be finite is NaN or infinite.
    #[error("{what} is not finite")]
    NonFinite {
        /// Which value.
        what: String,
    },
    /// C(0) <= 0: the series is identically zero or the estimate is broken;
    /// no logarithm and no normalisation are possible.
    #[error("C(0) = {c0}: the autocorrelation at lag 0 must be > 0")]
    NonPositiveC0 {
        /// The lag-0 value found.
        c0: f64,
    },
    /// The fit window holds too few lags for a straight line with at least
    /// one degree of freedom.
    #[error("fit window {window} holds {found} lags (at least {needed} needed): {hint}")]
    WindowTooShort {
        /// The window as the user wrote it.
        window: String,
        /// Lags in the window.
        found: usize,
        /// Lags needed.
        needed: usize,
        /// What to do about it.
        hint: String,
    },
    /// A lag inside an explicit fit window has C <= 0, so ln C is undefined.
    #[error("fit window {window}: C at lag {lag_tau} t* is {value} (must be > 0 to take its logarithm)")]
    NonPositiveInWindow {
        /// The window as the user wrote it.
        window: String,
        /// Lag concerned, in t*.
        lag_tau: f64,
        /// C at that lag.
        value: f64,
    },
    /// The fitted slope of ln C is not negative: no decay time exists (an
    /// unstable mode, or far too little data).
    #[error("ln C does not decay over the fit window (slope {slope} per t*); no tau0 can be fitted")]
    NotDecaying {
        /// Fitted slope of ln C, per t*.
        slope: f64,
    },
    /// A jackknife needs at least two groups (runs or blocks).
    #[error("{what}: {found} groups, at least 2 needed for a jackknife")]
    TooFewGroups {
        /// Which estimate.
        what: &'static str,
        /// Groups available.
        found: usize,
    },
    /// A delete-one estimate of the jackknife failed; names the group.
    #[error("jackknife without {group}: {source}")]
    Jackknife {
        /// The group left out ("run 3", "block 7").
        group: String,
        /// The failure of the reduced estimate.
        source: Box<AnalysisError>,
    },
    /// An N -> infinity fit needs points at two or more distinct N.
    #[error("extrapolation needs at least 2 distinct N, found {found}")]
    TooFewSizes {
        /// Distinct N present.
        found: usize,
    },
}

/// A lag in t* for messages, without the binary noise of `k * dt`.
pub(crate) fn lag_text(samples: usize, sample_interval: f64) -> String {
    let t = samples as f64 * sample_interval;
    format!("{}", (t * 1e9).round() / 1e9)
}

impl AnalysisError {
    pub(crate) fn invalid(name: &'static str, value: impl std::fmt::Display, allowed: impl Into<String>) -> Self {
        AnalysisError::InvalidParameter { name, value: value.to_string(), allowed: allowed.into() }
    }
}
