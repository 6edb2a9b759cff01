//! Pictures of an episode: one panel per step — the bin as the camera saw it before the grasp
//! (depth shaded, near is bright), the grasped part's believed outline in the colour of what
//! happened with its two fingers as dots, and the step's action named — laid out as a PNG
//! strip.

use std::path::Path;

use opde_synth::bin::BinConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::render::Coverage;
use plotters::prelude::*;

use crate::CellError;
use crate::observation::{Observation, StepResult};
use crate::strategy::{Action, ActionKind};

/// A panel's width in pixels (the bin's view is shrunk by a whole factor to about this).
const PANEL_WIDTH: u32 = 360;
const TITLE_PX: u32 = 22;
/// Heights above the floor shaded from dark to bright, mm (higher is white).
const SHADE_MM: f32 = 40.0;
const INSERT_RIGHT: [u8; 3] = [40, 200, 60];
const INSERT_WRONG: [u8; 3] = [235, 30, 30];
const ALIGN: [u8; 3] = [60, 130, 250];
const ALIGN_REFLECTION: [u8; 3] = [40, 200, 220];
const PLACE: [u8; 3] = [255, 105, 180];
const FLIP: [u8; 3] = [250, 190, 40];
const RECHECK: [u8; 3] = [190, 255, 40];
const FAILED: [u8; 3] = [200, 60, 220];

/// One step's picture (RGB, row-major) and its title.
#[derive(Debug, Clone)]
pub struct Panel {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
    pub title: String,
    pub colour: [u8; 3],
}

/// The image rectangle `[x0, y0, x1, y1]` (pixels) that shows the bin's interior.
pub fn bin_crop(
    bin: &BinConfig,
    camera: &CameraConfig,
    cam_from_world: &opde_geom::Pose,
) -> [u32; 4] {
    let [w, d, h] = bin.inner_mm;
    let k = &camera.intrinsics;
    let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
    // The interior's eight corners: floor and rim.
    for (sx, sy, z) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)]
        .into_iter()
        .flat_map(|(sx, sy)| [(sx, sy, 0.0), (sx, sy, h)])
    {
        let p = cam_from_world * nalgebra::Point3::new(sx * w / 2.0, sy * d / 2.0, z);
        if p.z > 1.0 {
            let (u, v) = k.project(&p);
            (x0, y0, x1, y1) = (x0.min(u), y0.min(v), x1.max(u), y1.max(v));
        }
    }
    let clamp = |v: f32, hi: u32| v.clamp(0.0, (hi - 1) as f32) as u32;
    let (x0, x1) = (clamp(x0, camera.width), clamp(x1, camera.width));
    let (y0, y1) = (clamp(y0, camera.height), clamp(y1, camera.height));
    if x0 >= x1 || y0 >= y1 {
        [0, 0, camera.width - 1, camera.height - 1]
    } else {
        [x0, y0, x1, y1]
    }
}

/// The colour and words for what a step did; a recheck names the share of the part the camera
/// saw (`seen`), which may be why.
pub fn describe(action: &Action, result: &StepResult, seen: f32) -> ([u8; 3], String) {
    let certain = match action.kind {
        ActionKind::Flip => String::new(),
        ActionKind::Recheck => format!(
            " ({:.0} %, {:.0} % seen)",
            100.0 * action.confidence,
            100.0 * seen
        ),
        _ => format!(" ({:.0} %)", 100.0 * action.confidence),
    };
    match result {
        StepResult::Inserted { correct: true } => (INSERT_RIGHT, format!("insert{certain}: right")),
        StepResult::Inserted { correct: false } => {
            (INSERT_WRONG, format!("insert{certain}: WRONG"))
        }
        StepResult::Caught => (INSERT_WRONG, format!("insert{certain}: caught in hand")),
        StepResult::Aligned { insertable_now } => {
            let colour = match action.kind {
                ActionKind::AlignReflection => ALIGN_REFLECTION,
                ActionKind::Place => PLACE,
                ActionKind::Recheck => RECHECK,
                _ => ALIGN,
            };
            let then = match (action.then.is_some(), insertable_now) {
                (true, _) => ": 1 of 2",
                (false, true) => "",
                (false, false) => ": still not insertable",
            };
            (colour, format!("{}{certain}{then}", action.kind.name()))
        }
        StepResult::Flipped => (FLIP, "flip".into()),
        StepResult::Failed { why } => (
            FAILED,
            format!("{}: grasp failed ({why})", action.kind.name()),
        ),
    }
}

/// A panel of `obs` cropped to `crop`, with `outline` drawn in `colour` and a dot at each of
/// the `fingers` (image pixels).
pub fn panel(
    obs: &Observation,
    crop: [u32; 4],
    outline: &Coverage,
    fingers: &[(f32, f32)],
    colour: [u8; 3],
    title: &str,
) -> Panel {
    let [x0, y0, x1, y1] = crop;
    let s = ((x1 - x0 + 1).div_ceil(PANEL_WIDTH)).max(1);
    let (pw, ph) = ((x1 - x0 + 1) / s, (y1 - y0 + 1) / s);
    let depth = |x: u32, y: u32| obs.depth_mm[(y * obs.width + x) as usize];
    // Shaded by height above the bin floor (the floor dark, a part's top bright, the walls
    // white), which shows the parts better than depth does.
    let world_from_cam = obs.cam_from_world.inverse();
    let k = &obs.intrinsics;
    let height =
        |x: u32, y: u32, z: f32| (world_from_cam * k.back_project(x as f32, y as f32, z)).z;
    let inside = |px: i64, py: i64| {
        px >= 0
            && py >= 0
            && px < pw as i64
            && py < ph as i64
            && outline.contains((x0 + px as u32 * s) as i32, (y0 + py as u32 * s) as i32)
    };
    let mut rgb = Vec::with_capacity((pw * ph * 3) as usize);
    for py in 0..ph as i64 {
        for px in 0..pw as i64 {
            let z = depth(x0 + px as u32 * s, y0 + py as u32 * s);
            // A two-pixel outline: inside the silhouette with a neighbour outside it (or the
            // other way round), on the shrunk grid.
            let here = inside(px, py);
            let edge = [
                (-1, 0),
                (1, 0),
                (0, -1),
                (0, 1),
                (-2, 0),
                (2, 0),
                (0, -2),
                (0, 2),
            ]
            .iter()
            .any(|&(dx, dy)| inside(px + dx, py + dy) != here);
            let (ix, iy) = ((x0 + px as u32 * s) as f32, (y0 + py as u32 * s) as f32);
            let finger = fingers.iter().any(|&(u, v)| {
                (u - ix).abs() <= 1.5 * s as f32 && (v - iy).abs() <= 1.5 * s as f32
            });
            let c = if finger || edge && (here || inside(px - 1, py) || inside(px + 1, py)) {
                colour
            } else if z <= 0.0 {
                [0, 0, 0]
            } else {
                let h = height(x0 + px as u32 * s, y0 + py as u32 * s, z);
                let g = (50.0 + 205.0 * (h / SHADE_MM).clamp(0.0, 1.0)) as u8;
                [g, g, g]
            };
            rgb.extend_from_slice(&c);
        }
    }
    Panel {
        width: pw,
        height: ph,
        rgb,
        title: title.to_string(),
        colour,
    }
}

/// Writes `panels` as one PNG, `columns` wide, under a heading line.
pub fn write_strip(
    path: &Path,
    heading: &str,
    panels: &[Panel],
    columns: usize,
) -> Result<(), CellError> {
    let err = |message: String| CellError::Picture {
        path: path.to_path_buf(),
        message,
    };
    if panels.is_empty() {
        return Err(err("no steps to draw".into()));
    }
    let columns = columns.clamp(1, panels.len());
    let rows = panels.len().div_ceil(columns);
    let (cw, ch) = (
        panels.iter().map(|p| p.width).max().unwrap_or(1) + 4,
        panels.iter().map(|p| p.height).max().unwrap_or(1) + TITLE_PX + 4,
    );
    let (w, h) = (cw * columns as u32, ch * rows as u32 + TITLE_PX + 6);
    let mut buf = vec![20u8; (w * h * 3) as usize];
    for (n, p) in panels.iter().enumerate() {
        let (ox, oy) = (
            (n % columns) as u32 * cw + 2,
            (n / columns) as u32 * ch + TITLE_PX + 6 + TITLE_PX,
        );
        for y in 0..p.height {
            let src = &p.rgb[(y * p.width * 3) as usize..((y + 1) * p.width * 3) as usize];
            let at = (((oy + y) * w + ox) * 3) as usize;
            buf[at..at + src.len()].copy_from_slice(src);
        }
    }
    opde_eval::register_bundled_font();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let font = |size: u32, c: [u8; 3]| {
            ("sans-serif", size)
                .into_font()
                .color(&RGBColor(c[0], c[1], c[2]))
        };
        root.draw(&Text::new(
            heading.to_string(),
            (6, 4),
            font(16, [255, 255, 255]),
        ))
        .map_err(|e| err(e.to_string()))?;
        for (n, p) in panels.iter().enumerate() {
            let (ox, oy) = (
                (n % columns) as i32 * cw as i32 + 4,
                (n / columns) as i32 * ch as i32 + TITLE_PX as i32 + 8,
            );
            root.draw(&Text::new(p.title.clone(), (ox, oy), font(14, p.colour)))
                .map_err(|e| err(e.to_string()))?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(|e| err(e.to_string()))?;
        wr.write_image_data(&buf).map_err(|e| err(e.to_string()))?;
    }
    std::fs::write(path, out).map_err(|e| err(e.to_string()))
}
