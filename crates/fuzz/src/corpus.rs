//! The seed corpus: every target's seed files, by name (made by `seeds.rs`'s generators).

use anyhow::{Context, Result};
use opde_data::npy::encode_npy;
use opde_data::pcd::{PcdEncoding, encode_pcd};
use opde_data::ply::{PlyEncoding, encode_ply};
use opde_geom::PointCloud;
use std::path::Path;

use crate::seeds::*;
use crate::targets::Target;

/// The seed files of one target, by name.
pub fn seeds(target: Target) -> Result<Vec<(String, Vec<u8>)>> {
    let cloud = seed_cloud();
    let bare = PointCloud::new(cloud.points.clone());
    let mesh = seed_mesh();
    let named = |v: Vec<(&str, Vec<u8>)>| v.into_iter().map(|(n, b)| (n.to_string(), b)).collect();
    Ok(match target {
        Target::Ply => named(vec![
            ("ascii.ply", encode_ply(&cloud, &[], PlyEncoding::Ascii)),
            ("le.ply", encode_ply(&cloud, &[], PlyEncoding::BinaryLittleEndian)),
            ("be.ply", encode_ply(&bare, &[], PlyEncoding::BinaryBigEndian)),
            (
                "mesh.ply",
                encode_ply(&PointCloud::new(mesh.vertices.clone()), &mesh.triangles, PlyEncoding::BinaryLittleEndian),
            ),
            (
                "mesh_ascii.ply",
                encode_ply(&PointCloud::new(mesh.vertices.clone()), &mesh.triangles, PlyEncoding::Ascii),
            ),
        ]),
        Target::Pcd => named(vec![
            ("ascii.pcd", encode_pcd(&cloud, PcdEncoding::Ascii)),
            ("binary.pcd", encode_pcd(&cloud, PcdEncoding::Binary)),
            ("compressed.pcd", pcd_compressed(&cloud)),
        ]),
        Target::Npy => named(vec![
            ("xyz.npy", encode_npy(&bare)),
            ("xyzn.npy", encode_npy(&cloud)),
            ("f8_fortran_be.npy", f64_npy_fortran_be(&cloud)),
        ]),
        Target::Stl => {
            let dir = std::env::temp_dir().join(format!("opde-fuzz-stl-{}", std::process::id()));
            std::fs::create_dir_all(&dir)?;
            let path = dir.join("seed.stl");
            opde_data::stl::write_stl(&path, &mesh)?;
            let binary = std::fs::read(&path)?;
            let _ = std::fs::remove_dir_all(&dir);
            named(vec![("binary.stl", binary), ("ascii.stl", ascii_stl(&mesh))])
        }
        Target::Obj => named(vec![("seed.obj", obj_text(&mesh))]),
        Target::Depth => named(vec![("depth.png", depth_png())]),
        Target::Intrinsics => named(vec![
            ("cam_k.json", intrinsics_json().into_bytes()),
            (
                "camera_mat.json",
                format!(
                    "{{\"camera_mat\": [[600, 0, 48], [0, 600, 36], [0, 0, 1]], \"image_size\": [{}, {}], \"depth_scale\": 0.1}}",
                    DEPTH_SIZE.0, DEPTH_SIZE.1
                )
                .into_bytes(),
            ),
            ("scene_camera.json", scene_camera_json().into_bytes()),
        ]),
        Target::Poses => named(poses_files()),
        Target::SceneCamera => named(vec![("scene_camera.json", scene_camera_json().into_bytes())]),
        Target::SceneGt => named(vec![("scene_gt.json", scene_gt_json().into_bytes())]),
        Target::ServeRequest => {
            use base64::Engine;
            let pose = opde_geom::pose::pose_to_matrix(&seed_pose());
            let ply = encode_ply(&bare, &[], PlyEncoding::BinaryLittleEndian);
            let body = serde_json::json!({
                "cloud": {"format": "ply", "data_base64": base64::engine::general_purpose::STANDARD.encode(ply)},
                "poses": [{"cam_from_obj": pose}],
                "policy": "reflection",
            });
            named(vec![("request.json", serde_json::to_vec_pretty(&body)?)])
        }
        Target::ModelJson | Target::Safetensors | Target::ObjectSpec => {
            let dir = model_dir();
            let file = match target {
                Target::Safetensors => "model.safetensors",
                _ => "model.json",
            };
            let bytes = std::fs::read(dir.join(file))
                .with_context(|| format!("the seed model {} (set OPDE_FUZZ_MODEL)", dir.display()))?;
            if target == Target::ObjectSpec {
                let meta: serde_json::Value = serde_json::from_slice(&bytes)?;
                let spec = serde_json::to_vec_pretty(&meta["object"])?;
                named(vec![("object.json", spec)])
            } else if target == Target::ModelJson {
                // And the same part scored by its geometry alone: the target then also loads it
                // without the weights, as `opde onboard --minutes 0` ships it.
                let mut meta: serde_json::Value = serde_json::from_slice(&bytes)?;
                meta["evidence"]["network"] = serde_json::Value::Bool(false);
                vec![
                    (file.to_string(), bytes),
                    (
                        "model-geometry.json".to_string(),
                        serde_json::to_vec_pretty(&meta)?,
                    ),
                ]
            } else {
                vec![(file.to_string(), bytes)]
            }
        }
    })
}

/// Writes every target's seeds into `dir/TARGET/`; returns how many files.
pub fn write_all(dir: &Path) -> Result<usize> {
    let mut n = 0;
    for t in Target::ALL {
        let sub = dir.join(t.name());
        std::fs::create_dir_all(&sub)?;
        for (name, bytes) in seeds(t)? {
            std::fs::write(sub.join(name), bytes)?;
            n += 1;
        }
    }
    Ok(n)
}
