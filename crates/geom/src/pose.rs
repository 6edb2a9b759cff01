//! Rigid transforms. Variables are named by frames, `cam_from_obj`, and compose as
//! `cam_from_obj = cam_from_world * world_from_obj`; a point maps as `p_cam = cam_from_obj * p_obj`.

use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::GeomError;

/// A rigid transform in millimetres.
pub type Pose = Isometry3<f32>;

/// How far `RᵀR` may be from the identity (Frobenius norm) for a rotation read from a file,
/// which stores it rounded; the rotation is re-orthonormalised after the check.
pub const ORTHONORMAL_TOLERANCE: f32 = 1e-3;

/// A rotation from a 3×3 matrix that must already be one: every entry finite, `RᵀR = I` within
/// [`ORTHONORMAL_TOLERANCE`], det +1. The small rounding error of a file is then removed by a
/// bounded number of iterations, so no input can make this loop forever (nalgebra's
/// `Rotation3::from_matrix` iterates until it converges, which NaN or 1e39 never does).
pub fn rotation_from_matrix(r: &Matrix3<f32>) -> Result<UnitQuaternion<f32>, GeomError> {
    if !r.iter().all(|v| v.is_finite()) {
        return Err(GeomError::NotRigid(
            "the rotation holds a NaN or infinite number".into(),
        ));
    }
    let err = (r.transpose() * r - Matrix3::identity()).norm();
    if err.is_nan() || err > ORTHONORMAL_TOLERANCE {
        return Err(GeomError::NotRigid(format!(
            "the rotation is not orthonormal (‖RᵀR − I‖ = {err:.4} > {ORTHONORMAL_TOLERANCE}): \
             give a rotation matrix (row-major), not a scaled or sheared one"
        )));
    }
    if r.determinant() < 0.0 {
        return Err(GeomError::NotRigid(
            "the rotation is a reflection (det −1): check the handedness".into(),
        ));
    }
    // Start from the closed-form quaternion of the (nearly orthonormal) matrix, so that a few
    // iterations reach the nearest rotation.
    let guess = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    let rot = Rotation3::from_matrix_eps(r, 1e-7, 32, guess.to_rotation_matrix());
    Ok(UnitQuaternion::from_rotation_matrix(&rot))
}

/// Builds a pose from a row-major 3×3 rotation (as BOP's `cam_R_m2c`) and a translation in mm;
/// the rotation must be one ([`rotation_from_matrix`]) and the translation finite.
pub fn pose_from_rt(r_row_major: &[f32; 9], t: &[f32; 3]) -> Result<Pose, GeomError> {
    if !t.iter().all(|v| v.is_finite()) {
        return Err(GeomError::NotRigid(
            "the translation holds a NaN or infinite number".into(),
        ));
    }
    let rot = rotation_from_matrix(&Matrix3::from_row_slice(r_row_major))?;
    Ok(Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        rot,
    ))
}

/// The row-major rotation and translation of a pose, as BOP writes them.
pub fn pose_to_rt(pose: &Pose) -> ([f32; 9], [f32; 3]) {
    let m = pose.rotation.to_rotation_matrix().into_inner();
    let mut r = [0.0; 9];
    for row in 0..3 {
        for col in 0..3 {
            r[row * 3 + col] = m[(row, col)];
        }
    }
    let t = pose.translation.vector;
    (r, [t.x, t.y, t.z])
}

/// A pose from a 4×4 homogeneous matrix (row-major rows); an error when it is not rigid
/// (a non-finite entry, a rotation that is not one, or a bottom row other than `0 0 0 1`).
pub fn pose_from_matrix(rows: &[[f32; 4]; 4]) -> Result<Pose, GeomError> {
    let m = Matrix4::from_fn(|r, c| rows[r][c]);
    if !m.iter().all(|v| v.is_finite()) {
        return Err(GeomError::NotRigid(
            "the matrix holds a NaN or infinite number".into(),
        ));
    }
    // Finite entries: the norm is finite (or +inf), never NaN.
    let bottom =
        (m.fixed_view::<1, 4>(3, 0) - nalgebra::RowVector4::new(0.0, 0.0, 0.0, 1.0)).norm();
    if bottom > 1e-5 {
        return Err(GeomError::NotRigid(
            "the bottom row of a 4×4 pose must be 0 0 0 1".into(),
        ));
    }
    let r: Matrix3<f32> = m.fixed_view::<3, 3>(0, 0).into();
    let rot = rotation_from_matrix(&r)?;
    Ok(Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        rot,
    ))
}

/// The 4×4 homogeneous matrix of a pose, row by row.
pub fn pose_to_matrix(pose: &Pose) -> [[f32; 4]; 4] {
    let m = pose.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// Rotation by `deg` degrees about a unit axis.
pub fn rotation_deg(axis: &Vector3<f32>, deg: f32) -> UnitQuaternion<f32> {
    UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(*axis), deg.to_radians())
}

/// The twist angle (radians, in (−π, π]) of a rotation about the z axis, from its swing–twist
/// decomposition `q = swing · twist`, where the twist rotates about z and the swing about an axis
/// in the xy plane.
pub fn twist_about_z(q: &UnitQuaternion<f32>) -> f32 {
    let (w, z) = (q.w, q.k);
    if w.abs() < 1e-9 && z.abs() < 1e-9 {
        // A pure 180° swing: the twist is undefined; zero is as good as any.
        return 0.0;
    }
    let angle = 2.0 * z.atan2(w);
    // Map to (−π, π].
    let two_pi = std::f32::consts::TAU;
    let mut a = angle % two_pi;
    if a <= -std::f32::consts::PI {
        a += two_pi;
    } else if a > std::f32::consts::PI {
        a -= two_pi;
    }
    a
}
