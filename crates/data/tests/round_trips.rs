//! Write → read gives the same data: bit-exact for binary encodings (and for ascii too, since
//! opde writes the shortest decimal that parses back to the same f32).

use std::path::Path;

use opde_data::npy::{encode_npy, parse_npy};
use opde_data::pcd::{PcdEncoding, encode_pcd, parse_pcd};
use opde_data::ply::{PlyEncoding, encode_ply, parse_ply};
use opde_data::stl::{read_stl, write_stl};
use opde_geom::PointCloud;
use opde_geom::mesh::revolve_profile;
use opde_geom::nalgebra::{Point3, Vector3};
use proptest::prelude::*;

use crate::common::scratch;

fn cloud(with_normals: bool) -> impl Strategy<Value = PointCloud> {
    prop::collection::vec((any::<f32>(), any::<f32>(), any::<f32>()), 0..200).prop_map(move |v| {
        // Any finite bit pattern, subnormals and signed zeros included.
        let f = |x: f32| if x.is_finite() { x } else { 1.5 };
        let points: Vec<_> = v
            .iter()
            .map(|&(x, y, z)| Point3::new(f(x), f(y), f(z)))
            .collect();
        let normals = with_normals.then(|| {
            v.iter()
                .map(|&(x, y, z)| Vector3::new(f(y), f(z), f(x)))
                .collect()
        });
        PointCloud { points, normals }
    })
}

fn bits(c: &PointCloud) -> Vec<u32> {
    let mut out: Vec<u32> = c
        .points
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .map(f32::to_bits)
        .collect();
    if let Some(n) = &c.normals {
        out.extend(n.iter().flat_map(|v| [v.x, v.y, v.z]).map(f32::to_bits));
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn ply_round_trips_bit_exact(c in cloud(false), cn in cloud(true)) {
        for enc in [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian, PlyEncoding::BinaryBigEndian] {
            for c in [&c, &cn] {
                let back = parse_ply(Path::new("mem.ply"), &encode_ply(c, &[], enc)).expect("own output parses");
                prop_assert_eq!(bits(&back.cloud), bits(c));
                prop_assert_eq!(back.cloud.normals.is_some(), c.normals.is_some());
            }
        }
    }

    #[test]
    fn pcd_round_trips_bit_exact(c in cloud(false), cn in cloud(true)) {
        for enc in [PcdEncoding::Ascii, PcdEncoding::Binary] {
            for c in [&c, &cn] {
                let back = parse_pcd(Path::new("mem.pcd"), &encode_pcd(c, enc)).expect("own output parses");
                prop_assert_eq!(bits(&back), bits(c));
            }
        }
    }

    #[test]
    fn npy_round_trips_bit_exact(c in cloud(false), cn in cloud(true)) {
        for c in [&c, &cn] {
            let back = parse_npy(Path::new("mem.npy"), &encode_npy(c)).expect("own output parses");
            prop_assert_eq!(bits(&back), bits(c));
        }
    }
}

#[test]
fn ply_mesh_round_trips_faces() {
    let mesh = revolve_profile(&[(0.0, 0.0), (4.0, 0.0), (4.0, 10.0), (0.0, 10.0)], 16);
    let cloud = PointCloud::new(mesh.vertices.clone());
    for enc in [
        PlyEncoding::Ascii,
        PlyEncoding::BinaryLittleEndian,
        PlyEncoding::BinaryBigEndian,
    ] {
        let back = parse_ply(
            Path::new("mem.ply"),
            &encode_ply(&cloud, &mesh.triangles, enc),
        )
        .expect("parses");
        assert_eq!(back.triangles, mesh.triangles);
        assert_eq!(back.cloud.points, mesh.vertices);
    }
}

#[test]
fn stl_round_trips_the_surface() {
    let dir = scratch("stl");
    let mesh = revolve_profile(&[(0.0, 0.0), (4.0, 0.0), (4.0, 10.0), (0.0, 10.0)], 16);
    let path = dir.join("part.stl");
    write_stl(&path, &mesh).expect("writes");
    let back = read_stl(&path).expect("reads");
    assert_eq!(back.triangles.len(), mesh.triangles.len());
    for t in 0..mesh.triangles.len() {
        assert_eq!(back.corners(t), mesh.corners(t));
    }
    // Corners are welded back into shared vertices.
    assert!(back.vertices.len() < 3 * back.triangles.len());
}

/// A hand-made LZF stream with a literal run and back-references (one short, one long) decodes
/// into the column-major binary_compressed layout.
#[test]
fn pcd_binary_compressed_is_decoded() {
    let mut file = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary_compressed\n".to_vec();
    // Columns x x y y z z = six 1.0f32 = 24 bytes: a literal run of 4 bytes (ctrl 3), then a
    // back-reference of 7 + 11 + 2 = 20 bytes (ctrl 7 << 5, extra length 11) to offset 3 + 1 = 4.
    let stream = [3u8, 0, 0, 128, 63, 7 << 5, 11, 3];
    file.extend_from_slice(&(stream.len() as u32).to_le_bytes());
    file.extend_from_slice(&24u32.to_le_bytes());
    file.extend_from_slice(&stream);
    let c = parse_pcd(Path::new("mem.pcd"), &file).expect("decodes");
    assert_eq!(c.points, vec![Point3::new(1.0, 1.0, 1.0); 2]);
}

/// Regression: an ascii PLY declaring normals but holding no vertex read back without normals.
#[test]
fn ascii_ply_with_normals_and_no_vertices_keeps_normals() {
    let empty = PointCloud {
        points: vec![],
        normals: Some(vec![]),
    };
    let back = parse_ply(
        Path::new("e.ply"),
        &encode_ply(&empty, &[], PlyEncoding::Ascii),
    )
    .expect("parses");
    assert_eq!(back.cloud.normals, Some(vec![]));
}

#[test]
fn obj_quads_are_triangulated() {
    let dir = scratch("obj");
    let path = dir.join("quad.obj");
    std::fs::write(&path, "# a 10 mm square and a triangle\nv 0 0 0\nv 10 0 0\nv 10 10 0\nv 0 10 0\nv 0 0 5\nf 1 2 3 4\nf 1/1 2/2 5/3\n").expect("writable");
    let mesh = opde_data::obj::read_obj(&path).expect("reads");
    assert_eq!(mesh.vertices.len(), 5);
    assert_eq!(mesh.triangles.len(), 3);
    assert!(
        (mesh.area() - (100.0 + 25.0)).abs() < 1e-4,
        "area {}",
        mesh.area()
    );
}
