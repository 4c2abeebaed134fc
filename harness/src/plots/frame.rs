//! What every figure shares: the [`Figure`] trait, [`render`] to SVG and PNG, the
//! embedded font, the colors, the legend and lines.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

/// A figure failed to draw or to be written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("plot {figure}: {message}")]
pub struct PlotError {
    /// File stem.
    pub figure: String,
    /// Why.
    pub message: String,
}

pub(super) type Draw = Result<(), String>;

pub(super) fn pe<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> String {
    e.to_string()
}

pub(super) const FONT: &str = "sans-serif";

/// The legend of every figure: framed, on a translucent white box.
pub(super) fn legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<(), String>
where
    DB: DrawingBackend + 'a,
    CT: CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(position)
        .label_font((FONT, 12))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(pe)
}

/// Registers the embedded font once per process.
fn ensure_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // DejaVu's files are valid fonts; a failure would only lose text, not the plot.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
    });
}

/// Colors of the paper's figures.
pub mod color {
    use plotters::style::RGBColor;
    /// Red (LQR full range, assisted shortest).
    pub const RED: RGBColor = RGBColor(214, 39, 40);
    /// Blue (limited LQR, distribution B).
    pub const BLUE: RGBColor = RGBColor(31, 119, 180);
    /// Green (longest horizon, distribution A).
    pub const GREEN: RGBColor = RGBColor(44, 160, 44);
    /// Orange (edge).
    pub const ORANGE: RGBColor = RGBColor(255, 127, 14);
    /// Magenta (gradual shift).
    pub const MAGENTA: RGBColor = RGBColor(200, 30, 160);
    /// Cyan (predicted path, MPC).
    pub const CYAN: RGBColor = RGBColor(23, 190, 207);
    /// Gray (reference, outages, constraint box).
    pub const GRAY: RGBColor = RGBColor(140, 140, 140);
    /// Purple.
    pub const PURPLE: RGBColor = RGBColor(148, 103, 189);
}

/// Something that can be drawn on any plotters backend.
pub trait Figure {
    /// Pixel size.
    fn size(&self) -> (u32, u32);
    /// Draws on `root`.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Draw;
}

/// Writes `dir/stem.svg` and `dir/stem.png`.
pub fn render<F: Figure>(figure: &F, dir: &Path, stem: &str) -> Result<(), PlotError> {
    ensure_font();
    let err = |message: String| PlotError {
        figure: stem.to_string(),
        message,
    };
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = SVGBackend::new(&svg, figure.size()).into_drawing_area();
        figure.draw(&root).map_err(err)?;
        root.present().map_err(|e| err(pe(e)))?;
    }
    let png = dir.join(format!("{stem}.png"));
    {
        let root = BitMapBackend::new(&png, figure.size()).into_drawing_area();
        figure.draw(&root).map_err(err)?;
        root.present().map_err(|e| err(pe(e)))?;
    }
    Ok(())
}

/// A solid or dashed line of `points`, with a legend entry when labelled.
pub(super) fn draw_line<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    points: Vec<(f64, f64)>,
    color: RGBColor,
    width: u32,
    dashed: bool,
    label: Option<&str>,
) -> Draw {
    let style = ShapeStyle::from(&color).stroke_width(width);
    let anno = if dashed {
        chart
            .draw_series(DashedLineSeries::new(points, 6, 4, style))
            .map_err(pe)?
    } else {
        chart
            .draw_series(LineSeries::new(points, style))
            .map_err(pe)?
    };
    if let Some(label) = label {
        anno.label(label.to_string())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    }
    Ok(())
}
