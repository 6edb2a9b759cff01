//! File-format benchmarks: reading a 300k-point binary PLY (the size of a cropped depth frame).

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use opde_data::ply::{PlyEncoding, encode_ply, parse_ply};
use opde_geom::PointCloud;
use opde_geom::nalgebra::{Point3, Vector3};
use std::hint::black_box;

fn cloud(n: usize, normals: bool) -> PointCloud {
    let points = (0..n)
        .map(|i| Point3::new(i as f32 * 0.1, (i % 640) as f32, 500.0))
        .collect();
    let normals = normals.then(|| vec![Vector3::new(0.0, 0.0, -1.0); n]);
    PointCloud { points, normals }
}

fn ply_read(c: &mut Criterion) {
    for (name, normals) in [
        ("read_binary_ply_300k_xyz", false),
        ("read_binary_ply_300k_xyz_normals", true),
    ] {
        let bytes = encode_ply(
            &cloud(300_000, normals),
            &[],
            PlyEncoding::BinaryLittleEndian,
        );
        let dir = std::env::temp_dir().join(format!("opde-bench-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("writable");
        let path = dir.join(format!("{name}.ply"));
        std::fs::write(&path, &bytes).expect("writable");
        // From disk (page cache), as `opde` reads it.
        c.bench_function(name, |b| {
            b.iter(|| black_box(opde_data::ply::read_ply(&path).expect("valid")))
        });
        c.bench_function(&format!("{name}_parse_only"), |b| {
            b.iter(|| black_box(parse_ply(Path::new("mem.ply"), &bytes).expect("valid")))
        });
    }
}

criterion_group!(benches, ply_read);
criterion_main!(benches);
