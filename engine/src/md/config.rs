//! The parameters of an MD run and their validation.

use crate::units::Units;
use crate::{Density, EngineError, Restitution, Shells};

/// Default mean number of disks per MD cell (cell side = sqrt(occupancy / n)).
pub const DEFAULT_CELL_OCCUPANCY: f64 = 1.0;

/// Default interval between rebases of the internal clock, in t*.
pub const DEFAULT_REBASE_INTERVAL: f64 = 5.0;

/// How the two disks of a collision re-predict their events.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum CollisionRescan {
    /// Each disk scans its own 3 x 3 cells, one after the other (the path
    /// before `Shared`, kept selectable).
    Separate,
    /// When both disks are in the same cell (most collisions: cells are
    /// about 10 sigma wide), one scan of the shared 3 x 3 cells tests every
    /// member against both: one gather, one load of each member's flight.
    /// Each member sees the same offers in the same order as `Separate`
    /// (first from the disk taken first), so only the order of queue
    /// updates differs, which matters for exactly equal keys alone. The
    /// default: the same samples as `Separate` for fewer instructions
    /// (BENCHMARKS.md, "MD cost model").
    #[default]
    Shared,
}

impl CollisionRescan {
    /// The names `separate` and `shared`, as the command line takes them.
    pub const NAMES: [&'static str; 2] = ["separate", "shared"];

    /// This choice's name.
    pub fn name(self) -> &'static str {
        match self {
            CollisionRescan::Separate => Self::NAMES[0],
            CollisionRescan::Shared => Self::NAMES[1],
        }
    }
}

impl std::fmt::Display for CollisionRescan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for CollisionRescan {
    type Err = EngineError;

    fn from_str(s: &str) -> Result<Self, EngineError> {
        match s {
            "separate" => Ok(CollisionRescan::Separate),
            "shared" => Ok(CollisionRescan::Shared),
            _ => Err(EngineError::invalid("collision-rescan", s, "must be `separate` or `shared`")),
        }
    }
}

/// Parameters of an MD run.
#[derive(Debug, Clone, PartialEq)]
pub struct MdConfig {
    /// Number of disks N (>= 2).
    pub n_particles: usize,
    /// Area density n sigma^2.
    pub density: Density,
    /// Restitution coefficient alpha.
    pub alpha: Restitution,
    /// Anti-drag rate omega0, in 1 / t* (from kinetic theory; 0 when elastic).
    pub omega0: f64,
    /// Seed of the initial state.
    pub seed: u64,
    /// Mean disks per cell; the cell side follows from it and the density.
    pub cell_occupancy: f64,
    /// Interval between clock rebases (and centre-of-mass removals), in t*.
    pub rebase_interval: f64,
    /// Remove the centre-of-mass velocity at every rebase (docs/physics.md 4b).
    /// Only conservation tests turn this off.
    pub remove_drift: bool,
    /// The wavevector shells sampled (docs/physics.md 5b); shell 1 by default.
    pub shells: Shells,
    /// How a collision's two disks re-predict (a cost knob: the same
    /// predictions either way).
    pub collision_rescan: CollisionRescan,
}

impl MdConfig {
    /// Validated configuration with default cell occupancy and rebase interval.
    pub fn new(n_particles: usize, density: f64, alpha: f64, omega0: f64, seed: u64) -> Result<Self, EngineError> {
        let cfg = MdConfig {
            n_particles,
            density: Density::new(density)?,
            alpha: Restitution::new(alpha)?,
            omega0,
            seed,
            cell_occupancy: DEFAULT_CELL_OCCUPANCY,
            rebase_interval: DEFAULT_REBASE_INTERVAL,
            remove_drift: true,
            shells: Shells::ONE,
            collision_rescan: CollisionRescan::default(),
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks the fields that the types do not.
    pub fn validate(&self) -> Result<(), EngineError> {
        if self.n_particles < 2 {
            return Err(EngineError::invalid("n", self.n_particles, "must be at least 2"));
        }
        if self.n_particles > (u32::MAX / 2) as usize {
            return Err(EngineError::invalid("n", self.n_particles, format!("must be at most {}", u32::MAX / 2)));
        }
        if !(self.omega0.is_finite() && self.omega0 >= 0.0) {
            return Err(EngineError::invalid("omega0", self.omega0, "must be a finite number >= 0"));
        }
        if !(self.cell_occupancy.is_finite() && self.cell_occupancy > 0.0) {
            return Err(EngineError::invalid("cell-occupancy", self.cell_occupancy, "must be > 0"));
        }
        if !(self.rebase_interval.is_finite() && self.rebase_interval > 0.0) {
            return Err(EngineError::invalid("rebase-interval", self.rebase_interval, "must be > 0"));
        }
        let side = Units::box_side(self.n_particles, self.density.get());
        if side < 3.0 {
            return Err(EngineError::invalid(
                "n",
                self.n_particles,
                format!(
                    "box side L = sqrt(N / density) = {side:.3} sigma; at least 3 sigma is needed (raise n or lower density)"
                ),
            ));
        }
        Ok(())
    }
}
