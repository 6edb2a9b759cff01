//! How far a refined axis is from the true one, and how the part is seen: the terms the
//! refinement is measured in (docs/refinement.md).

use nalgebra::Vector3;

use crate::pose::Pose;

/// The position and tilt error of a symmetry frame against the true one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisError {
    /// Distance of the origin from the true axis (mm).
    pub lateral_mm: f32,
    /// Distance of the origin from the true origin along the true axis (mm).
    pub axial_mm: f32,
    /// Angle between the axes (degrees; the sign of the axis counts: a flipped frame is 180°).
    pub tilt_deg: f32,
}

impl AxisError {
    pub fn between(cam_from_sym: &Pose, cam_from_sym_true: &Pose) -> Self {
        let z = cam_from_sym.rotation * Vector3::z();
        let z_true = cam_from_sym_true.rotation * Vector3::z();
        let d = cam_from_sym.translation.vector - cam_from_sym_true.translation.vector;
        let axial = d.dot(&z_true);
        Self {
            lateral_mm: (d - z_true * axial).norm(),
            axial_mm: axial.abs(),
            tilt_deg: z.dot(&z_true).clamp(-1.0, 1.0).acos().to_degrees(),
        }
    }
}

/// How the axis lies to the view ray through the part.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ViewClass {
    /// Within 20° of the ray: one end face toward the camera.
    EndOn,
    Oblique,
    /// More than 70° from the ray: lying on its side.
    SideOn,
}

impl ViewClass {
    pub const ALL: [ViewClass; 3] = [ViewClass::EndOn, ViewClass::Oblique, ViewClass::SideOn];

    /// The class of a symmetry frame seen from the camera at the origin.
    pub fn of(cam_from_sym: &Pose) -> Self {
        let z = cam_from_sym.rotation * Vector3::z();
        let ray = cam_from_sym.translation.vector.normalize();
        let deg = z.dot(&ray).abs().min(1.0).acos().to_degrees();
        if deg < 20.0 {
            ViewClass::EndOn
        } else if deg > 70.0 {
            ViewClass::SideOn
        } else {
            ViewClass::Oblique
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            ViewClass::EndOn => "end-on (< 20°)",
            ViewClass::Oblique => "oblique",
            ViewClass::SideOn => "side-on (> 70°)",
        }
    }
}
