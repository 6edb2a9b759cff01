use opde_geom::nalgebra::Point3;
use opde_geom::nalgebra::{UnitQuaternion, Vector3};
use opde_geom::pose::{pose_from_matrix, pose_from_rt, pose_to_matrix, pose_to_rt, twist_about_z};
use proptest::prelude::*;

use crate::common::{camera_pose, pose};

proptest! {
    #[test]
    fn inverse_undoes_a_pose(a_from_b in pose(500.0), p in (-100.0f32..100.0, -100.0f32..100.0, -100.0f32..100.0)) {
        let p = Point3::new(p.0, p.1, p.2);
        let back = a_from_b.inverse() * (a_from_b * p);
        prop_assert!((back - p).norm() < 1e-3);
    }

    #[test]
    fn composition_maps_through_the_middle_frame(a_from_b in pose(500.0), b_from_c in pose(500.0), p in (-50.0f32..50.0, -50.0f32..50.0, -50.0f32..50.0)) {
        let p_c = Point3::new(p.0, p.1, p.2);
        let a_from_c = a_from_b * b_from_c;
        prop_assert!((a_from_c * p_c - a_from_b * (b_from_c * p_c)).norm() < 1e-2);
        // (a_from_b · b_from_c)⁻¹ = c_from_b · b_from_a
        let lhs = a_from_c.inverse();
        let rhs = b_from_c.inverse() * a_from_b.inverse();
        prop_assert!((lhs * p_c - rhs * p_c).norm() < 1e-2);
    }

    #[test]
    fn bop_rt_and_matrix_round_trip(cam_from_obj in camera_pose()) {
        let (r, t) = pose_to_rt(&cam_from_obj);
        let back = pose_from_rt(&r, &t).expect("rigid");
        prop_assert!(back.rotation.angle_to(&cam_from_obj.rotation) < 1e-3);
        prop_assert!((back.translation.vector - cam_from_obj.translation.vector).norm() < 1e-3);
        let m = pose_from_matrix(&pose_to_matrix(&cam_from_obj)).expect("rigid");
        prop_assert!(m.rotation.angle_to(&cam_from_obj.rotation) < 1e-3);
    }

    #[test]
    fn twist_of_a_pure_z_rotation_is_its_angle(deg in -179.0f32..179.0) {
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians());
        prop_assert!((twist_about_z(&q).to_degrees() - deg).abs() < 1e-2);
    }
}

#[test]
fn a_non_rigid_matrix_is_rejected() {
    let mut m = pose_to_matrix(&opde_geom::Pose::identity());
    m[0][0] = 2.0;
    assert!(pose_from_matrix(&m).is_err());
    let mut m = pose_to_matrix(&opde_geom::Pose::identity());
    m[3][0] = 1.0;
    assert!(pose_from_matrix(&m).is_err());
}

/// Regression (issue 14, cause 1): a NaN or 1e39 in a rotation passed the orthonormality test
/// (`norm > tol` is false for NaN) and nalgebra's `Rotation3::from_matrix` then never returned.
#[test]
fn regression_non_finite_rotation_hangs() {
    for bad in [f32::NAN, f32::MAX, f32::INFINITY, -1e30] {
        let mut m = pose_to_matrix(&opde_geom::Pose::identity());
        m[1][2] = bad;
        let e = pose_from_matrix(&m).expect_err("refused");
        assert!(e.to_string().contains("rigid"), "{e}");
        let mut r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        r[4] = bad;
        assert!(pose_from_rt(&r, &[0.0; 3]).is_err());
    }
    for bad in [f32::NAN, f32::INFINITY] {
        assert!(
            pose_from_rt(
                &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                &[0.0, bad, 0.0]
            )
            .is_err()
        );
    }
    // A reflection and a scaled matrix name their cause.
    let e = pose_from_rt(&[-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], &[0.0; 3])
        .expect_err("det −1");
    assert!(e.to_string().contains("reflection"), "{e}");
    let e = pose_from_rt(&[2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], &[0.0; 3])
        .expect_err("scaled");
    assert!(e.to_string().contains("orthonormal"), "{e}");
}
