//! Depth image → organised cloud: back-projection and normals.

use opde_data::depth::{DepthImage, depth_to_cloud};
use opde_data::intrinsics::{Intrinsics, parse_intrinsics};
use opde_geom::nalgebra::Vector3;
use std::path::Path;

const K: Intrinsics = Intrinsics {
    fx: 500.0,
    fy: 520.0,
    cx: 32.0,
    cy: 24.0,
};

#[test]
fn a_fronto_parallel_plane_back_projects_exactly() {
    let img = DepthImage {
        width: 64,
        height: 48,
        data: vec![5000; 64 * 48],
    };
    let c = depth_to_cloud(&img, &K, 0.1);
    assert_eq!(c.valid_count(), 64 * 48);
    let p = c.points[10 * 64 + 40];
    assert_eq!(p.z, 500.0);
    assert!((p.x - (40.0 - 32.0) * 500.0 / 500.0).abs() < 1e-4);
    assert!((p.y - (10.0 - 24.0) * 500.0 / 520.0).abs() < 1e-4);
    for n in &c.normals {
        assert!((n - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-5);
    }
}

#[test]
fn zero_depth_is_no_data_and_a_tilted_plane_gets_its_normal() {
    // z = 400 + 0.5·x (mm) sampled per pixel: a plane tilted about the y axis.
    let (w, h) = (64u32, 48u32);
    let mut data = Vec::new();
    for v in 0..h {
        for u in 0..w {
            // Solve z = 400 + 0.5·x with x = (u − cx)·z/fx.
            let a = (u as f32 - K.cx) / K.fx;
            let z = 400.0 / (1.0 - 0.5 * a);
            data.push(if u == 5 && v == 5 {
                0
            } else {
                (z * 10.0).round() as u16
            });
        }
    }
    let c = depth_to_cloud(
        &DepthImage {
            width: w,
            height: h,
            data,
        },
        &K,
        0.1,
    );
    assert_eq!(c.valid_count(), (w * h - 1) as usize);
    assert!(c.points[5 * 64 + 5].z.is_nan());
    let want = Vector3::new(0.5, 0.0, -1.0).normalize();
    let n = c.normals[20 * 64 + 30];
    assert!(n.dot(&want) > 0.9995, "normal {n:?}");
    assert_eq!(c.to_cloud().len(), (w * h - 1) as usize);
}

#[test]
fn intrinsics_files_in_both_styles() {
    let bop = serde_json::json!({"cam_K": [500.0, 0.0, 32.0, 0.0, 520.0, 24.0, 0.0, 0.0, 1.0], "depth_scale": 0.1});
    let c = parse_intrinsics(Path::new("bop.json"), &bop).expect("BOP style");
    assert_eq!(c.intrinsics, K);
    assert_eq!(c.depth_scale, Some(0.1));
    let zivid = serde_json::json!({"camera_mat": [[500.0, 0.0, 32.0], [0.0, 520.0, 24.0], [0.0, 0.0, 1.0]], "image_size": [64, 48]});
    let c = parse_intrinsics(Path::new("z.json"), &zivid).expect("camera_mat style");
    assert_eq!((c.intrinsics, c.image_size), (K, Some((64, 48))));
    let scene_camera = serde_json::json!({"0": bop});
    assert_eq!(
        parse_intrinsics(Path::new("s.json"), &scene_camera)
            .expect("scene_camera")
            .intrinsics,
        K
    );
    let e = parse_intrinsics(Path::new("bad.json"), &serde_json::json!({"fx": 1}))
        .expect_err("no matrix");
    assert!(
        e.to_string().contains("bad.json") && e.to_string().contains("cam_K"),
        "{e}"
    );
}
