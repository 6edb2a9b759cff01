//! Learning curves: training loss (smoothed) and validation loss against the step.

use std::path::Path;

use plotters::prelude::*;

use crate::plot::{Figure, PlotError, draw_legend, legend_line, save};

/// One named line of `(step, value)` points.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    pub name: String,
    pub points: Vec<(f32, f32)>,
}

struct CurvesFigure<'a> {
    title: &'a str,
    y_label: &'a str,
    curves: &'a [Curve],
}

const COLOURS: [RGBColor; 4] = [BLUE, RED, GREEN, MAGENTA];

impl Figure for CurvesFigure<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        root.fill(&WHITE)?;
        let all = self.curves.iter().flat_map(|c| c.points.iter());
        let (mut x1, mut y0, mut y1) = (1.0f32, f32::INFINITY, f32::NEG_INFINITY);
        for &(x, y) in all {
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if !y0.is_finite() {
            (y0, y1) = (0.0, 1.0);
        }
        let pad = ((y1 - y0) * 0.05).max(1e-3);
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f32..x1, (y0 - pad)..(y1 + pad))?;
        chart
            .configure_mesh()
            .x_desc("step")
            .y_desc(self.y_label)
            .x_label_formatter(&|x| format!("{x:.0}"))
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 14))
            .draw()?;
        for (i, c) in self.curves.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(c.points.clone(), colour.stroke_width(2)))?
                .label(c.name.clone())
                .legend(legend_line(colour));
        }
        draw_legend(&mut chart)
    }
}

/// Draws the curves to `path` (.png or .svg).
pub fn plot_curves(
    path: &Path,
    title: &str,
    y_label: &str,
    curves: &[Curve],
) -> Result<(), PlotError> {
    save(
        path,
        (900, 500),
        &CurvesFigure {
            title,
            y_label,
            curves,
        },
    )
}
