//! Results without a server: `granflux results DIR` and the tables of
//! `granflux pull --data DIR`, read from a data directory (a live
//! coordinator on it is not disturbed: SQLite in WAL mode serves readers
//! beside its writer). Also the results printout that `run`, `watch` and
//! `status` share, and the table writer (Parquet or CSV by extension).

use std::path::{Path, PathBuf};

use anyhow::Context;
use arrow::array::{
    Array, BooleanArray, Float32Array, Float64Array, Int32Array, Int64Array, LargeStringArray, RecordBatch,
    StringArray, UInt32Array, UInt64Array,
};
use granflux_analysis::klimit::{KLimit, KPoint, k_limit};
use granflux_analysis::kspectrum::DEFAULT_K2_MAX;
use granflux_analysis::pipeline::{Estimator, RouteColumns};
use granflux_coordinator::{
    DB_FILE, PointRow, Store, SweepId, SweepRow, TableContext, build_table_with, schema_versions,
};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::{Map, Value, json};

use crate::usage::usage;
// Quiet on a closed pipe (`| head`) instead of a panic (src/out.rs).
use crate::outln as println;

/// Arguments of `granflux results`.
#[derive(Debug, clap::Args)]
pub(crate) struct ResultsArgs {
    /// The data directory (of `granflux run` or `granflux coordinator`).
    dir: PathBuf,
    /// Sweep id or name (default: the newest sweep with analysed points).
    #[arg(long)]
    sweep: Option<String>,
    /// One JSON object: sweep_id, name, state, points, extrapolations,
    /// shells (one row per point and shell) and k_limits (per series, when
    /// the sweep samples shells above 1).
    #[arg(long)]
    json: bool,
    /// The k -> 0 limits use the (N, shell) points with k~^2 up to this
    /// (units of k~^2 = (|k| lambda0)^2; as `granflux klimit --k2-max`).
    #[arg(long, default_value_t = DEFAULT_K2_MAX)]
    k2_max: f64,
}

/// A table row as JSON values, column by column.
pub(crate) type Row = Map<String, Value>;

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")
}

/// Opens a data directory for reading, writing nothing to it
/// (`Store::open_reader`: no migration, no directory, no WAL or SHM file
/// created, changed or removed, also after a coordinator was killed). A
/// directory without a database is refused, and so is a database at
/// another schema version; reads go beside a live coordinator's writes.
pub(crate) async fn open_data_dir(dir: &Path) -> anyhow::Result<Store> {
    if !dir.is_dir() {
        return Err(usage(format!("{}: no such data directory", dir.display())));
    }
    if !dir.join(DB_FILE).is_file() {
        return Err(usage(format!("{}: not a granflux data directory (no {DB_FILE} in it)", dir.display())));
    }
    let (applied, known) = schema_versions(dir)
        .await
        .map_err(|e| usage(format!("{}: not a granflux database ({e})", dir.join(DB_FILE).display())))?;
    if applied != known {
        let last = |v: &[i64]| v.last().copied().unwrap_or(0);
        return Err(usage(format!(
            "{}: the database is at schema version {}, this granflux expects {}; a reader does not migrate it \
             (read it with the granflux that wrote it, or open it once with this version's `granflux coordinator`)",
            dir.display(),
            last(&applied),
            last(&known)
        )));
    }
    Store::open_reader(dir).await.with_context(|| format!("opening the data directory {}", dir.display()))
}

/// The sweep `choice` names (an id or a name); by default the newest sweep
/// with analysed points, else the newest. `sweeps` is newest first.
fn select_sweep(sweeps: &[SweepRow], points: &[PointRow], choice: Option<&str>) -> Result<SweepRow, String> {
    let known = || sweeps.iter().map(|s| format!("{} ({})", s.id, s.name)).collect::<Vec<_>>().join(", ");
    match choice {
        Some(c) => {
            let found = match c.parse::<u64>() {
                Ok(id) => sweeps.iter().find(|s| s.id.0 == id),
                Err(_) => sweeps.iter().find(|s| s.name == c),
            };
            found.cloned().ok_or_else(|| format!("--sweep {c}: no such sweep (stored: {})", known()))
        }
        None => {
            let analysed = |s: &SweepRow| points.iter().any(|p| p.sweep == s.id && p.analysis.is_some());
            sweeps.iter().find(|s| analysed(s)).or(sweeps.first()).cloned().ok_or_else(|| "no sweeps stored".into())
        }
    }
}

/// The stored sweep `id` of `store`, or a usage error listing those stored.
pub(crate) async fn stored_sweep(store: &Store, id: u64) -> anyhow::Result<SweepRow> {
    let sweeps = store.sweeps().await?;
    select_sweep(&sweeps, &[], Some(&id.to_string()))
        .map_err(|e| usage(format!("{}: {}", store.dir().display(), e.replacen("--sweep", "sweep", 1))))
}

pub(crate) fn results(args: ResultsArgs) -> anyhow::Result<()> {
    if !(args.k2_max.is_finite() && args.k2_max > 0.0) {
        return Err(usage(format!("--k2-max {}: must be a number > 0 (units of k~^2)", args.k2_max)));
    }
    runtime()?.block_on(async {
        let store = open_data_dir(&args.dir).await?;
        let sweeps = store.sweeps().await?;
        let points = store.points(None).await?;
        let sweep = select_sweep(&sweeps, &points, args.sweep.as_deref())
            .map_err(|e| usage(format!("{}: {e}", args.dir.display())))?;
        let points = table_rows(build_table_with(&store, sweep.id, "points", &table_context()).await?)?;
        let extrapolations = table_rows(build_table_with(&store, sweep.id, "extrapolations", &table_context()).await?)?;
        let shells = table_rows(build_table_with(&store, sweep.id, "shells", &table_context()).await?)?;
        // Closed before printing: a reader that stops reading ends the
        // process (src/out.rs), and a private snapshot must not outlive it.
        drop(store);
        let higher = shells.iter().any(|r| r.get("shell").and_then(Value::as_f64).is_some_and(|s| s > 1.0));
        let series = if higher { k_series(&shells) } else { Vec::new() };
        if args.json {
            let k_limits: Vec<Value> = series.iter().map(|s| s.json(args.k2_max)).collect();
            let shells: &[Row] = if higher { &shells } else { &[] };
            println!(
                "{}",
                json!({"sweep_id": sweep.id.0, "name": sweep.name, "state": sweep.state.as_str(), "points": points,
                       "extrapolations": extrapolations, "shells": shells, "k_limits": k_limits})
            );
        } else {
            println!("sweep {} ({}), {}; data in {}", sweep.id, sweep.name, sweep.state.as_str(), args.dir.display());
            print_results(&points, &extrapolations);
            if higher {
                print_shells(&shells, &series, args.k2_max);
            }
        }
        Ok(())
    })
}

/// Builds tables of a sweep from a data directory, without a server.
pub(crate) fn local_tables(dir: &Path, id: u64, tables: &[String]) -> anyhow::Result<Vec<Vec<u8>>> {
    runtime()?.block_on(async {
        let store = open_data_dir(dir).await?;
        stored_sweep(&store, id).await?;
        let mut out = Vec::new();
        for t in tables {
            out.push(build_table_with(&store, SweepId(id), t, &table_context()).await?);
        }
        Ok(out)
    })
}

/// What `--out` asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Out {
    Parquet(PathBuf),
    Csv(PathBuf),
    Stdout,
}

/// The output of `--out F` for `table`: Parquet or CSV by F's extension,
/// `-` for CSV on stdout. With several tables F must hold `{table}`.
pub(crate) fn out_for(out: &str, table: &str, several: bool) -> anyhow::Result<Out> {
    if out == "-" {
        return if several {
            Err(usage("--out -: one table at a time on stdout (or give --out with {table}, e.g. {table}.csv)"))
        } else {
            Ok(Out::Stdout)
        };
    }
    if several && !out.contains("{table}") {
        return Err(usage(format!(
            "--out {out}: with several --table the path must hold {{table}}, e.g. --out {{table}}.parquet"
        )));
    }
    let path = PathBuf::from(out.replace("{table}", table));
    match path.extension().and_then(|e| e.to_str()) {
        Some("parquet") => Ok(Out::Parquet(path)),
        Some("csv") => Ok(Out::Csv(path)),
        _ => Err(usage(format!("--out {out}: the file name must end in .parquet or .csv (or be - for CSV on stdout)"))),
    }
}

/// Parquet bytes as CSV (a header line, then one line per row; an empty
/// table keeps its header).
fn csv_of(parquet: Vec<u8>) -> anyhow::Result<Vec<u8>> {
    let reader = ParquetRecordBatchReaderBuilder::try_new(bytes::Bytes::from(parquet))?.build()?;
    let schema = arrow::array::RecordBatchReader::schema(&reader);
    let mut buf = Vec::new();
    {
        let mut w = arrow::csv::WriterBuilder::new().with_header(true).build(&mut buf);
        // The writer writes the header with the first batch, so a table
        // without rows gets one empty batch.
        w.write(&RecordBatch::new_empty(schema))?;
        for batch in reader {
            w.write(&batch?)?;
        }
    }
    Ok(buf)
}

/// Writes one table's Parquet bytes where `out` says, atomically for files.
/// Returns the bytes written.
pub(crate) fn write_table(parquet: Vec<u8>, out: &Out) -> anyhow::Result<usize> {
    let (bytes, path) = match out {
        Out::Parquet(p) => (parquet, p),
        Out::Csv(p) => (csv_of(parquet)?, p),
        Out::Stdout => {
            let csv = csv_of(parquet)?;
            use std::io::Write;
            std::io::stdout().write_all(&csv).context("writing to stdout")?;
            return Ok(csv.len());
        }
    };
    path.file_name().ok_or_else(|| usage(format!("--out {}: not a file path", path.display())))?;
    granflux_format::atomic::write(path, &bytes)
        .map_err(|e| usage(format!("--out {}: cannot write there ({e})", path.display())))?;
    Ok(bytes.len())
}

/// One cell as JSON (null for a null or a type this printer does not know).
fn cell(col: &dyn Array, r: usize) -> Value {
    if col.is_null(r) {
        return Value::Null;
    }
    let any = col.as_any();
    macro_rules! try_as {
        ($($t:ty),*) => {$(
            if let Some(a) = any.downcast_ref::<$t>() {
                return json!(a.value(r));
            }
        )*};
    }
    try_as!(Float64Array, Float32Array, Int64Array, Int32Array, UInt64Array, UInt32Array, BooleanArray);
    try_as!(StringArray, LargeStringArray);
    Value::Null
}

/// Rows of a table (Parquet bytes) as JSON objects.
pub(crate) fn table_rows(bytes: Vec<u8>) -> anyhow::Result<Vec<Row>> {
    let reader = ParquetRecordBatchReaderBuilder::try_new(bytes::Bytes::from(bytes))?.build()?;
    let mut rows = Vec::new();
    for batch in reader {
        let batch: RecordBatch = batch?;
        for r in 0..batch.num_rows() {
            let mut row = Map::new();
            for (f, col) in batch.schema().fields().iter().zip(batch.columns()) {
                row.insert(f.name().clone(), cell(col.as_ref(), r));
            }
            rows.push(row);
        }
    }
    Ok(rows)
}

fn text(r: &Row, k: &str) -> String {
    match r.get(k) {
        Some(Value::Null) | None => "-".to_string(),
        Some(Value::String(x)) => x.clone(),
        Some(v) => v.to_string(),
    }
}

fn pm(row: &Row, k: &str) -> String {
    match (row.get(k).and_then(Value::as_f64), row.get(&format!("{k}_err")).and_then(Value::as_f64)) {
        (Some(v), Some(e)) => format!("{v:.4}+-{e:.4}"),
        (Some(v), None) => format!("{v:.4}"),
        _ => "-".into(),
    }
}

fn fixed(row: &Row, k: &str, digits: usize) -> String {
    row.get(k).and_then(Value::as_f64).map_or_else(|| "-".into(), |v| format!("{v:.digits$}"))
}

/// The results table: every point with its theory values and N / N_c, and
/// every N -> infinity extrapolation with its chi2 and the c theory.
pub(crate) fn print_results(points: &[Row], extrapolations: &[Row]) {
    println!("points:");
    println!(
        "  {:<5} {:>5} {:>6} {:>6} {:>5} {:>4} {:>16} {:>8} {:>16} {:>16} {:>8} {:>16} {:>6}",
        "eng", "alpha", "N", "f", "cells", "runs", "nu~", "nu~ th", "c", "c paper", "c th", "T_g/T0", "N/N_c"
    );
    for r in points {
        println!(
            "  {:<5} {:>5} {:>6} {:>6} {:>5} {:>4} {:>16} {:>8} {:>16} {:>16} {:>8} {:>16} {:>6}",
            text(r, "engine"),
            text(r, "alpha"),
            text(r, "n"),
            text(r, "f"),
            text(r, "cells"),
            text(r, "n_runs"),
            pm(r, "nu_tilde"),
            fixed(r, "nu_tilde_theory", 4),
            pm(r, "c"),
            pm(r, "c_paper"),
            fixed(r, "c_theory", 4),
            pm(r, "temperature_mean"),
            fixed(r, "n_over_n_critical", 2),
        );
    }
    let mut routes: Vec<&str> = points.iter().filter_map(|r| r.get("estimator").and_then(Value::as_str)).collect();
    routes.sort_unstable();
    routes.dedup();
    let routes = if routes.is_empty() { "the sweep's".to_string() } else { format!("the {}", routes.join(", ")) };
    println!(
        "  (nu~, c: by {routes} route, the columns nu_tilde and c, the one each extrapolation names; c paper: the \
         fitted C(0), eq. 2.11, column c_paper; nu~ th: kinetic theory, standard Sonine; c th: coloured-noise theory; \
         N/N_c: size over the shear-stability limit)"
    );
    println!("extrapolations (N -> infinity):");
    if extrapolations.is_empty() {
        println!("  none (a group needs at least two N values with analysed points)");
    }
    for r in extrapolations {
        println!(
            "  {} ({} sizes, max N/N_c {})",
            text(r, "group_key"),
            text(r, "n_points"),
            fixed(r, "max_n_over_n_critical", 2)
        );
        println!(
            "    nu~_inf {} (chi2/dof {})  nu~'_inf {} (chi2/dof {})",
            pm(r, "nu_tilde_inf"),
            fixed(r, "nu_tilde_chi2_per_dof", 2),
            pm(r, "nu_tilde_prime_inf"),
            fixed(r, "nu_tilde_prime_chi2_per_dof", 2)
        );
        println!(
            "    c_inf ({}, modes {}) {}  paper's (fitted C(0)) {}  theory {} (white noise {})",
            text(r, "estimator"),
            text(r, "modes"),
            pm(r, "c_inf"),
            pm(r, "c_inf_paper"),
            fixed(r, "c_theory", 4),
            fixed(r, "c_theory_white", 4)
        );
        println!(
            "    elastic control {} / paper's {}",
            pm(r, "c_inf_elastic_control"),
            pm(r, "c_inf_paper_elastic_control")
        );
    }
}

/// The route a `shells` row was analysed by (none without an analysis;
/// "" is the paper's, as older records read).
fn route_of(row: &Row) -> Option<Estimator> {
    row.get("estimator").and_then(Value::as_str).and_then(|e| Estimator::parse(if e.is_empty() { "paper" } else { e }))
}

/// One series of the k -> 0 limit: the `shells` rows of one group (N
/// varies) analysed by one route.
struct KSeries<'a> {
    group_key: String,
    route: Estimator,
    rows: Vec<&'a Row>,
}

fn k_series(shells: &[Row]) -> Vec<KSeries<'_>> {
    let mut out: Vec<KSeries<'_>> = Vec::new();
    for row in shells {
        let (Some(key), Some(route)) = (row.get("group_key").and_then(Value::as_str), route_of(row)) else { continue };
        match out.iter_mut().find(|s| s.group_key == key && s.route == route) {
            Some(s) => s.rows.push(row),
            None => out.push(KSeries { group_key: key.to_string(), route, rows: vec![row] }),
        }
    }
    out
}

/// The three quantities of a k -> 0 limit: (name, column), the plain
/// columns, which hold the route of the row's `estimator`.
fn k_quantities() -> [(&'static str, &'static str); 3] {
    let c = RouteColumns::CHOSEN;
    [("c", c.c), ("nu_tilde", c.nu_tilde), ("nu_tilde_prime", c.nu_tilde_prime)]
}

impl KSeries<'_> {
    /// `analysis::klimit` over the series' points of `column` (the route's).
    fn limit(&self, column: &str, k2_max: f64) -> Result<KLimit, String> {
        let err = format!("{column}_err");
        let points: Vec<KPoint> = self
            .rows
            .iter()
            .filter_map(|r| {
                let num = |k: &str| r.get(k).and_then(Value::as_f64);
                let box_ratio = num("n_over_n_critical").filter(|x| x.is_finite()).unwrap_or(0.0);
                Some(KPoint { k2: num("k_tilde_sq")?, value: num(column)?, err: num(&err)?, box_ratio })
            })
            .collect();
        k_limit(&points, k2_max).map_err(|e| e.to_string())
    }

    fn json(&self, k2_max: f64) -> Value {
        let mut out = Map::new();
        out.insert("group_key".into(), json!(self.group_key));
        out.insert("route".into(), json!(self.route.name()));
        out.insert("k2_max".into(), json!(k2_max));
        for (name, column) in k_quantities() {
            let v = match self.limit(column, k2_max) {
                Ok(l) => crate::cmd::klimit::limit_json(&l),
                Err(why) => json!({ "error": why }),
            };
            out.insert(format!("{name}_inf"), v);
        }
        Value::Object(out)
    }
}

/// The per-shell rows of a sweep with shells above 1 and the k -> 0 limit
/// of every series, all by the route each point's analysis chose.
fn print_shells(shells: &[Row], series: &[KSeries<'_>], k2_max: f64) {
    println!("shells (every wavevector shell m^2 + n^2 of every point):");
    println!(
        "  {:<5} {:>5} {:>6} {:>5} {:>7} {:>8} {:>4} {:>16} {:>16} {:>8}",
        "eng", "alpha", "N", "shell", "k~", "N/shell", "runs", "nu~", "c", "route"
    );
    for r in shells {
        let route = route_of(r);
        let cols = route.map(|_| RouteColumns::CHOSEN);
        println!(
            "  {:<5} {:>5} {:>6} {:>5} {:>7} {:>8} {:>4} {:>16} {:>16} {:>8}",
            text(r, "engine"),
            text(r, "alpha"),
            text(r, "n"),
            text(r, "shell"),
            fixed(r, "k_tilde", 4),
            fixed(r, "n_equivalent", 1),
            text(r, "n_runs"),
            cols.map_or("-".into(), |c| pm(r, c.nu_tilde)),
            cols.map_or("-".into(), |c| pm(r, c.c)),
            route.map_or("-", |e| e.name()),
        );
    }
    println!("k -> 0 limits (points with k~^2 <= {k2_max}; value +- statistical +- model error, the form chosen):");
    for s in series {
        println!("  {} (route {})", s.group_key, s.route.name());
        for (name, column) in k_quantities() {
            match s.limit(column, k2_max) {
                Ok(l) => println!(
                    "    {:<18} {:.5} +- {:.5} +- {:.5} (total {:.5}; {}{}, {} points)",
                    format!("{name}_inf"),
                    l.value,
                    l.stat_err,
                    l.model_err,
                    l.total_err,
                    l.chosen.name(),
                    if l.none_passed { "; no form passes chi^2" } else { "" },
                    l.n_points
                ),
                Err(why) => println!("    {:<18} not fitted: {why}", format!("{name}_inf")),
            }
        }
    }
}

/// What the tables built here record about this build.
fn table_context() -> TableContext {
    TableContext { git_revision: crate::cmd::simulate::GIT_REVISION.to_string() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_picks_the_format_by_extension_and_refuses_others_by_name() {
        assert_eq!(out_for("p.parquet", "points", false).unwrap(), Out::Parquet("p.parquet".into()));
        assert_eq!(out_for("d/p.csv", "points", false).unwrap(), Out::Csv("d/p.csv".into()));
        assert_eq!(out_for("-", "points", false).unwrap(), Out::Stdout);
        assert_eq!(out_for("{table}.csv", "runs", true).unwrap(), Out::Csv("runs.csv".into()));
        let err = out_for("points.txt", "points", false).unwrap_err().to_string();
        assert!(err.contains("--out points.txt") && err.contains(".parquet or .csv"), "{err}");
        let err = out_for("points", "points", false).unwrap_err().to_string();
        assert!(err.contains(".parquet or .csv"), "{err}");
        let err = out_for("all.csv", "points", true).unwrap_err().to_string();
        assert!(err.contains("{table}"), "{err}");
        assert!(out_for("-", "points", true).is_err());
    }
}
