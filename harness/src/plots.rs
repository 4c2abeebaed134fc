//! Figures, each written as SVG and PNG with plotters. Text is drawn with DejaVu Sans
//! embedded in the binary (the `dejavu` crate), so a machine without fonts renders the
//! same PNGs.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::example::Path2;
use crate::sim::RunResult;
use crate::stats::BoxSummary;

/// A figure failed to draw or to be written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("plot {figure}: {message}")]
pub struct PlotError {
    /// File stem.
    pub figure: String,
    /// Why.
    pub message: String,
}

type Draw = Result<(), String>;

fn pe<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> String {
    e.to_string()
}

const FONT: &str = "sans-serif";

/// The legend of every figure: framed, on a translucent white box.
fn legend<'a, DB, CT>(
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

/// One line of a time plot.
#[derive(Debug, Clone)]
pub struct TimeLine<'a> {
    /// The run.
    pub run: &'a RunResult,
    /// Legend.
    pub label: String,
    /// Color.
    pub color: RGBColor,
    /// Dashed.
    pub dashed: bool,
}

/// One panel of Fig. 5: ball position against time.
#[derive(Debug, Clone)]
pub struct TimePanel<'a> {
    /// Title, e.g. "I".
    pub title: String,
    /// Lines.
    pub lines: Vec<TimeLine<'a>>,
    /// Shaded intervals (connection loss), s.
    pub shaded: Vec<(f64, f64)>,
}

/// Fig. 5: panels of x1(t) with the reference and the +-bound lines.
#[derive(Debug, Clone)]
pub struct Fig5<'a> {
    /// Panels, top to bottom.
    pub panels: Vec<TimePanel<'a>>,
    /// The constraint on x1 (0.55).
    pub bound: f64,
    /// The y axis's half-height; `None`: 1.3 times `bound`. Lines beyond it are cut.
    pub y_max: Option<f64>,
}

fn draw_line<DB: DrawingBackend>(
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

impl Figure for Fig5<'_> {
    fn size(&self) -> (u32, u32) {
        (1000, 300 * self.panels.len().max(1) as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Draw {
        root.fill(&WHITE).map_err(pe)?;
        let areas = root.split_evenly((self.panels.len().max(1), 1));
        for (panel, area) in self.panels.iter().zip(areas) {
            let t_end = panel
                .lines
                .iter()
                .filter_map(|l| l.run.rows.last().map(|r| r.t_s))
                .fold(1.0, f64::max);
            let y = self.y_max.unwrap_or(self.bound * 1.3);
            let mut chart = ChartBuilder::on(&area)
                .caption(&panel.title, (FONT, 18))
                .margin(8)
                .x_label_area_size(32)
                .y_label_area_size(56)
                .build_cartesian_2d(0.0..t_end, -y..y)
                .map_err(pe)?;
            chart
                .configure_mesh()
                .x_desc("t (s)")
                .y_desc("ball position x1 (m)")
                .y_label_formatter(&|y| crate::text::num(*y, 1))
                .x_label_formatter(&|x| crate::text::num(*x, 0))
                .label_style((FONT, 12))
                .light_line_style(WHITE.mix(0.0))
                .draw()
                .map_err(pe)?;
            for &(a, b) in &panel.shaded {
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(a, -y), (b.min(t_end), y)],
                        color::GRAY.mix(0.25).filled(),
                    )))
                    .map_err(pe)?;
            }
            for bound in [self.bound, -self.bound] {
                draw_line(
                    &mut chart,
                    vec![(0.0, bound), (t_end, bound)],
                    BLACK,
                    1,
                    false,
                    None,
                )?;
            }
            if let Some(first) = panel.lines.first() {
                let reference: Vec<(f64, f64)> =
                    first.run.rows.iter().map(|r| (r.t_s, r.r)).collect();
                draw_line(
                    &mut chart,
                    reference,
                    color::GRAY,
                    1,
                    true,
                    Some("reference"),
                )?;
            }
            let count = panel.lines.len();
            for (i, line) in panel.lines.iter().enumerate() {
                let pts: Vec<(f64, f64)> = line.run.rows.iter().map(|r| (r.t_s, r.x[0])).collect();
                // Earlier lines wider, so that a later one drawn on top leaves them visible.
                let width = 2 + u32::try_from(count - 1 - i).unwrap_or(0);
                draw_line(
                    &mut chart,
                    pts,
                    line.color,
                    width,
                    line.dashed,
                    Some(&line.label),
                )?;
            }
            legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
        }
        Ok(())
    }
}

/// Fig. 6: box plots of the execution time per horizon (1.5 IQR whiskers, no outliers).
#[derive(Debug, Clone)]
pub struct Fig6 {
    /// Per horizon.
    pub boxes: Vec<(u32, BoxSummary)>,
    /// Subtitle.
    pub subtitle: String,
}

impl Figure for Fig6 {
    fn size(&self) -> (u32, u32) {
        (1000, 420)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Draw {
        root.fill(&WHITE).map_err(pe)?;
        let (lo, hi) = self
            .boxes
            .iter()
            .fold((u32::MAX, 0), |(a, b), (h, _)| (a.min(*h), b.max(*h)));
        let (lo, hi) = if self.boxes.is_empty() {
            (1, 2)
        } else {
            (lo, hi)
        };
        let y_max = self
            .boxes
            .iter()
            .map(|(_, b)| b.whisker_high)
            .fold(1.0, f64::max)
            * 1.1;
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!("Fig. 6: execution time per horizon ({})", self.subtitle),
                (FONT, 16),
            )
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d((f64::from(lo) - 0.7)..(f64::from(hi) + 0.7), 0.0..y_max)
            .map_err(pe)?;
        chart
            .configure_mesh()
            .x_desc("horizon N")
            .y_desc("execution time (ms)")
            .x_labels((hi - lo + 1) as usize)
            .x_label_formatter(&|x| format!("{}", x.round() as i64))
            .y_label_formatter(&|y| crate::text::num(*y, 0))
            .label_style((FONT, 12))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(pe)?;
        for (h, b) in &self.boxes {
            let x = f64::from(*h);
            let w = 0.3;
            let line = ShapeStyle::from(&BLACK).stroke_width(1);
            chart
                .draw_series([
                    Rectangle::new(
                        [(x - w, b.q1), (x + w, b.q3)],
                        color::BLUE.mix(0.35).filled(),
                    ),
                    Rectangle::new([(x - w, b.q1), (x + w, b.q3)], line),
                ])
                .map_err(pe)?;
            chart
                .draw_series([
                    PathElement::new(
                        vec![(x - w, b.median), (x + w, b.median)],
                        line.stroke_width(2),
                    ),
                    PathElement::new(vec![(x, b.q3), (x, b.whisker_high)], line),
                    PathElement::new(vec![(x, b.q1), (x, b.whisker_low)], line),
                    PathElement::new(
                        vec![(x - w / 2.0, b.whisker_high), (x + w / 2.0, b.whisker_high)],
                        line,
                    ),
                    PathElement::new(
                        vec![(x - w / 2.0, b.whisker_low), (x + w / 2.0, b.whisker_low)],
                        line,
                    ),
                ])
                .map_err(pe)?;
        }
        Ok(())
    }
}

/// One histogram panel of Fig. 7.
#[derive(Debug, Clone)]
pub struct Histogram {
    /// Title.
    pub title: String,
    /// Bin start, ms.
    pub start: f64,
    /// Bin width, ms.
    pub width: f64,
    /// Bins.
    pub bins: usize,
    /// Series `(values, color, label)`; bars are fractions of all values of the panel.
    pub series: Vec<(Vec<f64>, RGBColor, String)>,
    /// A vertical marker (the period), ms.
    pub marker_ms: Option<f64>,
}

/// Fig. 7: latency histograms side by side.
#[derive(Debug, Clone)]
pub struct Fig7 {
    /// Panels.
    pub panels: Vec<Histogram>,
}

impl Figure for Fig7 {
    fn size(&self) -> (u32, u32) {
        (1000, 400)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Draw {
        root.fill(&WHITE).map_err(pe)?;
        let areas = root.split_evenly((1, self.panels.len().max(1)));
        for (panel, area) in self.panels.iter().zip(areas) {
            // Fractions of all values in the panel, so that two modes drawn side by side
            // show their relative weight.
            let total: usize = panel.series.iter().map(|(v, _, _)| v.len()).sum();
            let hists: Vec<Vec<f64>> = panel
                .series
                .iter()
                .map(|(v, _, _)| {
                    let scale = v.len() as f64 / total.max(1) as f64;
                    crate::stats::histogram(v, panel.start, panel.width, panel.bins)
                        .into_iter()
                        .map(|f| f * scale)
                        .collect()
                })
                .collect();
            let y_max = hists.iter().flatten().copied().fold(0.01, f64::max) * 1.15;
            let x_end = panel.start + panel.width * panel.bins as f64;
            let mut chart = ChartBuilder::on(&area)
                .caption(&panel.title, (FONT, 15))
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(52)
                .build_cartesian_2d(panel.start..x_end, 0.0..y_max)
                .map_err(pe)?;
            chart
                .configure_mesh()
                .x_desc("network delay (ms)")
                .y_desc("fraction of invocations")
                .y_label_formatter(&|y| format!("{:.0}%", y * 100.0))
                .label_style((FONT, 12))
                .draw()
                .map_err(pe)?;
            for (hist, (_, c, label)) in hists.iter().zip(&panel.series) {
                let c = *c;
                chart
                    .draw_series(hist.iter().enumerate().filter(|(_, f)| **f > 0.0).map(
                        |(i, f)| {
                            let x0 = panel.start + panel.width * i as f64;
                            Rectangle::new(
                                [(x0, 0.0), (x0 + panel.width * 0.9, *f)],
                                c.mix(0.8).filled(),
                            )
                        },
                    ))
                    .map_err(pe)?
                    .label(label.clone())
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.filled())
                    });
            }
            if let Some(m) = panel.marker_ms {
                draw_line(
                    &mut chart,
                    vec![(m, 0.0), (m, y_max)],
                    BLACK,
                    1,
                    true,
                    Some("sample period"),
                )?;
            }
            legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        }
        Ok(())
    }
}

/// A trajectory with its style.
#[derive(Debug, Clone)]
pub struct PlotPath {
    /// The points.
    pub path: Path2,
    /// Color.
    pub color: RGBColor,
    /// Dashed.
    pub dashed: bool,
    /// Line width, px.
    pub width: u32,
}

/// A state-plane figure: constraint box, terminal set, trajectories.
#[derive(Debug, Clone)]
pub struct PhasePlane {
    /// Title.
    pub title: String,
    /// State bounds.
    pub bounds: ([f64; 2], [f64; 2]),
    /// Terminal set vertices.
    pub terminal: Vec<[f64; 2]>,
    /// Trajectories.
    pub paths: Vec<PlotPath>,
    /// Marked points with labels.
    pub points: Vec<([f64; 2], String)>,
}

impl Figure for PhasePlane {
    fn size(&self) -> (u32, u32) {
        (1000, 560)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Draw {
        root.fill(&WHITE).map_err(pe)?;
        let ([x0, y0], [x1, y1]) = self.bounds;
        let mut xr = (x0, x1);
        let mut yr = (y0, y1);
        for p in &self.paths {
            for q in &p.path.points {
                xr = (xr.0.min(q[0]), xr.1.max(q[0]));
                yr = (yr.0.min(q[1]), yr.1.max(q[1]));
            }
        }
        let (mx, my) = (0.05 * (xr.1 - xr.0), 0.08 * (yr.1 - yr.0));
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FONT, 15))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d((xr.0 - mx)..(xr.1 + mx), (yr.0 - my)..(yr.1 + my))
            .map_err(pe)?;
        chart
            .configure_mesh()
            .x_desc("x1")
            .y_desc("x2")
            .x_label_formatter(&|x| crate::text::num(*x, 1))
            .y_label_formatter(&|y| crate::text::num(*y, 2))
            .label_style((FONT, 12))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(pe)?;
        chart
            .draw_series([
                Rectangle::new([(x0, y0), (x1, y1)], color::GRAY.mix(0.12).filled()),
                Rectangle::new(
                    [(x0, y0), (x1, y1)],
                    ShapeStyle::from(&color::GRAY).stroke_width(1),
                ),
            ])
            .map_err(pe)?
            .label("state constraints")
            .legend(|(x, y)| {
                Rectangle::new([(x, y - 5), (x + 14, y + 5)], color::GRAY.mix(0.3).filled())
            });
        if self.terminal.len() >= 3 {
            let poly: Vec<(f64, f64)> = self.terminal.iter().map(|p| (p[0], p[1])).collect();
            let mut closed = poly.clone();
            closed.push(poly[0]);
            chart
                .draw_series([Polygon::new(poly, color::GRAY.mix(0.45).filled())])
                .map_err(pe)?
                .label("terminal set")
                .legend(|(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 14, y + 5)], color::GRAY.mix(0.6).filled())
                });
            chart
                .draw_series([PathElement::new(
                    closed,
                    ShapeStyle::from(&BLACK).stroke_width(1),
                )])
                .map_err(pe)?;
        }
        for p in &self.paths {
            let path = &p.path;
            let pts: Vec<(f64, f64)> = path.points.iter().map(|p| (p[0], p[1])).collect();
            draw_line(
                &mut chart,
                pts.clone(),
                p.color,
                p.width,
                p.dashed,
                Some(&path.label),
            )?;
            let c = p.color;
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 2, c.filled())))
                .map_err(pe)?;
            if path.ended_infeasible {
                if let Some(&last) = pts.last() {
                    chart
                        .draw_series([Cross::new(last, 7, ShapeStyle::from(&c).stroke_width(3))])
                        .map_err(pe)?;
                }
            }
        }
        for (p, label) in &self.points {
            chart
                .draw_series([EmptyElement::at((p[0], p[1]))
                    + Circle::new((0, 0), 5, BLACK.filled())
                    + Text::new(label.clone(), (8, -16), (FONT, 14))])
                .map_err(pe)?;
        }
        legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
        Ok(())
    }
}

/// Points `(x, mean, ci95)` of one sweep panel.
pub type SweepSeries = Vec<(f64, f64, f64)>;

/// Two panels of a sweep: a metric's mean with its 95% interval against the parameter.
#[derive(Debug, Clone)]
pub struct SweepPlot {
    /// Parameter name.
    pub parameter: String,
    /// Categories (parameter values as text) when not numeric.
    pub labels: Vec<String>,
    /// `(metric name, [(x, mean, ci95)])` per panel.
    pub panels: Vec<(String, SweepSeries)>,
}

impl Figure for SweepPlot {
    fn size(&self) -> (u32, u32) {
        (1000, 360 * self.panels.len().max(1) as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Draw {
        root.fill(&WHITE).map_err(pe)?;
        let areas = root.split_evenly((self.panels.len().max(1), 1));
        for ((metric, pts), area) in self.panels.iter().zip(areas) {
            let xs = pts.iter().map(|p| p.0);
            let (xa, xb) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x), b.max(x))
            });
            let (xa, xb) = if xa.is_finite() { (xa, xb) } else { (0.0, 1.0) };
            let pad = ((xb - xa) * 0.05).max(0.5);
            let (ya, yb) = pts
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                    (a.min(p.1 - p.2), b.max(p.1 + p.2))
                });
            let (ya, yb) = if ya.is_finite() { (ya, yb) } else { (0.0, 1.0) };
            let ypad = ((yb - ya) * 0.1).max(1e-3);
            let labels = self.labels.clone();
            let mut chart = ChartBuilder::on(&area)
                .caption(format!("{metric} against {}", self.parameter), (FONT, 15))
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(60)
                .build_cartesian_2d((xa - pad)..(xb + pad), (ya - ypad)..(yb + ypad))
                .map_err(pe)?;
            let formatter = move |x: &f64| {
                if labels.is_empty() {
                    format!("{x}")
                } else {
                    let i = x.round();
                    if (x - i).abs() < 1e-6 && i >= 0.0 {
                        labels.get(i as usize).cloned().unwrap_or_default()
                    } else {
                        String::new()
                    }
                }
            };
            chart
                .configure_mesh()
                .x_desc(self.parameter.as_str())
                .y_desc(metric.as_str())
                .x_label_formatter(&formatter)
                .label_style((FONT, 12))
                .draw()
                .map_err(pe)?;
            let line: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.1)).collect();
            draw_line(&mut chart, line, color::BLUE, 2, false, None)?;
            chart
                .draw_series(pts.iter().map(|&(x, m, ci)| {
                    PathElement::new(
                        vec![(x, m - ci), (x, m + ci)],
                        ShapeStyle::from(&color::BLUE).stroke_width(2),
                    )
                }))
                .map_err(pe)?;
            chart
                .draw_series(
                    pts.iter()
                        .map(|&(x, m, _)| Circle::new((x, m), 4, color::BLUE.filled())),
                )
                .map_err(pe)?;
        }
        Ok(())
    }
}

/// One panel of a sweep over seeds alone: a metric's values over the seeds.
#[derive(Debug, Clone)]
pub struct Distribution {
    /// Metric name (the panel's title and x axis).
    pub metric: String,
    /// One value per seed.
    pub values: Vec<f64>,
}

/// A sweep over seeds alone: per metric, the histogram of its values over the seeds,
/// with the mean (a line) and its 95% confidence interval (a band) marked.
#[derive(Debug, Clone)]
pub struct SeedSweepPlot {
    /// The scenario swept.
    pub scenario: String,
    /// Panels, two per row.
    pub panels: Vec<Distribution>,
}

impl SeedSweepPlot {
    fn rows(&self) -> usize {
        self.panels.len().div_ceil(2).max(1)
    }
}

/// Bins of a histogram of `values`: `(start, width, count)`, about the square root of
/// their number (5 to 30), spanning them all; one bin around a constant.
pub fn bins(values: &[f64]) -> (f64, f64, usize) {
    let (lo, hi) = values
        .iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0, 1);
    }
    if hi - lo <= 1e-12 * lo.abs().max(1.0) {
        let width = (lo.abs() * 0.1).max(1.0);
        return (lo - width / 2.0, width, 1);
    }
    let count = ((values.len() as f64).sqrt().ceil() as usize).clamp(5, 30);
    // A little wider than the span, so that the largest value falls in the last bin.
    let width = (hi - lo) / count as f64 * (1.0 + 1e-9);
    (lo, width, count)
}

impl Figure for SeedSweepPlot {
    fn size(&self) -> (u32, u32) {
        (1000, 320 * self.rows() as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Draw {
        root.fill(&WHITE).map_err(pe)?;
        let areas = root.split_evenly((self.rows(), 2));
        for (panel, area) in self.panels.iter().zip(areas) {
            let values: Vec<f64> = panel
                .values
                .iter()
                .copied()
                .filter(|v| v.is_finite())
                .collect();
            let stats = crate::stats::mean_ci(&values);
            let (start, width, count) = bins(&values);
            let n = values.len();
            let counts: Vec<f64> = crate::stats::histogram(&values, start, width, count)
                .into_iter()
                .map(|f| f * n as f64)
                .collect();
            let end = start + width * count as f64;
            // Room above the bars for the legend.
            let y_max = counts.iter().copied().fold(1.0, f64::max) * 1.5;
            // Enough decimals to tell the x labels apart.
            let decimals = (-(width * count as f64 / 5.0).log10())
                .ceil()
                .clamp(0.0, 9.0) as usize;
            let mut chart = ChartBuilder::on(&area)
                .caption(
                    format!(
                        "{}: {}, {n} seeds, mean {} +- {}",
                        panel.metric,
                        self.scenario,
                        crate::text::num(stats.mean, 4),
                        crate::text::num(stats.ci95, 4)
                    ),
                    (FONT, 14),
                )
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(48)
                .build_cartesian_2d(start..end, 0.0..y_max)
                .map_err(pe)?;
            chart
                .configure_mesh()
                .x_desc(panel.metric.as_str())
                .y_desc("seeds")
                .x_labels(6)
                .x_label_formatter(&|x| crate::text::num(*x, decimals))
                .y_label_formatter(&|y| crate::text::num(*y, 0))
                .label_style((FONT, 12))
                .light_line_style(WHITE.mix(0.0))
                .draw()
                .map_err(pe)?;
            chart
                .draw_series(
                    counts
                        .iter()
                        .enumerate()
                        .filter(|(_, c)| **c > 0.0)
                        .map(|(i, c)| {
                            let x0 = start + width * i as f64;
                            Rectangle::new(
                                [(x0, 0.0), (x0 + width * 0.92, *c)],
                                color::BLUE.mix(0.75).filled(),
                            )
                        }),
                )
                .map_err(pe)?
                .label("seeds per bin")
                .legend(|(x, y)| {
                    Rectangle::new(
                        [(x, y - 5), (x + 14, y + 5)],
                        color::BLUE.mix(0.75).filled(),
                    )
                });
            let (ci_lo, ci_hi) = (stats.mean - stats.ci95, stats.mean + stats.ci95);
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(ci_lo.max(start), 0.0), (ci_hi.min(end), y_max)],
                    color::ORANGE.mix(0.45).filled(),
                )))
                .map_err(pe)?
                .label("95% interval of the mean")
                .legend(|(x, y)| {
                    Rectangle::new(
                        [(x, y - 5), (x + 14, y + 5)],
                        color::ORANGE.mix(0.45).filled(),
                    )
                });
            draw_line(
                &mut chart,
                vec![(stats.mean, 0.0), (stats.mean, y_max)],
                color::RED,
                2,
                false,
                Some("mean"),
            )?;
            legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_span_every_value() {
        let values: Vec<f64> = (0..100).map(|i| f64::from(i) * 0.37 - 4.0).collect();
        let (start, width, count) = bins(&values);
        assert_eq!(count, 10);
        let counts = crate::stats::histogram(&values, start, width, count);
        assert!(
            (counts.iter().sum::<f64>() - 1.0).abs() < 1e-12,
            "{counts:?}"
        );
        let (start, width, count) = bins(&[3.0; 20]);
        assert_eq!(count, 1);
        assert_eq!(
            crate::stats::histogram(&[3.0; 20], start, width, count),
            [1.0]
        );
        assert_eq!(bins(&[]).2, 1);
    }
}
