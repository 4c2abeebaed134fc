//! The figures of `harness sweep`: a metric's mean against the parameter, and over
//! seeds alone its histogram with the mean and its interval.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::frame::{Draw, FONT, Figure, color, draw_line, legend, pe};
use crate::stats::bins;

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
