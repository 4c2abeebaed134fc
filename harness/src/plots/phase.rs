//! The section IV.E example's phase planes: paths of the state, the constraint box and
//! the terminal set.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::frame::{Draw, FONT, Figure, color, draw_line, legend, pe};
use crate::example::Path2;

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
