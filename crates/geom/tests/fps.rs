use opde_geom::nalgebra::Point3;
use opde_geom::{GeomError, farthest_point_sampling, resample_indices};
use proptest::prelude::*;

use crate::common::points;

fn min_pairwise(pts: &[Point3<f32>]) -> f32 {
    let mut best = f32::INFINITY;
    for i in 0..pts.len() {
        for j in i + 1..pts.len() {
            best = best.min((pts[i] - pts[j]).norm());
        }
    }
    best
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn fps_keypoints_are_farther_apart_than_random_samples(cloud in points(300..800, 40.0), seed in any::<u64>()) {
        let k = 32;
        let fps: Vec<_> = farthest_point_sampling(&cloud, k).expect("enough points").iter().map(|&i| cloud[i]).collect();
        let random: Vec<_> = resample_indices(cloud.len(), k, seed).expect("non-empty").iter().map(|&i| cloud[i]).collect();
        let (d_fps, d_rand) = (min_pairwise(&fps), min_pairwise(&random));
        prop_assert!(d_fps > d_rand, "FPS min distance {d_fps} <= random {d_rand}");
    }

    #[test]
    fn fps_picks_distinct_points(cloud in points(40..200, 40.0)) {
        let picked = farthest_point_sampling(&cloud, 32).expect("enough points");
        let mut sorted = picked.clone();
        sorted.sort_unstable();
        sorted.dedup();
        prop_assert_eq!(sorted.len(), 32);
    }
}

#[test]
fn fps_with_too_few_points_is_an_error() {
    let pts = vec![Point3::origin(); 5];
    assert!(matches!(
        farthest_point_sampling(&pts, 6),
        Err(GeomError::TooFew {
            asked: 6,
            available: 5,
            ..
        })
    ));
}
