//! One BOP scene folder: cameras, ground-truth poses and their visibility statistics.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use opde_geom::Pose;
use opde_geom::pose::{pose_from_rt, pose_to_rt};
use serde::{Deserialize, Serialize};

use opde_geom::PointCloud;

use crate::depth::{DepthImage, depth_to_cloud};
use crate::error::{DataError, Result, read_json, write_json};
use crate::intrinsics::{Intrinsics, check_cam_k, check_depth_scale};
use opde_geom::GeomError;

/// One image's camera (`scene_camera.json` entry).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneCamera {
    #[serde(rename = "cam_K")]
    pub cam_k: [f32; 9],
    /// mm per depth unit.
    pub depth_scale: f32,
    #[serde(rename = "cam_R_w2c", default, skip_serializing_if = "Option::is_none")]
    pub cam_r_w2c: Option<[f32; 9]>,
    #[serde(rename = "cam_t_w2c", default, skip_serializing_if = "Option::is_none")]
    pub cam_t_w2c: Option<[f32; 3]>,
}

impl SceneCamera {
    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics::from_cam_k(&self.cam_k)
    }

    /// What a camera must satisfy before a depth image is back-projected with it.
    pub fn check(&self) -> std::result::Result<(), String> {
        check_cam_k(&self.cam_k)?;
        check_depth_scale(self.depth_scale)
    }

    /// The camera-frame cloud (mm) of a depth image taken by this camera, with image-space
    /// normals; pixels without depth are left out. An error when the camera is unusable or its
    /// principal point lies outside the image (intrinsics for another resolution).
    pub fn cloud(&self, depth: &DepthImage) -> std::result::Result<PointCloud, String> {
        self.check()?;
        self.intrinsics()
            .check_for_depth_image(depth.width, depth.height)?;
        Ok(depth_to_cloud(depth, &self.intrinsics(), self.depth_scale).to_cloud())
    }
}

/// One ground-truth instance (`scene_gt.json` entry); rotation row-major, translation in mm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtInstance {
    #[serde(rename = "cam_R_m2c")]
    pub cam_r_m2c: [f32; 9],
    #[serde(rename = "cam_t_m2c")]
    pub cam_t_m2c: [f32; 3],
    pub obj_id: u32,
}

impl GtInstance {
    pub fn new(cam_from_obj: &Pose, obj_id: u32) -> Self {
        let (cam_r_m2c, cam_t_m2c) = pose_to_rt(cam_from_obj);
        Self {
            cam_r_m2c,
            cam_t_m2c,
            obj_id,
        }
    }

    /// The pose; an error when the file's rotation is not one or a number is not finite
    /// ([`BopScene::read`] checks every instance, so a read scene's poses are all valid).
    pub fn cam_from_obj(&self) -> std::result::Result<Pose, GeomError> {
        pose_from_rt(&self.cam_r_m2c, &self.cam_t_m2c)
    }
}

/// Visibility statistics of one instance (`scene_gt_info.json` entry).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtInfo {
    pub bbox_obj: [i32; 4],
    pub bbox_visib: [i32; 4],
    pub px_count_all: u64,
    pub px_count_valid: u64,
    pub px_count_visib: u64,
    pub visib_fract: f32,
}

/// A scene folder's three JSON files (`scene_gt_info.json` may be absent).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BopScene {
    pub cameras: BTreeMap<u32, SceneCamera>,
    pub gt: BTreeMap<u32, Vec<GtInstance>>,
    pub gt_info: Option<BTreeMap<u32, Vec<GtInfo>>>,
}

fn files(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    (
        dir.join("scene_camera.json"),
        dir.join("scene_gt.json"),
        dir.join("scene_gt_info.json"),
    )
}

impl BopScene {
    /// Reads a scene folder. `scene_camera.json` is required; `scene_gt.json` is required too
    /// unless `require_gt` is false (a scene to predict on has no ground truth).
    pub fn read(dir: &Path, require_gt: bool) -> Result<Self> {
        let (cam, gt_path, info) = files(dir);
        let cameras: BTreeMap<u32, SceneCamera> = read_json(&cam)?;
        let gt: BTreeMap<u32, Vec<GtInstance>> = if require_gt || gt_path.exists() {
            read_json(&gt_path)?
        } else {
            BTreeMap::new()
        };
        let gt_info: Option<BTreeMap<u32, Vec<GtInfo>>> = if info.exists() {
            Some(read_json(&info)?)
        } else {
            None
        };
        for (image, camera) in &cameras {
            camera
                .check()
                .map_err(|m| DataError::invalid(&cam, format!("image {image}: {m}")))?;
        }
        for (image, instances) in &gt {
            for (i, instance) in instances.iter().enumerate() {
                instance.cam_from_obj().map_err(|e| {
                    DataError::invalid(&gt_path, format!("image {image}, instance {i}: {e}"))
                })?;
            }
        }
        if let Some(info_map) = &gt_info {
            for (image, instances) in &gt {
                let n = info_map.get(image).map_or(0, Vec::len);
                if n != instances.len() {
                    return Err(DataError::invalid(
                        &info,
                        format!(
                            "image {image} has {} instances in scene_gt.json but {n} here",
                            instances.len()
                        ),
                    ));
                }
            }
        }
        Ok(Self {
            cameras,
            gt,
            gt_info,
        })
    }

    /// Writes the scene's JSON files into `dir` (created when missing).
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir)
            .map_err(|e| DataError::io(dir, "create the scene folder", e))?;
        let (cam, gt, info) = files(dir);
        write_json(&cam, &self.cameras)?;
        write_json(&gt, &self.gt)?;
        if let Some(i) = &self.gt_info {
            write_json(&info, i)?;
        }
        Ok(())
    }

    /// The camera of one image, or an error naming the image and the ids that exist.
    pub fn camera(&self, dir: &Path, image_id: u32) -> Result<&SceneCamera> {
        self.cameras.get(&image_id).ok_or_else(|| {
            let ids: Vec<String> = self.cameras.keys().take(10).map(u32::to_string).collect();
            DataError::invalid(
                dir.join("scene_camera.json"),
                format!("no image {image_id}; images here: {}", ids.join(", ")),
            )
        })
    }
}

/// `scene_noise.json` of a scene folder (opde's own, beside BOP's files).
pub fn scene_noise_path(dir: &Path) -> std::path::PathBuf {
    dir.join("scene_noise.json")
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct ImageNoise {
    depth_factor: f32,
}

/// Writes the depth-scale factor the simulated sensor applied to each image: truth about the
/// sensor (every point moved along its ray by it), for evaluations of pose refinement only.
pub fn write_scene_noise(dir: &Path, factors: &BTreeMap<u32, f32>) -> Result<()> {
    let map: BTreeMap<String, ImageNoise> = factors
        .iter()
        .map(|(id, &depth_factor)| (id.to_string(), ImageNoise { depth_factor }))
        .collect();
    write_json(&scene_noise_path(dir), &map)
}

/// The depth-scale factor per image from `scene_noise.json`; `None` when the scene has no such
/// file (real data, datasets made before it existed).
pub fn read_scene_noise(dir: &Path) -> Result<Option<BTreeMap<u32, f32>>> {
    let path = scene_noise_path(dir);
    if !path.exists() {
        return Ok(None);
    }
    let map: BTreeMap<String, ImageNoise> = read_json(&path)?;
    let mut out = BTreeMap::new();
    for (k, v) in map {
        let id: u32 = k
            .parse()
            .map_err(|_| DataError::invalid(&path, format!("image id {k:?} is not a number")))?;
        if !(v.depth_factor.is_finite() && (0.5..=2.0).contains(&v.depth_factor)) {
            return Err(DataError::invalid(
                &path,
                format!(
                    "depth_factor {} of image {id} is not within 0.5..2",
                    v.depth_factor
                ),
            ));
        }
        out.insert(id, v.depth_factor);
    }
    Ok(Some(out))
}
