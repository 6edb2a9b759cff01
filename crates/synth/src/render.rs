//! The depth sensor's geometry: a z-buffer rasteriser of exact meshes into a depth image (mm)
//! and an instance-id image. Pixel centres sit at integer coordinates (OpenCV), so back-projecting
//! pixel `(u, v)` with depth `z` gives `((u − cx)·z/fx, (v − cy)·z/fy, z)` on the surface.
//!
//! Depth is interpolated as 1/z linearly in screen space, which is exact for planar triangles.
//! Shared edges are evaluated with their endpoints in one canonical order, so adjacent triangles
//! leave no cracks.

use nalgebra::Point3;
use opde_data::intrinsics::Intrinsics;
use opde_geom::{Pose, TriMesh};

/// Id of pixels that see no part (bin, table, or nothing).
pub const NO_PART: u16 = 0;
/// Triangles with a vertex closer than this to the camera plane are skipped (mm).
const NEAR_MM: f32 = 1.0;

/// A rendered frame: depth in mm (0 where nothing was hit) and the part id per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub depth_mm: Vec<f32>,
    pub ids: Vec<u16>,
}

/// Pixels a mesh covers when rendered alone: its bounding box `[x, y, w, h]` and a row-major
/// coverage mask of that box.
#[derive(Debug, Clone, PartialEq)]
pub struct Coverage {
    pub bbox: [i32; 4],
    pub mask: Vec<bool>,
}

impl Coverage {
    pub fn count(&self) -> usize {
        self.mask.iter().filter(|&&m| m).count()
    }

    /// Whether image pixel `(x, y)` is covered.
    pub fn contains(&self, x: i32, y: i32) -> bool {
        let [bx, by, bw, bh] = self.bbox;
        (bx..bx + bw).contains(&x)
            && (by..by + bh).contains(&y)
            && self.mask[((y - by) * bw + (x - bx)) as usize]
    }
}

pub struct Rasteriser {
    width: u32,
    height: u32,
    k: Intrinsics,
    depth: Vec<f32>,
    ids: Vec<u16>,
}

/// A triangle in screen space: pixel coordinates and 1/z per corner.
type ScreenTri = [(f32, f32, f32); 3];

impl Rasteriser {
    pub fn new(width: u32, height: u32, k: Intrinsics) -> Self {
        let n = (width * height) as usize;
        Self {
            width,
            height,
            k,
            depth: vec![f32::INFINITY; n],
            ids: vec![NO_PART; n],
        }
    }

    /// Draws `mesh` posed by `cam_from_obj` with part id `id`, keeping the nearest surface.
    pub fn draw(&mut self, mesh: &TriMesh, cam_from_obj: &Pose, id: u16) {
        let (w, h) = (self.width, self.height);
        for tri in screen_triangles(mesh, cam_from_obj, &self.k) {
            let (depth, ids) = (&mut self.depth, &mut self.ids);
            for_each_pixel(&tri, w, h, |x, y, inv_z| {
                let i = (y * w as i32 + x) as usize;
                let z = 1.0 / inv_z;
                if z < depth[i] {
                    depth[i] = z;
                    ids[i] = id;
                }
            });
        }
    }

    pub fn finish(self) -> Frame {
        Frame {
            width: self.width,
            height: self.height,
            depth_mm: self
                .depth
                .into_iter()
                .map(|z| if z.is_finite() { z } else { 0.0 })
                .collect(),
            ids: self.ids,
        }
    }
}

/// The pixels `mesh` would cover if it were alone in front of the camera.
pub fn coverage(
    mesh: &TriMesh,
    cam_from_obj: &Pose,
    k: &Intrinsics,
    width: u32,
    height: u32,
) -> Coverage {
    let tris = screen_triangles(mesh, cam_from_obj, k);
    let (mut x0, mut y0, mut x1, mut y1) = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
    for t in &tris {
        for &(u, v, _) in t {
            x0 = x0.min(u.ceil() as i32);
            y0 = y0.min(v.ceil() as i32);
            x1 = x1.max(u.floor() as i32);
            y1 = y1.max(v.floor() as i32);
        }
    }
    let (x0, y0) = (x0.max(0), y0.max(0));
    let (x1, y1) = (x1.min(width as i32 - 1), y1.min(height as i32 - 1));
    if x1 < x0 || y1 < y0 {
        return Coverage {
            bbox: [0, 0, 0, 0],
            mask: Vec::new(),
        };
    }
    let (bw, bh) = (x1 - x0 + 1, y1 - y0 + 1);
    let mut mask = vec![false; (bw * bh) as usize];
    for t in &tris {
        for_each_pixel(t, width, height, |x, y, _| {
            mask[((y - y0) * bw + (x - x0)) as usize] = true
        });
    }
    // Shrink the box to what is covered.
    let (mut cx0, mut cy0, mut cx1, mut cy1) = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
    for y in 0..bh {
        for x in 0..bw {
            if mask[(y * bw + x) as usize] {
                cx0 = cx0.min(x);
                cy0 = cy0.min(y);
                cx1 = cx1.max(x);
                cy1 = cy1.max(y);
            }
        }
    }
    if cx1 < cx0 {
        return Coverage {
            bbox: [0, 0, 0, 0],
            mask: Vec::new(),
        };
    }
    let (nw, nh) = (cx1 - cx0 + 1, cy1 - cy0 + 1);
    let mut shrunk = Vec::with_capacity((nw * nh) as usize);
    for y in cy0..=cy1 {
        shrunk.extend_from_slice(&mask[(y * bw + cx0) as usize..=(y * bw + cx1) as usize]);
    }
    Coverage {
        bbox: [x0 + cx0, y0 + cy0, nw, nh],
        mask: shrunk,
    }
}

fn screen_triangles(mesh: &TriMesh, cam_from_obj: &Pose, k: &Intrinsics) -> Vec<ScreenTri> {
    let cam: Vec<Point3<f32>> = mesh.vertices.iter().map(|v| cam_from_obj * v).collect();
    mesh.triangles
        .iter()
        .filter_map(|t| {
            let c = t.map(|i| cam[i as usize]);
            if c.iter().any(|p| p.z.is_nan() || p.z <= NEAR_MM) {
                return None;
            }
            Some(c.map(|p| {
                let (u, v) = k.project(&p);
                (u, v, 1.0 / p.z)
            }))
        })
        .collect()
}

/// `(b − a) × (p − a)` with the edge's endpoints in a canonical order, so the two triangles
/// sharing an edge compute exactly opposite values.
#[inline]
fn edge(a: (f32, f32), b: (f32, f32), p: (f32, f32)) -> f32 {
    let swapped = (b.0, b.1) < (a.0, a.1);
    let (a, b) = if swapped { (b, a) } else { (a, b) };
    let e = (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0);
    if swapped { -e } else { e }
}

/// Calls `f(x, y, 1/z)` for every pixel centre inside the triangle (edges included).
fn for_each_pixel(t: &ScreenTri, width: u32, height: u32, mut f: impl FnMut(i32, i32, f32)) {
    let p = t.map(|(u, v, _)| (u, v));
    let area = edge(p[0], p[1], p[2]);
    if !area.is_finite() || area.abs() < 1e-12 {
        return;
    }
    let umin = p
        .iter()
        .map(|q| q.0)
        .fold(f32::INFINITY, f32::min)
        .ceil()
        .max(0.0) as i32;
    let umax = p
        .iter()
        .map(|q| q.0)
        .fold(f32::NEG_INFINITY, f32::max)
        .floor()
        .min(width as f32 - 1.0) as i32;
    let vmin = p
        .iter()
        .map(|q| q.1)
        .fold(f32::INFINITY, f32::min)
        .ceil()
        .max(0.0) as i32;
    let vmax = p
        .iter()
        .map(|q| q.1)
        .fold(f32::NEG_INFINITY, f32::max)
        .floor()
        .min(height as f32 - 1.0) as i32;
    let sign = area.signum();
    let inv_area = 1.0 / area;
    for y in vmin..=vmax {
        for x in umin..=umax {
            let q = (x as f32, y as f32);
            let w0 = edge(p[1], p[2], q) * sign;
            let w1 = edge(p[2], p[0], q) * sign;
            let w2 = edge(p[0], p[1], q) * sign;
            if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                let (l0, l1, l2) = (
                    w0 * sign * inv_area,
                    w1 * sign * inv_area,
                    w2 * sign * inv_area,
                );
                f(x, y, l0 * t[0].2 + l1 * t[1].2 + l2 * t[2].2);
            }
        }
    }
}
