//! The k-spectrum (docs/physics.md 5b): c and nu~ of every (N, shell)
//! point against k~^2, one series per (method, alpha), with the k -> 0 fit
//! of `granflux_analysis::klimit` (the form its leave-one-out chose) and
//! its value at k~^2 = 0 with the total error, the theory at k -> 0 and the
//! critical k~ of the shear instability. Every number of a series comes from
//! the route its analysis chose, named on the figure.

use granflux_analysis::klimit::{KLimit, KPoint, k_limit};
use granflux_analysis::kspectrum::chosen_curve;
use granflux_analysis::report::NEAR_CRITICAL;
use granflux_analysis::theory::{Sonine, c_coloured_noise, c_white_noise, k_tilde_sq_critical, nu_tilde};

use crate::data::{Data, ShellRow};
use crate::paper::{Skip, dodge, range_of, short, variant_label, variant_of};
use crate::plot::{Errors, Figure, INK, Line, Marker, Panel, Pt, Rgb, Series, color};

/// The figure's file stem.
pub(crate) const FILE: &str = "k_spectrum";
/// One marker per N (the series are told apart by colour).
const N_MARKERS: [Marker; 6] =
    [Marker::Square, Marker::Circle, Marker::Diamond, Marker::Triangle, Marker::InvTriangle, Marker::Pentagon];
/// Dodge between neighbouring (series, N) markers sharing a k~^2, in the
/// renderer's dodge units.
const DODGE_STEP: f64 = 0.8;
/// Points on each fit curve.
const CURVE_SAMPLES: usize = 60;
/// The theory marks span this fraction of the axis from its left edge.
const THEORY_MARK: f64 = 0.22;
/// The cutoff line's grey.
const CUTOFF_GREY: Rgb = Rgb(150, 150, 150);

/// The quantity of a panel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Quantity {
    C,
    NuTilde,
}

impl Quantity {
    fn of(self, r: &ShellRow) -> Option<(f64, f64)> {
        match self {
            Quantity::C => r.c,
            Quantity::NuTilde => r.nu_tilde,
        }
    }
    fn symbol(self) -> &'static str {
        match self {
            Quantity::C => "c",
            Quantity::NuTilde => "ν̃",
        }
    }
    /// The theory at k -> 0: (dotted, dash-dotted) values.
    fn theory(self, alpha: f64) -> (f64, f64) {
        match self {
            Quantity::C => (c_coloured_noise(alpha), c_white_noise(alpha)),
            Quantity::NuTilde => (nu_tilde(alpha, Sonine::Standard), nu_tilde(alpha, Sonine::Modified)),
        }
    }
}

/// One series: the rows of one (method, alpha, route).
struct Spectrum<'a> {
    label: String,
    alpha: f64,
    rows: Vec<&'a ShellRow>,
}

/// The k -> 0 limit of `q` over a series' points with k~^2 <= `k2_max`,
/// exactly as `analysis::klimit` gives it, and the largest k~^2 fitted.
pub(crate) fn series_limit(rows: &[&ShellRow], q: Quantity, k2_max: f64) -> Result<(KLimit, f64), String> {
    let points: Vec<KPoint> = rows
        .iter()
        .filter_map(|r| q.of(r).map(|(value, err)| KPoint { k2: r.k2, value, err, box_ratio: r.box_ratio }))
        .collect();
    let end = points.iter().map(|p| p.k2).filter(|&k| k <= k2_max).fold(0.0, f64::max);
    k_limit(&points, k2_max).map(|l| (l, end)).map_err(|e| e.to_string())
}

/// The series of the shells table, MD first, then by method and alpha.
fn spectra(data: &Data) -> Vec<Spectrum<'_>> {
    let mut keys: Vec<(String, f64, String)> = Vec::new();
    for r in &data.shells {
        let key = (variant_of(&r.group_key), r.alpha, r.route.clone());
        if !keys.contains(&key) {
            keys.push(key);
        }
    }
    keys.sort_by(|a, b| {
        (!a.0.contains("engine=md"), &a.0, a.2.as_str())
            .cmp(&(!b.0.contains("engine=md"), &b.0, b.2.as_str()))
            .then(a.1.total_cmp(&b.1))
    });
    let several_routes = keys.first().is_some_and(|f| keys.iter().any(|k| k.2 != f.2));
    keys.into_iter()
        .map(|(variant, alpha, route)| {
            let mut label = format!("{}, α = {}", variant_label(&variant), short(alpha));
            if several_routes {
                label.push_str(&format!(", route {route}"));
            }
            let rows = data
                .shells
                .iter()
                .filter(|r| variant_of(&r.group_key) == variant && r.alpha == alpha && r.route == route)
                .collect();
            Spectrum { label, alpha, rows }
        })
        .collect()
}

/// "1.1750 ± 0.0510": the value and its total error (the form chosen is
/// `results`' and `klimit`'s to name; the figure says how it was chosen).
fn limit_text(l: &KLimit) -> String {
    format!("{:.4} ± {:.4}", l.value, l.total_err)
}

/// The k-spectrum figure, or why not: the sweep needs rows of shells > 1.
pub(crate) fn k_spectrum(data: &Data, k2_max: f64) -> Result<Figure, Skip> {
    if !data.shells.iter().any(|r| r.shell > 1) {
        return Err("no analysed shell above 1 (a sweep with `shells` = 8, say, samples them)".into());
    }
    let spectra = spectra(data);
    let mut ns: Vec<usize> = data.shells.iter().map(|r| r.n).collect();
    ns.sort_unstable();
    ns.dedup();
    let mut alphas: Vec<f64> = spectra.iter().map(|s| s.alpha).collect();
    alphas.sort_by(f64::total_cmp);
    alphas.dedup();
    let x_max = data.shells.iter().map(|r| r.k2).fold(0.0, f64::max) * 1.04;
    let x_range = (-0.07 * x_max, x_max);
    // The theory and the critical marker take the colour of the first
    // series at their alpha.
    let alpha_color = |alpha: f64| spectra.iter().position(|s| s.alpha == alpha).map_or(INK, color);
    let mut notes = Vec::new();
    let routes: Vec<&str> = {
        let mut r: Vec<&str> = data.shells.iter().map(|r| r.route.as_str()).collect();
        r.sort_unstable();
        r.dedup();
        r
    };
    // A note per series with both k -> 0 limits (not one per quantity).
    for s in &spectra {
        let limits: Vec<String> = [Quantity::C, Quantity::NuTilde]
            .into_iter()
            .filter_map(|q| series_limit(&s.rows, q, k2_max).ok().map(|(l, _)| (q, l)))
            .map(|(q, l)| format!("{} → {}", q.symbol(), limit_text(&l)))
            .collect();
        if !limits.is_empty() {
            notes.push(format!("{}: {}", s.label, limits.join(", ")));
        }
    }
    let labels: Vec<String> = spectra.iter().map(|s| s.label.clone()).collect();
    let mut any_near = false;
    let mut panels = Vec::new();
    for q in [Quantity::C, Quantity::NuTilde] {
        let mut series = Vec::new();
        let mut values: Vec<(f64, f64)> = Vec::new();
        let count = spectra.len() * ns.len();
        for (si, s) in spectra.iter().enumerate() {
            let c = color(si);
            let limit = series_limit(&s.rows, q, k2_max);
            let mut label = match &limit {
                Ok((l, end)) => {
                    let curve: Vec<Pt> =
                        chosen_curve(l, *end, CURVE_SAMPLES).into_iter().map(|(x, y)| Pt { x, y, err: 0.0 }).collect();
                    values.extend(curve.iter().map(|p| (p.y, 0.0)));
                    values.push((l.value, l.total_err));
                    series.push(Series::new(labels[si].clone(), c).line(Line::Solid).points(curve));
                    let bars = Errors::Bars { every: 1, offset: 0 };
                    let star = vec![Pt { x: 0.0, y: l.value, err: l.total_err }];
                    let shift = DODGE_STEP * dodge(si, spectra.len());
                    series.push(Series::new(None, c).marker(Marker::Star).errors(bars).dodge(shift).points(star));
                    None
                }
                Err(why) => {
                    notes.push(format!("{}: {} not fitted ({why})", s.label, q.symbol()));
                    Some(labels[si].clone())
                }
            };
            for (ni, &n) in ns.iter().enumerate() {
                for near in [false, true] {
                    let pts: Vec<Pt> = s
                        .rows
                        .iter()
                        .filter(|r| r.n == n && r.near_critical == near)
                        .filter_map(|r| q.of(r).map(|(y, err)| Pt { x: r.k2, y, err }))
                        .collect();
                    if pts.is_empty() {
                        continue;
                    }
                    any_near |= near;
                    values.extend(pts.iter().map(|p| (p.y, p.err)));
                    let shift = DODGE_STEP * dodge(si * ns.len() + ni, count);
                    let bars = Errors::Bars { every: 1, offset: 0 };
                    series.push(
                        Series::new(label.take(), c)
                            .marker(N_MARKERS[ni % N_MARKERS.len()])
                            .hollow(near)
                            .errors(bars)
                            .dodge(shift)
                            .points(pts),
                    );
                }
            }
        }
        for &alpha in &alphas {
            let (dotted, dash_dot) = q.theory(alpha);
            values.push((dotted, 0.0));
            values.push((dash_dot, 0.0));
        }
        let y_range = range_of(values.into_iter(), &[]);
        // The theory holds at k -> 0: a short mark from the left edge, not
        // a line through the data at large k.
        let theory_end = x_range.0 + THEORY_MARK * (x_range.1 - x_range.0);
        let across = |y: f64| vec![Pt { x: x_range.0, y, err: 0.0 }, Pt { x: theory_end, y, err: 0.0 }];
        let upright = |x: f64| vec![Pt { x, y: y_range.0, err: 0.0 }, Pt { x, y: y_range.1, err: 0.0 }];
        // Theory and markers first, under the data.
        let mut under = Vec::new();
        for &alpha in &alphas {
            let c = alpha_color(alpha);
            let (dotted, dash_dot) = q.theory(alpha);
            under.push(Series::new(None, c).line(Line::Dotted).points(across(dotted)));
            under.push(Series::new(None, c).line(Line::DashDot).points(across(dash_dot)));
            let k2_c = k_tilde_sq_critical(alpha, nu_tilde(alpha, Sonine::Standard));
            if k2_c > 0.0 && k2_c < x_range.1 {
                under.push(Series::new(None, c).line(Line::Dashed).points(upright(k2_c)));
            }
        }
        if k2_max < x_range.1 {
            under.push(Series::new(None, CUTOFF_GREY).line(Line::Solid).points(upright(k2_max)));
        }
        under.append(&mut series);
        panels.push(Panel {
            label: None,
            x_label: "k̃² = (k λ_{0})²".into(),
            y_label: format!("{} (dimensionless)", q.symbol()),
            x_range,
            y_range,
            y_log: false,
            series: under,
            shade: Vec::new(),
        });
    }
    // Legend-only entries, on the first panel.
    let first = &mut panels[0].series;
    for (ni, &n) in ns.iter().enumerate() {
        first.push(Series::new(format!("N = {n}"), INK).marker(N_MARKERS[ni % N_MARKERS.len()]));
    }
    first.push(Series::new("k → 0 limit ± total error".to_string(), INK).marker(Marker::Star));
    first.push(Series::new("k → 0 theory: standard Sonine ν̃, coloured-noise c".to_string(), INK).line(Line::Dotted));
    first.push(Series::new("k → 0 theory: modified Sonine ν̃, white-noise c".to_string(), INK).line(Line::DashDot));
    if alphas.iter().any(|&a| k_tilde_sq_critical(a, nu_tilde(a, Sonine::Standard)) > 0.0) {
        first.push(Series::new("k̃_{c}²: shear instability".to_string(), INK).line(Line::Dashed));
    }
    if k2_max < x_range.1 {
        first.push(Series::new(format!("fit cutoff k̃² = {}", short(k2_max)), CUTOFF_GREY).line(Line::Solid));
    }
    if any_near {
        first.push(Series::new(format!("open: N/N_{{c}} ≥ {NEAR_CRITICAL}"), INK).marker(Marker::Circle).hollow(true));
    }
    let density = data.shells[0].density;
    notes.insert(0, format!("nσ² = {}; every shell m² + n² of every N; bars: ± 1 s.e. (jackknife)", short(density)));
    notes.insert(
        1,
        format!("lines: k → 0 fit over k̃² ≤ {} (form by leave-one-out); route: {}", short(k2_max), routes.join(", ")),
    );
    let title = format!("c and ν̃ against k̃² (route {})", routes.join(", "));
    Ok(Figure { file: FILE, title, notes, panels })
}
