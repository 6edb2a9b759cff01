//! Geometry benchmarks: the nearest-neighbour work of one inference (720 candidates × 32
//! keypoints into a 4,096-point crop), the `cpu` config's xyz graph (k 20 over 1,024 points) and
//! kNN-30 normal estimation.

use criterion::{Criterion, criterion_group, criterion_main};
use opde_geom::nalgebra::Point3;
use opde_geom::{KdIndex, KnnGraph, PointCloud, crop_sphere_indices, estimate_normals};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// `n` points on a wavy surface patch about 500 mm in front of the camera, like a depth crop.
fn surface(n: usize, seed: u64) -> Vec<Point3<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let side = (n as f32).sqrt() * 0.5; // ~0.5 mm spacing
    (0..n)
        .map(|_| {
            let (x, y) = (rng.random_range(-side..side), rng.random_range(-side..side));
            Point3::new(x, y, 500.0 + 5.0 * (x * 0.1).sin() * (y * 0.07).cos())
        })
        .collect()
}

fn nn_queries(c: &mut Criterion) {
    let points = surface(4096, 1);
    let index = KdIndex::new(&points).expect("valid");
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let queries: Vec<Point3<f32>> = (0..720 * 32)
        .map(|_| {
            let jitter: [f32; 3] = rng.random();
            points[rng.random_range(0..points.len())]
                + opde_geom::nalgebra::Vector3::from(jitter.map(|v| v - 0.5))
        })
        .collect();
    c.bench_function("nn_23040_queries_into_4096", |b| {
        b.iter(|| {
            let mut sum = 0usize;
            for q in &queries {
                sum += index.nearest(q).index;
            }
            black_box(sum)
        })
    });
}

/// The `cpu` config's static DGCNN graph: the 20 nearest of each of the 1,024 sampled points.
fn knn_graph(c: &mut Criterion) {
    let points = surface(1024, 5);
    c.bench_function("knn_graph_k20_1024", |b| {
        b.iter(|| black_box(KnnGraph::new(&points, 20).expect("valid")))
    });
}

fn normals(c: &mut Criterion) {
    let small = surface(4096, 3);
    c.bench_function("normals_knn30_4096", |b| {
        b.iter(|| black_box(estimate_normals(&small, 30, Point3::origin())))
    });
    let large = surface(300_000, 4);
    let mut g = c.benchmark_group("large");
    g.sample_size(10);
    g.bench_function("normals_knn30_300k", |b| {
        b.iter(|| black_box(estimate_normals(&large, 30, Point3::origin())))
    });
    g.finish();
}

/// The crop of one pose in a Zivid-sized scene (2.3 M points over a 400 mm bin, a 15 mm
/// sphere): the blocked scan against the plain filter it replaced (issue 15), in one run.
fn crop(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let points: Vec<Point3<f32>> = (0..2_332_800)
        .map(|_| {
            let (x, y): (f32, f32) = (
                rng.random_range(-200.0..200.0),
                rng.random_range(-130.0..130.0),
            );
            Point3::new(x, y, 600.0 + 40.0 * (x * 0.03).sin())
        })
        .collect();
    let cloud = PointCloud::new(points);
    let centre = cloud.points[12_345];
    let mut g = c.benchmark_group("crop");
    g.sample_size(20);
    g.bench_function("blocked_2_3m_points", |b| {
        b.iter(|| black_box(crop_sphere_indices(&cloud, &centre, 15.0)))
    });
    g.bench_function("plain_filter_2_3m_points", |b| {
        b.iter(|| {
            let r2 = 15.0f32 * 15.0;
            let v: Vec<usize> = cloud
                .points
                .iter()
                .enumerate()
                .filter(|(_, p)| (*p - centre).norm_squared() <= r2)
                .map(|(i, _)| i)
                .collect();
            black_box(v)
        })
    });
    g.finish();
}

criterion_group!(benches, nn_queries, knn_graph, normals, crop);
criterion_main!(benches);
