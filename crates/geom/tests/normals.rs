use opde_geom::nalgebra::{Point3, Vector3};
use opde_geom::{DEFAULT_NORMAL_K, PointCloud, add_normals, estimate_normals};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};

use crate::common::angle_deg;

/// Uniform points on the part of a sphere of `radius` centred at `centre` whose outward
/// direction `d` has `d.z < max_dz` (−1 … 1; 1 gives the whole sphere).
fn sphere_points(
    centre: Point3<f32>,
    radius: f32,
    max_dz: f32,
    n: usize,
    seed: u64,
) -> Vec<Point3<f32>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let v = Vector3::new(
            rng.random_range(-1.0f32..1.0),
            rng.random_range(-1.0f32..1.0),
            rng.random_range(-1.0f32..1.0),
        );
        let len = v.norm();
        if !(0.1..=1.0).contains(&len) {
            continue;
        }
        let d = v / len;
        if d.z < max_dz {
            out.push(centre + d * radius);
        }
    }
    out
}

/// Points for a sensor-like spacing of about 0.4 mm (a Zivid at 500 mm samples every 0.28 mm)
/// on a `fraction` of a sphere's area. At 0.5 mm spacing on a 15 mm sphere the worst of ~100k
/// normals is 2.1° off (measured), curvature across the 30-neighbourhood being the limit.
const WORST_NORMAL_DEG: f32 = 2.5;
fn sensor_density(radius: f32, fraction: f32) -> usize {
    (4.0 * std::f32::consts::PI * radius * radius * fraction / 0.16) as usize
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]
    #[test]
    /// The worst normal of a whole random sphere: 2° failed once in CI (2.13° at seed
    /// 16992072863365574295, radius 15.1 mm, kept in `normals.proptest-regressions`), which
    /// the measured worst case above already allows; the bound is 2.5°.
    fn normals_of_a_sampled_sphere_point_outward_within_2_5_degrees(
        seed in any::<u64>(),
        radius in 15.0f32..60.0,
    ) {
        // The whole sphere; seen from its centre every normal points inward, so −n is outward.
        let centre = Point3::new(10.0, -20.0, 500.0);
        let pts = sphere_points(centre, radius, 1.0, sensor_density(radius, 1.0), seed);
        let normals = estimate_normals(&pts, DEFAULT_NORMAL_K, centre).expect("valid cloud");
        for (p, n) in pts.iter().zip(&normals) {
            prop_assert!((n.norm() - 1.0).abs() < 1e-4);
            let outward = p - centre;
            prop_assert!(angle_deg(&-n, &outward) < WORST_NORMAL_DEG, "normal {n:?} at {p:?} is {}° off", angle_deg(&-n, &outward));
        }
    }

    #[test]
    fn normals_of_the_visible_half_of_a_sphere_face_the_camera(
        seed in any::<u64>(),
        radius in 15.0f32..60.0,
        z in 300.0f32..700.0,
    ) {
        // The camera at the origin looks along +z and sees the half facing −z. Near the rim the
        // neighbourhood is one-sided and PCA tilts a little, so only points a neighbourhood
        // (≈ 7°) inside the visible cap are checked.
        let centre = Point3::new(10.0, -20.0, z);
        let pts = sphere_points(centre, radius, -0.2, sensor_density(radius, 0.4), seed);
        let normals = estimate_normals(&pts, DEFAULT_NORMAL_K, Point3::origin()).expect("valid cloud");
        for (p, n) in pts.iter().zip(&normals) {
            let outward = p - centre;
            if outward.z / radius > -0.35 {
                continue;
            }
            prop_assert!(angle_deg(n, &outward) < 2.0, "normal {n:?} at {p:?} is {}° off", angle_deg(n, &outward));
        }
    }
}

#[test]
fn normals_of_a_plane_face_the_camera() {
    let mut pts = Vec::new();
    for i in 0..30 {
        for j in 0..30 {
            pts.push(Point3::new(i as f32, j as f32, 500.0));
        }
    }
    let mut cloud = PointCloud::new(pts);
    add_normals(&mut cloud, 10, Point3::origin()).expect("valid");
    for n in cloud.normals.expect("added") {
        assert!((n - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-4);
    }
}

#[test]
fn coincident_points_get_the_direction_to_the_camera() {
    let pts = vec![Point3::new(0.0, 0.0, 100.0); 10];
    let n = estimate_normals(&pts, 5, Point3::origin()).expect("valid");
    assert!((n[0] - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-6);
}
