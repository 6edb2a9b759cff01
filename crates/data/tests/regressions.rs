//! Regression tests for the hostile inputs of issue 14, one per root cause, named after the bug.
//! Each parses bytes in memory and must return a typed error (or, where the input is valid,
//! its contents) at once: no panic, no hang, no allocation sized by a header alone.

use std::path::Path;

use opde_data::bop::BopScene;
use opde_data::depth::parse_depth_png;
use opde_data::intrinsics::parse_intrinsics;
use opde_data::npy::parse_npy;
use opde_data::pcd::parse_pcd;
use opde_data::ply::parse_ply;
use opde_data::stl::parse_stl;
use opde_data::{DataErrorKind, LoadedCloud};
use opde_geom::PointCloud;
use opde_geom::nalgebra::{Point3, Vector3};

use crate::common::scratch;

fn p() -> &'static Path {
    Path::new("hostile")
}

const PLY_XYZ: &str = "property float x\nproperty float y\nproperty float z\n";

#[test]
fn regression_ply_vertex_count_times_stride_wraps() {
    // 4611686018427387905 × 12 bytes wraps to 12: one point was read and the file accepted.
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex 4611686018427387905\n{PLY_XYZ}end_header\n"
    )
    .into_bytes();
    b.extend_from_slice(&[0; 12]);
    let e = parse_ply(p(), &b).expect_err("refused");
    assert!(e.to_string().contains("more than any file holds"), "{e}");
}

#[test]
fn regression_ply_skipping_an_empty_element_of_count_1e18_hangs() {
    for format in ["ascii", "binary_little_endian"] {
        let b = format!(
            "ply\nformat {format} 1.0\nelement nothing 1000000000000000000\nelement vertex 0\n{PLY_XYZ}end_header\n"
        );
        let t = std::time::Instant::now();
        let c = parse_ply(p(), b.as_bytes()).expect("an empty element takes no bytes");
        assert!(c.cloud.is_empty());
        assert!(t.elapsed().as_secs() < 2, "{format} took {:?}", t.elapsed());
    }
}

#[test]
fn regression_ply_face_count_1e12_reserves_terabytes() {
    let b = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex 0\n{PLY_XYZ}element face 1000000000000\nproperty list uchar int vertex_indices\nend_header\n\x03"
    );
    let e = parse_ply(p(), b.as_bytes()).expect_err("truncated");
    assert!(matches!(e.kind, DataErrorKind::Truncated(_)), "{e}");
}

#[test]
fn regression_ply_face_index_minus_one_becomes_zero() {
    let head = format!(
        "ply\nformat ascii 1.0\nelement vertex 3\n{PLY_XYZ}element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n"
    );
    for bad in ["3 0 -1 2", "3 0 1 3.9", "2.5 0 1", "-1"] {
        let e = parse_ply(p(), format!("{head}{bad}\n").as_bytes()).expect_err(bad);
        assert!(e.to_string().contains("whole"), "{bad}: {e}");
    }
    assert_eq!(
        parse_ply(p(), format!("{head}3 0 1 2\n").as_bytes())
            .expect("valid")
            .triangles,
        vec![[0, 1, 2]]
    );
}

#[test]
fn regression_ply_ascii_body_under_a_binary_format_reads_garbage() {
    let mut text =
        format!("ply\nformat binary_little_endian 1.0\nelement vertex 4\n{PLY_XYZ}end_header\n");
    for i in 0..4 {
        text.push_str(&format!("{i}.25 {i}.5 400.125\n"));
    }
    let e = parse_ply(p(), text.as_bytes()).expect_err("refused");
    assert!(e.to_string().contains("does not match the header"), "{e}");
}

fn pcd(header: &str, body: &[u8]) -> Vec<u8> {
    let mut b = header.as_bytes().to_vec();
    b.extend_from_slice(body);
    b
}

#[test]
fn regression_pcd_count_zero_panics() {
    for count in ["0", "18446744073709551615", "100000"] {
        let b = pcd(
            &format!(
                "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 {count} 1\nPOINTS 1\nDATA binary\n"
            ),
            &[0; 12],
        );
        let e = parse_pcd(p(), &b).expect_err(count);
        assert!(e.to_string().contains("COUNT"), "{count}: {e}");
    }
}

#[test]
fn regression_pcd_points_2_to_the_62_capacity_overflow() {
    let head = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n";
    for data in ["binary", "binary_compressed", "ascii"] {
        let b = pcd(
            &format!("{head}POINTS 4611686018427387905\nDATA {data}\n"),
            &[1; 16],
        );
        assert!(parse_pcd(p(), &b).is_err(), "{data}");
    }
    let b = pcd(
        &format!("{head}WIDTH 4294967296\nHEIGHT 4294967297\nDATA ascii\n"),
        b"",
    );
    assert!(parse_pcd(p(), &b).is_err());
}

#[test]
fn regression_pcd_lzf_size_word_allocates_4_gib() {
    let b = pcd(
        "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA binary_compressed\n",
        &[4, 0, 0, 0, 0xff, 0xff, 0xff, 0xff, 3, 1, 2, 3, 4],
    );
    let e = parse_pcd(p(), &b).expect_err("refused");
    assert!(e.to_string().contains("cannot unpack"), "{e}");
}

#[test]
fn regression_npy_shape_2_to_the_62_capacity_overflow() {
    let mut header =
        "{'descr': '<f4', 'fortran_order': False, 'shape': (4611686018427387904, 3), }".to_string();
    header.push('\n');
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&(header.len() as u16).to_le_bytes());
    b.extend_from_slice(header.as_bytes());
    b.extend_from_slice(&[0; 24]);
    let e = parse_npy(p(), &b).expect_err("refused");
    assert!(
        e.to_string().contains("more data than any file holds"),
        "{e}"
    );
}

#[test]
fn regression_truncated_ascii_stl_onboards_part_of_a_part() {
    let facet = "facet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 10 0 0\nvertex 0 10 0\nendloop\nendfacet\n";
    let whole = format!("solid t\n{facet}{facet}endsolid t\n");
    assert!(parse_stl(p(), whole.as_bytes()).is_ok());
    let cut = format!("solid t\n{facet}");
    let e = parse_stl(p(), cut.as_bytes()).expect_err("cut at a facet boundary");
    assert!(matches!(e.kind, DataErrorKind::Truncated(_)), "{e}");
}

/// A PNG with a 100000 × 100000 16-bit grayscale header and no data.
fn huge_png() -> Vec<u8> {
    let depth = opde_data::depth::DepthImage {
        width: 2,
        height: 2,
        data: vec![1, 2, 3, 4],
    };
    let mut b = opde_data::depth::encode_depth_png(&depth);
    // IHDR data starts at byte 16: width, height (big endian); then fix the chunk's CRC.
    b[16..20].copy_from_slice(&100_000u32.to_be_bytes());
    b[20..24].copy_from_slice(&100_000u32.to_be_bytes());
    let crc = crc32(&b[12..29]);
    b[29..33].copy_from_slice(&crc.to_be_bytes());
    b
}

fn crc32(data: &[u8]) -> u32 {
    let mut crc = 0xffff_ffffu32;
    for &x in data {
        crc ^= x as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xedb8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

#[test]
fn regression_png_header_of_100000_squared_aborts() {
    let e = parse_depth_png(p(), &huge_png()).expect_err("refused");
    assert!(
        e.to_string().contains("larger than any depth sensor"),
        "{e}"
    );
}

#[test]
fn regression_intrinsics_mirror_or_ignore_bad_values() {
    let bad = [
        (
            r#"{"cam_K": [-900, 0, 320, 0, -900, 240, 0, 0, 1]}"#,
            "must be positive",
        ),
        (
            r#"{"cam_K": [0, 0, 320, 0, 900, 240, 0, 0, 1]}"#,
            "must be positive",
        ),
        (
            r#"{"cam_K": [900, 0, 320, 0, 900, 240, 0, 0, 1], "depth_scale": "0.1"}"#,
            "must be a number",
        ),
        (
            r#"{"cam_K": [900, 0, 320, 0, 900, 240, 0, 0, 1], "depth_scale": -0.1}"#,
            "plausible",
        ),
        (
            r#"{"cam_K": [900, 0, 3200, 0, 900, 240, 0, 0, 1], "image_size": [640, 480]}"#,
            "principal point",
        ),
        (
            r#"{"cam_K": [900, 0, 320, 0, 900, 240, 0, 0, 2]}"#,
            "no skew",
        ),
    ];
    for (json, says) in bad {
        let v: serde_json::Value = serde_json::from_str(json).expect("JSON");
        let e = parse_intrinsics(p(), &v).expect_err(json);
        assert!(e.to_string().contains(says), "{json}: {e}");
    }
}

#[test]
fn regression_scene_camera_and_gt_are_not_validated() {
    let dir = scratch("regression-scene");
    let write = |cam: &str, gt: &str| {
        std::fs::write(dir.join("scene_camera.json"), cam).expect("writable");
        std::fs::write(dir.join("scene_gt.json"), gt).expect("writable");
    };
    let cam_ok = r#"{"0": {"cam_K": [900, 0, 320, 0, 900, 240, 0, 0, 1], "depth_scale": 0.1}}"#;
    let gt_ok = r#"{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 400], "obj_id": 1}]}"#;
    write(cam_ok, gt_ok);
    assert!(BopScene::read(&dir, true).is_ok());
    write(
        &cam_ok.replace("[900, 0, 320, 0, 900", "[-900, 0, 320, 0, -900"),
        gt_ok,
    );
    assert!(
        BopScene::read(&dir, true)
            .expect_err("mirrored")
            .to_string()
            .contains("must be positive")
    );
    write(&cam_ok.replace("0.1", "-1"), gt_ok);
    assert!(
        BopScene::read(&dir, true)
            .expect_err("negative scale")
            .to_string()
            .contains("depth_scale")
    );
    write(cam_ok, &gt_ok.replace("[1, 0, 0, 0, 1", "[1, 0, 0, 0, 3"));
    let e = BopScene::read(&dir, true).expect_err("not a rotation");
    assert!(
        e.to_string().contains("image 0, instance 0") && e.to_string().contains("orthonormal"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn regression_zero_normals_are_used_and_nan_normals_drop_valid_points() {
    let points = vec![Point3::new(0.0, 0.0, 400.0), Point3::new(1.0, 0.0, 400.0)];
    for bad in [Vector3::zeros(), Vector3::new(f32::NAN, 0.0, 1.0)] {
        let raw = PointCloud {
            points: points.clone(),
            normals: Some(vec![Vector3::z(), bad]),
        };
        let loaded = LoadedCloud::from_raw(p(), raw, None).expect("the points are valid");
        assert_eq!(loaded.cloud.len(), 2, "no valid point is dropped");
        assert_eq!(loaded.bad_normals, 1);
        assert!(loaded.cloud.normals.is_none(), "normals are re-estimated");
    }
}
