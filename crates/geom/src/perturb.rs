//! Initial poses as a pose estimator would err: the ground truth with a random reflection, a
//! random revolution and small noise (paper § Training: 1 mm translation, 3° about the two
//! non-revolution axes, 0.5° about the revolution axis, all Gaussian σ). Used by training,
//! evaluation and the demo alike, so all three see the same error model.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::{Pose, SymmetryFrame};

/// Gaussian σ of the initial-pose noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseNoise {
    /// Per camera axis, mm.
    pub translation_mm: f32,
    /// About each of the two axes perpendicular to the symmetry axis, degrees.
    pub tilt_deg: f32,
    /// About the symmetry axis, degrees.
    pub twist_deg: f32,
}

impl Default for PoseNoise {
    /// The paper's values.
    fn default() -> Self {
        Self {
            translation_mm: 1.0,
            tilt_deg: 3.0,
            twist_deg: 0.5,
        }
    }
}

impl PoseNoise {
    pub const NONE: Self = Self {
        translation_mm: 0.0,
        tilt_deg: 0.0,
        twist_deg: 0.0,
    };
}

/// A normal sample of standard deviation `sigma` (Box–Muller; portable, unlike rand_distr's
/// ziggurat tables changing between versions).
pub fn gaussian(rng: &mut (impl Rng + ?Sized), sigma: f32) -> f32 {
    let u1: f32 = rng.random::<f32>().max(f32::MIN_POSITIVE);
    let u2: f32 = rng.random();
    sigma * (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// `cam_from_obj_gt · obj_from_sym · Ry(180°)^flip · Rz(revolution) · R_noise · sym_from_obj`,
/// translated by the noise in the camera frame.
pub fn perturbed_pose(
    cam_from_obj_gt: &Pose,
    frame: &SymmetryFrame,
    flip: bool,
    revolution_deg: f32,
    noise: &PoseNoise,
    rng: &mut (impl Rng + ?Sized),
) -> Pose {
    let rot = |axis: Vector3<f32>, deg: f32| {
        UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), deg.to_radians())
    };
    let r_noise = rot(Vector3::x(), gaussian(rng, noise.tilt_deg))
        * rot(Vector3::y(), gaussian(rng, noise.tilt_deg))
        * rot(Vector3::z(), gaussian(rng, noise.twist_deg));
    let flip_rot = rot(Vector3::y(), if flip { 180.0 } else { 0.0 });
    let s = Isometry3::from_parts(
        Translation3::identity(),
        flip_rot * rot(Vector3::z(), revolution_deg) * r_noise,
    );
    let dt = Vector3::from_fn(|_, _| gaussian(rng, noise.translation_mm));
    Translation3::from(dt) * cam_from_obj_gt * frame.obj_from_sym() * s * frame.sym_from_obj()
}

/// An initial pose with a uniformly random reflection and revolution plus `noise`.
pub fn random_initial_pose(
    cam_from_obj_gt: &Pose,
    frame: &SymmetryFrame,
    noise: &PoseNoise,
    rng: &mut (impl Rng + ?Sized),
) -> Pose {
    let flip = rng.random::<bool>();
    let revolution_deg = rng.random::<f32>() * 360.0;
    perturbed_pose(cam_from_obj_gt, frame, flip, revolution_deg, noise, rng)
}
