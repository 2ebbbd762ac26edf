//! Dilute-gas kinetic theory of inelastic hard disks (d = 2, first Sonine
//! approximation), docs/physics.md sections 2 and 6.
//!
//! Units: rates in v_th / lambda0 (= 1 / t*), lengths in lambda0, so that
//! every number here is dimensionless and directly comparable with the
//! engines' output.

use std::f64::consts::PI;

/// Fourth cumulant a2(alpha) of the HCS velocity distribution, (2.13).
pub fn a2(alpha: f64) -> f64 {
    16.0 * (1.0 - alpha) * (1.0 - 2.0 * alpha * alpha)
        / (57.0 - 25.0 * alpha + 30.0 * alpha * alpha - 30.0 * alpha.powi(3))
}

/// Homogeneous cooling rate zeta_H(0) in units of v_th / lambda0, (2.12).
pub fn zeta_h(alpha: f64) -> f64 {
    (1.0 - alpha * alpha) * (PI / 2.0).sqrt() * (1.0 + 3.0 * a2(alpha) / 16.0)
}

/// Anti-drag rate of the stationary representation, omega0 = zeta_H(0) / 2,
/// in units of v_th / lambda0.
pub fn omega0(alpha: f64) -> f64 {
    0.5 * zeta_h(alpha)
}

/// Reduced cooling rate zeta* = (1 - alpha^2)(1 + 3 a2 / 16) / 2.
pub fn zeta_star(alpha: f64) -> f64 {
    0.5 * (1.0 - alpha * alpha) * (1.0 + 3.0 * a2(alpha) / 16.0)
}

/// Which first-Sonine expression for the shear-viscosity collision integral.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sonine {
    /// nu_eta* = (7 - 3 alpha)(1 + alpha)(1 - a2 / 32) / 8.
    Standard,
    /// Garzo-Santos-Montanero: (1 + 7 a2 / 16) in place of (1 - a2 / 32).
    Modified,
}

/// Reduced collision frequency of the shear viscosity, nu_eta*.
pub fn nu_eta_star(alpha: f64, sonine: Sonine) -> f64 {
    let correction = match sonine {
        Sonine::Standard => 1.0 - a2(alpha) / 32.0,
        Sonine::Modified => 1.0 + 7.0 * a2(alpha) / 16.0,
    };
    (7.0 - 3.0 * alpha) * (1.0 + alpha) * correction / 8.0
}

/// Reduced shear viscosity eta* = 1 / (nu_eta* - zeta* / 2).
pub fn eta_star(alpha: f64, sonine: Sonine) -> f64 {
    1.0 / (nu_eta_star(alpha, sonine) - 0.5 * zeta_star(alpha))
}

/// Kinematic viscosity in the paper's units, nu~ = eta* / (2 sqrt(2 pi)).
pub fn nu_tilde(alpha: f64, sonine: Sonine) -> f64 {
    eta_star(alpha, sonine) / (2.0 * (2.0 * PI).sqrt())
}

/// FDR coefficient c of the transverse velocity mode in the white-noise
/// approximation: c = (1 + a2) (nu_eta* - zeta*/2) / (nu_eta* - zeta*)
/// (standard first Sonine; 1 at alpha = 1, growing as alpha falls).
///
/// Derived here, not transcribed: the source of docs/physics.md section 6 (Brey,
/// Maynar, Garcia de Soria, PRE 79 051305, 2009) was not available in text,
/// so this follows its construction with first-Sonine moments. In the
/// scaled representation the noise of the transverse velocity is i k times
/// the non-hydrodynamic part of the shear stress P_xy. Its correlation
/// decays as exp(-(nu_eta* - zeta*) |s|): the collision integral damps P_xy
/// at nu_eta*, and rescaling the velocities by the cooling thermal speed
/// adds +zeta* to the rate of any second-degree moment. Its amplitude is
/// <c_x^2 c_y^2> = (1 + a2) times the Maxwellian value (the HCS fourth
/// cumulant). A white noise with the same time integral then has the
/// strength of a Landau-Lifshitz noise with the viscosity
/// (1 + a2) / (nu_eta* - zeta*) in place of eta* = 1 / (nu_eta* - zeta*/2);
/// c is their ratio. Rates in the common collision-frequency unit cancel.
pub fn c_white_noise(alpha: f64) -> f64 {
    let (nu, zeta) = (nu_eta_star(alpha, Sonine::Standard), zeta_star(alpha));
    (1.0 + a2(alpha)) * (nu - 0.5 * zeta) / (nu - zeta)
}

/// FDR coefficient c of the transverse velocity mode with the coloured
/// noise of [`c_white_noise`], at Navier-Stokes order (k -> 0):
/// c = (1 + a2) (nu_eta* - zeta*/2) / (nu_eta* - 3 zeta*/2).
///
/// For dw/ds = -lambda w + R with <R(s) R(0)> ~ exp(-gamma |s|), the
/// stationary variance is that of a white noise of equal integral times
/// gamma / (gamma + lambda). Here gamma = nu_eta* - zeta* and lambda =
/// eta* k^2 - zeta*/2, the scaled decay rate of the mode (1/tau0 of the
/// stationary representation). To the order of the hydrodynamic equations
/// (terms k^2 in the ratio are Burnett order, and keeping them would break
/// c = 1 at alpha = 1) lambda -> -zeta*/2, so c = c_white gamma /
/// (gamma - zeta*/2). This is the value the N -> infinity extrapolation of
/// the paper's procedure aims at, so it is what Fig. 6's c_inf is compared
/// with. A formal limit: at fixed density the mode is unstable for N > N_c.
pub fn c_coloured_noise(alpha: f64) -> f64 {
    let (nu, zeta) = (nu_eta_star(alpha, Sonine::Standard), zeta_star(alpha));
    (1.0 + a2(alpha)) * (nu - 0.5 * zeta) / (nu - 1.5 * zeta)
}

/// Smallest wave number in units of 1 / lambda0: k~ = k_m lambda0
/// = 2 pi / sqrt(N n sigma^2), with L = sqrt(N / n).
pub fn k_tilde(n_particles: f64, density: f64) -> f64 {
    2.0 * PI / (n_particles * density).sqrt()
}

/// Critical N for shear stability at fixed density: the transverse mode
/// decays at rate nu~ k~^2 - omega0 (units of 1 / t*), which is positive for
/// N < N_c = 4 pi^2 nu~ / (n sigma^2 omega0). Infinite for elastic disks.
pub fn n_critical(alpha: f64, density: f64, nu: f64) -> f64 {
    let w = omega0(alpha);
    if w <= 0.0 { f64::INFINITY } else { 4.0 * PI * PI * nu / (density * w) }
}

/// (k~_c)^2, the squared wave number below which the transverse mode
/// grows: nu~ k~^2 = omega0 (units of 1 / t*), the k~ of a box of
/// [`n_critical`] disks (at any density). Zero for elastic disks.
pub fn k_tilde_sq_critical(alpha: f64, nu: f64) -> f64 {
    omega0(alpha) / nu
}

/// Every theory number for one (alpha, N, density), as `granflux theory`
/// prints it. The stability criterion uses the standard-Sonine viscosity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Theory {
    /// Restitution coefficient.
    pub alpha: f64,
    /// Number of particles.
    pub n_particles: usize,
    /// Area density n sigma^2.
    pub density: f64,
    /// a2(alpha).
    pub a2: f64,
    /// zeta_H(0), units of v_th / lambda0.
    pub zeta_h: f64,
    /// omega0 = zeta_H(0) / 2, units of v_th / lambda0.
    pub omega0: f64,
    /// eta*, standard first Sonine.
    pub eta_star: f64,
    /// eta*, modified first Sonine.
    pub eta_star_modified: f64,
    /// nu~ from eta*.
    pub nu_tilde_theory: f64,
    /// nu~ from the modified eta*.
    pub nu_tilde_theory_modified: f64,
    /// k~ = k_m lambda0 for this N.
    pub k_tilde: f64,
    /// Critical N for shear stability (infinite for alpha = 1).
    pub n_critical: f64,
    /// Predicted decay rate of the transverse mode, nu~ k~^2 - omega0 (1/t*).
    pub decay_rate: f64,
    /// True when the transverse mode decays (N < N_c).
    pub stable: bool,
    /// c from the coloured-noise theory at Navier-Stokes order ([`c_coloured_noise`]).
    pub c_theory: f64,
    /// c in the white-noise approximation ([`c_white_noise`]).
    pub c_theory_white: f64,
}

impl Theory {
    /// Evaluates the theory at (alpha, N, density).
    pub fn new(alpha: f64, n_particles: usize, density: f64) -> Self {
        let nu = nu_tilde(alpha, Sonine::Standard);
        let k = k_tilde(n_particles as f64, density);
        let w = omega0(alpha);
        let decay_rate = nu * k * k - w;
        Theory {
            alpha,
            n_particles,
            density,
            a2: a2(alpha),
            zeta_h: zeta_h(alpha),
            omega0: w,
            eta_star: eta_star(alpha, Sonine::Standard),
            eta_star_modified: eta_star(alpha, Sonine::Modified),
            nu_tilde_theory: nu,
            nu_tilde_theory_modified: nu_tilde(alpha, Sonine::Modified),
            k_tilde: k,
            n_critical: n_critical(alpha, density, nu),
            decay_rate,
            stable: decay_rate > 0.0,
            c_theory: c_coloured_noise(alpha),
            c_theory_white: c_white_noise(alpha),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// omega0 check values of docs/physics.md section 2 (given to 5 decimals).
    #[test]
    fn omega0_matches_reference_table() {
        for (alpha, expected) in [(0.8, 0.22467), (0.85, 0.17300), (0.9, 0.11847), (0.95, 0.06089), (1.0, 0.0)] {
            assert!((omega0(alpha) - expected).abs() < 6e-6, "alpha {alpha}: {} vs {expected}", omega0(alpha));
        }
    }

    /// Hand computation at alpha = 0.8:
    /// a2 = 16 * 0.2 * (1 - 1.28) / (57 - 20 + 19.2 - 15.36) = -0.896 / 40.84.
    /// zeta* = 0.36 (1 + 3 a2 / 16) / 2; nu_eta* = 4.6 * 1.8 (1 - a2 / 32) / 8.
    #[test]
    fn alpha_08_by_hand() {
        let a2_hand = -0.896 / 40.84;
        assert!((a2(0.8) - a2_hand).abs() < 1e-15);
        let zeta_star_hand = 0.36 * (1.0 + 3.0 * a2_hand / 16.0) / 2.0;
        let nu_hand = 4.6 * 1.8 * (1.0 - a2_hand / 32.0) / 8.0;
        let eta_hand = 1.0 / (nu_hand - zeta_star_hand / 2.0);
        assert!((eta_star(0.8, Sonine::Standard) - eta_hand).abs() < 1e-14);
        assert!((eta_hand - 1.05699).abs() < 1e-4);
        let nu_mod_hand = 4.6 * 1.8 * (1.0 + 7.0 * a2_hand / 16.0) / 8.0;
        assert!((eta_star(0.8, Sonine::Modified) - 1.0 / (nu_mod_hand - zeta_star_hand / 2.0)).abs() < 1e-14);
    }

    /// Elastic disks: a2 = 0, eta* = 1 (nu_eta* = 4 * 2 / 8), nu~ = 1/(2 sqrt(2 pi)).
    #[test]
    fn elastic_limit() {
        assert_eq!(a2(1.0), 0.0);
        assert_eq!(eta_star(1.0, Sonine::Standard), 1.0);
        assert_eq!(eta_star(1.0, Sonine::Modified), 1.0);
        assert!((nu_tilde(1.0, Sonine::Standard) - 0.19947).abs() < 1e-5);
        let t = Theory::new(1.0, 1_000_000, 0.01);
        assert!(t.stable && t.n_critical.is_infinite());
    }

    /// c at alpha = 0.8 from the numbers of `alpha_08_by_hand`:
    /// nu - zeta/2 = 1/eta* = 0.946080, nu - zeta = 0.856450,
    /// nu - 3 zeta/2 = 0.766820, 1 + a2 = 0.978061; so c_white =
    /// 0.978061 * 0.946080 / 0.856450 = 1.080417 and c = 1.080417 * 0.856450
    /// / 0.766820 = 1.206702 (python, independently of this code). Elastic: 1
    /// exactly (a2 = zeta* = 0). Both grow as alpha falls (docs/physics.md 6).
    #[test]
    fn c_theory_values() {
        assert!((c_white_noise(0.8) - 1.080417).abs() < 2e-6, "{}", c_white_noise(0.8));
        assert!((c_coloured_noise(0.8) - 1.206702).abs() < 2e-6, "{}", c_coloured_noise(0.8));
        assert_eq!(c_white_noise(1.0), 1.0);
        assert_eq!(c_coloured_noise(1.0), 1.0);
        let mut last = (1.0, 1.0);
        for alpha in [0.95, 0.9, 0.85, 0.8, 0.7, 0.6, 0.5] {
            let now = (c_white_noise(alpha), c_coloured_noise(alpha));
            assert!(now.0 > last.0 && now.1 > last.1 && now.1 > now.0, "alpha {alpha}: {now:?} after {last:?}");
            last = now;
        }
    }

    /// k~ = 2 pi / sqrt(N n): N = 1000 at n = 0.01 gives 2 pi / sqrt(10).
    /// N_c at alpha = 0.8 is 4 pi^2 * 0.21084 / (0.01 * 0.22467) ~ 3705.
    #[test]
    fn wave_number_and_critical_size() {
        assert!((k_tilde(1000.0, 0.01) - 2.0 * PI / 10f64.sqrt()).abs() < 1e-14);
        let nc = n_critical(0.8, 0.01, nu_tilde(0.8, Sonine::Standard));
        assert!((nc - 3705.0).abs() < 5.0, "{nc}");
        assert!(Theory::new(0.8, 3000, 0.01).stable);
        assert!(!Theory::new(0.8, 4000, 0.01).stable);
        // k~_c is the k~ of the critical box, whatever the density.
        for (alpha, density) in [(0.8, 0.01), (0.9, 0.02)] {
            let nu = nu_tilde(alpha, Sonine::Standard);
            let k_c = k_tilde(n_critical(alpha, density, nu), density);
            assert!((k_tilde_sq_critical(alpha, nu) - k_c * k_c).abs() < 1e-12, "alpha {alpha}");
        }
        assert_eq!(k_tilde_sq_critical(1.0, nu_tilde(1.0, Sonine::Standard)), 0.0);
    }
}
