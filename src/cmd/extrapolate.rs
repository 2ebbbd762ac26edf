//! `granflux extrapolate`: N -> infinity fits of nu~ and nu~' against 1/N,
//! and c_inf = nu~'_inf / nu~_inf, per series of points.
//!
//! Input: JSON files holding the outputs of `granflux analyze --json`,
//! either concatenated (one object per line, `analyze ... --json >> points.json`)
//! or as a JSON array of such objects; hand-written points need only
//! `engine`, `alpha`, `n`, `nu_tilde`, `nu_tilde_err`, `nu_tilde_prime`,
//! `nu_tilde_prime_err` (optional: `density`, `cov_nu_tilde_nu_tilde_prime`, `estimator`,
//! `normalization`, `fit_window`, `modes`, DSMC `f`, `dt`, `collisions_scheme`,
//! `cells`, at top level or inside `params`). Or Parquet tables of fits with
//! columns of the same names, one row per point.
//!
//! Points are grouped into series by everything that must be fixed along a
//! 1/N line: engine, alpha, density, normalisation, fit window, modes and,
//! for DSMC, f, dt and the collision scheme (the cell count grows with N; the
//! particles per cell N/m_c are reported per point).
//!
//! The route: by default the plain columns, which hold the route each
//! point's `estimator` records (so the result is the one `run`, `results`
//! and the extrapolations table give); `--amplitude ROUTE` reads that
//! route's suffixed columns instead (`c_paper`, `nu_tilde_weighted`, ...).
//! Points of an older granflux (the paper's route under the plain names)
//! are read through `granflux_analysis::report::upgrade_layout`.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use arrow::array::{Array, Float64Array, StringArray};
use arrow::compute::cast;
use arrow::datatypes::DataType;
use granflux_analysis::extrapolate::{Extrapolation, LineFit, SizePoint, extrapolate};
use granflux_analysis::jackknife::Estimate;
use granflux_analysis::pipeline::{Estimator, RouteColumns};
use granflux_analysis::report::upgrade_layout;
use granflux_analysis::theory::{self, Sonine};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::{Map, Value, json};

use crate::usage::usage;
use granflux_analysis::report::NEAR_CRITICAL;
// Quiet on a closed pipe (`| head`) instead of a panic (src/out.rs).
use crate::outln as println;

/// A route from C_perp to nu~, c and nu~' (`granflux_analysis::pipeline::Estimator`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum AmplitudeArg {
    /// The paper's: tau0 and C(0) from the exponential fit (`fit` is read as the same).
    #[value(alias = "fit")]
    Paper,
    /// tau0 from the fit, c from the raw C(0) at lag 0.
    Raw,
    /// nu~ and c from the integrated correlation time and the raw C(0).
    Integral,
    /// tau0 from the inverse-variance weighted fit, c from the raw C(0).
    Weighted,
}

impl AmplitudeArg {
    /// The analysis's route.
    pub(crate) fn estimator(self) -> Estimator {
        match self {
            AmplitudeArg::Paper => Estimator::Paper,
            AmplitudeArg::Raw => Estimator::Raw,
            AmplitudeArg::Integral => Estimator::Integral,
            AmplitudeArg::Weighted => Estimator::Weighted,
        }
    }
}

/// Arguments of `granflux extrapolate`.
#[derive(Debug, clap::Args)]
pub(crate) struct ExtrapolateArgs {
    /// Points: JSON (`analyze --json` lines, or an array) or Parquet tables of fits.
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Which route to extrapolate (default: the one each point records in `estimator`, the plain
    /// columns): paper (tau0 and C(0) fitted), raw (raw C(0)), integral (integrated correlation time)
    /// or weighted (tau0 of the weighted fit, raw C(0)).
    #[arg(long, value_enum)]
    amplitude: Option<AmplitudeArg>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// DSMC keys that must be fixed along a series.
const DSMC_KEYS: [&str; 3] = ["f", "dt", "collisions_scheme"];

/// One point after validation.
#[derive(Debug, Clone)]
pub(crate) struct Point {
    pub(crate) source: String,
    pub(crate) group: BTreeMap<&'static str, String>,
    pub(crate) alpha: f64,
    density: Option<f64>,
    pub(crate) n: f64,
    cells: Option<f64>,
    pub(crate) size: SizePoint,
    /// k~ of the point (`analyze` gives its shell's), when present.
    pub(crate) k_tilde: Option<f64>,
    /// The wavevector shell (absent: 1).
    pub(crate) shell: f64,
    /// c of the route, when present with its error.
    pub(crate) c: Option<Estimate>,
    /// N / N_c of the point's box, when present (the joint (N, k) forms of `klimit`).
    pub(crate) n_over_n_critical: Option<f64>,
}

fn lookup<'a>(obj: &'a Map<String, Value>, key: &str) -> Option<&'a Value> {
    obj.get(key)
        .filter(|v| !v.is_null())
        .or_else(|| obj.get("params").and_then(|p| p.get(key)).filter(|v| !v.is_null()))
}

fn as_number(v: &Value) -> Option<f64> {
    v.as_f64().or_else(|| v.as_str().and_then(|s| s.parse().ok()))
}

fn as_text(v: &Value) -> String {
    v.as_str().map_or_else(|| v.to_string(), str::to_string)
}

fn point_of(obj: &Map<String, Value>, source: String, amplitude: Option<AmplitudeArg>) -> anyhow::Result<Point> {
    // An analysis of an older granflux: its columns renamed to the current layout.
    let upgraded;
    let obj = if obj.contains_key("estimator") && !obj.contains_key("layout") {
        let mut o = obj.clone();
        upgrade_layout(&mut o);
        upgraded = o;
        &upgraded
    } else {
        obj
    };
    let number = |key: &str| -> anyhow::Result<f64> {
        let v = lookup(obj, key).ok_or_else(|| usage(format!("{source}: field `{key}` is missing")))?;
        let x = as_number(v).ok_or_else(|| usage(format!("{source}: field `{key}` = {v} is not a number")))?;
        if !x.is_finite() {
            return Err(usage(format!("{source}: field `{key}` = {x} is not finite")));
        }
        Ok(x)
    };
    let optional = |key: &str| lookup(obj, key).and_then(as_number).filter(|x| x.is_finite());
    let engine =
        lookup(obj, "engine").map(as_text).ok_or_else(|| usage(format!("{source}: field `engine` is missing")))?;
    let alpha = number("alpha")?;
    if !(alpha > 0.0 && alpha <= 1.0) {
        return Err(usage(format!("{source}: field `alpha` = {alpha}: must be in (0, 1]")));
    }
    let n = number("n")?;
    if n < 2.0 {
        return Err(usage(format!("{source}: field `n` = {n}: must be at least 2")));
    }
    let cols = amplitude.map_or(RouteColumns::CHOSEN, |a| a.estimator().columns());
    let (nu_key, nup_key, cov_key, c_key) = (cols.nu_tilde, cols.nu_tilde_prime, cols.cov, cols.c);
    // The route of the numbers read: the one asked for, or the one the point records.
    let route = match amplitude {
        Some(a) => a.estimator().name().to_string(),
        None => lookup(obj, "estimator").map_or_else(|| "as given".to_string(), as_text),
    };
    let estimate = |key: &str| -> anyhow::Result<Estimate> {
        let err_key = format!("{key}_err");
        let e = Estimate { value: number(key)?, err: number(&err_key)? };
        if e.err.is_nan() || e.err <= 0.0 {
            return Err(usage(format!("{source}: field `{err_key}` = {}: must be > 0 (weights are 1/err^2)", e.err)));
        }
        Ok(e)
    };
    let size = SizePoint {
        n_particles: n,
        nu_tilde: estimate(nu_key)?,
        nu_tilde_prime: estimate(nup_key)?,
        cov: optional(cov_key),
    };
    let mut group = BTreeMap::new();
    group.insert("route", route);
    group.insert("engine", engine.clone());
    group.insert("alpha", alpha.to_string());
    let density = optional("density");
    group.insert("density", density.map_or("?".into(), |d| d.to_string()));
    for key in ["normalization", "fit_window", "modes"] {
        group.insert(key, lookup(obj, key).map_or("?".into(), as_text));
    }
    if engine == "dsmc" {
        for key in DSMC_KEYS {
            let v =
                lookup(obj, key).or_else(|| if key == "collisions_scheme" { lookup(obj, "collisions") } else { None });
            group.insert(key, v.map_or("?".into(), as_text));
        }
    }
    let c = match (optional(c_key), optional(&format!("{c_key}_err"))) {
        (Some(value), Some(err)) if err > 0.0 => Some(Estimate { value, err }),
        _ => None,
    };
    let shell = optional("shell").unwrap_or(1.0);
    Ok(Point {
        source,
        group,
        alpha,
        density,
        n,
        cells: optional("cells"),
        size,
        k_tilde: optional("k_tilde"),
        shell,
        c,
        n_over_n_critical: optional("n_over_n_critical"),
    })
}

pub(crate) fn read_json(path: &Path, amplitude: Option<AmplitudeArg>) -> anyhow::Result<Vec<Point>> {
    let text = std::fs::read_to_string(path).map_err(|e| usage(format!("{}: cannot read ({e})", path.display())))?;
    let mut points = Vec::new();
    let stream = serde_json::Deserializer::from_str(&text).into_iter::<Value>();
    for (k, value) in stream.enumerate() {
        let value = value.map_err(|e| usage(format!("{}: not JSON lines or a JSON array ({e})", path.display())))?;
        let items = match value {
            Value::Array(items) => items,
            other => vec![other],
        };
        for (j, item) in items.into_iter().enumerate() {
            let source =
                format!("{} value {}{}", path.display(), k + 1, if j > 0 { format!("[{j}]") } else { String::new() });
            let Value::Object(obj) = item else {
                return Err(usage(format!("{source}: expected a JSON object (one point)")));
            };
            points.push(point_of(&obj, source, amplitude)?);
        }
    }
    Ok(points)
}

pub(crate) fn read_parquet(path: &Path, amplitude: Option<AmplitudeArg>) -> anyhow::Result<Vec<Point>> {
    let bad = |e: &dyn std::fmt::Display| usage(format!("{}: cannot read as Parquet ({e})", path.display()));
    let file = File::open(path).map_err(|e| bad(&e))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| bad(&e))?;
    // Tables of schema 3 on hold the current layout (tables carry no
    // `layout` column); older ones are upgraded row by row in `point_of`.
    let current = builder
        .schema()
        .metadata()
        .get("granflux.schema_version")
        .and_then(|v| v.parse::<u32>().ok())
        .is_none_or(|v| v >= 3);
    let reader = builder.build().map_err(|e| bad(&e))?;
    let mut points = Vec::new();
    let mut row0 = 0;
    for batch in reader {
        let batch = batch.map_err(|e| bad(&e))?;
        let schema = batch.schema();
        let mut rows: Vec<Map<String, Value>> = vec![Map::new(); batch.num_rows()];
        if current {
            for row in &mut rows {
                row.insert("layout".into(), json!(granflux_analysis::report::LAYOUT));
            }
        }
        for (field, column) in schema.fields().iter().zip(batch.columns()) {
            let numeric = matches!(
                column.data_type(),
                DataType::Float64
                    | DataType::Float32
                    | DataType::Int64
                    | DataType::Int32
                    | DataType::UInt64
                    | DataType::UInt32
            );
            if numeric {
                let c = cast(column, &DataType::Float64).map_err(|e| bad(&e))?;
                let c = c.as_any().downcast_ref::<Float64Array>().expect("cast to Float64");
                for (r, row) in rows.iter_mut().enumerate() {
                    if c.is_valid(r) {
                        row.insert(field.name().clone(), json!(c.value(r)));
                    }
                }
            } else if let Ok(c) = cast(column, &DataType::Utf8) {
                let c = c.as_any().downcast_ref::<StringArray>().expect("cast to Utf8");
                for (r, row) in rows.iter_mut().enumerate() {
                    if c.is_valid(r) {
                        row.insert(field.name().clone(), json!(c.value(r)));
                    }
                }
            }
        }
        for (r, row) in rows.iter().enumerate() {
            points.push(point_of(row, format!("{} row {}", path.display(), row0 + r), amplitude)?);
        }
        row0 += batch.num_rows();
    }
    Ok(points)
}

pub(crate) fn is_parquet(path: &Path) -> bool {
    let mut magic = [0u8; 4];
    use std::io::Read;
    File::open(path).and_then(|mut f| f.read_exact(&mut magic)).is_ok() && &magic == b"PAR1"
}

fn line_json(fit: &LineFit) -> Value {
    json!({
        "intercept": fit.intercept.value,
        "intercept_err": fit.intercept.err,
        "slope": fit.slope.value,
        "slope_err": fit.slope.err,
        "cov_intercept_slope": fit.cov_intercept_slope,
        "chi2": fit.chi2,
        "dof": fit.dof,
        "chi2_per_dof": fit.chi2_per_dof(),
    })
}

struct Series {
    key: BTreeMap<&'static str, String>,
    points: Vec<Point>,
    result: Extrapolation,
}

fn series_json(s: &Series, control: Option<&Series>) -> Value {
    let alpha = s.points[0].alpha;
    let nu_theory = theory::nu_tilde(alpha, Sonine::Standard);
    let mut warnings = Vec::new();
    let points: Vec<Value> = s
        .points
        .iter()
        .map(|p| {
            let ratio = p.density.map(|d| p.n / theory::n_critical(alpha, d, nu_theory));
            let near = ratio.is_some_and(|r| r >= NEAR_CRITICAL);
            if near {
                warnings.push(format!(
                    "{}: N = {} has N / N_c = {:.3} (close to the instability)",
                    p.source,
                    p.n,
                    ratio.unwrap_or(0.0)
                ));
            }
            json!({
                "source": p.source,
                "n": p.n,
                "inv_n": 1.0 / p.n,
                "nu_tilde": p.size.nu_tilde.value,
                "nu_tilde_err": p.size.nu_tilde.err,
                "nu_tilde_prime": p.size.nu_tilde_prime.value,
                "nu_tilde_prime_err": p.size.nu_tilde_prime.err,
                "cov": p.size.cov,
                "n_over_n_critical": ratio,
                "near_critical": near,
                "particles_per_cell": p.cells.map(|m| p.n / (m * m)),
            })
        })
        .collect();
    if p_density_missing(s) {
        warnings.push("some points have no `density`: N / N_c not computed for them".to_string());
    }
    let r = &s.result;
    let covariance = if r.points_with_covariance == s.points.len() {
        "jackknife covariance of nu~ and nu~' at every N, propagated"
    } else if r.points_with_covariance == 0 {
        "not available: nu~ and nu~' taken as uncorrelated (c_inf error overestimated if they are positively correlated)"
    } else {
        "partial: points without a covariance taken as uncorrelated"
    };
    let mut key: Map<String, Value> = s.key.iter().map(|(k, v)| (k.to_string(), json!(v))).collect();
    key.insert("alpha".into(), json!(alpha));
    json!({
        "series": key,
        "n_points": s.points.len(),
        "points": points,
        "nu_tilde_fit": line_json(&r.nu_tilde),
        "nu_tilde_prime_fit": line_json(&r.nu_tilde_prime),
        "nu_tilde_inf": r.nu_tilde.intercept.value,
        "nu_tilde_inf_err": r.nu_tilde.intercept.err,
        "nu_tilde_prime_inf": r.nu_tilde_prime.intercept.value,
        "nu_tilde_prime_inf_err": r.nu_tilde_prime.intercept.err,
        "cov_intercepts": r.cov_intercepts,
        "covariance": covariance,
        "c_inf": r.c_inf.value,
        "c_inf_err": r.c_inf.err,
        "nu_tilde_theory": nu_theory,
        "elastic_control": control.map(|c| json!({
            "c_inf": c.result.c_inf.value,
            "c_inf_err": c.result.c_inf.err,
            "nu_tilde_inf": c.result.nu_tilde.intercept.value,
            "nu_tilde_inf_err": c.result.nu_tilde.intercept.err,
            "note": "c_inf of alpha = 1 with the same method; its deviation from 1 is the procedure's own systematic error",
        })),
        "warnings": warnings,
    })
}

fn p_density_missing(s: &Series) -> bool {
    s.points.iter().any(|p| p.density.is_none())
}

pub(crate) fn run(args: ExtrapolateArgs) -> anyhow::Result<()> {
    let mut points = Vec::new();
    for path in &args.files {
        if is_parquet(path) {
            points.extend(read_parquet(path, args.amplitude)?);
        } else {
            points.extend(read_json(path, args.amplitude)?);
        }
    }
    if points.is_empty() {
        return Err(usage("no points in the input files (expected `analyze --json` objects or rows of fits)"));
    }
    let mut groups: BTreeMap<Vec<(&'static str, String)>, Vec<Point>> = BTreeMap::new();
    for p in points {
        groups.entry(p.group.clone().into_iter().collect()).or_default().push(p);
    }
    let mut series = Vec::new();
    for (key, mut pts) in groups {
        pts.sort_by(|a, b| a.n.total_cmp(&b.n));
        let sizes: Vec<SizePoint> = pts.iter().map(|p| p.size).collect();
        let result = extrapolate(&sizes).map_err(|e| {
            let name: Vec<String> = key.iter().map(|(k, v)| format!("{k}={v}")).collect();
            usage(format!("series {}: {e}", name.join(" ")))
        })?;
        series.push(Series { key: key.into_iter().collect(), points: pts, result });
    }
    // The elastic control of a series: alpha = 1 with everything else equal.
    let control_key = |s: &Series| {
        let mut k = s.key.clone();
        k.remove("alpha");
        k
    };
    let values: Vec<Value> = series
        .iter()
        .map(|s| {
            let control = series
                .iter()
                .find(|c| !std::ptr::eq(*c, s) && c.points[0].alpha == 1.0 && control_key(c) == control_key(s));
            series_json(s, control)
        })
        .collect();
    let amplitude = args.amplitude.map_or("recorded", |a| a.estimator().name());
    for v in &values {
        for w in v["warnings"].as_array().into_iter().flatten() {
            eprintln!("warning: {}", w.as_str().unwrap_or_default());
        }
    }
    if args.json {
        println!("{}", json!({ "amplitude": amplitude, "series": values }));
    } else {
        print_table(&values, amplitude);
    }
    Ok(())
}

fn print_table(values: &[Value], amplitude: &str) {
    let f = |v: &Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    let route = if amplitude == "recorded" {
        "the route each point records".to_string()
    } else {
        format!("the {amplitude} route")
    };
    println!("N -> infinity (weighted least squares in 1/N; nu~, c and nu~' by {route})");
    for v in values {
        let key: Vec<String> = v["series"]
            .as_object()
            .into_iter()
            .flatten()
            .map(|(k, x)| format!("{k}={}", x.as_str().map_or_else(|| x.to_string(), str::to_string)))
            .collect();
        println!("{}", key.join(" "));
        for p in v["points"].as_array().into_iter().flatten() {
            println!(
                "  N {:>6}  nu~ {:.5} +- {:.5}  nu~' {:.5} +- {:.5}  N/N_c {}{}",
                f(p, "n"),
                f(p, "nu_tilde"),
                f(p, "nu_tilde_err"),
                f(p, "nu_tilde_prime"),
                f(p, "nu_tilde_prime_err"),
                p["n_over_n_critical"].as_f64().map_or("?".into(), |r| format!("{r:.3}")),
                if p["near_critical"] == true { "  NEAR CRITICAL" } else { "" }
            );
        }
        let chi = |fit: &Value| fit["chi2_per_dof"].as_f64().map_or("-".into(), |x| format!("{x:.2}"));
        println!(
            "  nu~_inf  {:.5} +- {:.5} (chi2/dof {})   theory {:.5}",
            f(v, "nu_tilde_inf"),
            f(v, "nu_tilde_inf_err"),
            chi(&v["nu_tilde_fit"]),
            f(v, "nu_tilde_theory")
        );
        println!(
            "  nu~'_inf {:.5} +- {:.5} (chi2/dof {})",
            f(v, "nu_tilde_prime_inf"),
            f(v, "nu_tilde_prime_inf_err"),
            chi(&v["nu_tilde_prime_fit"])
        );
        let control = match v["elastic_control"].as_object() {
            Some(c) => format!(
                "   elastic control c_inf {:.4} +- {:.4}",
                c["c_inf"].as_f64().unwrap_or(f64::NAN),
                c["c_inf_err"].as_f64().unwrap_or(f64::NAN)
            ),
            None => "   (no elastic control in the input)".into(),
        };
        println!("  c_inf    {:.4} +- {:.4}{control}", f(v, "c_inf"), f(v, "c_inf_err"));
    }
}
