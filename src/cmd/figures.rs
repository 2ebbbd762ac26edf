//! `granflux figures DATA_DIR --out DIR`: the paper's Figs. 1-6 and the
//! k-spectrum (when the sweep samples shells above 1) from the public
//! tables, drawn by `granflux-figures`.
//!
//! The tables come from a data directory (the coordinator's table builder,
//! exactly what `granflux pull` would return for each selected sweep) or
//! from Parquet files given with `--tables` (pulled earlier, perhaps on
//! another machine). This file only reads them, picks the sweeps, and
//! writes the files the library draws.

use std::path::{Path, PathBuf};

use anyhow::Context;
use granflux_coordinator::{DB_FILE, PointRow, Store, SweepRow, TableContext, build_table_with, schema_versions};
use granflux_figures::{Choice, FiguresError, Format, Size, Tables, encode, paper_figures};

use crate::usage::usage;
// Quiet on a closed pipe (`| head`) instead of a panic (src/out.rs).
use crate::outln as println;

/// The tables the figures read, in the order a reader meets them.
const FIGURE_TABLES: [&str; 6] = ["points", "correlations", "extrapolations", "runs", "timeseries", "shells"];

/// Arguments of `granflux figures`.
#[derive(Debug, clap::Args)]
pub(crate) struct FiguresArgs {
    /// A coordinator's data directory (`granflux run --data DIR`,
    /// `granflux coordinator --data DIR`); it is only read. Omit it when
    /// giving `--tables`.
    #[arg(required_unless_present = "tables")]
    data: Option<PathBuf>,
    /// Pulled Parquet tables instead of a data directory (`granflux pull
    /// ... --table T --out F`; which table each is comes from its metadata).
    /// Give the newest sweep's first: a point stored twice counts once.
    #[arg(long, num_args = 1.., conflicts_with_all = ["data", "sweep"])]
    tables: Vec<PathBuf>,
    /// Output directory for the files (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Which sweep: an id, a name (the newest sweep of that name), or `all`
    /// (every sweep; a parameter point stored twice counts once, the newest).
    /// Default: the newest sweep with analysed points.
    #[arg(long)]
    sweep: Option<String>,
    /// Output formats, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "png,svg")]
    format: Vec<FormatArg>,
    /// Width: one journal column (3.375 in) or the text width (7 in).
    #[arg(long, value_enum, default_value = "single")]
    size: SizeArg,
    /// Restitution coefficient of Figs. 1-3 (default: 0.8 as in the paper
    /// when stored, else the alpha with the most variants).
    #[arg(long)]
    alpha: Option<f64>,
    /// N of Figs. 1 and 2 (default: 1000 as in the paper when stored, else
    /// the N with the most variants).
    #[arg(long)]
    n: Option<usize>,
    /// The k-spectrum's k -> 0 fit uses the points with k~^2 up to this
    /// (units of k~^2 = (|k| lambda0)^2; as `granflux klimit --k2-max`).
    #[arg(long, default_value_t = granflux_analysis::kspectrum::DEFAULT_K2_MAX)]
    k2_max: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum FormatArg {
    Png,
    Svg,
    Pdf,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SizeArg {
    Single,
    Double,
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")
}

/// The selected sweeps' tables from a data directory, newest sweep first,
/// and a description of the source. A directory without a database is
/// refused before anything could be created there, and so is a database at
/// another schema version (opening it through `Store::open` would migrate
/// it, perhaps under a live coordinator).
fn tables_of_data_dir(dir: &Path, choice: Option<&str>) -> anyhow::Result<(Tables, String)> {
    if !dir.is_dir() {
        return Err(usage(format!("{}: no such data directory", dir.display())));
    }
    if !dir.join(DB_FILE).is_file() {
        return Err(usage(format!("{}: not a granflux data directory (no {DB_FILE} in it)", dir.display())));
    }
    runtime()?.block_on(async {
        let (applied, known) = schema_versions(dir)
            .await
            .map_err(|e| usage(format!("{}: not a granflux database ({e})", dir.join(DB_FILE).display())))?;
        if applied != known {
            let last = |v: &[i64]| v.last().copied().unwrap_or(0);
            return Err(usage(format!(
                "{}: the database is at schema version {}, this granflux expects {}; a reader does not migrate it \
                 (draw with the granflux that wrote it, or open it once with this version's `granflux coordinator`)",
                dir.display(),
                last(&applied),
                last(&known)
            )));
        }
        let store =
            Store::open_reader(dir).await.with_context(|| format!("opening the data directory {}", dir.display()))?;
        let sweeps = store.sweeps().await?;
        if sweeps.is_empty() {
            return Err(usage(format!("{}: no sweeps stored in this data directory", dir.display())));
        }
        let points = store.points(None).await?;
        let selected = select_sweeps(&sweeps, &points, choice).map_err(|e| usage(format!("{}: {e}", dir.display())))?;
        let mut tables = Tables::new();
        for sweep in &selected {
            for table in FIGURE_TABLES {
                let bytes = build_table_with(&store, sweep.id, table, &table_context())
                    .await
                    .with_context(|| format!("building table {table} of sweep {}", sweep.id))?;
                let origin = format!("table {table} of sweep {}", sweep.id);
                tables.add_parquet(bytes.into(), &origin)?;
            }
        }
        let source = match selected.as_slice() {
            [one] => format!("sweep {} ({}) of {}", one.id, one.name, dir.display()),
            many => format!("{} sweeps of {}", many.len(), dir.display()),
        };
        Ok((tables, source))
    })
}

/// The sweeps to draw, newest first. `sweeps` is newest first.
fn select_sweeps(sweeps: &[SweepRow], points: &[PointRow], choice: Option<&str>) -> Result<Vec<SweepRow>, String> {
    let known = || sweeps.iter().map(|s| format!("{} ({})", s.id, s.name)).collect::<Vec<_>>().join(", ");
    match choice {
        Some("all") => Ok(sweeps.to_vec()),
        Some(c) => {
            let found = match c.parse::<u64>() {
                Ok(id) => sweeps.iter().find(|s| s.id.0 == id),
                Err(_) => sweeps.iter().find(|s| s.name == c),
            };
            found
                .map(|s| vec![s.clone()])
                .ok_or_else(|| format!("--sweep {c}: no such sweep (stored: {}, or all)", known()))
        }
        None => {
            let analysed = |s: &SweepRow| points.iter().any(|p| p.sweep == s.id && p.analysis.is_some());
            Ok(vec![sweeps.iter().find(|s| analysed(s)).unwrap_or(&sweeps[0]).clone()])
        }
    }
}

/// Pulled Parquet files, in the order given.
fn tables_of_files(files: &[PathBuf]) -> anyhow::Result<(Tables, String)> {
    let mut tables = Tables::new();
    for f in files {
        let bytes = std::fs::read(f).map_err(|e| usage(format!("--tables {}: cannot read it ({e})", f.display())))?;
        tables.add_parquet(bytes.into(), &f.display().to_string()).map_err(|e| usage(format!("--tables {e}")))?;
    }
    Ok((tables, format!("{} table files", files.len())))
}

/// A library error as exit code 2 when it is the user's input.
fn classify(e: FiguresError) -> anyhow::Error {
    if e.is_bad_input() { usage(e.to_string()) } else { anyhow::Error::new(e) }
}

pub(crate) fn run(args: FiguresArgs) -> anyhow::Result<()> {
    let mut formats: Vec<Format> = args
        .format
        .iter()
        .map(|f| match f {
            FormatArg::Png => Format::Png,
            FormatArg::Svg => Format::Svg,
            FormatArg::Pdf => Format::Pdf,
        })
        .collect();
    formats.dedup();
    let size = match args.size {
        SizeArg::Single => Size::Single,
        SizeArg::Double => Size::Double,
    };
    let (tables, source) = match &args.data {
        Some(dir) => tables_of_data_dir(dir, args.sweep.as_deref())?,
        None => tables_of_files(&args.tables)?,
    };
    if !(args.k2_max.is_finite() && args.k2_max > 0.0) {
        return Err(usage(format!("--k2-max {}: must be a number > 0 (units of k~^2)", args.k2_max)));
    }
    let choice = Choice { alpha: args.alpha, n: args.n, k2_max: Some(args.k2_max) };
    let figures = paper_figures(&tables, &choice).map_err(classify)?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| usage(format!("--out {}: cannot create it ({e})", args.out.display())))?;
    let (mut written, mut drawn, mut skipped) = (0, 0, Vec::new());
    for (name, figure) in &figures {
        match figure {
            Ok(figure) => {
                for &format in &formats {
                    let bytes = encode(figure, format, size).map_err(classify)?;
                    let path = args.out.join(format!("{}.{}", figure.file, format.ext()));
                    granflux_format::atomic::write_with(&path, |tmp| std::fs::write(tmp, &bytes))
                        .with_context(|| format!("writing {}", path.display()))?;
                    println!("{}", path.display());
                    written += 1;
                }
                drawn += 1;
            }
            Err(why) => {
                eprintln!("{name}: skipped, {why}");
                skipped.push(*name);
            }
        }
    }
    if drawn == 0 {
        anyhow::bail!("nothing to draw from {source} (no analysed points or finished runs)");
    }
    let skipped = if skipped.is_empty() { String::new() } else { format!("; skipped {}", skipped.join(", ")) };
    eprintln!(
        "figures: {drawn} of {} drawn from {source}, {written} files in {}{skipped}",
        figures.len(),
        args.out.display()
    );
    Ok(())
}

/// What the tables built here record about this build.
fn table_context() -> TableContext {
    TableContext { git_revision: crate::cmd::simulate::GIT_REVISION.to_string() }
}
