//! Plots as SVG text, built by hand: axes with round-number ticks, points
//! with error bars, lines, a legend. Presentation attributes only (no
//! `style`), so the page's Content-Security-Policy needs no inline styles;
//! every label goes through [`crate::escape::html`].

use std::fmt::Write;

use crate::escape::html;

const WIDTH: f64 = 560.0;
const HEIGHT: f64 = 340.0;
const LEFT: f64 = 72.0;
const RIGHT: f64 = 16.0;
const TOP: f64 = 30.0;
const BOTTOM: f64 = 48.0;

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// Markers with vertical error bars.
    Points,
    /// A solid line through the points in order.
    Line,
    /// A dashed line.
    Dashed,
}

/// One series: (x, y, error of y) triples; a non-finite error draws no bar,
/// a non-finite x or y is left out; an empty name keeps it out of the legend.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// An SVG colour.
    pub color: &'static str,
    /// Markers or a line.
    pub style: Style,
    /// The data.
    pub points: Vec<(f64, f64, f64)>,
}

/// A whole plot.
#[derive(Debug, Clone)]
pub struct Plot {
    /// The element id is `plot-{id}`.
    pub id: &'static str,
    /// Title above the frame.
    pub title: String,
    /// Axis labels.
    pub x_label: String,
    /// Axis labels.
    pub y_label: String,
    /// What is drawn, in order.
    pub series: Vec<Series>,
    /// The legend below the frame (many or long entries) instead of inside
    /// its top right corner.
    pub legend_below: bool,
}

/// Height of one legend line.
const LEGEND_LINE: f64 = 16.0;

fn finite(p: &(f64, f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

/// Round steps (1, 2 or 5 times a power of ten) giving about five ticks.
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let raw = (hi - lo) / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

fn tick_label(v: f64, step: f64) -> String {
    if v != 0.0 && (v.abs() >= 1e5 || v.abs() < 1e-3) {
        return format!("{v:.1e}");
    }
    let decimals = (-step.log10().floor()).clamp(0.0, 6.0) as usize;
    format!("{v:.decimals$}")
}

/// The range a set of values spans, padded by 5 % (a single value gets a
/// span of its own size, or 1).
fn range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return None;
    }
    let span = if hi > lo {
        hi - lo
    } else if lo != 0.0 {
        lo.abs()
    } else {
        1.0
    };
    Some((lo - 0.05 * span, hi + 0.05 * span))
}

/// The plot as an `<svg>` element; `data-points` counts the markers drawn.
pub fn render(plot: &Plot) -> String {
    let all = || plot.series.iter().flat_map(|s| s.points.iter().filter(|p| finite(p)));
    let markers: usize = plot
        .series
        .iter()
        .filter(|s| s.style == Style::Points)
        .map(|s| s.points.iter().filter(|p| finite(p)).count())
        .sum();
    let mut out = String::new();
    let named = plot.series.iter().filter(|s| !s.name.is_empty()).count();
    let height = if plot.legend_below { HEIGHT + 4.0 + LEGEND_LINE * named as f64 } else { HEIGHT };
    let _ = write!(
        out,
        r##"<svg xmlns="http://www.w3.org/2000/svg" class="plot" id="plot-{}" data-points="{markers}" viewBox="0 0 {WIDTH} {height}" width="{WIDTH}" height="{height}" role="img" aria-label="{}">"##,
        plot.id,
        html(&plot.title)
    );
    let _ = write!(
        out,
        r##"<rect x="0" y="0" width="{WIDTH}" height="{height}" fill="#ffffff"/><text x="{}" y="18" text-anchor="middle" font-size="14" font-weight="bold">{}</text>"##,
        WIDTH / 2.0,
        html(&plot.title)
    );
    let (x0, x1, y0, y1) = (LEFT, WIDTH - RIGHT, HEIGHT - BOTTOM, TOP);
    let _ = write!(
        out,
        r##"<rect x="{x0}" y="{y1}" width="{}" height="{}" fill="none" stroke="#444444"/>"##,
        x1 - x0,
        y0 - y1
    );
    let xr = range(all().map(|p| p.0));
    let yr = range(all().flat_map(|p| {
        let e = if p.2.is_finite() { p.2.abs() } else { 0.0 };
        [p.1 - e, p.1 + e]
    }));
    let _ = write!(
        out,
        r##"<text x="{}" y="{}" text-anchor="middle" font-size="13">{}</text><text x="16" y="{}" text-anchor="middle" font-size="13" transform="rotate(-90 16 {})">{}</text>"##,
        (x0 + x1) / 2.0,
        HEIGHT - 10.0,
        html(&plot.x_label),
        (y0 + y1) / 2.0,
        (y0 + y1) / 2.0,
        html(&plot.y_label)
    );
    let (Some((xa, xb)), Some((ya, yb))) = (xr, yr) else {
        let _ = write!(
            out,
            r##"<text class="empty" x="{}" y="{}" text-anchor="middle" font-size="13" fill="#777777">no data yet</text></svg>"##,
            (x0 + x1) / 2.0,
            (y0 + y1) / 2.0
        );
        return out;
    };
    let sx = |x: f64| x0 + (x - xa) / (xb - xa) * (x1 - x0);
    let sy = |y: f64| y0 - (y - ya) / (yb - ya) * (y0 - y1);
    for (axis, lo, hi) in [(0, xa, xb), (1, ya, yb)] {
        let t = ticks(lo, hi);
        let step = if t.len() >= 2 { t[1] - t[0] } else { hi - lo };
        for v in t {
            let label = html(&tick_label(v, step));
            if axis == 0 {
                let x = sx(v);
                let _ = write!(
                    out,
                    r##"<line x1="{x:.1}" y1="{y0}" x2="{x:.1}" y2="{}" stroke="#444444"/><text x="{x:.1}" y="{}" text-anchor="middle" font-size="11">{label}</text>"##,
                    y0 + 5.0,
                    y0 + 18.0
                );
            } else {
                let y = sy(v);
                let _ = write!(
                    out,
                    r##"<line x1="{}" y1="{y:.1}" x2="{x0}" y2="{y:.1}" stroke="#444444"/><line x1="{x0}" y1="{y:.1}" x2="{x1}" y2="{y:.1}" stroke="#eeeeee"/><text x="{}" y="{:.1}" text-anchor="end" font-size="11">{label}</text>"##,
                    x0 - 5.0,
                    x0 - 8.0,
                    y + 4.0
                );
            }
        }
    }
    for s in &plot.series {
        let pts: Vec<&(f64, f64, f64)> = s.points.iter().filter(|p| finite(p)).collect();
        match s.style {
            Style::Points => {
                out.push_str(r#"<g class="series points">"#);
                for p in pts {
                    let (x, y) = (sx(p.0), sy(p.1));
                    if p.2.is_finite() && p.2 > 0.0 {
                        let _ = write!(
                            out,
                            r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="{}"/>"##,
                            sy(p.1 - p.2),
                            sy(p.1 + p.2),
                            s.color
                        );
                    }
                    let _ = write!(out, r##"<circle cx="{x:.1}" cy="{y:.1}" r="3.5" fill="{}"/>"##, s.color);
                }
                out.push_str("</g>");
            }
            Style::Line | Style::Dashed => {
                let coords: Vec<String> = pts.iter().map(|p| format!("{:.1},{:.1}", sx(p.0), sy(p.1))).collect();
                let dash = if s.style == Style::Dashed { r#" stroke-dasharray="6 4""# } else { "" };
                let _ = write!(
                    out,
                    r##"<polyline class="series line" points="{}" fill="none" stroke="{}" stroke-width="1.8"{dash}/>"##,
                    coords.join(" "),
                    s.color
                );
            }
        }
    }
    // Legend, top right inside the frame or below it; a series without a
    // name has none.
    for (i, s) in plot.series.iter().filter(|s| !s.name.is_empty()).enumerate() {
        let (x, y) = if plot.legend_below {
            (x0, HEIGHT + 12.0 + LEGEND_LINE * i as f64)
        } else {
            (x1 - 190.0, y1 + 14.0 + LEGEND_LINE * i as f64)
        };
        let mark = match s.style {
            Style::Points => format!(r##"<circle cx="{}" cy="{}" r="3.5" fill="{}"/>"##, x + 9.0, y - 4.0, s.color),
            Style::Line | Style::Dashed => format!(
                r##"<line x1="{x}" y1="{}" x2="{}" y2="{}" stroke="{}" stroke-width="1.8"{}/>"##,
                y - 4.0,
                x + 18.0,
                y - 4.0,
                s.color,
                if s.style == Style::Dashed { r#" stroke-dasharray="6 4""# } else { "" }
            ),
        };
        let _ = write!(out, r##"{mark}<text x="{}" y="{y}" font-size="11">{}</text>"##, x + 24.0, html(&s.name));
    }
    out.push_str("</svg>");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plot(series: Vec<Series>) -> Plot {
        Plot {
            id: "t",
            title: "<b>title</b>".into(),
            x_label: "1/N".into(),
            y_label: "nu~".into(),
            series,
            legend_below: false,
        }
    }

    #[test]
    fn ticks_are_round_and_inside_the_range() {
        let t = ticks(0.0, 1.0);
        assert_eq!(t.len(), 6, "{t:?}");
        assert!(t.iter().enumerate().all(|(i, v)| (v - 0.2 * i as f64).abs() < 1e-12), "{t:?}");
        let t = ticks(0.00093, 0.00212);
        assert!(t.len() >= 3 && t.iter().all(|v| (0.00093..=0.00212).contains(v)), "{t:?}");
        assert_eq!(tick_label(0.25, 0.05), "0.25");
        assert_eq!(tick_label(0.0005, 0.0001), "5.0e-4");
    }

    #[test]
    fn points_lines_and_error_bars_are_drawn_and_counted() {
        let svg = render(&plot(vec![
            Series {
                name: "data".into(),
                color: "#1f77b4",
                style: Style::Points,
                points: vec![(1.0, 2.0, 0.1), (2.0, 3.0, f64::NAN), (f64::NAN, 1.0, 0.0)],
            },
            Series {
                name: "fit".into(),
                color: "#d62728",
                style: Style::Dashed,
                points: vec![(0.0, 1.0, 0.0), (2.0, 3.0, 0.0)],
            },
        ]));
        assert!(svg.starts_with("<svg ") && svg.ends_with("</svg>"));
        assert!(svg.contains(r#"id="plot-t" data-points="2""#), "{svg}");
        assert_eq!(svg.matches("<circle").count(), 2 + 1, "two markers and one legend mark");
        assert_eq!(svg.matches("<polyline").count(), 1);
        assert!(svg.contains("stroke-dasharray"));
        assert!(svg.contains("&lt;b&gt;title&lt;/b&gt;") && !svg.contains("<b>"));
        assert!(!svg.contains("NaN") && !svg.contains("inf"), "{svg}");
    }

    /// Below the frame, the legend makes the image taller by a line per
    /// named series and leaves unnamed ones out.
    #[test]
    fn a_legend_below_grows_the_image() {
        let line = |name: &str| Series {
            name: name.into(),
            color: "#000",
            style: Style::Line,
            points: vec![(0.0, 1.0, 0.0), (1.0, 2.0, 0.0)],
        };
        let mut p = plot(vec![line("a"), line(""), line("b")]);
        p.legend_below = true;
        let svg = render(&p);
        let h = HEIGHT + 4.0 + 2.0 * LEGEND_LINE;
        assert!(svg.contains(&format!(r#"height="{h}""#)), "{svg}");
        for (k, name) in ["a", "b"].into_iter().enumerate() {
            let y = HEIGHT + 12.0 + LEGEND_LINE * k as f64;
            assert!(svg.contains(&format!(r#"y="{y}" font-size="11">{name}</text>"#)), "{name}: {svg}");
        }
    }

    #[test]
    fn an_empty_plot_says_so() {
        let svg = render(&plot(vec![Series { name: "x".into(), color: "#000", style: Style::Points, points: vec![] }]));
        assert!(svg.contains("no data yet") && svg.contains(r#"data-points="0""#));
    }
}
