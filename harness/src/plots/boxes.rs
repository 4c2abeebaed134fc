//! Fig. 6: box plots of the execution time per horizon.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::frame::{Draw, FONT, Figure, color, pe};
use crate::stats::BoxSummary;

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
