use opde_geom::nalgebra::{Point3, Vector3};
use opde_geom::{
    CropSource, GeomError, PointCloud, SceneCloud, crop_sphere, normalise, resample,
    resample_indices, voxel_downsample,
};
use proptest::prelude::*;

use crate::common::points;

proptest! {
    #[test]
    fn resample_gives_exactly_n_valid_indices(available in 1usize..500, n in 1usize..1000, seed in any::<u64>()) {
        let idx = resample_indices(available, n, seed).expect("non-empty");
        prop_assert_eq!(idx.len(), n);
        prop_assert!(idx.iter().all(|&i| i < available));
        let mut uniq = idx.clone();
        uniq.sort_unstable();
        uniq.dedup();
        // Without repetition when there are enough points, every point when there are too few.
        prop_assert_eq!(uniq.len(), n.min(available));
    }

    #[test]
    fn resample_is_deterministic_for_a_seed(available in 1usize..500, n in 1usize..600, seed in any::<u64>()) {
        prop_assert_eq!(resample_indices(available, n, seed).unwrap(), resample_indices(available, n, seed).unwrap());
    }

    #[test]
    fn crop_keeps_exactly_the_points_inside(cloud in points(0..300, 50.0), r in 1.0f32..60.0) {
        let c = Point3::new(5.0, -3.0, 2.0);
        let cloud = PointCloud::new(cloud);
        let cropped = crop_sphere(&cloud, &c, r);
        let inside = cloud.points.iter().filter(|p| (*p - c).norm() <= r).count();
        prop_assert_eq!(cropped.len(), inside);
        prop_assert!(cropped.points.iter().all(|p| (p - c).norm() <= r + 1e-4));
    }

    /// The blocked scan returns what a plain filter returns, in cloud order, NaN points never.
    #[test]
    fn crop_indices_equal_a_plain_filter(cloud in points(0..300, 50.0), nan_every in 2usize..40, r in 1.0f32..60.0) {
        let c = Point3::new(5.0, -3.0, 2.0);
        let mut pts = cloud;
        for p in pts.iter_mut().step_by(nan_every) {
            p.y = f32::NAN;
        }
        let cloud = PointCloud::new(pts);
        let plain: Vec<usize> = (0..cloud.len())
            .filter(|&i| (cloud.points[i] - c).norm_squared() <= r * r)
            .collect();
        prop_assert_eq!(opde_geom::crop_sphere_indices(&cloud, &c, r), plain);
    }

    /// The indexed scene crops what the scan crops, in cloud order, NaN points never: over
    /// clouds of several block groups (1,024 points each), in random and in row-like order.
    #[test]
    fn scene_crops_equal_the_scan(
        cloud in points(0..3000, 50.0),
        sorted in any::<bool>(),
        nan_every in 2usize..400,
        centre in (-40.0f32..40.0, -40.0f32..40.0, -40.0f32..40.0),
        r in 0.5f32..60.0,
    ) {
        let mut pts = cloud;
        if sorted {
            pts.sort_by(|a, b| a.y.total_cmp(&b.y).then(a.x.total_cmp(&b.x)));
        }
        for p in pts.iter_mut().step_by(nan_every) {
            p.z = f32::NAN;
        }
        let cloud = PointCloud::new(pts);
        let c = Point3::new(centre.0, centre.1, centre.2);
        let scene = SceneCloud::new(cloud.clone());
        prop_assert_eq!(scene.crop_indices(&c, r), opde_geom::crop_sphere_indices(&cloud, &c, r));
    }

    /// A crop cut from a pre-cut neighbourhood is the whole cloud's crop, wherever the
    /// neighbourhood was cut (inside it or not).
    #[test]
    fn a_crop_within_a_neighbourhood_is_the_whole_clouds_crop(
        cloud in points(0..300, 30.0),
        off in (-8.0f32..8.0, -8.0f32..8.0, -8.0f32..8.0),
        r in 1.0f32..15.0,
    ) {
        let cloud = PointCloud::new(cloud);
        let near_centre = Point3::new(1.0, 2.0, -1.0);
        let near_r = r + 5.0;
        let near = opde_geom::crop_sphere_indices(&cloud, &near_centre, near_r);
        let centre = near_centre + Vector3::new(off.0, off.1, off.2);
        prop_assert_eq!(
            opde_geom::crop_sphere_within(&cloud, &near, &near_centre, near_r, &centre, r),
            opde_geom::crop_sphere_indices(&cloud, &centre, r)
        );
    }

    #[test]
    fn voxels_keep_one_point_per_occupied_cell(cloud in points(1..400, 30.0), voxel in 0.5f32..10.0) {
        let cloud = PointCloud::new(cloud);
        let down = voxel_downsample(&cloud, voxel).expect("valid voxel");
        let mut cells: Vec<[i64; 3]> = cloud.points.iter().map(|p| [0, 1, 2].map(|a| (p[a] / voxel).floor() as i64)).collect();
        cells.sort_unstable();
        cells.dedup();
        prop_assert_eq!(down.len(), cells.len());
    }
}

#[test]
fn normalise_centres_and_scales() {
    let cloud = PointCloud::with_normals(
        vec![Point3::new(10.0, 0.0, 0.0), Point3::new(0.0, 20.0, 0.0)],
        vec![Vector3::x(), Vector3::y()],
    )
    .expect("matching");
    let n = normalise(&cloud, &Point3::new(0.0, 0.0, 0.0), 10.0).expect("positive radius");
    assert_eq!(n.points[0], Point3::new(1.0, 0.0, 0.0));
    assert_eq!(n.points[1], Point3::new(0.0, 2.0, 0.0));
    assert_eq!(n.normals, cloud.normals);
    assert!(matches!(
        normalise(&cloud, &Point3::origin(), 0.0),
        Err(GeomError::NotPositive { .. })
    ));
}

#[test]
fn resampling_an_empty_cloud_is_an_error() {
    assert!(matches!(
        resample(&PointCloud::default(), 10, 0),
        Err(GeomError::EmptyCloud)
    ));
}

#[test]
fn nan_points_are_dropped_and_an_all_nan_cloud_is_an_error() {
    let mut pts = vec![Point3::new(f32::NAN, 0.0, 0.0); 4];
    let all_nan = PointCloud::new(pts.clone());
    assert!(matches!(
        all_nan.into_finite(),
        Err(GeomError::NoFinitePoints { total: 4 })
    ));
    pts.push(Point3::new(1.0, 2.0, 3.0));
    let (clean, dropped) = PointCloud::new(pts).into_finite().expect("one valid point");
    assert_eq!((clean.len(), dropped), (1, 4));
    assert!(matches!(
        PointCloud::default().into_finite(),
        Err(GeomError::EmptyCloud)
    ));
}

#[test]
fn voxel_averages_normals() {
    let cloud = PointCloud::with_normals(
        vec![Point3::new(0.1, 0.1, 0.1), Point3::new(0.2, 0.2, 0.2)],
        vec![Vector3::x(), Vector3::y()],
    )
    .expect("matching");
    let down = voxel_downsample(&cloud, 1.0).expect("valid");
    assert_eq!(down.len(), 1);
    let n = down.normals.expect("kept")[0];
    assert!((n - Vector3::new(1.0, 1.0, 0.0).normalize()).norm() < 1e-6);
}

/// Golden: the seeded stream behind every crop resampling. A change here changes every
/// dataset and training run made with the same seed.
#[test]
fn resample_golden() {
    assert_eq!(
        resample_indices(10, 5, 42).expect("non-empty"),
        GOLDEN_SUBSET
    );
    assert_eq!(
        resample_indices(3, 8, 11).expect("non-empty"),
        GOLDEN_REPEAT
    );
}
const GOLDEN_SUBSET: [usize; 5] = [2, 7, 3, 9, 8];
const GOLDEN_REPEAT: [usize; 8] = [0, 1, 2, 0, 1, 2, 0, 1];
