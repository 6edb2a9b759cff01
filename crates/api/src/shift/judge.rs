//! Whether a certain decision made on a decoy is right: only when the pose it decided is right
//! for the nearest annotated part (issue 27): its centre within 3 mm, its axis within 10° with
//! the same end, and for a pose decision its revolution within 7.5°. A perturbed initial pose
//! that lands nearer another annotated part than its own ([`init_nearer_another_part`]) points
//! at either: a decision on it is right for its own part or, as a decoy's, for the nearest.

use opde_eval::{Decision, Outcome};
use opde_geom::nalgebra::Vector3;
use opde_geom::refine::AxisHalves;
use opde_geom::{Pose, SymmetryFrame};

pub const CENTRE_MM: f32 = 3.0;
pub const AXIS_DEG: f32 = 10.0;
pub const REVOLUTION_DEG: f32 = 7.5;

/// How far a decided pose is from a part: centre (mm), axis (degrees, 180 for the other end)
/// and revolution about the axis (degrees, in [0, 180]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseGap {
    pub centre_mm: f32,
    pub axis_deg: f32,
    pub revolution_deg: f32,
}

impl PoseGap {
    /// Between two `cam_from_sym` poses.
    pub fn between(decided: &Pose, part: &Pose) -> Self {
        let z = |p: &Pose| p.rotation * Vector3::z();
        let axis_deg = z(decided)
            .dot(&z(part))
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        // The revolution: the decided x axis, brought onto the part's frame by the shortest
        // rotation between the axes, against the part's x axis, about its axis.
        let align = opde_geom::nalgebra::UnitQuaternion::rotation_between(&z(decided), &z(part))
            .unwrap_or_else(opde_geom::nalgebra::UnitQuaternion::identity);
        let x = align * (decided.rotation * Vector3::x());
        let (px, py) = (part.rotation * Vector3::x(), part.rotation * Vector3::y());
        let revolution_deg = x.dot(&py).atan2(x.dot(&px)).to_degrees().abs();
        Self {
            centre_mm: (decided.translation.vector - part.translation.vector).norm(),
            axis_deg,
            revolution_deg,
        }
    }
}

/// The part nearest to `decided` (`cam_from_sym`) among `parts` (`cam_from_obj`), as
/// `cam_from_sym`; `None` without parts.
pub fn nearest_part(decided: &Pose, parts: &[Pose], frame: &SymmetryFrame) -> Option<Pose> {
    parts
        .iter()
        .map(|p| p * frame.obj_from_sym())
        .min_by(|a, b| {
            let d = |q: &Pose| (q.translation.vector - decided.translation.vector).norm();
            d(a).total_cmp(&d(b))
        })
}

/// Whether a certain `outcome` on a decoy is right. A reflection decision stands for its half's
/// refined axis; a pose decision for the most likely pose (`cam_from_obj_most_likely`); an
/// n-fold decision for its most likely pose, the revolution taken modulo the fold.
pub fn decoy_decision_is_right(
    outcome: &Outcome,
    halves: &AxisHalves,
    cam_from_obj_most_likely: &Pose,
    parts: &[Pose],
    frame: &SymmetryFrame,
) -> Option<bool> {
    let Outcome::Certain(decision) = outcome else {
        return None;
    };
    let most_likely = cam_from_obj_most_likely * frame.obj_from_sym();
    let (decided, revolution_period) = match decision {
        Decision::Reflection { reflection, .. } => {
            (halves.cam_from_sym[*reflection as usize], None)
        }
        Decision::Pose { .. } => (most_likely, Some(360.0)),
        Decision::NFold { windows, .. } => {
            // n windows k·360°/n apart in a half (the same n in the other half, when the rule
            // takes both): the revolution is right modulo 360°/n.
            let first = windows.first().map_or(0, |w| w.reflection);
            let n = windows
                .iter()
                .filter(|w| w.reflection == first)
                .count()
                .max(1);
            (most_likely, Some(360.0 / n as f32))
        }
    };
    let Some(part) = nearest_part(&decided, parts, frame) else {
        return Some(false);
    };
    let gap = PoseGap::between(&decided, &part);
    let revolution_ok = revolution_period.is_none_or(|period: f32| {
        let r = gap.revolution_deg % period;
        r.min(period - r) <= REVOLUTION_DEG
    });
    Some(gap.centre_mm <= CENTRE_MM && gap.axis_deg <= AXIS_DEG && revolution_ok)
}

/// Whether the initial pose's centre lies nearer another annotated part's centre than its own
/// part's (`cam_from_obj` all; `own` is among `parts`, found by its position). Such a pose, a
/// perturbation of `own` drawn far enough to land on a neighbour, is what a pose estimator
/// gives for the neighbour as much as for `own`: the shift suite counts a decision on it right
/// when it is right for `own`, or, judged as a decoy's, for the part nearest to the decided
/// pose. Decided by the input and the annotation only, never by what was decided.
pub fn init_nearer_another_part(
    cam_from_obj_init: &Pose,
    own: &Pose,
    parts: &[Pose],
    frame: &SymmetryFrame,
) -> bool {
    let centre = frame.centre_in(cam_from_obj_init);
    let own_mm = (frame.centre_in(own) - centre).norm();
    parts
        .iter()
        .filter(|p| (p.translation.vector - own.translation.vector).norm() > 1e-3)
        .any(|p| (frame.centre_in(p) - centre).norm() < own_mm)
}
