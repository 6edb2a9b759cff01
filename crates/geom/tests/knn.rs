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
    /// The graph's nearest point from any start is the index's (the same distance; ties may pick
    /// another point), whether the certificate holds or the index answers.
    #[test]
    fn graph_nearest_from_any_start_equals_the_index(
        cloud in points(20..400, 50.0),
        queries in points(1..40, 60.0),
        k in 3usize..20,
        start in any::<prop::sample::Index>(),
    ) {
        let index = KdIndex::new(&cloud).expect("finite, non-empty");
        let graph = KnnGraph::new(&cloud, k).expect("k ≤ n");
        prop_assert_eq!(graph.rows().len(), cloud.len() * k);
        for q in &queries {
            let brute = brute_nearest(&cloud, q);
            // From an arbitrary point, and from the answer's nearest point (where the
            // certificate usually holds).
            let near = index.nearest(q).index;
            for s in [start.index(cloud.len()), near] {
                let n = graph.nearest_from(q, s);
                prop_assert!((n.dist2 - brute).abs() <= 1e-3 * brute.max(1.0));
                prop_assert!(((cloud[n.index] - q).norm_squared() - n.dist2).abs() <= 1e-3 * brute.max(1.0));
            }
            // A query next to a point: the certificate's case.
            let jittered = cloud[near] + (q - cloud[near]) * 1e-3;
            let n = graph.nearest_from(&jittered, near);
            prop_assert!((n.dist2 - brute_nearest(&cloud, &jittered)).abs() <= 1e-6);
        }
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
