//! Draws a [`Figure`] as SVG text, at a physical size: one drawing that the
//! PNG and the PDF are converted from (`output`), so the three agree.
//!
//! Coordinates are in quarter points (`UNITS_PER_PT`): plotters' backends
//! take integer coordinates, and a quarter point is below what print
//! resolves. Layout, ticks, tick labels, axis titles, legends and
//! subscripts are done here rather than by plotters' chart builder, which
//! labels log axes twice and has no subscripts; plotters writes the SVG
//! elements.

use std::sync::OnceLock;

use ab_glyph::{Font, FontRef};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::FiguresError;
use crate::plot::{Errors, Figure, INK, Line, Marker, Panel, Pt, Rgb, SHADE, Series, Shade};

/// Drawing units per typographic point.
pub(crate) const UNITS_PER_PT: f64 = 4.0;

/// DejaVu Sans, embedded so every machine draws the same glyphs.
pub(crate) static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
/// The family the SVG names; the PNG and PDF converters map it to [`FONT`].
pub(crate) const FONT_FAMILY: &str = "DejaVu Sans";

/// Sizes in points.
const TICK_PT: f64 = 7.0;
const AXIS_PT: f64 = 8.0;
const LEGEND_PT: f64 = 6.8;
/// The legend's text at one column: smaller, so that it takes less of a
/// small figure (journals ask for at least 6 pt).
const LEGEND_PT_SINGLE: f64 = 6.2;
/// Most legend columns below the panels.
const MAX_LEGEND_COLUMNS_SINGLE: usize = 3;
const MAX_LEGEND_COLUMNS_DOUBLE: usize = 4;
const TITLE_PT: f64 = 8.5;
const PANEL_LABEL_PT: f64 = 7.5;
const TICK_LEN_PT: f64 = 3.0;
const MARKER_R_PT: f64 = 2.1;
const MAX_COLUMNS_SINGLE: usize = 2;
const MAX_COLUMNS_DOUBLE: usize = 3;

/// The page width of a figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Size {
    /// One column of a two-column journal page (3.375 in, 243 pt).
    Single,
    /// The full text width (7 in, 504 pt).
    Double,
}

impl Size {
    /// Width in points.
    pub fn width_pt(self) -> f64 {
        match self {
            Size::Single => 243.0,
            Size::Double => 504.0,
        }
    }
}

fn font() -> Result<&'static FontRef<'static>, FiguresError> {
    static FONT_REF: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FONT_REF.get_or_init(|| FontRef::try_from_slice(FONT).ok()).as_ref().ok_or(FiguresError::Font)
}

/// Registers the embedded font with plotters once (it looks fonts up by family).
fn register_font() -> Result<(), FiguresError> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok());
    if ok { Ok(()) } else { Err(FiguresError::Font) }
}

/// Text split into runs of normal and subscript text (`_{...}`).
fn runs(text: &str) -> Vec<(&str, bool)> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find("_{") {
        let Some(j) = rest[i..].find('}').map(|j| i + j) else { break };
        if i > 0 {
            out.push((&rest[..i], false));
        }
        out.push((&rest[i + 2..j], true));
        rest = &rest[j + 1..];
    }
    if !rest.is_empty() {
        out.push((rest, false));
    }
    out
}

/// The text without markup, as a reader sees it ("T_{g}" -> "Tg").
pub fn plain(text: &str) -> String {
    runs(text).into_iter().map(|(t, _)| t).collect()
}

const SUB_SCALE: f64 = 0.7;
const SUB_DROP: f64 = 0.22;

/// Width of one run in drawing units, with the font's pair kerning (the
/// converters kern each text element; without it a long run ends short of
/// where the next one, a subscript, is placed).
fn run_width(font: &FontRef<'_>, text: &str, pt: f64) -> f64 {
    let upem = f64::from(font.units_per_em().unwrap_or(2048.0));
    let ids: Vec<_> = text.chars().map(|c| font.glyph_id(c)).collect();
    let adv: f64 = ids.iter().map(|&id| f64::from(font.h_advance_unscaled(id))).sum();
    let kern: f64 = ids.windows(2).map(|w| f64::from(font.kern_unscaled(w[0], w[1]))).sum();
    (adv + kern) / upem * pt * UNITS_PER_PT
}

/// Side bearing kept at a subscript's ends, in em: a little air, not the
/// wide bearings of math glyphs (⊥, ∞ are set centred in a wide advance,
/// which left a visible gap in `C⊥(τ)`).
const SUB_BEARING_EM: f64 = 0.04;

/// Where a run's glyphs start relative to the pen (drawing units, <= 0)
/// and how far the pen then moves: a subscript is trimmed to its ink plus
/// [`SUB_BEARING_EM`] on each side, other text advances as the font says.
fn run_metrics(font: &FontRef<'_>, text: &str, pt: f64, sub: bool) -> (f64, f64) {
    let width = run_width(font, text, pt);
    let (Some(first), Some(last)) = (text.chars().next(), text.chars().last()) else { return (0.0, width) };
    if !sub {
        return (0.0, width);
    }
    let upem = f64::from(font.units_per_em().unwrap_or(2048.0));
    let to_units = pt * UNITS_PER_PT / upem;
    let keep = SUB_BEARING_EM * upem;
    let lsb = f64::from(font.h_side_bearing_unscaled(font.glyph_id(first)));
    let last_id = font.glyph_id(last);
    let rsb =
        font.outline(last_id).map_or(0.0, |o| f64::from(font.h_advance_unscaled(last_id)) - f64::from(o.bounds.max.x));
    let (cut_left, cut_right) = ((lsb - keep).max(0.0) * to_units, (rsb - keep).max(0.0) * to_units);
    (-cut_left, (width - cut_left - cut_right).max(0.0))
}

fn text_width(font: &FontRef<'_>, text: &str, pt: f64) -> f64 {
    runs(text).iter().map(|&(t, sub)| run_metrics(font, t, if sub { pt * SUB_SCALE } else { pt }, sub).1).sum()
}

#[derive(Clone, Copy, PartialEq)]
enum Align {
    Left,
    Center,
    Right,
}

/// Where to draw a text: the start of its baseline, its centre or its end.
struct TextAt {
    x: f64,
    y: f64,
    align: Align,
    /// Reads bottom to top (a y axis title): `x` is then the baseline's
    /// abscissa and `y` the point `align` refers to.
    vertical: bool,
}

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

fn draw_err(e: impl std::fmt::Display) -> FiguresError {
    FiguresError::Draw(e.to_string())
}

fn rgb(c: Rgb) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

fn px(v: f64) -> i32 {
    v.round() as i32
}

fn stroke(c: Rgb, pt: f64) -> ShapeStyle {
    rgb(c).stroke_width((pt * UNITS_PER_PT).round().max(1.0) as u32)
}

fn draw_text(area: &Area<'_>, text: &str, at: TextAt, pt: f64, color: Rgb) -> Result<(), FiguresError> {
    let font = font()?;
    let total = text_width(font, text, pt);
    let back = match at.align {
        Align::Left => 0.0,
        Align::Center => total / 2.0,
        Align::Right => total,
    };
    let mut along = -back;
    let color = rgb(color);
    for (run, sub) in runs(text) {
        let size = if sub { pt * SUB_SCALE } else { pt };
        let em = size * UNITS_PER_PT;
        let drop = if sub { SUB_DROP * pt * UNITS_PER_PT } else { 0.0 };
        // The SVG backend writes font-size = size / 1.24 and places the top
        // at y with dy = 0.76 em, so the baseline is at y + 0.76 em.
        let style = FontDesc::new(FontFamily::SansSerif, em * 1.24, FontStyle::Normal)
            .color(&color)
            .pos(Pos::new(HPos::Left, VPos::Top));
        let (shift, advance) = run_metrics(font, run, size, sub);
        let (x, y, style) = if at.vertical {
            (at.x + drop - 0.76 * em, at.y - along - shift, style.transform(FontTransform::Rotate270))
        } else {
            (at.x + along + shift, at.y + drop - 0.76 * em, style)
        };
        // SVG collapses a text element's leading and trailing spaces; a
        // no-break space of the same width survives ("Ñ_{c} = 25").
        let shown = nbsp_ends(run);
        area.draw(&Text::new(shown, (px(x), px(y)), style)).map_err(draw_err)?;
        along += advance;
    }
    Ok(())
}

/// `text` with its leading and trailing spaces as no-break spaces.
fn nbsp_ends(text: &str) -> String {
    let start = text.len() - text.trim_start_matches(' ').len();
    let end = text.trim_end_matches(' ').len().max(start);
    format!("{}{}{}", "\u{a0}".repeat(start), &text[start..end], "\u{a0}".repeat(text.len() - end))
}

/// One axis: a value range mapped onto a pixel interval.
#[derive(Clone, Copy)]
struct Axis {
    lo: f64,
    hi: f64,
    log: bool,
    p0: f64,
    p1: f64,
}

impl Axis {
    fn map(&self, v: f64) -> f64 {
        let t = if self.log {
            (v.ln() - self.lo.ln()) / (self.hi.ln() - self.lo.ln())
        } else {
            (v - self.lo) / (self.hi - self.lo)
        };
        self.p0 + t * (self.p1 - self.p0)
    }
}

/// A tick value with its label ("" for a minor tick).
type Tick = (f64, String);

fn minus(s: String) -> String {
    s.replacen('-', "−", 1)
}

/// About five ticks at 1, 2 or 5 times a power of ten.
fn linear_ticks(lo: f64, hi: f64) -> Vec<Tick> {
    linear_ticks_about(lo, hi, 5.0)
}

/// About `count` ticks at 1, 2 or 5 times a power of ten.
fn linear_ticks_about(lo: f64, hi: f64, count: f64) -> Vec<Tick> {
    let span = hi - lo;
    if span.is_nan() || span <= 0.0 || !span.is_finite() {
        return Vec::new();
    }
    let raw = span / count;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw * 0.999).unwrap_or(10.0 * mag);
    let decimals = (-(step.log10() + 1e-9).floor()).max(0.0) as usize;
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last)
        .map(|k| {
            let v = k as f64 * step;
            if v.abs() < step * 1e-6 {
                return (0.0, "0".to_string());
            }
            (v, minus(format!("{v:.decimals$}")))
        })
        .collect()
}

fn superscript(k: i32) -> String {
    k.to_string()
        .chars()
        .map(|c| match c {
            '-' => '⁻',
            '0' => '⁰',
            '1' => '¹',
            '2' => '²',
            '3' => '³',
            '4' => '⁴',
            '5' => '⁵',
            '6' => '⁶',
            '7' => '⁷',
            '8' => '⁸',
            _ => '⁹',
        })
        .collect()
}

/// Decades labelled 10^k, unlabelled minor ticks at 2..9 times them; a
/// range under two decades also labels 2 and 5 times them. One label per value.
fn log_ticks(lo: f64, hi: f64) -> Vec<Tick> {
    if lo.is_nan() || hi.is_nan() || lo <= 0.0 || hi <= lo {
        return Vec::new();
    }
    let (k0, k1) = ((lo.log10() - 1e-9).floor() as i32, (hi.log10() + 1e-9).ceil() as i32);
    let inside = |v: f64| v >= lo * (1.0 - 1e-9) && v <= hi * (1.0 + 1e-9);
    let decades = (k0..=k1).filter(|&k| inside(10f64.powi(k))).count();
    let mut out = Vec::new();
    for k in k0..=k1 {
        let base = 10f64.powi(k);
        for m in 1..10 {
            let v = base * f64::from(m);
            if !inside(v) {
                continue;
            }
            let label = if m == 1 {
                format!("10{}", superscript(k))
            } else if decades < 2 && (m == 2 || m == 5) {
                format!("{m}×10{}", superscript(k))
            } else {
                String::new()
            };
            out.push((v, label));
        }
    }
    out
}

fn ticks(lo: f64, hi: f64, log: bool) -> Vec<Tick> {
    if log { log_ticks(lo, hi) } else { linear_ticks(lo, hi) }
}

/// Space between neighbouring tick labels, in points.
const TICK_LABEL_GAP_PT: f64 = 4.0;

/// Whether labelled ticks at these positions (drawing units along the
/// axis) with these extents leave a gap between every neighbour.
fn labels_apart(at: &[(f64, f64)]) -> bool {
    at.windows(2).all(|w| (w[1].0 - w[0].0).abs() >= (w[0].1 + w[1].1) / 2.0 + pt(TICK_LABEL_GAP_PT))
}

/// The ticks of an axis whose labels do not collide: about five, fewer
/// where the labels are wide against the axis (a one-column figure); a log
/// axis keeps its decades and drops the 2 and 5 labels first. `map` turns
/// a value into drawing units along the axis; `horizontal` says whether
/// labels sit side by side (their widths count) or stacked (their height).
fn fitted_ticks(
    font: &FontRef<'_>,
    (lo, hi): (f64, f64),
    log: bool,
    map: impl Fn(f64) -> f64,
    horizontal: bool,
) -> Vec<Tick> {
    let fits = |t: &[Tick]| {
        let at: Vec<(f64, f64)> = t
            .iter()
            .filter(|(_, l)| !l.is_empty())
            .map(|(v, l)| (map(*v), if horizontal { text_width(font, l, TICK_PT) } else { pt(TICK_PT) }))
            .collect();
        labels_apart(&at)
    };
    if log {
        let t = log_ticks(lo, hi);
        if fits(&t) {
            return t;
        }
        return t.into_iter().map(|(v, l)| (v, if l.starts_with("10") { l } else { String::new() })).collect();
    }
    let mut last = Vec::new();
    for count in [5.0, 4.0, 3.0, 2.0] {
        let t = linear_ticks_about(lo, hi, count);
        if fits(&t) {
            return t;
        }
        last = t;
    }
    last
}

/// A rectangle in drawing units.
#[derive(Debug, Clone, Copy)]
struct Rect {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
}

impl Rect {
    fn contains(&self, (x, y): (f64, f64)) -> bool {
        x >= self.x0 && x <= self.x1 && y >= self.y0 && y <= self.y1
    }
}

/// Where the legend goes.
enum LegendPlace {
    Inside(Rect),
    /// Below the panels: each entry's left edge and row.
    Below {
        top: f64,
        slots: Vec<(f64, usize)>,
    },
}

struct Layout {
    width: f64,
    height: f64,
    plots: Vec<Rect>,
    columns: usize,
    title_baseline: f64,
    legend: LegendPlace,
    /// The legend's text size (points) and its notes, wrapped to its width.
    legend_pt: f64,
    notes: Vec<String>,
}

const fn pt(v: f64) -> f64 {
    v * UNITS_PER_PT
}

fn legend_line(legend_pt: f64) -> f64 {
    pt(legend_pt * 1.4)
}

const SAMPLE_W: f64 = pt(13.0);

/// The width of each legend entry (sample and text).
fn entry_widths(font: &FontRef<'_>, fig: &Figure, legend_pt: f64) -> Vec<f64> {
    fig.legend()
        .iter()
        .map(|s| SAMPLE_W + pt(3.0) + text_width(font, s.label.as_deref().unwrap_or(""), legend_pt))
        .collect()
}

/// The most columns (at most `max`) the entries fill top to bottom within
/// `usable`, each column as wide as its widest entry: the left edge of
/// each column, and the rows.
fn pack_columns(widths: &[f64], usable: f64, gap: f64, max: usize) -> (Vec<f64>, usize) {
    for columns in (1..=max.min(widths.len()).max(1)).rev() {
        let rows = widths.len().div_ceil(columns).max(1);
        let column_w: Vec<f64> = widths.chunks(rows).map(|c| c.iter().copied().fold(0.0, f64::max)).collect();
        let total = column_w.iter().sum::<f64>() + gap * (column_w.len().saturating_sub(1)) as f64;
        if total <= usable || columns == 1 {
            let mut x = 0.0;
            let edges = column_w
                .iter()
                .map(|w| {
                    let at = x;
                    x += w + gap;
                    at
                })
                .collect();
            return (edges, rows);
        }
    }
    (vec![0.0], widths.len())
}

/// Each entry's left edge and row, and the rows: in columns as wide as
/// their widest entry when that gives more than one column, else (long
/// and short entries mixed) side by side in reading order, a row filled
/// before the next begins.
fn legend_slots(widths: &[f64], usable: f64, gap: f64, max_columns: usize) -> (Vec<(f64, usize)>, usize) {
    let (column_x, rows) = pack_columns(widths, usable, gap, max_columns);
    if column_x.len() > 1 || widths.len() <= 3 {
        let slots = (0..widths.len()).map(|k| (column_x[(k / rows).min(column_x.len() - 1)], k % rows)).collect();
        return (slots, rows);
    }
    let (mut x, mut row) = (0.0, 0);
    let mut slots = Vec::new();
    for &w in widths {
        if x > 0.0 && x + w > usable {
            x = 0.0;
            row += 1;
        }
        slots.push((x, row));
        x += w + gap * 2.0;
    }
    (slots, row + 1)
}

/// `text` broken at spaces into lines no wider than `width`.
fn wrap(font: &FontRef<'_>, text: &str, text_pt: f64, width: f64) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::new();
    for word in text.split(' ') {
        let candidate = if line.is_empty() { word.to_string() } else { format!("{line} {word}") };
        if !line.is_empty() && text_width(font, &candidate, text_pt) > width {
            lines.push(std::mem::replace(&mut line, word.to_string()));
        } else {
            line = candidate;
        }
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

/// Pixel positions of everything a panel draws, to keep the legend off the data.
fn drawn_points(panel: &Panel, xa: &Axis, ya: &Axis) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for s in &panel.series {
        for w in s.points.windows(2) {
            // Lines: sample along each segment, and the ends.
            for k in 0..=8 {
                let t = f64::from(k) / 8.0;
                let (x, y) = (w[0].x + t * (w[1].x - w[0].x), w[0].y + t * (w[1].y - w[0].y));
                if y.is_finite() && (!ya.log || y > 0.0) {
                    out.push((xa.map(x), ya.map(y)));
                }
            }
        }
        for p in &s.points {
            if p.y.is_finite() && (!ya.log || p.y > 0.0) {
                out.push((xa.map(p.x), ya.map(p.y)));
                if p.err > 0.0 && s.errors != Errors::None {
                    for y in [p.y - p.err, p.y + p.err] {
                        if !ya.log || y > 0.0 {
                            out.push((xa.map(p.x), ya.map(y)));
                        }
                    }
                }
            }
        }
    }
    out
}

fn axes_of(panel: &Panel, r: &Rect) -> (Axis, Axis) {
    let xa = Axis { lo: panel.x_range.0, hi: panel.x_range.1, log: false, p0: r.x0, p1: r.x1 };
    let ya = Axis { lo: panel.y_range.0, hi: panel.y_range.1, log: panel.y_log, p0: r.y1, p1: r.y0 };
    (xa, ya)
}

fn layout(font: &FontRef<'_>, fig: &Figure, size: Size) -> Layout {
    let width = pt(size.width_pt());
    let n = fig.panels.len().max(1);
    // At one column, panels of different quantities (each with its own y
    // axis title) stack: side by side each would be a third of a column.
    let max_cols = match size {
        Size::Single if own_y_titles(fig) => 1,
        Size::Single => MAX_COLUMNS_SINGLE,
        Size::Double => MAX_COLUMNS_DOUBLE,
    };
    let columns = n.min(max_cols);
    let rows = n.div_ceil(columns);
    let ytick_w = fig
        .panels
        .iter()
        .flat_map(|p| ticks(p.y_range.0, p.y_range.1, p.y_log))
        .map(|(_, l)| text_width(font, &l, TICK_PT))
        .fold(0.0, f64::max)
        + pt(3.0);
    let y_title = pt(AXIS_PT * 1.5);
    // Panels of different quantities (different y titles) each carry
    // their own title, so every column leaves room for one.
    let col_title = if own_y_titles(fig) { y_title } else { 0.0 };
    let x_ticks_h = pt(TICK_PT * 1.45);
    let x_title = pt(AXIS_PT * 1.6);
    let right = pt(6.0);
    let hgap = pt(8.0);
    let vgap = pt(6.0);
    let top = pt(TITLE_PT * 1.9);
    let plot_w = (width - y_title - columns as f64 * ytick_w - right - (columns - 1) as f64 * (hgap + col_title))
        / columns as f64;
    let plot_h = if n == 1 { plot_w * if size == Size::Single { 0.72 } else { 0.5 } } else { plot_w * 0.78 };
    let mut plots = Vec::new();
    for k in 0..n {
        let (row, col) = (k / columns, k % columns);
        let x0 = y_title + ytick_w + col as f64 * (plot_w + hgap + ytick_w + col_title);
        let y0 = top + row as f64 * (plot_h + x_ticks_h + vgap);
        plots.push(Rect { x0, y0, x1: x0 + plot_w, y1: y0 + plot_h });
    }
    let grid_bottom = top + rows as f64 * (plot_h + x_ticks_h) + (rows - 1) as f64 * vgap + x_title;
    let legend_pt = if size == Size::Single { LEGEND_PT_SINGLE } else { LEGEND_PT };
    let line = legend_line(legend_pt);
    let widths = entry_widths(font, fig, legend_pt);
    let entry_w = widths.iter().copied().fold(0.0, f64::max);
    let notes_w = fig.notes.iter().map(|n| text_width(font, n, legend_pt)).fold(0.0, f64::max);
    let pad = pt(3.0);
    let legend_h = (widths.len() + fig.notes.len()) as f64 * line;
    let (box_w, box_h) = (entry_w.max(notes_w) + 2.0 * pad, legend_h + 2.0 * pad);
    // Inside a single panel, in the corner that covers no data, if it fits.
    let mut place = None;
    if n == 1 {
        let r = plots[0];
        let (xa, ya) = axes_of(&fig.panels[0], &r);
        let drawn = drawn_points(&fig.panels[0], &xa, &ya);
        let inset = pt(4.0);
        let corners = [
            (r.x1 - inset - box_w, r.y0 + inset),
            (r.x0 + inset, r.y0 + inset),
            (r.x1 - inset - box_w, r.y1 - inset - box_h),
            (r.x0 + inset, r.y1 - inset - box_h),
        ];
        if box_w < 0.7 * plot_w && box_h < 0.7 * plot_h {
            place = corners
                .iter()
                .map(|&(x0, y0)| Rect { x0, y0, x1: x0 + box_w, y1: y0 + box_h })
                .find(|b| !drawn.iter().any(|&p| b.contains(p)))
                .map(LegendPlace::Inside);
        }
    }
    let usable = width - 2.0 * pad;
    let max_legend_columns = if size == Size::Single { MAX_LEGEND_COLUMNS_SINGLE } else { MAX_LEGEND_COLUMNS_DOUBLE };
    let (slots, entry_rows) = legend_slots(&widths, usable, pt(6.0), max_legend_columns);
    let (legend, height, notes) = match place {
        Some(p) => (p, grid_bottom + pt(2.0), fig.notes.clone()),
        None => {
            // Short notes share a line ("α = 0.8, N = 1000; bands: ..."), long ones wrap.
            let mut joined: Vec<String> = Vec::new();
            for note in &fig.notes {
                match joined.last_mut() {
                    Some(last) if text_width(font, &format!("{last}; {note}"), legend_pt) <= usable => {
                        last.push_str("; ");
                        last.push_str(note);
                    }
                    _ => joined.push(note.clone()),
                }
            }
            let notes: Vec<String> = joined.iter().flat_map(|n| wrap(font, n, legend_pt, usable)).collect();
            let rows = if widths.is_empty() { 0 } else { entry_rows };
            let below_h = (notes.len() + rows) as f64 * line + 2.0 * pad;
            (LegendPlace::Below { top: grid_bottom + pt(2.0), slots }, grid_bottom + pt(2.0) + below_h, notes)
        }
    };
    Layout {
        width,
        height: height.ceil(),
        plots,
        columns,
        title_baseline: pt(TITLE_PT * 1.25),
        legend,
        legend_pt,
        notes,
    }
}

/// Splits a polyline into runs that stay inside `r` (clipping each segment).
fn clip(points: &[(f64, f64)], r: &Rect) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut current: Vec<(f64, f64)> = Vec::new();
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        if !(a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite()) {
            if current.len() > 1 {
                out.push(std::mem::take(&mut current));
            }
            current.clear();
            continue;
        }
        // Liang-Barsky.
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        let mut visible = true;
        for (p, q) in [(-dx, a.0 - r.x0), (dx, r.x1 - a.0), (-dy, a.1 - r.y0), (dy, r.y1 - a.1)] {
            if p == 0.0 {
                if q < 0.0 {
                    visible = false;
                }
            } else {
                let t = q / p;
                if p < 0.0 {
                    t0 = t0.max(t);
                } else {
                    t1 = t1.min(t);
                }
            }
        }
        if !visible || t0 > t1 {
            if current.len() > 1 {
                out.push(std::mem::take(&mut current));
            }
            current.clear();
            continue;
        }
        let s = (a.0 + t0 * dx, a.1 + t0 * dy);
        let e = (a.0 + t1 * dx, a.1 + t1 * dy);
        if current.last() != Some(&s) {
            if current.len() > 1 {
                out.push(std::mem::take(&mut current));
            }
            current = vec![s];
        }
        current.push(e);
        if t1 < 1.0 {
            out.push(std::mem::take(&mut current));
        }
    }
    if current.len() > 1 {
        out.push(current);
    }
    out
}

/// Dash pattern in points (on, off, ...), or `None` for solid.
fn dash_pattern(line: Line) -> Option<&'static [f64]> {
    match line {
        Line::None | Line::Solid => None,
        Line::Dashed => Some(&[3.5, 2.0]),
        Line::Dotted => Some(&[0.8, 1.4]),
        Line::DashDot => Some(&[3.5, 1.4, 0.8, 1.4]),
    }
}

/// A polyline cut into its dashes.
fn dashes(path: &[(f64, f64)], pattern: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut k = 0;
    let mut left = pt(pattern[0]);
    let mut current = vec![path[0]];
    for w in path.windows(2) {
        let (mut a, b) = (w[0], w[1]);
        let mut len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        while len > 0.0 {
            let step = left.min(len);
            let t = step / len;
            let p = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
            if k % 2 == 0 {
                current.push(p);
            }
            left -= step;
            len -= step;
            a = p;
            if left <= 1e-9 {
                if k % 2 == 0 && current.len() > 1 {
                    out.push(std::mem::take(&mut current));
                }
                k = (k + 1) % pattern.len();
                left = pt(pattern[k]);
                current = vec![a];
            }
        }
    }
    if k % 2 == 0 && current.len() > 1 {
        out.push(current);
    }
    out
}

fn draw_line(area: &Area<'_>, path: &[(f64, f64)], line: Line, style: ShapeStyle) -> Result<(), FiguresError> {
    let pieces = match dash_pattern(line) {
        None => vec![path.to_vec()],
        Some(p) => dashes(path, p),
    };
    for piece in pieces {
        let pts: Vec<(i32, i32)> = piece.iter().map(|&(x, y)| (px(x), px(y))).collect();
        area.draw(&PathElement::new(pts, style)).map_err(draw_err)?;
    }
    Ok(())
}

/// A marker's outline around its centre, in drawing units.
fn marker_shape(marker: Marker, r: f64) -> Vec<(f64, f64)> {
    let poly = |n: usize, phase: f64, scale: f64| -> Vec<(f64, f64)> {
        (0..n)
            .map(|k| {
                let a = phase + std::f64::consts::TAU * k as f64 / n as f64;
                (scale * r * a.cos(), scale * r * a.sin())
            })
            .collect()
    };
    use std::f64::consts::FRAC_PI_2;
    match marker {
        Marker::Circle => poly(24, 0.0, 1.0),
        Marker::Square => poly(4, std::f64::consts::FRAC_PI_4, 1.25),
        Marker::Diamond => poly(4, 0.0, 1.3),
        Marker::Triangle => poly(3, -FRAC_PI_2, 1.3),
        Marker::InvTriangle => poly(3, FRAC_PI_2, 1.3),
        Marker::Pentagon => poly(5, -FRAC_PI_2, 1.2),
        Marker::Star => (0..10)
            .map(|k| {
                let a = -FRAC_PI_2 + std::f64::consts::TAU * k as f64 / 10.0;
                let s = if k % 2 == 0 { 1.55 * r } else { 0.65 * r };
                (s * a.cos(), s * a.sin())
            })
            .collect(),
    }
}

fn draw_marker(area: &Area<'_>, at: (f64, f64), marker: Marker, color: Rgb, hollow: bool) -> Result<(), FiguresError> {
    let shape: Vec<(i32, i32)> =
        marker_shape(marker, pt(MARKER_R_PT)).iter().map(|&(x, y)| (px(at.0 + x), px(at.1 + y))).collect();
    let mut outline = shape.clone();
    outline.push(shape[0]);
    let fill = if hollow { WHITE.filled() } else { rgb(color).filled() };
    area.draw(&Polygon::new(shape, fill)).map_err(draw_err)?;
    area.draw(&PathElement::new(outline, stroke(color, 0.6))).map_err(draw_err)?;
    Ok(())
}

fn draw_series(area: &Area<'_>, s: &Series, xa: &Axis, ya: &Axis, r: &Rect) -> Result<(), FiguresError> {
    let ok = |p: &Pt| p.y.is_finite() && p.x.is_finite() && (!ya.log || p.y > 0.0);
    let at = |x: f64, y: f64| (xa.map(x), ya.map(if ya.log { y.max(ya.lo * 1e-3) } else { y }));
    let clamp_y = |y: f64| y.clamp(r.y0, r.y1);
    if s.errors == Errors::Band && s.points.len() > 1 {
        let lower = |p: &Pt| if ya.log && p.y - p.err <= 0.0 { ya.lo } else { p.y - p.err };
        let mut band: Vec<(i32, i32)> = s
            .points
            .iter()
            .filter(|p| ok(p))
            .map(|p| at(p.x, p.y + p.err))
            .map(|(x, y)| (px(x), px(clamp_y(y))))
            .collect();
        band.extend(
            s.points.iter().rev().filter(|p| ok(p)).map(|p| at(p.x, lower(p))).map(|(x, y)| (px(x), px(clamp_y(y)))),
        );
        area.draw(&Polygon::new(band, rgb(s.color).mix(0.22).filled())).map_err(draw_err)?;
    }
    if s.line != Line::None {
        let path: Vec<(f64, f64)> =
            s.points.iter().map(|p| if ok(p) { at(p.x, p.y) } else { (f64::NAN, f64::NAN) }).collect();
        let width = if s.color == INK { 0.8 } else { 1.0 };
        for piece in clip(&path, r) {
            draw_line(area, &piece, s.line, stroke(s.color, width))?;
        }
    }
    let shift = s.dodge * 2.4 * pt(MARKER_R_PT);
    if let Errors::Bars { every, offset } = s.errors {
        let every = every.max(1);
        for (k, p) in s.points.iter().enumerate() {
            if k % every != offset % every || p.err.is_nan() || p.err <= 0.0 || !ok(p) {
                continue;
            }
            let lo = if ya.log && p.y - p.err <= 0.0 { ya.lo } else { p.y - p.err };
            let (x, y_lo) = at(p.x, lo);
            let (_, y_hi) = at(p.x, p.y + p.err);
            let x = x + shift;
            if x < r.x0 || x > r.x1 {
                continue;
            }
            let (y_lo, y_hi) = (clamp_y(y_lo), clamp_y(y_hi));
            let style = stroke(s.color, 0.6);
            area.draw(&PathElement::new(vec![(px(x), px(y_lo)), (px(x), px(y_hi))], style)).map_err(draw_err)?;
            let cap = pt(1.3);
            for y in [y_lo, y_hi] {
                if y > r.y0 && y < r.y1 {
                    area.draw(&PathElement::new(vec![(px(x - cap), px(y)), (px(x + cap), px(y))], style))
                        .map_err(draw_err)?;
                }
            }
        }
    }
    if let Some(m) = s.marker {
        for p in s.points.iter().filter(|p| ok(p)) {
            let (x, y) = at(p.x, p.y);
            if r.contains((x + shift, y)) {
                draw_marker(area, (x + shift, y), m, s.color, s.hollow)?;
            }
        }
    }
    Ok(())
}

/// Whether the panels' y titles differ (then each panel draws its own).
fn own_y_titles(fig: &Figure) -> bool {
    fig.panels.windows(2).any(|w| w[0].y_label != w[1].y_label)
}

/// Draws a panel; `y_title_x` is where its y title's baseline goes, if it has one.
fn draw_panel(
    area: &Area<'_>,
    panel: &Panel,
    r: &Rect,
    x_title: bool,
    y_title_x: Option<f64>,
) -> Result<(), FiguresError> {
    let (xa, ya) = axes_of(panel, r);
    for shade in &panel.shade {
        let (x0, y0, x1, y1) = match *shade {
            Shade::X(a, b) => (xa.map(a), r.y0, xa.map(b), r.y1),
            Shade::Y(a, b) => (r.x0, ya.map(a), r.x1, ya.map(b)),
        };
        let (x0, x1) = (x0.min(x1).max(r.x0), x0.max(x1).min(r.x1));
        let (y0, y1) = (y0.min(y1).max(r.y0), y0.max(y1).min(r.y1));
        if x1 > x0 && y1 > y0 {
            area.draw(&Rectangle::new([(px(x0), px(y0)), (px(x1), px(y1))], rgb(SHADE).filled())).map_err(draw_err)?;
        }
    }
    for s in &panel.series {
        draw_series(area, s, &xa, &ya, r)?;
    }
    let font = font()?;
    let frame = stroke(INK, 0.6);
    let corners = [(r.x0, r.y0), (r.x1, r.y0), (r.x1, r.y1), (r.x0, r.y1), (r.x0, r.y0)];
    area.draw(&PathElement::new(corners.iter().map(|&(x, y)| (px(x), px(y))).collect::<Vec<_>>(), frame))
        .map_err(draw_err)?;
    let tick = pt(TICK_LEN_PT);
    let tick_style = stroke(INK, 0.5);
    for (v, label) in fitted_ticks(font, (xa.lo, xa.hi), xa.log, |v| xa.map(v), true) {
        let x = xa.map(v);
        let len = if label.is_empty() { tick * 0.55 } else { tick };
        for (y, d) in [(r.y1, -len), (r.y0, len)] {
            area.draw(&PathElement::new(vec![(px(x), px(y)), (px(x), px(y + d))], tick_style)).map_err(draw_err)?;
        }
        if !label.is_empty() {
            let at = TextAt { x, y: r.y1 + pt(TICK_PT * 1.15), align: Align::Center, vertical: false };
            draw_text(area, &label, at, TICK_PT, INK)?;
        }
    }
    for (v, label) in fitted_ticks(font, (ya.lo, ya.hi), ya.log, |v| ya.map(v), false) {
        let y = ya.map(v);
        let len = if label.is_empty() { tick * 0.55 } else { tick };
        for (x, d) in [(r.x0, len), (r.x1, -len)] {
            area.draw(&PathElement::new(vec![(px(x), px(y)), (px(x + d), px(y))], tick_style)).map_err(draw_err)?;
        }
        if !label.is_empty() {
            let at = TextAt { x: r.x0 - pt(2.5), y: y + pt(TICK_PT * 0.36), align: Align::Right, vertical: false };
            draw_text(area, &label, at, TICK_PT, INK)?;
        }
    }
    if let Some(label) = &panel.label {
        let at = TextAt {
            x: r.x0 + pt(4.0),
            y: r.y0 + pt(4.0 + PANEL_LABEL_PT * 0.75),
            align: Align::Left,
            vertical: false,
        };
        draw_text(area, label, at, PANEL_LABEL_PT, INK)?;
    }
    if x_title {
        let at = TextAt {
            x: (r.x0 + r.x1) / 2.0,
            y: r.y1 + pt(TICK_PT * 1.45 + AXIS_PT * 1.05),
            align: Align::Center,
            vertical: false,
        };
        draw_text(area, &panel.x_label, at, AXIS_PT, INK)?;
    }
    if let Some(x) = y_title_x {
        let at = TextAt { x, y: (r.y0 + r.y1) / 2.0, align: Align::Center, vertical: true };
        draw_text(area, &panel.y_label, at, AXIS_PT, INK)?;
    }
    Ok(())
}

/// A legend entry's sample, centred at (cx, cy).
fn draw_sample(area: &Area<'_>, s: &Series, x0: f64, cy: f64) -> Result<(), FiguresError> {
    let x1 = x0 + SAMPLE_W;
    let cx = (x0 + x1) / 2.0;
    if s.errors == Errors::Band {
        let h = pt(2.2);
        // A shade's sample is its own fill; a band's, the band's tint.
        let fill = if s.color == SHADE { rgb(SHADE).filled() } else { rgb(s.color).mix(0.25).filled() };
        area.draw(&Rectangle::new([(px(x0), px(cy - h)), (px(x1), px(cy + h))], fill)).map_err(draw_err)?;
    }
    if s.line != Line::None {
        let width = if s.color == INK { 0.8 } else { 1.0 };
        draw_line(area, &[(x0, cy), (x1, cy)], s.line, stroke(s.color, width))?;
    }
    if matches!(s.errors, Errors::Bars { .. }) && s.line == Line::None {
        let h = pt(3.2);
        area.draw(&PathElement::new(vec![(px(cx), px(cy - h)), (px(cx), px(cy + h))], stroke(s.color, 0.6)))
            .map_err(draw_err)?;
    }
    if let Some(m) = s.marker {
        draw_marker(area, (cx, cy), m, s.color, s.hollow)?;
    }
    Ok(())
}

fn draw_legend(area: &Area<'_>, fig: &Figure, l: &Layout) -> Result<(), FiguresError> {
    let (legend_pt, width) = (l.legend_pt, l.width);
    let line = legend_line(legend_pt);
    let pad = pt(3.0);
    let entries = fig.legend();
    let inside: Vec<(f64, usize)> = (0..entries.len()).map(|k| (0.0, k)).collect();
    let (x0, mut y, slots): (f64, f64, &[(f64, usize)]) = match &l.legend {
        LegendPlace::Inside(b) => {
            let corners: Vec<(i32, i32)> =
                [(b.x0, b.y0), (b.x1, b.y0), (b.x1, b.y1), (b.x0, b.y1)].iter().map(|&(x, y)| (px(x), px(y))).collect();
            area.draw(&Polygon::new(corners.clone(), WHITE.mix(0.9).filled())).map_err(draw_err)?;
            let mut outline = corners.clone();
            outline.push(corners[0]);
            area.draw(&PathElement::new(outline, stroke(Rgb(170, 170, 170), 0.4))).map_err(draw_err)?;
            (b.x0 + pad, b.y0 + pad, &inside)
        }
        LegendPlace::Below { top, slots } => (pad, *top + pad, slots.as_slice()),
    };
    let baseline = |y: f64| y + line * 0.5 + pt(legend_pt * 0.36);
    for note in &l.notes {
        draw_text(area, note, TextAt { x: x0, y: baseline(y), align: Align::Left, vertical: false }, legend_pt, INK)?;
        y += line;
    }
    for (k, s) in entries.iter().enumerate() {
        let (dx, row) = slots.get(k).copied().unwrap_or((width, 0));
        let x = x0 + dx;
        let ey = y + row as f64 * line;
        if x > width {
            break;
        }
        draw_sample(area, s, x, ey + line * 0.5)?;
        let at = TextAt { x: x + SAMPLE_W + pt(3.0), y: baseline(ey), align: Align::Left, vertical: false };
        draw_text(area, s.label.as_deref().unwrap_or(""), at, legend_pt, INK)?;
    }
    Ok(())
}

/// The figure as an SVG document `size` wide (in points), its height
/// following from the panels and the legend.
pub fn to_svg(fig: &Figure, size: Size) -> Result<String, FiguresError> {
    register_font()?;
    let font = font()?;
    let l = layout(font, fig, size);
    let (w, h) = (l.width.ceil() as u32, l.height.ceil() as u32);
    let mut svg = String::new();
    {
        let area = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        area.fill(&WHITE).map_err(draw_err)?;
        if !fig.title.is_empty() {
            let at = TextAt { x: l.width / 2.0, y: l.title_baseline, align: Align::Center, vertical: false };
            draw_text(&area, &fig.title, at, TITLE_PT, INK)?;
        }
        let rows = fig.panels.len().div_ceil(l.columns);
        let own = own_y_titles(fig);
        for (k, (panel, r)) in fig.panels.iter().zip(&l.plots).enumerate() {
            let last_row = k / l.columns == rows - 1 || k + l.columns >= fig.panels.len();
            // The first column's title sits at the left edge; another
            // column's at the same distance left of its tick labels.
            let first = &l.plots[k - k % l.columns];
            let title_x = pt(AXIS_PT * 1.05) + (r.x0 - first.x0);
            let y_title = (own || k % l.columns == 0).then_some(title_x);
            draw_panel(&area, panel, r, last_row, y_title)?;
        }
        draw_legend(&area, fig, &l)?;
        area.present().map_err(draw_err)?;
    }
    // Physical size: the view box stays in quarter points.
    let (wpt, hpt) = (f64::from(w) / UNITS_PER_PT, f64::from(h) / UNITS_PER_PT);
    let svg =
        svg.replacen(&format!("width=\"{w}\" height=\"{h}\""), &format!("width=\"{wpt}pt\" height=\"{hpt}pt\""), 1);
    Ok(svg.replace("font-family=\"sans-serif\"", &format!("font-family=\"{FONT_FAMILY}, sans-serif\"")))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each decade once, labelled 10^k; minor ticks unlabelled.
    #[test]
    fn log_axis_labels_each_decade_once() {
        let t = log_ticks(0.01, 1.2);
        let labels: Vec<&str> = t.iter().map(|(_, l)| l.as_str()).filter(|l| !l.is_empty()).collect();
        assert_eq!(labels, vec!["10⁻²", "10⁻¹", "10⁰"]);
        assert_eq!(t.len(), 9 + 9 + 1, "{t:?}");
        let few = log_ticks(0.2, 0.9);
        let labels: Vec<&str> = few.iter().map(|(_, l)| l.as_str()).filter(|l| !l.is_empty()).collect();
        assert_eq!(labels, vec!["2×10⁻¹", "5×10⁻¹"]);
    }

    #[test]
    fn linear_ticks_are_round_and_use_a_real_minus() {
        let t = linear_ticks(-0.0004, 0.0052);
        let labels: Vec<&str> = t.iter().map(|(_, l)| l.as_str()).collect();
        assert_eq!(labels, vec!["0", "0.002", "0.004"]);
        let t = linear_ticks(-2.2, 3.1);
        assert_eq!(t.first().map(|x| x.1.as_str()), Some("−2"));
    }

    #[test]
    fn subscripts_are_runs() {
        assert_eq!(runs("T_{g} / T_{0}"), vec![("T", false), ("g", true), (" / T", false), ("0", true)]);
        assert_eq!(plain("Ñ_{c} = 25"), "Ñc = 25");
        assert_eq!(runs("no_markup"), vec![("no_markup", false)]);
        assert_eq!(nbsp_ends(" = 25 (N"), "\u{a0}= 25 (N");
        assert_eq!(nbsp_ends("  "), "\u{a0}\u{a0}");
    }

    /// On an axis a one-column panel wide (about 90 pt), labels such as
    /// 0.0005 ... 0.002 would touch at five ticks: fewer are drawn, and
    /// every neighbour keeps a gap; a wide axis keeps about five.
    #[test]
    fn tick_labels_never_collide() {
        let font = font().unwrap();
        let (lo, hi) = (0.0, 0.0021);
        for width_pt in [60.0, 90.0, 400.0] {
            let map = |v: f64| v / hi * pt(width_pt);
            let t = fitted_ticks(font, (lo, hi), false, map, true);
            let at: Vec<(f64, f64)> = t.iter().map(|(v, l)| (map(*v), text_width(font, l, TICK_PT))).collect();
            assert!(at.len() >= 2 && labels_apart(&at), "{width_pt} pt: {t:?}");
            if width_pt > 300.0 {
                assert!(t.len() >= 4, "{t:?}");
            }
        }
    }

    /// Legend entries go into as many columns as fit, each as wide as its
    /// widest entry; mixed long and short ones flow in reading order.
    #[test]
    fn legend_entries_pack_into_the_width() {
        let (x, rows) = pack_columns(&[10.0, 10.0, 30.0, 10.0, 10.0, 10.0], 100.0, 2.0, 3);
        assert_eq!((x.as_slice(), rows), ([0.0, 12.0, 44.0].as_slice(), 2));
        let (x, rows) = pack_columns(&[90.0, 90.0], 100.0, 2.0, 3);
        assert_eq!((x.len(), rows), (1, 2));
        // One entry nearly the width, four short: one column would take
        // five rows, flowing takes two.
        let (slots, rows) = legend_slots(&[95.0, 20.0, 20.0, 20.0, 20.0], 100.0, 2.0, 3);
        assert_eq!(rows, 2, "{slots:?}");
        assert!(slots.iter().all(|&(x, _)| x < 100.0));
    }

    /// A line leaving the box is cut at its edge.
    #[test]
    fn lines_are_clipped_to_the_axes() {
        let r = Rect { x0: 0.0, y0: 0.0, x1: 10.0, y1: 10.0 };
        let pieces = clip(&[(-5.0, 5.0), (5.0, 5.0), (15.0, 5.0)], &r);
        assert_eq!(pieces, vec![vec![(0.0, 5.0), (5.0, 5.0), (10.0, 5.0)]]);
        assert!(clip(&[(-5.0, -5.0), (-1.0, -1.0)], &r).is_empty());
    }
}
