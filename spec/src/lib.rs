//! The specification of one run: everything `granflux simulate` takes and
//! a coordinator job carries, its metadata in the time-series file, and the
//! engine it builds. One place, so a job's output is reproducible by
//! `granflux simulate` with the same parameters and seed.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use granflux_analysis::theory;
use granflux_engine::dsmc::{CollisionScheme, DsmcConfig, DsmcEngine, DsmcStats};
use granflux_engine::md::{CollisionRescan, MdConfig, MdEngine, MdStats};
use granflux_engine::{Engine, EngineError, RunPlan, Shells, StateSample};

/// The shells a run samples when its sweep or `simulate` does not say
/// (`shells`): chosen by measurement, BENCHMARKS.md "Every small wavevector".
pub const DEFAULT_SHELLS: Shells = Shells::constant(1);

/// Which simulation method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum EngineKind {
    /// Event-driven molecular dynamics.
    Md,
    /// Direct simulation Monte Carlo.
    Dsmc,
}

impl EngineKind {
    /// `md` or `dsmc`.
    pub fn as_str(self) -> &'static str {
        match self {
            EngineKind::Md => "md",
            EngineKind::Dsmc => "dsmc",
        }
    }
}

impl fmt::Display for EngineKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for EngineKind {
    type Err = EngineError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "md" => Ok(EngineKind::Md),
            "dsmc" => Ok(EngineKind::Dsmc),
            other => Err(EngineError::InvalidParameter {
                name: "engine",
                value: other.to_string(),
                allowed: "must be md or dsmc".into(),
            }),
        }
    }
}

/// The DSMC-only parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DsmcParams {
    /// Fictive particles per real particle.
    pub f: f64,
    /// Cells per side M.
    pub cells: usize,
    /// Time step, t*.
    pub dt: f64,
    /// Collision-count scheme.
    pub scheme: CollisionScheme,
    /// Accept a time step above the 0.1 collisions-per-step limit.
    pub force: bool,
}

/// Which simulation method, with the parameters only that method takes: a
/// DSMC run always has its [`DsmcParams`], an MD run never does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EngineChoice {
    /// Event-driven molecular dynamics.
    Md,
    /// Direct simulation Monte Carlo with its parameters.
    Dsmc(DsmcParams),
}

impl EngineChoice {
    /// The method without its parameters.
    pub fn kind(&self) -> EngineKind {
        match self {
            EngineChoice::Md => EngineKind::Md,
            EngineChoice::Dsmc(_) => EngineKind::Dsmc,
        }
    }

    /// `md` or `dsmc`.
    pub fn as_str(&self) -> &'static str {
        self.kind().as_str()
    }

    /// The DSMC parameters (`None` for MD).
    pub fn dsmc(&self) -> Option<&DsmcParams> {
        match self {
            EngineChoice::Md => None,
            EngineChoice::Dsmc(d) => Some(d),
        }
    }
}

/// Performance settings of an engine that a run's specification does not
/// carry (they change speed, not the physics; a job never sets them).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EngineTuning {
    /// MD: mean disks per cell of the cell list (None: the engine's default).
    pub md_cell_occupancy: Option<f64>,
    /// MD: how a collision's two disks re-predict (None: the engine's default).
    pub md_collision_rescan: Option<CollisionRescan>,
}

/// One run, fully specified.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// Method, with its parameters.
    pub engine: EngineChoice,
    /// Restitution coefficient.
    pub alpha: f64,
    /// Real particles N.
    pub n: usize,
    /// Area density n sigma^2.
    pub density: f64,
    /// Measurement length, t*.
    pub tau: f64,
    /// Sampling interval, t*.
    pub sample_interval: f64,
    /// Relaxation, collisions per particle.
    pub relax: f64,
    /// Seed.
    pub seed: u64,
    /// The wavevector shells sampled (docs/physics.md 5b).
    pub shells: Shells,
}

/// Either engine, behind one type (so callers keep access to each one's
/// statistics).
#[derive(Debug, Clone)]
pub enum AnyEngine {
    /// MD.
    Md(Box<MdEngine>),
    /// DSMC.
    Dsmc(Box<DsmcEngine>),
}

/// Engine-specific counters at one moment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AnyStats {
    /// MD counters.
    Md(MdStats),
    /// DSMC counters.
    Dsmc(DsmcStats),
}

impl AnyEngine {
    /// The engine's counters now.
    pub fn stats(&self) -> AnyStats {
        match self {
            AnyEngine::Md(e) => AnyStats::Md(e.stats()),
            AnyEngine::Dsmc(e) => AnyStats::Dsmc(e.stats()),
        }
    }
}

impl Engine for AnyEngine {
    fn n_particles(&self) -> usize {
        match self {
            AnyEngine::Md(e) => e.n_particles(),
            AnyEngine::Dsmc(e) => e.n_particles(),
        }
    }
    fn tau(&self) -> f64 {
        match self {
            AnyEngine::Md(e) => e.tau(),
            AnyEngine::Dsmc(e) => e.tau(),
        }
    }
    fn advance_to(&mut self, tau: f64) -> Result<(), EngineError> {
        match self {
            AnyEngine::Md(e) => e.advance_to(tau),
            AnyEngine::Dsmc(e) => e.advance_to(tau),
        }
    }
    fn sample(&self) -> StateSample {
        match self {
            AnyEngine::Md(e) => e.sample(),
            AnyEngine::Dsmc(e) => e.sample(),
        }
    }
    fn collisions(&self) -> u64 {
        match self {
            AnyEngine::Md(e) => e.collisions(),
            AnyEngine::Dsmc(e) => e.collisions(),
        }
    }
    fn collisions_per_particle(&self) -> f64 {
        match self {
            AnyEngine::Md(e) => e.collisions_per_particle(),
            AnyEngine::Dsmc(e) => e.collisions_per_particle(),
        }
    }
    fn overlaps(&self) -> u64 {
        match self {
            AnyEngine::Md(e) => e.overlaps(),
            AnyEngine::Dsmc(e) => e.overlaps(),
        }
    }
    fn save_state(&self) -> Option<granflux_engine::EngineState> {
        match self {
            AnyEngine::Md(e) => e.save_state(),
            AnyEngine::Dsmc(e) => e.save_state(),
        }
    }
    fn restore_state(&mut self, state: &granflux_engine::EngineState) -> Result<(), EngineError> {
        match self {
            AnyEngine::Md(e) => e.restore_state(state),
            AnyEngine::Dsmc(e) => e.restore_state(state),
        }
    }
}

fn invalid(name: &'static str, value: impl ToString, allowed: impl Into<String>) -> EngineError {
    EngineError::InvalidParameter { name, value: value.to_string(), allowed: allowed.into() }
}

impl RunSpec {
    /// omega0 = zeta_H(0) / 2 from kinetic theory, 1/t*.
    pub fn omega0(&self) -> f64 {
        theory::omega0(self.alpha)
    }

    /// The sampling plan.
    pub fn plan(&self) -> RunPlan {
        RunPlan { relax_collisions_per_particle: self.relax, duration: self.tau, sample_interval: self.sample_interval }
    }

    /// Checks everything that does not need an engine: the plan, the
    /// shear stability (unless `allow_unstable`), the DSMC parameters.
    /// Engine construction checks the rest.
    pub fn validate(&self, allow_unstable: bool) -> Result<(), EngineError> {
        if !(self.alpha.is_finite() && self.alpha > 0.0 && self.alpha <= 1.0) {
            return Err(invalid("alpha", self.alpha, "must be in (0, 1]"));
        }
        granflux_engine::Density::new(self.density)?;
        if self.n < 2 {
            return Err(invalid("n", self.n, "must be at least 2"));
        }
        self.plan().validate()?;
        if let EngineChoice::Dsmc(d) = &self.engine {
            let cfg = self.dsmc_config(d)?;
            cfg.validate()?;
            cfg.steps_per_interval(self.sample_interval)?;
        }
        let t = theory::Theory::new(self.alpha, self.n, self.density);
        if !t.stable && !allow_unstable {
            return Err(invalid(
                "n",
                self.n,
                format!(
                    "the box is larger than the critical size for shear stability at alpha = {} and density = {} \
                     (N_c = {:.0}); the transverse mode would grow. Use N < N_c or allow unstable sizes explicitly",
                    self.alpha, self.density, t.n_critical
                ),
            ));
        }
        Ok(())
    }

    /// Builds the engine (validating its parameters).
    pub fn build_engine(&self) -> Result<AnyEngine, EngineError> {
        self.build_engine_tuned(&EngineTuning::default())
    }

    /// [`RunSpec::build_engine`] with performance settings that are not part
    /// of the run's specification (`granflux simulate --cell-occupancy`).
    pub fn build_engine_tuned(&self, tuning: &EngineTuning) -> Result<AnyEngine, EngineError> {
        match &self.engine {
            EngineChoice::Md => {
                let mut cfg = MdConfig::new(self.n, self.density, self.alpha, self.omega0(), self.seed)?;
                cfg.shells = self.shells;
                let EngineTuning { md_cell_occupancy, md_collision_rescan } = *tuning;
                if let Some(occupancy) = md_cell_occupancy {
                    cfg.cell_occupancy = occupancy;
                    cfg.validate()?;
                }
                if let Some(rescan) = md_collision_rescan {
                    cfg.collision_rescan = rescan;
                }
                Ok(AnyEngine::Md(Box::new(MdEngine::new(&cfg)?)))
            }
            EngineChoice::Dsmc(d) => {
                let cfg = self.dsmc_config(d)?;
                cfg.validate()?;
                // Samples fall on whole steps only.
                cfg.steps_per_interval(self.sample_interval)?;
                Ok(AnyEngine::Dsmc(Box::new(DsmcEngine::new(&cfg)?)))
            }
        }
    }

    /// The DSMC configuration (without `force`; validation may fail on dt).
    fn dsmc_config(&self, d: &DsmcParams) -> Result<DsmcConfig, EngineError> {
        Ok(DsmcConfig {
            n_particles: self.n,
            density: granflux_engine::Density::new(self.density)?,
            alpha: granflux_engine::Restitution::new(self.alpha)?,
            omega0: self.omega0(),
            seed: self.seed,
            f: d.f,
            cells_per_side: d.cells,
            dt: d.dt,
            scheme: d.scheme,
            force: d.force,
            remove_drift: true,
            shells: self.shells,
        })
    }

    /// Warnings the engine configuration raises (DSMC: few particles per
    /// cell, large dt accepted with force, rounded f N).
    pub fn warnings(&self) -> Vec<String> {
        match &self.engine {
            EngineChoice::Dsmc(d) => self.dsmc_config(d).map(|c| c.warnings()).unwrap_or_default(),
            EngineChoice::Md => Vec::new(),
        }
    }

    /// Metadata keys of the time-series file (without the `granflux.`
    /// prefix): every parameter, the seed, omega0 and the versions.
    pub fn metadata(&self, git_revision: &str) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        let mut put = |k: &str, v: String| {
            m.insert(k.to_string(), v);
        };
        put("engine", self.engine.as_str().into());
        put("alpha", self.alpha.to_string());
        put("n", self.n.to_string());
        put("density", self.density.to_string());
        put("tau", self.tau.to_string());
        put("seed", self.seed.to_string());
        put("sample_interval", self.sample_interval.to_string());
        put("relax", self.relax.to_string());
        put("omega0", self.omega0().to_string());
        put("granflux_version", env!("CARGO_PKG_VERSION").into());
        put("engine_version", granflux_engine::ENGINE_VERSION.into());
        put("git_revision", git_revision.into());
        put("time_unit", "t* = lambda0 / v_th".into());
        put("velocity_unit", "v_th(0) = sqrt(2 T0 / m)".into());
        // Written only beyond shell 1, so that a shell-1 run's metadata is
        // what it was before runs sampled other shells (files without the
        // key read as shell 1).
        if self.shells != Shells::ONE {
            put("shells", self.shells.get().to_string());
        }
        if let EngineChoice::Dsmc(d) = &self.engine {
            put("f", d.f.to_string());
            put("cells", d.cells.to_string());
            put("dt", d.dt.to_string());
            put("collisions_scheme", d.scheme.as_str().into());
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn md() -> RunSpec {
        RunSpec {
            engine: EngineChoice::Md,
            alpha: 0.9,
            n: 100,
            density: 0.01,
            tau: 1.0,
            sample_interval: 0.1,
            relax: 1.0,
            seed: 3,
            shells: Shells::ONE,
        }
    }

    /// The file metadata is what it was before the engine carried its
    /// parameters: the DSMC keys exactly for a DSMC run, under the same
    /// names and spellings, so files written before and after read alike.
    #[test]
    fn the_metadata_carries_the_dsmc_keys_only_for_dsmc() {
        let m = md().metadata("rev");
        assert_eq!(m["engine"], "md");
        assert_eq!(md().engine.kind(), EngineKind::Md);
        for k in ["f", "cells", "dt", "collisions_scheme"] {
            assert!(!m.contains_key(k), "an MD run's metadata has {k}");
        }
        let d = DsmcParams { f: 10.0, cells: 4, dt: 0.01, scheme: CollisionScheme::Ntc, force: false };
        let dsmc = RunSpec { engine: EngineChoice::Dsmc(d), ..md() };
        assert_eq!((dsmc.engine.kind(), dsmc.engine.dsmc()), (EngineKind::Dsmc, Some(&d)));
        let m = dsmc.metadata("rev");
        let got: Vec<&str> =
            ["engine", "f", "cells", "dt", "collisions_scheme"].iter().map(|k| m[*k].as_str()).collect();
        assert_eq!(got, ["dsmc", "10", "4", "0.01", "ntc"]);
        assert_eq!(m.len(), md().metadata("rev").len() + 4);
    }
}
