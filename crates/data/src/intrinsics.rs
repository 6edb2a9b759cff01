//! Pinhole camera intrinsics and the intrinsics files opde accepts: BOP `scene_camera`-style
//! `{cam_K, depth_scale}` (also a whole `scene_camera.json`, whose first entry is used) or a
//! `camera_mat` 3×3 with `image_size` (as in the Zivid bin data).

use std::path::Path;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{DataError, Result, read_json};

/// Pinhole intrinsics in pixels (OpenCV convention: x right, y down, z forward).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

impl Intrinsics {
    /// Row-major 3×3 camera matrix, as BOP's `cam_K`.
    pub fn cam_k(&self) -> [f32; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }

    /// The pixel `(u, v)` a camera-frame point (z > 0) projects to; pixel centres at integers.
    #[inline]
    pub fn project(&self, p: &Point3<f32>) -> (f32, f32) {
        (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }

    /// The camera-frame point seen at pixel `(u, v)` at depth `z`: `((u − cx)·z/fx,
    /// (v − cy)·z/fy, z)`.
    #[inline]
    pub fn back_project(&self, u: f32, v: f32, z: f32) -> Point3<f32> {
        Point3::new((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)
    }

    pub fn from_cam_k(k: &[f32; 9]) -> Self {
        Self {
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
        }
    }

    /// What every camera must satisfy: finite entries and positive focal lengths (a negative
    /// one would mirror the scene, zero would put every point at infinity).
    pub fn check(&self) -> Result<(), String> {
        if ![self.fx, self.fy, self.cx, self.cy]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err("the camera matrix holds a NaN or infinite number".into());
        }
        if !(self.fx > 0.0 && self.fy > 0.0) {
            return Err(format!(
                "the focal lengths fx = {}, fy = {} must be positive (pixels); a negative one mirrors the scene",
                self.fx, self.fy
            ));
        }
        Ok(())
    }

    /// [`Intrinsics::check`], and the principal point must lie inside a `width × height` image
    /// (a camera matrix for another resolution or a swapped cx/cy otherwise goes unnoticed).
    pub fn check_for_image(&self, width: u32, height: u32) -> Result<(), String> {
        self.check()?;
        if !(0.0..=width as f32).contains(&self.cx) || !(0.0..=height as f32).contains(&self.cy) {
            return Err(format!(
                "the principal point ({}, {}) lies outside the {width}×{height} image: \
                 the intrinsics are for another image size (or cx and cy are swapped)",
                self.cx, self.cy
            ));
        }
        Ok(())
    }

    /// [`Intrinsics::check_for_image`] for the image a cloud is made from: the principal point
    /// must also lie near the centre, as every camera's does, not at an edge.
    pub fn check_for_depth_image(&self, width: u32, height: u32) -> Result<(), String> {
        self.check_for_image(width, height)?;
        // A camera's principal point lies near its image's centre; one at the image's edge
        // means the image is a fraction of the size the intrinsics are for (a half-size PNG
        // puts (cx, cy) at its bottom-right corner).
        let (w, h) = (width as f32, height as f32);
        let edge = |c: f32, size: f32| c < EDGE_SHARE * size || c > (1.0 - EDGE_SHARE) * size;
        if edge(self.cx, w) || edge(self.cy, h) {
            return Err(format!(
                "the principal point ({}, {}) lies at the edge of the {width}×{height} image, not near its centre: the intrinsics are for another image size (about {:.0}×{:.0})",
                self.cx,
                self.cy,
                2.0 * self.cx,
                2.0 * self.cy
            ));
        }
        Ok(())
    }
}

/// A principal point closer than this share of the image size to an edge is refused.
const EDGE_SHARE: f32 = 0.1;

/// A row-major 3×3 camera matrix opde's pinhole model can use: `[fx 0 cx; 0 fy cy; 0 0 1]` with
/// finite entries and positive focal lengths.
pub fn check_cam_k(k: &[f32; 9]) -> Result<(), String> {
    if !k.iter().all(|v| v.is_finite()) {
        return Err("the camera matrix holds a NaN or infinite number".into());
    }
    Intrinsics::from_cam_k(k).check()?;
    if k[1].abs() > 1e-6 * k[0] || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(format!(
            "the camera matrix must be [fx 0 cx; 0 fy cy; 0 0 1] (row-major, no skew), got {k:?}"
        ));
    }
    Ok(())
}

/// Plausible depth scales, mm per depth unit: 1e-4 (a 16-bit image 6.5 mm deep) to 100 (6.5 km).
pub const DEPTH_SCALE_RANGE: std::ops::RangeInclusive<f32> = 1e-4..=100.0;

/// A depth scale must be a positive, finite, plausible number of mm per depth unit.
pub fn check_depth_scale(scale: f32) -> Result<(), String> {
    if !(scale.is_finite() && DEPTH_SCALE_RANGE.contains(&scale)) {
        return Err(format!(
            "depth_scale {scale} is not a plausible number of mm per depth unit (expected {} to {}; \
             BOP's default is 1, a Zivid image's 0.1)",
            DEPTH_SCALE_RANGE.start(),
            DEPTH_SCALE_RANGE.end()
        ));
    }
    Ok(())
}

/// What an intrinsics file says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraFile {
    pub intrinsics: Intrinsics,
    /// mm per depth unit, when the file gives it.
    pub depth_scale: Option<f32>,
    /// (width, height), when the file gives it.
    pub image_size: Option<(u32, u32)>,
}

pub fn read_intrinsics(path: &Path) -> Result<CameraFile> {
    let value: Value = read_json(path)?;
    parse_intrinsics(path, &value)
}

pub fn parse_intrinsics(path: &Path, value: &Value) -> Result<CameraFile> {
    let bad = |m: &str| DataError::invalid(path, m.to_string());
    let obj = value
        .as_object()
        .ok_or_else(|| bad("an intrinsics file must be a JSON object"))?;
    // A whole scene_camera.json: {"0": {"cam_K": ...}, ...} — use the first image's entry.
    if !obj.contains_key("cam_K") && !obj.contains_key("camera_mat") {
        if let Some(first) = obj.values().find(|v| v.get("cam_K").is_some()) {
            return parse_intrinsics(path, first);
        }
        return Err(bad(
            "no camera matrix: expected \"cam_K\" (BOP, 9 numbers row-major) or \"camera_mat\" (3×3 rows)",
        ));
    }
    let numbers = |v: &Value| -> Option<Vec<f32>> {
        v.as_array()?
            .iter()
            .flat_map(|x| match x.as_array() {
                Some(row) => row.iter().map(|y| y.as_f64()).collect::<Vec<_>>(),
                None => vec![x.as_f64()],
            })
            .map(|x| x.map(|x| x as f32))
            .collect()
    };
    let k = obj
        .get("cam_K")
        .or_else(|| obj.get("camera_mat"))
        .and_then(numbers)
        .filter(|k| k.len() == 9)
        .ok_or_else(|| bad("the camera matrix must hold 9 numbers (3×3)"))?;
    let k: [f32; 9] = k.try_into().expect("9 numbers");
    check_cam_k(&k).map_err(|m| bad(&m))?;
    let intrinsics = Intrinsics::from_cam_k(&k);
    let depth_scale = match obj.get("depth_scale") {
        None => None,
        Some(v) => {
            let s = v
                .as_f64()
                .ok_or_else(|| bad(&format!("depth_scale must be a number, got {v}")))?
                as f32;
            check_depth_scale(s).map_err(|m| bad(&m))?;
            Some(s)
        }
    };
    let image_size = match obj.get("image_size") {
        None => None,
        Some(v) => {
            let size = v
                .as_array()
                .filter(|a| a.len() == 2)
                .and_then(|a| {
                    let w = a[0].as_u64().filter(|&w| w > 0 && w <= u32::MAX as u64)?;
                    let h = a[1].as_u64().filter(|&h| h > 0 && h <= u32::MAX as u64)?;
                    Some((w as u32, h as u32))
                })
                .ok_or_else(|| {
                    bad(&format!(
                        "image_size must be [width, height] in whole pixels, got {v}"
                    ))
                })?;
            intrinsics
                .check_for_image(size.0, size.1)
                .map_err(|m| bad(&m))?;
            Some(size)
        }
    };
    Ok(CameraFile {
        intrinsics,
        depth_scale,
        image_size,
    })
}
