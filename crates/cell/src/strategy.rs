//! The paper's re-orientation strategy (its activity diagram), one grasp per step, from the
//! beliefs only: insert the most certain insertable part; else align the most certain part that
//! is not insertable; else, when nothing is certain, flip the most visible part. Only parts whose
//! approach is free in the observed depth are grasped (a flip falls back to the most visible part
//! at all), and a grasp point that failed is not tried again until the bin changes.

use nalgebra::{Point3, UnitQuaternion};
use opde_geom::Pose;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::gripper::{GraspGeometry, Gripper, Insertability};
use crate::observation::Observation;
use crate::scorer::Belief;

/// Height a flipped part is dropped from above the surface under it, mm.
const FLIP_DROP_MM: f32 = 10.0;
/// Height an aligned part is set down from, mm (the gripper lets go just above the pile).
const ALIGN_DROP_MM: f32 = 2.0;
/// A grasp point this close to one that failed is not tried again, mm …
const FAILED_RADIUS_MM: f32 = 5.0;
/// … until a grasp or a release within this many footprints of it has changed the bin there.
const CHANGED_FOOTPRINTS: f32 = 2.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActionKind {
    Insert,
    Align,
    Flip,
}

impl ActionKind {
    pub fn name(&self) -> &'static str {
        match self {
            ActionKind::Insert => "insert",
            ActionKind::Align => "align",
            ActionKind::Flip => "flip",
        }
    }
}

/// One grasp: which detection, the pose it is believed to have, and for a re-orientation where
/// the gripper lets go of it (world frame).
#[derive(Debug, Clone, PartialEq)]
pub struct Action {
    pub kind: ActionKind,
    pub detection: usize,
    pub world_from_obj_believed: Pose,
    pub release: Option<Pose>,
    /// The belief's confidence (1 for the baseline).
    pub confidence: f32,
}

pub struct Strategy {
    pub insertability: Insertability,
    pub gripper: Gripper,
    /// Grasp points (world) that failed, until the bin changes near them.
    failed: Vec<Point3<f32>>,
    /// The strategy's own randomness: a flip's new orientation.
    rng: ChaCha8Rng,
}

impl Strategy {
    pub fn new(insertability: Insertability, gripper: Gripper, seed: u64) -> Self {
        Self {
            insertability,
            gripper,
            failed: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Tells the strategy how its last grasp went: a failed grasp point is avoided until a
    /// successful grasp or a release near it has changed the bin there.
    pub fn grasp_done(&mut self, action: &Action, part: &GraspGeometry, succeeded: bool) {
        let at = part.grasp_point(&action.world_from_obj_believed);
        if !succeeded {
            self.failed.push(at);
            return;
        }
        let near = CHANGED_FOOTPRINTS * part.footprint(&self.gripper);
        let released = action.release.map(|r| part.grasp_point(&r));
        self.failed.retain(|f| {
            let far = |p: &Point3<f32>| (f.xy() - p.xy()).norm() > near;
            far(&at) && released.as_ref().is_none_or(far)
        });
    }

    /// The next grasp, or `None` when nothing is detected (or every detection's grasp failed).
    pub fn choose(
        &mut self,
        obs: &Observation,
        beliefs: &[Belief],
        part: &GraspGeometry,
        bin_inner_mm: [f32; 3],
    ) -> Option<Action> {
        let view = obs.view();
        let world_from_cam = obs.cam_from_world.inverse();
        struct Candidate {
            i: usize,
            world_from_obj: Pose,
            free: bool,
        }
        let candidates: Vec<Candidate> = beliefs
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let world_from_obj = world_from_cam * b.cam_from_obj;
                Candidate {
                    i,
                    world_from_obj,
                    free: part.approach_free(&world_from_obj, &view, &self.gripper),
                }
            })
            .filter(|c| {
                let g = part.grasp_point(&c.world_from_obj);
                self.failed
                    .iter()
                    .all(|f| (f - g).norm() > FAILED_RADIUS_MM)
            })
            .collect();
        // Most certain first; among equals (the baseline believes everything) the most visible.
        let rank = |c: &&Candidate| {
            (
                beliefs[c.i].confidence,
                obs.detections[c.i].visible_px,
                std::cmp::Reverse(c.i),
            )
        };
        let best = |pick: &dyn Fn(&Candidate) -> bool| {
            candidates.iter().filter(|c| pick(c)).max_by(|a, b| {
                let (ra, rb) = (rank(a), rank(b));
                ra.0.total_cmp(&rb.0)
                    .then(ra.1.cmp(&rb.1))
                    .then(ra.2.cmp(&rb.2))
            })
        };
        let insertable = |c: &Candidate| self.insertability.allows(&c.world_from_obj, &part.frame);
        let certain = |c: &Candidate| beliefs[c.i].is_certain() && c.free;
        let action = |kind, c: &Candidate, release| Action {
            kind,
            detection: c.i,
            world_from_obj_believed: c.world_from_obj,
            release,
            confidence: beliefs[c.i].confidence,
        };
        if let Some(c) = best(&|c| certain(c) && insertable(c)) {
            return Some(action(ActionKind::Insert, c, None));
        }
        let gripper = self.gripper;
        let release = |c: &Candidate, turn, drop_mm| {
            let at = &c.world_from_obj;
            Some(part.release_pose(at, turn, &view, &gripper, bin_inner_mm, drop_mm))
        };
        if let Some(c) = best(&|c| certain(c) && !insertable(c)) {
            let turn = self.insertability.alignment(&c.world_from_obj, &part.frame);
            return Some(action(
                ActionKind::Align,
                c,
                release(c, turn, ALIGN_DROP_MM),
            ));
        }
        // Nothing certain: flip the most visible part (whose approach is free if any is).
        let by_visibility = |pick: &dyn Fn(&Candidate) -> bool| {
            candidates
                .iter()
                .filter(|c| pick(c))
                .max_by_key(|c| (obs.detections[c.i].visible_px, std::cmp::Reverse(c.i)))
        };
        let c = by_visibility(&|c| c.free).or_else(|| by_visibility(&|_| true))?;
        let turn: UnitQuaternion<f32> = opde_synth::physics::random_rotation(&mut self.rng);
        Some(action(ActionKind::Flip, c, release(c, turn, FLIP_DROP_MM)))
    }
}
