//! Strategies and helpers shared by the property tests.

use opde_geom::nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use opde_geom::{Pose, SymmetryFrame};
use proptest::prelude::*;

pub fn unit_vector() -> impl Strategy<Value = Vector3<f32>> {
    (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0)
        .prop_filter("not too short", |(x, y, z)| (x * x + y * y + z * z) > 0.05)
        .prop_map(|(x, y, z)| Vector3::new(x, y, z).normalize())
}

pub fn rotation() -> impl Strategy<Value = UnitQuaternion<f32>> {
    (unit_vector(), -180.0f32..180.0).prop_map(|(axis, deg)| {
        UnitQuaternion::from_axis_angle(
            &opde_geom::nalgebra::Unit::new_normalize(axis),
            deg.to_radians(),
        )
    })
}

pub fn pose(max_t: f32) -> impl Strategy<Value = Pose> {
    (rotation(), -max_t..max_t, -max_t..max_t, -max_t..max_t)
        .prop_map(|(r, x, y, z)| Isometry3::from_parts(Translation3::new(x, y, z), r))
}

/// A non-identity symmetry frame: arbitrary axis direction through an off-origin point.
pub fn frame() -> impl Strategy<Value = SymmetryFrame> {
    (
        unit_vector(),
        -20.0f32..20.0,
        -20.0f32..20.0,
        -20.0f32..20.0,
    )
        .prop_map(|(axis, x, y, z)| {
            SymmetryFrame::from_axis(Point3::new(x, y, z), axis).expect("valid axis")
        })
}

/// A camera-frame pose of a part about half a metre in front of the camera.
pub fn camera_pose() -> impl Strategy<Value = Pose> {
    (
        rotation(),
        -100.0f32..100.0,
        -100.0f32..100.0,
        300.0f32..700.0,
    )
        .prop_map(|(r, x, y, z)| Isometry3::from_parts(Translation3::new(x, y, z), r))
}

pub fn points(n: std::ops::Range<usize>, half: f32) -> impl Strategy<Value = Vec<Point3<f32>>> {
    prop::collection::vec(
        (-half..half, -half..half, -half..half).prop_map(|(x, y, z)| Point3::new(x, y, z)),
        n,
    )
}

pub fn angle_deg(a: &Vector3<f32>, b: &Vector3<f32>) -> f32 {
    (a.dot(b) / (a.norm() * b.norm()))
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}
