use opde_geom::nalgebra::{Isometry3, UnitQuaternion, Vector3};
use opde_geom::{Bin, CandidateGrid, GeomError, SymmetryFrame};
use proptest::prelude::*;

use crate::common::{camera_pose, frame, unit_vector};

#[test]
fn default_grid_is_720_bins_of_one_degree() {
    let g = CandidateGrid::default();
    assert_eq!(g.len(), 720);
    assert_eq!(g.revolutions(), 360);
    assert_eq!(
        g.index(Bin {
            reflection: 1,
            revolution: 5
        }),
        365
    );
    assert_eq!(
        g.bin(365),
        Some(Bin {
            reflection: 1,
            revolution: 5
        })
    );
    assert_eq!(g.bin(720), None);
    assert_eq!(g.bins().count(), 720);
}

#[test]
fn a_step_that_does_not_divide_360_is_an_error() {
    assert!(matches!(
        CandidateGrid::new(7.0),
        Err(GeomError::BadGridStep { .. })
    ));
    assert!(matches!(
        CandidateGrid::new(0.0),
        Err(GeomError::BadGridStep { .. })
    ));
    assert_eq!(CandidateGrid::new(2.5).expect("divides 360").len(), 288);
}

/// Regression (fuzzer, model_json oom): a model.json with `grid_step_deg: 1e-30` "divided"
/// 360° into 3.6e32 revolutions, saturated to u32::MAX, and asked for 64 GiB of candidates.
#[test]
fn regression_a_tiny_grid_step_asked_for_billions_of_bins() {
    for step in [1e-30, 1e-3, 0.05] {
        assert!(
            matches!(CandidateGrid::new(step), Err(GeomError::GridTooFine { .. })),
            "{step}"
        );
    }
    assert_eq!(
        CandidateGrid::new(0.1).expect("the finest").revolutions(),
        3600
    );
}

/// `Ry(180°)·Rz(a) = Rz(−a)·Ry(180°)`: the identity DESIGN.md warns about, pinned.
#[test]
fn flip_then_twist_equals_reverse_twist_then_flip() {
    let ry = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f32::consts::PI);
    for a in [10.0f32, 77.0, 200.0] {
        let rz = |d: f32| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), d.to_radians());
        assert!((ry * rz(a)).angle_to(&(rz(-a) * ry)) < 1e-5);
    }
}

proptest! {
    #[test]
    fn s_keeps_the_axis_for_r0_and_flips_it_for_r1(a in 0u32..360) {
        let g = CandidateGrid::default();
        let z = Vector3::z();
        let kept = g.sym_rotation(Bin { reflection: 0, revolution: a }) * z;
        let flipped = g.sym_rotation(Bin { reflection: 1, revolution: a }) * z;
        prop_assert!((kept - z).norm() < 1e-5);
        prop_assert!((flipped + z).norm() < 1e-5);
    }

    #[test]
    fn candidates_rotate_about_the_objects_own_axis(init in camera_pose(), f in frame(), a in 0u32..360, r in 0u8..2) {
        let g = CandidateGrid::default();
        let c = g.candidate(&init, &f, Bin { reflection: r, revolution: a });
        // The symmetry-frame origin (the crop centre) does not move.
        prop_assert!((f.centre_in(&c) - f.centre_in(&init)).norm() < 1e-2);
        // The axis is kept (r = 0) or reversed (r = 1), in the camera frame.
        let axis_init = init.rotation * f.axis_obj();
        let axis_c = c.rotation * f.axis_obj();
        let expected = if r == 0 { axis_init } else { -axis_init };
        prop_assert!((axis_c - expected).norm() < 1e-3);
    }

    #[test]
    fn ground_truth_bin_inverts_the_candidate_for_every_bin(init in camera_pose(), f in frame(), index in 0usize..720) {
        let g = CandidateGrid::default();
        let bin = g.bin(index).expect("in range");
        let gt = g.candidate(&init, &f, bin);
        prop_assert_eq!(g.ground_truth_bin(&init, &gt, &f), bin);
    }

    #[test]
    fn ground_truth_bin_survives_twist_and_tilt_noise(
        init in camera_pose(),
        f in frame(),
        index in 0usize..720,
        twist in -0.4f32..0.4,
        tilt_axis in 0.0f32..std::f32::consts::TAU,
        tilt in -3.0f32..3.0,
    ) {
        let g = CandidateGrid::default();
        let bin = g.bin(index).expect("in range");
        // Noise in the symmetry frame: twist about z, then tilt about an axis in the xy plane.
        let noise = UnitQuaternion::from_axis_angle(
            &opde_geom::nalgebra::Unit::new_normalize(Vector3::new(tilt_axis.cos(), tilt_axis.sin(), 0.0)),
            tilt.to_radians(),
        ) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), twist.to_radians());
        let obj_from_sym = f.obj_from_sym();
        let noise_obj = obj_from_sym * Isometry3::from_parts(Default::default(), noise) * obj_from_sym.inverse();
        let gt = g.candidate(&init, &f, bin) * noise_obj;
        prop_assert_eq!(g.ground_truth_bin(&init, &gt, &f), bin);
    }

    #[test]
    fn ground_truth_wraps_around_360(init in camera_pose(), f in frame(), r in 0u8..2, off in -0.45f32..0.45) {
        // A true revolution just below 360° belongs to bin 0, not bin 360.
        let g = CandidateGrid::default();
        let twist = f.revolve_obj(off);
        let gt = g.candidate(&init, &f, Bin { reflection: r, revolution: 0 }) * twist;
        prop_assert_eq!(g.ground_truth_bin(&init, &gt, &f), Bin { reflection: r, revolution: 0 });
    }

    #[test]
    fn frame_axis_is_the_given_direction(axis in unit_vector()) {
        let f = SymmetryFrame::from_axis(opde_geom::nalgebra::Point3::new(1.0, 2.0, 3.0), axis).expect("valid");
        prop_assert!((f.axis_obj() - axis).norm() < 1e-4);
        // The flip keeps the origin and reverses the axis.
        let flip = f.flip_obj();
        prop_assert!((flip * f.origin_obj() - f.origin_obj()).norm() < 1e-4);
        prop_assert!((flip.rotation * f.axis_obj() + f.axis_obj()).norm() < 1e-4);
    }
}

#[test]
fn coarser_grid_rounds_to_its_nearest_bin() {
    let g = CandidateGrid::new(5.0).expect("divides 360");
    let f = SymmetryFrame::default();
    let init = opde_geom::Pose::identity();
    // 12.4° → bin 2 (10°); 12.6° → bin 3 (15°); 358° → bin 0.
    for (deg, want) in [(12.4f32, 2u32), (12.6, 3), (358.0, 0)] {
        let gt = f.revolve_obj(deg);
        assert_eq!(
            g.ground_truth_bin(&init, &gt, &f),
            Bin {
                reflection: 0,
                revolution: want
            },
            "{deg}°"
        );
    }
}
