use opde_geom::nalgebra::Point3;
use opde_geom::{GeomError, KdIndex, KnnGraph};
use proptest::prelude::*;

use crate::common::points;

fn brute_nearest(cloud: &[Point3<f32>], q: &Point3<f32>) -> f32 {
    cloud
        .iter()
        .map(|p| (p - q).norm_squared())
        .fold(f32::INFINITY, f32::min)
}

proptest! {
    #[test]
    fn nearest_equals_brute_force(cloud in points(1..400, 50.0), queries in points(1..50, 60.0)) {
        let index = KdIndex::new(&cloud).expect("finite, non-empty");
        for q in &queries {
            let n = index.nearest(q);
            let brute = brute_nearest(&cloud, q);
            // Same distance (ties may pick a different index).
            prop_assert!((n.dist2 - brute).abs() <= 1e-3 * brute.max(1.0));
            prop_assert!(((cloud[n.index] - q).norm_squared() - n.dist2).abs() <= 1e-3 * brute.max(1.0));
        }
    }

    #[test]
    fn nearest_k_equals_brute_force(cloud in points(1..300, 50.0), q in points(1..2, 60.0), k in 1usize..40) {
        let index = KdIndex::new(&cloud).expect("finite, non-empty");
        let got = index.nearest_k(&q[0], k);
        let mut d: Vec<f32> = cloud.iter().map(|p| (p - q[0]).norm_squared()).collect();
        d.sort_by(f32::total_cmp);
        prop_assert_eq!(got.len(), k.min(cloud.len()));
        for (n, want) in got.iter().zip(&d) {
            prop_assert!((n.dist2 - want).abs() <= 1e-3 * want.max(1.0));
        }
    }
}

#[test]
fn empty_and_nan_clouds_are_rejected() {
    assert!(matches!(KdIndex::new(&[]), Err(GeomError::EmptyCloud)));
    let nan = vec![Point3::new(f32::NAN, 0.0, 0.0); 3];
    assert!(matches!(
        KdIndex::new(&nan),
        Err(GeomError::NoFinitePoints { total: 3 })
    ));
}

proptest! {
    /// Each graph row holds the `k` nearest points, nearest first (the same distances as a
    /// brute-force sort), and the row's last distance is the point's reach.
    #[test]
    fn graph_rows_are_the_k_nearest_in_order(cloud in points(1..300, 50.0), k in 1usize..24) {
        let k = k.min(cloud.len());
        let graph = KnnGraph::new(&cloud, k).expect("k ≤ n");
        let rows = graph.rows();
        prop_assert_eq!(rows.len(), cloud.len() * k);
        for (i, p) in cloud.iter().enumerate() {
            let mut want: Vec<f32> = cloud.iter().map(|c| (c - p).norm_squared()).collect();
            want.sort_by(f32::total_cmp);
            let row = &rows[i * k..(i + 1) * k];
            let mut seen = row.to_vec();
            seen.sort_unstable();
            seen.dedup();
            prop_assert_eq!(seen.len(), k, "a row names a point twice");
            for (j, w) in row.iter().zip(&want) {
                let d = (cloud[*j as usize] - p).norm_squared();
                prop_assert!((d - w).abs() <= 1e-3 * w.max(1.0), "point {i}: {d} for {w}");
            }
        }
    }

    /// A track's answers are the brute-force nearest, whether the queries creep (the row or
    /// the ball settles them), jump (a bounded tree search), or leave the cloud far behind.
    #[test]
    fn tracked_nearest_equals_brute_force(
        cloud in points(20..400, 50.0),
        stops in points(1..12, 200.0),
        k in 3usize..20,
        steps in 1usize..30,
    ) {
        let graph = KnnGraph::new(&cloud, k).expect("k ≤ n");
        let mut track = graph.track();
        for w in stops.windows(2).chain([&stops[..1]]) {
            let (from, to) = (w[0], *w.last().expect("a window"));
            for s in 0..=steps {
                let q = from + (to - from) * (s as f32 / steps as f32);
                let n = track.nearest(&q);
                let brute = brute_nearest(&cloud, &q);
                prop_assert!((n.dist2 - brute).abs() <= 1e-3 * brute.max(1.0));
                prop_assert!(((cloud[n.index] - q).norm_squared() - n.dist2).abs() <= 1e-3 * brute.max(1.0));
            }
        }
    }
}

/// Copies of one point tie: each row still names `k` distinct points, the copies first.
#[test]
fn graph_rows_with_duplicate_points_name_each_copy_once() {
    let mut cloud = vec![Point3::new(1.0, 2.0, 3.0); 4];
    cloud.extend((0..20).map(|i| Point3::new(i as f32, 0.0, 0.0)));
    let graph = KnnGraph::new(&cloud, 6).expect("k ≤ n");
    for i in 0..4 {
        let row = &graph.rows()[i * 6..i * 6 + 4];
        assert_eq!(row, &[0, 1, 2, 3], "row {i}: the copies by index");
    }
}

#[test]
fn a_graph_needs_k_of_its_points() {
    let cloud = vec![Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0)];
    assert!(matches!(
        KnnGraph::new(&cloud, 3),
        Err(GeomError::TooFew { available: 2, .. })
    ));
    assert!(KnnGraph::new(&cloud, 0).is_err());
}
