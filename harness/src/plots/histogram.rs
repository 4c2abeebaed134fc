//! Fig. 7: latency histograms against the acceptance window.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::frame::{Draw, FONT, Figure, draw_line, legend, pe};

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
