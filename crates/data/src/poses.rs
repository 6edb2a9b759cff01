//! Initial-pose files for `opde predict`: what a pose estimator said, in millimetres.
//!
//! Accepted layouts (JSON):
//! - a list of entries, each either BOP-style `{"cam_R_m2c": [9, row-major], "cam_t_m2c": [3]}`
//!   or `{"cam_from_obj": [[4], [4], [4], [4]]}`, optionally with `"obj_id"`;
//! - a BOP `scene_gt.json`-style map from image id to such a list (pick the image).

use std::collections::BTreeMap;
use std::path::Path;

use opde_geom::Pose;
use opde_geom::nalgebra::Matrix3;
use opde_geom::pose::{pose_from_matrix, pose_from_rt};
use serde::Deserialize;

use crate::error::{DataError, Result, read_bytes};

/// Largest `‖RᵀR − I‖` (Frobenius) accepted for a rotation read from a file.
pub const ORTHONORMAL_TOLERANCE: f32 = 1e-3;

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum Entry {
    Rt {
        #[serde(rename = "cam_R_m2c")]
        r: [f32; 9],
        #[serde(rename = "cam_t_m2c")]
        t: [f32; 3],
        #[serde(default)]
        obj_id: Option<u32>,
    },
    Matrix {
        cam_from_obj: [[f32; 4]; 4],
        #[serde(default)]
        obj_id: Option<u32>,
    },
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum PosesFile {
    List(Vec<Entry>),
    PerImage(BTreeMap<String, Vec<Entry>>),
}

/// One initial pose as read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialPose {
    pub cam_from_obj: Pose,
    pub obj_id: Option<u32>,
}

/// Reads the poses of a poses file; for a per-image map `image` picks the list (it may be
/// omitted when the map holds one image). Every rotation must be orthonormal with det +1.
pub fn read_poses(path: &Path, image: Option<u32>) -> Result<Vec<InitialPose>> {
    let bytes = read_bytes(path)?;
    let file: PosesFile = serde_json::from_slice(&bytes).map_err(|e| {
        DataError::invalid(
            path,
            format!(
                "not a poses file ({e}): expected a list of {{cam_R_m2c, cam_t_m2c}} or \
                 {{cam_from_obj: 4×4}} entries in mm, or a scene_gt.json-style map of them"
            ),
        )
    })?;
    let entries = match file {
        PosesFile::List(list) => list,
        PosesFile::PerImage(mut map) => {
            let key = match (image, map.len()) {
                (Some(id), _) => id.to_string(),
                (None, 1) => map.keys().next().cloned().unwrap_or_default(),
                (None, n) => {
                    return Err(DataError::invalid(
                        path,
                        format!("the file holds poses for {n} images: pick one with --image"),
                    ));
                }
            };
            map.remove(&key).ok_or_else(|| {
                let ids: Vec<&str> = map.keys().take(10).map(String::as_str).collect();
                DataError::invalid(
                    path,
                    format!("no poses for image {key}; images here: {}", ids.join(", ")),
                )
            })?
        }
    };
    if entries.is_empty() {
        return Err(DataError::invalid(path, "the file holds no poses"));
    }
    entries
        .into_iter()
        .enumerate()
        .map(|(i, e)| entry_pose(e).map_err(|m| DataError::invalid(path, format!("pose {i}: {m}"))))
        .collect()
}

fn entry_pose(entry: Entry) -> std::result::Result<InitialPose, String> {
    let (cam_from_obj, obj_id) = match entry {
        Entry::Rt { r, t, obj_id } => {
            check_finite(&r, &t)?;
            check_rotation(&Matrix3::from_row_slice(&r))?;
            (pose_from_rt(&r, &t), obj_id)
        }
        Entry::Matrix {
            cam_from_obj,
            obj_id,
        } => {
            let flat: Vec<f32> = cam_from_obj.iter().flatten().copied().collect();
            check_finite(&flat, &[])?;
            let r = Matrix3::from_fn(|i, j| cam_from_obj[i][j]);
            check_rotation(&r)?;
            let pose = pose_from_matrix(&cam_from_obj)
                .ok_or("cam_from_obj is not rigid: its bottom row must be 0 0 0 1")?;
            (pose, obj_id)
        }
    };
    Ok(InitialPose {
        cam_from_obj,
        obj_id,
    })
}

fn check_finite(a: &[f32], b: &[f32]) -> std::result::Result<(), String> {
    if a.iter().chain(b).all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err("holds a NaN or infinite number".into())
    }
}

fn check_rotation(r: &Matrix3<f32>) -> std::result::Result<(), String> {
    let err = (r.transpose() * r - Matrix3::identity()).norm();
    if err > ORTHONORMAL_TOLERANCE {
        return Err(format!(
            "the rotation is not orthonormal (‖RᵀR − I‖ = {err:.4} > {ORTHONORMAL_TOLERANCE}): \
             give a rotation matrix (row-major), not a scaled or sheared one"
        ));
    }
    if r.determinant() < 0.0 {
        return Err("the rotation is a reflection (det −1): check the handedness".into());
    }
    Ok(())
}
