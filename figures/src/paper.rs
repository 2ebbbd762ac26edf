//! The paper's Figs. 1-6 as [`Figure`]s, from the joined tables. A figure
//! whose data is missing is a [`Skip`] with the reason.

use granflux_analysis::binning::binned_mean;
use granflux_analysis::report::NEAR_CRITICAL;
use granflux_analysis::theory::{Sonine, c_coloured_noise, c_white_noise, nu_tilde};

use crate::FiguresError;
use crate::data::{Data, Extrapolation, Point};
use crate::plot::{Errors, Figure, INK, Line, Marker, Panel, Pt, SHADE, Series, Shade, color};

/// The paper's (alpha, N) for Figs. 1-3.
const PAPER_ALPHA: f64 = 0.8;
const PAPER_N: usize = 1000;
/// Time bins of the T_g(tau) curves (each bin averages its samples).
const TEMPERATURE_BINS: usize = 100;
/// Figs. 4 and 5 plot 10^3 / N.
const INVERSE_N_SCALE: f64 = 1e3;
/// Lowest C_perp(tau) / C_perp(0) shown on the log axis.
const CORRELATION_FLOOR: f64 = 0.01;

const DSMC_MARKERS: [Marker; 5] =
    [Marker::Circle, Marker::Diamond, Marker::Triangle, Marker::InvTriangle, Marker::Pentagon];

/// Why a figure was not drawn.
pub type Skip = String;

/// A number as a short text: 0.8, 10, 2.5e-3.
pub(crate) fn short(v: f64) -> String {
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

/// A DSMC point's cell grid: "m_c = 15×15".
fn cells_text(cells: usize) -> String {
    if cells == 1 { "m_{c} = 1 (homogeneous)".into() } else { format!("m_{{c}} = {cells}×{cells}") }
}

/// Legend labels for points drawn together: the engine, m_c and f, and dt
/// and the collision scheme only where they differ between the points.
fn point_labels(points: &[&Point]) -> Vec<String> {
    let dsmc: Vec<_> = points.iter().filter_map(|p| p.dsmc.as_ref()).collect();
    let dt_varies = dsmc.windows(2).any(|w| w[0].dt != w[1].dt);
    let scheme_varies = dsmc.windows(2).any(|w| w[0].scheme != w[1].scheme);
    points
        .iter()
        .map(|p| match &p.dsmc {
            None => "MD".to_string(),
            Some(d) => {
                let mut l = format!("DSMC {}, f = {}", cells_text(d.cells), short(d.f));
                if dt_varies {
                    l.push_str(&format!(", Δt = {} t*", short(d.dt)));
                }
                if scheme_varies {
                    l.push_str(&format!(", {}", d.scheme));
                }
                l
            }
        })
        .collect()
}

/// A group key without its alpha: what stays fixed along a Fig. 4-6 curve.
pub(crate) fn variant_of(group_key: &str) -> String {
    group_key.split(' ').filter(|t| !t.starts_with("alpha=")).collect::<Vec<_>>().join(" ")
}

/// A variant's legend text from its group key: "MD", "DSMC f = 10, Ñ_c = 25 (N_c = 2.5)".
pub(crate) fn variant_label(variant: &str) -> String {
    let get = |k: &str| variant.split(' ').find_map(|t| t.strip_prefix(k)).and_then(|v| v.parse::<f64>().ok());
    if variant.contains("engine=md") {
        return "MD".into();
    }
    let f = get("f=");
    let mut l = format!("DSMC f = {}", f.map(short).unwrap_or_else(|| "?".into()));
    if let Some(c) = get("fictive_per_cell=") {
        l.push_str(&format!(", Ñ_{{c}} = {}", short(c)));
        if let Some(f) = f {
            l.push_str(&format!(" (N_{{c}} = {})", short((c / f * 100.0).round() / 100.0)));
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
pub(crate) fn range_of(values: impl Iterator<Item = (f64, f64)>, include: &[f64]) -> (f64, f64) {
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

/// A range with room at the top for a panel's label.
pub(crate) fn headroom((lo, hi): (f64, f64)) -> (f64, f64) {
    (lo, hi + 0.16 * (hi - lo))
}

/// Dodge offsets for `count` series sharing an x: centred, one unit apart.
pub(crate) fn dodge(k: usize, count: usize) -> f64 {
    k as f64 - (count as f64 - 1.0) / 2.0
}

/// The (alpha, N) of Figs. 1 and 2: as asked, else the paper's when stored,
/// else the pair with the most points (closest to the paper's on ties).
pub(crate) fn focus(
    points: &[Point],
    alpha: Option<f64>,
    n: Option<usize>,
) -> Result<Option<(f64, usize)>, FiguresError> {
    let same = |a: f64, b: f64| (a - b).abs() < 1e-9;
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for p in points {
        match pairs.iter_mut().find(|(a, n, _)| same(*a, p.alpha) && *n == p.n) {
            Some(entry) => entry.2 += 1,
            None => pairs.push((p.alpha, p.n, 1)),
        }
    }
    if let Some(a) = alpha
        && !pairs.iter().any(|(pa, _, _)| same(*pa, a))
    {
        let stored: Vec<_> = pairs.iter().map(|(a, _, _)| short(*a)).collect();
        return Err(FiguresError::NoSuchAlpha { alpha: a, stored: stored.join(", ") });
    }
    if let Some(want) = n
        && !pairs.iter().any(|(a, pn, _)| *pn == want && alpha.is_none_or(|x| same(x, *a)))
    {
        let stored: Vec<_> = pairs.iter().map(|(_, n, _)| n.to_string()).collect();
        return Err(FiguresError::NoSuchN { n: want, stored: stored.join(", ") });
    }
    pairs.retain(|(a, pn, _)| alpha.is_none_or(|x| same(x, *a)) && n.is_none_or(|x| x == *pn));
    let distance = |a: f64, pn: usize| ((a - PAPER_ALPHA).abs(), ((pn as f64) / PAPER_N as f64).ln().abs());
    pairs.sort_by(|x, y| {
        let paper = |p: &(f64, usize, usize)| !(same(p.0, PAPER_ALPHA) && p.1 == PAPER_N);
        paper(x)
            .cmp(&paper(y))
            .then(y.2.cmp(&x.2))
            .then(distance(x.0, x.1).partial_cmp(&distance(y.0, y.1)).unwrap_or(std::cmp::Ordering::Equal))
    });
    Ok(pairs.first().map(|&(a, n, _)| (a, n)))
}

/// The points at (alpha, N) passing `keep`, one per physical parameter set
/// (a point stored in two groups, e.g. by cells and by Ñ_c, counts once:
/// the copy with the most runs), MD first, then DSMC by cells, f, dt.
fn points_at(data: &Data, (alpha, n): (f64, usize), keep: impl Fn(&Point) -> bool) -> Vec<&Point> {
    let physics = |p: &Point| p.dsmc.as_ref().map(|d| (d.f.to_bits(), d.cells, d.dt.to_bits(), d.scheme.clone()));
    let mut out: Vec<&Point> = Vec::new();
    for p in data.points.iter().filter(|p| p.alpha == alpha && p.n == n && keep(p)) {
        match out.iter_mut().find(|q| physics(q) == physics(p)) {
            Some(q) if q.runs.len() < p.runs.len() => *q = p,
            Some(_) => {}
            None => out.push(p),
        }
    }
    let key = |p: &Point| {
        let d = p.dsmc.as_ref();
        (!p.is_md(), d.map_or(0, |d| d.cells), d.map_or(0.0, |d| d.f), d.map_or(0.0, |d| d.dt))
    };
    out.sort_by(|a, b| key(a).partial_cmp(&key(b)).unwrap_or(std::cmp::Ordering::Equal));
    out
}

fn common_notes(alpha: f64, n: Option<usize>, density: f64) -> Vec<String> {
    let mut v = vec![format!("α = {}", short(alpha))];
    if let Some(n) = n {
        v.push(format!("N = {n}"));
    }
    v.push(format!("nσ² = {}", short(density)));
    vec![v.join(", ")]
}

fn single(file: &'static str, title: &str, notes: Vec<String>, panel: Panel) -> Figure {
    Figure { file, title: title.into(), notes, panels: vec![panel] }
}

/// Fig. 1: T_g(tau) of MD and every DSMC variant at one (alpha, N), mean
/// over runs in time bins with a band of +- one standard error.
pub(crate) fn fig1(data: &Data, (alpha, n): (f64, usize)) -> Result<Figure, Skip> {
    let here = points_at(data, (alpha, n), |p| !p.runs.is_empty());
    if here.is_empty() {
        return Err(format!("no finished runs at alpha = {alpha}, N = {n}"));
    }
    let labels = point_labels(&here);
    let mut series = Vec::new();
    let mut all = Vec::new();
    for (k, (p, label)) in here.iter().zip(labels).enumerate() {
        let pts: Vec<Pt> =
            binned_mean(&p.runs, TEMPERATURE_BINS).iter().map(|b| Pt { x: b.time, y: b.mean, err: b.sem }).collect();
        all.extend(pts.iter().copied());
        let label = format!("{label} ({} runs)", p.runs.len());
        series.push(Series::new(label, color(k)).line(Line::Solid).errors(Errors::Band).points(pts));
    }
    let x_range = (0.0, all.iter().map(|p| p.x).fold(0.0, f64::max) * 1.02);
    let y_range = range_of(all.iter().map(|p| (p.y, p.err)), &[1.0]);
    series.push(
        Series::new("T_{g} = T_{0} (stationary HCS)".to_string(), INK)
            .line(Line::Dashed)
            .points(vec![Pt { x: x_range.0, y: 1.0, err: 0.0 }, Pt { x: x_range.1, y: 1.0, err: 0.0 }]),
    );
    let notes = [common_notes(alpha, Some(n), here[0].density), vec!["bands: ± 1 s.e. over runs".into()]].concat();
    let panel = Panel {
        label: None,
        x_label: "τ [t*]".into(),
        y_label: "T_{g} / T_{0}".into(),
        x_range,
        y_range,
        y_log: false,
        series,
        shade: Vec::new(),
    };
    Ok(single("fig1_temperature", "Granular temperature T_{g}(τ)", notes, panel))
}

/// C_perp(lag) / C_perp(0) of a point, with errors.
fn normalized_correlation(p: &Point) -> Option<Vec<Pt>> {
    let &(_, c0, _) = p.correlation.first()?;
    if c0.is_nan() || c0 <= 0.0 {
        return None;
    }
    Some(p.correlation.iter().map(|&(x, y, e)| Pt { x, y: y / c0, err: e / c0 }).collect())
}

/// Series of normalised correlations with error bars every few lags, each
/// drawn until it first falls below the floor (the noise beyond says
/// nothing), on a common axis a little past the slowest one.
fn correlation_series(curves: Vec<(String, crate::plot::Rgb, Line, Vec<Pt>)>) -> (Vec<Series>, f64) {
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
            let every = (pts.len() / 12).max(1);
            Series::new(label, color).line(line).errors(Errors::Bars { every, offset: k * every / count }).points(pts)
        })
        .collect();
    (series, x_max)
}

fn correlation_figure(file: &'static str, title: &str, notes: Vec<String>, series: Vec<Series>, x_max: f64) -> Figure {
    let panel = Panel {
        label: None,
        x_label: "τ [t*]".into(),
        y_label: "C_{⊥}(τ) / C_{⊥}(0)".into(),
        x_range: (0.0, x_max),
        y_range: (CORRELATION_FLOOR, 1.2),
        y_log: true,
        series,
        shade: Vec::new(),
    };
    single(file, title, [notes, vec!["bars: ± 1 s.e. (jackknife over runs)".into()]].concat(), panel)
}

/// Fig. 2: C_perp(tau) of MD and the homogeneous and inhomogeneous DSMC
/// variants at one (alpha, N).
pub(crate) fn fig2(data: &Data, (alpha, n): (f64, usize)) -> Result<Figure, Skip> {
    let here = points_at(data, (alpha, n), |p| normalized_correlation(p).is_some());
    if here.is_empty() {
        return Err(format!("no analysed points at alpha = {alpha}, N = {n}"));
    }
    let labels = point_labels(&here);
    let curves = here
        .iter()
        .zip(labels)
        .enumerate()
        .map(|(k, (p, l))| (l, color(k), Line::Solid, normalized_correlation(p).unwrap_or_default()))
        .collect();
    let (mut series, x_max) = correlation_series(curves);
    // Each point's fitted exponential, from lag 0 (where it gives the
    // fitted C(0)) to the end of its window, under the measured curves.
    let mut fits = Vec::new();
    for p in &here {
        if let (Some(fit), Some(&(_, c0, _))) = (&p.fit, p.correlation.first()) {
            let end = fit.lags.1.min(x_max);
            let pts = (0..=40)
                .map(|i| end * f64::from(i) / 40.0)
                .map(|x| Pt { x, y: fit.c0 / c0 * (-x / fit.tau0).exp(), err: 0.0 })
                .collect();
            fits.push(Series::new(None, INK).line(Line::Dashed).points(pts));
        }
    }
    let shade = fit_window_shade(&here);
    // On top of the measured curves (in ink: a dash of a curve's own
    // colour would vanish on it).
    let have_fits = !fits.is_empty();
    series.extend(fits);
    if have_fits {
        series.push(Series::new("exponential fitted in the window".to_string(), INK).line(Line::Dashed));
    }
    if let Some((_, text)) = &shade {
        series.push(Series::new(text.clone(), SHADE).errors(Errors::Band));
    }
    let notes = common_notes(alpha, Some(n), here[0].density);
    let mut fig =
        correlation_figure("fig2_correlation", "Transverse correlation C_{⊥}(τ), MD and DSMC", notes, series, x_max);
    fig.panels[0].shade.extend(shade.map(|(s, _)| s));
    Ok(fig)
}

/// The fit window of the points drawn, as a shaded stretch and its legend
/// text: fractions of C(0) are the same band of C_perp / C_perp(0) for
/// every curve; a lag window is a stretch of lags. Where the points were
/// analysed with different windows, the first point's lags, named.
fn fit_window_shade(points: &[&Point]) -> Option<(Shade, String)> {
    let fits: Vec<&crate::data::ExpFitShown> = points.iter().filter_map(|p| p.fit.as_ref()).collect();
    let first = fits.first()?;
    let same = fits.iter().all(|f| f.window == first.window);
    let fractions = first
        .window
        .split_once(':')
        .and_then(|(u, l)| Some((u.trim().parse::<f64>().ok()?, l.trim().parse::<f64>().ok()?)));
    match fractions {
        Some((upper, lower)) if same => Some((
            Shade::Y(lower, upper),
            format!("fit window: {} ≥ C_{{⊥}}(τ)/C_{{⊥}}(0) ≥ {}", short(upper), short(lower)),
        )),
        _ => {
            let (a, b) = first.lags;
            let whose = if same { String::new() } else { format!(" ({})", point_labels(&points[..1])[0]) };
            Some((Shade::X(a, b), format!("fit window: τ = {}–{} t*{whose}", short(a), short(b))))
        }
    }
}

/// Fig. 3: C_perp(tau) for several N in the DSMC group (fixed f and Ñ_c)
/// with the most sizes at alpha, and MD at the same N.
pub(crate) fn fig3(data: &Data, alpha: f64) -> Result<Figure, Skip> {
    let analysed = |p: &&Point| p.alpha == alpha && normalized_correlation(p).is_some();
    let mut groups: Vec<(&str, Vec<&Point>)> = Vec::new();
    for p in data.points.iter().filter(analysed).filter(|p| !p.is_md()) {
        match groups.iter_mut().find(|(g, _)| *g == p.group_key) {
            Some((_, v)) => v.push(p),
            None => groups.push((&p.group_key, vec![p])),
        }
    }
    groups.retain(|(_, v)| v.len() >= 2);
    // Prefer groups at fixed Ñ_c (m_c proportional to N), then more sizes.
    groups.sort_by_key(|(g, v)| (!g.contains("fictive_per_cell="), std::cmp::Reverse(v.len())));
    let Some((group, mut dsmc)) = groups.into_iter().next() else {
        return Err(format!("no DSMC group with two or more analysed N at alpha = {alpha}"));
    };
    dsmc.sort_by_key(|p| p.n);
    let mut curves = Vec::new();
    for (k, p) in dsmc.iter().enumerate() {
        let cells = p.dsmc.as_ref().map_or(0, |d| d.cells);
        let label = format!("DSMC N = {}, {}", p.n, cells_text(cells));
        curves.push((label, color(k), Line::Solid, normalized_correlation(p).unwrap_or_default()));
        if let Some(md) = data.points.iter().filter(analysed).find(|q| q.is_md() && q.n == p.n) {
            curves.push((
                format!("MD N = {}", md.n),
                color(k),
                Line::Dashed,
                normalized_correlation(md).unwrap_or_default(),
            ));
        }
    }
    let (series, x_max) = correlation_series(curves);
    let mut notes = common_notes(alpha, None, dsmc[0].density);
    notes.push(variant_label(&variant_of(group)));
    Ok(correlation_figure("fig3_correlation_sizes", "C_{⊥}(τ) for several N", notes, series, x_max))
}

/// The DSMC variant of Figs. 4 and 5: the one with the most extrapolated
/// alphas, then the most analysed points.
fn main_dsmc_variant(data: &Data) -> Option<String> {
    let mut variants: Vec<(String, usize, usize)> = Vec::new();
    for p in data.points.iter().filter(|p| !p.is_md() && p.analysed) {
        let v = variant_of(&p.group_key);
        let extrapolated = data.extrapolations.iter().filter(|e| variant_of(&e.group_key) == v).count();
        match variants.iter_mut().find(|(k, _, _)| *k == v) {
            Some(entry) => entry.2 += 1,
            None => variants.push((v, extrapolated, 1)),
        }
    }
    let paper = |v: &str| v.contains(" f=10 ") && v.contains("fictive_per_cell=25 ");
    variants.sort_by_key(|v| std::cmp::Reverse((v.1, v.2, paper(&v.0))));
    variants.into_iter().next().map(|(v, _, _)| v)
}

/// The quantity of Figs. 4 and 5.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum SizeQuantity {
    NuTilde,
    NuTildePrime,
}

impl SizeQuantity {
    fn of_point(self, p: &Point) -> Option<(f64, f64)> {
        match self {
            SizeQuantity::NuTilde => p.nu_tilde,
            SizeQuantity::NuTildePrime => p.nu_tilde_prime,
        }
    }
    fn of_fit(self, e: &Extrapolation) -> Option<(f64, f64, f64)> {
        match self {
            SizeQuantity::NuTilde => e.nu_tilde,
            SizeQuantity::NuTildePrime => e.nu_tilde_prime,
        }
    }
}

/// Figs. 4 and 5: nu~ or nu~' against 1/N, one panel per alpha, MD and
/// the main DSMC variant, with the stored linear fits and their N -> infinity
/// values with error bars at 1/N = 0 (and, for nu~, kinetic theory).
pub(crate) fn fig_size(data: &Data, q: SizeQuantity) -> Result<Figure, Skip> {
    let dsmc_variant = main_dsmc_variant(data);
    let wanted = |p: &Point| p.is_md() || dsmc_variant.as_deref() == Some(variant_of(&p.group_key).as_str());
    let usable: Vec<&Point> = data.points.iter().filter(|p| wanted(p) && q.of_point(p).is_some()).collect();
    if usable.is_empty() {
        let name = if q == SizeQuantity::NuTilde { "nu_tilde" } else { "nu_tilde_prime" };
        return Err(format!("no analysed points with {name}"));
    }
    let mut alphas: Vec<f64> = usable.iter().map(|p| p.alpha).collect();
    alphas.sort_by(f64::total_cmp);
    alphas.dedup();
    // The abscissa is 10^3 / N: tick labels of one or two digits, which
    // fit a one-column figure (1/N's would read 0.0005, 0.001, ...).
    let x_max = usable.iter().map(|p| INVERSE_N_SCALE / p.n as f64).fold(0.0, f64::max) * 1.08;
    let x_range = (-0.09 * x_max, x_max);
    let dsmc_label = dsmc_variant.as_deref().map(variant_label).unwrap_or_else(|| "DSMC".into());
    let (symbol, file, title) = match q {
        SizeQuantity::NuTilde => ("ν̃", "fig4_nu_tilde", "Viscosity ν̃ against 1/N"),
        SizeQuantity::NuTildePrime => ("ν̃′", "fig5_nu_tilde_prime", "Noise viscosity ν̃′ = c ν̃ against 1/N"),
    };
    let mut any_near = false;
    let mut panels = Vec::new();
    for &alpha in &alphas {
        let mut series = Vec::new();
        let mut values = Vec::new();
        let engines: Vec<bool> = [true, false]
            .into_iter()
            .filter(|md| usable.iter().any(|p| p.alpha == alpha && p.is_md() == *md))
            .collect();
        for (e, &md) in engines.iter().enumerate() {
            let mut group: Vec<&&Point> = usable.iter().filter(|p| p.alpha == alpha && p.is_md() == md).collect();
            group.sort_by_key(|p| p.n);
            let (c, marker, label) = if md {
                (color(0), Marker::Square, "MD".to_string())
            } else {
                (color(1), Marker::Circle, dsmc_label.clone())
            };
            let shift = dodge(e, engines.len());
            let mut labelled = false;
            for near in [false, true] {
                let pts: Vec<Pt> = group
                    .iter()
                    .filter(|p| p.near_critical() == near)
                    .filter_map(|p| q.of_point(p).map(|(y, err)| Pt { x: INVERSE_N_SCALE / p.n as f64, y, err }))
                    .collect();
                if pts.is_empty() {
                    continue;
                }
                any_near |= near;
                values.extend(pts.iter().map(|p| (p.y, p.err)));
                let l = (!labelled).then(|| label.clone());
                labelled = true;
                let bars = Errors::Bars { every: 1, offset: 0 };
                series.push(Series::new(l, c).marker(marker).hollow(near).errors(bars).dodge(shift).points(pts));
            }
            // The stored fit of this group, from 1/N = 0, and its value there.
            let fit = data.extrapolations.iter().find(|x| x.group_key == group[0].group_key).and_then(|x| q.of_fit(x));
            if let Some((inf, err, slope)) = fit {
                let line = if md { Line::Dashed } else { Line::Solid };
                let ends = [0.0, x_max].map(|x| Pt { x, y: inf + slope * x / INVERSE_N_SCALE, err: 0.0 });
                values.extend(ends.iter().map(|p| (p.y, 0.0)));
                values.push((inf, err));
                series.push(Series::new(None, c).line(line).points(ends.to_vec()));
                let bars = Errors::Bars { every: 1, offset: 0 };
                let at_zero = vec![Pt { x: 0.0, y: inf, err }];
                series.push(Series::new(None, c).marker(Marker::Star).errors(bars).dodge(shift).points(at_zero));
            }
        }
        if q == SizeQuantity::NuTilde {
            // Kinetic theory (dilute, N -> infinity), as horizontal lines.
            for (sonine, line, name) in
                [(Sonine::Standard, Line::Dotted, "standard"), (Sonine::Modified, Line::DashDot, "modified")]
            {
                let y = nu_tilde(alpha, sonine);
                values.push((y, 0.0));
                let ends = vec![Pt { x: x_range.0, y, err: 0.0 }, Pt { x: x_range.1, y, err: 0.0 }];
                series.push(Series::new(format!("theory: {name} Sonine"), INK).line(line).points(ends));
            }
        }
        panels.push(Panel {
            label: Some(format!("α = {}", short(alpha))),
            x_label: "10³/N".into(),
            y_label: format!("{symbol} (dimensionless)"),
            x_range,
            y_range: headroom(range_of(values.into_iter(), &[])),
            y_log: false,
            series,
            shade: Vec::new(),
        });
    }
    // Legend-only entries, added to the first panel.
    let first = &mut panels[0].series;
    first.push(Series::new("line in 1/N (MD dashed)".to_string(), INK).line(Line::Solid));
    first.push(Series::new(format!("{symbol}_{{∞}} (at 1/N = 0)"), INK).marker(Marker::Star));
    if any_near {
        first.push(Series::new(format!("open: N/N_{{c}} ≥ {NEAR_CRITICAL}"), INK).marker(Marker::Circle).hollow(true));
    }
    let mut routes: Vec<&str> = data.extrapolations.iter().filter_map(|e| e.estimator.as_deref()).collect();
    routes.sort_unstable();
    routes.dedup();
    let route = if routes.is_empty() { String::new() } else { format!("; route: {}", routes.join(", ")) };
    let notes = vec![format!("nσ² = {}{route}; bars: ± 1 s.e. (at 1/N = 0: of the line)", short(usable[0].density))];
    Ok(Figure { file, title: title.into(), notes, panels })
}

/// A route as a reader of the figure needs it: its name and what it takes
/// C(0) and tau0 from (`granflux_analysis::pipeline::Estimator`).
pub(crate) fn route_text(route: &str) -> String {
    let what = match route {
        "weighted" => "raw C(0), τ_{0} of the weighted fit",
        "paper" | "fit" => "fitted C(0), the paper's",
        "raw" => "raw C(0), fitted τ_{0}",
        "integral" => "raw C(0), integrated correlation time",
        _ => return route.to_string(),
    };
    format!("{route} route ({what})")
}

/// Fig. 6: c_inf against alpha for MD and every DSMC variant, with c = 1.
pub(crate) fn fig6(data: &Data) -> Result<Figure, Skip> {
    let mut variants: Vec<String> = Vec::new();
    for e in data.extrapolations.iter().filter(|e| e.c_inf.is_some()) {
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
        let mut rows: Vec<&Extrapolation> = data
            .extrapolations
            .iter()
            .filter(|e| variant_of(&e.group_key) == *v && e.c_inf.is_some() && e.alpha.is_some())
            .collect();
        rows.sort_by(|a, b| a.alpha.partial_cmp(&b.alpha).unwrap_or(std::cmp::Ordering::Equal));
        // The variant's legend entry goes on its first drawn series, so a
        // variant whose points are all near-critical still has one.
        let mut labelled = false;
        for near in [false, true] {
            let pts: Vec<Pt> = rows
                .iter()
                .filter(|e| e.max_n_over_n_critical.is_some_and(|r| r >= NEAR_CRITICAL) == near)
                .filter_map(|e| Some((e.alpha?, e.c_inf?)))
                .map(|(x, (y, err))| Pt { x, y, err })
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
            let shift = dodge(k, variants.len());
            series.push(Series::new(label, color(k)).marker(marker).hollow(near).errors(bars).dodge(shift).points(pts));
        }
    }
    let (a0, a1) = (alphas.iter().copied().fold(f64::INFINITY, f64::min), alphas.iter().copied().fold(0.0, f64::max));
    let pad = ((a1 - a0) * 0.1).max(0.02);
    let x_range = (a0 - pad, (a1 + pad).min(1.0 + pad));
    // Theory curves (analysis::theory): coloured noise at Navier-Stokes
    // order and its white-noise approximation, sampled over the alpha range.
    let grid: Vec<f64> = (0..=60).map(|k| x_range.0 + (x_range.1.min(1.0) - x_range.0) * k as f64 / 60.0).collect();
    for (label, line, c) in [
        ("theory: coloured noise", Line::Solid, c_coloured_noise as fn(f64) -> f64),
        ("theory: white-noise approximation", Line::Dotted, c_white_noise),
    ] {
        let pts: Vec<Pt> = grid.iter().map(|&x| Pt { x, y: c(x), err: 0.0 }).collect();
        values.extend(pts.iter().map(|p| (p.y, 0.0)));
        series.insert(0, Series::new(label.to_string(), INK).line(line).points(pts));
    }
    series.insert(
        0,
        Series::new("c = 1 (fluctuation-dissipation)".to_string(), INK)
            .line(Line::Dashed)
            .points(vec![Pt { x: x_range.0, y: 1.0, err: 0.0 }, Pt { x: x_range.1, y: 1.0, err: 0.0 }]),
    );
    if any_near {
        series.push(
            Series::new(format!("open: a size with N/N_{{c}} ≥ {NEAR_CRITICAL}"), INK)
                .marker(Marker::Circle)
                .hollow(true),
        );
    }
    let panel = Panel {
        label: None,
        x_label: "α (restitution coefficient)".into(),
        y_label: "c_{∞} (dimensionless)".into(),
        x_range,
        y_range: range_of(values.into_iter(), &[]),
        y_log: false,
        series,
        shade: Vec::new(),
    };
    let mut routes: Vec<&str> = data.extrapolations.iter().filter_map(|e| e.estimator.as_deref()).collect();
    routes.sort_unstable();
    routes.dedup();
    let mut notes = vec!["N → ∞ from the linear fits in 1/N; bars: ± 1 s.e. (propagated)".to_string()];
    if !routes.is_empty() {
        let named: Vec<String> = routes.iter().map(|r| route_text(r)).collect();
        notes.push(format!("c by the {}", named.join("; ")));
    }
    Ok(single("fig6_c_inf", "c_{∞} = ν̃′_{∞} / ν̃_{∞} against α", notes, panel))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn extrapolation(group_key: &str, alpha: f64, c_inf: f64, n_over_nc: f64) -> Extrapolation {
        Extrapolation {
            group_key: group_key.into(),
            alpha: Some(alpha),
            c_inf: Some((c_inf, 0.01)),
            max_n_over_n_critical: Some(n_over_nc),
            ..Extrapolation::default()
        }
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
        let data = Data {
            points: Vec::new(),
            extrapolations: vec![extrapolation(md, 0.8, 1.1, 0.5), extrapolation(dsmc, 0.8, 1.2, 0.95)],
            shells: Vec::new(),
        };
        let plot = fig6(&data).expect("fig6 draws");
        let series = &plot.panels[0].series;
        let labels: Vec<&str> = series.iter().filter_map(|s| s.label.as_deref()).collect();
        assert!(labels.contains(&"MD"), "{labels:?}");
        let dsmc_label = variant_label(&variant_of(dsmc));
        assert!(labels.contains(&dsmc_label.as_str()), "{dsmc_label:?} not in {labels:?}");
        // The two theory curves, at the values of analysis::theory.
        for name in ["theory: coloured noise", "theory: white-noise"] {
            let curve = series.iter().find(|s| s.label.as_deref().is_some_and(|l| l.starts_with(name)));
            let curve = curve.unwrap_or_else(|| panic!("no {name:?} curve in {labels:?}"));
            assert!(curve.points.len() > 10 && curve.points.iter().all(|p| p.x <= 1.0));
        }
        // Exactly one entry per variant, whatever the split into solid/hollow.
        assert_eq!(labels.iter().filter(|l| **l == dsmc_label).count(), 1, "{labels:?}");
        // MD and DSMC at the same alpha are dodged apart, symmetrically.
        let dodges: Vec<f64> =
            series.iter().filter(|s| s.marker.is_some() && !s.points.is_empty()).map(|s| s.dodge).collect();
        assert_eq!(dodges, vec![-0.5, 0.5]);
    }
}
