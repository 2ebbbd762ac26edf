//! `granflux figures DATA_DIR --out DIR`: the paper's Figs. 1-6 from a data
//! directory's stored results, as PNG and SVG.
//!
//! The data comes from the coordinator's store: points (parameters and the
//! analysis of each: correlation, nu~, nu~', c with errors), the run files of
//! finished jobs (T_g(tau)) and the N -> infinity extrapolations. Each figure
//! is first built as a [`Plot`], plain data (series of points with error
//! bars or bands, axes, legend), then drawn by one renderer on the bitmap
//! and the SVG backend. A figure whose data is missing is skipped with a
//! one-line note; the others are still drawn.
//!
//! Text is drawn with the DejaVu Sans font embedded from `assets/fonts/`
//! (plotters' `ab_glyph` feature), so no system font library is needed.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::Context;
use granflux_analysis::report::NEAR_CRITICAL;
use granflux_analysis::theory::{Sonine, c_coloured_noise, c_white_noise, nu_tilde};
use granflux_coordinator::lifecycle::JobStatus;
use granflux_coordinator::store::{PointRow, Store, SweepRow};
use granflux_coordinator::tables::schema_versions;
use granflux_format::{EngineKind, RunSpec, read_timeseries};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::element::ComposedElement;
use plotters::prelude::*;
use serde_json::Value;

use crate::usage::usage;

/// The coordinator's database file inside a data directory.
use granflux_coordinator::store::DB_FILE;
/// The paper's (alpha, N) for Figs. 1-3.
const PAPER_ALPHA: f64 = 0.8;
const PAPER_N: usize = 1000;
/// Time bins of the T_g(tau) curves (each bin averages its samples).
const TEMPERATURE_BINS: usize = 100;
/// Lowest C_perp(tau) / C_perp(0) shown on the log axis.
const CORRELATION_FLOOR: f64 = 0.01;
/// Image size in pixels (the SVG uses the same coordinates).
const SIZE: (u32, u32) = (1400, 800);
/// Share of the width given to the plot; the legend takes the rest.
const PLOT_SHARE: f64 = 0.64;

static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Arguments of `granflux figures`.
#[derive(Debug, clap::Args)]
pub(crate) struct FiguresArgs {
    /// A coordinator's data directory (`granflux run --data DIR`,
    /// `granflux coordinator --data DIR`); it is only read.
    data: PathBuf,
    /// Output directory for the PNG and SVG files (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Which sweep: an id, a name (the newest sweep of that name), or `all`
    /// (every sweep; a parameter point stored twice counts once, the newest).
    /// Default: the newest sweep with analysed points.
    #[arg(long)]
    sweep: Option<String>,
    /// Output formats, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "png,svg")]
    format: Vec<Format>,
    /// Restitution coefficient of Figs. 1-3 (default: 0.8 as in the paper
    /// when stored, else the alpha with the most variants).
    #[arg(long)]
    alpha: Option<f64>,
    /// N of Figs. 1 and 2 (default: 1000 as in the paper when stored, else
    /// the N with the most variants).
    #[arg(long)]
    n: Option<usize>,
}

/// An output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Format {
    Png,
    Svg,
}

impl Format {
    fn ext(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Svg => "svg",
        }
    }
}

// ---------------------------------------------------------------------------
// Stored data.

/// One stored parameter point, with its finished jobs' run files.
struct Point {
    spec: RunSpec,
    group_key: String,
    analysis: Option<Value>,
    runs: Vec<PathBuf>,
}

impl Point {
    fn num(&self, k: &str) -> Option<f64> {
        self.analysis.as_ref().and_then(|a| a.get(k)).and_then(Value::as_f64).filter(|v| v.is_finite())
    }
    fn is_md(&self) -> bool {
        self.spec.engine == EngineKind::Md
    }
    fn near_critical(&self) -> bool {
        self.num("n_over_n_critical").is_some_and(|r| r >= NEAR_CRITICAL)
    }
}

/// One group's N -> infinity fit, as stored.
struct Extrapolation {
    group_key: String,
    v: Value,
}

impl Extrapolation {
    fn num(&self, k: &str) -> Option<f64> {
        self.v.get(k).and_then(Value::as_f64).filter(|v| v.is_finite())
    }
}

/// What the figures are drawn from.
struct Stored {
    points: Vec<Point>,
    extrapolations: Vec<Extrapolation>,
    /// Which sweeps, for the summary line.
    source: String,
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")
}

/// Opens the data directory and reads the selected sweeps. A directory
/// without a database is refused before anything could be created there,
/// and so is a database at another schema version (opening it through
/// `Store::open` would migrate it, perhaps under a live coordinator).
fn load(dir: &Path, choice: Option<&str>) -> anyhow::Result<Stored> {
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
        let store = Store::open(dir).await.with_context(|| format!("opening the data directory {}", dir.display()))?;
        let sweeps = store.sweeps().await?;
        if sweeps.is_empty() {
            return Err(usage(format!("{}: no sweeps stored in this data directory", dir.display())));
        }
        let all_points = store.points(None).await?;
        let selected =
            select_sweeps(&sweeps, &all_points, choice).map_err(|e| usage(format!("{}: {e}", dir.display())))?;
        let jobs = store.jobs(None).await?;
        let mut points: Vec<Point> = Vec::new();
        // Newest sweep first, so that with `all` the newest copy of a point wins.
        for sweep in &selected {
            let mut sweep_points: Vec<&PointRow> = all_points.iter().filter(|p| p.sweep == sweep.id).collect();
            sweep_points.sort_by_key(|p| p.id.0);
            for p in sweep_points {
                let duplicate = points.iter().any(|q| q.group_key == p.group_key && q.spec.n == p.spec.n);
                if duplicate {
                    continue;
                }
                let runs = jobs
                    .iter()
                    .filter(|j| j.point == p.id && j.state == JobStatus::Done)
                    .filter_map(|j| j.run_path.as_ref().map(|r| dir.join(r)))
                    .collect();
                points.push(Point {
                    spec: p.spec.clone(),
                    group_key: p.group_key.clone(),
                    analysis: p.analysis.as_ref().map(|a| serde_json::to_value(a).expect("a record serialises")),
                    runs,
                });
            }
        }
        let mut extrapolations: Vec<Extrapolation> = Vec::new();
        for sweep in &selected {
            for (group_key, v) in store.extrapolations(sweep.id).await? {
                if !extrapolations.iter().any(|e| e.group_key == group_key) {
                    let v = serde_json::to_value(&v).expect("a record serialises");
                    extrapolations.push(Extrapolation { group_key, v });
                }
            }
        }
        let source = match selected.as_slice() {
            [one] => format!("sweep {} ({})", one.id, one.name),
            many => format!("{} sweeps", many.len()),
        };
        Ok(Stored { points, extrapolations, source })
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

// ---------------------------------------------------------------------------
// Plots as data.

/// A marker shape.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Marker {
    Circle,
    Square,
    Diamond,
    Triangle,
    InvTriangle,
    Pentagon,
}

const DSMC_MARKERS: [Marker; 5] =
    [Marker::Circle, Marker::Diamond, Marker::Triangle, Marker::InvTriangle, Marker::Pentagon];

/// How a series' points are joined.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Line {
    None,
    Solid,
    Dashed,
    Dotted,
}

/// How a series' errors are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Errors {
    None,
    /// A vertical bar at every `every`-th point, starting at `offset`.
    Bars {
        every: usize,
        offset: usize,
    },
    /// A shaded band of +- one error.
    Band,
}

/// A point with its (one standard error) uncertainty; `err` is 0 when unknown.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pt {
    x: f64,
    y: f64,
    err: f64,
}

/// One series; a series without points is a legend entry only.
#[derive(Debug, Clone)]
struct Series {
    label: Option<String>,
    color: RGBColor,
    line: Line,
    marker: Option<Marker>,
    hollow: bool,
    errors: Errors,
    points: Vec<Pt>,
}

impl Series {
    fn new(label: impl Into<Option<String>>, color: RGBColor) -> Self {
        Series {
            label: label.into(),
            color,
            line: Line::None,
            marker: None,
            hollow: false,
            errors: Errors::None,
            points: Vec::new(),
        }
    }
    fn line(mut self, line: Line) -> Self {
        self.line = line;
        self
    }
    fn marker(mut self, marker: Marker) -> Self {
        self.marker = Some(marker);
        self
    }
    fn hollow(mut self, hollow: bool) -> Self {
        self.hollow = hollow;
        self
    }
    fn errors(mut self, errors: Errors) -> Self {
        self.errors = errors;
        self
    }
    fn points(mut self, points: Vec<Pt>) -> Self {
        self.points = points;
        self
    }
}

/// A figure: what to draw, independent of the backend.
#[derive(Debug, Clone)]
struct Plot {
    /// File stem (`fig1_temperature` -> `fig1_temperature.png`).
    file: &'static str,
    title: String,
    x_label: String,
    y_label: String,
    x_range: (f64, f64),
    y_range: (f64, f64),
    y_log: bool,
    /// Lines of text above the legend (parameters common to every series).
    notes: Vec<String>,
    series: Vec<Series>,
}

const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
    RGBColor(188, 189, 34),
    RGBColor(127, 127, 127),
];
const INK: RGBColor = RGBColor(30, 30, 30);

fn color(k: usize) -> RGBColor {
    PALETTE[k % PALETTE.len()]
}

/// A number as a short text: 0.8, 10, 2.5e-3.
fn short(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-4..1e5).contains(&a) {
        return format!("{v:.1e}");
    }
    let s = format!("{v:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// A log-axis tick: 1, 2 and 5 times a power of ten, others unlabelled.
fn log_tick(v: f64) -> String {
    let mantissa = v / 10f64.powf((v.log10() + 1e-9).floor());
    if [1.0, 2.0, 5.0].iter().any(|m| (mantissa - m).abs() < 1e-6) { short(v) } else { String::new() }
}

/// A DSMC point's cell grid: "m_c = 15×15".
fn cells_text(cells: usize) -> String {
    if cells == 1 { "m_c = 1 (homogeneous)".into() } else { format!("m_c = {cells}×{cells}") }
}

/// Legend labels for points drawn together: the engine, m_c and f, and dt
/// and the collision scheme only where they differ between the points.
fn point_labels(specs: &[&RunSpec]) -> Vec<String> {
    let dsmc: Vec<_> = specs.iter().filter_map(|s| s.dsmc.as_ref()).collect();
    let dt_varies = dsmc.windows(2).any(|w| w[0].dt != w[1].dt);
    let scheme_varies = dsmc.windows(2).any(|w| w[0].scheme != w[1].scheme);
    specs
        .iter()
        .map(|s| match &s.dsmc {
            None => "MD".to_string(),
            Some(d) => {
                let mut l = format!("DSMC {}, f = {}", cells_text(d.cells), short(d.f));
                if dt_varies {
                    l.push_str(&format!(", Δt = {} t*", short(d.dt)));
                }
                if scheme_varies {
                    l.push_str(&format!(", {}", d.scheme.as_str()));
                }
                l
            }
        })
        .collect()
}

/// A group key without its alpha: what stays fixed along a Fig. 4-6 curve.
fn variant_of(group_key: &str) -> String {
    group_key.split(' ').filter(|t| !t.starts_with("alpha=")).collect::<Vec<_>>().join(" ")
}

/// A variant's legend text from its group key: "MD", "DSMC f = 10, N~_c = 25 (N_c = 2.5)".
fn variant_label(variant: &str) -> String {
    let get = |k: &str| variant.split(' ').find_map(|t| t.strip_prefix(k)).and_then(|v| v.parse::<f64>().ok());
    if variant.contains("engine=md") {
        return "MD".into();
    }
    let f = get("f=");
    let mut l = format!("DSMC f = {}", f.map(short).unwrap_or_else(|| "?".into()));
    if let Some(c) = get("fictive_per_cell=") {
        l.push_str(&format!(", N~_c = {}", short(c)));
        if let Some(f) = f {
            l.push_str(&format!(" (N_c = {})", short((c / f * 100.0).round() / 100.0)));
        }
    }
    if let Some(c) = get("cells=") {
        l.push_str(&format!(", {}", cells_text(c as usize)));
    }
    l
}

/// Legend texts of several variants: `variant_label`, and where two would
/// read the same, the key tokens that tell them apart ("collisions=ntc").
fn distinct_labels(variants: &[String]) -> Vec<String> {
    let base: Vec<String> = variants.iter().map(|v| variant_label(v)).collect();
    variants
        .iter()
        .zip(&base)
        .map(|(v, label)| {
            let twins: Vec<&String> = variants.iter().zip(&base).filter(|(_, l)| *l == label).map(|(w, _)| w).collect();
            if twins.len() < 2 {
                return label.clone();
            }
            let shared = |t: &&str| twins.iter().all(|w| w.split(' ').any(|u| u == *t));
            let own: Vec<&str> = v.split(' ').filter(|t| !shared(t)).collect();
            format!("{label}, {}", own.join(" "))
        })
        .collect()
}

/// Padded range covering values with their errors.
fn range_of(values: impl Iterator<Item = (f64, f64)>, include: &[f64]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (v, e) in values.chain(include.iter().map(|&v| (v, 0.0))) {
        if v.is_finite() {
            let e = if e.is_finite() { e } else { 0.0 };
            lo = lo.min(v - e);
            hi = hi.max(v + e);
        }
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo { 0.08 * (hi - lo) } else { 0.1 * lo.abs().max(1e-3) };
    (lo - pad, hi + pad)
}

fn mean_and_sem(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// Bins each run's (tau, T) into `bins` equal intervals of the time all runs
/// cover, and returns per bin the mean over runs and its standard error.
fn binned_mean(runs: &[(Vec<f64>, Vec<f64>)], bins: usize) -> Vec<Pt> {
    let start = runs.iter().filter_map(|(t, _)| t.first().copied()).fold(f64::NEG_INFINITY, f64::max);
    let end = runs.iter().filter_map(|(t, _)| t.last().copied()).fold(f64::INFINITY, f64::min);
    if runs.is_empty() || end.partial_cmp(&start) != Some(std::cmp::Ordering::Greater) {
        return Vec::new();
    }
    let width = (end - start) / bins as f64;
    let per_run: Vec<Vec<Option<f64>>> = runs
        .iter()
        .map(|(tau, temp)| {
            let mut sum = vec![0.0; bins];
            let mut count = vec![0usize; bins];
            for (&t, &v) in tau.iter().zip(temp) {
                if t < start || t > end || !v.is_finite() {
                    continue;
                }
                let b = (((t - start) / width) as usize).min(bins - 1);
                sum[b] += v;
                count[b] += 1;
            }
            sum.iter().zip(&count).map(|(&s, &c)| (c > 0).then(|| s / c as f64)).collect()
        })
        .collect();
    (0..bins)
        .filter_map(|b| {
            let vals: Vec<f64> = per_run.iter().filter_map(|r| r[b]).collect();
            (!vals.is_empty()).then(|| {
                let (y, err) = mean_and_sem(&vals);
                Pt { x: start + (b as f64 + 0.5) * width, y, err }
            })
        })
        .collect()
}

/// The (alpha, N) of Figs. 1 and 2: as asked, else the paper's when stored,
/// else the pair with the most points (closest to the paper's on ties).
fn focus(points: &[Point], alpha: Option<f64>, n: Option<usize>) -> anyhow::Result<Option<(f64, usize)>> {
    let same = |a: f64, b: f64| (a - b).abs() < 1e-9;
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for p in points {
        match pairs.iter_mut().find(|(a, n, _)| same(*a, p.spec.alpha) && *n == p.spec.n) {
            Some(entry) => entry.2 += 1,
            None => pairs.push((p.spec.alpha, p.spec.n, 1)),
        }
    }
    if let Some(a) = alpha
        && !pairs.iter().any(|(pa, _, _)| same(*pa, a))
    {
        let stored: Vec<_> = pairs.iter().map(|(a, _, _)| short(*a)).collect();
        return Err(usage(format!("--alpha {a}: no stored point has this alpha (stored: {})", stored.join(", "))));
    }
    if let Some(want) = n
        && !pairs.iter().any(|(a, pn, _)| *pn == want && alpha.is_none_or(|x| same(x, *a)))
    {
        let stored: Vec<_> = pairs.iter().map(|(_, n, _)| n.to_string()).collect();
        return Err(usage(format!("--n {want}: no stored point has this N (stored: {})", stored.join(", "))));
    }
    pairs.retain(|(a, pn, _)| alpha.is_none_or(|x| same(x, *a)) && n.is_none_or(|x| x == *pn));
    let distance = |a: f64, pn: usize| ((a - PAPER_ALPHA).abs(), ((pn as f64) / PAPER_N as f64).ln().abs());
    pairs.sort_by(|x, y| {
        let paper = |p: &(f64, usize, usize)| !(same(p.0, PAPER_ALPHA) && p.1 == PAPER_N);
        paper(x).cmp(&paper(y)).then(y.2.cmp(&x.2)).then(distance(x.0, x.1).partial_cmp(&distance(y.0, y.1)).unwrap())
    });
    Ok(pairs.first().map(|&(a, n, _)| (a, n)))
}

/// The points at (alpha, N) passing `keep`, one per physical parameter set
/// (a point stored in two groups, e.g. by cells and by N~_c, or in two
/// sweeps, counts once: the copy with the most runs).
fn points_at(stored: &Stored, (alpha, n): (f64, usize), keep: impl Fn(&Point) -> bool) -> Vec<&Point> {
    let physics = |p: &Point| {
        let d = p.spec.dsmc.as_ref();
        (p.spec.engine, d.map(|d| (d.f.to_bits(), d.cells, d.dt.to_bits(), d.scheme)))
    };
    let mut out: Vec<&Point> = Vec::new();
    for p in stored.points.iter().filter(|p| p.spec.alpha == alpha && p.spec.n == n && keep(p)) {
        match out.iter_mut().find(|q| physics(q) == physics(p)) {
            Some(q) if q.runs.len() < p.runs.len() => *q = p,
            Some(_) => {}
            None => out.push(p),
        }
    }
    by_variant(&mut out);
    out
}

/// Sorts points MD first, then DSMC by cells, f, dt.
fn by_variant(points: &mut [&Point]) {
    let key = |p: &Point| {
        let d = p.spec.dsmc.as_ref();
        (p.spec.engine != EngineKind::Md, d.map_or(0, |d| d.cells), d.map_or(0.0, |d| d.f), d.map_or(0.0, |d| d.dt))
    };
    points.sort_by(|a, b| key(a).partial_cmp(&key(b)).unwrap_or(std::cmp::Ordering::Equal));
}

fn common_notes(alpha: f64, n: Option<usize>, density: f64) -> Vec<String> {
    let mut v = vec![format!("α = {}", short(alpha))];
    if let Some(n) = n {
        v.push(format!("N = {n}"));
    }
    v.push(format!("n σ² = {}", short(density)));
    vec![v.join(", ")]
}

/// Fig. 1: T_g(tau) of MD and every DSMC variant at one (alpha, N), mean
/// over runs in time bins with a band of +- one standard error.
fn fig1(stored: &Stored, (alpha, n): (f64, usize)) -> anyhow::Result<Result<Plot, String>> {
    let here = points_at(stored, (alpha, n), |p| !p.runs.is_empty());
    if here.is_empty() {
        return Ok(Err(format!("no finished runs at alpha = {alpha}, N = {n}")));
    }
    let labels = point_labels(&here.iter().map(|p| &p.spec).collect::<Vec<_>>());
    let mut series = Vec::new();
    let mut all = Vec::new();
    for (k, (p, label)) in here.iter().zip(labels).enumerate() {
        let mut runs = Vec::new();
        for path in &p.runs {
            let ts = read_timeseries(path).with_context(|| format!("reading {}", path.display()))?;
            runs.push((ts.tau, ts.temperature));
        }
        let pts = binned_mean(&runs, TEMPERATURE_BINS);
        all.extend(pts.iter().copied());
        let label = format!("{label} ({} runs)", runs.len());
        series.push(Series::new(label, color(k)).line(Line::Solid).errors(Errors::Band).points(pts));
    }
    let x_range = (0.0, all.iter().map(|p| p.x).fold(0.0, f64::max) * 1.02);
    let y_range = range_of(all.iter().map(|p| (p.y, p.err)), &[1.0]);
    series.push(
        Series::new("T_g = T_0 (stationary HCS)".to_string(), INK)
            .line(Line::Dashed)
            .points(vec![Pt { x: x_range.0, y: 1.0, err: 0.0 }, Pt { x: x_range.1, y: 1.0, err: 0.0 }]),
    );
    Ok(Ok(Plot {
        file: "fig1_temperature",
        title: "Fig. 1: granular temperature T_g(τ)".into(),
        x_label: "τ [t*]".into(),
        y_label: "T_g / T_0".into(),
        x_range,
        y_range,
        y_log: false,
        notes: [common_notes(alpha, Some(n), here[0].spec.density), vec!["bands: ± 1 s.e. over runs".into()]].concat(),
        series,
    }))
}

/// C_perp(lag) / C_perp(0) of a point, with errors, while above the floor.
fn normalized_correlation(p: &Point) -> Option<Vec<Pt>> {
    let a = p.analysis.as_ref()?;
    let arr = |k: &str| -> Vec<f64> {
        a.get(k)
            .and_then(Value::as_array)
            .map(|v| v.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
            .unwrap_or_default()
    };
    let (lags, c, err) = (arr("lag_tau"), arr("c_lag"), arr("c_lag_err"));
    let c0 = *c.first()?;
    if c0.is_nan() || c0 <= 0.0 || lags.len() != c.len() {
        return None;
    }
    Some(
        lags.iter()
            .zip(&c)
            .enumerate()
            .map(|(k, (&x, &y))| Pt { x, y: y / c0, err: err.get(k).copied().unwrap_or(0.0) / c0 })
            .collect(),
    )
}

/// Series of normalised correlations with error bars every few lags, each
/// drawn until it first falls below the floor (the noise beyond says
/// nothing), on a common axis a little past the slowest one.
fn correlation_series(curves: Vec<(String, RGBColor, Line, Vec<Pt>)>) -> (Vec<Series>, f64) {
    let curves: Vec<_> = curves
        .into_iter()
        .map(|(label, color, line, pts)| {
            let end = pts.iter().position(|p| p.y.is_nan() || p.y < CORRELATION_FLOOR).unwrap_or(pts.len());
            (label, color, line, pts[..end].to_vec())
        })
        .collect();
    let slowest = curves.iter().filter_map(|c| c.3.last().map(|p| p.x)).fold(0.0, f64::max);
    let x_max = if slowest > 0.0 { 1.1 * slowest } else { 1.0 };
    let count = curves.len().max(1);
    let series = curves
        .into_iter()
        .enumerate()
        .map(|(k, (label, color, line, pts))| {
            let pts: Vec<Pt> = pts.into_iter().filter(|p| p.x <= x_max).collect();
            let every = (pts.len() / 16).max(1);
            Series::new(label, color).line(line).errors(Errors::Bars { every, offset: k * every / count }).points(pts)
        })
        .collect();
    (series, x_max)
}

fn correlation_plot(file: &'static str, title: String, notes: Vec<String>, series: Vec<Series>, x_max: f64) -> Plot {
    Plot {
        file,
        title,
        x_label: "τ [t*]".into(),
        y_label: "C⊥(τ) / C⊥(0)".into(),
        x_range: (0.0, x_max),
        // Just below the floor, so that its power of ten gets a tick.
        y_range: (CORRELATION_FLOOR * 0.999, 1.5),
        y_log: true,
        notes: [notes, vec!["bars: ± 1 s.e. (jackknife over runs)".into()]].concat(),
        series,
    }
}

/// Fig. 2: C_perp(tau) of MD and the homogeneous and inhomogeneous DSMC
/// variants at one (alpha, N).
fn fig2(stored: &Stored, (alpha, n): (f64, usize)) -> Result<Plot, String> {
    let here = points_at(stored, (alpha, n), |p| normalized_correlation(p).is_some());
    if here.is_empty() {
        return Err(format!("no analysed points at alpha = {alpha}, N = {n}"));
    }
    let labels = point_labels(&here.iter().map(|p| &p.spec).collect::<Vec<_>>());
    let curves = here
        .iter()
        .zip(labels)
        .enumerate()
        .map(|(k, (p, l))| (l, color(k), Line::Solid, normalized_correlation(p).unwrap_or_default()))
        .collect();
    let (series, x_max) = correlation_series(curves);
    let notes = common_notes(alpha, Some(n), here[0].spec.density);
    Ok(correlation_plot("fig2_correlation", "Fig. 2: C⊥(τ), MD and DSMC".into(), notes, series, x_max))
}

/// Fig. 3: C_perp(tau) for several N in the DSMC group (fixed f and N~_c)
/// with the most sizes at alpha, and MD at the same N.
fn fig3(stored: &Stored, alpha: f64) -> Result<Plot, String> {
    let analysed = |p: &&Point| p.spec.alpha == alpha && normalized_correlation(p).is_some();
    let mut groups: Vec<(&str, Vec<&Point>)> = Vec::new();
    for p in stored.points.iter().filter(analysed).filter(|p| !p.is_md()) {
        match groups.iter_mut().find(|(g, _)| *g == p.group_key) {
            Some((_, v)) => v.push(p),
            None => groups.push((&p.group_key, vec![p])),
        }
    }
    groups.retain(|(_, v)| v.len() >= 2);
    // Prefer groups at fixed N~_c (m_c proportional to N), then more sizes.
    groups.sort_by_key(|(g, v)| (!g.contains("fictive_per_cell="), std::cmp::Reverse(v.len())));
    let Some((group, mut dsmc)) = groups.into_iter().next() else {
        return Err(format!("no DSMC group with two or more analysed N at alpha = {alpha}"));
    };
    dsmc.sort_by_key(|p| p.spec.n);
    let mut curves = Vec::new();
    for (k, p) in dsmc.iter().enumerate() {
        let cells = p.spec.dsmc.as_ref().map_or(0, |d| d.cells);
        let label = format!("DSMC N = {}, {}", p.spec.n, cells_text(cells));
        curves.push((label, color(k), Line::Solid, normalized_correlation(p).unwrap_or_default()));
        if let Some(md) = stored.points.iter().filter(analysed).find(|q| q.is_md() && q.spec.n == p.spec.n) {
            curves.push((
                format!("MD N = {}", md.spec.n),
                color(k),
                Line::Dashed,
                normalized_correlation(md).unwrap_or_default(),
            ));
        }
    }
    let (series, x_max) = correlation_series(curves);
    let mut notes = common_notes(alpha, None, dsmc[0].spec.density);
    notes.push(variant_label(&variant_of(group)));
    Ok(correlation_plot("fig3_correlation_sizes", "Fig. 3: C⊥(τ) for several N".into(), notes, series, x_max))
}

/// The DSMC variant of Figs. 4 and 5: the one with the most extrapolated
/// alphas, then the most analysed points.
fn main_dsmc_variant(stored: &Stored) -> Option<String> {
    let mut variants: Vec<(String, usize, usize)> = Vec::new();
    for p in stored.points.iter().filter(|p| !p.is_md() && p.analysis.is_some()) {
        let v = variant_of(&p.group_key);
        let extrapolated = stored.extrapolations.iter().filter(|e| variant_of(&e.group_key) == v).count();
        match variants.iter_mut().find(|(k, _, _)| *k == v) {
            Some(entry) => entry.2 += 1,
            None => variants.push((v, extrapolated, 1)),
        }
    }
    let paper = |v: &str| v.contains(" f=10 ") && v.contains("fictive_per_cell=25 ");
    variants.sort_by_key(|v| std::cmp::Reverse((v.1, v.2, paper(&v.0))));
    variants.into_iter().next().map(|(v, _, _)| v)
}

/// Figs. 4 and 5: `key` (nu_tilde or nu_tilde_prime) against 1/N per alpha,
/// MD and the main DSMC variant, with the stored linear fits.
fn fig_size(stored: &Stored, key: &str) -> Result<Plot, String> {
    let dsmc_variant = main_dsmc_variant(stored);
    let wanted = |p: &Point| p.is_md() || dsmc_variant.as_deref() == Some(variant_of(&p.group_key).as_str());
    let usable: Vec<&Point> = stored.points.iter().filter(|p| wanted(p) && p.num(key).is_some()).collect();
    if usable.is_empty() {
        return Err(format!("no analysed points with {key}"));
    }
    let mut alphas: Vec<f64> = usable.iter().map(|p| p.spec.alpha).collect();
    alphas.sort_by(f64::total_cmp);
    alphas.dedup();
    let x_max = usable.iter().map(|p| 1.0 / p.spec.n as f64).fold(0.0, f64::max) * 1.08;
    let mut series = Vec::new();
    let mut values = Vec::new();
    let mut any_near = false;
    for (k, &alpha) in alphas.iter().enumerate() {
        for md in [true, false] {
            let mut group: Vec<&&Point> = usable.iter().filter(|p| p.spec.alpha == alpha && p.is_md() == md).collect();
            if group.is_empty() {
                continue;
            }
            group.sort_by_key(|p| p.spec.n);
            let marker = if md { Marker::Square } else { Marker::Circle };
            let engine = if md { "MD" } else { "DSMC" };
            // Legend entry on the group's first drawn series (see fig6).
            let mut labelled = false;
            for near in [false, true] {
                let pts: Vec<Pt> = group
                    .iter()
                    .filter(|p| p.near_critical() == near)
                    .map(|p| Pt {
                        x: 1.0 / p.spec.n as f64,
                        y: p.num(key).unwrap_or(f64::NAN),
                        err: p.num(&format!("{key}_err")).unwrap_or(0.0),
                    })
                    .collect();
                if pts.is_empty() {
                    continue;
                }
                any_near |= near;
                values.extend(pts.iter().map(|p| (p.y, p.err)));
                let label = (!labelled).then(|| format!("{engine} α = {}", short(alpha)));
                labelled = true;
                let bars = Errors::Bars { every: 1, offset: 0 };
                series.push(Series::new(label, color(k)).marker(marker).hollow(near).errors(bars).points(pts));
            }
            // The stored fit of this group, drawn from 1/N = 0.
            let fit = stored.extrapolations.iter().find(|e| e.group_key == group[0].group_key);
            if let Some(e) = fit
                && let (Some(inf), Some(slope)) = (e.num(&format!("{key}_inf")), e.num(&format!("{key}_slope")))
            {
                let line = if md { Line::Dashed } else { Line::Solid };
                let ends = [0.0, x_max].map(|x| Pt { x, y: inf + slope * x, err: 0.0 });
                values.extend(ends.iter().map(|p| (p.y, 0.0)));
                series.push(Series::new(None, color(k)).line(line).points(ends.to_vec()));
            }
        }
    }
    let (file, title, y_label) = if key == "nu_tilde" {
        ("fig4_nu_tilde", "Fig. 4: viscosity ν~ against 1/N", "ν~ (dimensionless)")
    } else {
        ("fig5_nu_tilde_prime", "Fig. 5: noise viscosity ν~' = c ν~ against 1/N", "ν~' (dimensionless)")
    };
    if key == "nu_tilde" {
        // Kinetic theory (dilute, N -> infinity) at 1/N = 0.
        for (sonine, marker, name) in
            [(Sonine::Standard, Marker::Triangle, "standard"), (Sonine::Modified, Marker::InvTriangle, "modified")]
        {
            for (k, &alpha) in alphas.iter().enumerate() {
                let y = nu_tilde(alpha, sonine);
                values.push((y, 0.0));
                series.push(Series::new(None, color(k)).marker(marker).points(vec![Pt { x: 0.0, y, err: 0.0 }]));
            }
            series.push(Series::new(format!("theory, {name} Sonine (1/N = 0)"), INK).marker(marker));
        }
    }
    series.push(Series::new("fit: weighted linear in 1/N (MD dashed)".to_string(), INK).line(Line::Solid));
    if any_near {
        series.push(
            Series::new(format!("open: N / N_c ≥ {NEAR_CRITICAL} (near the shear instability)"), INK)
                .marker(Marker::Circle)
                .hollow(true),
        );
    }
    let mut notes = vec![format!("n σ² = {}", short(usable[0].spec.density))];
    if let Some(v) = &dsmc_variant {
        notes.push(variant_label(v));
    }
    notes.push("bars: ± 1 s.e. (jackknife over runs)".into());
    let x0 = -0.03 * x_max;
    Ok(Plot {
        file,
        title: title.into(),
        x_label: "1/N".into(),
        y_label: y_label.into(),
        x_range: (x0, x_max),
        y_range: range_of(values.into_iter(), &[]),
        y_log: false,
        notes,
        series,
    })
}

/// Fig. 6: c_inf against alpha for MD and every DSMC variant, with c = 1.
fn fig6(stored: &Stored) -> Result<Plot, String> {
    let mut variants: Vec<String> = Vec::new();
    for e in stored.extrapolations.iter().filter(|e| e.num("c_inf").is_some()) {
        let v = variant_of(&e.group_key);
        if !variants.contains(&v) {
            variants.push(v);
        }
    }
    if variants.is_empty() {
        return Err("no extrapolation with c_inf (a group needs two or more analysed N)".into());
    }
    // MD first, as in the paper's legend.
    variants.sort_by_key(|v| !v.contains("engine=md"));
    let labels = distinct_labels(&variants);
    let mut series = Vec::new();
    let mut values = vec![(1.0, 0.0)];
    let mut alphas = Vec::new();
    let mut any_near = false;
    let mut dsmc_k = 0;
    for (k, v) in variants.iter().enumerate() {
        let marker = if v.contains("engine=md") {
            Marker::Square
        } else {
            dsmc_k += 1;
            DSMC_MARKERS[(dsmc_k - 1) % DSMC_MARKERS.len()]
        };
        let mut rows: Vec<&Extrapolation> = stored
            .extrapolations
            .iter()
            .filter(|e| variant_of(&e.group_key) == *v && e.num("c_inf").is_some() && e.num("alpha").is_some())
            .collect();
        rows.sort_by(|a, b| a.num("alpha").partial_cmp(&b.num("alpha")).unwrap_or(std::cmp::Ordering::Equal));
        // The variant's legend entry goes on its first drawn series, so a
        // variant whose points are all near-critical still has one.
        let mut labelled = false;
        for near in [false, true] {
            let pts: Vec<Pt> = rows
                .iter()
                .filter(|e| e.num("max_n_over_n_critical").is_some_and(|r| r >= NEAR_CRITICAL) == near)
                .map(|e| Pt {
                    x: e.num("alpha").unwrap_or(f64::NAN),
                    y: e.num("c_inf").unwrap_or(f64::NAN),
                    err: e.num("c_inf_err").unwrap_or(0.0),
                })
                .collect();
            if pts.is_empty() {
                continue;
            }
            any_near |= near;
            values.extend(pts.iter().map(|p| (p.y, p.err)));
            alphas.extend(pts.iter().map(|p| p.x));
            let label = (!labelled).then(|| labels[k].clone());
            labelled = true;
            let bars = Errors::Bars { every: 1, offset: 0 };
            series.push(Series::new(label, color(k)).marker(marker).hollow(near).errors(bars).points(pts));
        }
    }
    let (a0, a1) = (alphas.iter().copied().fold(f64::INFINITY, f64::min), alphas.iter().copied().fold(0.0, f64::max));
    let pad = ((a1 - a0) * 0.1).max(0.02);
    let x_range = (a0 - pad, (a1 + pad).min(1.0 + pad));
    // Theory curves (analysis::theory): coloured noise at Navier-Stokes
    // order and its white-noise approximation, sampled over the alpha range.
    let grid: Vec<f64> = (0..=60).map(|k| x_range.0 + (x_range.1.min(1.0) - x_range.0) * k as f64 / 60.0).collect();
    for (label, line, c) in [
        ("theory: coloured noise, N → ∞", Line::Solid, c_coloured_noise as fn(f64) -> f64),
        ("theory: white-noise approximation", Line::Dotted, c_white_noise),
    ] {
        let pts: Vec<Pt> = grid.iter().map(|&x| Pt { x, y: c(x), err: 0.0 }).collect();
        values.extend(pts.iter().map(|p| (p.y, 0.0)));
        series.push(Series::new(label.to_string(), INK).line(line).points(pts));
    }
    series.push(
        Series::new("c = 1 (fluctuation-dissipation relation)".to_string(), INK)
            .line(Line::Dashed)
            .points(vec![Pt { x: x_range.0, y: 1.0, err: 0.0 }, Pt { x: x_range.1, y: 1.0, err: 0.0 }]),
    );
    if any_near {
        series.push(
            Series::new(format!("open: a size with N / N_c ≥ {NEAR_CRITICAL}"), INK)
                .marker(Marker::Circle)
                .hollow(true),
        );
    }
    Ok(Plot {
        file: "fig6_c_inf",
        title: "Fig. 6: c∞ = ν~'∞ / ν~∞ against α".into(),
        x_label: "α (restitution coefficient)".into(),
        y_label: "c∞ (dimensionless)".into(),
        x_range,
        y_range: range_of(values.into_iter(), &[]),
        y_log: false,
        notes: vec!["N → ∞ from the linear fits in 1/N".into(), "bars: ± 1 s.e. (propagated)".into()],
        series,
    })
}

// ---------------------------------------------------------------------------
// Rendering.

fn font(size: f64) -> FontDesc<'static> {
    FontDesc::new(FontFamily::SansSerif, size, FontStyle::Normal)
}

/// Registers the embedded font once (plotters looks fonts up by family).
fn register_font() -> anyhow::Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok());
    if ok { Ok(()) } else { Err(anyhow::anyhow!("the embedded font (assets/fonts/DejaVuSans.ttf) does not load")) }
}

/// A marker's outline in pixels around its centre.
fn marker_shape(marker: Marker, r: f64) -> Vec<(i32, i32)> {
    let poly = |n: usize, phase: f64, scale: f64| -> Vec<(i32, i32)> {
        (0..n)
            .map(|k| {
                let a = phase + std::f64::consts::TAU * k as f64 / n as f64;
                ((scale * r * a.cos()).round() as i32, (scale * r * a.sin()).round() as i32)
            })
            .collect()
    };
    use std::f64::consts::FRAC_PI_2;
    match marker {
        Marker::Circle => poly(20, 0.0, 1.0),
        Marker::Square => poly(4, std::f64::consts::FRAC_PI_4, 1.2),
        Marker::Diamond => poly(4, 0.0, 1.3),
        Marker::Triangle => poly(3, -FRAC_PI_2, 1.3),
        Marker::InvTriangle => poly(3, FRAC_PI_2, 1.3),
        Marker::Pentagon => poly(5, -FRAC_PI_2, 1.2),
    }
}

/// A marker: a filled (or white) polygon with an outline, in pixels around `at`.
type MarkerElement<C, DB> = ComposedElement<C, DB, Polygon<(i32, i32)>, PathElement<(i32, i32)>>;

fn marker_at<C, DB: DrawingBackend>(
    at: C,
    marker: Marker,
    color: RGBColor,
    hollow: bool,
    r: f64,
) -> MarkerElement<C, DB> {
    let shape = marker_shape(marker, r);
    let mut outline = shape.clone();
    outline.push(shape[0]);
    let fill = if hollow { WHITE.filled() } else { color.filled() };
    EmptyElement::at(at) + Polygon::new(shape, fill) + PathElement::new(outline, color.stroke_width(2))
}

fn draw_legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, plot: &Plot) -> anyhow::Result<()> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("drawing the legend: {e}");
    let text = font(17.0).color(&INK);
    let mut y = 70;
    for note in &plot.notes {
        area.draw(&Text::new(note.clone(), (10, y), text.clone())).map_err(e)?;
        y += 26;
    }
    y += 12;
    for s in plot.series.iter().filter(|s| s.label.is_some()) {
        let (cx, cy) = (32, y + 9);
        if s.errors == Errors::Band {
            area.draw(&Rectangle::new([(12, cy - 7), (52, cy + 7)], s.color.mix(0.25).filled())).map_err(e)?;
        }
        match s.line {
            Line::None => {}
            Line::Solid => {
                area.draw(&PathElement::new(vec![(12, cy), (52, cy)], s.color.stroke_width(2))).map_err(e)?
            }
            Line::Dashed => {
                for x in [12, 28, 44] {
                    area.draw(&PathElement::new(vec![(x, cy), (x + 9, cy)], s.color.stroke_width(2))).map_err(e)?;
                }
            }
            Line::Dotted => {
                for x in (12..52).step_by(7) {
                    area.draw(&PathElement::new(vec![(x, cy), (x + 3, cy)], s.color.stroke_width(2))).map_err(e)?;
                }
            }
        }
        if matches!(s.errors, Errors::Bars { .. }) {
            area.draw(&PathElement::new(vec![(cx, cy - 9), (cx, cy + 9)], s.color.stroke_width(1))).map_err(e)?;
        }
        if let Some(m) = s.marker {
            area.draw(&marker_at::<(i32, i32), DB>((cx, cy), m, s.color, s.hollow, 5.0)).map_err(e)?;
        }
        area.draw(&Text::new(s.label.clone().unwrap_or_default(), (62, y), text.clone())).map_err(e)?;
        y += 28;
    }
    Ok(())
}

/// Splits points into runs that stay inside the y range (for log axes).
fn segments(points: &[Pt], y_min: f64) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for p in points {
        if p.y.is_finite() && p.y >= y_min {
            out.last_mut().expect("non-empty").push((p.x, p.y));
        } else if !out.last().expect("non-empty").is_empty() {
            out.push(Vec::new());
        }
    }
    out.retain(|s| !s.is_empty());
    out
}

fn draw_chart<DB, Y>(area: &DrawingArea<DB, Shift>, plot: &Plot, y_spec: Y) -> anyhow::Result<()>
where
    DB: DrawingBackend,
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("drawing {}: {e}", plot.file);
    let mut chart = ChartBuilder::on(area)
        .caption(&plot.title, font(26.0))
        .margin(18)
        .x_label_area_size(62)
        .y_label_area_size(96)
        .build_cartesian_2d(plot.x_range.0..plot.x_range.1, y_spec)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(plot.x_label.as_str())
        .y_desc(plot.y_label.as_str())
        .axis_desc_style(font(21.0))
        .label_style(font(17.0))
        .x_label_formatter(&|v| short(*v))
        .y_label_formatter(&|v| if plot.y_log { log_tick(*v) } else { short(*v) })
        .light_line_style(WHITE)
        .bold_line_style(RGBColor(225, 225, 225))
        .x_labels(8)
        // On a log axis, every 1..9 x 10^k gets a grid line; log_tick labels 1, 2, 5.
        .y_labels(if plot.y_log { 30 } else { 8 })
        .draw()
        .map_err(e)?;
    let y_min = if plot.y_log { plot.y_range.0 } else { f64::NEG_INFINITY };
    let clamp = |v: f64| if plot.y_log { v.max(y_min) } else { v };
    for s in plot.series.iter().filter(|s| s.errors == Errors::Band && s.points.len() > 1) {
        let mut band: Vec<(f64, f64)> = s.points.iter().map(|p| (p.x, clamp(p.y + p.err))).collect();
        band.extend(s.points.iter().rev().map(|p| (p.x, clamp(p.y - p.err))));
        chart.draw_series(std::iter::once(Polygon::new(band, s.color.mix(0.22).filled()))).map_err(e)?;
    }
    for s in &plot.series {
        for seg in segments(&s.points, y_min) {
            match s.line {
                Line::None => {}
                Line::Solid => {
                    chart.draw_series(LineSeries::new(seg, s.color.stroke_width(2))).map_err(e)?;
                }
                Line::Dashed => {
                    chart.draw_series(DashedLineSeries::new(seg, 10, 6, s.color.stroke_width(2))).map_err(e)?;
                }
                Line::Dotted => {
                    chart.draw_series(DashedLineSeries::new(seg, 3, 5, s.color.stroke_width(2))).map_err(e)?;
                }
            }
        }
        if let Errors::Bars { every, offset } = s.errors {
            let every = every.max(1);
            let bars: Vec<(f64, f64, f64)> = s
                .points
                .iter()
                .enumerate()
                .filter(|(k, p)| k % every == offset % every && p.err > 0.0 && p.y.is_finite() && p.y >= y_min)
                .map(|(_, p)| (p.x, clamp(p.y - p.err), clamp(p.y + p.err)))
                .collect();
            let style = s.color.stroke_width(2);
            let bar = |&(x, lo, hi): &(f64, f64, f64)| PathElement::new(vec![(x, lo), (x, hi)], style);
            chart.draw_series(bars.iter().map(bar)).map_err(e)?;
            let cap = |at: (f64, f64)| EmptyElement::at(at) + PathElement::new(vec![(-5, 0), (5, 0)], style);
            chart.draw_series(bars.iter().map(|&(x, lo, _)| cap((x, lo)))).map_err(e)?;
            chart.draw_series(bars.iter().map(|&(x, _, hi)| cap((x, hi)))).map_err(e)?;
        }
        if let Some(m) = s.marker {
            let pts = s.points.iter().filter(|p| p.y.is_finite() && p.y > y_min);
            chart.draw_series(pts.map(|p| marker_at((p.x, p.y), m, s.color, s.hollow, 7.0))).map_err(e)?;
        }
    }
    Ok(())
}

fn render<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, plot: &Plot) -> anyhow::Result<()> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("drawing {}: {e}", plot.file);
    root.fill(&WHITE).map_err(e)?;
    let split = (f64::from(SIZE.0) * PLOT_SHARE) as i32;
    let (chart_area, legend_area) = root.split_horizontally(split);
    if plot.y_log {
        draw_chart(&chart_area, plot, (plot.y_range.0..plot.y_range.1).log_scale())?;
    } else {
        draw_chart(&chart_area, plot, plot.y_range.0..plot.y_range.1)?;
    }
    draw_legend(&legend_area, plot)?;
    root.present().map_err(e)?;
    Ok(())
}

/// Writes one plot in one format under a temporary name, then renames it.
fn write_plot(out: &Path, plot: &Plot, format: Format) -> anyhow::Result<PathBuf> {
    let path = out.join(format!("{}.{}", plot.file, format.ext()));
    granflux_format::atomic::write_with(&path, |tmp| match format {
        Format::Png => render(BitMapBackend::new(tmp, SIZE).into_drawing_area(), plot),
        Format::Svg => {
            let mut svg = String::new();
            render(SVGBackend::with_string(&mut svg, SIZE).into_drawing_area(), plot)
                .and_then(|()| std::fs::write(tmp, svg).with_context(|| format!("writing {}", tmp.display())))
        }
    })
    .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

pub(crate) fn run(args: FiguresArgs) -> anyhow::Result<()> {
    let mut formats = args.format.clone();
    formats.dedup();
    let stored = load(&args.data, args.sweep.as_deref())?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| usage(format!("--out {}: cannot create it ({e})", args.out.display())))?;
    register_font()?;
    let focus = focus(&stored.points, args.alpha, args.n)?;
    let mut plots: Vec<(&str, Result<Plot, String>)> = Vec::new();
    match focus {
        Some(pair) => {
            plots.push(("fig1", fig1(&stored, pair)?));
            plots.push(("fig2", fig2(&stored, pair)));
            plots.push(("fig3", fig3(&stored, pair.0)));
        }
        None => {
            for name in ["fig1", "fig2", "fig3"] {
                plots.push((name, Err("no stored points".into())));
            }
        }
    }
    plots.push(("fig4", fig_size(&stored, "nu_tilde")));
    plots.push(("fig5", fig_size(&stored, "nu_tilde_prime")));
    plots.push(("fig6", fig6(&stored)));
    let (mut written, mut drawn, mut skipped) = (0, 0, Vec::new());
    for (name, plot) in &plots {
        match plot {
            Ok(plot) => {
                for &format in &formats {
                    let path = write_plot(&args.out, plot, format)?;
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
        anyhow::bail!(
            "{}: nothing to draw from {} (no analysed points or finished runs)",
            args.data.display(),
            stored.source
        );
    }
    let skipped = if skipped.is_empty() { String::new() } else { format!("; skipped {}", skipped.join(", ")) };
    eprintln!(
        "figures: {drawn} of 6 drawn from {} of {}, {written} files in {}{skipped}",
        stored.source,
        args.data.display(),
        args.out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn extrapolation(group_key: &str, alpha: f64, c_inf: f64, n_over_nc: f64) -> Extrapolation {
        let v = serde_json::json!({
            "alpha": alpha, "c_inf": c_inf, "c_inf_err": 0.01, "max_n_over_n_critical": n_over_nc,
        });
        Extrapolation { group_key: group_key.into(), v }
    }

    /// Two variants that differ only in a key the label leaves out get it
    /// appended; a unique one keeps its plain label.
    #[test]
    fn twin_variants_get_told_apart() {
        let v = |s: &str| s.to_string();
        let variants = [
            v("engine=md"),
            v("engine=dsmc f=10 fictive_per_cell=25 dt=0.02 collisions=paper"),
            v("engine=dsmc f=10 fictive_per_cell=25 dt=0.02 collisions=ntc"),
        ];
        let labels = distinct_labels(&variants);
        assert_eq!(labels[0], "MD");
        assert!(labels[1].ends_with(", collisions=paper") && labels[2].ends_with(", collisions=ntc"), "{labels:?}");
        assert_ne!(labels[1], labels[2]);
    }

    /// A variant whose every point is near-critical (hollow) still gets its
    /// legend entry; before, only the not-near series carried the label.
    #[test]
    fn fig6_labels_a_variant_with_only_near_critical_points() {
        let md = "engine=md alpha=0.8";
        let dsmc = "engine=dsmc alpha=0.8 f=15 fictive_per_cell=37.5";
        let stored = Stored {
            points: Vec::new(),
            extrapolations: vec![extrapolation(md, 0.8, 1.1, 0.5), extrapolation(dsmc, 0.8, 1.2, 0.95)],
            source: String::new(),
        };
        let plot = fig6(&stored).expect("fig6 draws");
        let labels: Vec<&str> = plot.series.iter().filter_map(|s| s.label.as_deref()).collect();
        assert!(labels.contains(&"MD"), "{labels:?}");
        let dsmc_label = variant_label(&variant_of(dsmc));
        assert!(labels.contains(&dsmc_label.as_str()), "{dsmc_label:?} not in {labels:?}");
        // The two theory curves, at the values of analysis::theory.
        for name in ["theory: coloured noise", "theory: white-noise"] {
            let curve = plot.series.iter().find(|s| s.label.as_deref().is_some_and(|l| l.starts_with(name)));
            let curve = curve.unwrap_or_else(|| panic!("no {name:?} curve in {labels:?}"));
            assert!(curve.points.len() > 10 && curve.points.iter().all(|p| p.x <= 1.0));
        }
        // Exactly one entry per variant, whatever the split into solid/hollow.
        assert_eq!(labels.iter().filter(|l| **l == dsmc_label).count(), 1, "{labels:?}");
    }
}
