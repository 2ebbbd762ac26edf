//! Validated physical parameters shared by the engines.

use crate::EngineError;

/// Normal restitution coefficient alpha, in (0, 1].
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub struct Restitution(f64);

impl Restitution {
    /// Validates alpha in (0, 1].
    pub fn new(alpha: f64) -> Result<Self, EngineError> {
        if alpha.is_finite() && alpha > 0.0 && alpha <= 1.0 {
            Ok(Restitution(alpha))
        } else {
            Err(EngineError::invalid("alpha", alpha, "must be in (0, 1]"))
        }
    }
    /// The value of alpha.
    pub fn get(self) -> f64 {
        self.0
    }
}

/// Area density n sigma^2, in (0, 0.5].
///
/// 0.5 (packing fraction 0.39) is far above anything random sequential
/// placement followed by dilute-gas dynamics is meant for; the paper uses 0.01.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub struct Density(f64);

impl Density {
    /// Largest accepted density.
    pub const MAX: f64 = 0.5;
    /// Validates n sigma^2 in (0, 0.5].
    pub fn new(density: f64) -> Result<Self, EngineError> {
        if density.is_finite() && density > 0.0 && density <= Self::MAX {
            Ok(Density(density))
        } else {
            Err(EngineError::invalid("density", density, format!("must be in (0, {}]", Self::MAX)))
        }
    }
    /// The value n sigma^2.
    pub fn get(self) -> f64 {
        self.0
    }
}
