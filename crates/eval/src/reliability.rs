//! Reliability diagrams and the expected calibration error (Guo et al., "On Calibration of
//! Modern Neural Networks", ICML 2017, § 2: equal-width confidence bins, ECE = Σ_b (n_b / n) ·
//! |accuracy_b − confidence_b|), for the confidence a rule compares with τ against how often
//! the decision it would make is right.

use std::path::Path;

use plotters::prelude::*;

use crate::certify::ScoredCase;
use crate::plot::{Figure, PlotError, save};

/// Equal-width bins over [0, 1] in reliability diagrams and the ECE.
pub const RELIABILITY_BINS: usize = 10;

/// One confidence bin: its range, how many cases fell in it, their mean confidence and the
/// share of them that were right.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReliabilityBin {
    pub lo: f32,
    pub hi: f32,
    pub count: usize,
    pub mean_confidence: f64,
    pub accuracy: f64,
}

/// The non-empty bins of `bins` equal-width bins over [0, 1] (confidence 1 falls in the top
/// bin).
pub fn reliability(cases: &[ScoredCase], bins: usize) -> Vec<ReliabilityBin> {
    let bins = bins.max(1);
    let mut acc = vec![(0usize, 0.0f64, 0usize); bins];
    for c in cases {
        let b = ((c.confidence.clamp(0.0, 1.0) * bins as f32) as usize).min(bins - 1);
        acc[b].0 += 1;
        acc[b].1 += c.confidence as f64;
        acc[b].2 += usize::from(c.correct);
    }
    acc.iter()
        .enumerate()
        .filter(|(_, a)| a.0 > 0)
        .map(|(b, &(count, conf, right))| ReliabilityBin {
            lo: b as f32 / bins as f32,
            hi: (b + 1) as f32 / bins as f32,
            count,
            mean_confidence: conf / count as f64,
            accuracy: right as f64 / count as f64,
        })
        .collect()
}

/// The expected calibration error over `bins` equal-width bins (0 without cases).
pub fn expected_calibration_error(cases: &[ScoredCase], bins: usize) -> f64 {
    if cases.is_empty() {
        return 0.0;
    }
    reliability(cases, bins)
        .iter()
        .map(|b| b.count as f64 * (b.accuracy - b.mean_confidence).abs())
        .sum::<f64>()
        / cases.len() as f64
}

/// One panel of a reliability figure: a task, and its cases before and after calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct ReliabilityPanel {
    pub task: String,
    pub before: Vec<ScoredCase>,
    pub after: Vec<ScoredCase>,
}

struct ReliabilityFigure<'a> {
    title: &'a str,
    panels: &'a [ReliabilityPanel],
}

const BEFORE: RGBColor = RGBColor(150, 150, 150);
const AFTER: RGBColor = RGBColor(31, 119, 180);

impl Figure for ReliabilityFigure<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        root.fill(&WHITE)?;
        let root = root.titled(self.title, ("sans-serif", 18))?;
        let areas = root.split_evenly((1, self.panels.len().max(1)));
        for (panel, area) in self.panels.iter().zip(&areas) {
            draw_panel(area, panel)?;
        }
        Ok(())
    }
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &ReliabilityPanel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let bins = RELIABILITY_BINS;
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!(
                "{}: ECE {:.3} before, {:.3} after",
                panel.task,
                expected_calibration_error(&panel.before, bins),
                expected_calibration_error(&panel.after, bins)
            ),
            ("sans-serif", 15),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0f64..1f64, 0f64..1.08f64)?;
    chart
        .configure_mesh()
        .x_desc("confidence (the mass compared with τ)")
        .y_desc("share of decisions right")
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 13))
        .light_line_style(WHITE)
        .draw()?;
    chart
        .draw_series(LineSeries::new(
            vec![(0.0, 0.0), (1.0, 1.0)],
            BLACK.mix(0.4).stroke_width(1),
        ))?
        .label("perfectly calibrated")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.4)));
    // Counts above-left of the points before, below-right after, so the two do not overlap.
    for (cases, colour, name, (dx, dy)) in [
        (&panel.before, BEFORE, "before (T = 1)", (-0.05, 0.03)),
        (&panel.after, AFTER, "after (fitted T)", (0.015, -0.04)),
    ] {
        let rel = reliability(cases, bins);
        let points: Vec<(f64, f64)> = rel
            .iter()
            .map(|b| (b.mean_confidence, b.accuracy))
            .collect();
        chart
            .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))?
            .label(name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
        chart.draw_series(points.iter().map(|&p| Circle::new(p, 4, colour.filled())))?;
        // Counts beside each point, so a bin of three cases is not read as evidence.
        chart.draw_series(rel.iter().map(|b| {
            Text::new(
                format!("{}", b.count),
                (b.mean_confidence + dx, (b.accuracy + dy).clamp(0.01, 1.06)),
                ("sans-serif", 11).into_font().color(&colour),
            )
        }))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
}

/// Draws a reliability diagram per panel, side by side, to `path` (.png or .svg).
pub fn plot_reliability(
    path: &Path,
    title: &str,
    panels: &[ReliabilityPanel],
) -> Result<(), PlotError> {
    let width = 520 * panels.len().max(1) as u32;
    save(path, (width, 500), &ReliabilityFigure { title, panels })
}
