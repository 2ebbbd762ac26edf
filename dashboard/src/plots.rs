//! The sweep page's three plots, from the pulled tables: C_perp(tau) of a
//! point with its fitted exponential; nu~ and nu~' against 1/N for the
//! point's N -> infinity group with the fits and the extrapolated point;
//! c_inf against alpha with the white- and coloured-noise theory curves
//! (`granflux_analysis::theory`).

use granflux_analysis::theory::{c_coloured_noise, c_white_noise};

use crate::svg::{Plot, Series, Style};
use crate::table::Table;

/// (x, y, error of y), as [`Series`] holds them.
type Triple = (f64, f64, f64);

const BLUE: &str = "#1f77b4";
const ORANGE: &str = "#ff7f0e";
const GREEN: &str = "#2ca02c";
const RED: &str = "#d62728";
const GREY: &str = "#555555";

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
        Some(p) => format!("C_perp(tau) of point {p}"),
        None => "C_perp(tau): no point analysed yet".into(),
    };
    Plot {
        id: "correlation",
        title,
        x_label: "tau (t*)".into(),
        y_label: "C_perp / v_th(0)^2".into(),
        series: vec![
            Series { name: "measured (jackknife error)".into(), color: BLUE, style: Style::Points, points: data },
            Series { name: "fit C(0) exp(-tau/tau0)".into(), color: RED, style: Style::Line, points: fit },
        ],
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
                Some((1.0 / n, points.num(r, col)?, points.num(r, &format!("{col}_err")).unwrap_or(f64::NAN)))
            })
            .collect()
    };
    let row = group.and_then(|g| (0..extrapolations.len()).find(|&r| extrapolations.text(r, "group_key") == Some(g)));
    // The extrapolation fits the estimator it names; the points drawn are
    // that estimator's columns (fit: the paper's; raw: raw C(0), so nu~'
    // differs; integral and weighted: both differ).
    let estimator = row.and_then(|r| extrapolations.text(r, "estimator")).unwrap_or("fit").to_string();
    let (nu_col, nup_col) = match estimator.as_str() {
        "raw" => ("nu_tilde", "nu_tilde_prime_raw"),
        "integral" => ("nu_tilde_int", "nu_tilde_prime_int"),
        "weighted" => ("nu_tilde_w", "nu_tilde_prime_w"),
        _ => ("nu_tilde", "nu_tilde_prime"),
    };
    let (nu, nu_prime) = (measured(nu_col), measured(nup_col));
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
        (vec![(0.0, v, f64::NAN), (x_max, v + s * x_max, f64::NAN)], vec![(0.0, v, err)])
    };
    let (nu_fit, nu_inf) = fit("nu_tilde");
    let (nup_fit, nup_inf) = fit("nu_tilde_prime");
    Plot {
        id: "one-over-n",
        title: match group {
            Some(g) => format!("nu~ and nu~' against 1/N: {g}"),
            None => "nu~ and nu~' against 1/N".into(),
        },
        x_label: "1/N".into(),
        y_label: "nu~, nu~'".into(),
        series: vec![
            Series { name: format!("nu~ ({estimator})"), color: BLUE, style: Style::Points, points: nu },
            Series { name: "nu~ fit".into(), color: BLUE, style: Style::Dashed, points: nu_fit },
            Series {
                name: format!("nu~' = c nu~ ({estimator})"),
                color: ORANGE,
                style: Style::Points,
                points: nu_prime,
            },
            Series { name: "nu~' fit".into(), color: ORANGE, style: Style::Dashed, points: nup_fit },
            Series {
                name: "N -> infinity".into(),
                color: RED,
                style: Style::Points,
                points: [nu_inf, nup_inf].concat(),
            },
        ],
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
        title: "c_inf against alpha".into(),
        x_label: "alpha".into(),
        y_label: "c_inf".into(),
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
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::svg::render;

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
