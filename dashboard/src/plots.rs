//! The sweep page's plots, from the pulled tables: C_perp(tau) of a
//! point with its fitted exponential; nu~ and nu~' against 1/N for the
//! point's N -> infinity group with the fits and the extrapolated point;
//! c_inf against alpha with the white- and coloured-noise theory curves
//! (`granflux_analysis::theory`); and, for a sweep that samples shells
//! above 1, the k-spectrum: c and nu~ of every (N, shell) against k~^2
//! with the k -> 0 fit of `granflux_analysis::klimit`.

use granflux_analysis::klimit::{KLimit, KPoint, k_limit};
use granflux_analysis::kspectrum::chosen_curve;
use granflux_analysis::pipeline::{Estimator, RouteColumns};
use granflux_analysis::theory::{Sonine, c_coloured_noise, c_white_noise, k_tilde_sq_critical, nu_tilde};

use crate::history::Observation;
use crate::svg::{Plot, Series, Style};
use crate::table::Table;

/// (x, y, error of y), as [`Series`] holds them.
type Triple = (f64, f64, f64);

const BLUE: &str = "#1f77b4";
const ORANGE: &str = "#ff7f0e";
const GREEN: &str = "#2ca02c";
const RED: &str = "#d62728";
const GREY: &str = "#555555";

/// The one-over-N plot's abscissa is 10^3 / N (short tick labels).
const INVERSE_N_SCALE: f64 = 1e3;

/// Most markers of C_perp drawn (every k-th lag beyond that).
const MAX_LAG_MARKERS: usize = 80;

/// C_perp(tau) of `point`: the correlations rows of that point, and
/// C(0)_fit exp(-tau / tau0) from its points row.
pub fn correlation(point: Option<u64>, points: &Table, correlations: &Table) -> Plot {
    let mut data = Vec::new();
    let row = point.and_then(|p| (0..points.len()).find(|&r| points.num(r, "point_id") == Some(p as f64)));
    // Lags up to 6 tau0 (where C has decayed to e^-6 of C(0)), when known.
    let lag_max = row.and_then(|r| points.num(r, "tau0")).filter(|t| *t > 0.0).map_or(f64::INFINITY, |t| 6.0 * t);
    if let Some(p) = point {
        let rows: Vec<usize> = (0..correlations.len())
            .filter(|&r| correlations.num(r, "point_id") == Some(p as f64))
            .filter(|&r| correlations.num(r, "lag_tau").is_some_and(|t| t <= lag_max))
            .collect();
        let every = rows.len().div_ceil(MAX_LAG_MARKERS).max(1);
        for r in rows.into_iter().step_by(every) {
            let (Some(t), Some(c)) = (correlations.num(r, "lag_tau"), correlations.num(r, "c")) else { continue };
            data.push((t, c, correlations.num(r, "c_err").unwrap_or(f64::NAN)));
        }
    }
    let mut fit = Vec::new();
    if let (Some(r), Some(last)) = (row, data.last().map(|d| d.0))
        && let (Some(c0), Some(tau0)) = (points.num(r, "c0_fit"), points.num(r, "tau0"))
        && tau0 > 0.0
    {
        fit = (0..=60).map(|i| last * i as f64 / 60.0).map(|t| (t, c0 * (-t / tau0).exp(), f64::NAN)).collect();
    }
    let title = match point {
        Some(p) => format!("C_{{⊥}}(τ) of point {p}"),
        None => "C_{⊥}(τ): no point analysed yet".into(),
    };
    Plot {
        id: "correlation",
        title,
        x_label: "τ (t*)".into(),
        y_label: "C_{⊥} / v_{th}(0)²".into(),
        series: vec![
            Series { name: "measured (jackknife error)".into(), color: BLUE, style: Style::Points, points: data },
            Series { name: "fit C_{fit}(0) exp(−τ/τ_{0})".into(), color: RED, style: Style::Line, points: fit },
        ],
        legend_below: false,
    }
}

/// nu~ and nu~' against 1/N for `group`, with the straight-line fits
/// value_inf + slope / N and the extrapolated values at 1/N = 0.
pub fn one_over_n(group: Option<&str>, points: &Table, extrapolations: &Table) -> Plot {
    let in_group: Vec<usize> =
        (0..points.len()).filter(|&r| group.is_some() && points.text(r, "group_key") == group).collect();
    let measured = |col: &str| -> Vec<(f64, f64, f64)> {
        in_group
            .iter()
            .filter_map(|&r| {
                let n = points.num(r, "n")?;
                Some((
                    INVERSE_N_SCALE / n,
                    points.num(r, col)?,
                    points.num(r, &format!("{col}_err")).unwrap_or(f64::NAN),
                ))
            })
            .collect()
    };
    let row = group.and_then(|g| (0..extrapolations.len()).find(|&r| extrapolations.text(r, "group_key") == Some(g)));
    // The extrapolation fits the route it names, the points' own: the
    // plain columns of the points table hold that route.
    let estimator = row.and_then(|r| extrapolations.text(r, "estimator")).unwrap_or("paper").to_string();
    let plain = RouteColumns::CHOSEN;
    let (nu, nu_prime) = (measured(plain.nu_tilde), measured(plain.nu_tilde_prime));
    let x_max = nu.iter().chain(&nu_prime).map(|p| p.0).fold(0.0, f64::max);
    // The fit line from 1/N = 0 to the largest 1/N, and the value at 0.
    let fit = |name: &str| -> (Vec<Triple>, Vec<Triple>) {
        let Some(r) = row else { return (vec![], vec![]) };
        let (Some(v), Some(s)) =
            (extrapolations.num(r, &format!("{name}_inf")), extrapolations.num(r, &format!("{name}_slope")))
        else {
            return (vec![], vec![]);
        };
        let err = extrapolations.num(r, &format!("{name}_inf_err")).unwrap_or(f64::NAN);
        (vec![(0.0, v, f64::NAN), (x_max, v + s * x_max / INVERSE_N_SCALE, f64::NAN)], vec![(0.0, v, err)])
    };
    let (nu_fit, nu_inf) = fit("nu_tilde");
    let (nup_fit, nup_inf) = fit("nu_tilde_prime");
    Plot {
        id: "one-over-n",
        title: match group {
            Some(g) => format!("ν̃ and ν̃′ against 1/N: {g}"),
            None => "ν̃ and ν̃′ against 1/N".into(),
        },
        x_label: "10³/N".into(),
        y_label: "ν̃, ν̃′".into(),
        series: vec![
            Series { name: format!("ν̃ ({estimator})"), color: BLUE, style: Style::Points, points: nu },
            Series { name: "ν̃ fit".into(), color: BLUE, style: Style::Dashed, points: nu_fit },
            Series {
                name: format!("ν̃′ = c ν̃ ({estimator})"), color: ORANGE, style: Style::Points, points: nu_prime
            },
            Series { name: "ν̃′ fit".into(), color: ORANGE, style: Style::Dashed, points: nup_fit },
            Series { name: "N → ∞".into(), color: RED, style: Style::Points, points: [nu_inf, nup_inf].concat() },
        ],
        legend_below: false,
    }
}

/// c_inf of every extrapolated group against alpha, MD and DSMC apart,
/// with the theory curves over the alphas shown (at least 0.6 to 1).
pub fn c_inf(extrapolations: &Table) -> Plot {
    let engine = |e: &str| -> Vec<(f64, f64, f64)> {
        (0..extrapolations.len())
            .filter(|&r| extrapolations.text(r, "engine") == Some(e))
            .filter_map(|r| {
                Some((
                    extrapolations.num(r, "alpha")?,
                    extrapolations.num(r, "c_inf")?,
                    extrapolations.num(r, "c_inf_err").unwrap_or(f64::NAN),
                ))
            })
            .collect()
    };
    let (md, dsmc) = (engine("md"), engine("dsmc"));
    let lo = md.iter().chain(&dsmc).map(|p| p.0).fold(0.6, f64::min).max(0.05);
    let alphas: Vec<f64> = (0..=80).map(|i| lo + (1.0 - lo) * i as f64 / 80.0).collect();
    let curve = |f: fn(f64) -> f64| alphas.iter().map(|&a| (a, f(a), f64::NAN)).collect::<Vec<_>>();
    Plot {
        id: "c-inf",
        title: "c_{∞} against α".into(),
        x_label: "α".into(),
        y_label: "c_{∞}".into(),
        series: vec![
            Series { name: "MD".into(), color: BLUE, style: Style::Points, points: md },
            Series { name: "DSMC".into(), color: GREEN, style: Style::Points, points: dsmc },
            Series {
                name: "theory, coloured noise".into(),
                color: RED,
                style: Style::Line,
                points: curve(c_coloured_noise),
            },
            Series {
                name: "theory, white noise".into(),
                color: GREY,
                style: Style::Dashed,
                points: curve(c_white_noise),
            },
        ],
        legend_below: false,
    }
}

/// The error of c_inf of every group against the CPU spent, from the
/// dashboard's observations ([`crate::history`]), with a line falling as
/// 1/sqrt(CPU) from each group's first observation (what more runs of the
/// same design buy) and the goal of a c_inf target where the sweep has one.
pub fn convergence(history: &[Observation], goals: &[(String, f64)]) -> Plot {
    let minutes = history.last().is_some_and(|o| o.cpu_seconds > 300.0);
    let (scale, unit) = if minutes { (60.0, "CPU-min") } else { (1.0, "CPU-s") };
    let mut groups: Vec<&str> = history.iter().flat_map(|o| o.groups.iter().map(|g| g.group_key.as_str())).collect();
    groups.sort_unstable();
    groups.dedup();
    let mut series = Vec::new();
    let mut any_curve = false;
    for (i, group) in groups.iter().enumerate() {
        let color = SERIES_COLORS[i % SERIES_COLORS.len()];
        let points: Vec<Triple> = history
            .iter()
            .filter_map(|o| {
                let g = o.groups.iter().find(|g| g.group_key == *group)?;
                Some((o.cpu_seconds / scale, g.c_inf_err, f64::NAN))
            })
            .collect();
        let last = history.iter().rev().find_map(|o| o.groups.iter().find(|g| g.group_key == *group));
        let name = match last {
            Some(g) => format!("{group}: c_{{∞}} = {:.4} ± {:.4}", g.c_inf, g.c_inf_err),
            None => group.to_string(),
        };
        if let (Some(first), Some(end)) = (points.first().copied(), points.last().map(|p| p.0))
            && first.0 > 0.0
            && end > first.0
        {
            let curve = (0..=30)
                .map(|k| first.0 + (end - first.0) * f64::from(k) / 30.0)
                .map(|x| (x, first.1 * (first.0 / x).sqrt(), f64::NAN))
                .collect();
            series.push(Series { name: String::new(), color, style: Style::Dashed, points: curve });
            any_curve = true;
        }
        series.push(Series { name, color, style: Style::Points, points: points.clone() });
        series.push(Series { name: String::new(), color, style: Style::Line, points });
    }
    if any_curve {
        series.push(Series {
            name: "dashed: ∝ 1/√CPU from the first".into(),
            color: GREY,
            style: Style::Dashed,
            points: vec![],
        });
    }
    let x_end = history.last().map_or(0.0, |o| o.cpu_seconds / scale);
    for (label, goal) in goals {
        series.push(Series {
            name: format!("goal of {label}: {goal:.4}"),
            color: RED,
            style: Style::Line,
            points: vec![(0.0, *goal, f64::NAN), (x_end, *goal, f64::NAN)],
        });
    }
    Plot {
        id: "convergence",
        title: "Error of c_{∞} against the CPU spent".into(),
        x_label: format!("CPU spent on finished runs ({unit})"),
        y_label: "error of c_{∞} (1 s.e.)".into(),
        series,
        legend_below: true,
    }
}

/// Series colours of the k-spectrum, in turn.
const SERIES_COLORS: [&str; 4] = [BLUE, ORANGE, GREEN, RED];

/// The quantity of a k-spectrum plot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KQuantity {
    /// c of the route.
    C,
    /// nu~ of the route.
    NuTilde,
}

impl KQuantity {
    fn name(self) -> &'static str {
        match self {
            KQuantity::C => "c",
            KQuantity::NuTilde => "ν̃",
        }
    }
}

/// One series of the k-spectrum: the `shells` rows of one group (engine,
/// alpha and method; N varies) analysed by one route.
#[derive(Debug, Clone)]
pub struct KSeries {
    /// The group key and the route, as shown.
    pub label: String,
    /// Restitution coefficient.
    pub alpha: f64,
    /// The route (`weighted`, `paper`, `raw`, `integral`).
    pub route: Estimator,
    /// Rows of the `shells` table.
    pub rows: Vec<usize>,
}

/// The route a `shells` row was analysed by (none for a row without an
/// analysis; "" is the paper's, as older records read).
pub fn row_route(shells: &Table, r: usize) -> Option<Estimator> {
    shells.text(r, "estimator").and_then(|e| Estimator::parse(if e.is_empty() { "paper" } else { e }))
}

/// The value and error of `q` in row `r` by the row's own route (the
/// plain columns).
pub fn row_value(shells: &Table, r: usize, q: KQuantity) -> Option<(f64, f64)> {
    row_route(shells, r)?;
    let cols = RouteColumns::CHOSEN;
    let col = match q {
        KQuantity::C => cols.c,
        KQuantity::NuTilde => cols.nu_tilde,
    };
    Some((shells.num(r, col)?, shells.num(r, &format!("{col}_err")).filter(|e| *e > 0.0)?))
}

/// Whether the table holds an analysed shell above 1 (the sweep samples them).
pub fn has_higher_shells(shells: &Table) -> bool {
    (0..shells.len()).any(|r| shells.num(r, "shell").is_some_and(|s| s > 1.0) && row_route(shells, r).is_some())
}

/// The series of a `shells` table, in the order of their first row.
pub fn k_series(shells: &Table) -> Vec<KSeries> {
    let mut out: Vec<KSeries> = Vec::new();
    for r in 0..shells.len() {
        let (Some(key), Some(alpha), Some(route)) =
            (shells.text(r, "group_key"), shells.num(r, "alpha"), row_route(shells, r))
        else {
            continue;
        };
        let method: Vec<&str> = key.split(' ').filter(|t| !t.starts_with("alpha=")).collect();
        let label = format!("{} α={alpha} ({})", method.join(" "), route.name());
        match out.iter_mut().find(|s| s.label == label) {
            Some(s) => s.rows.push(r),
            None => out.push(KSeries { label, alpha, route, rows: vec![r] }),
        }
    }
    out
}

/// The k -> 0 limit of `q` over a series' points with k~^2 <= `k2_max`
/// (`analysis::klimit`), with the largest k~^2 fitted; or why not.
pub fn k_limit_of(shells: &Table, s: &KSeries, q: KQuantity, k2_max: f64) -> Result<(KLimit, f64), String> {
    let points: Vec<KPoint> = s
        .rows
        .iter()
        .filter_map(|&r| {
            let box_ratio = shells.num(r, "n_over_n_critical").filter(|x| x.is_finite()).unwrap_or(0.0);
            Some((shells.num(r, "k_tilde_sq")?, row_value(shells, r, q)?, box_ratio))
        })
        .map(|(k2, (value, err), box_ratio)| KPoint { k2, value, err, box_ratio })
        .collect();
    let end = points.iter().map(|p| p.k2).filter(|&k| k <= k2_max).fold(0.0, f64::max);
    k_limit(&points, k2_max).map(|l| (l, end)).map_err(|e| e.to_string())
}

/// c or nu~ of every (N, shell) point against k~^2, a series per group
/// and route, each with its k -> 0 fit (the chosen form, up to the largest
/// k~^2 fitted) and its value at k~^2 = 0 with the total error; the theory
/// at k -> 0 (c: coloured noise; nu~: standard Sonine) and the critical
/// k~^2 of the shear instability per alpha.
pub fn k_spectrum(shells: &Table, q: KQuantity, k2_max: f64) -> Plot {
    let mut series = Vec::new();
    let all = k_series(shells);
    let mut y_span = (f64::INFINITY, f64::NEG_INFINITY);
    for (i, s) in all.iter().enumerate() {
        let color = SERIES_COLORS[i % SERIES_COLORS.len()];
        let points: Vec<Triple> = s
            .rows
            .iter()
            .filter_map(|&r| Some((shells.num(r, "k_tilde_sq")?, row_value(shells, r, q)?)))
            .map(|(k2, (v, e))| (k2, v, e))
            .collect();
        for p in &points {
            y_span = (y_span.0.min(p.1 - p.2), y_span.1.max(p.1 + p.2));
        }
        series.push(Series { name: s.label.clone(), color, style: Style::Points, points });
        if let Ok((l, end)) = k_limit_of(shells, s, q, k2_max) {
            let curve = chosen_curve(&l, end, 40).into_iter().map(|(x, y)| (x, y, f64::NAN)).collect();
            series.push(Series { name: String::new(), color, style: Style::Line, points: curve });
            series.push(Series {
                name: format!("k → 0: {:.4} ± {:.4} ({})", l.value, l.total_err, l.chosen.name()),
                color,
                style: Style::Points,
                points: vec![(0.0, l.value, l.total_err)],
            });
        }
    }
    let mut alphas: Vec<f64> = all.iter().map(|s| s.alpha).collect();
    alphas.sort_by(f64::total_cmp);
    alphas.dedup();
    let x_max = (0..shells.len()).filter_map(|r| shells.num(r, "k_tilde_sq")).fold(0.0, f64::max);
    for &alpha in &alphas {
        // In the colour of the first series at this alpha.
        let color = all.iter().position(|s| s.alpha == alpha).map_or(GREY, |i| SERIES_COLORS[i % SERIES_COLORS.len()]);
        let nu = nu_tilde(alpha, Sonine::Standard);
        let (theory, what) = match q {
            KQuantity::C => (c_coloured_noise(alpha), "coloured noise"),
            KQuantity::NuTilde => (nu, "standard Sonine"),
        };
        // The theory holds at k -> 0: a mark near k~^2 = 0, not a line through the data.
        series.push(Series {
            name: format!("theory at k → 0, α={alpha} ({what})"),
            color,
            style: Style::Dashed,
            points: vec![(0.0, theory, f64::NAN), (0.25 * x_max, theory, f64::NAN)],
        });
        let k2_c = k_tilde_sq_critical(alpha, nu);
        if k2_c > 0.0 && y_span.0 < y_span.1 {
            series.push(Series {
                name: format!("k̃_{{c}}² = {k2_c:.3}: shear instability, α={alpha}"),
                color: GREY,
                style: Style::Line,
                points: vec![(k2_c, y_span.0, f64::NAN), (k2_c, y_span.1, f64::NAN)],
            });
        }
    }
    let route = {
        let mut r: Vec<&str> = all.iter().map(|s| s.route.name()).collect();
        r.sort_unstable();
        r.dedup();
        r.join(", ")
    };
    Plot {
        id: match q {
            KQuantity::C => "k-spectrum-c",
            KQuantity::NuTilde => "k-spectrum-nu",
        },
        title: format!("{} against k̃² (route {route})", q.name()),
        x_label: "k̃² = (k λ_{0})²".into(),
        y_label: q.name().into(),
        series,
        legend_below: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::svg::render;

    /// The error of c_inf at each observation, a 1/sqrt(CPU) line from
    /// the first, the goal of a c_inf target; CPU in minutes past 300 s.
    #[test]
    fn convergence_draws_every_observation_the_reference_and_the_goal() {
        use crate::history::{GroupValue, Observation};
        let obs = |cpu: f64, err: f64| Observation {
            cpu_seconds: cpu,
            groups: vec![GroupValue { group_key: "engine=md alpha=0.8".into(), c_inf: 1.1, c_inf_err: err }],
        };
        let history = [obs(60.0, 0.04), obs(240.0, 0.021), obs(600.0, 0.013)];
        let p = convergence(&history, &[("engine=md alpha=0.8 c_inf".into(), 0.01)]);
        assert!(p.x_label.contains("CPU-min"), "{}", p.x_label);
        let svg = render(&p);
        assert!(svg.contains(r#"id="plot-convergence" data-points="3""#), "{svg}");
        let reference = p.series.iter().find(|s| s.style == Style::Dashed && !s.points.is_empty()).unwrap();
        let (first, last) = (reference.points[0], *reference.points.last().unwrap());
        assert!((first.1 - 0.04).abs() < 1e-12 && (last.1 - 0.04 * (1.0f64 / 10.0).sqrt()).abs() < 1e-12);
        assert!(p.series.iter().any(|s| s.name.contains("goal") && s.points[0].1 == 0.01));
        // One observation: its point, no reference line and no legend for one.
        let one = convergence(&history[..1], &[]);
        assert!(!one.series.iter().any(|s| s.name.contains("1/√CPU")));
        assert!(render(&one).contains(r#"data-points="1""#));
    }

    #[test]
    fn empty_tables_give_empty_data_but_the_theory_curves() {
        let empty = Table::default();
        let p = correlation(None, &empty, &empty);
        assert!(p.series.iter().all(|s| s.points.is_empty()));
        assert!(render(&one_over_n(None, &empty, &empty)).contains("no data yet"));
        let c = c_inf(&empty);
        assert_eq!(c.series[2].points.len(), 81);
        // The coloured-noise curve is 1 at alpha = 1 (elastic: c = 1).
        assert!((c.series[2].points.last().unwrap().1 - 1.0).abs() < 1e-12);
        assert!(render(&c).contains(r#"data-points="0""#));
    }
}
