//! Counters of a DSMC run and the collision frequencies derived from them.

use std::f64::consts::PI;

/// Cumulative counters since the engine was created.
///
/// Take two snapshots and [`DsmcStats::since`] to restrict any of the
/// derived quantities to a window (e.g. the measurement after relaxation).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DsmcStats {
    /// Number of fictive particles f N (constant).
    pub n_fictive: u64,
    /// Time steps done (one collision phase each).
    pub steps: u64,
    /// Fictive particles times steps: the work unit of the benchmarks.
    pub particle_steps: u64,
    /// Accepted collisions between fictive particles.
    pub collisions: u64,
    /// Candidate pairs tested against the acceptance bound. A candidate is
    /// accepted with probability |v_ij| / g_max (see the module docs for
    /// why this is docs/physics.md's uniform-angle rule with pi times fewer
    /// draws).
    pub candidates: u64,
    /// Times a candidate's |v_ij| exceeded its cell's bound g_max, which
    /// was then raised to |v_ij| (the candidate is accepted).
    pub acceptance_bound_raises: u64,
    /// Cell steps of the `paper` scheme that stopped at the candidate cap
    /// before doing their collisions (those stay owed in the cell's
    /// remainder); expected 0.
    pub candidate_cap_hits: u64,
    /// Simulated time, steps times dt, in t*.
    pub elapsed: f64,
    /// Sum over steps k of sqrt(T_g(k dt) / T0) dt, in t*, with T_g(k dt) the
    /// temperature a sample reports after step k (so elapsed-time averages
    /// of it are averages of the measured T_g).
    pub sqrt_temperature_time: f64,
}

impl DsmcStats {
    /// Counters accumulated after `earlier` (a snapshot of the same engine).
    pub fn since(&self, earlier: &DsmcStats) -> DsmcStats {
        DsmcStats {
            n_fictive: self.n_fictive,
            steps: self.steps - earlier.steps,
            particle_steps: self.particle_steps - earlier.particle_steps,
            collisions: self.collisions - earlier.collisions,
            candidates: self.candidates - earlier.candidates,
            acceptance_bound_raises: self.acceptance_bound_raises - earlier.acceptance_bound_raises,
            candidate_cap_hits: self.candidate_cap_hits - earlier.candidate_cap_hits,
            elapsed: self.elapsed - earlier.elapsed,
            sqrt_temperature_time: self.sqrt_temperature_time - earlier.sqrt_temperature_time,
        }
    }

    /// Measured collision frequency per particle, in 1 / t*:
    /// 2 collisions / (f N elapsed). A fictive particle takes part in
    /// collisions at the rate of a real one (each stands for 1/f of a real
    /// particle and sees the real density), so this is the frequency per
    /// real particle. NaN before the first step.
    pub fn collision_frequency(&self) -> f64 {
        2.0 * self.collisions as f64 / (self.n_fictive as f64 * self.elapsed)
    }

    /// Kinetic (Boltzmann, Maxwellian) prediction sigma n sqrt(4 pi T / m)
    /// at the measured T, in 1 / t*: in these units it is
    /// sqrt(2 pi T_g / T0), here averaged over the collision phases as
    /// sqrt(2 pi) sqrt_temperature_time / elapsed.
    pub fn kinetic_collision_frequency(&self) -> f64 {
        (2.0 * PI).sqrt() * self.sqrt_temperature_time / self.elapsed
    }

    /// `collision_frequency / kinetic_collision_frequency`, the CLI's
    /// `collision_frequency_ratio`. For a homogeneous gas with many fictive
    /// particles per cell it is 1 - a2/16 for `ntc` (the first Sonine
    /// correction to the mean relative speed; 1.0014 at alpha = 0.8), and
    /// e^{omega0 dt / 2} for `paper` (its count is fixed from the
    /// temperature just before a collision phase, which exceeds the time
    /// average by e^{omega0 dt}). With few fictive particles per cell
    /// `paper` over-collides by the factor R(N~_c) of the module docs.
    pub fn collision_frequency_ratio(&self) -> f64 {
        self.collision_frequency() / self.kinetic_collision_frequency()
    }

    /// Accepted fraction of candidates.
    pub fn acceptance(&self) -> f64 {
        self.collisions as f64 / self.candidates as f64
    }
}
