use opde_geom::mesh::{AxisChoice, MeshDistance, analyse_mesh, revolve_profile, sample_surface};
use opde_geom::nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use opde_geom::{GeomError, TriMesh};
use proptest::prelude::*;

use crate::common::{angle_deg, pose, unit_vector};

/// A stepped shaft along z from 0 to 30 mm: Ø10 head (3 mm), Ø6 body.
fn stepped_shaft() -> TriMesh {
    revolve_profile(
        &[
            (0.0, 0.0),
            (5.0, 0.0),
            (5.0, 3.0),
            (3.0, 3.0),
            (3.0, 30.0),
            (0.0, 30.0),
        ],
        48,
    )
}

/// A flat cap: Ø40 × 6 mm disc.
fn cap() -> TriMesh {
    revolve_profile(&[(0.0, 0.0), (20.0, 0.0), (20.0, 6.0), (0.0, 6.0)], 64)
}

fn brute_distance(mesh: &TriMesh, p: &Point3<f32>) -> f32 {
    // Dense samples bound the true distance from above; the BVH must never exceed them.
    let s = sample_surface(mesh, 20000, 1).expect("mesh has area");
    s.points
        .iter()
        .map(|q| (q - p).norm())
        .fold(f32::INFINITY, f32::min)
}

#[test]
fn revolved_profile_is_closed_and_outward() {
    let m = stepped_shaft();
    m.validate().expect("valid mesh");
    // Divergence theorem: a closed outward mesh encloses positive volume = the solid's volume.
    let volume: f32 = (0..m.triangles.len())
        .map(|t| {
            let [a, b, c] = m.corners(t);
            a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
        })
        .sum();
    let exact = std::f32::consts::PI * (25.0 * 3.0 + 9.0 * 27.0);
    // A 48-gon holds (48/2π)·sin(2π/48) ≈ 99.7 % of the circle's area.
    assert!(
        (volume / exact - 0.9971).abs() < 0.002,
        "volume {volume} vs {exact}"
    );
}

#[test]
fn surface_samples_are_area_weighted_and_seeded() {
    // Two squares, one with four times the area of the other.
    let v = vec![
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(1.0, 0.0, 0.0),
        Point3::new(1.0, 1.0, 0.0),
        Point3::new(0.0, 1.0, 0.0),
        Point3::new(10.0, 0.0, 0.0),
        Point3::new(12.0, 0.0, 0.0),
        Point3::new(12.0, 2.0, 0.0),
        Point3::new(10.0, 2.0, 0.0),
    ];
    let m = TriMesh::new(v, vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]);
    let s = sample_surface(&m, 20000, 3).expect("has area");
    let big = s.points.iter().filter(|p| p.x >= 10.0).count() as f32 / 20000.0;
    assert!(
        (big - 0.8).abs() < 0.015,
        "fraction on the big square {big}"
    );
    assert_eq!(s, sample_surface(&m, 20000, 3).expect("has area"));
    assert_ne!(
        s.points,
        sample_surface(&m, 20000, 4).expect("has area").points
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn bvh_distance_matches_dense_sampling(p in (-20.0f32..20.0, -20.0f32..20.0, -10.0f32..40.0)) {
        let m = stepped_shaft();
        let d = MeshDistance::new(&m);
        let p = Point3::new(p.0, p.1, p.2);
        let exact = d.distance(&p);
        let sampled = brute_distance(&m, &p);
        // Sampling over-estimates by at most about the sample spacing (~0.15 mm here).
        prop_assert!(exact <= sampled + 1e-4, "BVH {exact} > sampled {sampled}");
        prop_assert!(sampled - exact < 0.3, "BVH {exact} far below sampled {sampled}");
    }

    #[test]
    fn analysis_recovers_a_moved_shaft_axis(obj_from_model in pose(50.0)) {
        let m = stepped_shaft().transformed(&obj_from_model);
        let a = analyse_mesh(&m, AxisChoice::Auto, 32, 7).expect("valid mesh");
        let axis = obj_from_model.rotation * Vector3::z();
        // The axis is the model's z axis (either sign), through the middle of the 30 mm length.
        prop_assert!(angle_deg(&a.frame.axis_obj(), &axis).min(angle_deg(&a.frame.axis_obj(), &-axis)) < 0.1);
        let centre = obj_from_model * Point3::new(0.0, 0.0, 15.0);
        prop_assert!((a.frame.origin_obj() - centre).norm() < 0.05);
        prop_assert!((a.axis_extent_mm.0 + 15.0).abs() < 0.01 && (a.axis_extent_mm.1 - 15.0).abs() < 0.01);
        prop_assert!((a.radius_mm - (15.0f32 * 15.0 + 25.0).sqrt()).abs() < 0.01);
        prop_assert_eq!(a.keypoints_obj.len(), 32);
    }

    #[test]
    fn given_axis_is_used(axis in unit_vector()) {
        let m = stepped_shaft();
        let a = analyse_mesh(&m, AxisChoice::Direction(axis), 8, 0).expect("valid mesh");
        let got = a.frame.axis_obj();
        prop_assert!((got - axis).norm().min((got + axis).norm()) < 1e-4);
    }
}

#[test]
fn the_axis_sign_follows_the_shape_not_the_mesh() {
    // Flipping the mesh end for end flips the frame's z in the object frame.
    let m = stepped_shaft();
    let flipped = m.transformed(&Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 30.0),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI),
    ));
    let a = analyse_mesh(&m, AxisChoice::Auto, 8, 0)
        .expect("valid")
        .frame
        .axis_obj();
    let b = analyse_mesh(&flipped, AxisChoice::Auto, 8, 0)
        .expect("valid")
        .frame
        .axis_obj();
    assert!((a + b).norm() < 1e-3, "{a:?} vs {b:?}");
}

#[test]
fn a_disc_gets_the_axis_of_its_smallest_extent() {
    let a = analyse_mesh(&cap(), AxisChoice::Auto, 8, 0).expect("valid");
    assert!(
        angle_deg(&a.frame.axis_obj(), &Vector3::z())
            .min(angle_deg(&a.frame.axis_obj(), &-Vector3::z()))
            < 0.1
    );
    assert!(a.residuals.revolution_max_mm < 0.05);
    // Flat both ends: the flip changes nothing.
    assert!(a.residuals.reflection_max_mm < 0.05);
}

#[test]
fn residuals_tell_symmetric_from_cued_parts() {
    let shaft = analyse_mesh(&stepped_shaft(), AxisChoice::Auto, 8, 0).expect("valid");
    assert!(
        shaft.residuals.revolution_max_mm < 0.05,
        "{:?}",
        shaft.residuals
    );
    // Head Ø10 vs body Ø6: flipping moves the head rim 2 mm off the surface.
    assert!(
        (shaft.residuals.reflection_max_mm - 2.0).abs() < 0.1,
        "{:?}",
        shaft.residuals
    );

    // A cue: squash one side of the head so it is no longer round.
    let mut cued = stepped_shaft();
    for v in &mut cued.vertices {
        if v.z <= 3.0 && v.x > 3.0 {
            v.x = 3.0 + (v.x - 3.0) * 0.2;
        }
    }
    let r = analyse_mesh(&cued, AxisChoice::Direction(Vector3::z()), 8, 0)
        .expect("valid")
        .residuals;
    assert!(r.revolution_max_mm > 1.0, "{r:?}");
}

#[test]
fn bad_meshes_give_typed_errors() {
    assert_eq!(TriMesh::default().validate(), Err(GeomError::EmptyMesh));
    let metres = stepped_shaft().scaled(0.001);
    assert!(matches!(
        metres.validate(),
        Err(GeomError::MeshLooksLikeMetres { .. })
    ));
    let mut bad = stepped_shaft();
    bad.triangles[0][1] = 10_000;
    assert!(matches!(
        bad.validate(),
        Err(GeomError::BadTriangleIndex {
            triangle: 0,
            index: 10_000,
            ..
        })
    ));
    let mut nan = stepped_shaft();
    nan.vertices[3].x = f32::NAN;
    assert_eq!(nan.validate(), Err(GeomError::NonFiniteVertex { index: 3 }));
    // Regression (issue 14): one stray vertex at 10¹² mm made the axis search run 40–50 s and
    // then onboard a 10¹² mm "part".
    let mut far = stepped_shaft();
    far.vertices[3].x = 1e12;
    assert!(matches!(
        far.validate(),
        Err(GeomError::MeshTooLarge { .. })
    ));
    assert!(analyse_mesh(&far, AxisChoice::Auto, 8, 0).is_err());
    let flat = TriMesh::new(
        vec![
            Point3::origin(),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(2.0, 0.0, 0.0),
        ],
        vec![[0, 1, 2]],
    );
    assert_eq!(flat.validate(), Err(GeomError::ZeroAreaMesh));
    assert!(matches!(
        analyse_mesh(&TriMesh::default(), AxisChoice::Auto, 8, 0),
        Err(GeomError::EmptyMesh)
    ));
}

/// Regression: revolving a profile that starts or ends on the axis put `-0.0` and `0.0`
/// coordinates on the axis, which welding kept apart, so the caps were open.
#[test]
fn revolve_profile_on_axis_is_watertight_after_welding() {
    assert!(stepped_shaft().is_watertight());
    let mut open = stepped_shaft();
    open.triangles.pop();
    assert!(!open.is_watertight());
    let neg_zero = TriMesh::new(
        vec![
            Point3::new(-0.0, 0.0, 0.0),
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
        ],
        vec![[0, 2, 1]],
    );
    assert_eq!(neg_zero.welded().vertices.len(), 2);
}
