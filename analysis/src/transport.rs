//! nu~, c and nu~' = c nu~ from tau0 and C(0), (2.10) and (2.11).
//!
//! Units: tau0 in t* = lambda0 / v_th and omega0 in 1 / t*, so the factor
//! lambda0 / v_th of (2.10) is 1 and nu~ = (1 / tau0 + omega0) / k~^2, with
//! k~ = k_m lambda0 = 2 pi / sqrt(N n sigma^2) (`theory::k_tilde`).

use crate::AnalysisError;
use crate::theory;

/// The physical parameters of one point that the formulas need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointParams {
    /// Number of real particles N.
    pub n_particles: usize,
    /// Area density n sigma^2.
    pub density: f64,
    /// Anti-drag rate omega0 of the run, in 1 / t*.
    pub omega0: f64,
    /// The wavevector shell m^2 + n^2 analysed (1: the paper's mode),
    /// docs/physics.md 5b: k~^2 is `shell` times the first shell's.
    pub shell: u32,
}

impl PointParams {
    /// Checked parameters: N >= 2, density > 0, omega0 >= 0, all finite.
    pub fn new(n_particles: usize, density: f64, omega0: f64) -> Result<Self, AnalysisError> {
        if n_particles < 2 {
            return Err(AnalysisError::invalid("n", n_particles, "must be at least 2"));
        }
        if !(density.is_finite() && density > 0.0) {
            return Err(AnalysisError::invalid("density", density, "must be a finite number > 0"));
        }
        if !(omega0.is_finite() && omega0 >= 0.0) {
            return Err(AnalysisError::invalid("omega0", omega0, "must be a finite number >= 0 (1/t*)"));
        }
        Ok(PointParams { n_particles, density, omega0, shell: 1 })
    }

    /// The same point at shell `shell` (>= 1).
    pub fn at_shell(self, shell: u32) -> Result<Self, AnalysisError> {
        if shell == 0 {
            return Err(AnalysisError::invalid("shell", shell, "must be at least 1 (m^2 + n^2 of a wavevector)"));
        }
        Ok(PointParams { shell, ..self })
    }

    /// k~ = |k| lambda0 for this N, density and shell: sqrt(shell) times
    /// the first shell's k_m lambda0.
    pub fn k_tilde(&self) -> f64 {
        theory::k_tilde(self.n_particles as f64, self.density) * f64::from(self.shell).sqrt()
    }

    /// N / shell: the size whose first shell has this k at the same density.
    pub fn n_equivalent(&self) -> f64 {
        self.n_particles as f64 / f64::from(self.shell)
    }
}

/// Transport numbers of one fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transport {
    /// nu~ = (1 / tau0 + omega0) / k~^2, (2.10).
    pub nu_tilde: f64,
    /// c = 2 C0 / (N (tau0 omega0 + 1)) with the fitted C0, (2.11).
    pub c: f64,
    /// The same with the raw C(0) (lag 0).
    pub c_raw: f64,
    /// nu~' = c nu~ (fitted C0).
    pub nu_tilde_prime: f64,
    /// nu~' with c from the raw C(0).
    pub nu_tilde_prime_raw: f64,
}

/// Evaluates (2.10) and (2.11).
///
/// ```
/// use granflux_analysis::transport::{PointParams, transport};
/// // Elastic, N = 1000, n = 0.01: k~^2 = 4 pi^2 / 10; C(0) = N / 2 gives c = 1.
/// let p = PointParams::new(1000, 0.01, 0.0).unwrap();
/// let t = transport(1.25, 500.0, 500.0, &p);
/// assert!((t.c - 1.0).abs() < 1e-12);
/// assert!((t.nu_tilde - 0.8 * 10.0 / (4.0 * std::f64::consts::PI.powi(2))).abs() < 1e-12);
/// ```
pub fn transport(tau0: f64, c0_fit: f64, c0_raw: f64, params: &PointParams) -> Transport {
    let k2 = params.k_tilde().powi(2);
    let nu_tilde = (1.0 / tau0 + params.omega0) / k2;
    let enhancement = params.n_particles as f64 * (tau0 * params.omega0 + 1.0) / 2.0;
    let c = c0_fit / enhancement;
    let c_raw = c0_raw / enhancement;
    Transport { nu_tilde, c, c_raw, nu_tilde_prime: c * nu_tilde, nu_tilde_prime_raw: c_raw * nu_tilde }
}
