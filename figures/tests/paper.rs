//! The figures from synthetic tables: three alphas give Figs. 4 and 5 as
//! three panels, each with its N -> infinity value and error bar at
//! 1/N = 0; integers as int64 (the e2e test in the root covers uint64);
//! every format encodes (a PDF of one page, a PNG, a well-formed SVG
//! whose text carries the typography).

use std::sync::Arc;

use arrow::array::{ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray};
use granflux_figures::{Choice, Figure, Format, Marker, Size, Tables, encode, paper_figures, plain};

const ALPHAS: [f64; 3] = [0.7, 0.8, 0.9];
const SIZES: [i64; 3] = [200, 400, 800];

fn f64s(v: Vec<Option<f64>>) -> ArrayRef {
    Arc::new(Float64Array::from(v))
}

fn strings(v: Vec<Option<String>>) -> ArrayRef {
    Arc::new(StringArray::from(v))
}

fn key(md: bool, alpha: f64) -> String {
    if md {
        format!("engine=md alpha={alpha}")
    } else {
        format!("engine=dsmc alpha={alpha} f=10 fictive_per_cell=25 dt=0.02")
    }
}

/// nu~(N) = nu_inf + slope / N per group, MD 5% above DSMC.
fn nu_inf(md: bool, alpha: f64) -> f64 {
    (if md { 1.05 } else { 1.0 }) * (0.5 + alpha)
}

/// (point id, MD, alpha, N).
type Row = (i64, bool, f64, i64);

fn tables() -> Tables {
    let mut rows: Vec<Row> = Vec::new();
    for (a, &alpha) in ALPHAS.iter().enumerate() {
        for (m, md) in [true, false].into_iter().enumerate() {
            for (s, &n) in SIZES.iter().enumerate() {
                rows.push((1 + (a * 6 + m * 3 + s) as i64, md, alpha, n));
            }
        }
    }
    let col = |f: &dyn Fn(&Row) -> Option<f64>| f64s(rows.iter().map(f).collect());
    let nu = |r: &Row| nu_inf(r.1, r.2) + 20.0 / r.3 as f64;
    let points = RecordBatch::try_from_iter([
        ("point_id", Arc::new(Int64Array::from(rows.iter().map(|r| r.0).collect::<Vec<_>>())) as ArrayRef),
        ("group_key", strings(rows.iter().map(|r| Some(key(r.1, r.2))).collect())),
        ("engine", strings(rows.iter().map(|r| Some(if r.1 { "md" } else { "dsmc" }.to_string())).collect())),
        ("alpha", col(&|r| Some(r.2))),
        ("n", Arc::new(Int64Array::from(rows.iter().map(|r| r.3).collect::<Vec<_>>()))),
        ("density", col(&|_| Some(0.01))),
        ("f", col(&|r| (!r.1).then_some(10.0))),
        ("cells", Arc::new(Int64Array::from(rows.iter().map(|r| (!r.1).then_some(r.3 / 250)).collect::<Vec<_>>()))),
        ("dt", col(&|r| (!r.1).then_some(0.02))),
        ("collisions_scheme", strings(rows.iter().map(|r| (!r.1).then(|| "paper".to_string())).collect())),
        ("n_runs", Arc::new(Int64Array::from(vec![8; rows.len()]))),
        ("nu_tilde", col(&|r| Some(nu(r)))),
        ("nu_tilde_err", col(&|_| Some(0.01))),
        ("nu_tilde_prime", col(&|r| Some(1.1 * nu(r)))),
        ("nu_tilde_prime_err", col(&|_| Some(0.012))),
        ("n_over_n_critical", col(&|r| Some(r.3 as f64 / 1000.0))),
        ("near_critical", Arc::new(BooleanArray::from(rows.iter().map(|r| r.3 >= 800).collect::<Vec<_>>()))),
    ])
    .unwrap();
    let groups: Vec<(bool, f64)> = ALPHAS.iter().flat_map(|&a| [(true, a), (false, a)]).collect();
    let g = |f: &dyn Fn(&(bool, f64)) -> f64| f64s(groups.iter().map(|x| Some(f(x))).collect());
    let extrapolations = RecordBatch::try_from_iter([
        ("group_key", strings(groups.iter().map(|&(md, a)| Some(key(md, a))).collect())),
        ("alpha", g(&|x| x.1)),
        ("nu_tilde_inf", g(&|x| nu_inf(x.0, x.1))),
        ("nu_tilde_inf_err", g(&|_| 0.02)),
        ("nu_tilde_slope", g(&|_| 20.0)),
        ("nu_tilde_prime_inf", g(&|x| 1.1 * nu_inf(x.0, x.1))),
        ("nu_tilde_prime_inf_err", g(&|_| 0.03)),
        ("nu_tilde_prime_slope", g(&|_| 22.0)),
        ("c_inf", g(&|_| 1.1)),
        ("c_inf_err", g(&|_| 0.02)),
        ("max_n_over_n_critical", g(&|_| 0.8)),
    ])
    .unwrap();
    let lags: Vec<f64> = (0..40).map(|k| k as f64 * 0.5).collect();
    let ids: Vec<i64> = rows.iter().flat_map(|r| std::iter::repeat_n(r.0, lags.len())).collect();
    let correlations = RecordBatch::try_from_iter([
        ("point_id", Arc::new(Int64Array::from(ids)) as ArrayRef),
        ("lag_tau", f64s(rows.iter().flat_map(|_| lags.iter().map(|&l| Some(l))).collect())),
        (
            "c",
            f64s(rows.iter().flat_map(|r| lags.iter().map(move |&l| Some(2.0 * (-l / (2.0 + r.2)).exp()))).collect()),
        ),
        ("c_err", f64s(rows.iter().flat_map(|_| lags.iter().map(|_| Some(0.01))).collect())),
    ])
    .unwrap();
    let mut t = Tables::new();
    t.add("points", points).unwrap();
    t.add("extrapolations", extrapolations).unwrap();
    t.add("correlations", correlations).unwrap();
    t
}

fn figure<'a>(all: &'a [(&'static str, Result<Figure, String>)], name: &str) -> &'a Figure {
    let (_, f) = all.iter().find(|(n, _)| *n == name).unwrap_or_else(|| panic!("no {name}"));
    f.as_ref().unwrap_or_else(|why| panic!("{name} skipped: {why}"))
}

#[test]
fn figs_4_and_5_are_one_panel_per_alpha_with_the_n_infinity_point() {
    let all = paper_figures(&tables(), &Choice::default()).unwrap();
    for (name, scale, err) in [("fig4", 1.0, 0.02), ("fig5", 1.1, 0.03)] {
        let fig = figure(&all, name);
        let labels: Vec<String> = fig.panels.iter().map(|p| p.label.clone().unwrap_or_default()).collect();
        assert_eq!(labels, vec!["α = 0.7", "α = 0.8", "α = 0.9"], "{name}");
        for (panel, &alpha) in fig.panels.iter().zip(&ALPHAS) {
            assert!(panel.x_range.0 < 0.0, "{name}: 1/N = 0 is inside the axis");
            // One star per engine at 1/N = 0, at the stored value with its error bar.
            let stars: Vec<_> =
                panel.series.iter().filter(|s| s.marker == Some(Marker::Star) && !s.points.is_empty()).collect();
            assert_eq!(stars.len(), 2, "{name} alpha {alpha}");
            for (s, md) in stars.iter().zip([true, false]) {
                let p = s.points[0];
                assert_eq!(p.x, 0.0);
                assert!((p.y - scale * nu_inf(md, alpha)).abs() < 1e-12, "{name} alpha {alpha}: {p:?}");
                assert_eq!(p.err, err);
                assert!(s.errors != granflux_figures::Errors::None);
            }
            // MD and DSMC share every 1/N: their markers are dodged apart.
            let dodges: Vec<f64> = panel
                .series
                .iter()
                .filter(|s| s.marker == Some(Marker::Square) || s.marker == Some(Marker::Circle))
                .filter(|s| !s.points.is_empty())
                .map(|s| s.dodge)
                .collect();
            assert!(dodges.contains(&-0.5) && dodges.contains(&0.5), "{name}: {dodges:?}");
            // Every stored point of this alpha is drawn: 3 sizes per engine.
            let drawn: usize = panel
                .series
                .iter()
                .filter(|s| matches!(s.marker, Some(Marker::Square | Marker::Circle)))
                .map(|s| s.points.len())
                .sum();
            assert_eq!(drawn, 6, "{name} alpha {alpha}");
        }
        // The SVG names each panel once, and the typography is real.
        let svg = String::from_utf8(encode(fig, Format::Svg, Size::Double).unwrap()).unwrap();
        for label in &labels {
            assert_eq!(svg.matches(label.as_str()).count(), 1, "{name}: {label}");
        }
        assert!(svg.contains("ν̃"), "{name}: no ν̃ in the SVG");
        assert!(!svg.contains("Fig. "), "{name}: a figure number in the drawing");
        let title = plain(&fig.title);
        assert!(!title.starts_with("Fig"), "{title}");
    }
}

/// The PDF is one page of the column width (243 pt) with the text embedded;
/// the PNG is 300 dpi.
#[test]
fn every_format_encodes() {
    let all = paper_figures(&tables(), &Choice::default()).unwrap();
    let fig = figure(&all, "fig6");
    let pdf = encode(fig, Format::Pdf, Size::Single).unwrap();
    assert!(pdf.starts_with(b"%PDF-"), "not a PDF");
    let text = String::from_utf8_lossy(&pdf);
    assert!(text.contains("/Type /Pages") && text.contains("/Count 1"), "not one page");
    assert!(text.contains("/MediaBox [0 0 243"), "not 243 pt wide");
    assert!(text.contains("/FontFile2") || text.contains("/FontFile3"), "no embedded font");
    let png = encode(fig, Format::Png, Size::Single).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"));
    let width = u32::from_be_bytes([png[16], png[17], png[18], png[19]]);
    assert_eq!(width, (243.0f64 / 72.0 * 300.0).ceil() as u32);
    let double = encode(fig, Format::Png, Size::Double).unwrap();
    let width = u32::from_be_bytes([double[16], double[17], double[18], double[19]]);
    assert_eq!(width, (504.0f64 / 72.0 * 300.0).ceil() as u32);
}
