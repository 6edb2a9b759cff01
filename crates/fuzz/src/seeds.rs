//! The seed corpus: small valid files of every target, made from code (plus the shipped
//! `models/object-2` for the model targets), and the fixed companion files the targets use.

use std::path::{Path, PathBuf};

use opde_data::bop::{BopScene, GtInstance, SceneCamera};
use opde_data::depth::{DepthImage, encode_depth_png};
use opde_geom::nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use opde_geom::{PointCloud, Pose, TriMesh};

/// The shipped model the inference targets load (object-2, the cpu config).
pub fn model_dir() -> PathBuf {
    std::env::var_os("OPDE_FUZZ_MODEL")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/object-2"))
}

/// Where the seed part sits in the camera frame (mm).
const CENTRE_Z_MM: f32 = 400.0;

/// The initial pose the cloud targets are scored at: the part 400 mm in front of the camera.
pub fn seed_pose() -> Pose {
    Pose::from_parts(
        Translation3::new(0.0, 0.0, CENTRE_Z_MM),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.3),
    )
}

/// The view of a Ø20 × 14 mm cylinder (object-2's body) at the seed pose on a floor 30 mm
/// behind it, ray-cast on a coarse pixel grid (f = 600 px) over the crop, with normals toward
/// the camera: a cloud the axis refinement fits, so the seeds reach the network.
pub fn seed_cloud() -> PointCloud {
    const F: f32 = 600.0;
    const REACH: i32 = 30;
    let cam_from_sym = seed_pose()
        * Pose::from_parts(Translation3::new(0.0, 0.0, 7.0), UnitQuaternion::identity());
    let sym_from_cam = cam_from_sym.inverse();
    let floor = CENTRE_Z_MM + 30.0;
    let (mut points, mut normals) = (Vec::new(), Vec::new());
    for v in -REACH..=REACH {
        for u in -REACH..=REACH {
            let ray = Vector3::new(u as f32 / F, v as f32 / F, 1.0);
            let (mut best, mut normal) = (floor, Vector3::new(0.0, 0.0, -1.0));
            let o = sym_from_cam * Point3::origin();
            let d = sym_from_cam.rotation * ray;
            let (a, b, c) = (
                d.x * d.x + d.y * d.y,
                2.0 * (o.x * d.x + o.y * d.y),
                o.x * o.x + o.y * o.y - 100.0,
            );
            let disc = b * b - 4.0 * a * c;
            if a > 1e-12 && disc >= 0.0 {
                let t = (-b - disc.sqrt()) / (2.0 * a);
                let p = o + d * t;
                if t > 0.0 && p.z.abs() <= 7.0 && t < best {
                    best = t;
                    normal = cam_from_sym.rotation * Vector3::new(p.x, p.y, 0.0).normalize();
                }
            }
            for cap in [-7.0f32, 7.0] {
                let t = (cap - o.z) / d.z;
                let p = o + d * t;
                if t > 0.0 && p.x * p.x + p.y * p.y <= 100.0 && t < best {
                    best = t;
                    normal = cam_from_sym.rotation * Vector3::new(0.0, 0.0, cap.signum());
                }
            }
            let p = Point3::from(ray * best);
            points.push(p);
            normals.push(if normal.dot(&p.coords) > 0.0 {
                -normal
            } else {
                normal
            });
        }
    }
    PointCloud {
        points,
        normals: Some(normals),
    }
}

/// A closed Ø20 × 14 mm prism of 16 sides with a notch vertex on the top cap.
pub fn seed_mesh() -> TriMesh {
    let n = 16u32;
    let mut v = Vec::new();
    for i in 0..n {
        let a = i as f32 / n as f32 * std::f32::consts::TAU;
        v.push(Point3::new(10.0 * a.cos(), 10.0 * a.sin(), -7.0));
        v.push(Point3::new(10.0 * a.cos(), 10.0 * a.sin(), 7.0));
    }
    let (bottom, top) = (2 * n, 2 * n + 1);
    v.push(Point3::new(0.0, 0.0, -7.0));
    v.push(Point3::new(3.0, 0.0, 9.0));
    let mut t = Vec::new();
    for i in 0..n {
        let (b0, t0) = (2 * i, 2 * i + 1);
        let (b1, t1) = (2 * ((i + 1) % n), 2 * ((i + 1) % n) + 1);
        t.push([b0, b1, t1]);
        t.push([b0, t1, t0]);
        t.push([bottom, b1, b0]);
        t.push([top, t0, t1]);
    }
    TriMesh::new(v, t)
}

pub const DEPTH_SIZE: (u32, u32) = (96, 72);
/// Where the part's top is in the seed depth image (pixels), right of the principal point (48, 36).
const PART_PIXEL: (f32, f32) = (72.0, 36.0);

/// The initial pose of the depth targets: at the part in the seed depth image, 16 mm right of
/// the optical axis (pixel 72 at fx 600, 400 mm away).
pub fn depth_pose() -> Pose {
    Pose::from_parts(
        Translation3::new(16.0, 0.0, CENTRE_Z_MM + 7.0),
        UnitQuaternion::identity(),
    )
}

/// A floor 420 mm away with the seed part's top 400 mm away right of the middle, so that a
/// mirrored camera shows (depth_scale 0.1).
pub fn depth_image() -> DepthImage {
    let (w, h) = DEPTH_SIZE;
    let data = (0..w * h)
        .map(|i| {
            let (u, v) = ((i % w) as f32 - PART_PIXEL.0, (i / w) as f32 - PART_PIXEL.1);
            if u * u + v * v < 15.0 * 15.0 {
                4000
            } else {
                4200
            }
        })
        .collect();
    DepthImage {
        width: w,
        height: h,
        data,
    }
}

pub fn depth_png() -> Vec<u8> {
    encode_depth_png(&depth_image())
}

const CAM_K: [f32; 9] = [600.0, 0.0, 48.0, 0.0, 600.0, 36.0, 0.0, 0.0, 1.0];

pub fn intrinsics_json() -> String {
    format!(
        "{{\"cam_K\": {CAM_K:?}, \"depth_scale\": 0.1, \"image_size\": [{}, {}]}}\n",
        DEPTH_SIZE.0, DEPTH_SIZE.1
    )
}

pub(crate) fn scene() -> BopScene {
    let camera = SceneCamera {
        cam_k: CAM_K,
        depth_scale: 0.1,
        cam_r_w2c: None,
        cam_t_w2c: None,
    };
    let mut s = BopScene::default();
    s.cameras.insert(0, camera);
    s.gt.insert(
        0,
        vec![
            GtInstance::new(&seed_pose(), 1),
            GtInstance::new(&Pose::identity(), 1),
        ],
    );
    s
}

pub(crate) fn scene_json(file: &str) -> String {
    let dir = std::env::temp_dir().join(format!("opde-fuzz-scene-{}", std::process::id()));
    scene().write(&dir).expect("the temp folder is writable");
    let text = std::fs::read_to_string(dir.join(file)).expect("just written");
    let _ = std::fs::remove_dir_all(&dir);
    text
}

pub fn scene_camera_json() -> String {
    scene_json("scene_camera.json")
}

pub fn scene_gt_json() -> String {
    scene_json("scene_gt.json")
}

/// A binary_compressed PCD of the cloud: column-major, LZF with literal runs only.
pub(crate) fn pcd_compressed(cloud: &PointCloud) -> Vec<u8> {
    let mut raw = Vec::new();
    for c in 0..3 {
        for p in &cloud.points {
            raw.extend_from_slice(&p[c].to_le_bytes());
        }
    }
    let mut lzf = Vec::new();
    for chunk in raw.chunks(32) {
        lzf.push((chunk.len() - 1) as u8);
        lzf.extend_from_slice(chunk);
    }
    let n = cloud.len();
    let mut out = format!(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary_compressed\n"
    )
    .into_bytes();
    out.extend_from_slice(&(lzf.len() as u32).to_le_bytes());
    out.extend_from_slice(&(raw.len() as u32).to_le_bytes());
    out.extend_from_slice(&lzf);
    out
}

pub(crate) fn ascii_stl(mesh: &TriMesh) -> Vec<u8> {
    let mut s = String::from("solid seed\n");
    for t in 0..mesh.triangles.len() {
        s.push_str(" facet normal 0 0 0\n  outer loop\n");
        for p in mesh.corners(t) {
            s.push_str(&format!("   vertex {} {} {}\n", p.x, p.y, p.z));
        }
        s.push_str("  endloop\n endfacet\n");
    }
    s.push_str("endsolid\n");
    s.into_bytes()
}

pub(crate) fn obj_text(mesh: &TriMesh) -> Vec<u8> {
    let mut s = String::from("# seed\n");
    for p in &mesh.vertices {
        s.push_str(&format!("v {} {} {}\n", p.x, p.y, p.z));
    }
    for t in &mesh.triangles {
        s.push_str(&format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1));
    }
    s.into_bytes()
}

pub(crate) fn f64_npy_fortran_be(cloud: &PointCloud) -> Vec<u8> {
    let n = cloud.len();
    let mut header = format!("{{'descr': '>f8', 'fortran_order': True, 'shape': ({n}, 3), }}");
    let total = 6 + 4 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = b"\x93NUMPY".to_vec();
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for c in 0..3 {
        for p in &cloud.points {
            out.extend_from_slice(&(p[c] as f64).to_be_bytes());
        }
    }
    out
}

pub(crate) fn poses_files() -> Vec<(&'static str, Vec<u8>)> {
    let p = seed_pose();
    let (r, t) = opde_geom::pose::pose_to_rt(&p);
    let m = opde_geom::pose::pose_to_matrix(&p);
    vec![
        (
            "rt.json",
            format!("[{{\"cam_R_m2c\": {r:?}, \"cam_t_m2c\": {t:?}, \"obj_id\": 1}}]").into_bytes(),
        ),
        (
            "matrix.json",
            format!("[{{\"cam_from_obj\": {m:?}}}]").into_bytes(),
        ),
        (
            "per_image.json",
            format!("{{\"0\": [{{\"cam_R_m2c\": {r:?}, \"cam_t_m2c\": {t:?}}}]}}").into_bytes(),
        ),
    ]
}
