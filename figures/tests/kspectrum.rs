//! The k-spectrum figure from a synthetic `shells` table: MD at two alphas,
//! three N, shells 1, 2, 4, 5, 8 (k~^2 = 4 pi^2 shell / (N n sigma^2)),
//! analysed by the weighted route, whose columns differ from the paper's
//! plain `c` and `nu_tilde`. The figure draws every (N, shell) point of the
//! route, puts at k~^2 = 0 exactly the value and total error that
//! `analysis::klimit` gives for the same points, marks k~_c^2 and names the
//! route; every format encodes at both sizes; a shell-1 table skips it.

use std::f64::consts::PI;
use std::sync::Arc;

use arrow::array::{ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray};
use granflux_analysis::klimit::{KPoint, k_limit};
use granflux_analysis::theory::{Sonine, k_tilde, n_critical, nu_tilde};
use granflux_figures::{Choice, Figure, Format, Line, Marker, Size, Tables, encode, paper_figures, plain};

const ALPHAS: [f64; 2] = [0.8, 1.0];
const SIZES: [i64; 3] = [1000, 2000, 3000];
const SHELLS: [i64; 5] = [1, 2, 4, 5, 8];
const DENSITY: f64 = 0.01;
const K2_MAX: f64 = 12.0;

/// One row: (alpha, N, shell, k~^2, c_w, its error, nu~_w, its error).
type Row = (f64, i64, i64, f64, f64, f64, f64, f64);

/// c_w = c0 + 0.02 k~^2 and nu~_w = nu0 - 0.002 k~^2, each off the line
/// by a fixed pattern of about one error, so that the fits are not exact.
fn rows(shells: &[i64]) -> Vec<Row> {
    let mut out = Vec::new();
    let mut i = 0.0f64;
    for &alpha in &ALPHAS {
        for &n in &SIZES {
            for &s in shells {
                i += 1.0;
                let k2 = 4.0 * PI * PI * s as f64 / (n as f64 * DENSITY);
                let wobble = (17.0 * i).sin();
                let (c_err, nu_err) = (0.01 + 0.002 * k2, 0.002);
                let c = 1.0 + 0.5 * (1.0 - alpha) + 0.02 * k2 + c_err * wobble;
                let nu = 0.2 + 0.05 * (1.0 - alpha) - 0.002 * k2 + nu_err * (3.0 * i).cos();
                out.push((alpha, n, s, k2, c, c_err, nu, nu_err));
            }
        }
    }
    out
}

fn tables(rows: &[Row]) -> Tables {
    let f = |g: &dyn Fn(&Row) -> f64| Arc::new(Float64Array::from(rows.iter().map(g).collect::<Vec<_>>())) as ArrayRef;
    let i = |g: &dyn Fn(&Row) -> i64| Arc::new(Int64Array::from(rows.iter().map(g).collect::<Vec<_>>())) as ArrayRef;
    let s =
        |g: &dyn Fn(&Row) -> String| Arc::new(StringArray::from(rows.iter().map(g).collect::<Vec<_>>())) as ArrayRef;
    let batch = RecordBatch::try_from_iter([
        ("point_id", i(&|r| (r.0 * 10.0) as i64 * 10_000 + r.1)),
        ("group_key", s(&|r| format!("engine=md alpha={}", r.0))),
        ("engine", s(&|_| "md".into())),
        ("alpha", f(&|r| r.0)),
        ("n", i(&|r| r.1)),
        ("density", f(&|_| DENSITY)),
        ("shell", i(&|r| r.2)),
        ("k_tilde", f(&|r| r.3.sqrt())),
        ("k_tilde_sq", f(&|r| r.3)),
        ("n_equivalent", f(&|r| r.1 as f64 / r.2 as f64)),
        ("estimator", s(&|_| "weighted".into())),
        // The plain columns: the route in `estimator`, the one to draw.
        ("c", f(&|r| r.4)),
        ("c_err", f(&|r| r.5)),
        ("nu_tilde", f(&|r| r.6)),
        ("nu_tilde_err", f(&|r| r.7)),
        // The paper's route, which the figure must not draw.
        ("c_paper", f(&|r| r.4 + 0.3)),
        ("c_paper_err", f(&|r| r.5)),
        ("nu_tilde_paper", f(&|r| r.6 + 0.05)),
        ("nu_tilde_paper_err", f(&|r| r.7)),
        (
            "near_critical",
            Arc::new(BooleanArray::from(rows.iter().map(|r| r.0 < 1.0 && r.1 == 3000).collect::<Vec<_>>())),
        ),
    ])
    .unwrap();
    let mut t = Tables::new();
    t.add("shells", batch).unwrap();
    t
}

fn k_spectrum(t: &Tables) -> Result<Figure, String> {
    let all = paper_figures(t, &Choice { k2_max: Some(K2_MAX), ..Choice::default() }).unwrap();
    all.into_iter().find(|(name, _)| *name == "k_spectrum").expect("a k_spectrum entry").1
}

#[test]
fn the_k_spectrum_plots_every_point_and_klimits_value_at_zero() {
    let data = rows(&SHELLS);
    let fig = k_spectrum(&tables(&data)).expect("drawn");
    assert_eq!(fig.panels.len(), 2, "c and nu~");
    assert!(plain(&fig.title).contains("weighted"), "{}", fig.title);
    assert!(fig.notes.iter().any(|n| n.contains("route: weighted")), "{:?}", fig.notes);
    for (panel, quantity) in fig.panels.iter().zip(["c", "nu"]) {
        assert!(panel.x_range.0 < 0.0, "k~^2 = 0 is inside the axis");
        // Every (N, shell) point once, at its k~^2, with the route's value.
        let drawn: Vec<_> = panel
            .series
            .iter()
            .filter(|s| s.marker.is_some_and(|m| m != Marker::Star))
            .flat_map(|s| s.points.iter().copied())
            .collect();
        assert_eq!(drawn.len(), data.len(), "{quantity}");
        for r in &data {
            let (y, err) = if quantity == "c" { (r.4, r.5) } else { (r.6, r.7) };
            assert!(drawn.iter().any(|p| p.x == r.3 && p.y == y && p.err == err), "{quantity}: {r:?} not drawn");
        }
        // One star per alpha at k~^2 = 0: klimit's value and total error.
        let stars: Vec<_> =
            panel.series.iter().filter(|s| s.marker == Some(Marker::Star) && !s.points.is_empty()).collect();
        assert_eq!(stars.len(), ALPHAS.len(), "{quantity}");
        for (star, &alpha) in stars.iter().zip(&ALPHAS) {
            let points: Vec<KPoint> = data
                .iter()
                .filter(|r| r.0 == alpha)
                .map(|r| if quantity == "c" { (r.3, r.4, r.5) } else { (r.3, r.6, r.7) })
                .map(|(k2, value, err)| KPoint { k2, value, err, box_ratio: 0.0 })
                .collect();
            let limit = k_limit(&points, K2_MAX).unwrap();
            let p = star.points[0];
            assert_eq!((p.x, p.y, p.err), (0.0, limit.value, limit.total_err), "{quantity} alpha {alpha}");
            assert!(limit.total_err >= limit.stat_err && limit.total_err > 0.0);
            // The chosen form's curve starts at the star.
            let curve = panel
                .series
                .iter()
                .find(|s| s.line == Line::Solid && s.color == star.color && s.points.len() > 10)
                .unwrap_or_else(|| panic!("{quantity} alpha {alpha}: no fit curve"));
            assert_eq!(curve.points[0].y, limit.value);
            assert!(curve.points.last().unwrap().x <= K2_MAX);
        }
        // A vertical dashed marker at k~_c^2 of alpha = 0.8 (none at 1: N_c is infinite).
        let nu = nu_tilde(0.8, Sonine::Standard);
        let k_c = k_tilde(n_critical(0.8, DENSITY, nu), DENSITY);
        let upright: Vec<f64> = panel
            .series
            .iter()
            .filter(|s| s.line == Line::Dashed && s.points.len() == 2 && s.points[0].x == s.points[1].x)
            .map(|s| s.points[0].x)
            .collect();
        assert_eq!(upright.len(), 1, "{quantity}: {upright:?}");
        assert!((upright[0] - k_c * k_c).abs() < 1e-9, "{quantity}: {upright:?} vs {}", k_c * k_c);
    }
    let legend: Vec<String> = fig.legend().iter().filter_map(|s| s.label.as_deref().map(plain)).collect();
    for want in ["MD, α = 0.8", "MD, α = 1", "N = 1000", "N = 3000", "Sonine", "coloured-noise", "shear instability"]
    {
        assert!(legend.iter().any(|l| l.contains(want)), "no {want:?} in the legend {legend:?}");
    }
    // Every format at both sizes, written where a reader can look at them.
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("k_spectrum");
    std::fs::create_dir_all(&dir).unwrap();
    for size in [Size::Single, Size::Double] {
        for format in [Format::Png, Format::Svg, Format::Pdf] {
            let bytes = encode(&fig, format, size).unwrap();
            let magic: &[u8] = match format {
                Format::Png => b"\x89PNG\r\n\x1a\n",
                Format::Svg => b"<svg",
                Format::Pdf => b"%PDF-",
            };
            let head = String::from_utf8_lossy(&bytes[..bytes.len().min(400)]).into_owned();
            assert!(bytes.starts_with(magic) || head.contains("<svg"), "{format:?} {size:?}");
            assert!(bytes.len() > 20_000, "{format:?} {size:?}: only {} bytes", bytes.len());
            std::fs::write(dir.join(format!("k_spectrum_{size:?}.{}", format.ext())), &bytes).unwrap();
        }
        let svg = String::from_utf8(encode(&fig, Format::Svg, size).unwrap()).unwrap();
        // Each panel carries its own y title (they differ).
        for title in ["c (dimensionless)", "ν̃ (dimensionless)", "weighted"] {
            assert!(svg.contains(title), "{size:?}: no {title:?}");
        }
    }
}

/// Without shells above 1 the figure is skipped with the reason, and the
/// paper's figures are unaffected (nothing fails).
#[test]
fn a_shell_one_table_skips_the_k_spectrum() {
    let why = k_spectrum(&tables(&rows(&[1]))).expect_err("skipped");
    assert!(why.contains("shell"), "{why}");
    let why = k_spectrum(&Tables::new()).expect_err("skipped");
    assert!(why.contains("shell"), "{why}");
}
