//! The simulated depth camera above the bin: intrinsics presets and a jittered pose.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use opde_data::intrinsics::Intrinsics;
use opde_geom::{Pose, gaussian};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Intrinsics, image size and nominal distance of the camera above the bin floor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraConfig {
    pub width: u32,
    pub height: u32,
    pub intrinsics: Intrinsics,
    /// Camera height above the bin floor before jitter, mm.
    pub distance_mm: f32,
    /// Jitter: translation σ per axis (mm) and rotation σ about each axis (degrees).
    pub jitter_mm: f32,
    pub jitter_deg: f32,
}

impl CameraConfig {
    /// The Zivid of the real bin data (`../shared/data/zivid-bin-wrs14/camera_and_bin.json`:
    /// `camera_mat`, 1944 × 1200), 480 mm above the floor as in those images (390–545 mm depth).
    pub fn zivid() -> Self {
        Self {
            width: 1944,
            height: 1200,
            intrinsics: Intrinsics {
                fx: 1_786.577_9,
                fy: 1_785.745_5,
                cx: 984.213_75,
                cy: 609.480_8,
            },
            distance_mm: 480.0,
            jitter_mm: 10.0,
            jitter_deg: 2.0,
        }
    }

    /// A small 640 × 480 camera for fast tests; sees about 340 × 255 mm at 480 mm.
    pub fn small() -> Self {
        Self {
            width: 640,
            height: 480,
            intrinsics: Intrinsics {
                fx: 900.0,
                fy: 900.0,
                cx: 319.5,
                cy: 239.5,
            },
            distance_mm: 480.0,
            jitter_mm: 10.0,
            jitter_deg: 2.0,
        }
    }

    /// `cam_from_world` for a camera looking straight down at the bin (OpenCV: z forward = world
    /// −z, x right = world x, y down = world −y), then jittered.
    pub fn sample_pose(&self, rng: &mut impl Rng) -> Pose {
        let down = Rotation3::from_matrix_unchecked(Matrix3::new(
            1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0,
        ));
        let g = |rng: &mut dyn rand::RngCore, s: f32| gaussian(rng, s);
        let tilt = UnitQuaternion::from_euler_angles(
            g(rng, self.jitter_deg).to_radians(),
            g(rng, self.jitter_deg).to_radians(),
            g(rng, 2.0 * self.jitter_deg).to_radians(),
        );
        let centre_world = Vector3::new(
            g(rng, self.jitter_mm),
            g(rng, self.jitter_mm),
            self.distance_mm + g(rng, self.jitter_mm),
        );
        let world_from_cam = Isometry3::from_parts(
            Translation3::from(centre_world),
            tilt * UnitQuaternion::from_rotation_matrix(&down.inverse()),
        );
        world_from_cam.inverse()
    }
}
