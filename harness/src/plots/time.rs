//! Fig. 5 and its kin: panels of the ball position against time, with the reference,
//! the bound lines and shaded connection-loss windows.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::frame::{Draw, FONT, Figure, color, draw_line, legend, pe};
use crate::results::RunResult;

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

impl Fig5<'_> {
    /// The y axis's label: the first line's first state as its spec names it
    /// ([`y_label`]), `x1` without lines.
    fn y_label(&self) -> String {
        self.panels
            .iter()
            .flat_map(|p| &p.lines)
            .next()
            .map_or_else(|| "x1".into(), |l| y_label(l.run))
    }
}

/// The y label of a run's first recorded quantity: its first state (`x1`), or with a
/// plant FMU that records its outputs in their place its first output (`y1`), named as
/// the spec names it ([`axis_label`]).
pub fn y_label(run: &RunResult) -> String {
    let names = &run.spec().names;
    if run.states_recorded() {
        axis_label(names.state(0), "x1")
    } else {
        axis_label(names.output(0), "y1")
    }
}

/// `ball position x1 (m)` for a quantity named `ball position m` (the last word of a
/// name is its unit, as the specs write them), `angle x1` for a name of one word, the
/// bare `symbol` without a name.
pub fn axis_label(name: Option<&str>, symbol: &str) -> String {
    match name.map(str::trim).filter(|n| !n.is_empty()) {
        None => symbol.to_string(),
        Some(n) => match n.rsplit_once(' ') {
            Some((what, unit)) => format!("{} {symbol} ({unit})", what.trim_end()),
            None => format!("{n} {symbol}"),
        },
    }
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
                .y_desc(self.y_label())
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_labels_take_the_specs_names_and_units() {
        assert_eq!(
            axis_label(Some("ball position m"), "x1"),
            "ball position x1 (m)"
        );
        assert_eq!(axis_label(Some("angle rad"), "x1"), "angle x1 (rad)");
        assert_eq!(axis_label(Some("level"), "y1"), "level y1");
        assert_eq!(axis_label(None, "x1"), "x1");
        assert_eq!(axis_label(Some("  "), "x1"), "x1");
        // The ball and beam's own name gives the label its figures always had.
        let spec = plant_model::catalog::get("ball-and-beam").unwrap();
        assert_eq!(
            axis_label(spec.names.state(0), "x1"),
            "ball position x1 (m)"
        );
        let example = plant_model::catalog::get("paper-example").unwrap();
        assert_eq!(axis_label(example.names.state(0), "x1"), "x1");
    }
}
