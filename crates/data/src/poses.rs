//! Initial-pose files for `opde predict`: what a pose estimator said, in millimetres.
//!
//! Accepted layouts (JSON):
//! - a list of entries, each either BOP-style `{"cam_R_m2c": [9, row-major], "cam_t_m2c": [3]}`
//!   or `{"cam_from_obj": [[4], [4], [4], [4]]}`, optionally with `"obj_id"`;
//! - a BOP `scene_gt.json`-style map from image id to such a list (pick the image).

use std::collections::BTreeMap;
use std::path::Path;

use opde_geom::Pose;
use opde_geom::pose::{pose_from_matrix, pose_from_rt};
use serde::Deserialize;

use crate::error::{DataError, Result, read_bytes};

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
/// omitted when the map holds one image). Every rotation must be orthonormal with det +1 and
/// every number finite.
pub fn read_poses(path: &Path, image: Option<u32>) -> Result<Vec<InitialPose>> {
    let bytes = read_bytes(path)?;
    let value: serde_json::Value = serde_json::from_slice(&bytes)
        .map_err(|e| DataError::invalid(path, format!("not JSON: {e}")))?;
    parse_poses(path, value, image)
}

/// [`read_poses`] of a JSON value already parsed (a request's `poses`); `path` names it in
/// errors.
pub fn parse_poses(
    path: &Path,
    value: serde_json::Value,
    image: Option<u32>,
) -> Result<Vec<InitialPose>> {
    let file: PosesFile = serde_json::from_value(value.clone())
        .map_err(|_| DataError::invalid(path, explain_layout(&value)))?;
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

const LAYOUTS: &str = "expected a list of {cam_R_m2c: 9 numbers, cam_t_m2c: 3 numbers} or \
                       {cam_from_obj: 4×4} entries in mm, or a scene_gt.json-style map of them";

/// Says which entry of a file that is not a poses file is wrong, and how.
fn explain_layout(value: &serde_json::Value) -> String {
    let entries: Vec<(String, &serde_json::Value)> = match value {
        serde_json::Value::Array(list) => list
            .iter()
            .enumerate()
            .map(|(i, e)| (format!("pose {i}"), e))
            .collect(),
        serde_json::Value::Object(map) => map
            .iter()
            .flat_map(|(image, list)| match list.as_array() {
                Some(l) => l
                    .iter()
                    .enumerate()
                    .map(|(i, e)| (format!("image {image}, pose {i}"), e))
                    .collect::<Vec<_>>(),
                None => vec![(format!("key {image:?}"), list)],
            })
            .collect(),
        _ => return format!("not a poses file: {LAYOUTS}"),
    };
    for (name, e) in entries {
        if serde_json::from_value::<Entry>(e.clone()).is_ok() {
            continue;
        }
        let Some(obj) = e.as_object() else {
            return format!("not a poses file: {name} holds {e}, not a pose; {LAYOUTS}");
        };
        let count = |v: &serde_json::Value| -> Option<usize> {
            let a = v.as_array()?;
            let mut n = 0;
            for x in a {
                match x.as_array() {
                    Some(row) if row.iter().all(serde_json::Value::is_number) => n += row.len(),
                    None if x.is_number() => n += 1,
                    _ => return None,
                }
            }
            Some(n)
        };
        for (key, want) in [("cam_R_m2c", 9), ("cam_t_m2c", 3), ("cam_from_obj", 16)] {
            if let Some(v) = obj.get(key) {
                return match count(v) {
                    Some(n) if n != want => {
                        format!("{name}: {key} must hold {want} numbers, found {n}")
                    }
                    Some(_) => format!(
                        "{name}: {key} has the wrong nesting or a number out of range: {LAYOUTS}"
                    ),
                    None => format!(
                        "{name}: {key} must hold numbers only (found a string, null or a nested list)"
                    ),
                };
            }
        }
        return format!("{name} has none of cam_R_m2c, cam_from_obj: {LAYOUTS}");
    }
    format!("not a poses file: {LAYOUTS}")
}

fn entry_pose(entry: Entry) -> std::result::Result<InitialPose, String> {
    let (cam_from_obj, obj_id) = match entry {
        Entry::Rt { r, t, obj_id } => (pose_from_rt(&r, &t).map_err(|e| e.to_string())?, obj_id),
        Entry::Matrix {
            cam_from_obj,
            obj_id,
        } => (
            pose_from_matrix(&cam_from_obj).map_err(|e| e.to_string())?,
            obj_id,
        ),
    };
    Ok(InitialPose {
        cam_from_obj,
        obj_id,
    })
}
