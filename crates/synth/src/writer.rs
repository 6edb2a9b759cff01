//! Writes a scene as a BOP scene folder: `scene_camera.json`, `scene_gt.json`,
//! `scene_gt_info.json`, `depth/000000.png`, `mask/` and `mask_visib/` (one PNG per instance),
//! `scene_noise.json` (opde's own: the sensor's depth-scale factor per image, truth that only
//! evaluations read) and `preview/000000.png`. Each scene holds one image, id 0.

use std::collections::BTreeMap;
use std::path::Path;

use opde_data::bop::{
    BopScene, GtInfo, GtInstance, SceneCamera, depth_path, mask_visib_path, write_scene_noise,
};
use opde_data::depth::{DepthImage, encode_depth_png};
use opde_geom::pose::pose_to_rt;

use crate::SynthError;
use crate::camera::CameraConfig;
use crate::preview::{encode_mask, encode_preview};
use crate::scene::Scene;

pub const IMAGE_ID: u32 = 0;

fn write(path: &Path, bytes: &[u8]) -> Result<(), SynthError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|source| SynthError::Unwritable {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    std::fs::write(path, bytes).map_err(|source| SynthError::Unwritable {
        path: path.to_path_buf(),
        source,
    })
}

/// `mask/NNNNNN_MMMMMM.png`: the instance's full silhouette.
pub fn mask_path(scene_dir: &Path, image_id: u32, instance: usize) -> std::path::PathBuf {
    scene_dir
        .join("mask")
        .join(format!("{image_id:06}_{instance:06}.png"))
}

pub fn preview_path(scene_dir: &Path) -> std::path::PathBuf {
    scene_dir.join("preview").join(format!("{IMAGE_ID:06}.png"))
}

pub fn write_scene(
    dir: &Path,
    scene: &Scene,
    camera: &CameraConfig,
    depth_scale: f32,
    obj_id: u32,
) -> Result<(), SynthError> {
    let (w, h) = (camera.width, camera.height);
    let (r, t) = pose_to_rt(&scene.cam_from_world);
    let mut bop = BopScene::default();
    bop.cameras.insert(
        IMAGE_ID,
        SceneCamera {
            cam_k: camera.intrinsics.cam_k(),
            depth_scale,
            cam_r_w2c: Some(r),
            cam_t_w2c: Some(t),
        },
    );
    bop.gt.insert(
        IMAGE_ID,
        scene
            .instances
            .iter()
            .map(|i| GtInstance::new(&i.cam_from_obj, obj_id))
            .collect(),
    );
    let infos = scene
        .instances
        .iter()
        .map(|i| GtInfo {
            bbox_obj: i.full.bbox,
            bbox_visib: i.bbox_visib,
            px_count_all: i.full.count() as u64,
            px_count_valid: i.valid as u64,
            px_count_visib: i.visible as u64,
            visib_fract: i.visib_fract(),
        })
        .collect();
    bop.gt_info = Some(BTreeMap::from([(IMAGE_ID, infos)]));
    std::fs::create_dir_all(dir).map_err(|source| SynthError::Unwritable {
        path: dir.to_path_buf(),
        source,
    })?;
    bop.write(dir)?;
    write_scene_noise(dir, &BTreeMap::from([(IMAGE_ID, scene.depth_factor)]))?;

    let image = DepthImage {
        width: w,
        height: h,
        data: scene.depth.clone(),
    };
    write(&depth_path(dir, IMAGE_ID), &encode_depth_png(&image))?;
    for (k, inst) in scene.instances.iter().enumerate() {
        let id = (k + 1) as u16;
        write(
            &mask_path(dir, IMAGE_ID, k),
            &encode_mask(w, h, |x, y| inst.full.contains(x as i32, y as i32)),
        )?;
        write(
            &mask_visib_path(dir, IMAGE_ID, k),
            &encode_mask(w, h, |x, y| scene.clean.ids[(y * w + x) as usize] == id),
        )?;
    }
    write(
        &preview_path(dir),
        &encode_preview(w, h, &scene.depth, &scene.clean.ids),
    )
}
