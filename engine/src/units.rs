//! Internal units, stated once.
//!
//! Inside the engines: disk diameter sigma = 1, mass m = 1, reference
//! temperature T0 = 1 (so a velocity component of a Maxwellian at T0 has unit
//! variance), and time in sigma / sqrt(T0 / m).
//!
//! Derived scales (docs/physics.md section 1): v_th = sqrt(2 T0 / m) = sqrt(2),
//! lambda0 = 1 / (n sigma), t* = lambda0 / v_th. Public times are in t*.

/// Thermal velocity v_th = sqrt(2 T0 / m) in internal units.
pub const V_TH: f64 = std::f64::consts::SQRT_2;

/// Conversion between t* units and internal units for one density.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Units {
    /// lambda0 = 1 / (n sigma), in sigma.
    pub lambda0: f64,
    /// t* = lambda0 / v_th, in internal time units.
    pub t_star: f64,
}

impl Units {
    /// Scales for area density `density` = n sigma^2.
    pub fn new(density: f64) -> Self {
        let lambda0 = 1.0 / density;
        Units { lambda0, t_star: lambda0 / V_TH }
    }
    /// Box side L = sqrt(N / n), in sigma.
    pub fn box_side(n_particles: usize, density: f64) -> f64 {
        (n_particles as f64 / density).sqrt()
    }
}
