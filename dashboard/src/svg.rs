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
/// Marker radius and the half-width of an error bar's caps (wider than
/// the marker, so a cap shows even where the bar is shorter than it).
const MARKER_R: f64 = 3.2;
const CAP_HALF: f64 = 5.0;
const _: () = assert!(CAP_HALF > MARKER_R, "caps must show beside the marker");
/// Font sizes (px).
const TITLE_PX: f64 = 14.0;
const SUBTITLE_PX: f64 = 11.5;
const LABEL_PX: f64 = 13.0;
const TICK_PX: f64 = 11.0;
/// The plots' fonts: the page's own stack, named here too so a plot opened
/// alone (`/sweeps/{id}/plots/...`) reads the same.
const FONT_STACK: &str = "'DejaVu Sans', 'Noto Sans', 'Segoe UI', 'Helvetica Neue', Arial, sans-serif";
/// The footnote of a plot with an error bar shorter than its marker.
pub const HIDDEN_BAR_NOTE: &str = "open marker: error smaller than the marker (bar drawn inside)";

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

/// `k` in superscript digits (`-4` -> `⁻⁴`).
fn superscript(k: i32) -> String {
    const DIGITS: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    k.to_string().chars().map(|c| if c == '-' { '⁻' } else { DIGITS[c.to_digit(10).unwrap_or(0) as usize] }).collect()
}

/// A tick label as a reader writes it: a real minus sign, and very large
/// or small values as `5×10⁻⁴`.
fn tick_label(v: f64, step: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    if v.abs() >= 1e5 || v.abs() < 1e-3 {
        let k = v.abs().log10().floor() as i32;
        let m = v / 10f64.powi(k);
        let mantissa = format!("{m:.1}");
        let mantissa = mantissa.trim_end_matches(".0");
        let text =
            if mantissa == "1" { format!("10{}", superscript(k)) } else { format!("{mantissa}×10{}", superscript(k)) };
        return text.replace('-', "−");
    }
    let decimals = (-step.log10().floor()).clamp(0.0, 6.0) as usize;
    format!("{v:.decimals$}").replace('-', "−")
}

/// Text with `_{...}` subscripts, escaped, as SVG text content: each
/// subscript a smaller, lowered `<tspan>`.
pub fn rich(text: &str, px: f64) -> String {
    let mut out = String::new();
    let mut rest = text;
    let drop = (px * 0.3).round();
    let small = (px * 0.75).round();
    while let Some(i) = rest.find("_{") {
        let Some(j) = rest[i..].find('}').map(|j| i + j) else { break };
        out.push_str(&html(&rest[..i]));
        let _ = write!(
            out,
            r#"<tspan dy="{drop}" font-size="{small}">{}</tspan><tspan dy="-{drop}">"#,
            html(&rest[i + 2..j])
        );
        rest = &rest[j + 1..];
        // The raised tspan holds the rest up to the next subscript.
        let next = rest.find("_{").unwrap_or(rest.len());
        out.push_str(&html(&rest[..next]));
        out.push_str("</tspan>");
        rest = &rest[next..];
    }
    out.push_str(&html(rest));
    out
}

/// The width of `text` in px at `px`, as DejaVu Sans sets it (average
/// advances: a little wide for most text, so a fit by it fits); combining
/// marks take none, subscripts three quarters.
pub fn text_width(text: &str, px: f64, bold: bool) -> f64 {
    let em = if bold { 0.69 } else { 0.62 };
    let mut width = 0.0;
    let mut rest = text;
    while !rest.is_empty() {
        let (run, scale, next) = match rest.find("_{") {
            Some(0) => {
                let j = rest.find('}').unwrap_or(rest.len() - 1);
                (&rest[2..j], 0.75, &rest[(j + 1).min(rest.len())..])
            }
            Some(i) => (&rest[..i], 1.0, &rest[i..]),
            None => (rest, 1.0, ""),
        };
        width += run
            .chars()
            .map(|c| match c {
                '\u{300}'..='\u{36f}' => 0.0,
                'i' | 'l' | 'j' | '.' | ',' | ':' | ';' | '\'' | '|' | '!' | ' ' => 0.45,
                'm' | 'w' | 'M' | 'W' => 1.45,
                _ => 1.0,
            })
            .sum::<f64>()
            * em
            * px
            * scale;
        rest = next;
    }
    width
}

/// The font size (at most `px`, at least 9) at which `text` fits `room`.
fn fitting_size(text: &str, px: f64, bold: bool, room: f64) -> f64 {
    let w = text_width(text, px, bold);
    if w <= room { px } else { (px * room / w).floor().max(9.0) }
}

/// `text` cut with an ellipsis to fit `room` at `px` (a name too long
/// even at the smallest size).
fn clipped(text: &str, px: f64, bold: bool, room: f64) -> String {
    if text_width(text, px, bold) <= room {
        return text.to_string();
    }
    let mut chars: Vec<char> = text.chars().collect();
    while !chars.is_empty() && text_width(&format!("{}…", chars.iter().collect::<String>()), px, bold) > room {
        chars.pop();
    }
    format!("{}…", chars.iter().collect::<String>())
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

/// A title and, when it does not fit on one line, the part after its
/// first ": " as a smaller second line; each line shrunk (then cut) to fit.
fn title_lines(title: &str) -> Vec<(String, f64, bool)> {
    let room = WIDTH - 16.0;
    let fit = |t: &str, px: f64, bold: bool| {
        let size = fitting_size(t, px, bold, room);
        (clipped(t, size, bold, room), size, bold)
    };
    if text_width(title, TITLE_PX, true) <= room {
        return vec![(title.to_string(), TITLE_PX, true)];
    }
    match title.split_once(": ") {
        Some((head, tail)) => vec![fit(head, TITLE_PX, true), fit(tail, SUBTITLE_PX, false)],
        None => vec![fit(title, TITLE_PX, true)],
    }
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
    let titles = title_lines(&plot.title);
    let top = TOP + if titles.len() > 1 { 14.0 } else { 0.0 };
    let xr = range(all().map(|p| p.0));
    let yr = range(all().flat_map(|p| {
        let e = if p.2.is_finite() { p.2.abs() } else { 0.0 };
        [p.1 - e, p.1 + e]
    }));
    let (x0, x1, y0, y1) = (LEFT, WIDTH - RIGHT, HEIGHT - BOTTOM + (top - TOP), top);
    let frame_h = HEIGHT + (top - TOP);
    // A bar shorter than the marker: the marker is drawn open and the
    // plot says so below its legend.
    let hidden = |p: &(f64, f64, f64), sy: &dyn Fn(f64) -> f64| {
        p.2.is_finite() && p.2 > 0.0 && (sy(p.1 - p.2) - sy(p.1)).abs() < MARKER_R + 0.5
    };
    let sx_sy = match (xr, yr) {
        (Some((xa, xb)), Some((ya, yb))) => Some((xa, xb, ya, yb)),
        _ => None,
    };
    let sy_of = |y: f64| match sx_sy {
        Some((_, _, ya, yb)) => y0 - (y - ya) / (yb - ya) * (y0 - y1),
        None => y,
    };
    let any_hidden = sx_sy.is_some()
        && plot
            .series
            .iter()
            .filter(|s| s.style == Style::Points)
            .flat_map(|s| &s.points)
            .any(|p| finite(p) && hidden(p, &sy_of));
    let named = plot.series.iter().filter(|s| !s.name.is_empty()).count();
    let mut height = frame_h;
    if plot.legend_below {
        height += 4.0 + LEGEND_LINE * named as f64;
    }
    if any_hidden {
        height += LEGEND_LINE;
    }
    let mut out = String::new();
    let _ = write!(
        out,
        r##"<svg xmlns="http://www.w3.org/2000/svg" class="plot" id="plot-{}" data-points="{markers}" viewBox="0 0 {WIDTH} {height}" width="{WIDTH}" height="{height}" role="img" aria-label="{}" font-family="{FONT_STACK}">"##,
        plot.id,
        html(&plot.title)
    );
    let _ = write!(out, r##"<rect x="0" y="0" width="{WIDTH}" height="{height}" fill="#ffffff"/>"##);
    for (k, (line, px, bold)) in titles.iter().enumerate() {
        let weight = if *bold { r#" font-weight="bold""# } else { "" };
        let _ = write!(
            out,
            r##"<text class="title" x="{}" y="{}" text-anchor="middle" font-size="{px}"{weight}>{}</text>"##,
            WIDTH / 2.0,
            18.0 + 15.0 * k as f64,
            rich(line, *px)
        );
    }
    let _ = write!(
        out,
        r##"<rect x="{x0}" y="{y1}" width="{}" height="{}" fill="none" stroke="#444444"/>"##,
        x1 - x0,
        y0 - y1
    );
    let x_px = fitting_size(&plot.x_label, LABEL_PX, false, x1 - x0);
    let y_px = fitting_size(&plot.y_label, LABEL_PX, false, y0 - y1);
    let _ = write!(
        out,
        r##"<text x="{}" y="{}" text-anchor="middle" font-size="{x_px}">{}</text><text x="16" y="{}" text-anchor="middle" font-size="{y_px}" transform="rotate(-90 16 {})">{}</text>"##,
        (x0 + x1) / 2.0,
        frame_h - 10.0,
        rich(&plot.x_label, x_px),
        (y0 + y1) / 2.0,
        (y0 + y1) / 2.0,
        rich(&plot.y_label, y_px)
    );
    let Some((xa, xb, ya, yb)) = sx_sy else {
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
                    r##"<line x1="{x:.1}" y1="{y0}" x2="{x:.1}" y2="{}" stroke="#444444"/><text x="{x:.1}" y="{}" text-anchor="middle" font-size="{TICK_PX}">{label}</text>"##,
                    y0 + 5.0,
                    y0 + 18.0
                );
            } else {
                let y = sy(v);
                let _ = write!(
                    out,
                    r##"<line x1="{}" y1="{y:.1}" x2="{x0}" y2="{y:.1}" stroke="#444444"/><line x1="{x0}" y1="{y:.1}" x2="{x1}" y2="{y:.1}" stroke="#eeeeee"/><text x="{}" y="{:.1}" text-anchor="end" font-size="{TICK_PX}">{label}</text>"##,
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
                // The series' name and each marker's value and error ride
                // along as data attributes (what the Chromium test compares
                // with the page's tables).
                let _ = write!(out, r#"<g class="series points" data-series="{}">"#, html(&s.name));
                for p in pts {
                    let (x, y) = (sx(p.0), sy(p.1));
                    let open = hidden(p, &sy);
                    let fill = if open { "#ffffff" } else { s.color };
                    let _ = write!(
                        out,
                        r##"<circle cx="{x:.1}" cy="{y:.1}" r="{MARKER_R}" fill="{fill}" stroke="{}" stroke-width="1.2" data-value="{}"{}/>"##,
                        s.color,
                        p.1,
                        if p.2.is_finite() { format!(r#" data-err="{}""#, p.2) } else { String::new() }
                    );
                    // Bar and caps on top of the marker, so that both show.
                    if p.2.is_finite() && p.2 > 0.0 {
                        let (lo, hi) = (sy(p.1 - p.2), sy(p.1 + p.2));
                        let _ = write!(
                            out,
                            r##"<path class="bar" d="M{x:.1} {lo:.1}V{hi:.1}M{:.1} {lo:.1}H{:.1}M{:.1} {hi:.1}H{:.1}" stroke="{}" stroke-width="1.2" fill="none"/>"##,
                            x - CAP_HALF,
                            x + CAP_HALF,
                            x - CAP_HALF,
                            x + CAP_HALF,
                            s.color
                        );
                    }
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
    // Legend, top right inside the frame on a white ground, or below it; a
    // series without a name has none.
    let legend: Vec<&Series> = plot.series.iter().filter(|s| !s.name.is_empty()).collect();
    let legend_w = legend.iter().map(|s| 24.0 + text_width(&s.name, TICK_PX, false)).fold(0.0, f64::max) + 8.0;
    let legend_x = (x1 - legend_w - 4.0).max(x0 + 4.0);
    if !plot.legend_below && !legend.is_empty() {
        let _ = write!(
            out,
            r##"<rect class="legend" x="{legend_x:.1}" y="{}" width="{legend_w:.1}" height="{}" fill="#ffffff" fill-opacity="0.85" stroke="#dddddd"/>"##,
            y1 + 3.0,
            LEGEND_LINE * legend.len() as f64 + 4.0
        );
    }
    for (i, s) in legend.iter().enumerate() {
        let (x, y) = if plot.legend_below {
            (x0, frame_h + 12.0 + LEGEND_LINE * i as f64)
        } else {
            (legend_x + 4.0, y1 + 18.0 + LEGEND_LINE * i as f64)
        };
        let mark = match s.style {
            Style::Points => {
                format!(r##"<circle cx="{}" cy="{}" r="{MARKER_R}" fill="{}"/>"##, x + 9.0, y - 4.0, s.color)
            }
            Style::Line | Style::Dashed => format!(
                r##"<line x1="{x}" y1="{}" x2="{}" y2="{}" stroke="{}" stroke-width="1.8"{}/>"##,
                y - 4.0,
                x + 18.0,
                y - 4.0,
                s.color,
                if s.style == Style::Dashed { r#" stroke-dasharray="6 4""# } else { "" }
            ),
        };
        let _ = write!(
            out,
            r##"{mark}<text x="{}" y="{y}" font-size="{TICK_PX}">{}</text>"##,
            x + 24.0,
            rich(&s.name, TICK_PX)
        );
    }
    if any_hidden {
        let _ = write!(
            out,
            r##"<text class="note" x="{x0}" y="{}" font-size="{TICK_PX}" fill="#555555">{}</text>"##,
            height - 5.0,
            html(HIDDEN_BAR_NOTE)
        );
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
        assert_eq!(tick_label(0.0005, 0.0001), "5×10⁻⁴");
        assert_eq!(tick_label(0.0001, 0.0001), "10⁻⁴");
        assert_eq!(tick_label(-0.5, 0.1), "−0.5", "a real minus sign");
    }

    /// `_{...}` is a lowered, smaller tspan and back; the text stays escaped.
    #[test]
    fn subscripts_are_tspans_and_text_is_escaped() {
        assert_eq!(
            rich("C_{⊥}(τ) <x>", 14.0),
            r#"C<tspan dy="4" font-size="11">⊥</tspan><tspan dy="-4">(τ) &lt;x&gt;</tspan>"#
        );
        assert_eq!(rich("T_{g} / T_{0}", 10.0).matches("<tspan").count(), 4);
        assert_eq!(rich("fictive_per_cell=25", 10.0), "fictive_per_cell=25");
    }

    /// A title too wide for the plot is split at its ": " into a second,
    /// smaller line, each within the width.
    #[test]
    fn long_titles_fit_the_plot() {
        let long = "ν̃ and ν̃′ against 1/N: engine=dsmc alpha=0.8 f=10 fictive_per_cell=25 dt=0.02 collisions=paper";
        let lines = title_lines(long);
        assert_eq!(lines.len(), 2, "{lines:?}");
        for (text, px, bold) in &lines {
            assert!(text_width(text, *px, *bold) <= WIDTH - 16.0, "{text:?} at {px}");
        }
        assert_eq!(title_lines("c_{∞} against α").len(), 1);
        let mut p = plot(vec![]);
        p.title = long.into();
        assert_eq!(render(&p).matches(r#"class="title""#).count(), 2);
    }

    /// Every error bar has caps wider than the marker; a bar shorter than
    /// the marker leaves it open and the plot says so.
    #[test]
    fn error_bars_have_caps_and_small_ones_are_flagged() {
        let points = |err: f64| Series {
            name: "data".into(),
            color: "#1f77b4",
            style: Style::Points,
            points: vec![(1.0, 1.0, err), (2.0, 2.0, 0.3)],
        };
        let svg = render(&plot(vec![points(0.2)]));
        assert_eq!(svg.matches(r#"class="bar""#).count(), 2);
        assert!(!svg.contains(HIDDEN_BAR_NOTE), "{svg}");
        // An error of 1e-4 on a span of about 1.3: well under a pixel.
        let svg = render(&plot(vec![points(1e-4)]));
        assert!(svg.contains(HIDDEN_BAR_NOTE), "{svg}");
        assert!(svg.contains(r##"fill="#ffffff" stroke="#1f77b4""##), "an open marker: {svg}");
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
