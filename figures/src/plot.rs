//! Figures as plain data: panels of series (points with error bars or
//! bands, lines, markers), axes, and the legend entries the series carry.
//! Built by `paper`, drawn by `render`; nothing here knows a backend.
//!
//! Text may carry subscripts as `_{...}` (`T_{g}`, `Ñ_{c}`); the renderer
//! draws them smaller and lowered.

/// An sRGB colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

/// A marker shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Marker {
    /// A circle.
    Circle,
    /// A square.
    Square,
    /// A diamond.
    Diamond,
    /// A triangle pointing up.
    Triangle,
    /// A triangle pointing down.
    InvTriangle,
    /// A pentagon.
    Pentagon,
    /// A five-pointed star (the N -> infinity values).
    Star,
}

/// How a series' points are joined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Line {
    /// Not joined.
    None,
    /// A solid line.
    Solid,
    /// A dashed line.
    Dashed,
    /// A dotted line.
    Dotted,
    /// Dash and dot.
    DashDot,
}

/// How a series' errors are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Errors {
    /// Not drawn.
    None,
    /// A vertical bar at every `every`-th point, starting at `offset`.
    Bars {
        /// Draw a bar at every this many points.
        every: usize,
        /// The first point with a bar.
        offset: usize,
    },
    /// A shaded band of +- one error.
    Band,
}

/// A point with its (one standard error) uncertainty; `err` is 0 when unknown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pt {
    /// Abscissa.
    pub x: f64,
    /// Ordinate.
    pub y: f64,
    /// One standard error of `y`.
    pub err: f64,
}

/// One series; a series without points is a legend entry only.
#[derive(Debug, Clone)]
pub struct Series {
    /// The legend text; series without one are not in the legend.
    pub label: Option<String>,
    /// Colour of everything drawn.
    pub color: Rgb,
    /// Joining line.
    pub line: Line,
    /// Marker at each point.
    pub marker: Option<Marker>,
    /// Marker drawn open (white inside).
    pub hollow: bool,
    /// Error bars or band.
    pub errors: Errors,
    /// Horizontal offset of the markers and bars, in marker widths, so
    /// that series sharing an x stay apart (the data is not moved).
    pub dodge: f64,
    /// The points.
    pub points: Vec<Pt>,
}

impl Series {
    pub(crate) fn new(label: impl Into<Option<String>>, color: Rgb) -> Self {
        Series {
            label: label.into(),
            color,
            line: Line::None,
            marker: None,
            hollow: false,
            errors: Errors::None,
            dodge: 0.0,
            points: Vec::new(),
        }
    }
    pub(crate) fn line(mut self, line: Line) -> Self {
        self.line = line;
        self
    }
    pub(crate) fn marker(mut self, marker: Marker) -> Self {
        self.marker = Some(marker);
        self
    }
    pub(crate) fn hollow(mut self, hollow: bool) -> Self {
        self.hollow = hollow;
        self
    }
    pub(crate) fn errors(mut self, errors: Errors) -> Self {
        self.errors = errors;
        self
    }
    pub(crate) fn dodge(mut self, dodge: f64) -> Self {
        self.dodge = dodge;
        self
    }
    pub(crate) fn points(mut self, points: Vec<Pt>) -> Self {
        self.points = points;
        self
    }
}

/// A shaded stretch of a panel, behind the data, across the whole other axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shade {
    /// Abscissae from the first value to the second.
    X(f64, f64),
    /// Ordinates from the first value to the second.
    Y(f64, f64),
}

/// One set of axes.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Text in the panel's top left corner ("α = 0.8"), for small multiples.
    pub label: Option<String>,
    /// Axis titles.
    pub x_label: String,
    /// Axis titles.
    pub y_label: String,
    /// Axis ranges.
    pub x_range: (f64, f64),
    /// Axis ranges.
    pub y_range: (f64, f64),
    /// Logarithmic y axis.
    pub y_log: bool,
    /// What is drawn, in order (later on top).
    pub series: Vec<Series>,
    /// Stretches shaded in light grey behind everything (a fit window).
    pub shade: Vec<Shade>,
}

/// A figure: one panel, or small multiples sharing a legend.
#[derive(Debug, Clone)]
pub struct Figure {
    /// File stem (`fig1_temperature` -> `fig1_temperature.png`).
    pub file: &'static str,
    /// A short title above the panels (no figure number: that is the
    /// caption's).
    pub title: String,
    /// Lines of text at the head of the legend (parameters every series shares).
    pub notes: Vec<String>,
    /// The panels, row by row.
    pub panels: Vec<Panel>,
}

impl Figure {
    /// The legend: every labelled series once (the first with its label).
    pub fn legend(&self) -> Vec<&Series> {
        let mut out: Vec<&Series> = Vec::new();
        for s in self.panels.iter().flat_map(|p| &p.series) {
            if let Some(l) = &s.label
                && !out.iter().any(|o| o.label.as_ref() == Some(l))
            {
                out.push(s);
            }
        }
        // Measurements first, then theory and notes on symbols.
        out.sort_by_key(|s| s.marker.is_none() || s.color == INK);
        out
    }
}

/// A colour-blind-safe palette (Okabe and Ito), then greys.
pub(crate) const PALETTE: [Rgb; 8] = [
    Rgb(0, 114, 178),
    Rgb(213, 94, 0),
    Rgb(0, 158, 115),
    Rgb(204, 121, 167),
    Rgb(230, 159, 0),
    Rgb(86, 180, 233),
    Rgb(120, 94, 60),
    Rgb(150, 150, 150),
];
/// The fill of a [`Shade`] (and of its legend sample).
pub(crate) const SHADE: Rgb = Rgb(226, 226, 226);
/// Text, theory lines and frames.
pub(crate) const INK: Rgb = Rgb(25, 25, 25);

pub(crate) fn color(k: usize) -> Rgb {
    PALETTE[k % PALETTE.len()]
}
