//! Direct simulation Monte Carlo of inelastic hard disks in the stationary
//! representation of the HCS (docs/physics.md sections 2, 4, 4b), after section
//! 2.1 of Costantini and Puglisi.
//!
//! ```
//! use granflux_engine::dsmc::{CollisionScheme, DsmcConfig, DsmcEngine};
//! use granflux_engine::Engine;
//!
//! // N = 1000 real disks as f N = 10^4 fictive ones in 20 x 20 cells.
//! let cfg = DsmcConfig::new(1000, 0.01, 0.8, 0.22467, 7, 10.0, 20, 0.02, CollisionScheme::Ntc).unwrap();
//! assert!(cfg.warnings().is_empty());
//! let mut engine = DsmcEngine::new(&cfg).unwrap();
//! engine.advance_to(1.0).unwrap();
//! let stats = engine.stats();
//! assert_eq!(stats.steps, 50);
//! assert!((stats.collision_frequency_ratio() - 1.0).abs() < 0.1);
//! ```
//!
//! # The model
//!
//! N~ = f N fictive particles of mass m, each standing for 1/f of a real
//! disk, move in the periodic L x L box of the N real disks
//! (L = sqrt(N / n)), cut into m_c = M x M square cells of side
//! l_c = L / M. One time step of dt is, as in docs/physics.md section 4:
//! exact streaming with the anti-drag (r += v (e^{omega0 dt} - 1) / omega0,
//! v *= e^{omega0 dt}), periodic wrap, a counting sort into cells, then
//! collisions inside each cell between fictive particles chosen at random,
//! whatever their distance.
//!
//! # Decisions where docs/physics.md leaves room
//!
//! **Where a step boundary sits.** The dynamics alternates streaming and
//! instantaneous collision phases; docs/physics.md fixes the alternation but not
//! the instant at which the state is reported. This engine puts the
//! collision phases at the half-integer times (k + 1/2) dt and reports
//! (samples, [`DsmcEngine::positions_now`]) the gas in mid-flight at the
//! integer times k dt: the first step streams dt/2 and the state at a
//! report is the last post-collision state streamed on by dt/2 (computed on
//! the fly; the stored particles are not moved). Every reported state is
//! one the piecewise trajectory really passes through.
//!
//! Why: the temperature is a saw-tooth, growing by e^{2 omega0 dt} during a
//! streaming phase and dropping in a collision phase. With the collision
//! count fixed from the temperature T_a at the start of the phase
//! (`paper`), each collision removes a fixed fraction of the *current*
//! energy, so a collision phase multiplies T by e^{-zeta(T_a) dt} and the
//! steady state has zeta(T_a) = 2 omega0, i.e. T_a = T0: T runs from T0
//! (before collisions) down to T0 e^{-2 omega0 dt} (after them), mean
//! T0 (1 - omega0 dt). With `ntc` the acceptances follow the current
//! speeds, the phase integrates dT = -2 omega0 T^{3/2} (T0 = 1), and T runs
//! from T0 (1 + omega0 dt) to T0 (1 - omega0 dt), mean T0 + O(dt^2).
//! Reporting after the collisions would add a bias of -omega0 dt to both
//! (-0.45 % at alpha = 0.8, dt = 0.02); reporting in mid-flight samples the
//! time average of the saw-tooth to O(dt^2). The remaining first-order
//! bias of `paper`, -omega0 dt, is the scheme's own and is measured in
//! `engine/tests/dsmc.rs` (dt halving).
//!
//! **The collision kernel.** docs/physics.md: pick a pair uniformly among the
//! cell's particles and a uniform angle for s, accept with probability
//! max(0, -s . v_ij) / g_max. Averaged over s the acceptance is
//! |v_ij| / (pi g_max), and the law of s given acceptance has density
//! max(0, -s . v_hat_ij) / 2 on the circle: the angle theta between -s and
//! v_ij has density cos(theta) / 2 on [-pi/2, pi/2], so b = sin(theta) is
//! uniform on [-1, 1] (the impact parameter). The engine draws exactly this
//! law in two stages: accept the pair with probability |v_ij| / g_max, then
//! draw b uniform and set s = -(v_hat cos(theta) + v_hat_perp b). Accepted
//! (pair, s) have the same distribution as with the literal rule, with
//! pi times fewer candidates and no trigonometry (unit tests in
//! `collide.rs` check both the kernel moments and the dissipated energy).
//! A "candidate" in [`DsmcStats`] is a pair tested in the first stage.
//!
//! **`paper`: how many collisions.** Read literally, as docs/physics.md asks:
//! n_k = N~_k / (f l_c^2), T_k = sum |v - v_mean,k|^2 / (2 N~_k) (the plain
//! variance of the cell's velocities, divided by N~_k, not N~_k - 1),
//! omega_k = sigma n_k sqrt(4 pi T_k / m), and N~_k omega_k dt / 2
//! collisions, the fractional part carried in the cell. Candidates are
//! drawn until that many were accepted; cells with fewer than two particles
//! are skipped (their remainder does not grow: T_k = 0 there), and a cell
//! that needs more than 10^4 + 100 x (collisions owed) candidates stops
//! and keeps the rest owed ([`DsmcStats::candidate_cap_hits`]).
//! Consequence, worked out here because it is the size of the paper's
//! Fig. 1 effect: the Boltzmann number of collisions in a cell is
//! sum over pairs 2 sigma |v_ij| dt / (f l_c^2), whose mean is
//! N~_k (N~_k - 1) sigma sqrt(pi T) dt / (f l_c^2), while this rule gives
//! N~_k^2 sigma sqrt(pi T_k) dt / (f l_c^2). For Maxwellian velocities
//! sum |v - v_mean|^2 / T is chi^2 with 2 (N~_k - 1) degrees of freedom, so
//! E sqrt(T_k) = sqrt(T / N~_k) Gamma(N~_k - 1/2) / Gamma(N~_k - 1), and with
//! Poisson cell occupancies of mean N~_c the scheme collides R(N~_c) times
//! too often: R = 1.112 at N~_c = 2.5 (N = 1000, f = 1, 20 x 20 cells),
//! 1.074 at 4.44 (15 x 15), 1.0147 at 25, 1.0015 at 250, about
//! 1 + 0.375 / N~_c for large N~_c. Since zeta is proportional to
//! sqrt(T), the steady T_g is about T0 / R^2 (0.81, 0.87, 0.971, 0.997):
//! the paper's "clearly wrong T_g" at f = 1, largely restored at f = 10.
//! (With the N~_k - 1 variance R would be worse: 1.30 at N~_c = 2.5.)
//! Velocity correlations between recent collision partners ("fake
//! recollisions") come on top; `engine/tests/dsmc.rs` measures the total. Measured
//! at N = 1000, alpha = 0.8, 20 x 20 cells, dt = 0.02 (200 t*): T_g / T0 =
//! 0.790 +- 0.003 at f = 1 and 0.964 +- 0.001 at f = 10, collision
//! frequency ratio 1.1155 and 1.0173 (predicted R e^{omega0 dt / 2}:
//! 1.1149 and 1.0170).
//!
//! **`ntc`.** Bird's no-time-counter scheme with the 2D cross-section
//! 2 sigma and 1/f real particles per fictive one:
//! N~_k (N~_k - 1) sigma g_max dt / (f l_c^2) candidates per cell and step
//! (fractional part carried), each accepted with probability
//! |v_ij| / g_max. Its mean number of collisions is the Boltzmann one
//! given the cell's actual velocities, so it fluctuates with them and has
//! no N~_k^2 bias; what it cannot remove is the correlation of recent
//! partners. Measured (same runs as above): T_g / T0 = 0.994 +- 0.004 at
//! f = 1 and 1.001 +- 0.001 at f = 10, collision frequency ratio 1.008 and
//! 1.002. So with `ntc` the fake recollisions at N~_c = 2.5 raise the
//! collision rate by under 1 % and leave T_g within 1 % of T0: the large
//! Fig. 1 effect of the paper is, in this reading, mostly the count rule.
//!
//! **The acceptance bound.** One g_max per cell, starting at
//! [`G_MAX_INITIAL`] (6 sqrt(T0 / m): a Maxwellian pair exceeds it with
//! probability e^{-9} = 1.2e-4), never lowered, raised to |v_ij| whenever a
//! candidate exceeds it; that candidate is then accepted with probability 1
//! instead of |v_ij| / g_max > 1, a bias confined to the (counted,
//! [`DsmcStats::acceptance_bound_raises`]) raising events, which become
//! rare once g_max has met the tail of the distribution (a few hundred
//! raises in 200 t* over 400 cells, against ~10^7 candidates). In `ntc`
//! the candidates still owed in that step are scaled by g_new / g_old so
//! that the raise does not lower the step's expected collision count; in
//! `paper` the count is fixed anyway.
//!
//! **Non-integer f N.** The engine simulates N~ = round(f N) fictive
//! particles and uses f_eff = N~ / N everywhere (densities, W_perp), so the
//! fictive gas stands for exactly N real disks at density n;
//! [`DsmcConfig::warnings`] says when f_eff differs from f.
//!
//! **Observables.** W_perp = f_eff^{-1/2} sum over fictive particles of
//! v_y e^{i k_m x} (and the y mode), velocities in v_th, so that
//! <|W_perp|^2> has the scale of an N-particle system (docs/physics.md section
//! 4; `engine/tests/dsmc.rs` checks <|W|^2> = N / 2 at equilibrium for f = 1 and
//! 10). T_g / T0 is the velocity variance of all fictive particles about
//! their mean (as in MD); momentum is |sum v| / N~ in m v_th. The phases
//! come from a table plus a short polynomial, accurate to ~5e-16 per term
//! (see `crate::phase`; relative error of a whole W below 1e-12 is tested,
//! observed ~1e-15), and cheaper than `f64::sin_cos` (BENCHMARKS.md, DSMC section).
//!
//! **Centre-of-mass drift (4b).** Collisions conserve momentum to rounding
//! and the anti-drag amplifies the rounding as e^{omega0 tau}. Every
//! streaming pass subtracts the mean velocity measured in the previous pass
//! (collisions in between change it only by rounding), so the drift is
//! reset every step at no extra pass over the particles.
//! [`DsmcConfig::remove_drift`] = false disables it (for the test that
//! shows the hazard).
//!
//! **Time.** Public times are in t* (units of [`crate::units`]); the
//! engine counts whole steps and computes tau = steps dt, never summing
//! dt. [`crate::Engine::advance_to`] stops at the last whole step not
//! after tau (with a tolerance of 1e-6 step for rounding in tau / dt). The
//! run driver samples at multiples of its sample interval, so the interval
//! must be a whole number of steps: [`DsmcConfig::steps_per_interval`]
//! checks it (the CLI should call it; an interval below dt would never
//! advance the engine).

mod collide;
mod engine;

mod stats;

use std::fmt;
use std::str::FromStr;

pub use engine::DsmcEngine;
pub(crate) use engine::DsmcState;
pub use stats::DsmcStats;

use crate::units::Units;
use crate::{Density, EngineError, Restitution, Shells};

/// Largest allowed expected number of collisions per particle per step
/// (at T = T0) without `force`.
pub const MAX_COLLISIONS_PER_STEP: f64 = 0.1;

/// Initial per-cell acceptance bound on |v_ij|, in sqrt(T0 / m).
pub const G_MAX_INITIAL: f64 = 6.0;

/// Tolerance, in steps, for a time or interval to count as a whole number
/// of steps.
pub const STEP_TOLERANCE: f64 = 1e-6;

/// How the number of collisions per cell and step is fixed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum CollisionScheme {
    /// The paper's rule: N~_k omega_k dt / 2 collisions from the local
    /// density and temperature estimate, fractional part carried per cell.
    #[default]
    Paper,
    /// Bird's no-time-counter scheme: candidates from the acceptance bound,
    /// accepted by relative speed, so the count fluctuates.
    Ntc,
}

impl CollisionScheme {
    /// The name used on the command line and in results.
    pub fn as_str(self) -> &'static str {
        match self {
            CollisionScheme::Paper => "paper",
            CollisionScheme::Ntc => "ntc",
        }
    }
}

impl fmt::Display for CollisionScheme {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for CollisionScheme {
    type Err = EngineError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "paper" => Ok(CollisionScheme::Paper),
            "ntc" => Ok(CollisionScheme::Ntc),
            _ => Err(EngineError::invalid("collisions", s, "must be `paper` or `ntc`")),
        }
    }
}

/// Parameters of a DSMC run.
#[derive(Debug, Clone, PartialEq)]
pub struct DsmcConfig {
    /// Number of real disks N (>= 2).
    pub n_particles: usize,
    /// Area density n sigma^2 of the real disks.
    pub density: Density,
    /// Restitution coefficient alpha.
    pub alpha: Restitution,
    /// Anti-drag rate omega0, in 1 / t*.
    pub omega0: f64,
    /// Seed of the initial state and of the collision draws.
    pub seed: u64,
    /// Fictive particles per real one (>= 1, may be non-integer).
    pub f: f64,
    /// Cells per side M (m_c = M^2).
    pub cells_per_side: usize,
    /// Time step, in t*.
    pub dt: f64,
    /// How collisions are counted.
    pub scheme: CollisionScheme,
    /// Accept a time step with more than [`MAX_COLLISIONS_PER_STEP`]
    /// expected collisions per particle (then only a warning).
    pub force: bool,
    /// Remove the centre-of-mass velocity every step (docs/physics.md 4b);
    /// true unless a test wants to see the drift.
    pub remove_drift: bool,
    /// The wavevector shells sampled (docs/physics.md 5b); shell 1 by default.
    pub shells: Shells,
}

impl DsmcConfig {
    /// Validated configuration (`force` = false, `remove_drift` = true).
    #[allow(clippy::too_many_arguments)] // one argument per run parameter
    pub fn new(
        n_particles: usize,
        density: f64,
        alpha: f64,
        omega0: f64,
        seed: u64,
        f: f64,
        cells_per_side: usize,
        dt: f64,
        scheme: CollisionScheme,
    ) -> Result<Self, EngineError> {
        let cfg = DsmcConfig {
            n_particles,
            density: Density::new(density)?,
            alpha: Restitution::new(alpha)?,
            omega0,
            seed,
            f,
            cells_per_side,
            dt,
            scheme,
            force: false,
            remove_drift: true,
            shells: Shells::ONE,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks the fields that the types do not. Errors name the CLI flag
    /// (without dashes), the value and the limit.
    pub fn validate(&self) -> Result<(), EngineError> {
        if self.n_particles < 2 {
            return Err(EngineError::invalid("n", self.n_particles, "must be at least 2"));
        }
        if !(self.f.is_finite() && self.f >= 1.0) {
            return Err(EngineError::invalid("f", self.f, "must be a finite number >= 1"));
        }
        let n_fictive = (self.f * self.n_particles as f64).round();
        let max_fictive = (u32::MAX / 2) as f64;
        if n_fictive > max_fictive {
            return Err(EngineError::invalid(
                "f",
                self.f,
                format!("f N = {n_fictive} fictive particles; at most {max_fictive} are supported"),
            ));
        }
        if !(self.omega0.is_finite() && self.omega0 >= 0.0) {
            return Err(EngineError::invalid("omega0", self.omega0, "must be a finite number >= 0"));
        }
        if self.cells_per_side < 1 {
            return Err(EngineError::invalid("cells", self.cells_per_side, "must be at least 1"));
        }
        let side = self.box_side();
        let cell_side = self.cell_side();
        if cell_side < 1.0 {
            return Err(EngineError::invalid(
                "cells",
                self.cells_per_side,
                format!(
                    "cell side L / M = {cell_side:.4} sigma is smaller than sigma; at most {} cells per side fit in L = {side:.4}",
                    side.floor() as u64
                ),
            ));
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(EngineError::invalid("dt", self.dt, "must be a finite number > 0 (units of t*)"));
        }
        if !self.force && self.collisions_per_particle_per_step() > MAX_COLLISIONS_PER_STEP {
            return Err(EngineError::invalid(
                "dt",
                self.dt,
                format!(
                    "expected collisions per particle per step sqrt(2 pi) dt = {:.4} exceeds {MAX_COLLISIONS_PER_STEP}; use dt <= {:.5} (or --force)",
                    self.collisions_per_particle_per_step(),
                    self.max_dt()
                ),
            ));
        }
        Ok(())
    }

    /// Conditions that are allowed but deserve a line on stderr.
    pub fn warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        let nc = self.fictive_per_cell();
        if nc < 1.0 {
            out.push(format!(
                "N~_c = f N / m_c = {nc:.3} fictive particles per cell on average (< 1): most cells cannot collide; raise f or lower cells"
            ));
        }
        let rate = self.collisions_per_particle_per_step();
        if rate > MAX_COLLISIONS_PER_STEP {
            out.push(format!(
                "dt = {}: expected collisions per particle per step sqrt(2 pi) dt = {rate:.4} exceeds {MAX_COLLISIONS_PER_STEP} (accepted by --force); expect a large time-step bias, dt <= {:.5} is the limit",
                self.dt,
                self.max_dt()
            ));
        }
        let f_eff = self.effective_f();
        if (f_eff - self.f).abs() > 1e-12 * self.f {
            out.push(format!(
                "f N = {} is not a whole number: simulating {} fictive particles, f_eff = {f_eff}",
                self.f * self.n_particles as f64,
                self.n_fictive()
            ));
        }
        out
    }

    /// Number of fictive particles round(f N).
    pub fn n_fictive(&self) -> usize {
        (self.f * self.n_particles as f64).round() as usize
    }

    /// f_eff = N~ / N, the weight used throughout.
    pub fn effective_f(&self) -> f64 {
        self.n_fictive() as f64 / self.n_particles as f64
    }

    /// Box side L = sqrt(N / n), in sigma.
    pub fn box_side(&self) -> f64 {
        Units::box_side(self.n_particles, self.density.get())
    }

    /// Cell side l_c = L / M, in sigma.
    pub fn cell_side(&self) -> f64 {
        self.box_side() / self.cells_per_side as f64
    }

    /// N~_c = f N / m_c, mean fictive particles per cell.
    pub fn fictive_per_cell(&self) -> f64 {
        self.n_fictive() as f64 / (self.cells_per_side * self.cells_per_side) as f64
    }

    /// N_c = N / m_c, mean real particles per cell.
    pub fn real_per_cell(&self) -> f64 {
        self.n_particles as f64 / (self.cells_per_side * self.cells_per_side) as f64
    }

    /// Expected collisions per particle per step at T = T0:
    /// sigma n sqrt(4 pi T0 / m) dt = sqrt(2 pi) dt with dt in t*.
    pub fn collisions_per_particle_per_step(&self) -> f64 {
        (2.0 * std::f64::consts::PI).sqrt() * self.dt
    }

    /// Largest dt (t*) allowed without `force`.
    pub fn max_dt(&self) -> f64 {
        MAX_COLLISIONS_PER_STEP / (2.0 * std::f64::consts::PI).sqrt()
    }

    /// Steps per sampling interval (t*), which must be a whole number of
    /// at least 1 (within [`STEP_TOLERANCE`]).
    pub fn steps_per_interval(&self, interval: f64) -> Result<u64, EngineError> {
        let q = interval / self.dt;
        let steps = q.round();
        if !(q.is_finite() && steps >= 1.0 && (q - steps).abs() <= STEP_TOLERANCE * q.max(1.0)) {
            return Err(EngineError::invalid(
                "sample-interval",
                interval,
                format!("must be a whole number (>= 1) of DSMC time steps dt = {}", self.dt),
            ));
        }
        Ok(steps as u64)
    }
}
