//! The Parquet side of the data directory, and the aggregation over it.
//! Blocking functions: the service calls them on blocking threads.
//!
//! - `chunks/a{attempt}/{seq:08}.parquet`: one file per accepted chunk,
//!   written under a temporary name and renamed, recorded in SQLite after.
//! - `runs/sweep-{sweep}/job-{job}.parquet`: a finished job's whole time
//!   series with the run's full metadata, assembled from its chunks in
//!   sequence order; the same layout and values `granflux simulate --out`
//!   writes. A job whose earlier run was quarantined (a spot check
//!   disagreed) stores its next run as `job-{job}-a{attempt}.parquet`,
//!   beside the quarantined file, which is never overwritten.

use std::collections::BTreeMap;
use std::path::Path;

use granflux_analysis::klimit::{KLimit, k_limit, route_points, series_limits};
use granflux_analysis::pipeline::{AnalysisConfig, Estimator, PointAnalysis, RunSeries, analyze_point};
use granflux_analysis::report::{ExtrapolationReport, PointRecord, PointReport, ShellRecord};
use granflux_analysis::transport::PointParams;
use granflux_engine::{Sample, Shells};
use granflux_format::{RunSpec, TimeSeries, TimeSeriesWriter, read_timeseries};

use crate::CoordinatorError;
use crate::ids::{AttemptId, JobId, SweepId};
use crate::record::GroupKLimit;
use crate::store::ChunkRow;
use crate::sweep::AnalysisSettings;
use crate::target::ShellAnalyses;

/// Writes one chunk file; returns its path relative to `dir`.
pub(crate) fn write_chunk(
    dir: &Path,
    attempt: AttemptId,
    seq: u64,
    shells: Shells,
    samples: &[Sample],
) -> Result<String, CoordinatorError> {
    let rel = format!("chunks/a{attempt}/{seq:08}.parquet");
    let path = dir.join(&rel);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| CoordinatorError::Storage(format!("{}: {e}", parent.display())))?;
    }
    let mut meta = BTreeMap::new();
    meta.insert("attempt".to_string(), attempt.to_string());
    meta.insert("seq".to_string(), seq.to_string());
    if shells != Shells::ONE {
        meta.insert("shells".to_string(), shells.get().to_string());
    }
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
pub(crate) struct AssembledRun {
    /// Relative to the data directory.
    pub path: String,
    /// Mean T_g / T0 over the samples.
    pub temperature_mean: f64,
    /// Samples.
    pub samples: u64,
    /// SHA-256 of the file (lowercase hex), stored with the job.
    pub sha256: String,
    /// The digest ([`granflux_proto::wire::SampleDigest`]) of the samples
    /// from index `digest_from` on, as read back from the stored chunks.
    pub samples_digest: [u8; granflux_proto::wire::SAMPLES_DIGEST_BYTES],
    /// The digest of every sample of the run (what spot checks compare).
    pub run_digest: [u8; granflux_proto::wire::SAMPLES_DIGEST_BYTES],
}

/// Reads an attempt's stored chunks in order, checking that they continue
/// one another and hold the rows recorded, and hands each to `each` with
/// the index of its first sample. Returns the samples read.
fn read_chunks(
    dir: &Path,
    job: JobId,
    chunks: &[ChunkRow],
    mut each: impl FnMut(u64, &TimeSeries) -> Result<(), CoordinatorError>,
) -> Result<u64, CoordinatorError> {
    let mut rows = 0u64;
    for (k, c) in chunks.iter().enumerate() {
        if c.seq != k as u64 || c.first_sample != rows {
            return Err(CoordinatorError::Storage(format!(
                "job {job}: chunk {} (first sample {}) does not continue {rows} stored samples",
                c.seq, c.first_sample
            )));
        }
        let ts = read_timeseries(&dir.join(&c.path))?;
        if ts.tau.len() as u64 != c.rows {
            return Err(CoordinatorError::Corrupt(format!(
                "job {job}: chunk file {} holds {} samples, {} were recorded",
                c.path,
                ts.tau.len(),
                c.rows
            )));
        }
        each(rows, &ts)?;
        rows += ts.tau.len() as u64;
    }
    Ok(rows)
}

/// The path of a job's run file: `job-{job}.parquet`, or, for a job whose
/// earlier run was quarantined (its file stays in place), one naming the
/// attempt.
pub(crate) fn run_path(sweep: SweepId, job: JobId, attempt: Option<AttemptId>) -> String {
    match attempt {
        None => format!("runs/sweep-{sweep}/job-{job}.parquet"),
        Some(a) => format!("runs/sweep-{sweep}/job-{job}-a{a}.parquet"),
    }
}

/// Assembles a finished attempt's chunks into the job's run file at `rel`
/// ([`run_path`]), placed with create-new semantics
/// ([`crate::integrity::place_new`]: a stored run file is never replaced
/// by other contents), with the digest of the stored samples from index
/// `digest_from` on (those the attempt computed) and of all of them.
pub(crate) fn assemble_run(
    dir: &Path,
    (rel, job): (&str, JobId),
    chunks: &[ChunkRow],
    meta: &BTreeMap<String, String>,
    digest_from: u64,
) -> Result<AssembledRun, CoordinatorError> {
    let path = dir.join(rel);
    let parent = path.parent().unwrap_or(dir);
    std::fs::create_dir_all(parent).map_err(|e| CoordinatorError::Storage(format!("{}: {e}", parent.display())))?;
    let tmp = parent.join(format!(".job-{job}.assembling.parquet"));
    let mut w = TimeSeriesWriter::create(&tmp, meta)?;
    let mut t_sum = 0.0;
    let mut digest = granflux_proto::wire::SampleDigest::new();
    let mut full = granflux_proto::wire::SampleDigest::new();
    let rows = read_chunks(dir, job, chunks, |first, ts| {
        for k in 0..ts.len() {
            let s = ts.sample(k);
            if first + k as u64 >= digest_from {
                digest.push(&s);
            }
            full.push(&s);
        }
        t_sum += ts.temperature.iter().sum::<f64>();
        push_all(&mut w, ts)
    })?;
    w.finish()?;
    let sha256 = crate::integrity::place_new(&tmp, &path)?;
    Ok(AssembledRun {
        path: rel.to_string(),
        temperature_mean: if rows > 0 { t_sum / rows as f64 } else { f64::NAN },
        samples: rows,
        sha256,
        samples_digest: digest.finish(),
        run_digest: full.finish(),
    })
}

/// The digest of an attempt's stored samples (all of them), without
/// writing a file: a spot check's run is compared, not kept.
pub(crate) fn digest_chunks(
    dir: &Path,
    job: JobId,
    chunks: &[ChunkRow],
) -> Result<[u8; granflux_proto::wire::SAMPLES_DIGEST_BYTES], CoordinatorError> {
    let mut digest = granflux_proto::wire::SampleDigest::new();
    read_chunks(dir, job, chunks, |_, ts| {
        (0..ts.len()).for_each(|k| digest.push(&ts.sample(k)));
        Ok(())
    })?;
    Ok(digest.finish())
}

/// Writes `bytes` to `dir/rel` atomically (`granflux_format::atomic`), so a
/// crash leaves the old file or the new one, never a torn one.
pub(crate) fn write_atomic(dir: &Path, rel: &str, bytes: &[u8]) -> Result<(), CoordinatorError> {
    let path = dir.join(rel);
    let io = |e: std::io::Error| CoordinatorError::Storage(format!("{}: {e}", path.display()));
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(io)?;
    }
    granflux_format::atomic::write(&path, bytes).map_err(io)
}

/// Removes files given relative to `dir`, and their directories once empty.
pub(crate) fn remove_files(dir: &Path, rels: &[String]) {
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
pub(crate) fn remove_unreferenced(dir: &Path, sub: &str, keep: &std::collections::HashSet<String>) {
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
pub(crate) fn remove_chunks(dir: &Path, attempt: AttemptId) {
    let _ = std::fs::remove_dir_all(dir.join(format!("chunks/a{attempt}")));
}

/// Analyses one point from its run files: the record `granflux analyze
/// --json` prints plus the correlation, with the settings used (`modes`,
/// `estimator`, `fit_window`).
pub(crate) fn analyze_runs(
    dir: &Path,
    spec: &RunSpec,
    settings: &AnalysisSettings,
    run_paths: &[String],
) -> Result<PointRecord, CoordinatorError> {
    let series: Vec<TimeSeries> = run_paths.iter().map(|p| read_timeseries(&dir.join(p))).collect::<Result<_, _>>()?;
    let params = PointParams::new(spec.n, spec.density, spec.omega0())
        .map_err(|e| CoordinatorError::InvalidData(e.to_string()))?;
    let analyse = |shell: u32| -> Result<(PointAnalysis, AnalysisConfig), String> {
        let modes: Vec<Vec<(&[f64], &[f64])>> = series.iter().map(|t| t.shell_modes(shell)).collect();
        let runs: Vec<RunSeries<'_>> = series
            .iter()
            .zip(&modes)
            .map(|(t, m)| RunSeries::from_modes(m, &t.temperature))
            .collect::<Option<_>>()
            .ok_or_else(|| format!("a run of the point does not sample shell {shell}"))?;
        let mut cfg = AnalysisConfig::new(spec.sample_interval, params.at_shell(shell).map_err(|e| e.to_string())?);
        cfg.modes = settings.modes;
        cfg.estimator = settings.estimator;
        cfg.window = settings.window;
        let a = analyze_point(&runs, &cfg).map_err(|e| format!("analysis: {e}"))?;
        Ok((a, cfg))
    };
    let (a, cfg) = analyse(1).map_err(CoordinatorError::InvalidData)?;
    let mut record = PointRecord::new(&a, &cfg, spec.alpha);
    // Every further shell that every run samples, analysed alike; a shell
    // whose analysis fails (its faster decay can leave the fit window too
    // few lags) keeps the reason instead of failing the point.
    let common: Vec<u32> = series.first().map(TimeSeries::occupied_shells).unwrap_or_default();
    for shell in common.into_iter().filter(|&s| s > 1) {
        let at = params.at_shell(shell).map_err(|e| CoordinatorError::InvalidData(e.to_string()))?;
        let (report, error) = match analyse(shell) {
            Ok((a, cfg)) => (Some(PointReport::new(&a, &cfg, spec.alpha)), None),
            Err(e) => (None, Some(e)),
        };
        record.shells.push(ShellRecord {
            shell,
            k_tilde: at.k_tilde(),
            n_equivalent: at.n_equivalent(),
            report,
            error,
        });
    }
    Ok(record)
}

/// The N -> infinity fit of one group from its points' `(N, analysis)`
/// ([`ExtrapolationReport::from_points`]: by the points' estimator, with
/// the paper's and every other route beside it).
pub(crate) fn extrapolate_group(points: &[(usize, &PointReport)]) -> Result<ExtrapolationReport, CoordinatorError> {
    ExtrapolationReport::from_points(points).map_err(|e| CoordinatorError::InvalidData(format!("extrapolation: {e}")))
}

/// Shell 1's k~ of a point of `spec` (k lambda0 of the box's longest wave).
fn k_tilde_1(spec: &RunSpec) -> f64 {
    granflux_analysis::theory::Theory::new(spec.alpha, spec.n, spec.density).k_tilde
}

/// A point's analysis at every analysed shell, as the k -> 0 limit reads it.
pub(crate) fn shell_analyses(spec: &RunSpec, record: &PointRecord) -> ShellAnalyses {
    ShellAnalyses(record.shell_reports(k_tilde_1(spec)).into_iter().map(|(k2, r)| (k2, r.clone())).collect())
}

/// The k -> 0 limits of a group ([`series_limits`]) over every analysed
/// (N, shell) point of its `(spec, analysis)` pairs, on `settings`' route
/// and cutoff; `None` for a group without points.
pub(crate) fn k_limit_group(points: &[(&RunSpec, &PointRecord)], settings: &AnalysisSettings) -> Option<GroupKLimit> {
    let all: Vec<(f64, &PointReport)> = points.iter().flat_map(|(s, r)| r.shell_reports(k_tilde_1(s))).collect();
    if all.is_empty() {
        return None;
    }
    let limits = series_limits(&all, settings.estimator, settings.k2_max);
    Some(GroupKLimit::new(&limits, settings.k2_max, all.len()))
}

/// The c_inf a `c_inf` target reads from a group's points: the k -> 0
/// limit of c with its total error (statistical and model) when the points
/// below the cutoff let at least two forms be fitted (5 or more points: a second form needs 2 degrees of freedom);
/// otherwise the 1/N line of the shell-1 points with its statistical error
/// (with 2 or 3 sizes of shell 1 no second form can test the line).
pub(crate) fn target_c_inf(
    points: &[(usize, &ShellAnalyses)],
    estimator: Estimator,
    k2_max: f64,
) -> Option<(f64, f64)> {
    let all: Vec<_> =
        points.iter().flat_map(|(_, s)| s.0.iter().map(|(k2, r)| route_points(*k2, r, estimator)[0])).collect();
    if let Ok(KLimit { value, total_err, fits, .. }) = k_limit(&all, k2_max)
        && fits.len() >= 2
    {
        return Some((value, total_err)).filter(|(v, e)| v.is_finite() && e.is_finite());
    }
    let first: Vec<(usize, &PointReport)> =
        points.iter().filter_map(|(n, s)| s.0.first().map(|(_, r)| (*n, r))).collect();
    let mut distinct: Vec<usize> = first.iter().map(|(n, _)| *n).collect();
    distinct.sort_unstable();
    distinct.dedup();
    if distinct.len() < 2 {
        return None;
    }
    let x = extrapolate_group(&first).ok()?;
    Some((x.c_inf, x.c_inf_err)).filter(|(v, e)| v.is_finite() && e.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A weighted-route report with c and nu~, nu~' on the line
    /// nu~ = 0.2 + 0.01 k~^2, c = c0 + b k~^2 + q k~^4 (nu~' = c nu~).
    fn report(k2: f64, c: f64, err: f64) -> PointReport {
        let nu = 0.2 + 0.01 * k2;
        PointReport {
            estimator: "weighted".into(),
            c_weighted: c,
            c_weighted_err: err,
            nu_tilde_weighted: nu,
            nu_tilde_weighted_err: 0.002,
            nu_tilde_prime_weighted: c * nu,
            nu_tilde_prime_weighted_err: 0.002 * c,
            ..Default::default()
        }
    }

    /// A target reads the k -> 0 limit with its total error once the points
    /// let a second form be fitted (5 or more), and the 1/N line of shell 1
    /// before. Exact curved data (no noise): the line misses the intercept
    /// and fails chi^2, the quadratic recovers it exactly, so the value is
    /// the quadratic's and the error at least its statistical one; with
    /// three shell-1 points only the line is possible and the target falls
    /// back to the shell-1 line of nu~ and nu~' (`extrapolate_group`).
    #[test]
    fn a_target_reads_the_k_limit_when_two_forms_can_be_fitted() {
        let c = |k2: f64| 1.10 + 0.02 * k2 - 0.001 * k2 * k2;
        let shells =
            |k1: f64, s: &[f64]| ShellAnalyses(s.iter().map(|&m| (m * k1, report(m * k1, c(m * k1), 0.002))).collect());
        // Two sizes (k~_1^2 = 4 and 2) with shells 1, 2, 4, 5: 8 points.
        let (a, b) = (shells(4.0, &[1.0, 2.0, 4.0, 5.0]), shells(2.0, &[1.0, 2.0, 4.0, 5.0]));
        let (v, e) = target_c_inf(&[(1000, &a), (2000, &b)], Estimator::Weighted, 100.0).unwrap();
        assert!((v - 1.10).abs() < 1e-9, "the quadratic's intercept, got {v}");
        let quad = k_limit(
            &a.0.iter().chain(&b.0).map(|(k2, r)| route_points(*k2, r, Estimator::Weighted)[0]).collect::<Vec<_>>(),
            100.0,
        )
        .unwrap();
        assert_eq!(quad.chosen, granflux_analysis::klimit::KModel::Quadratic);
        assert_eq!(e, quad.total_err);
        assert!(e >= quad.stat_err);
        // Shell 1 only, three sizes: the 1/N line of nu~ and nu~'.
        let one: Vec<ShellAnalyses> = [4.0, 2.0, 1.0].iter().map(|&k1| shells(k1, &[1.0])).collect();
        let pts: Vec<(usize, &ShellAnalyses)> = [1000, 2000, 4000].into_iter().zip(&one).collect();
        let (v1, e1) = target_c_inf(&pts, Estimator::Weighted, 100.0).unwrap();
        let line = extrapolate_group(&pts.iter().map(|(n, s)| (*n, &s.0[0].1)).collect::<Vec<_>>()).unwrap();
        assert_eq!((v1, e1), (line.c_inf, line.c_inf_err));
        // One size of shell 1: nothing to extrapolate.
        assert_eq!(target_c_inf(&pts[..1], Estimator::Weighted, 100.0), None);
    }
}
