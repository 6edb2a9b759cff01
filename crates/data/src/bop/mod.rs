//! BOP datasets (https://bop.felk.cvut.cz format): per-scene `scene_camera.json`,
//! `scene_gt.json`, `scene_gt_info.json`, `depth/*.png`, `mask_visib/*.png`, and the dataset's
//! `models/obj_NNNNNN.ply` with `models_info.json`.

mod digest;
mod models_info;
mod scene;

pub use digest::SplitDigest;

pub use models_info::{
    ContinuousSymmetry, ModelInfo, ModelsInfo, continuous_axis_beside, read_models_info,
    write_models_info,
};
pub use scene::{
    BopScene, GtInfo, GtInstance, SceneCamera, read_scene_noise, scene_noise_path,
    write_scene_noise,
};

use std::path::{Path, PathBuf};

use std::collections::BTreeMap;

use crate::ObjectSpec;
use crate::error::{DataError, Result, read_json};

/// A BOP dataset folder: `models/` plus split folders of scenes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BopDataset {
    pub root: PathBuf,
}

impl BopDataset {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    pub fn models_dir(&self) -> PathBuf {
        self.root.join("models")
    }

    pub fn models_info_path(&self) -> PathBuf {
        self.models_dir().join("models_info.json")
    }

    pub fn model_path(&self, obj_id: u32) -> PathBuf {
        self.models_dir().join(format!("obj_{obj_id:06}.ply"))
    }

    pub fn scene_dir(&self, split: &str, scene_id: u32) -> PathBuf {
        self.root.join(split).join(format!("{scene_id:06}"))
    }

    /// The scene ids of a split, ascending (folders named by six digits).
    pub fn scene_ids(&self, split: &str) -> Result<Vec<u32>> {
        let dir = self.root.join(split);
        let entries =
            std::fs::read_dir(&dir).map_err(|e| DataError::io(&dir, "list the split folder", e))?;
        let mut ids: Vec<u32> = entries
            .filter_map(|e| e.ok())
            .filter(|e| e.path().is_dir())
            .filter_map(|e| e.file_name().to_str().and_then(|n| n.parse().ok()))
            .collect();
        ids.sort_unstable();
        Ok(ids)
    }
}

impl BopDataset {
    /// `models/opde_objects.json`: opde's object specs by BOP obj_id.
    pub fn objects_path(&self) -> PathBuf {
        self.models_dir().join("opde_objects.json")
    }

    /// The object specs of the dataset (`models/opde_objects.json`), each checked.
    pub fn object_specs(&self) -> Result<BTreeMap<u32, ObjectSpec>> {
        let path = self.objects_path();
        let raw: BTreeMap<String, ObjectSpec> = read_json(&path)?;
        raw.into_iter()
            .map(|(id, spec)| {
                let id: u32 = id.parse().map_err(|_| {
                    DataError::invalid(&path, format!("obj_id {id:?} is not a number"))
                })?;
                spec.validate()
                    .map_err(|m| DataError::invalid(&path, format!("object {id}: {m}")))?;
                Ok((id, spec))
            })
            .collect()
    }

    /// The spec of `obj_id`, or of the dataset's only object when `obj_id` is `None`.
    pub fn object(&self, obj_id: Option<u32>) -> Result<(u32, ObjectSpec)> {
        let mut specs = self.object_specs()?;
        let ids: Vec<String> = specs.keys().map(u32::to_string).collect();
        let path = self.objects_path();
        match obj_id {
            Some(id) => specs.remove(&id).map(|s| (id, s)).ok_or_else(|| {
                DataError::invalid(
                    &path,
                    format!("no object {id}; objects here: {}", ids.join(", ")),
                )
            }),
            None if specs.len() == 1 => Ok(specs.pop_first().expect("one")),
            None => Err(DataError::invalid(
                &path,
                format!(
                    "the dataset holds objects {}: pick one with --obj-id",
                    ids.join(", ")
                ),
            )),
        }
    }
}

/// `depth/NNNNNN.png` of a scene folder.
pub fn depth_path(scene_dir: &Path, image_id: u32) -> PathBuf {
    scene_dir.join("depth").join(format!("{image_id:06}.png"))
}

/// `mask_visib/NNNNNN_MMMMMM.png` of a scene folder.
pub fn mask_visib_path(scene_dir: &Path, image_id: u32, instance: usize) -> PathBuf {
    scene_dir
        .join("mask_visib")
        .join(format!("{image_id:06}_{instance:06}.png"))
}
