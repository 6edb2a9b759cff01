//! A small PNG per scene that a person can open: the depth as colours (near = yellow, far = blue,
//! no data = black) with the outlines of the annotated instances in white.

use crate::render::NO_PART;
use crate::scene::DISTRACTOR_ID;

/// Widest preview in pixels; larger images are shrunk by a whole factor.
const MAX_WIDTH: u32 = 800;

/// Encodes the preview of `depth` (16-bit values, 0 = none) and the instance image `ids`.
pub fn encode_preview(width: u32, height: u32, depth: &[u16], ids: &[u16]) -> Vec<u8> {
    let s = width.div_ceil(MAX_WIDTH).max(1);
    let (pw, ph) = (width / s, height / s);
    // Colour the parts' depth range, from the nearest part to a little beyond the farthest, so
    // the parts stand out; the floor and table beyond come out dark blue.
    let parts = depth
        .iter()
        .zip(ids)
        .filter(|&(&d, &id)| d > 0 && is_part(id))
        .map(|(&d, _)| d);
    let (lo, hi) = parts.fold((u16::MAX, 0u16), |(lo, hi), d| (lo.min(d), hi.max(d)));
    let (lo, hi) = if lo > hi {
        let valid = depth.iter().copied().filter(|&d| d > 0);
        valid.fold((u16::MAX, 0u16), |(lo, hi), d| (lo.min(d), hi.max(d)))
    } else {
        (lo, hi.saturating_add(hi.saturating_sub(lo) / 2))
    };
    let span = (hi.saturating_sub(lo)).max(1) as f32;
    let mut rgb = Vec::with_capacity((pw * ph * 3) as usize);
    for py in 0..ph {
        for px in 0..pw {
            let (x, y) = (px * s, py * s);
            let i = (y * width + x) as usize;
            let outline = outline_at(ids, width, height, x, y, s);
            let c = if outline {
                [255, 255, 255]
            } else if depth[i] == 0 {
                [0, 0, 0]
            } else {
                colour(1.0 - depth[i].saturating_sub(lo) as f32 / span)
            };
            rgb.extend_from_slice(&c);
        }
    }
    encode_rgb(pw, ph, &rgb)
}

/// A scene image whose parts are painted by `label(id)` (shaded by depth; `None` leaves a part
/// grey like the background), with white outlines: e.g. the demo's parts coloured by decision.
pub fn encode_labelled(
    width: u32,
    height: u32,
    depth: &[u16],
    ids: &[u16],
    label: impl Fn(u16) -> Option<[u8; 3]>,
) -> Vec<u8> {
    let s = width.div_ceil(MAX_WIDTH).max(1);
    let (pw, ph) = (width / s, height / s);
    let valid = depth.iter().copied().filter(|&d| d > 0);
    let (lo, hi) = valid.fold((u16::MAX, 0u16), |(lo, hi), d| (lo.min(d), hi.max(d)));
    let span = (hi.saturating_sub(lo)).max(1) as f32;
    let mut rgb = Vec::with_capacity((pw * ph * 3) as usize);
    for py in 0..ph {
        for px in 0..pw {
            let (x, y) = (px * s, py * s);
            let i = (y * width + x) as usize;
            let id = ids[i];
            let outline = outline_at(ids, width, height, x, y, s);
            let near = 1.0 - depth[i].saturating_sub(lo) as f32 / span;
            let shade = 0.45 + 0.55 * near.clamp(0.0, 1.0);
            let c = if outline {
                [255, 255, 255]
            } else if depth[i] == 0 {
                [0, 0, 0]
            } else {
                let base = label(id).filter(|_| is_part(id)).unwrap_or([150, 150, 150]);
                base.map(|v| (v as f32 * shade) as u8)
            };
            rgb.extend_from_slice(&c);
        }
    }
    encode_rgb(pw, ph, &rgb)
}

/// Nearness 0 (far) … 1 (near) as blue → cyan → green → yellow.
fn colour(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let (r, g, b) = if t < 1.0 / 3.0 {
        let u = t * 3.0;
        (0.0, u, 1.0)
    } else if t < 2.0 / 3.0 {
        let u = t * 3.0 - 1.0;
        (0.0, 1.0, 1.0 - u)
    } else {
        let u = t * 3.0 - 2.0;
        (u, 1.0, 0.0)
    };
    [(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8]
}

/// An 8-bit mask PNG (255 inside) of a full-size image.
pub fn encode_mask(width: u32, height: u32, inside: impl Fn(u32, u32) -> bool) -> Vec<u8> {
    let mut data = vec![0u8; (width * height) as usize];
    for y in 0..height {
        for x in 0..width {
            if inside(x, y) {
                data[(y * width + x) as usize] = 255;
            }
        }
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        let mut w = enc.write_header().expect("writing to memory cannot fail");
        w.write_image_data(&data)
            .expect("writing to memory cannot fail");
    }
    out
}

/// An 8-bit RGB PNG in memory.
fn encode_rgb(width: u32, height: u32, rgb: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().expect("writing to memory cannot fail");
        w.write_image_data(rgb)
            .expect("writing to memory cannot fail");
    }
    out
}

/// Whether pixel (x, y) of a preview shrunk by `s` lies on the border of an annotated part.
fn outline_at(ids: &[u16], width: u32, height: u32, x: u32, y: u32, s: u32) -> bool {
    let i = (y * width + x) as usize;
    let id = ids[i];
    let right = if x + s < width {
        ids[i + s as usize]
    } else {
        id
    };
    let below = if y + s < height {
        ids[i + (s * width) as usize]
    } else {
        id
    };
    (id != right && (is_part(id) || is_part(right)))
        || (id != below && (is_part(id) || is_part(below)))
}

/// An annotated part's id (not the background, not a distractor).
fn is_part(id: u16) -> bool {
    id != NO_PART && id != DISTRACTOR_ID
}
