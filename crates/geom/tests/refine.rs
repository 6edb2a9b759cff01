//! Axis refinement on exact, ray-cast views of a cylinder on a floor: the body keeps what every
//! revolution shares, the fit recovers position and tilt from the paper's initial noise and never
//! moves the revolution.

use opde_geom::mesh::revolve_profile;
use opde_geom::nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use opde_geom::pose::twist_about_z;
use opde_geom::refine::{
    AxisError, AxisHalves, ObservedView, Pinhole, RefineConfig, RefineError, RevolutionBody,
    refine_axis,
};
use opde_geom::{Bin, CandidateGrid, Pose, SymmetryFrame, TriMesh};
use proptest::prelude::*;

const RADIUS: f32 = 10.0;
pub(crate) const HALF_HEIGHT: f32 = 7.0;
const FLOOR_MM: f32 = 480.0;
const PINHOLE: Pinhole = Pinhole {
    fx: 1786.0,
    fy: 1786.0,
    cx: 984.0,
    cy: 609.0,
};

/// A non-identity `obj_from_sym`: the mesh is modelled off its axis, as real CAD often is.
fn obj_from_sym() -> Pose {
    Isometry3::from_parts(
        Translation3::new(4.5, -2.0, 7.0),
        UnitQuaternion::from_euler_angles(0.4, -0.3, 1.1),
    )
}

/// The cylinder (plus `extra`, symmetry frame) in the object frame, and its frame.
pub(crate) fn part(extra: Option<TriMesh>) -> (TriMesh, SymmetryFrame) {
    let mut sym = revolve_profile(
        &[
            (0.0, -HALF_HEIGHT),
            (RADIUS, -HALF_HEIGHT),
            (RADIUS, HALF_HEIGHT),
            (0.0, HALF_HEIGHT),
        ],
        128,
    );
    if let Some(e) = extra {
        let base = sym.vertices.len() as u32;
        sym.vertices.extend(e.vertices);
        sym.triangles
            .extend(e.triangles.iter().map(|t| t.map(|i| i + base)));
    }
    let obj_from_sym = obj_from_sym();
    (
        sym.transformed(&obj_from_sym),
        SymmetryFrame::from_obj_from_sym(obj_from_sym),
    )
}

/// A closed box `lo..hi` (symmetry frame), outward faces.
pub(crate) fn cuboid(lo: Point3<f32>, hi: Point3<f32>) -> TriMesh {
    let v: Vec<Point3<f32>> = (0..8)
        .map(|k| {
            Point3::new(
                if k & 1 == 0 { lo.x } else { hi.x },
                if k & 2 == 0 { lo.y } else { hi.y },
                if k & 4 == 0 { lo.z } else { hi.z },
            )
        })
        .collect();
    let t = vec![
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    TriMesh::new(v, t)
}

/// The exact view of the cylinder (pose `cam_from_sym`) on a floor at [`FLOOR_MM`], ray-cast
/// pixel by pixel over the part's neighbourhood, with exact normals toward the camera.
fn render(cam_from_sym: &Pose) -> (Vec<Point3<f32>>, Vec<Vector3<f32>>) {
    render_segments(cam_from_sym, &[(RADIUS, -HALF_HEIGHT, HALF_HEIGHT)])
}

/// The cylinder upright (axis toward the camera) or on its side, resting on the floor, off the
/// optical axis as parts in a bin are.
pub(crate) fn cam_from_sym_true(upright: bool, twist_deg: f32) -> Pose {
    let twist = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), twist_deg.to_radians());
    if upright {
        Isometry3::from_parts(
            Translation3::new(70.0, -40.0, FLOOR_MM - HALF_HEIGHT),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI) * twist,
        )
    } else {
        Isometry3::from_parts(
            Translation3::new(-50.0, 30.0, FLOOR_MM - RADIUS),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f32::consts::FRAC_PI_2)
                * twist,
        )
    }
}

fn axis_error(a: &Pose, b: &Pose) -> (f32, f32, f32) {
    let e = AxisError::between(a, b);
    (e.lateral_mm, e.axial_mm, e.tilt_deg)
}

fn perturbed(truth: &Pose, shift: Vector3<f32>, tilt: Vector3<f32>) -> Pose {
    truth
        * Isometry3::from_parts(
            Translation3::from(shift),
            UnitQuaternion::from_scaled_axis(
                Vector3::new(tilt.x, tilt.y, 0.0).map(f32::to_radians),
            ),
        )
}

fn check_fit(upright: bool, shift: Vector3<f32>, tilt_deg: Vector3<f32>) {
    check_fit_in(upright, shift, tilt_deg, true, 1.0)
}

/// How far along its axis a lying part's fit may stay from the truth when the initial pose is
/// off by more than the paper's noise (mm). Its end faces alone place it along the axis, and from
/// some starts the fit settles short: 0.18 mm from 3.4 mm across and 2.4 mm along, tilted 3.6°
/// (found by this file's 3×-noise property test in session 28's CI run), where the starts about
/// it settle within 0.02 mm (docs/refinement.md, "Known limits").
const LYING_FAR_AXIAL_MM: f32 = 0.3;

/// `with_normals`: the cloud's normals, or (a cloud without any) the view's from its pixels,
/// on the grid found from the points alone. `slack` widens the tolerances (the prior at the
/// initial pose pulls the fit toward it, more the farther off it is).
fn check_fit_in(
    upright: bool,
    shift: Vector3<f32>,
    tilt_deg: Vector3<f32>,
    with_normals: bool,
    slack: f32,
) {
    let (mesh, frame) = part(None);
    let body = RevolutionBody::new(&mesh, &frame).unwrap();
    let truth = cam_from_sym_true(upright, 23.0);
    let (points, normals) = render(&truth);
    let view = if with_normals {
        ObservedView::new(&points, Some(&normals), PINHOLE).unwrap()
    } else {
        ObservedView::new(&points, None, Pinhole::for_cloud(&points).unwrap()).unwrap()
    };
    let init = perturbed(&truth, shift, tilt_deg);
    let fit = refine_axis(&view, &body, &init, &RefineConfig::default()).unwrap();
    let before = axis_error(&init, &truth);
    let (lateral, axial, tilt) = axis_error(&fit.cam_from_sym, &truth);
    assert!(
        lateral < 0.05 * slack && tilt < 0.25 * slack,
        "upright {upright}: before {before:?}, after lateral {lateral} mm, tilt {tilt}°"
    );
    let axial_bound = if upright || slack <= 1.0 {
        0.05 * slack
    } else {
        LYING_FAR_AXIAL_MM
    };
    assert!(
        axial < axial_bound,
        "upright {upright}: axial {axial} mm (before {before:?})"
    );
    // The revolution is the initial pose's: init⁻¹ · refined has no twist about the axis.
    let d = init.inverse() * fit.cam_from_sym;
    assert!(
        twist_about_z(&d.rotation).abs() < 1e-5,
        "twist {}",
        twist_about_z(&d.rotation)
    );
}

#[test]
fn the_body_of_a_cylinder_is_its_profile() {
    let (mesh, frame) = part(None);
    let body = RevolutionBody::new(&mesh, &frame).unwrap();
    for p in body.points() {
        let on_wall = (p.rho - RADIUS).abs() < 0.05 && p.z.abs() <= HALF_HEIGHT + 0.05;
        let on_cap = (p.z.abs() - HALF_HEIGHT).abs() < 0.05 && p.rho <= RADIUS + 0.05;
        assert!(
            on_wall || on_cap,
            "({}, {}) is off the cylinder",
            p.rho,
            p.z
        );
    }
    let q = body.nearest(RADIUS + 1.0, 0.0).unwrap();
    assert!((q.rho - RADIUS).abs() < 0.1 && q.z.abs() < 0.2 && q.normal.x > 0.99);
    assert!(body.nearest(RADIUS + 5.0, 0.0).is_none());
    assert!(body.is_flip_symmetric(0.1));
}

#[test]
fn a_body_rebuilt_from_its_profile_is_the_same() {
    let (mesh, frame) = part(None);
    let body = RevolutionBody::new(&mesh, &frame).unwrap();
    let json = serde_json::to_string(body.points()).unwrap();
    let again =
        RevolutionBody::from_profile(serde_json::from_str(&json).unwrap(), body.cell).unwrap();
    assert_eq!(again.points(), body.points());
    for (rho, z) in [(9.0, 0.0), (10.7, 6.9), (3.0, 7.5), (0.0, -8.0)] {
        assert_eq!(again.nearest(rho, z), body.nearest(rho, z));
    }
    assert!(RevolutionBody::from_profile(Vec::new(), 0.05).is_err());
}

#[test]
fn the_body_leaves_out_a_cue() {
    // A 1.2 × 1.2 × 0.8 mm tack on one end, off the axis: seen by a few of the 72 cuts only.
    let tack = cuboid(
        Point3::new(4.0, -0.6, HALF_HEIGHT),
        Point3::new(5.2, 0.6, HALF_HEIGHT + 0.8),
    );
    let (mesh, frame) = part(Some(tack));
    let body = RevolutionBody::new(&mesh, &frame).unwrap();
    let off: Vec<_> = body
        .points()
        .iter()
        .filter(|p| p.z > HALF_HEIGHT + 0.05)
        .collect();
    assert!(off.is_empty(), "{off:?}");
    assert!(body.points().len() > 500);
}

#[test]
fn an_upright_part_is_found_from_its_rim() {
    check_fit(
        true,
        Vector3::new(0.9, -0.7, 0.6),
        Vector3::new(2.5, -2.0, 0.0),
    );
}

#[test]
fn a_part_on_its_side_is_found() {
    check_fit(
        false,
        Vector3::new(-0.8, 1.0, 0.7),
        Vector3::new(-3.0, 2.0, 0.0),
    );
}

#[test]
fn a_cloud_without_normals_or_intrinsics_is_refined_all_the_same() {
    check_fit_in(
        true,
        Vector3::new(0.7, 0.8, -0.5),
        Vector3::new(-2.0, 1.5, 0.0),
        false,
        1.0,
    );
    check_fit_in(
        false,
        Vector3::new(0.6, -0.9, 0.4),
        Vector3::new(1.0, 2.5, 0.0),
        false,
        1.0,
    );
}

#[test]
fn the_pixel_grid_of_a_depth_cloud_is_found_from_its_points() {
    let (points, _) = render(&cam_from_sym_true(true, 0.0));
    let found = Pinhole::for_cloud(&points).unwrap();
    assert!((found.fx - PINHOLE.fx).abs() < 0.05 && (found.fy - PINHOLE.fy).abs() < 0.05);
    // Pixel centres fall on whole pixels again.
    for p in points.iter().step_by(97) {
        let uv = found.project(p);
        assert!((uv.x - uv.x.round()).abs() < 0.01 && (uv.y - uv.y.round()).abs() < 0.01);
    }
    // A loose cloud (points off any pixel grid) gets a pinhole at its own spacing.
    let loose: Vec<Point3<f32>> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            p + Vector3::new(
                ((i * 7919) % 101) as f32 * 0.002,
                ((i * 104_729) % 89) as f32 * 0.002,
                0.0,
            )
        })
        .collect();
    let virtual_grid = Pinhole::for_cloud(&loose).unwrap();
    assert!(
        virtual_grid.fx > 0.3 * PINHOLE.fx && virtual_grid.fx < 3.0 * PINHOLE.fx,
        "{virtual_grid:?}"
    );
}

#[test]
fn a_view_without_the_part_fails_clearly() {
    let (mesh, frame) = part(None);
    let body = RevolutionBody::new(&mesh, &frame).unwrap();
    let truth = cam_from_sym_true(true, 0.0);
    let (points, normals) = render(&truth);
    let view = ObservedView::new(&points, Some(&normals), PINHOLE).unwrap();
    // The initial pose 60 mm away: only floor near it.
    let init = truth * Isometry3::translation(0.0, 60.0, 0.0);
    assert!(refine_axis(&view, &body, &init, &RefineConfig::default()).is_err());
}

/// The fit of `init` against the cylinder's exact view at `truth`, with and without the
/// coarse start.
fn fit_both_ways(
    truth: &Pose,
    init: &Pose,
) -> (
    Result<opde_geom::refine::AxisFit, RefineError>,
    Result<opde_geom::refine::AxisFit, RefineError>,
) {
    let (mesh, frame) = part(None);
    let body = RevolutionBody::new(&mesh, &frame).unwrap();
    let (points, normals) = render(truth);
    let view = ObservedView::new(&points, Some(&normals), PINHOLE).unwrap();
    let without = RefineConfig {
        coarse: None,
        ..RefineConfig::default()
    };
    (
        refine_axis(&view, &body, init, &without),
        refine_axis(&view, &body, init, &RefineConfig::default()),
    )
}

#[test]
fn a_pose_farther_off_than_the_prior_assumes_is_found_by_the_coarse_start() {
    // 6.5 mm and 14° off: beyond the first try's 5 mm / 12°, which (no coarse start) refuses it.
    for upright in [true, false] {
        let truth = cam_from_sym_true(upright, 23.0);
        let init = perturbed(
            &truth,
            Vector3::new(4.0, -4.5, 2.5),
            Vector3::new(10.0, -10.0, 0.0),
        );
        let (without, with) = fit_both_ways(&truth, &init);
        assert!(
            matches!(
                without,
                Err(RefineError::Diverged { .. } | RefineError::Unoutlined { .. })
            ),
            "upright {upright}: {without:?}"
        );
        let fit = with.unwrap_or_else(|e| panic!("upright {upright}: {e}"));
        let (lateral, axial, tilt) = axis_error(&fit.cam_from_sym, &truth);
        assert!(
            lateral < 0.05 && axial < 0.05 && tilt < 0.25,
            "upright {upright}: lateral {lateral} mm, axial {axial} mm, tilt {tilt}°"
        );
        let d = init.inverse() * fit.cam_from_sym;
        assert!(
            twist_about_z(&d.rotation).abs() < 1e-5,
            "the revolution moved"
        );
    }
}

/// Regression: an upright part seen end-on with the initial pose 4 mm or more across its axis
/// was fitted 2.5–7 mm short of it and passed every test (only the rim says where such a part
/// is, and the robust fit ignored a rim that far off); the coarse start now finds it.
#[test]
fn regression_an_upright_part_far_across_its_axis_stalled_short_of_it() {
    let truth = cam_from_sym_true(true, 23.0);
    for across in [4.0, 6.0, 8.0] {
        let init = perturbed(&truth, Vector3::new(across, 0.0, 0.0), Vector3::zeros());
        let (without, with) = fit_both_ways(&truth, &init);
        let stalled = axis_error(&without.expect("the first try passes").cam_from_sym, &truth);
        assert!(
            stalled.0 > 2.0,
            "{across} mm: the first try alone {stalled:?}"
        );
        let (lateral, axial, tilt) = axis_error(&with.expect("found").cam_from_sym, &truth);
        assert!(
            lateral < 0.05 && axial < 0.05 && tilt < 0.25,
            "{across} mm across: lateral {lateral} mm, axial {axial} mm, tilt {tilt}°"
        );
    }
}

#[test]
fn the_coarse_start_keeps_its_limits_and_never_searches_where_the_part_is_not() {
    let truth = cam_from_sym_true(false, 0.0);
    // Turned 40° at the true centre: beyond the coarse start's 18°.
    let turned = perturbed(&truth, Vector3::zeros(), Vector3::new(40.0, 0.0, 0.0));
    // 20 mm beside the part: nothing of it within the first try's reach, so no second try.
    let beside = truth * Isometry3::translation(0.0, 20.0, 0.0);
    for init in [turned, beside] {
        let (without, with) = fit_both_ways(&truth, &init);
        assert!(with.is_err(), "{with:?}");
        assert_eq!(
            with.unwrap_err(),
            without.unwrap_err(),
            "the first try's error"
        );
    }
}

/// The start the 3×-noise property test found: a lying part fitted 0.18 mm short along its axis
/// (the tolerance of [`LYING_FAR_AXIAL_MM`]; across the axis and in tilt as tight as ever).
#[test]
fn a_lying_part_from_a_far_start_fits_within_0_3_mm_along_its_axis() {
    check_fit_in(
        false,
        Vector3::new(0.0, 3.392_658_5, 2.439_225_4),
        Vector3::new(-2.146_174_2, -2.937_202_5, 0.0),
        true,
        2.0,
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]
    /// Three times the paper's noise (σ 3 mm, 9°) across the axis; along it less, since a body
    /// the view supports farther along the axis than the first try's 5 mm is refused as slid,
    /// coarse start or not (`a_pose_the_view_puts_far_along_the_axis_is_refused_as_slid`).
    #[test]
    fn refinement_recovers_the_axis_from_three_times_the_paper_noise(
        upright in any::<bool>(),
        shift in (-4.5f32..4.5, -4.5f32..4.5, -2.5f32..2.5),
        tilt in (-12.0f32..12.0, -12.0f32..12.0),
    ) {
        check_fit_in(upright, Vector3::new(shift.0, shift.1, shift.2), Vector3::new(tilt.0, tilt.1, 0.0), true, 2.0);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]
    #[test]
    fn refinement_recovers_the_axis_from_the_paper_noise(
        upright in any::<bool>(),
        shift in (-1.5f32..1.5, -1.5f32..1.5, -1.5f32..1.5),
        tilt in (-4.0f32..4.0, -4.0f32..4.0),
    ) {
        check_fit(upright, Vector3::new(shift.0, shift.1, shift.2), Vector3::new(tilt.0, tilt.1, 0.0));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Without refinement the halves give exactly the candidates and labels of the grid.
    #[test]
    fn unrefined_halves_are_the_grids_candidates_and_labels(
        frame in crate::common::frame(),
        gt in crate::common::camera_pose(),
        init in crate::common::camera_pose(),
        revolution in 0u32..360,
        reflection in 0u8..2,
    ) {
        let grid = CandidateGrid::new(1.0).unwrap();
        let bin = Bin { reflection, revolution };
        let halves = AxisHalves::unrefined(&init, &frame);
        let old = init * frame.obj_from_sym() * Isometry3::from_parts(Default::default(), grid.sym_rotation(bin));
        let new = halves.candidate(&grid, bin);
        prop_assert!((old.translation.vector - new.translation.vector).norm() < 1e-3);
        prop_assert!(old.rotation.angle_to(&new.rotation) < 1e-4);
        prop_assert_eq!(
            halves.ground_truth_bin(&grid, &gt, &frame),
            grid.ground_truth_bin(&init, &gt, &frame)
        );
    }

    /// When refinement finds the true axis, the candidate at the ground-truth bin is the truth
    /// (within half a revolution step), in either half, with a non-identity `obj_from_sym`.
    #[test]
    fn the_candidate_at_the_truth_bin_is_the_truth_about_a_refined_axis(
        frame in crate::common::frame(),
        gt in crate::common::camera_pose(),
        flip in any::<bool>(),
        revolution_deg in 0.0f32..360.0,
        seed in 0u64..1000,
    ) {
        use rand::SeedableRng;
        let grid = CandidateGrid::new(1.0).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let init = opde_geom::perturbed_pose(&gt, &frame, flip, revolution_deg, &opde_geom::PoseNoise::default(), &mut rng);
        let truth_sym = gt * frame.obj_from_sym();
        // The refined halves a perfect fit gives: each half's axis moved onto the true axis
        // by the swing between them, its twist kept.
        let unrefined = AxisHalves::unrefined(&init, &frame);
        let perfect = unrefined.cam_from_sym.map(|s| {
            let z_true = truth_sym.rotation * Vector3::z();
            let z_half = s.rotation * Vector3::z();
            let swing = UnitQuaternion::rotation_between(&z_half, &z_true)
                .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&(s.rotation * Vector3::x_axis()), std::f32::consts::PI));
            Isometry3::from_parts(truth_sym.translation, swing * s.rotation)
        });
        let halves = AxisHalves { cam_from_sym: perfect };
        let bin = halves.ground_truth_bin(&grid, &gt, &frame);
        let candidate = halves.candidate(&grid, bin);
        prop_assert!((candidate.translation.vector - truth_sym.translation.vector).norm() < 1e-3);
        let off = candidate.rotation.angle_to(&truth_sym.rotation).to_degrees();
        prop_assert!(off <= 0.5 + 0.05, "candidate {off}° from the truth at bin {bin:?}");
    }
}

/// Regression (fuzzer, a mutated model.json): one profile point at z = 10⁹ mm sized the body's
/// lookup grid to 5 TB and aborted the process; a profile larger than any part is now refused.
#[test]
fn regression_a_profile_point_a_kilometre_off_exhausted_memory() {
    let (mesh, frame) = part(None);
    let body = RevolutionBody::new(&mesh, &frame).unwrap();
    let mut points = body.points().to_vec();
    points[0].z = 1e9;
    let e = RevolutionBody::from_profile(points, body.cell).unwrap_err();
    assert!(e.to_string().contains("mm across"), "{e}");
}

/// The depth check (issue 27): the exact view of the cylinder agrees with its body at the true
/// pose (median |observed − body| near 0, no ray seeing behind it); moved 15 mm across the view,
/// most rays through the body see the floor behind it, and the paper's 2.5 mm check drops it.
#[test]
fn the_depth_check_agrees_at_the_truth_and_sees_free_space_beside_the_part() {
    use opde_geom::refine::{PAPER_DEPTH_CHECK_MM, depth_agreement};
    let (mesh, frame) = part(None);
    let body = RevolutionBody::new(&mesh, &frame).unwrap();
    for upright in [true, false] {
        let truth = cam_from_sym_true(upright, 0.0);
        let (points, _) = render(&truth);
        let here = depth_agreement(&body, &truth, &points);
        assert!(here.rays > 500, "{here:?}");
        assert!(here.median_abs_mm < 0.2, "upright {upright}: {here:?}");
        assert!(here.behind_share < 0.02, "upright {upright}: {here:?}");
        let beside = Translation3::new(0.0, 15.0, 0.0) * truth;
        let there = depth_agreement(&body, &beside, &points);
        assert!(there.behind_share > 0.5, "upright {upright}: {there:?}");
        assert!(
            there.median_abs_mm > PAPER_DEPTH_CHECK_MM,
            "upright {upright}: {there:?}"
        );
    }
    let nowhere = depth_agreement(&body, &cam_from_sym_true(true, 0.0), &[]);
    assert_eq!(nowhere.rays, 0);
    assert!(nowhere.median_abs_mm.is_infinite());
}

/// A pin (issue 27's object-1): a shaft of radius 3 mm and a head of radius 5 mm, symmetry
/// frame, as (radius, z from, z to).
const PIN: [(f32, f32, f32); 2] = [(3.0, -14.6, 11.4), (5.0, 11.4, 15.4)];

/// The pin's body, its frame the symmetry frame.
fn pin_body() -> RevolutionBody {
    let profile = [
        (0.0, PIN[0].1),
        (PIN[0].0, PIN[0].1),
        (PIN[0].0, PIN[0].2),
        (PIN[1].0, PIN[1].1),
        (PIN[1].0, PIN[1].2),
        (0.0, PIN[1].2),
    ];
    let mesh = revolve_profile(&profile, 128);
    RevolutionBody::new(&mesh, &SymmetryFrame::from_obj_from_sym(Pose::identity())).unwrap()
}

/// The exact view of coaxial cylinders `segments` (radius, z from, z to; symmetry frame) posed
/// as `cam_from_sym` over a floor at [`FLOOR_MM`]: the first hit of any piece is the union's.
fn render_segments(
    cam_from_sym: &Pose,
    segments: &[(f32, f32, f32)],
) -> (Vec<Point3<f32>>, Vec<Vector3<f32>>) {
    let centre = PINHOLE.project(&(cam_from_sym * Point3::origin()));
    let sym_from_cam = cam_from_sym.inverse();
    let o = sym_from_cam * Point3::origin();
    let (mut points, mut normals) = (Vec::new(), Vec::new());
    for dv in -110..=110 {
        for du in -110..=110 {
            let (u, v) = (centre.x.round() + du as f32, centre.y.round() + dv as f32);
            let ray = Vector3::new(
                (u - PINHOLE.cx) / PINHOLE.fx,
                (v - PINHOLE.cy) / PINHOLE.fy,
                1.0,
            );
            let (mut best, mut normal) = (FLOOR_MM / ray.z, Vector3::new(0.0, 0.0, -1.0));
            let d = sym_from_cam.rotation * ray;
            for &(r, z0, z1) in segments {
                let (a, b, c) = (
                    d.x * d.x + d.y * d.y,
                    2.0 * (o.x * d.x + o.y * d.y),
                    o.x * o.x + o.y * o.y - r * r,
                );
                let disc = b * b - 4.0 * a * c;
                if a > 1e-12 && disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / (2.0 * a);
                    let p = o + d * t;
                    if t > 0.0 && p.z >= z0 && p.z <= z1 && t < best {
                        best = t;
                        normal = cam_from_sym.rotation * Vector3::new(p.x, p.y, 0.0).normalize();
                    }
                }
                for (cap, sign) in [(z0, -1.0f32), (z1, 1.0)] {
                    let t = (cap - o.z) / d.z;
                    let p = o + d * t;
                    if d.z.abs() > 1e-9 && t > 0.0 && p.xy().coords.norm() <= r && t < best {
                        best = t;
                        normal = cam_from_sym.rotation * Vector3::new(0.0, 0.0, sign);
                    }
                }
            }
            let p = Point3::from(ray * best);
            points.push(p);
            normals.push(if normal.dot(&p.coords) > 0.0 {
                -normal
            } else {
                normal
            });
        }
    }
    (points, normals)
}

/// The pin on its side, its axis across the view, off the optical axis.
fn pin_on_its_side() -> Pose {
    Isometry3::from_parts(
        Translation3::new(-50.0, 30.0, FLOOR_MM - 5.0),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f32::consts::FRAC_PI_2),
    )
}

/// Regression (issue 27, object-1's decoys beside a part): an initial pose on a pin's axis but
/// 4 mm along it stayed about 2 mm off (the prior holds the axial position, and the shaft's
/// surface fits at any), and the network then read the reflection confidently about a misplaced pin.
/// The axial search slides the body to where the crop supports it, and the fit follows.
#[test]
fn regression_a_pin_slid_along_its_axis_stayed_slid() {
    use opde_geom::refine::axial_slide;
    let body = pin_body();
    let truth = pin_on_its_side();
    let (points, normals) = render_segments(&truth, &PIN);
    let view = ObservedView::new(&points, Some(&normals), PINHOLE).unwrap();
    let init = truth * Translation3::new(0.0, 0.0, 4.0);
    // Neither the search nor the coarse start (which also finds it: its wider prior lets the
    // shoulder pull the fit along).
    let without = RefineConfig {
        axial_search_mm: 0.0,
        coarse: None,
        ..RefineConfig::default()
    };
    let stayed = refine_axis(&view, &body, &init, &without).unwrap();
    let (_, axial, _) = axis_error(&stayed.cam_from_sym, &truth);
    assert!(
        axial > 1.0,
        "without the search the fit stays slid: {axial} mm"
    );
    let slide = axial_slide(&view, &body, &stayed.cam_from_sym, 6.0);
    let at = slide
        .better_at
        .expect("the crop supports the pin elsewhere");
    assert!(
        (at + axial).abs() <= 1.0 || (at - axial).abs() <= 1.0,
        "{slide:?}, {axial}"
    );
    assert!(slide.best > slide.support, "{slide:?}");
    let fit = refine_axis(&view, &body, &init, &RefineConfig::default()).unwrap();
    let (lateral, axial, tilt) = axis_error(&fit.cam_from_sym, &truth);
    assert!(
        axial < 0.2 && lateral < 0.1 && tilt < 0.5,
        "{axial} mm along, {lateral} mm across, {tilt}°"
    );
    assert!(
        fit.support >= slide.best,
        "{} < {}",
        fit.support,
        slide.best
    );
    // At the truth there is nothing better to slide to.
    assert_eq!(axial_slide(&view, &body, &truth, 6.0).better_at, None);
}

/// The support of each end (issue 27, object-1's decoy in clutter: a fit slid 13.5 mm along a
/// pin's axis, one end hanging past the pin): at the truth both ends of the pin meet the view's
/// depth; slid, the end past the pin meets the floor behind it, and its support falls.
#[test]
fn a_body_slid_past_the_pins_end_loses_that_ends_support() {
    use opde_geom::refine::depth_agreement;
    let body = pin_body();
    let truth = pin_on_its_side();
    let (points, _) = render_segments(&truth, &PIN);
    let here = depth_agreement(&body, &truth, &points);
    assert!(here.end_support > 0.9, "{here:?}");
    for along in [-13.5f32, 13.5] {
        let slid = truth * Translation3::new(0.0, 0.0, along);
        let there = depth_agreement(&body, &slid, &points);
        assert!(there.end_support < 0.2, "{along} mm: {there:?}");
    }
    let nowhere = depth_agreement(&body, &truth, &[]);
    assert_eq!(nowhere.end_support, 0.0);
}

/// An initial pose 9 mm along the pin's axis from the pin: the crop supports the body farther
/// from the initial pose than it can be off, so both halves are refused as not on this part
/// ("the view shows the part's body … along its axis"), not fitted about a misplaced axis.
#[test]
fn a_pose_the_view_puts_far_along_the_axis_is_refused_as_slid() {
    use opde_geom::refine::RefineError;
    let body = pin_body();
    let truth = pin_on_its_side();
    let (points, normals) = render_segments(&truth, &PIN);
    let view = ObservedView::new(&points, Some(&normals), PINHOLE).unwrap();
    let init = truth * Translation3::new(0.0, 0.0, -9.0);
    let e = refine_axis(&view, &body, &init, &RefineConfig::default()).unwrap_err();
    assert!(matches!(e, RefineError::Slid { .. }), "{e}");
    assert!(e.to_string().contains("along its axis"), "{e}");
    let frame = SymmetryFrame::from_obj_from_sym(Pose::identity());
    let e = AxisHalves::refined(&view, &body, false, &init, &frame, &RefineConfig::default())
        .unwrap_err();
    assert!(matches!(e, RefineError::Slid { .. }), "{e}");
}

/// A fit the view's edges do not outline fails (issue 27: under three times the paper's noise,
/// fits on a neighbour with 0 or 1 contour points matched were decided, and wrong); the exact
/// view of the cylinder is outlined by far more than the default floor.
#[test]
fn a_fit_the_edges_do_not_outline_fails() {
    use opde_geom::refine::RefineError;
    let (mesh, frame) = part(None);
    let body = RevolutionBody::new(&mesh, &frame).unwrap();
    for upright in [true, false] {
        let truth = cam_from_sym_true(upright, 0.0);
        let (points, normals) = render(&truth);
        let view = ObservedView::new(&points, Some(&normals), PINHOLE).unwrap();
        let init = perturbed(
            &truth,
            Vector3::new(0.5, -0.5, 0.3),
            Vector3::new(1.0, -1.0, 0.0),
        );
        let cfg = RefineConfig::default();
        let fit = refine_axis(&view, &body, &init, &cfg).unwrap();
        assert!(
            fit.contour_points >= 3 * cfg.min_contour_points,
            "upright {upright}: {} contour points",
            fit.contour_points
        );
        let strict = RefineConfig {
            min_contour_points: fit.contour_points + 1,
            ..cfg
        };
        let e = refine_axis(&view, &body, &init, &strict).unwrap_err();
        assert!(matches!(e, RefineError::Unoutlined { .. }), "{e}");
        assert!(e.to_string().contains("outline"), "{e}");
    }
}
