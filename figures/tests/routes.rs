//! One route per figure: the points of Figs. 4 and 5 and their N -> infinity
//! lines come from the same numbers. The synthetic tables hold the chosen
//! route under the plain names (on exact lines in 1/N, which the
//! extrapolations table's lines are fitted through with
//! `analysis::extrapolate`, as the coordinator fits them) and the paper's
//! route, 0.05 higher, under `_paper`: a figure that drew one route's points
//! and the other's lines would put every marker 0.05 off its line, 25 times
//! the errors drawn.

use std::sync::Arc;

use arrow::array::{ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray};
use granflux_analysis::extrapolate::{SizePoint, extrapolate};
use granflux_analysis::jackknife::Estimate;
use granflux_figures::{Choice, Line, Marker, Tables, paper_figures};

const ALPHAS: [f64; 2] = [0.8, 0.9];
const SIZES: [i64; 3] = [500, 1000, 2000];
const ERR: f64 = 0.002;

/// nu~ of the chosen route at (alpha, N), on an exact line in 1/N.
fn nu(alpha: f64, n: i64) -> f64 {
    0.2 + 0.1 * (1.0 - alpha) - 15.0 / n as f64
}

/// nu~' of the chosen route.
fn nu_prime(alpha: f64, n: i64) -> f64 {
    (1.0 + (1.0 - alpha)) * 0.2 + 25.0 / n as f64
}

fn tables() -> Tables {
    let rows: Vec<(f64, i64)> = ALPHAS.iter().flat_map(|&a| SIZES.iter().map(move |&n| (a, n))).collect();
    let f = |g: &dyn Fn(&(f64, i64)) -> f64| {
        Arc::new(Float64Array::from(rows.iter().map(g).collect::<Vec<_>>())) as ArrayRef
    };
    let s = |g: &dyn Fn(&(f64, i64)) -> String| {
        Arc::new(StringArray::from(rows.iter().map(g).collect::<Vec<_>>())) as ArrayRef
    };
    let key = |alpha: f64| format!("engine=md alpha={alpha}");
    let points = RecordBatch::try_from_iter([
        ("point_id", Arc::new(Int64Array::from((1..=rows.len() as i64).collect::<Vec<_>>())) as ArrayRef),
        ("group_key", s(&|r| key(r.0))),
        ("engine", s(&|_| "md".into())),
        ("alpha", f(&|r| r.0)),
        ("n", Arc::new(Int64Array::from(rows.iter().map(|r| r.1).collect::<Vec<_>>())) as ArrayRef),
        ("density", f(&|_| 0.01)),
        ("f", f(&|_| f64::NAN)),
        ("cells", Arc::new(Int64Array::from(vec![None::<i64>; rows.len()])) as ArrayRef),
        ("dt", f(&|_| f64::NAN)),
        ("collisions_scheme", Arc::new(StringArray::from(vec![None::<String>; rows.len()])) as ArrayRef),
        ("n_runs", Arc::new(Int64Array::from(vec![16; rows.len()])) as ArrayRef),
        ("estimator", s(&|_| "weighted".into())),
        ("nu_tilde", f(&|r| nu(r.0, r.1))),
        ("nu_tilde_err", f(&|_| ERR)),
        ("nu_tilde_prime", f(&|r| nu_prime(r.0, r.1))),
        ("nu_tilde_prime_err", f(&|_| ERR)),
        ("nu_tilde_paper", f(&|r| nu(r.0, r.1) + 0.05)),
        ("nu_tilde_paper_err", f(&|_| ERR)),
        ("nu_tilde_prime_paper", f(&|r| nu_prime(r.0, r.1) + 0.05)),
        ("nu_tilde_prime_paper_err", f(&|_| ERR)),
        ("n_over_n_critical", f(&|r| r.1 as f64 / 4000.0)),
        ("near_critical", Arc::new(BooleanArray::from(vec![false; rows.len()])) as ArrayRef),
    ])
    .unwrap();
    // The lines through the plain columns, fitted as the coordinator fits them.
    let fits: Vec<_> = ALPHAS
        .iter()
        .map(|&a| {
            let sizes: Vec<SizePoint> = SIZES
                .iter()
                .map(|&n| SizePoint {
                    n_particles: n as f64,
                    nu_tilde: Estimate { value: nu(a, n), err: ERR },
                    nu_tilde_prime: Estimate { value: nu_prime(a, n), err: ERR },
                    cov: None,
                })
                .collect();
            extrapolate(&sizes).unwrap()
        })
        .collect();
    let g = |h: &dyn Fn(usize) -> f64| {
        Arc::new(Float64Array::from((0..ALPHAS.len()).map(h).collect::<Vec<_>>())) as ArrayRef
    };
    let extrapolations = RecordBatch::try_from_iter([
        ("group_key", Arc::new(StringArray::from(ALPHAS.iter().map(|&a| key(a)).collect::<Vec<_>>())) as ArrayRef),
        ("estimator", Arc::new(StringArray::from(vec!["weighted"; ALPHAS.len()])) as ArrayRef),
        ("alpha", g(&|i| ALPHAS[i])),
        ("nu_tilde_inf", g(&|i| fits[i].nu_tilde.intercept.value)),
        ("nu_tilde_inf_err", g(&|i| fits[i].nu_tilde.intercept.err)),
        ("nu_tilde_slope", g(&|i| fits[i].nu_tilde.slope.value)),
        ("nu_tilde_prime_inf", g(&|i| fits[i].nu_tilde_prime.intercept.value)),
        ("nu_tilde_prime_inf_err", g(&|i| fits[i].nu_tilde_prime.intercept.err)),
        ("nu_tilde_prime_slope", g(&|i| fits[i].nu_tilde_prime.slope.value)),
        ("c_inf", g(&|i| fits[i].c_inf.value)),
        ("c_inf_err", g(&|i| fits[i].c_inf.err)),
        ("max_n_over_n_critical", g(&|_| 0.5)),
    ])
    .unwrap();
    let mut t = Tables::new();
    t.add("points", points).unwrap();
    t.add("extrapolations", extrapolations).unwrap();
    t
}

/// The y of a straight polyline at x (linear through its first and last points).
fn line_at(points: &[granflux_figures::Pt], x: f64) -> f64 {
    let (a, b) = (points[0], points[points.len() - 1]);
    a.y + (b.y - a.y) * (x - a.x) / (b.x - a.x)
}

#[test]
fn figs_4_and_5_draw_points_and_lines_of_one_route() {
    let all = paper_figures(&tables(), &Choice::default()).unwrap();
    for name in ["fig4", "fig5"] {
        let fig = all.iter().find(|(n, _)| *n == name).unwrap().1.as_ref().unwrap_or_else(|e| panic!("{name}: {e}"));
        let mut checked = 0;
        for panel in &fig.panels {
            let markers: Vec<_> = panel
                .series
                .iter()
                .filter(|s| matches!(s.marker, Some(Marker::Square | Marker::Circle)))
                .flat_map(|s| s.points.iter().copied())
                .collect();
            let lines: Vec<_> = panel
                .series
                .iter()
                // The fit lines: solid or dashed, unlabelled (theory lines are labelled).
                .filter(|s| s.marker.is_none() && matches!(s.line, Line::Solid | Line::Dashed) && s.label.is_none())
                .collect();
            assert_eq!(markers.len(), SIZES.len(), "{name}: the three sizes of the panel's alpha");
            assert_eq!(lines.len(), 1, "{name}: one N -> infinity line per panel");
            for p in &markers {
                let off = p.y - line_at(&lines[0].points, p.x);
                assert!(off.abs() < 1e-9, "{name}: the point at 1/N = {} lies {off} off its line", p.x);
                assert_eq!(p.err, ERR);
                checked += 1;
            }
        }
        assert_eq!(checked, ALPHAS.len() * SIZES.len(), "{name}");
    }
}
