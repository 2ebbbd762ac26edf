//! The Parquet side of the data directory, and the aggregation over it.
//! Blocking functions: the service calls them on blocking threads.
//!
//! - `chunks/a{attempt}/{seq:08}.parquet`: one file per accepted chunk,
//!   written under a temporary name and renamed, recorded in SQLite after.
//! - `runs/sweep-{sweep}/job-{job}.parquet`: a finished job's whole time
//!   series with the run's full metadata, assembled from its chunks in
//!   sequence order; the same layout and values `granflux simulate --out`
//!   writes.

use std::collections::BTreeMap;
use std::path::Path;

use granflux_analysis::extrapolate::{SizePoint, extrapolate};
use granflux_analysis::jackknife::Estimate;
use granflux_analysis::pipeline::{AnalysisConfig, Estimator, PointAnalysis, RunSeries, analyze_point};
use granflux_analysis::report::PointReport;
use granflux_analysis::transport::PointParams;
use granflux_engine::Sample;
use granflux_format::{RunSpec, TimeSeries, TimeSeriesWriter, read_timeseries};
use serde_json::{Value, json};

use crate::CoordinatorError;
use crate::ids::{AttemptId, JobId, SweepId};
use crate::store::ChunkRow;
use crate::sweep::AnalysisSettings;

/// Writes one chunk file; returns its path relative to `dir`.
pub fn write_chunk(dir: &Path, attempt: AttemptId, seq: u64, samples: &[Sample]) -> Result<String, CoordinatorError> {
    let rel = format!("chunks/a{attempt}/{seq:08}.parquet");
    let path = dir.join(&rel);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| CoordinatorError::Storage(format!("{}: {e}", parent.display())))?;
    }
    let mut meta = BTreeMap::new();
    meta.insert("attempt".to_string(), attempt.to_string());
    meta.insert("seq".to_string(), seq.to_string());
    let mut w = TimeSeriesWriter::create(&path, &meta)?;
    for s in samples {
        w.push(s)?;
    }
    w.finish()?;
    Ok(rel)
}

fn push_all(w: &mut TimeSeriesWriter, ts: &TimeSeries) -> Result<(), CoordinatorError> {
    for k in 0..ts.len() {
        w.push(&ts.sample(k))?;
    }
    Ok(())
}

/// A job's run file as assembled.
#[derive(Debug, Clone, PartialEq)]
pub struct AssembledRun {
    /// Relative to the data directory.
    pub path: String,
    /// Mean T_g / T0 over the samples.
    pub temperature_mean: f64,
    /// Samples.
    pub samples: u64,
    /// SHA-256 of the file (lowercase hex), stored with the job.
    pub sha256: String,
}

/// Assembles a finished attempt's chunks into the job's run file, placed
/// with create-new semantics ([`crate::integrity::place_new`]: a stored run
/// file is never replaced by other contents).
pub fn assemble_run(
    dir: &Path,
    sweep: SweepId,
    job: JobId,
    chunks: &[ChunkRow],
    meta: &BTreeMap<String, String>,
) -> Result<AssembledRun, CoordinatorError> {
    let rel = format!("runs/sweep-{sweep}/job-{job}.parquet");
    let path = dir.join(&rel);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| CoordinatorError::Storage(format!("{}: {e}", parent.display())))?;
    }
    let tmp = dir.join(format!("runs/sweep-{sweep}/.job-{job}.assembling.parquet"));
    let mut w = TimeSeriesWriter::create(&tmp, meta)?;
    let (mut t_sum, mut rows) = (0.0, 0u64);
    for (k, c) in chunks.iter().enumerate() {
        if c.seq != k as u64 || c.first_sample != rows {
            return Err(CoordinatorError::Storage(format!(
                "job {job}: chunk {} (first sample {}) does not continue {rows} stored samples",
                c.seq, c.first_sample
            )));
        }
        let ts = read_timeseries(&dir.join(&c.path))?;
        t_sum += ts.temperature.iter().sum::<f64>();
        rows += ts.tau.len() as u64;
        push_all(&mut w, &ts)?;
    }
    w.finish()?;
    let sha256 = crate::integrity::place_new(&tmp, &path)?;
    Ok(AssembledRun {
        path: rel,
        temperature_mean: if rows > 0 { t_sum / rows as f64 } else { f64::NAN },
        samples: rows,
        sha256,
    })
}

/// Writes `bytes` to `dir/rel` atomically (`granflux_format::atomic`), so a
/// crash leaves the old file or the new one, never a torn one.
pub fn write_atomic(dir: &Path, rel: &str, bytes: &[u8]) -> Result<(), CoordinatorError> {
    let path = dir.join(rel);
    let io = |e: std::io::Error| CoordinatorError::Storage(format!("{}: {e}", path.display()));
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(io)?;
    }
    granflux_format::atomic::write(&path, bytes).map_err(io)
}

/// Removes files given relative to `dir`, and their directories once empty.
pub fn remove_files(dir: &Path, rels: &[String]) {
    for rel in rels {
        let path = dir.join(rel);
        let _ = std::fs::remove_file(&path);
        if let Some(parent) = path.parent() {
            let _ = std::fs::remove_dir(parent);
        }
    }
}

/// Removes every file under `dir/sub` whose relative path is not in `keep`
/// (start-up cleanup of superseded chunks and checkpoints).
pub fn remove_unreferenced(dir: &Path, sub: &str, keep: &std::collections::HashSet<String>) {
    fn walk(dir: &Path, at: &Path, keep: &std::collections::HashSet<String>) {
        let Ok(entries) = std::fs::read_dir(at) else { return };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(dir, &p, keep);
                let _ = std::fs::remove_dir(&p);
            } else if let Ok(rel) = p.strip_prefix(dir)
                && !keep.contains(&rel.to_string_lossy().to_string())
            {
                let _ = std::fs::remove_file(&p);
            }
        }
    }
    let root = dir.join(sub);
    walk(dir, &root, keep);
    let _ = std::fs::create_dir_all(&root);
}

/// Removes an attempt's chunk directory (after its run file is recorded).
pub fn remove_chunks(dir: &Path, attempt: AttemptId) {
    let _ = std::fs::remove_dir_all(dir.join(format!("chunks/a{attempt}")));
}

/// Analyses one point from its run files; the JSON has the fields of
/// `granflux analyze --json` plus the correlation (`lag_tau`, `c_lag`,
/// `c_lag_err`, `n_pairs`) and the settings used (`modes`, `estimator`,
/// `fit_window`).
pub fn analyze_runs(
    dir: &Path,
    spec: &RunSpec,
    settings: &AnalysisSettings,
    run_paths: &[String],
) -> Result<Value, CoordinatorError> {
    let series: Vec<TimeSeries> = run_paths.iter().map(|p| read_timeseries(&dir.join(p))).collect::<Result<_, _>>()?;
    let runs: Vec<RunSeries<'_>> = series
        .iter()
        .map(|t| RunSeries {
            w_re: &t.w_re,
            w_im: &t.w_im,
            wy_re: &t.wy_re,
            wy_im: &t.wy_im,
            temperature: &t.temperature,
        })
        .collect();
    let params = PointParams::new(spec.n, spec.density, spec.omega0())
        .map_err(|e| CoordinatorError::InvalidData(e.to_string()))?;
    let mut cfg = AnalysisConfig::new(spec.sample_interval, params);
    cfg.modes = settings.modes;
    cfg.estimator = settings.estimator;
    cfg.window = settings.window;
    let a = analyze_point(&runs, &cfg).map_err(|e| CoordinatorError::InvalidData(format!("analysis: {e}")))?;
    Ok(point_json(&a, &cfg, spec))
}

/// The stored analysis of a point: its [`PointReport`] (the same record
/// `granflux analyze --json` prints) and the correlation itself.
fn point_json(a: &PointAnalysis, cfg: &AnalysisConfig, spec: &RunSpec) -> Value {
    let mut v = serde_json::to_value(PointReport::new(a, cfg, spec.alpha)).expect("a report serialises");
    v["lag_tau"] = json!((0..a.correlation.len()).map(|l| l as f64 * cfg.sample_interval).collect::<Vec<_>>());
    v["c_lag"] = json!(a.correlation);
    v["c_lag_err"] = json!(a.correlation_err);
    v["n_pairs"] = json!(a.n_pairs);
    v
}

/// The analysis-JSON keys of one estimator's (nu~, nu~', their covariance).
pub fn route_keys(estimator: Estimator) -> (&'static str, &'static str, &'static str) {
    match estimator {
        Estimator::Fit => ("nu_tilde", "nu_tilde_prime", "cov_nu_tilde_nu_tilde_prime"),
        Estimator::Raw => ("nu_tilde", "nu_tilde_prime_raw", "cov_nu_tilde_nu_tilde_prime_raw"),
        Estimator::Integral => ("nu_tilde_int", "nu_tilde_prime_int", "cov_nu_tilde_nu_tilde_prime_int"),
    }
}

/// The N -> infinity fit of one group from its points' (N, analysis), by
/// the estimator the points were analysed with (they must agree), with the
/// other routes beside it: `c_inf` is the chosen estimator's, `c_inf_paper`
/// always the paper's (fitted C(0)), and `c_inf_{fit,raw,integral}` each
/// route's (null where a point lacks that route, e.g. stored by an older
/// granflux).
pub fn extrapolate_group(points: &[(usize, &Value)]) -> Result<Value, CoordinatorError> {
    let text = |a: &Value, k: &str| a.get(k).and_then(Value::as_str).map(str::to_string);
    // Points stored before the settings were recorded used the fitted C(0).
    let estimators: Vec<String> = points.iter().map(|(_, a)| text(a, "estimator").unwrap_or("fit".into())).collect();
    if let Some(other) = estimators.iter().find(|e| **e != estimators[0]) {
        return Err(CoordinatorError::InvalidData(format!(
            "extrapolation: points analysed with different estimators ({} and {other})",
            estimators[0]
        )));
    }
    let estimator = Estimator::parse(&estimators[0]).ok_or_else(|| {
        CoordinatorError::InvalidData(format!("extrapolation: unknown estimator {:?}", estimators[0]))
    })?;
    let route = |e: Estimator| -> Result<granflux_analysis::extrapolate::Extrapolation, CoordinatorError> {
        let (nu, nup, cov) = route_keys(e);
        let get = |v: &Value, k: &str| v.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
        let sizes: Vec<SizePoint> = points
            .iter()
            .map(|(n, a)| SizePoint {
                n_particles: *n as f64,
                nu_tilde: Estimate { value: get(a, nu), err: get(a, &format!("{nu}_err")) },
                nu_tilde_prime: Estimate { value: get(a, nup), err: get(a, &format!("{nup}_err")) },
                cov: a.get(cov).and_then(Value::as_f64),
            })
            .collect();
        extrapolate(&sizes).map_err(|e| CoordinatorError::InvalidData(format!("extrapolation: {e}")))
    };
    let x = route(estimator)?;
    let mut v = json!({
        "n_points": points.len(),
        "n_values": points.iter().map(|(n, _)| *n as f64).collect::<Vec<_>>(),
        "estimator": estimator.name(),
        "modes": text(points[0].1, "modes"),
        "fit_window": text(points[0].1, "fit_window"),
        "nu_tilde_inf": x.nu_tilde.intercept.value,
        "nu_tilde_inf_err": x.nu_tilde.intercept.err,
        "nu_tilde_slope": x.nu_tilde.slope.value,
        "nu_tilde_slope_err": x.nu_tilde.slope.err,
        "nu_tilde_chi2_per_dof": x.nu_tilde.chi2_per_dof(),
        "nu_tilde_prime_inf": x.nu_tilde_prime.intercept.value,
        "nu_tilde_prime_inf_err": x.nu_tilde_prime.intercept.err,
        "nu_tilde_prime_slope": x.nu_tilde_prime.slope.value,
        "nu_tilde_prime_slope_err": x.nu_tilde_prime.slope.err,
        "nu_tilde_prime_chi2_per_dof": x.nu_tilde_prime.chi2_per_dof(),
        "c_inf": x.c_inf.value,
        "c_inf_err": x.c_inf.err,
        "cov_intercepts": x.cov_intercepts,
    });
    for e in [Estimator::Fit, Estimator::Raw, Estimator::Integral] {
        let (c, err, nu, nu_err) = match route(e) {
            Ok(r) => (
                json!(r.c_inf.value),
                json!(r.c_inf.err),
                json!(r.nu_tilde.intercept.value),
                json!(r.nu_tilde.intercept.err),
            ),
            Err(_) => (Value::Null, Value::Null, Value::Null, Value::Null),
        };
        if e == Estimator::Fit {
            v["c_inf_paper"] = c.clone();
            v["c_inf_paper_err"] = err.clone();
        }
        v[format!("c_inf_{}", e.name())] = c;
        v[format!("c_inf_{}_err", e.name())] = err;
        v[format!("nu_tilde_inf_{}", e.name())] = nu;
        v[format!("nu_tilde_inf_{}_err", e.name())] = nu_err;
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A point whose routes lie on exact lines in 1/N: the fit route's
    /// nu~' / nu~ -> 1.2 and the integral route's -> 1.0 at N -> infinity.
    fn point(n: usize, estimator: &str) -> Value {
        let x = 1.0 / n as f64;
        json!({
            "estimator": estimator, "modes": "both", "fit_window": "0.8:0.2",
            "nu_tilde": 0.2 - 10.0 * x, "nu_tilde_err": 0.001,
            "nu_tilde_prime": 0.24 + 20.0 * x, "nu_tilde_prime_err": 0.001,
            "nu_tilde_int": 0.18 - 30.0 * x, "nu_tilde_int_err": 0.001,
            "nu_tilde_prime_int": 0.18 + 5.0 * x, "nu_tilde_prime_int_err": 0.001,
        })
    }

    #[test]
    fn extrapolation_follows_the_points_estimator_and_keeps_the_papers_beside_it() {
        let pts = [point(1000, "integral"), point(2000, "integral"), point(3000, "integral")];
        let pairs: Vec<(usize, &Value)> = [1000, 2000, 3000].into_iter().zip(&pts).collect();
        let v = extrapolate_group(&pairs).unwrap();
        let f = |k: &str| v[k].as_f64().unwrap();
        assert_eq!(v["estimator"], "integral");
        assert_eq!(v["modes"], "both");
        assert!((f("c_inf") - 1.0).abs() < 1e-9, "{v}");
        assert!((f("c_inf_paper") - 1.2).abs() < 1e-9, "{v}");
        assert_eq!(f("c_inf_integral"), f("c_inf"));
        assert_eq!(f("c_inf_fit"), f("c_inf_paper"));
        // The raw route needs nu_tilde_prime_raw, which these points lack.
        assert!(v["c_inf_raw"].is_null());
        // Points analysed with different estimators do not mix.
        let mixed = [point(1000, "integral"), point(2000, "fit")];
        let pairs: Vec<(usize, &Value)> = [1000, 2000].into_iter().zip(&mixed).collect();
        let e = extrapolate_group(&pairs).unwrap_err().to_string();
        assert!(e.contains("different estimators") && e.contains("integral") && e.contains("fit"), "{e}");
    }
}
