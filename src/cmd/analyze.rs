//! `granflux analyze`: C_perp, the exponential fit, nu~, c, nu~' with
//! jackknife errors, from the runs of one parameter point.
//!
//! "One parameter point": every metadata key must be equal across the files
//! except those in [`PER_RUN_KEYS`] (seed, build labels, wall-clock
//! fields). In particular the run length `tau` must be equal: runs of equal
//! length carry equal weight in the jackknife over runs, whose variance
//! formula assumes exchangeable groups. Seeds must all differ (a repeated
//! seed is the same trajectory, not an independent run).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context;
use arrow::array::{ArrayRef, Float64Array, RecordBatch, UInt64Array};
use arrow::datatypes::{DataType, Field, Schema};
use granflux_analysis::AnalysisError;
use granflux_analysis::fit::FitWindow;
use granflux_analysis::pipeline::{
    AnalysisConfig, DEFAULT_BLOCKS, Estimator, MaxLag, Modes, Normalization, PointAnalysis, RunSeries, analyze_point,
};
use granflux_analysis::report::PointReport;
use granflux_analysis::theory::{self, Sonine};
use granflux_analysis::transport::PointParams;
use granflux_format::{TimeSeries, read_timeseries};
use parquet::arrow::ArrowWriter;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use serde_json::{Map, Value, json};

use crate::usage::usage;
// Quiet on a closed pipe (`| head`) instead of a panic (src/out.rs).
use crate::outln as println;

/// Metadata keys that may differ between runs of one point: the seed, build
/// labels, and wall-clock or bookkeeping fields. Keys starting with `wall_`
/// or ending in `_at` count as wall-clock fields too.
/// A coordinator's run files also carry their job's place in a sweep
/// (`replica`, and `sweep_id`/`point_id`, which differ for reused jobs).
pub(crate) const PER_RUN_KEYS: [&str; 14] = [
    "seed",
    "git_revision",
    "granflux_version",
    "hostname",
    "host",
    "timestamp",
    "job_id",
    "attempt_id",
    "worker_id",
    "elapsed_seconds",
    "out",
    "replica",
    "sweep_id",
    "point_id",
];

/// Version of the correlation table layout written by `--correlation-out`.
pub(crate) const CORRELATION_SCHEMA_VERSION: &str = "1";

/// Normalisation of C_perp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum NormalizeArg {
    /// By v_th(0)^2: the samples as stored (the paper's choice).
    T0,
    /// By v_th(T)^2: each run's C divided by its mean T_g / T0.
    Measured,
}

/// Transverse modes pooled into C_perp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum ModesArg {
    /// sum v_y exp(i k_m x) only (the paper's single mode).
    X,
    /// Also the equivalent mode sum v_x exp(i k_m y) (about sqrt(2) smaller errors).
    Both,
}

/// The route from C to c that the summary puts first (all are reported).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum EstimatorArg {
    /// The paper's: fitted tau0 and fitted C(0), eq. 2.11 (`fit` is read as the same).
    #[value(alias = "fit")]
    Paper,
    /// Fitted tau0, raw C(0).
    Raw,
    /// tau0 of the inverse-variance weighted fit, raw C(0) (the default).
    Weighted,
    /// Integrated correlation time with a fitted tail, raw C(0).
    Integral,
}

/// Arguments of `granflux analyze`. Lags and times are in t*.
#[derive(Debug, clap::Args)]
pub(crate) struct AnalyzeArgs {
    /// Time-series files (`granflux simulate --out`), all runs of one parameter point.
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Fit window as fractions of C(0), UPPER:LOWER: from where C first falls
    /// to UPPER C(0) to just before it first falls below LOWER C(0).
    #[arg(long, default_value = "0.8:0.2", conflicts_with = "fit_lags")]
    fit_window: String,
    /// Explicit fit window as a lag range START:END in t* (instead of --fit-window).
    #[arg(long)]
    fit_lags: Option<String>,
    /// Normalisation of C: t0 (v_th(0), the paper's) or measured (v_th(T) of each run).
    #[arg(long, value_enum, default_value = "t0")]
    normalize: NormalizeArg,
    /// Modes: both (every equivalent mode, the default) or x (the paper's single mode).
    #[arg(long, value_enum, default_value = "both")]
    modes: ModesArg,
    /// The route of the plain `nu_tilde`, `c` and `nu_tilde_prime`: weighted (the default), raw, paper
    /// or integral; every route is reported under its own suffix (`c_paper`, ...) either way.
    #[arg(long, value_enum, default_value = "weighted")]
    estimator: EstimatorArg,
    /// Largest lag computed, in t* (default: until C is well below the window's lower end).
    #[arg(long)]
    max_lag: Option<f64>,
    /// The wavevector shell m^2 + n^2 analysed (1: the paper's mode and its
    /// twin); the files must sample it (`simulate --shells`). k~ and nu~ are
    /// those of the shell, and the JSON gives `n_equivalent` = N / shell.
    #[arg(long, default_value_t = 1)]
    shell: u32,
    /// Blocks of the block jackknife, used when a single run is given.
    #[arg(long, default_value_t = DEFAULT_BLOCKS)]
    blocks: usize,
    /// Write the per-lag correlation (lag_tau, c, c_err, n_pairs) to this Parquet file.
    #[arg(long)]
    correlation_out: Option<PathBuf>,
    /// Print one JSON object instead of a readable summary.
    #[arg(long)]
    json: bool,
}

/// Parses `A:B` into two finite numbers, or a usage error naming the flag.
pub(crate) fn parse_pair(flag: &str, value: &str, allowed: &str) -> anyhow::Result<(f64, f64)> {
    let parts: Vec<&str> = value.split(':').collect();
    let bad = || usage(format!("--{flag} {value}: {allowed}"));
    if parts.len() != 2 {
        return Err(bad());
    }
    let a: f64 = parts[0].trim().parse().map_err(|_| bad())?;
    let b: f64 = parts[1].trim().parse().map_err(|_| bad())?;
    if !(a.is_finite() && b.is_finite()) {
        return Err(bad());
    }
    Ok((a, b))
}

/// Whether `key` may differ between runs of one point.
pub(crate) fn is_per_run_key(key: &str) -> bool {
    PER_RUN_KEYS.contains(&key) || key.starts_with("wall_") || key.ends_with("_at") || key == "schema_version"
}

/// Checks that the files are independent runs of one point; the error names
/// the file and the first differing metadata key.
fn check_same_point(files: &[PathBuf], runs: &[TimeSeries]) -> anyhow::Result<()> {
    let (first_path, first) = (&files[0], &runs[0].meta);
    for (path, run) in files.iter().zip(runs).skip(1) {
        let keys: std::collections::BTreeSet<&String> = first.keys().chain(run.meta.keys()).collect();
        for key in keys {
            if is_per_run_key(key) {
                continue;
            }
            let (a, b) = (first.get(key), run.meta.get(key));
            if a != b {
                let show = |v: Option<&String>| v.map_or("(absent)".to_string(), |s| s.clone());
                return Err(usage(format!(
                    "{}: metadata `{key}` = {} differs from {} (`{key}` = {}); all runs of one point must share \
                     every parameter but the seed",
                    path.display(),
                    show(b),
                    first_path.display(),
                    show(a)
                )));
            }
        }
    }
    let mut seen: BTreeMap<&str, &PathBuf> = BTreeMap::new();
    for (path, run) in files.iter().zip(runs) {
        if let Some(seed) = run.meta.get("seed")
            && let Some(other) = seen.insert(seed.as_str(), path)
        {
            return Err(usage(format!(
                "{}: seed {seed} repeats {}; runs must be independent (distinct seeds)",
                path.display(),
                other.display()
            )));
        }
    }
    Ok(())
}

/// A required metadata value, parsed; the error names the file and the key.
pub(crate) fn meta_value<T: std::str::FromStr>(
    path: &Path,
    meta: &BTreeMap<String, String>,
    key: &str,
) -> anyhow::Result<T> {
    let raw = meta.get(key).ok_or_else(|| {
        usage(format!(
            "{}: metadata `{key}` is missing (write the file with `granflux simulate --out`)",
            path.display()
        ))
    })?;
    raw.parse().map_err(|_| usage(format!("{}: metadata `{key}` = {raw} is not a valid number", path.display())))
}

/// The sampling interval, checked against the `tau` column.
fn sample_interval(path: &Path, run: &TimeSeries) -> anyhow::Result<f64> {
    let dt: f64 = meta_value(path, &run.meta, "sample_interval")?;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(usage(format!("{}: metadata `sample_interval` = {dt} must be > 0", path.display())));
    }
    if let Some(k) = run.tau.iter().enumerate().position(|(k, &t)| (t - k as f64 * dt).abs() > 1e-6 * dt.max(t.abs())) {
        return Err(usage(format!(
            "{}: row {k} has tau = {} but a uniform sampling every {dt} t* puts it at {}; gaps are not supported",
            path.display(),
            run.tau[k],
            k as f64 * dt
        )));
    }
    Ok(dt)
}

/// Analysis errors are about the input (flags or data): exit code 2, and a
/// parameter error names its flag as `--flag value: allowed`.
fn analysis_usage(err: AnalysisError) -> anyhow::Error {
    match &err {
        AnalysisError::InvalidParameter { name, value, allowed } => usage(format!("--{name} {value}: {allowed}")),
        _ => usage(err.to_string()),
    }
}

pub(crate) fn run(args: AnalyzeArgs) -> anyhow::Result<()> {
    let window = match &args.fit_lags {
        Some(s) => {
            let (a, b) =
                parse_pair("fit-lags", s, "must be START:END lags in t* with 0 <= START < END (e.g. 1.0:5.0)")?;
            FitWindow::lags(a, b).map_err(analysis_usage)?
        }
        None => {
            let allowed = "must be UPPER:LOWER fractions of C(0) with 0 < LOWER < UPPER <= 1 (e.g. 0.8:0.2)";
            let (a, b) = parse_pair("fit-window", &args.fit_window, allowed)?;
            FitWindow::fractions(a, b).map_err(|_| usage(format!("--fit-window {}: {allowed}", args.fit_window)))?
        }
    };
    if args.blocks < 2 {
        return Err(usage(format!("--blocks {}: must be at least 2", args.blocks)));
    }
    let mut seen = std::collections::BTreeSet::new();
    for f in &args.files {
        if !seen.insert(f) {
            return Err(usage(format!("{}: given twice; each run counts once", f.display())));
        }
    }
    if let Some(out) = &args.correlation_out {
        let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        if !parent.is_dir() {
            return Err(usage(format!(
                "--correlation-out {}: directory {} does not exist",
                out.display(),
                parent.display()
            )));
        }
    }

    let runs: Vec<TimeSeries> = args
        .files
        .iter()
        .map(|p| read_timeseries(p).map_err(|e| usage(format!("cannot read a time series: {e}"))))
        .collect::<anyhow::Result<_>>()?;
    check_same_point(&args.files, &runs)?;
    let path0 = &args.files[0];
    let meta = &runs[0].meta;
    let n_particles: usize = meta_value(path0, meta, "n")?;
    let density: f64 = meta_value(path0, meta, "density")?;
    let omega0: f64 = meta_value(path0, meta, "omega0")?;
    let alpha: f64 = meta_value(path0, meta, "alpha")?;
    let dt = sample_interval(path0, &runs[0])?;
    for (p, r) in args.files.iter().zip(&runs).skip(1) {
        sample_interval(p, r)?;
    }
    let params = PointParams::new(n_particles, density, omega0)
        .and_then(|p| p.at_shell(args.shell))
        .map_err(|e| usage(format!("{}: metadata {e}", path0.display())))?;
    for (path, r) in args.files.iter().zip(&runs) {
        if r.shell_modes(args.shell).len() < 2 {
            return Err(usage(format!(
                "--shell {}: {} samples the shells {:?} (simulate --shells sets them; shells 3, 6 and 7 hold no \
                 wavevector)",
                args.shell,
                path.display(),
                r.occupied_shells()
            )));
        }
    }
    let mut cfg = AnalysisConfig::new(dt, params);
    cfg.window = window;
    cfg.normalization = match args.normalize {
        NormalizeArg::T0 => Normalization::T0,
        NormalizeArg::Measured => Normalization::Measured,
    };
    cfg.modes = match args.modes {
        ModesArg::X => Modes::X,
        ModesArg::Both => Modes::Both,
    };
    cfg.estimator = match args.estimator {
        EstimatorArg::Paper => Estimator::Paper,
        EstimatorArg::Raw => Estimator::Raw,
        EstimatorArg::Weighted => Estimator::Weighted,
        EstimatorArg::Integral => Estimator::Integral,
    };
    cfg.n_blocks = args.blocks;
    if let Some(max_lag) = args.max_lag {
        if !(max_lag.is_finite() && max_lag > 0.0) {
            return Err(usage(format!("--max-lag {max_lag}: must be a number of t* > 0")));
        }
        cfg.max_lag = MaxLag::Samples((max_lag / dt).round() as usize);
    }
    let shell_modes: Vec<Vec<(&[f64], &[f64])>> = runs.iter().map(|r| r.shell_modes(args.shell)).collect();
    let series: Vec<RunSeries<'_>> = runs
        .iter()
        .zip(&shell_modes)
        .map(|(r, modes)| {
            RunSeries::from_modes(modes, &r.temperature)
                .ok_or_else(|| usage(format!("--shell {}: a run does not sample this shell", args.shell)))
        })
        .collect::<Result<_, _>>()?;
    let analysis = analyze_point(&series, &cfg).map_err(analysis_usage)?;

    let report = PointReport::new(&analysis, &cfg, alpha);
    let nu_theory = theory::nu_tilde(alpha, Sonine::Standard);
    let value = to_json(&args, &runs, &cfg, &report, alpha, nu_theory);

    if let Some(out) = &args.correlation_out {
        write_correlation(out, &analysis, &cfg, &value)
            .with_context(|| format!("writing the correlation to {}", out.display()))?;
    }
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    if args.json {
        println!("{value}");
    } else {
        print_summary(&value);
    }
    Ok(())
}

/// The `--json` record: the point's [`PointReport`] (the record the
/// coordinator stores for a point) with what only the command line knows:
/// the files and seeds read, the parameters from their metadata, the theory
/// value and the units.
fn to_json(
    args: &AnalyzeArgs,
    runs: &[TimeSeries],
    cfg: &AnalysisConfig,
    report: &PointReport,
    alpha: f64,
    nu_theory: f64,
) -> Value {
    let meta = &runs[0].meta;
    let params: Map<String, Value> = meta
        .iter()
        .filter(|(k, _)| !is_per_run_key(k) && k.as_str() != "kind")
        .map(|(k, v)| {
            let parsed = match (v.parse::<i64>(), v.parse::<f64>()) {
                (Ok(i), _) => json!(i),
                (_, Ok(x)) if x.is_finite() => json!(x),
                _ => json!(v),
            };
            (k.clone(), parsed)
        })
        .collect();
    let (window_kind, window_bounds) = match cfg.window {
        FitWindow::Fractions { upper, lower } => ("fractions", json!([upper, lower])),
        FitWindow::Lags { start, end } => ("lags", json!([start, end])),
    };
    let Value::Object(mut m) = serde_json::to_value(report).expect("a report serialises") else {
        unreachable!("a struct serialises to an object")
    };
    m.insert("files".into(), json!(args.files.iter().map(|p| p.display().to_string()).collect::<Vec<_>>()));
    m.insert(
        "seeds".into(),
        json!(runs.iter().map(|r| r.meta.get("seed").cloned().unwrap_or_default()).collect::<Vec<_>>()),
    );
    m.insert("engine".into(), json!(meta.get("engine").cloned().unwrap_or_default()));
    m.insert("alpha".into(), json!(alpha));
    m.insert("n".into(), json!(cfg.params.n_particles));
    m.insert("density".into(), json!(cfg.params.density));
    m.insert("omega0".into(), json!(cfg.params.omega0));
    m.insert("k_tilde".into(), json!(cfg.params.k_tilde()));
    m.insert("shell".into(), json!(cfg.params.shell));
    m.insert("n_equivalent".into(), json!(cfg.params.n_equivalent()));
    m.insert("sample_interval".into(), json!(cfg.sample_interval));
    m.insert("samples_per_run".into(), json!(runs.iter().map(|r| r.tau.len()).min().unwrap_or(0)));
    m.insert("fit_window_kind".into(), json!(window_kind));
    m.insert("fit_window_bounds".into(), json!(window_bounds));
    m.insert("nu_tilde_theory".into(), json!(nu_theory));
    m.insert("params".into(), json!(params));
    m.insert(
        "units".into(),
        json!("times in t* = lambda0/v_th, rates in 1/t*, C in v_th(0)^2 (normalization t0) or v_th(T)^2 (measured)"),
    );
    Value::Object(m)
}

fn print_summary(v: &Value) {
    let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    let pm = |k: &str| format!("{:.5} +- {:.5}", f(k), f(&format!("{k}_err")));
    println!(
        "{} alpha {} N {} density {}: {} runs, errors by {} ({} groups)",
        v["engine"].as_str().unwrap_or("?"),
        f("alpha"),
        v["n"],
        f("density"),
        v["n_runs"],
        v["error_method"].as_str().unwrap_or("?"),
        v["n_groups"]
    );
    println!(
        "  normalization {}, modes {}, fit window {} (lags {:.2} .. {:.2} t*, {} points)",
        v["normalization"].as_str().unwrap_or("?"),
        v["modes"].as_str().unwrap_or("?"),
        v["fit_window"].as_str().unwrap_or("?"),
        f("fit_first_lag_tau"),
        f("fit_last_lag_tau"),
        v["fit_points"]
    );
    let route = v["estimator"].as_str().unwrap_or("?");
    println!("  route               {route} (the plain nu~, c, nu~'; every route below)");
    println!("  nu~                 {}  (theory {:.5})", pm("nu_tilde"), f("nu_tilde_theory"));
    println!("  c                   {}", pm("c"));
    println!("  nu~' = c nu~        {}", pm("nu_tilde_prime"));
    println!("  tau0 (fit)          {}  t*", pm("tau0"));
    println!("  tau0 (weighted fit) {}  t*", pm("tau0_weighted"));
    println!("  tau_int             {}  t*", pm("tau_int"));
    println!("  C(0) fitted         {}", pm("c0_fit"));
    println!("  C(0) raw            {}", pm("c0_raw"));
    for e in Estimator::ALL {
        let cols = e.columns();
        println!(
            "  {:<9} nu~ {}  c {}  nu~' {}{}",
            e.name(),
            pm(cols.nu_tilde),
            pm(cols.c),
            pm(cols.nu_tilde_prime),
            if e.name() == route { "  (the route)" } else { "" }
        );
    }
    if v.get("mode_correlation_c_paper").is_some() {
        println!(
            "  single mode x       c (paper) {}  (pooled / single error {:.3}; x-y correlation of c {:.3})",
            pm("c_paper_x"),
            f("c_paper_err") / f("c_paper_x_err"),
            f("mode_correlation_c_paper")
        );
    }
    println!("  T_g / T0            {:.5} +- {:.5}", f("temperature_mean"), f("temperature_mean_err"));
    println!(
        "  N / N_c             {:.3}{}",
        f("n_over_n_critical"),
        if v["near_critical"] == true { "  NEAR CRITICAL" } else { "" }
    );
}

/// Writes the per-lag correlation table under a temporary name and renames
/// it into place.
fn write_correlation(out: &Path, a: &PointAnalysis, cfg: &AnalysisConfig, summary: &Value) -> anyhow::Result<()> {
    let dt = cfg.sample_interval;
    let schema = Arc::new(Schema::new(vec![
        Field::new("lag_tau", DataType::Float64, false),
        Field::new("c", DataType::Float64, false),
        Field::new("c_err", DataType::Float64, false),
        Field::new("n_pairs", DataType::UInt64, false),
    ]));
    let columns: Vec<ArrayRef> = vec![
        Arc::new(Float64Array::from_iter_values((0..a.correlation.len()).map(|l| l as f64 * dt))),
        Arc::new(Float64Array::from(a.correlation.clone())),
        Arc::new(Float64Array::from(a.correlation_err.clone())),
        Arc::new(UInt64Array::from(a.n_pairs.clone())),
    ];
    let batch = RecordBatch::try_new(schema.clone(), columns)?;
    let mut kv = vec![
        KeyValue::new("granflux.schema_version".into(), CORRELATION_SCHEMA_VERSION.to_string()),
        KeyValue::new("granflux.kind".into(), "correlation".to_string()),
    ];
    for key in [
        "engine",
        "alpha",
        "n",
        "density",
        "omega0",
        "normalization",
        "modes",
        "estimator",
        "error_method",
        "n_runs",
        "fit_window",
    ] {
        let v = &summary[key];
        let text = v.as_str().map_or_else(|| v.to_string(), str::to_string);
        kv.push(KeyValue::new(format!("granflux.{key}"), text));
    }
    kv.push(KeyValue::new("granflux.summary".into(), summary.to_string()));
    let props = WriterProperties::builder().set_key_value_metadata(Some(kv)).build();
    granflux_format::atomic::write_with(out, |tmp| -> anyhow::Result<()> {
        let file = std::fs::File::create(tmp)?;
        let mut writer = ArrowWriter::try_new(file, schema, Some(props))?;
        writer.write(&batch)?;
        writer.into_inner()?;
        Ok(())
    })
}
