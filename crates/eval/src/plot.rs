//! The paper's Fig. 1: probability over revolution 0–359° for reflection 0 (solid red) and
//! reflection 1 (dotted green), the accepted window shaded, the decision in the title. PNG or
//! SVG; text uses a bundled DejaVu Sans, so no system fonts are needed.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use crate::distribution::PoseDistribution;
use crate::policy::{Decision, Outcome};

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
const SIZE: (u32, u32) = (900, 420);

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{}: cannot draw the plot: {message}", path.display())]
    Draw {
        path: std::path::PathBuf,
        message: String,
    },
    #[error("{}: the plot must be a .png or .svg file", .0.display())]
    Format(std::path::PathBuf),
    #[error("{}: cannot write the plot: {source}", path.display())]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// Registers the bundled DejaVu Sans as plotters' "sans-serif" (once; every plot calls it).
pub fn register_bundled_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bundled font is valid; registration cannot fail for it.
        let _ = register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// The plot's title for an outcome: the action and what it rests on.
pub fn title(label: &str, outcome: &Outcome, d: &PoseDistribution) -> String {
    match outcome {
        Outcome::Certain(Decision::Reflection { reflection, mass }) => {
            format!(
                "{label}: act — reflection {reflection} holds {:.1} %",
                mass * 100.0
            )
        }
        Outcome::Certain(Decision::Pose { window }) => format!(
            "{label}: act — reflection {}, {:.1}° ± {:.1}° holds {:.1} %",
            window.reflection,
            window.centre_deg(d.grid()),
            window.len as f32 * d.grid().step_deg() / 2.0,
            window.mass * 100.0
        ),
        Outcome::Certain(Decision::NFold { windows, mass }) => {
            format!(
                "{label}: act — {} windows hold {:.1} %",
                windows.len(),
                mass * 100.0
            )
        }
        Outcome::Uncertain { reason, .. } => format!("{label}: re-orient — {reason}"),
    }
}

/// Something drawable on any plotters backend.
pub(crate) trait Figure {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>;
}

/// A line sample of `colour` for a series' legend entry.
pub(crate) fn legend_line(colour: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
}

/// The series legend, boxed, in every opde figure's style.
pub(crate) fn draw_legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB: DrawingBackend + 'a,
    CT: plotters::coord::CoordTranslate,
{
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
}

/// Renders `figure` to `path`: .svg, or .png (8-bit RGB).
pub(crate) fn save(path: &Path, size: (u32, u32), figure: &impl Figure) -> Result<(), PlotError> {
    register_bundled_font();
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|source| PlotError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let draw_err = |e: &dyn std::fmt::Display| PlotError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    match ext.as_str() {
        "svg" => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            figure.draw(&root).map_err(|e| draw_err(&e))?;
            root.present().map_err(|e| draw_err(&e))
        }
        "png" => {
            let mut rgb = vec![255u8; (size.0 * size.1 * 3) as usize];
            {
                let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
                figure.draw(&root).map_err(|e| draw_err(&e))?;
                root.present().map_err(|e| draw_err(&e))?;
            }
            let mut out = Vec::new();
            {
                let mut enc = png::Encoder::new(&mut out, size.0, size.1);
                enc.set_color(png::ColorType::Rgb);
                enc.set_depth(png::BitDepth::Eight);
                let mut w = enc.write_header().map_err(|e| draw_err(&e))?;
                w.write_image_data(&rgb).map_err(|e| draw_err(&e))?;
            }
            std::fs::write(path, out).map_err(|source| PlotError::Io {
                path: path.to_path_buf(),
                source,
            })
        }
        _ => Err(PlotError::Format(path.to_path_buf())),
    }
}

struct DistributionFigure<'a> {
    d: &'a PoseDistribution,
    outcome: &'a Outcome,
    label: &'a str,
}

impl Figure for DistributionFigure<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        draw(root, self.d, self.outcome, self.label)
    }
}

/// Draws the distribution to `path` (.png or .svg).
pub fn plot_distribution(
    path: &Path,
    d: &PoseDistribution,
    outcome: &Outcome,
    label: &str,
) -> Result<(), PlotError> {
    save(path, SIZE, &DistributionFigure { d, outcome, label })
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    d: &PoseDistribution,
    outcome: &Outcome,
    label: &str,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let step = d.grid().step_deg();
    let ymax = d.probs().iter().copied().fold(0.0f32, f32::max).max(1e-6) * 1.1;
    let mut chart = ChartBuilder::on(root)
        .caption(title(label, outcome, d), ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0f32..360f32, 0f32..ymax)?;
    chart
        .configure_mesh()
        .x_desc("revolution (degrees)")
        .y_desc("probability")
        .x_labels(13)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .draw()?;
    // The accepted windows, shaded (split where they wrap past 360°).
    let windows = match outcome {
        Outcome::Certain(Decision::Pose { window }) => vec![*window],
        Outcome::Certain(Decision::NFold { windows, .. }) => windows.clone(),
        _ => Vec::new(),
    };
    for w in windows {
        let colour = if w.reflection == 0 {
            RED.mix(0.15)
        } else {
            GREEN.mix(0.2)
        };
        let (a, b) = (
            w.start as f32 * step - step / 2.0,
            (w.start + w.len) as f32 * step - step / 2.0,
        );
        for (lo, hi) in [(a, b.min(360.0)), (a - 360.0, b - 360.0)] {
            if hi > 0.0 && lo < 360.0 {
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(lo.max(0.0), 0.0), (hi.min(360.0), ymax)],
                    colour.filled(),
                )))?;
            }
        }
    }
    let series = |r: u8| {
        d.half(r)
            .iter()
            .enumerate()
            .map(move |(a, &p)| (a as f32 * step, p))
            .collect::<Vec<_>>()
    };
    chart
        .draw_series(LineSeries::new(series(0), RED.stroke_width(2)))?
        .label(format!(
            "reflection 0 ({:.1} %)",
            d.reflection_mass(0) * 100.0
        ))
        .legend(legend_line(RED));
    chart
        .draw_series(DottedLineSeries::new(series(1), 0, 4, |c| {
            Circle::new(c, 1, GREEN.filled())
        }))?
        .label(format!(
            "reflection 1 ({:.1} %)",
            d.reflection_mass(1) * 100.0
        ))
        .legend(legend_line(GREEN));
    draw_legend(&mut chart)
}
