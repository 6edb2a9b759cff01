//! Bad input gives a typed error naming the file and the problem, never a panic.

use std::path::Path;

use opde_data::ply::parse_ply;
use opde_data::{DataErrorKind, DepthOptions, ObjectSpec, read_cloud, read_mesh};
use opde_geom::GeomError;
use proptest::prelude::*;

use crate::common::{fixture, scratch};

fn message(e: &opde_data::DataError) -> String {
    e.to_string()
}

#[test]
fn truncated_ply() {
    let path = fixture("truncated.ply");
    let e = read_cloud(&path, &DepthOptions::default()).expect_err("truncated");
    assert!(matches!(e.kind, DataErrorKind::Truncated(_)), "{e}");
    assert!(
        message(&e).contains("truncated.ply") && message(&e).contains("vertex 3 of 10"),
        "{e}"
    );
}

#[test]
fn pcd_whose_header_lies_about_its_point_count() {
    let e =
        read_cloud(&fixture("lying_count.pcd"), &DepthOptions::default()).expect_err("short data");
    assert!(matches!(e.kind, DataErrorKind::Truncated(_)), "{e}");
    assert!(
        message(&e).contains("lying_count.pcd") && message(&e).contains("promises 100 points"),
        "{e}"
    );
}

#[test]
fn nan_filled_cloud() {
    let e = read_cloud(&fixture("nan_cloud.ply"), &DepthOptions::default())
        .expect_err("no valid point");
    assert!(
        matches!(
            e.kind,
            DataErrorKind::Geometry(GeomError::NoFinitePoints { total: 4 })
        ),
        "{e}"
    );
    assert!(message(&e).contains("nan_cloud.ply"), "{e}");
}

#[test]
fn empty_mesh() {
    let e = read_mesh(&fixture("empty.stl")).expect_err("no triangles");
    assert!(
        matches!(e.kind, DataErrorKind::Geometry(GeomError::EmptyMesh)),
        "{e}"
    );
    assert!(message(&e).contains("empty.stl"), "{e}");
}

#[test]
fn mesh_in_metres() {
    let e = read_mesh(&fixture("metres.stl")).expect_err("tiny extent");
    assert!(
        matches!(
            e.kind,
            DataErrorKind::Geometry(GeomError::MeshLooksLikeMetres { .. })
        ),
        "{e}"
    );
    assert!(
        message(&e).contains("metres") && message(&e).contains("1000"),
        "{e}"
    );
}

#[test]
fn json_with_a_missing_field() {
    let e = ObjectSpec::read(&fixture("missing_field.json")).expect_err("incomplete");
    assert!(matches!(e.kind, DataErrorKind::Json(_)), "{e}");
    assert!(
        message(&e).contains("missing_field.json") && message(&e).contains("missing field"),
        "{e}"
    );
}

#[test]
fn missing_file_and_unknown_extension() {
    let e = read_cloud(
        Path::new("/nonexistent/scene.ply"),
        &DepthOptions::default(),
    )
    .expect_err("absent");
    assert!(matches!(e.kind, DataErrorKind::Io { .. }), "{e}");
    let dir = scratch("ext");
    let p = dir.join("scene.xyz");
    std::fs::write(&p, "1 2 3\n").expect("writable");
    let e = read_cloud(&p, &DepthOptions::default()).expect_err("unknown type");
    assert!(message(&e).contains(".pcd"), "{e}");
}

#[test]
fn depth_png_without_intrinsics() {
    let dir = scratch("depth");
    let p = dir.join("d.png");
    let img = opde_data::depth::DepthImage {
        width: 4,
        height: 3,
        data: vec![1000; 12],
    };
    opde_data::depth::write_depth_png(&p, &img).expect("writes");
    let e = read_cloud(&p, &DepthOptions::default()).expect_err("needs intrinsics");
    assert!(message(&e).contains("--intrinsics"), "{e}");
}

#[test]
fn ply_face_pointing_past_the_vertices() {
    let text = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n";
    let e = parse_ply(Path::new("f.ply"), text).expect_err("bad index");
    assert!(message(&e).contains("face 0"), "{e}");
}

proptest! {
    /// Any byte soup after a valid header start gives an error or a cloud, never a panic.
    #[test]
    fn garbage_never_panics(tail in prop::collection::vec(any::<u8>(), 0..300), cut in 0usize..200) {
        let mut ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
        ply.extend_from_slice(&tail);
        let _ = parse_ply(Path::new("g.ply"), &ply);
        let _ = parse_ply(Path::new("g.ply"), &ply[..cut.min(ply.len())]);
        let mut pcd = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 5\nHEIGHT 1\nPOINTS 5\nDATA binary_compressed\n".to_vec();
        pcd.extend_from_slice(&tail);
        let _ = opde_data::pcd::parse_pcd(Path::new("g.pcd"), &pcd);
        let _ = opde_data::npy::parse_npy(Path::new("g.npy"), &tail);
        let _ = opde_data::stl::parse_stl(Path::new("g.stl"), &tail);
        let _ = opde_data::depth::parse_depth_png(Path::new("g.png"), &tail);
    }
}
