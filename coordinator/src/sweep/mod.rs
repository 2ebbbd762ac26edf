//! Sweep files: parsing, validation and expansion into points and jobs.
//!
//! A sweep is TOML:
//!
//! ```toml
//! name = "quick"
//! density = 0.01          # n sigma^2 (default 0.01)
//! tau = 100.0             # measurement per run, t*
//! sample_interval = 0.1   # t* (default 0.1)
//! relax = 50.0            # collisions per particle before measuring (default 50)
//! seeds = 4               # independent runs per point
//! seed = 1                # sweep seed: job seeds derive from it (default 0)
//! shells = 8              # sample every wavevector with m^2 + n^2 <= shells (docs/physics.md 5b)
//! verify_fraction = 0.02  # jobs re-run on a second worker and compared bit for bit (default 0.02)
//!
//! [[scan]]
//! engine = "md"
//! alpha = [0.8, 0.9]
//! n = [500, 1000]
//!
//! [[scan]]
//! engine = "dsmc"
//! alpha = [0.8]
//! n = [500, 1000]
//! f = [10.0]
//! fictive_per_cell = [25.0]   # N~_c; M = round(sqrt(f N / N~_c)). Or: cells = [20]
//! dt = [0.02]
//! collisions = ["paper"]      # or "ntc" (default ["paper"])
//! ```
//!
//! Analysis settings (issue 14), top level only (an N -> infinity group is
//! analysed one way), all optional:
//!
//! ```toml
//! modes = "both"          # every equivalent mode (default), or "x": the paper's single mode
//! estimator = "weighted"  # the route of the plain nu_tilde, c, c_inf: "weighted" (raw C(0), weighted-fit tau0; default), "raw", "paper" (the paper's fitted C(0); "fit" reads the same), "integral"
//! fit_window = "0.8:0.2"  # UPPER:LOWER fractions of C(0) (default), or instead:
//! # fit_lags = "1.0:5.0"  # START:END lags in t*
//! k2_max = 12.0           # the k -> 0 limit fits the (N, shell) points with k~^2 <= this (default 12)
//! ```
//!
//! They are recorded with every point's analysis and every extrapolation.
//! They are not part of a job's identity ([`job_seed`], the store's job key),
//! so resubmitting a sweep with other analysis settings reuses every stored
//! run and only re-analyses.
//!
//! A scan may override `seeds` and `tau`. Instead of a fixed `seeds`, a scan
//! (or the whole file) may give a precision target (see [`crate::target`]):
//!
//! ```toml
//! target = { quantity = "c", rel_error = 0.01, min_runs = 4, max_runs = 64 }
//! ```
//!
//! with `quantity` one of nu_tilde, c, c_raw, nu_tilde_prime (per point) or
//! c_inf (per N -> infinity group), `rel_error` or `abs_error` (one of them),
//! `min_runs` (default 4, at least 2) and `max_runs` (default 64).
//!
//! Every scan is a Cartesian product
//! of its lists; every (point, replica) is a job. Unknown keys, wrong types,
//! empty lists, out-of-range values, unstable sizes (unless
//! `allow_unstable = true`), duplicate points and sweeps of more than
//! [`MAX_JOBS`] jobs are refused with a message naming the key and the value.
//!
//! Seeds: job seed = splitmix64(sweep seed XOR fnv1a64(canonical text of the
//! point and the replica index)); the canonical text lists every parameter
//! with Rust's shortest round-trip float formatting, so a job's seed (and
//! with it its output) can be reproduced with `granflux simulate`.

use std::collections::BTreeSet;

use granflux_analysis::fit::FitWindow;
use granflux_engine::dsmc::CollisionScheme;
use granflux_format::{DsmcParams, EngineChoice, EngineKind, RunSpec};
use serde::Deserialize;

use crate::CoordinatorError;
use crate::target::Target;

mod group;
mod seeds;
mod settings;
mod targets;

pub(crate) use group::GroupKey;
pub(crate) use seeds::{canonical, job_seed};
pub(crate) use settings::AnalysisSettings;
use settings::settings;
use targets::{TargetFile, check_target};

/// Largest number of jobs one sweep may expand to.
pub(crate) const MAX_JOBS: u64 = 100_000;

/// Largest `k2_max`: past k lambda0 = 10 a mode is no longer
/// hydrodynamic in any sense the limit k -> 0 could use.
pub(crate) const MAX_K2: f64 = 100.0;

/// Largest number of runs per point.
pub(crate) const MAX_SEEDS: u32 = 10_000;

/// Largest sweep file accepted (bytes). The biggest example is a few KB; a
/// sweep too big for this is better split.
pub const MAX_SWEEP_FILE_BYTES: u64 = 1 << 20;

/// The error for a sweep file of `bytes` over [`MAX_SWEEP_FILE_BYTES`].
pub fn sweep_file_too_big(source: &str, bytes: u64) -> String {
    format!(
        "{source}: the sweep file is {bytes} bytes ({:.1} MiB); sweep files are limited to {MAX_SWEEP_FILE_BYTES} bytes \
         ({} MiB): split the sweep",
        bytes as f64 / f64::from(1u32 << 20),
        MAX_SWEEP_FILE_BYTES >> 20
    )
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    name: String,
    #[serde(default = "default_density")]
    density: f64,
    tau: f64,
    #[serde(default = "default_sample_interval")]
    sample_interval: f64,
    #[serde(default = "default_relax")]
    relax: f64,
    seeds: Option<u32>,
    target: Option<TargetFile>,
    #[serde(default)]
    seed: u64,
    #[serde(default)]
    allow_unstable: bool,
    shells: Option<u32>,
    verify_fraction: Option<f64>,
    modes: Option<String>,
    estimator: Option<String>,
    fit_window: Option<String>,
    fit_lags: Option<String>,
    k2_max: Option<f64>,
    scan: Vec<ScanFile>,
}

fn default_density() -> f64 {
    0.01
}
fn default_sample_interval() -> f64 {
    0.1
}
fn default_relax() -> f64 {
    50.0
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScanFile {
    engine: String,
    alpha: Vec<f64>,
    n: Vec<u64>,
    f: Option<Vec<f64>>,
    cells: Option<Vec<u64>>,
    fictive_per_cell: Option<Vec<f64>>,
    dt: Option<Vec<f64>>,
    collisions: Option<Vec<String>>,
    seeds: Option<u32>,
    target: Option<TargetFile>,
    tau: Option<f64>,
}

/// One parameter point of a sweep: the run specification (its `seed` is
/// set per job) and how many runs it gets.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// The run, seed aside.
    pub spec: RunSpec,
    /// Independent runs to start with (`min_runs` under a target).
    pub runs: u32,
    /// Precision target: more runs are added until it is met.
    pub target: Option<Target>,
    /// Extrapolation group.
    pub group: GroupKey,
    /// How its runs are analysed.
    pub analysis: AnalysisSettings,
}

/// A parsed, validated sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    /// Name.
    pub name: String,
    /// Sweep seed.
    pub seed: u64,
    /// How every point is analysed.
    pub analysis: AnalysisSettings,
    /// The fraction of jobs whose run is checked by a second worker
    /// (`verify_fraction`, in [0, 1]; [`crate::spot_check`] picks them).
    pub verify_fraction: f64,
    /// Points, in file order.
    pub points: Vec<Point>,
}

impl Sweep {
    /// Jobs queued at submission.
    pub fn n_jobs(&self) -> u64 {
        self.points.iter().map(|p| p.runs as u64).sum()
    }

    /// Jobs the sweep may grow to (targets at their `max_runs`).
    pub fn max_jobs(&self) -> u64 {
        self.points.iter().map(|p| p.target.map_or(p.runs, |t| t.max_runs) as u64).sum()
    }
}

fn bad(source: &str, key: &str, value: impl std::fmt::Display, allowed: &str) -> CoordinatorError {
    CoordinatorError::InvalidSweep(format!("{source}: {key} = {value}: {allowed}"))
}

/// Parses and validates a sweep file's text; `source` names it in errors.
pub fn parse_sweep(text: &str, source: &str) -> Result<Sweep, CoordinatorError> {
    parse_sweep_limited(text, source, &SweepLimits::default())
}

/// Bytes one stored sample of shell 1 takes (eight 8-byte columns: tau,
/// both modes' real and imaginary parts, T_g, collisions, momentum); each
/// further vector adds 16.
pub(crate) const SAMPLE_BYTES: u64 = 64;

/// Fewest samples a run may have: the correlation goes to at most half the
/// shortest run's lags, and the fit needs `MIN_WINDOW_LAGS` lags in its
/// window after lag 0, so fewer than 2 (MIN_WINDOW_LAGS + 1) samples can
/// never be analysed (a run that short would only fail after computing).
pub(crate) const MIN_SAMPLES_PER_RUN: u64 = 2 * (granflux_analysis::fit::MIN_WINDOW_LAGS as u64 + 1);

/// The transverse mode's decay time tau0 = 1 / (nu~ k~^2 - omega0) that
/// kinetic theory expects at the point (t*); None where theory says the
/// mode does not decay (a size at or beyond shear instability).
pub(crate) fn expected_tau0(spec: &RunSpec) -> Option<f64> {
    let theory = granflux_analysis::theory::Theory::new(spec.alpha, spec.n, spec.density);
    (theory.decay_rate > 0.0).then(|| 1.0 / theory.decay_rate)
}

/// The shortest run (tau, t*) whose correlation can reach the end of the
/// fit window: the analysis looks at lags up to half a run, and the window
/// ends where C falls below `lower` C(0), at tau0 ln(1 / lower) for the
/// expected tau0 (a `fit_lags` window ends at its given lag). None where
/// theory gives no tau0.
pub(crate) fn tau_needed_for_window(spec: &RunSpec, window: FitWindow) -> Option<f64> {
    let last_lag = match window {
        FitWindow::Fractions { lower, .. } => expected_tau0(spec)? * (1.0 / lower).ln(),
        FitWindow::Lags { end, .. } => end,
    };
    Some(2.0 * last_lag)
}

/// "md alpha=0.8 n=1000", for messages about one point.
fn point_label(spec: &RunSpec) -> String {
    format!("{} alpha={} n={} density={}", spec.engine.kind(), spec.alpha, spec.n, spec.density)
}

/// Most relaxation a run may ask for, in collisions per particle (the
/// sweeps of the paper relax 50; 1e5 is already hours of CPU at N = 1e4).
pub(crate) const MAX_RELAX: f64 = 1e5;

/// Limits on what one sweep may ask a coordinator to compute and store,
/// with errors at submission instead of a full disk later. The defaults
/// hold every sweep in `examples/` with room to spare; a coordinator can
/// raise them (`granflux coordinator --max-samples-per-run`,
/// `--max-sweep-gib`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SweepLimits {
    /// Samples per run (tau / sample_interval): 2e6 is a 128 MB run file.
    pub max_samples_per_run: u64,
    /// Bytes of samples the whole sweep may store (targets at max_runs).
    pub max_sweep_bytes: u64,
}

impl Default for SweepLimits {
    fn default() -> Self {
        SweepLimits { max_samples_per_run: 2_000_000, max_sweep_bytes: 20 << 30 }
    }
}

/// [`parse_sweep`] under explicit limits.
pub(crate) fn parse_sweep_limited(text: &str, source: &str, limits: &SweepLimits) -> Result<Sweep, CoordinatorError> {
    if text.len() as u64 > MAX_SWEEP_FILE_BYTES {
        return Err(CoordinatorError::InvalidSweep(sweep_file_too_big(source, text.len() as u64)));
    }
    let file: SweepFile = toml::from_str(text).map_err(|e| {
        // One line: where, and what (toml's own text adds the source line
        // and a caret over four more).
        let at = e.span().map(|span| {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let line_start = before.rfind('\n').map_or(0, |i| i + 1);
            let column = before.len() - line_start + 1;
            let source_line: String = text[line_start..].lines().next().unwrap_or("").trim().chars().take(80).collect();
            format!("line {line}, column {column} ({source_line}): ")
        });
        CoordinatorError::InvalidSweep(format!("{source}: {}{}", at.unwrap_or_default(), e.message().trim()))
    })?;
    if file.name.trim().is_empty() || file.name.len() > 200 {
        return Err(bad(source, "name", format!("{:?}", file.name), "must be 1 to 200 characters"));
    }
    if !(file.density.is_finite() && file.density > 0.0 && file.density <= granflux_engine::Density::MAX) {
        return Err(bad(source, "density", file.density, "must be in (0, 0.5]"));
    }
    if let Some(s) = file.seeds {
        check_seeds(source, "seeds", s)?;
    }
    let file_target = file.target.as_ref().map(|t| check_target(source, "target", t)).transpose()?;
    if file.seeds.is_some() && file_target.is_some() {
        return Err(bad(source, "target", "(given with seeds)", "give seeds or a target at the top, not both"));
    }
    if file.relax > MAX_RELAX {
        return Err(bad(source, "relax", file.relax, &format!("must be at most {MAX_RELAX} collisions per particle")));
    }
    let mut sweep_bytes: u64 = 0;
    let analysis = settings(
        source,
        file.modes.clone(),
        file.estimator.clone(),
        (file.fit_window.clone(), file.fit_lags.clone()),
        file.k2_max,
    )?;
    let shells = match file.shells {
        None => granflux_format::DEFAULT_SHELLS,
        Some(v) => granflux_engine::Shells::new(v).map_err(|e| match e {
            granflux_engine::EngineError::InvalidParameter { allowed, .. } => bad(source, "shells", v, &allowed),
            other => CoordinatorError::InvalidSweep(format!("{source}: {other}")),
        })?,
    };
    let verify_fraction = file.verify_fraction.unwrap_or(crate::spot_check::DEFAULT_VERIFY_FRACTION);
    if !(verify_fraction.is_finite() && (0.0..=1.0).contains(&verify_fraction)) {
        return Err(bad(
            source,
            "verify_fraction",
            verify_fraction,
            "must be in [0, 1] (the fraction of jobs re-run on a second worker to check their samples; default 0.02)",
        ));
    }
    // Bytes one stored sample takes with the modes of the sweep's shells.
    let sample_bytes = SAMPLE_BYTES + 16 * granflux_engine::ModeSet::new(shells).vectors().len() as u64;
    if file.scan.is_empty() {
        return Err(bad(source, "scan", "[]", "needs at least one [[scan]] table"));
    }
    let mut points = Vec::new();
    let mut seen = BTreeSet::new();
    let mut n_jobs: u64 = 0;
    for (si, scan) in file.scan.iter().enumerate() {
        let at = |key: &str| format!("scan[{si}].{key}");
        let engine: EngineKind = scan
            .engine
            .parse()
            .map_err(|_| bad(source, &at("engine"), format!("{:?}", scan.engine), "must be \"md\" or \"dsmc\""))?;
        let scan_target = scan.target.as_ref().map(|t| check_target(source, &at("target"), t)).transpose()?;
        let (runs, target, max_runs) = match (scan.seeds, scan_target) {
            (Some(_), Some(_)) => {
                return Err(bad(source, &at("target"), "(given with seeds)", "give seeds or a target, not both"));
            }
            (Some(s), None) => {
                check_seeds(source, &at("seeds"), s)?;
                (s, None, s)
            }
            (None, Some(t)) => (t.min_runs, Some(t), t.max_runs),
            (None, None) => match (file.seeds, file_target) {
                (_, Some(t)) => (t.min_runs, Some(t), t.max_runs),
                (Some(s), None) => (s, None, s),
                (None, None) => {
                    return Err(bad(
                        source,
                        &at("seeds"),
                        "(missing)",
                        "give seeds = N or target = { quantity = ..., rel_error = ... } in the scan or at the top",
                    ));
                }
            },
        };
        let tau = scan.tau.unwrap_or(file.tau);
        nonempty(source, &at("alpha"), scan.alpha.len())?;
        nonempty(source, &at("n"), scan.n.len())?;
        for &a in &scan.alpha {
            if !(a.is_finite() && a > 0.0 && a <= 1.0) {
                return Err(bad(source, &at("alpha"), a, "must be in (0, 1]"));
            }
        }
        for &n in &scan.n {
            if !(2..=10_000_000).contains(&n) {
                return Err(bad(source, &at("n"), n, "must be in [2, 10000000]"));
            }
        }
        // Size of the product before building it.
        let mut count = (scan.alpha.len() as u64).saturating_mul(scan.n.len() as u64);
        let dsmc_lists;
        match engine {
            EngineKind::Md => {
                for (key, given) in [
                    ("f", scan.f.is_some()),
                    ("cells", scan.cells.is_some()),
                    ("fictive_per_cell", scan.fictive_per_cell.is_some()),
                    ("dt", scan.dt.is_some()),
                    ("collisions", scan.collisions.is_some()),
                ] {
                    if given {
                        return Err(bad(source, &at(key), "(given)", "only applies to engine = \"dsmc\""));
                    }
                }
                dsmc_lists = None;
            }
            EngineKind::Dsmc => {
                let f = scan.f.clone().ok_or_else(|| bad(source, &at("f"), "(missing)", "required for dsmc"))?;
                let dt = scan.dt.clone().ok_or_else(|| bad(source, &at("dt"), "(missing)", "required for dsmc"))?;
                nonempty(source, &at("f"), f.len())?;
                nonempty(source, &at("dt"), dt.len())?;
                let cells = match (&scan.cells, &scan.fictive_per_cell) {
                    (Some(c), None) => {
                        nonempty(source, &at("cells"), c.len())?;
                        CellsChoice::Given(c.clone())
                    }
                    (None, Some(t)) => {
                        nonempty(source, &at("fictive_per_cell"), t.len())?;
                        for &x in t {
                            if !(x.is_finite() && x > 0.0) {
                                return Err(bad(source, &at("fictive_per_cell"), x, "must be > 0"));
                            }
                        }
                        CellsChoice::Target(t.clone())
                    }
                    (Some(_), Some(_)) => {
                        return Err(bad(
                            source,
                            &at("cells"),
                            "(given)",
                            "give either cells or fictive_per_cell, not both",
                        ));
                    }
                    (None, None) => {
                        return Err(bad(source, &at("cells"), "(missing)", "dsmc needs cells or fictive_per_cell"));
                    }
                };
                let schemes: Vec<CollisionScheme> = match &scan.collisions {
                    None => vec![CollisionScheme::Paper],
                    Some(list) => {
                        nonempty(source, &at("collisions"), list.len())?;
                        list.iter()
                            .map(|s| {
                                s.parse().map_err(|_| {
                                    bad(source, &at("collisions"), format!("{s:?}"), "must be \"paper\" or \"ntc\"")
                                })
                            })
                            .collect::<Result<_, _>>()?
                    }
                };
                count = count
                    .saturating_mul(f.len() as u64)
                    .saturating_mul(dt.len() as u64)
                    .saturating_mul(cells.len() as u64)
                    .saturating_mul(schemes.len() as u64);
                dsmc_lists = Some((f, dt, cells, schemes));
            }
        }
        n_jobs = n_jobs.saturating_add(count.saturating_mul(max_runs as u64));
        if n_jobs > MAX_JOBS {
            return Err(bad(
                source,
                &format!("scan[{si}]"),
                format!("{n_jobs} jobs so far"),
                &format!(
                    "a sweep may have at most {MAX_JOBS} jobs (points x seeds, or x max_runs under a target); split it or use fewer seeds"
                ),
            ));
        }
        for &alpha in &scan.alpha {
            for &n in &scan.n {
                // MD here; each DSMC variant below sets its parameters.
                let base = RunSpec {
                    engine: EngineChoice::Md,
                    alpha,
                    n: n as usize,
                    density: file.density,
                    tau,
                    sample_interval: file.sample_interval,
                    relax: file.relax,
                    seed: 0,
                    shells,
                };
                let mut variants = Vec::new();
                match &dsmc_lists {
                    None => variants.push((
                        base.clone(),
                        GroupKey {
                            engine,
                            alpha,
                            f: None,
                            cells: None,
                            fictive_per_cell: None,
                            dt: None,
                            scheme: None,
                        },
                    )),
                    Some((fs, dts, cells, schemes)) => {
                        for &f in fs {
                            for &dt in dts {
                                for (m, target) in cells.resolve(f, n as f64) {
                                    if m == 0 {
                                        return Err(bad(source, &at("cells"), m, "must be at least 1"));
                                    }
                                    for &scheme in schemes {
                                        let mut spec = base.clone();
                                        spec.engine =
                                            EngineChoice::Dsmc(DsmcParams { f, cells: m, dt, scheme, force: false });
                                        let group = GroupKey {
                                            engine,
                                            alpha,
                                            f: Some(f),
                                            cells: if target.is_none() { Some(m) } else { None },
                                            fictive_per_cell: target,
                                            dt: Some(dt),
                                            scheme: Some(scheme),
                                        };
                                        variants.push((spec, group));
                                    }
                                }
                            }
                        }
                    }
                }
                for (spec, group) in variants {
                    validate_point(source, si, &spec, file.allow_unstable)?;
                    let samples = spec.plan().n_samples();
                    if samples < MIN_SAMPLES_PER_RUN || samples > limits.max_samples_per_run {
                        return Err(bad(
                            source,
                            "tau",
                            spec.tau,
                            &format!(
                                "gives {samples} samples per run at sample_interval = {}; a run needs {MIN_SAMPLES_PER_RUN} \
                                 to {} samples (the analysis needs {MIN_SAMPLES_PER_RUN}; the coordinator's \
                                 --max-samples-per-run sets the most)",
                                spec.sample_interval, limits.max_samples_per_run
                            ),
                        ));
                    }
                    if let Some(needed) = tau_needed_for_window(&spec, analysis.window)
                        && spec.tau < needed
                    {
                        return Err(bad(
                            source,
                            "tau",
                            spec.tau,
                            &format!(
                                "too short for the fit window at {}: a run needs tau >= {needed:.3} t* \
                                 ({} samples at sample_interval = {}), twice the window's last lag (the \
                                 analysis reaches lags up to half a run); the expected tau0 from theory is {:.3} \
                                 t*",
                                point_label(&spec),
                                (needed / spec.sample_interval).ceil() as u64,
                                spec.sample_interval,
                                expected_tau0(&spec).unwrap_or(f64::NAN)
                            ),
                        ));
                    }
                    let most_runs = target.map_or(runs, |t| t.max_runs);
                    sweep_bytes = sweep_bytes.saturating_add(samples * sample_bytes * u64::from(most_runs));
                    if sweep_bytes > limits.max_sweep_bytes {
                        return Err(bad(
                            source,
                            &format!("scan[{si}]"),
                            format!("{:.1} GiB so far", sweep_bytes as f64 / f64::from(1u32 << 30)),
                            &format!(
                                "a sweep may store at most {:.1} GiB of samples ({sample_bytes} bytes a sample, runs x \
                                 tau / sample_interval, targets at max_runs); split it, or raise the coordinator's \
                                 --max-sweep-gib",
                                limits.max_sweep_bytes as f64 / f64::from(1u32 << 30)
                            ),
                        ));
                    }
                    let key = canonical(&spec);
                    if !seen.insert(key.clone()) {
                        return Err(bad(source, &format!("scan[{si}]"), key, "this point appears twice in the sweep"));
                    }
                    points.push(Point { spec, runs, target, group, analysis });
                }
            }
        }
    }
    Ok(Sweep { name: file.name, seed: file.seed, analysis, verify_fraction, points })
}

enum CellsChoice {
    Given(Vec<u64>),
    Target(Vec<f64>),
}

impl CellsChoice {
    fn len(&self) -> usize {
        match self {
            CellsChoice::Given(v) => v.len(),
            CellsChoice::Target(v) => v.len(),
        }
    }
    /// (M, the target N~_c it came from) for one (f, N).
    fn resolve(&self, f: f64, n: f64) -> Vec<(usize, Option<f64>)> {
        match self {
            CellsChoice::Given(v) => v.iter().map(|&m| (m as usize, None)).collect(),
            CellsChoice::Target(v) => {
                v.iter().map(|&t| (((f * n / t).sqrt().round() as usize).max(1), Some(t))).collect()
            }
        }
    }
}

fn check_seeds(source: &str, key: &str, seeds: u32) -> Result<(), CoordinatorError> {
    if seeds == 0 || seeds > MAX_SEEDS {
        return Err(bad(source, key, seeds, &format!("must be in [1, {MAX_SEEDS}]")));
    }
    Ok(())
}

fn nonempty(source: &str, key: &str, len: usize) -> Result<(), CoordinatorError> {
    if len == 0 {
        return Err(bad(source, key, "[]", "must list at least one value"));
    }
    Ok(())
}

fn validate_point(source: &str, scan: usize, spec: &RunSpec, allow_unstable: bool) -> Result<(), CoordinatorError> {
    let name_key = |name: &str| match name {
        "tau" | "sample-interval" | "relax" | "density" => name.replace('-', "_"),
        other => format!("scan[{scan}].{}", other.replace('-', "_")),
    };
    let map = |e: granflux_engine::EngineError| match e {
        granflux_engine::EngineError::InvalidParameter { name, value, allowed } => {
            let allowed = allowed.replace("allow unstable sizes explicitly", "set allow_unstable = true");
            bad(source, &name_key(name), value, &format!("{allowed} (at {})", canonical(spec)))
        }
        other => CoordinatorError::InvalidSweep(format!("{source}: {other}")),
    };
    spec.validate(allow_unstable).map_err(map)?;
    // DSMC limits (f, cells, dt) live in the engine's configuration check.
    if let Some(d) = spec.engine.dsmc() {
        let cfg = granflux_engine::dsmc::DsmcConfig::new(
            spec.n,
            spec.density,
            spec.alpha,
            spec.omega0(),
            0,
            d.f,
            d.cells,
            d.dt,
            d.scheme,
        );
        cfg.map_err(map)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use granflux_analysis::pipeline::{Estimator, Modes};

    const BASE: &str = r#"
name = "t"
tau = 20.0
seeds = 2
seed = 5
"#;

    fn parse(extra: &str) -> Result<Sweep, CoordinatorError> {
        parse_sweep(&format!("{BASE}{extra}"), "t.toml")
    }

    fn err(extra: &str) -> String {
        parse(extra).unwrap_err().to_string()
    }

    #[test]
    fn expands_products_and_derives_cells() {
        let s = parse(
            r#"
[[scan]]
engine = "md"
alpha = [0.8, 0.9]
n = [100, 200]

[[scan]]
engine = "dsmc"
alpha = [0.8]
n = [1000, 2000]
f = [10.0]
fictive_per_cell = [25.0]
dt = [0.02]
collisions = ["paper", "ntc"]
"#,
        )
        .unwrap();
        assert_eq!(s.points.len(), 4 + 4);
        assert_eq!(s.n_jobs(), 16);
        let d: Vec<_> = s.points.iter().filter_map(|p| p.spec.engine.dsmc().copied()).collect();
        // M = round(sqrt(10 * 1000 / 25)) = 20; sqrt(20000 / 25) = 28.28 -> 28.
        assert_eq!(d[0].cells, 20);
        assert_eq!(d[2].cells, 28);
        // Same group for both N.
        assert_eq!(s.points[4].group, s.points[6].group);
        assert_ne!(s.points[4].group, s.points[5].group);
    }

    #[test]
    fn seeds_are_deterministic_and_distinct() {
        let s = parse("[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [100, 200]\n").unwrap();
        let a = job_seed(5, &s.points[0].spec, 0);
        assert_eq!(a, job_seed(5, &s.points[0].spec, 0));
        assert_ne!(a, job_seed(5, &s.points[0].spec, 1));
        assert_ne!(a, job_seed(6, &s.points[0].spec, 0));
        assert_ne!(a, job_seed(5, &s.points[1].spec, 0));
    }

    #[test]
    fn a_toml_error_is_one_line_with_its_place_and_seeds_with_a_target_are_refused() {
        let e = parse_sweep("name = \"t\"\ntau = 10.0\nseeds = [2\n", "t.toml").unwrap_err().to_string();
        assert!(!e.contains('\n'), "{e}");
        assert!(e.starts_with("t.toml: line 3, column "), "{e}");
        let e = parse_sweep("name = \"t\"\ntau = 10.0\nsedes = 2\n", "t.toml").unwrap_err().to_string();
        assert!(!e.contains('\n') && e.contains("line 3, column 1") && e.contains("sedes"), "{e}");
        let both = format!(
            "{BASE}target = {{ quantity = \"c\", abs_error = 0.1, max_runs = 8 }}\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n"
        );
        let e = parse_sweep(&both, "t.toml").unwrap_err().to_string();
        assert!(e.contains("give seeds or a target at the top, not both"), "{e}");
    }

    #[test]
    fn a_group_key_reads_back_from_its_text() {
        let sweep = parse_sweep(
            &format!(
                "{BASE}[[scan]]\nengine = \"dsmc\"\nalpha = [0.8]\nn = [500]\nf = [10.0]\nfictive_per_cell = [25.0]\ndt = [0.02]\n\
                 [[scan]]\nengine = \"dsmc\"\nalpha = [0.9]\nn = [500]\nf = [1.5]\ncells = [4]\ndt = [0.01]\ncollisions = [\"ntc\"]\n"
            ),
            "g.toml",
        )
        .unwrap();
        let md = GroupKey {
            engine: EngineKind::Md,
            alpha: 0.95,
            f: None,
            cells: None,
            fictive_per_cell: None,
            dt: None,
            scheme: None,
        };
        for key in sweep.points.iter().map(|p| p.group.clone()).chain([md]) {
            let back: GroupKey = key.text().parse().unwrap();
            assert_eq!(back, key, "{}", key.text());
        }
        for bad in
            ["", "alpha=0.8", "engine=md", "engine=md alpha=x", "engine=md alpha=0.8 spin=1", "engine=lbm alpha=1"]
        {
            assert!(bad.parse::<GroupKey>().is_err(), "{bad:?} parsed");
        }
    }

    #[test]
    fn runs_too_short_to_analyse_or_too_big_to_store_are_refused_at_submission() {
        let md = "[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n";
        let sweep = |head: &str| format!("name = \"b\"\nseeds = 2\n{head}\n{md}");
        let err = |head: &str| parse_sweep(&sweep(head), "b.toml").unwrap_err().to_string();
        // tau = 0.5 at 0.1: 5 samples, fewer than the analysis can ever use.
        let e = err("tau = 0.5");
        assert!(e.contains("tau = 0.5: gives 5 samples per run") && e.contains("needs 8"), "{e}");
        // The smallest analysable run is accepted.
        assert!(parse_sweep(&sweep("tau = 0.8"), "b.toml").is_ok());
        // tau = 1e12 and sample_interval = 1e-9 ask for far too many samples.
        assert!(err("tau = 1e12").contains("--max-samples-per-run"));
        assert!(
            err("tau = 10.0\nsample_interval = 1e-9").contains("1e10 samples per run")
                || err("tau = 10.0\nsample_interval = 1e-9").contains("10000000000 samples per run")
        );
        // relax = 1e15 collisions per particle.
        let e = err("tau = 10.0\nrelax = 1e15");
        assert!(e.contains("relax = 1000000000000000: must be at most 100000"), "{e}");
        // 2 runs x 1.5e6 samples x 64 B = 0.18 GiB: over a 0.1 GiB limit, under the default.
        let big = sweep("tau = 150000.0");
        assert!(parse_sweep(&big, "b.toml").is_ok());
        let small = SweepLimits { max_sweep_bytes: 100 << 20, ..SweepLimits::default() };
        let e = parse_sweep_limited(&big, "b.toml", &small).unwrap_err().to_string();
        assert!(e.contains("scan[0] = 0.2 GiB so far") && e.contains("--max-sweep-gib"), "{e}");
        // A coordinator can raise the per-run limit for a user who needs it.
        let long = sweep("tau = 300000.0");
        assert!(parse_sweep(&long, "b.toml").is_err());
        let raised = SweepLimits { max_samples_per_run: 4_000_000, ..SweepLimits::default() };
        assert!(parse_sweep_limited(&long, "b.toml", &raised).is_ok());
    }

    /// A run must reach the end of the fit window: at alpha = 0.8, N = 1000
    /// theory expects tau0 = 1.646 t*, the default window ends at tau0 ln 5
    /// = 2.65 t*, so a run needs 5.297 t*; a fit_lags window ending at 4 t*
    /// needs 8 t*.
    #[test]
    fn runs_too_short_for_the_fit_window_are_refused_naming_the_length_needed() {
        let sweep = |head: &str| {
            format!("name = \"w\"\nseeds = 2\n{head}\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [1000]\n")
        };
        let e = parse_sweep(&sweep("tau = 5.0"), "w.toml").unwrap_err().to_string();
        assert!(e.contains("w.toml: tau = 5: too short for the fit window at md alpha=0.8 n=1000"), "{e}");
        assert!(e.contains("tau >= 5.297 t* (53 samples at sample_interval = 0.1)"), "{e}");
        assert!(e.contains("expected tau0 from theory is 1.646 t*"), "{e}");
        assert!(parse_sweep(&sweep("tau = 5.4"), "w.toml").is_ok());
        let e = parse_sweep(&sweep("tau = 7.0\nfit_lags = \"1:4\""), "w.toml").unwrap_err().to_string();
        assert!(e.contains("tau >= 8.000 t*"), "{e}");
        assert!(parse_sweep(&sweep("tau = 8.0\nfit_lags = \"1:4\""), "w.toml").is_ok());
        // A wider window (down to 0.05 C(0)) needs longer runs.
        let e = parse_sweep(&sweep("tau = 8.0\nfit_window = \"0.8:0.05\""), "w.toml").unwrap_err().to_string();
        assert!(e.contains("tau >= 9.859 t*"), "{e}");
    }

    /// The sweep files shipped in examples/ pass every check of submission
    /// (the fit-window length among them).
    #[test]
    fn every_example_sweep_is_accepted() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
        let mut checked = 0;
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            let path = e.path();
            if path.extension().is_some_and(|x| x == "toml") {
                let text = std::fs::read_to_string(&path).unwrap();
                if let Err(e) = parse_sweep(&text, &path.display().to_string()) {
                    panic!("{e}");
                }
                checked += 1;
            }
        }
        assert!(checked >= 10, "{checked} example sweeps");
    }

    #[test]
    fn bad_sweeps_name_the_key_and_value() {
        let md = |body: &str| format!("[[scan]]\nengine = \"md\"\n{body}");
        let cases: Vec<(String, &str)> = vec![
            (md("alpha = [0.8]\nn = [100]\nbogus = 1\n"), "bogus"),
            (md("alpha = \"x\"\nn = [100]\n"), "alpha"),
            (md("alpha = []\nn = [100]\n"), "scan[0].alpha = []"),
            (md("alpha = [1.5]\nn = [100]\n"), "scan[0].alpha = 1.5"),
            (md("alpha = [0.8]\nn = [1]\n"), "scan[0].n = 1"),
            (md("alpha = [0.8]\nn = [5000]\n"), "shear stability"),
            (md("alpha = [0.8, 0.8]\nn = [100]\n"), "appears twice"),
            (md("alpha = [0.8]\nn = [100]\nf = [10.0]\n"), "scan[0].f"),
            (md("alpha = [0.8]\nn = [100]\nseeds = 0\n"), "scan[0].seeds = 0"),
            ("[[scan]]\nengine = \"lattice\"\nalpha = [0.8]\nn = [100]\n".into(), "\"lattice\""),
            ("[[scan]]\nengine = \"dsmc\"\nalpha = [0.8]\nn = [100]\nf = [10.0]\ndt = [0.02]\n".into(), "cells"),
            ("[[scan]]\nengine = \"dsmc\"\nalpha = [0.8]\nn = [1000]\nf = [0.5]\ncells = [20]\ndt = [0.02]\n".into(), "f = 0.5"),
            ("[[scan]]\nengine = \"dsmc\"\nalpha = [0.8]\nn = [1000]\nf = [10.0]\ncells = [20]\ndt = [0.5]\n".into(), "dt = 0.5"),
            (
                "[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [100]\nseeds = 10000\n[[scan]]\nengine = \"md\"\nalpha = [0.81,0.82,0.83,0.84,0.85,0.86,0.87,0.88,0.89,0.9,0.91]\nn = [100]\nseeds = 10000\n".into(),
                "at most 100000 jobs",
            ),
        ];
        for (body, needle) in cases {
            let e = err(&body);
            assert!(e.contains(needle), "expected `{needle}` in: {e}\n--- for:\n{body}");
        }
        assert!(
            parse_sweep("name = \"x\"\ntau = 1.0\nseeds = 1\nscan = []\n", "e.toml")
                .unwrap_err()
                .to_string()
                .contains("scan")
        );
        assert!(parse_sweep("tau = 1.0\nseeds = 1\n", "e.toml").unwrap_err().to_string().contains("name"));
    }

    #[test]
    fn verify_fraction_defaults_small_and_is_validated() {
        let scan = "[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [100]\n";
        assert_eq!(parse(scan).unwrap().verify_fraction, crate::spot_check::DEFAULT_VERIFY_FRACTION);
        assert_eq!(parse(&format!("verify_fraction = 0\n{scan}")).unwrap().verify_fraction, 0.0);
        assert_eq!(parse(&format!("verify_fraction = 1.0\n{scan}")).unwrap().verify_fraction, 1.0);
        for (value, shown) in [("1.5", "1.5"), ("-0.01", "-0.01"), ("nan", "NaN"), ("inf", "inf")] {
            let e = err(&format!("verify_fraction = {value}\n{scan}"));
            assert!(e.contains(&format!("verify_fraction = {shown}: must be in [0, 1]")), "{e}");
        }
        assert!(err(&format!("verify_fraction = \"all\"\n{scan}")).contains("verify_fraction"));
    }

    #[test]
    fn analysis_settings_default_to_both_modes_and_are_validated() {
        let scan = "[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [100]\n";
        let s = parse(scan).unwrap();
        assert_eq!(s.analysis, AnalysisSettings::default());
        assert_eq!(s.analysis.modes, Modes::Both);
        assert_eq!(s.points[0].analysis, s.analysis);
        let s = parse(&format!("modes = \"x\"\nestimator = \"integral\"\nfit_window = \"0.9:0.1\"\n{scan}")).unwrap();
        assert_eq!(s.analysis.modes, Modes::X);
        assert_eq!(s.analysis.estimator, Estimator::Integral);
        assert_eq!(s.analysis.window, FitWindow::Fractions { upper: 0.9, lower: 0.1 });
        let s = parse(&format!("fit_lags = \"1:5\"\nk2_max = 6.5\n{scan}")).unwrap();
        assert_eq!(s.analysis.window, FitWindow::Lags { start: 1.0, end: 5.0 });
        assert_eq!(s.analysis.k2_max, 6.5);
        // Round trip through the stored JSON.
        for a in [s.analysis, AnalysisSettings::default(), AnalysisSettings::legacy()] {
            assert_eq!(AnalysisSettings::from_json(&a.to_json(), "stored").unwrap(), a);
        }
        // Bad values name the key, the value and what is allowed.
        for (line, needles) in [
            ("modes = \"y\"", ["modes = \"y\"", "\"both\"", "\"x\""]),
            ("estimator = \"median\"", ["estimator = \"median\"", "\"fit\"", "\"integral\""]),
            ("fit_window = \"0.2:0.8\"", ["fit_window = \"0.2:0.8\"", "UPPER:LOWER", "0 < LOWER < UPPER"]),
            ("fit_window = \"wide\"", ["fit_window = \"wide\"", "UPPER:LOWER", "e.g."]),
            ("fit_lags = \"5:1\"", ["fit_lags = \"5:1\"", "START:END", "START < END"]),
            ("fit_lags = \"1:5\"\nfit_window = \"0.8:0.2\"", ["fit_lags", "not both", "fit_window"]),
            ("modes = 2", ["modes", "string", ""]),
            ("k2_max = 0.0", ["k2_max = 0", "> 0", "k~^2"]),
            ("k2_max = 1e3", ["k2_max = 1000", "at most 100", "k~^2"]),
        ] {
            let e = err(&format!("{line}\n{scan}"));
            for n in needles {
                assert!(e.contains(n), "expected `{n}` in: {e}");
            }
        }
        // Settings do not enter a job's seed: the same runs serve any analysis.
        let a = parse(scan).unwrap();
        let b = parse(&format!("modes = \"x\"\nestimator = \"raw\"\n{scan}")).unwrap();
        assert_eq!(job_seed(5, &a.points[0].spec, 3), job_seed(5, &b.points[0].spec, 3));
        assert_eq!(canonical(&a.points[0].spec), canonical(&b.points[0].spec));
    }

    #[test]
    fn allow_unstable_is_explicit() {
        let scan = "[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [5000]\n";
        assert!(err(scan).contains("set allow_unstable = true"));
        let s = parse(&format!("allow_unstable = true\n{scan}")).unwrap();
        assert_eq!(s.points.len(), 1);
    }

    mod fuzz {
        //! Property-based fuzzing of the sweep parser: arbitrary text and
        //! mutated valid files never panic; whatever is accepted obeys the
        //! limits.
        use super::super::*;
        use proptest::prelude::*;

        /// The fixed proptest seed of this block (granflux_testkit's policy).
        const SEED: u64 = 0x7377_6565;

        const VALID: &str = "name = \"f\"\ntau = 10.0\nseeds = 2\n[[scan]]\nengine = \"dsmc\"\nalpha = [0.8]\nn = [1000]\nf = [10.0]\ncells = [20]\ndt = [0.02]\n";

        proptest! {
            #![proptest_config(granflux_testkit::proptest_config(512, SEED))]
            #[test]
            fn arbitrary_text_never_panics(text in "\\PC{0,400}") {
                let _ = parse_sweep(&text, "fuzz.toml");
            }

            #[test]
            fn mutated_valid_files_never_panic(pos in 0usize..200, byte in any::<u8>(), cut in 0usize..200) {
                let mut bytes = VALID.as_bytes().to_vec();
                let p = pos % bytes.len();
                bytes[p] = byte;
                bytes.truncate(bytes.len() - cut % bytes.len());
                if let Ok(text) = String::from_utf8(bytes)
                    && let Ok(sweep) = parse_sweep(&text, "fuzz.toml")
                {
                    prop_assert!(sweep.n_jobs() <= MAX_JOBS);
                    for p in &sweep.points {
                        prop_assert!(p.spec.alpha > 0.0 && p.spec.alpha <= 1.0);
                        prop_assert!(p.spec.tau > 0.0 && p.runs >= 1);
                    }
                }
            }

            #[test]
            fn numbers_anywhere_never_panic(alpha in any::<f64>(), n in any::<u64>(), f in any::<f64>(), dt in any::<f64>(), cells in any::<u64>(), seeds in any::<u32>()) {
                let text = format!("name = \"f\"\ntau = 10.0\nseeds = {seeds}\n[[scan]]\nengine = \"dsmc\"\nalpha = [{alpha:?}]\nn = [{n}]\nf = [{f:?}]\ncells = [{cells}]\ndt = [{dt:?}]\n");
                let _ = parse_sweep(&text, "fuzz.toml");
            }
        }
    }
}
