//! BOP datasets (https://bop.felk.cvut.cz format): per-scene `scene_camera.json`,
//! `scene_gt.json`, `scene_gt_info.json`, `depth/*.png`, `mask_visib/*.png`, and the dataset's
//! `models/obj_NNNNNN.ply` with `models_info.json`.

mod models_info;
mod scene;

pub use models_info::{
    ContinuousSymmetry, ModelInfo, ModelsInfo, continuous_axis_beside, read_models_info,
    write_models_info,
};
pub use scene::{BopScene, GtInfo, GtInstance, SceneCamera};

use std::path::{Path, PathBuf};

use crate::error::{DataError, Result};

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
