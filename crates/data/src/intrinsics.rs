//! Pinhole camera intrinsics and the intrinsics files opde accepts: BOP `scene_camera`-style
//! `{cam_K, depth_scale}` (also a whole `scene_camera.json`, whose first entry is used) or a
//! `camera_mat` 3×3 with `image_size` (as in the Zivid bin data).

use std::path::Path;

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

    pub fn from_cam_k(k: &[f32; 9]) -> Self {
        Self {
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
        }
    }

    fn is_valid(&self) -> bool {
        [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .all(|v| v.is_finite())
            && self.fx > 0.0
            && self.fy > 0.0
    }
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
    let intrinsics = Intrinsics::from_cam_k(&k.try_into().expect("9 numbers"));
    if !intrinsics.is_valid() {
        return Err(bad(
            "the camera matrix has non-positive or non-finite focal lengths",
        ));
    }
    let depth_scale = obj
        .get("depth_scale")
        .and_then(Value::as_f64)
        .map(|s| s as f32);
    if depth_scale.is_some_and(|s| !(s.is_finite() && s > 0.0)) {
        return Err(bad(
            "depth_scale must be a positive number (mm per depth unit)",
        ));
    }
    let image_size = obj
        .get("image_size")
        .and_then(numbers)
        .filter(|s| s.len() == 2)
        .map(|s| (s[0] as u32, s[1] as u32));
    Ok(CameraFile {
        intrinsics,
        depth_scale,
        image_size,
    })
}
