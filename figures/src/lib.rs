//! The paper's Figs. 1-6 from granflux's public tables, and the k-spectrum
//! of a sweep that samples every small wavevector (c and nu~ against k~^2
//! with their k -> 0 limits), as PNG, SVG and PDF sized for a journal
//! column.
//!
//! Input is the Parquet tables `granflux pull` writes (`points`,
//! `correlations`, `extrapolations`, `timeseries`, `runs`, `shells`), as Arrow record
//! batches or Parquet bytes ([`Tables`]); columns are read by name, so a
//! table with more columns, or integers signed instead of unsigned, reads
//! the same. [`paper_figures`] turns them into [`Figure`]s (plain data:
//! panels, series, legend entries), and [`encode`] draws one in a
//! [`Format`] at a [`Size`]. Nothing here touches the file system, a
//! database or the network: the caller reads the tables and writes the bytes.
//!
//! ```
//! use std::sync::Arc;
//! use arrow::array::{ArrayRef, Float64Array, Int64Array, StringArray, RecordBatch};
//! use granflux_figures::{Choice, Format, Size, Tables, encode, paper_figures};
//!
//! // One group (MD, alpha = 0.8) extrapolated to N -> infinity: Fig. 6.
//! let batch = RecordBatch::try_from_iter([
//!     ("group_key", Arc::new(StringArray::from(vec!["engine=md alpha=0.8"])) as ArrayRef),
//!     ("alpha", Arc::new(Float64Array::from(vec![0.8]))),
//!     ("c_inf", Arc::new(Float64Array::from(vec![1.1]))),
//!     ("c_inf_err", Arc::new(Float64Array::from(vec![0.05]))),
//!     ("max_n_over_n_critical", Arc::new(Float64Array::from(vec![0.4]))),
//!     ("nu_tilde_inf", Arc::new(Float64Array::from(vec![None::<f64>]))),
//!     ("nu_tilde_inf_err", Arc::new(Float64Array::from(vec![None::<f64>]))),
//!     ("nu_tilde_slope", Arc::new(Float64Array::from(vec![None::<f64>]))),
//!     ("nu_tilde_prime_inf", Arc::new(Float64Array::from(vec![None::<f64>]))),
//!     ("nu_tilde_prime_inf_err", Arc::new(Float64Array::from(vec![None::<f64>]))),
//!     ("nu_tilde_prime_slope", Arc::new(Float64Array::from(vec![None::<f64>]))),
//!     ("n_points", Arc::new(Int64Array::from(vec![2]))),
//! ])
//! .unwrap();
//! let mut tables = Tables::new();
//! tables.add("extrapolations", batch).unwrap();
//! let figures = paper_figures(&tables, &Choice::default()).unwrap();
//! let fig6 = figures.iter().find(|(name, _)| *name == "fig6").unwrap().1.as_ref().unwrap();
//! let pdf = encode(fig6, Format::Pdf, Size::Single).unwrap();
//! assert!(pdf.starts_with(b"%PDF"));
//! ```

#![warn(missing_docs)]

mod data;
mod kspectrum;
mod output;
mod paper;
mod plot;
mod render;

pub use data::{TABLE_NAMES, Tables};
pub use output::{Format, PNG_DPI, encode};
pub use paper::Skip;
pub use plot::{Errors, Figure, Line, Marker, Panel, Pt, Rgb, Series, Shade};
pub use render::{Size, plain, to_svg};

/// Errors of reading the tables and drawing the figures.
#[derive(Debug, thiserror::Error)]
pub enum FiguresError {
    /// A table lacks a column the figures read.
    #[error("table {table}: no column {column:?}")]
    MissingColumn {
        /// The table.
        table: String,
        /// The column.
        column: String,
    },
    /// A column has a type the figures cannot read as what they need.
    #[error("table {table}, column {column:?}: expected {expected}, found {found}")]
    ColumnType {
        /// The table.
        table: String,
        /// The column.
        column: String,
        /// The Arrow type found.
        found: String,
        /// What was expected.
        expected: &'static str,
    },
    /// A table name that is not one of [`TABLE_NAMES`].
    #[error("table {name:?}: not a table the figures read (one of {})", TABLE_NAMES.join(", "))]
    UnknownTable {
        /// The name given.
        name: String,
    },
    /// A table of an older column layout (schema version below 3: the
    /// paper's route under the plain names), whose numbers would be read
    /// as the wrong route.
    #[error(
        "{origin}: table {table} of schema version {version}, an older column layout (the plain nu_tilde and c \
         held the paper's route); pull the tables again with this granflux"
    )]
    OldLayout {
        /// The file or stream.
        origin: String,
        /// The table.
        table: String,
        /// Its `granflux.schema_version`.
        version: String,
    },
    /// Parquet bytes without `granflux.table` metadata.
    #[error("{origin}: not a granflux table (no granflux.table in its metadata)")]
    NotATable {
        /// The file or stream.
        origin: String,
    },
    /// Parquet bytes that do not read.
    #[error("{origin}: {message}")]
    Parquet {
        /// The file or stream.
        origin: String,
        /// The reader's message.
        message: String,
    },
    /// `--alpha` names an alpha no point has.
    #[error("--alpha {alpha}: no stored point has this alpha (stored: {stored})")]
    NoSuchAlpha {
        /// The alpha asked for.
        alpha: f64,
        /// The alphas stored.
        stored: String,
    },
    /// `--n` names an N no point has.
    #[error("--n {n}: no stored point has this N (stored: {stored})")]
    NoSuchN {
        /// The N asked for.
        n: usize,
        /// The N stored.
        stored: String,
    },
    /// The embedded font does not load (a broken build).
    #[error("the embedded font (assets/fonts/DejaVuSans.ttf) does not load")]
    Font,
    /// Drawing failed.
    #[error("drawing: {0}")]
    Draw(String),
    /// Converting the SVG to PNG or PDF failed.
    #[error("{figure}: converting the drawing: {message}")]
    Convert {
        /// The figure's file stem.
        figure: String,
        /// The converter's message.
        message: String,
    },
}

impl FiguresError {
    /// Whether the error is the user's input (an option naming nothing
    /// stored, a file that is not a table), not a fault of the program.
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, FiguresError::Font | FiguresError::Draw(_) | FiguresError::Convert { .. })
    }
}

/// What to draw Figs. 1-3 at; by default the paper's alpha = 0.8 and
/// N = 1000 when stored, else the (alpha, N) with the most variants.
#[derive(Debug, Clone, Default)]
pub struct Choice {
    /// Restitution coefficient of Figs. 1-3.
    pub alpha: Option<f64>,
    /// N of Figs. 1 and 2.
    pub n: Option<usize>,
    /// Cutoff in k~^2 of the k-spectrum's k -> 0 fit (default
    /// `granflux_analysis::kspectrum::DEFAULT_K2_MAX`).
    pub k2_max: Option<f64>,
}

/// One figure's name (`fig1`..`fig6`, `k_spectrum`) and the figure or why
/// it was skipped.
pub type Drawn = (&'static str, Result<Figure, Skip>);

/// The six figures and the k-spectrum, each drawn or skipped with the
/// reason, named `fig1`..`fig6` and `k_spectrum` in order.
pub fn paper_figures(tables: &Tables, choice: &Choice) -> Result<Vec<Drawn>, FiguresError> {
    let data = data::Data::from_tables(tables)?;
    let focus = paper::focus(&data.points, choice.alpha, choice.n)?;
    let mut out: Vec<(&'static str, Result<Figure, Skip>)> = Vec::new();
    match focus {
        Some(pair) => {
            out.push(("fig1", paper::fig1(&data, pair)));
            out.push(("fig2", paper::fig2(&data, pair)));
            out.push(("fig3", paper::fig3(&data, pair.0)));
        }
        None => {
            for name in ["fig1", "fig2", "fig3"] {
                out.push((name, Err("no stored points".into())));
            }
        }
    }
    out.push(("fig4", paper::fig_size(&data, paper::SizeQuantity::NuTilde)));
    out.push(("fig5", paper::fig_size(&data, paper::SizeQuantity::NuTildePrime)));
    out.push(("fig6", paper::fig6(&data)));
    let k2_max = choice.k2_max.unwrap_or(granflux_analysis::kspectrum::DEFAULT_K2_MAX);
    out.push((kspectrum::FILE, kspectrum::k_spectrum(&data, k2_max)));
    Ok(out)
}
