//! The object symmetry frame `obj_from_sym`: z is the revolution axis, the origin lies on the
//! axis midway between the part's two ends, so the flip `Ry(180°)` keeps the part in place.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::GeomError;
use crate::pose::Pose;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SymmetryFrame {
    obj_from_sym: Pose,
}

impl Default for SymmetryFrame {
    /// The object frame itself: axis = the object's z axis through its origin.
    fn default() -> Self {
        Self {
            obj_from_sym: Pose::identity(),
        }
    }
}

impl SymmetryFrame {
    pub fn from_obj_from_sym(obj_from_sym: Pose) -> Self {
        Self { obj_from_sym }
    }

    /// A frame whose z axis is `axis_obj` through `origin_obj` (object frame, mm). The x axis is
    /// made from the object axis least aligned with z, so the frame is fully determined.
    pub fn from_axis(origin_obj: Point3<f32>, axis_obj: Vector3<f32>) -> Result<Self, GeomError> {
        let n = axis_obj.norm();
        if !(n.is_finite() && n > 1e-9) {
            return Err(GeomError::BadAxis {
                axis: [axis_obj.x, axis_obj.y, axis_obj.z],
            });
        }
        let z = axis_obj / n;
        let least = (0..3)
            .min_by(|&a, &b| z[a].abs().total_cmp(&z[b].abs()))
            .expect("three axes");
        let helper = Vector3::ith(least, 1.0);
        let x = (helper - z * helper.dot(&z)).normalize();
        let y = z.cross(&x);
        let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
        Ok(Self {
            obj_from_sym: Isometry3::from_parts(
                Translation3::from(origin_obj.coords),
                UnitQuaternion::from_rotation_matrix(&rot),
            ),
        })
    }

    pub fn obj_from_sym(&self) -> Pose {
        self.obj_from_sym
    }

    pub fn sym_from_obj(&self) -> Pose {
        self.obj_from_sym.inverse()
    }

    /// The revolution axis in the object frame (unit).
    pub fn axis_obj(&self) -> Vector3<f32> {
        self.obj_from_sym.rotation * Vector3::z()
    }

    /// The symmetry-frame origin in the object frame (mm).
    pub fn origin_obj(&self) -> Point3<f32> {
        Point3::from(self.obj_from_sym.translation.vector)
    }

    /// The crop centre seen through a pose: `cam_from_obj · obj_from_sym · 0`.
    pub fn centre_in(&self, cam_from_obj: &Pose) -> Point3<f32> {
        cam_from_obj * self.origin_obj()
    }

    /// The object-frame transform that rotates the part by `deg` about its axis.
    pub fn revolve_obj(&self, deg: f32) -> Pose {
        let r = Isometry3::from_parts(
            Default::default(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians()),
        );
        self.obj_from_sym * r * self.sym_from_obj()
    }

    /// The object-frame transform that flips the part end for end (`Ry(180°)` in the symmetry frame).
    pub fn flip_obj(&self) -> Pose {
        let r = Isometry3::from_parts(
            Default::default(),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f32::consts::PI),
        );
        self.obj_from_sym * r * self.sym_from_obj()
    }
}
