//! The typed records the coordinator stores and serves, each defined once
//! and serialised with serde at the edges (the JSON columns of SQLite, the
//! pulled tables): a run specification as stored per point, a finished
//! job's summary, and a group's extrapolation with its design. A point's
//! analysis is [`granflux_analysis::report::PointRecord`], shared with
//! `granflux analyze --json`.
//!
//! JSON carries NaN as `null`; every number here reads `null` back as NaN,
//! and a field an older granflux did not write reads as NaN or `None`.

use std::str::FromStr;

use granflux_analysis::klimit::{KLimit, KLimitRecord, SeriesLimits};
use granflux_analysis::report::ExtrapolationReport;
use granflux_engine::Shells;
use granflux_engine::dsmc::CollisionScheme;
use granflux_format::{DsmcParams, EngineChoice, EngineKind, RunSpec};
use serde::{Deserialize, Deserializer, Serialize};

use crate::CoordinatorError;

fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

fn nan() -> f64 {
    f64::NAN
}

/// A point's run specification as stored (the seed is stored per job).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct SpecRecord {
    /// `md` or `dsmc`.
    pub engine: String,
    /// Restitution coefficient.
    pub alpha: f64,
    /// Particles.
    pub n: usize,
    /// Reduced density n sigma^2.
    pub density: f64,
    /// Sampled duration (t*).
    pub tau: f64,
    /// Sampling interval (t*).
    pub sample_interval: f64,
    /// Relaxation (collisions per particle).
    pub relax: f64,
    /// DSMC: fictive copies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f: Option<f64>,
    /// DSMC: cells per side.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cells: Option<usize>,
    /// DSMC: time step (t*).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    /// DSMC: collision scheme.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collisions_scheme: Option<String>,
    /// The wavevector shells sampled (absent: 1, as stored before shells).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shells: Option<u32>,
}

impl From<&RunSpec> for SpecRecord {
    fn from(spec: &RunSpec) -> Self {
        let d = spec.engine.dsmc();
        SpecRecord {
            engine: spec.engine.as_str().to_string(),
            alpha: spec.alpha,
            n: spec.n,
            density: spec.density,
            tau: spec.tau,
            sample_interval: spec.sample_interval,
            relax: spec.relax,
            f: d.map(|d| d.f),
            cells: d.map(|d| d.cells),
            dt: d.map(|d| d.dt),
            collisions_scheme: d.map(|d| d.scheme.as_str().to_string()),
            shells: (spec.shells != Shells::ONE).then(|| spec.shells.get()),
        }
    }
}

impl SpecRecord {
    /// The run specification (seed 0), or an error naming the missing or
    /// invalid field.
    pub(crate) fn to_spec(&self) -> Result<RunSpec, CoordinatorError> {
        let bad = |k: &str| CoordinatorError::Storage(format!("stored point lacks a valid `{k}`: {self:?}"));
        let engine = EngineKind::from_str(&self.engine).map_err(|_| bad("engine"))?;
        let engine = match engine {
            EngineKind::Dsmc => {
                let scheme = CollisionScheme::from_str(self.collisions_scheme.as_deref().unwrap_or(""))
                    .map_err(|_| bad("collisions_scheme"))?;
                EngineChoice::Dsmc(DsmcParams {
                    f: self.f.ok_or_else(|| bad("f"))?,
                    cells: self.cells.ok_or_else(|| bad("cells"))?,
                    dt: self.dt.ok_or_else(|| bad("dt"))?,
                    scheme,
                    force: false,
                })
            }
            EngineKind::Md => EngineChoice::Md,
        };
        Ok(RunSpec {
            engine,
            alpha: self.alpha,
            n: self.n,
            density: self.density,
            tau: self.tau,
            sample_interval: self.sample_interval,
            relax: self.relax,
            seed: 0,
            shells: Shells::new(self.shells.unwrap_or(1)).map_err(|_| bad("shells"))?,
        })
    }
}

/// What a finished job reported, beside its run file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobSummary {
    /// Samples in the run file.
    #[serde(default)]
    pub samples: u64,
    /// Mean granular temperature over T0.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub temperature_mean: f64,
    /// Collisions in the whole run.
    #[serde(default)]
    pub collisions: u64,
    /// Wall-clock seconds of the run.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub wall_seconds: f64,
    /// Duration of the relaxation (t*).
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub tau_relax: f64,
    /// Collisions of the relaxation.
    #[serde(default)]
    pub relax_collisions: u64,
    /// Largest total momentum seen (a conservation check).
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub momentum_max: f64,
    /// Overlapping pairs found (MD; should be 0).
    #[serde(default)]
    pub overlaps: u64,
    /// Seconds spent outside the engine (checkpoints, uploads).
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub overhead_seconds: f64,
    /// The sample an attempt resumed from (0 for a fresh run).
    #[serde(default)]
    pub resumed_from_sample: u64,
}

/// The role of one size in a `c_inf` target's design
/// (`crate::target::SizeRole`, as text).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DesignEntry {
    /// N.
    pub n: usize,
    /// Runs analysed.
    pub runs: u32,
    /// Runs the design plans.
    pub planned_runs: u32,
    /// CPU cost of one run (the group's unit).
    pub run_cost: f64,
    /// Information per CPU relative to the group's best size (NaN unknown).
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub efficiency: f64,
    /// `grow`, `hold` or `costly`.
    pub role: String,
}

/// A group's stored extrapolation: the fit, the group's parameters, and
/// the design of its `c_inf` target when it has one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupRecord {
    /// The N -> infinity fit.
    #[serde(flatten)]
    pub fit: ExtrapolationReport,
    /// `md` or `dsmc`.
    #[serde(default)]
    pub engine: String,
    /// Restitution coefficient.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub alpha: f64,
    /// DSMC: fictive copies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f: Option<f64>,
    /// DSMC: time step (t*).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    /// DSMC: collision scheme.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collisions_scheme: Option<String>,
    /// DSMC: cells per side, when the group fixes it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cells: Option<usize>,
    /// DSMC: fictive particles per cell, when the group fixes it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fictive_per_cell: Option<f64>,
    /// The largest N / N_c of the group's points.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub max_n_over_n_critical: f64,
    /// The c_inf target's design, one entry per size.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub design: Option<Vec<DesignEntry>>,
    /// The design's projected error on c_inf.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub design_projected_err: Option<f64>,
    /// Whether the projection meets the goal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub design_meets_goal: Option<bool>,
    /// Cost of the planned runs not yet done.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub design_added_cost: Option<f64>,
    /// The limit k -> 0 over every analysed (N, shell) point of the group.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_limit: Option<GroupKLimit>,
}

/// One quantity's k -> 0 limit, or why it has none.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KLimitOutcome {
    /// The limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limit: Option<KLimitRecord>,
    /// Why there is none (too few points below the cutoff, ...).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl KLimitOutcome {
    fn of(r: &Result<KLimit, granflux_analysis::AnalysisError>) -> Self {
        match r {
            Ok(l) => KLimitOutcome { limit: Some(KLimitRecord::from(l)), error: None },
            Err(e) => KLimitOutcome { limit: None, error: Some(e.to_string()) },
        }
    }
}

/// A group's k -> 0 limits (`granflux_analysis::klimit`) of c, nu~ and
/// nu~' on the points' route, from every analysed (N, shell) point with
/// k~^2 <= `k2_max`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupKLimit {
    /// The cutoff in k~^2.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub k2_max: f64,
    /// Analysed (N, shell) points of the group, below the cutoff or not.
    #[serde(default)]
    pub n_candidates: usize,
    /// c_inf.
    pub c_inf: KLimitOutcome,
    /// nu~_inf.
    pub nu_tilde_inf: KLimitOutcome,
    /// nu~'_inf.
    pub nu_tilde_prime_inf: KLimitOutcome,
}

impl GroupKLimit {
    /// The record of `limits`, fitted with cutoff `k2_max` over `n_candidates` points.
    pub fn new(limits: &SeriesLimits, k2_max: f64, n_candidates: usize) -> Self {
        GroupKLimit {
            k2_max,
            n_candidates,
            c_inf: KLimitOutcome::of(&limits.c),
            nu_tilde_inf: KLimitOutcome::of(&limits.nu_tilde),
            nu_tilde_prime_inf: KLimitOutcome::of(&limits.nu_tilde_prime),
        }
    }

    /// `(name, outcome)` of each quantity, in table order.
    pub fn quantities(&self) -> [(&'static str, &KLimitOutcome); 3] {
        [("c_inf", &self.c_inf), ("nu_tilde_inf", &self.nu_tilde_inf), ("nu_tilde_prime_inf", &self.nu_tilde_prime_inf)]
    }
}

impl GroupRecord {
    /// A fit with the group's parameters from `spec` (any of its points),
    /// keeping `cells` and `fictive_per_cell` only where the group fixes
    /// them.
    pub fn new(
        fit: ExtrapolationReport,
        spec: &RunSpec,
        cells_fixed: bool,
        fictive_per_cell: Option<f64>,
        max_n_over_n_critical: f64,
    ) -> Self {
        let d = spec.engine.dsmc();
        GroupRecord {
            fit,
            engine: spec.engine.as_str().to_string(),
            alpha: spec.alpha,
            f: d.map(|d| d.f),
            dt: d.map(|d| d.dt),
            collisions_scheme: d.map(|d| d.scheme.as_str().to_string()),
            cells: d.filter(|_| cells_fixed).map(|d| d.cells),
            fictive_per_cell: d.and(fictive_per_cell),
            max_n_over_n_critical,
            design: None,
            design_projected_err: None,
            design_meets_goal: None,
            design_added_cost: None,
            k_limit: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stored spec reads back to the same run (seed 0), and one missing
    /// a DSMC field is refused naming it.
    #[test]
    fn spec_records_round_trip_and_name_what_is_missing() {
        let spec = RunSpec {
            engine: EngineChoice::Dsmc(DsmcParams {
                f: 10.0,
                cells: 7,
                dt: 0.01,
                scheme: CollisionScheme::Paper,
                force: false,
            }),
            alpha: 0.8,
            n: 1000,
            density: 0.01,
            tau: 50.0,
            sample_interval: 0.1,
            relax: 20.0,
            seed: 0,
            shells: Shells::constant(5),
        };
        let text = serde_json::to_string(&SpecRecord::from(&spec)).unwrap();
        let back: SpecRecord = serde_json::from_str(&text).unwrap();
        assert_eq!(back.to_spec().unwrap(), spec);
        let mut lacking = back.clone();
        lacking.dt = None;
        let e = lacking.to_spec().unwrap_err().to_string();
        assert!(e.contains("`dt`"), "{e}");
    }

    /// A summary of an older granflux (fewer keys) reads with the missing
    /// numbers NaN or zero.
    #[test]
    fn old_summaries_read() {
        let s: JobSummary = serde_json::from_str(r#"{"samples": 12, "temperature_mean": null}"#).unwrap();
        assert_eq!(s.samples, 12);
        assert!(s.temperature_mean.is_nan() && s.wall_seconds.is_nan());
        assert_eq!(s.overlaps, 0);
    }
}
