use thiserror::Error;

/// Errors of engine construction and runs.
///
/// Messages name the parameter, the value found and what is allowed, so the
/// CLI can print them unchanged.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum EngineError {
    /// A parameter is outside its allowed range.
    #[error("{name} = {value}: {allowed}")]
    InvalidParameter {
        /// Parameter name as the user knows it (e.g. `alpha`).
        name: &'static str,
        /// The offending value, formatted.
        value: String,
        /// What would have been accepted.
        allowed: String,
    },
    /// Random placement of non-overlapping disks failed (box too dense).
    #[error(
        "density = {density}: could not place {n_particles} non-overlapping disks at random after {attempts} attempts; use a lower density"
    )]
    PlacementFailed {
        /// Number of disks requested.
        n_particles: usize,
        /// Area density n sigma^2.
        density: f64,
        /// Attempts made before giving up.
        attempts: u64,
    },
    /// The dynamics became numerically invalid (non-finite state).
    #[error("numerical failure at tau = {tau}: {what}")]
    Numerical {
        /// Time (units of t*) at which it was detected.
        tau: f64,
        /// What went wrong.
        what: String,
    },
    /// The MD event loop stopped making progress, or the gas left the
    /// homogeneous state: inelastic collapse or runaway clustering (see
    /// [`crate::md::COLLAPSE_RATE_FACTOR`] and
    /// [`crate::md::HOMOGENEOUS_TEMPERATURE_RANGE`] for the criteria). A
    /// property of the parameters: retrying the same run collapses again.
    #[error("numerical failure at tau = {tau}: {}: {what}", crate::md::COLLAPSE_PREFIX)]
    Collapse {
        /// Time (units of t*) at which it was detected.
        tau: f64,
        /// What the guard saw.
        what: String,
    },
}

impl EngineError {
    /// True for the MD collapse guard's error (inelastic collapse or runaway
    /// clustering): deterministic for the run's parameters and seed, so not
    /// worth retrying.
    pub fn is_collapse(&self) -> bool {
        matches!(self, EngineError::Collapse { .. })
    }

    /// Whether running the same job again may succeed: bad parameters, a
    /// failed placement and a collapse repeat with the same seed; a
    /// numerical failure (a non-finite state) may be a fault of the machine.
    pub fn retryable(&self) -> bool {
        matches!(self, EngineError::Numerical { .. })
    }

    pub(crate) fn invalid(name: &'static str, value: impl ToString, allowed: impl Into<String>) -> Self {
        EngineError::InvalidParameter { name, value: value.to_string(), allowed: allowed.into() }
    }
}
