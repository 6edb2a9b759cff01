//! What the strategy and the pictures see of the cell: the estimator's detections, the camera's
//! observation (no truth), and how a step ended. Kept apart from the cell so that the strategy
//! and the pictures depend on it, not on the cell that uses them.

use opde_data::intrinsics::Intrinsics;
use opde_geom::{Pose, SceneCloud, TriMesh};
use opde_synth::render::coverage;
use serde::{Deserialize, Serialize};

use crate::gripper::DepthView;

/// One part the estimator found.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// The estimator's initial pose.
    pub cam_from_obj_init: Pose,
    /// Pixels of the part in view (its detection mask).
    pub visible_px: usize,
}

/// What the strategy may look at: the depth the camera took, its cloud, the camera's pose in the
/// cell (calibrated), and the estimator's detections. No truth.
pub struct Observation {
    pub width: u32,
    pub height: u32,
    pub intrinsics: Intrinsics,
    pub cam_from_world: Pose,
    /// The noisy depth, mm (0: no data).
    pub depth_mm: Vec<f32>,
    /// Indexed once per observation: every detection is cropped from it.
    pub cloud: SceneCloud,
    pub detections: Vec<Detection>,
}

impl Observation {
    pub fn view(&self) -> DepthView<'_> {
        DepthView {
            width: self.width,
            height: self.height,
            intrinsics: self.intrinsics,
            cam_from_world: self.cam_from_world,
            depth_mm: &self.depth_mm,
            ignore: None,
        }
    }

    /// The share of a detected part the camera sees: the detection's pixels against the
    /// silhouette `mesh` would have, unoccluded, in the pose it is believed in (`cam_from_obj`).
    /// 1 for a part in the open; a neighbour over part of it lowers it. Capped at 1 (a
    /// believed pose a little off may cover a pixel fewer than the detection).
    pub fn seen_share(&self, detection: usize, mesh: &TriMesh, cam_from_obj: &Pose) -> f32 {
        let full = coverage(
            mesh,
            cam_from_obj,
            &self.intrinsics,
            self.width,
            self.height,
        )
        .count();
        if full == 0 {
            return 0.0;
        }
        (self.detections[detection].visible_px as f32 / full as f32).min(1.0)
    }
}

/// How a step ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "result", rename_all = "kebab-case")]
pub enum StepResult {
    Inserted {
        correct: bool,
    },
    /// The in-hand check caught a wrong insertion; the part was dropped back.
    Caught,
    /// Re-placed; whether the part truly is insertable now.
    Aligned {
        insertable_now: bool,
    },
    Flipped,
    /// The grasp did not hold: `occluded` (something above the part) or `missed` (the believed
    /// grasp point is off the part).
    Failed {
        why: String,
    },
}
