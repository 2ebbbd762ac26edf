//! One figure in one format: the SVG from `render`, rasterised to PNG by
//! resvg or converted to PDF by svg2pdf, both from the same parsed tree
//! with the embedded font, so the three files show the same drawing.

use std::sync::Arc;

use resvg::{tiny_skia, usvg};

use crate::FiguresError;
use crate::plot::Figure;
use crate::render::{FONT, FONT_FAMILY, Size, to_svg};

/// Resolution of the PNG files.
pub const PNG_DPI: f32 = 300.0;
/// usvg's unit: CSS pixels, 96 per inch.
const CSS_DPI: f32 = 96.0;

/// An output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// A raster image at [`PNG_DPI`].
    Png,
    /// Vector, text as text.
    Svg,
    /// Vector, one page the size of the figure, the font embedded (subset).
    Pdf,
}

impl Format {
    /// The file extension.
    pub fn ext(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Svg => "svg",
            Format::Pdf => "pdf",
        }
    }
}

fn tree(svg: &str, figure: &str) -> Result<usvg::Tree, FiguresError> {
    let mut fonts = usvg::fontdb::Database::new();
    fonts.load_font_data(FONT.to_vec());
    fonts.set_sans_serif_family(FONT_FAMILY);
    let options =
        usvg::Options { font_family: FONT_FAMILY.to_string(), fontdb: Arc::new(fonts), ..usvg::Options::default() };
    usvg::Tree::from_str(svg, &options)
        .map_err(|e| FiguresError::Convert { figure: figure.to_string(), message: e.to_string() })
}

/// The figure's bytes in `format`, `size` wide.
pub fn encode(figure: &Figure, format: Format, size: Size) -> Result<Vec<u8>, FiguresError> {
    let svg = to_svg(figure, size)?;
    let convert = |message: String| FiguresError::Convert { figure: figure.file.to_string(), message };
    match format {
        Format::Svg => Ok(svg.into_bytes()),
        Format::Png => {
            let tree = tree(&svg, figure.file)?;
            let scale = PNG_DPI / CSS_DPI;
            let (w, h) = (tree.size().width() * scale, tree.size().height() * scale);
            let mut pixmap = tiny_skia::Pixmap::new(w.ceil() as u32, h.ceil() as u32)
                .ok_or_else(|| convert(format!("a {w} x {h} pixel image cannot be made")))?;
            pixmap.fill(tiny_skia::Color::WHITE);
            resvg::render(&tree, tiny_skia::Transform::from_scale(scale, scale), &mut pixmap.as_mut());
            pixmap.encode_png().map_err(|e| convert(e.to_string()))
        }
        Format::Pdf => {
            let tree = tree(&svg, figure.file)?;
            let page = svg2pdf::PageOptions { dpi: CSS_DPI };
            svg2pdf::to_pdf(&tree, svg2pdf::ConversionOptions::default(), page).map_err(|e| convert(e.to_string()))
        }
    }
}
