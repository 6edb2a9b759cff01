//! The fuzz targets: one per reader or command-level input. Each runs the library path a command
//! runs on that input (read, check, and where the input feeds inference, one prediction with the
//! shipped model), so a hang or panic anywhere downstream of the reader is found too.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use opde_data::bop::BopScene;
use opde_data::depth::parse_depth_png;
use opde_data::intrinsics::read_intrinsics;
use opde_data::{DepthOptions, ObjectSpec, read_cloud, read_mesh, read_poses};
use opde_geom::mesh::AxisChoice;
use opde_geom::{PointCloud, Pose};
use opde_model::Predictor;

use crate::seeds;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    Ply,
    Pcd,
    Npy,
    Stl,
    Obj,
    Depth,
    Intrinsics,
    Poses,
    SceneCamera,
    SceneGt,
    ModelJson,
    Safetensors,
    ObjectSpec,
    ServeRequest,
}

impl Target {
    pub const ALL: [Target; 14] = [
        Target::Ply,
        Target::Pcd,
        Target::Npy,
        Target::Stl,
        Target::Obj,
        Target::Depth,
        Target::Intrinsics,
        Target::Poses,
        Target::SceneCamera,
        Target::SceneGt,
        Target::ModelJson,
        Target::Safetensors,
        Target::ObjectSpec,
        Target::ServeRequest,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Target::Ply => "ply",
            Target::Pcd => "pcd",
            Target::Npy => "npy",
            Target::Stl => "stl",
            Target::Obj => "obj",
            Target::Depth => "depth",
            Target::Intrinsics => "intrinsics",
            Target::Poses => "poses",
            Target::SceneCamera => "scene_camera",
            Target::SceneGt => "scene_gt",
            Target::ModelJson => "model_json",
            Target::Safetensors => "safetensors",
            Target::ObjectSpec => "object_spec",
            Target::ServeRequest => "serve_request",
        }
    }

    pub fn about(self) -> &'static str {
        match self {
            Target::Ply => "PLY cloud or mesh → read → predict (cloud) / onboard (mesh)",
            Target::Pcd => "PCD (ascii, binary, binary_compressed) → read → predict",
            Target::Npy => "NPY N×3 / N×6 → read → predict",
            Target::Stl => "STL (ascii, binary) → read → onboard (axis search, spec)",
            Target::Obj => "OBJ → read → onboard",
            Target::Depth => "16-bit depth PNG with fixed intrinsics → back-project → predict",
            Target::Intrinsics => "intrinsics JSON with a fixed depth PNG → back-project → predict",
            Target::Poses => "initial-poses JSON → read → predict each (first 3)",
            Target::SceneCamera => "BOP scene_camera.json → scene read → clouds of each camera",
            Target::SceneGt => "BOP scene_gt.json → scene read → every ground-truth pose",
            Target::ModelJson => {
                "model.json beside the shipped weights and part mesh → load → predict"
            }
            Target::Safetensors => {
                "model.safetensors beside the shipped model.json → load → predict"
            }
            Target::ObjectSpec => "object spec JSON → read → symmetry frame and keypoints",
            Target::ServeRequest => {
                "a POST /v1/predict body → opde serve's handler, in-process → answer or refusal"
            }
        }
    }

    /// The file name an input of this target is written under.
    pub fn file_name(self) -> &'static str {
        match self {
            Target::Ply => "input.ply",
            Target::Pcd => "input.pcd",
            Target::Npy => "input.npy",
            Target::Stl => "input.stl",
            Target::Obj => "input.obj",
            Target::Depth => "input.png",
            Target::Intrinsics => "camera.json",
            Target::Poses => "poses.json",
            Target::SceneCamera => "scene_camera.json",
            Target::SceneGt => "scene_gt.json",
            Target::ModelJson => "model.json",
            Target::Safetensors => "model.safetensors",
            Target::ObjectSpec => "object.json",
            Target::ServeRequest => "request.json",
        }
    }

    /// Whether the input is text (text mutations apply).
    pub fn is_text(self) -> bool {
        !matches!(self, Target::Npy | Target::Depth | Target::Safetensors)
    }

    pub fn by_name(name: &str) -> Option<Target> {
        Target::ALL.into_iter().find(|t| t.name() == name)
    }
}

/// `opde-fuzz exec`: exit 0 when the input was accepted, 1 with one `error:` line when it was
/// refused; anything else (a panic's 101, a signal) is what the driver looks for.
pub fn exec_main(target: &str, file: &Path) -> ExitCode {
    let Some(target) = Target::by_name(target) else {
        eprintln!("error: unknown target {target:?}");
        return ExitCode::from(2);
    };
    match exec(target, file) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.starts_with(ORACLE) => {
            eprintln!("{e}");
            ExitCode::from(WRONG_ANSWER)
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// An accepted input whose result breaks a law every valid input keeps: a silent wrong answer.
pub const ORACLE: &str = "oracle: ";
/// The exit code of an execution that broke an oracle.
pub const WRONG_ANSWER: u8 = 3;

/// The laws a camera-frame cloud back-projected from the seed depth image keeps, whatever its
/// camera's numbers: every point in front of the camera (z > 0), and the part, the nearest
/// points, right of the optical axis (x > 0), where the seed image has it. A negative depth
/// scale breaks the first; a mirroring camera (negative focal lengths) or a principal point
/// outside the image, the second.
fn depth_oracle(cloud: &PointCloud) -> Outcome {
    if let Some(p) = cloud.points.iter().find(|p| p.z.is_nan() || p.z <= 0.0) {
        return Err(format!(
            "{ORACLE}a depth image gave a point behind the camera: {p:?}"
        ));
    }
    let mut z: Vec<f32> = cloud.points.iter().map(|p| p.z).collect();
    z.sort_by(f32::total_cmp);
    let Some(&near) = z.get(z.len() / 20) else {
        return Ok(());
    };
    let part: Vec<f32> = cloud
        .points
        .iter()
        .filter(|p| p.z <= near)
        .map(|p| p.x)
        .collect();
    let mean_x = part.iter().sum::<f32>() / part.len().max(1) as f32;
    if mean_x.is_nan() || mean_x <= 0.0 {
        return Err(format!(
            "{ORACLE}a mirrored camera or a principal point off the image: the part, right of the optical axis in the image, came out at x = {mean_x} mm"
        ));
    }
    Ok(())
}

type Outcome = Result<(), String>;

fn s<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// A scratch folder for the companion files of one execution, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new() -> Result<Self, String> {
        let dir = std::env::temp_dir().join(format!("opde-fuzz-exec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).map_err(s)?;
        Ok(Self(dir))
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn exec(target: Target, file: &Path) -> Outcome {
    match target {
        Target::Ply => {
            let cloud = read_cloud(file, &DepthOptions::default()).map_err(s)?;
            match read_mesh(file) {
                // A PLY with faces is a mesh to onboard, without them a scene to predict on.
                Ok(mesh) => onboard(&mesh),
                Err(_) => predict_on(&cloud.cloud, &[seeds::seed_pose()], &seeds::model_dir()),
            }
        }
        Target::Pcd | Target::Npy => {
            let cloud = read_cloud(file, &DepthOptions::default()).map_err(s)?;
            predict_on(&cloud.cloud, &[seeds::seed_pose()], &seeds::model_dir())
        }
        Target::Stl | Target::Obj => onboard(&read_mesh(file).map_err(s)?),
        Target::Depth => {
            let scratch = Scratch::new()?;
            let camera = scratch.0.join("camera.json");
            std::fs::write(&camera, seeds::intrinsics_json()).map_err(s)?;
            depth_predict(file, &camera)
        }
        Target::Intrinsics => {
            let scratch = Scratch::new()?;
            let depth = scratch.0.join("depth.png");
            std::fs::write(&depth, seeds::depth_png()).map_err(s)?;
            depth_predict(&depth, file)
        }
        Target::Poses => {
            let poses = read_poses(file, None).map_err(s)?;
            let poses: Vec<Pose> = poses.iter().take(3).map(|p| p.cam_from_obj).collect();
            predict_on(&seeds::seed_cloud(), &poses, &seeds::model_dir())
        }
        Target::SceneCamera | Target::SceneGt => {
            let scratch = Scratch::new()?;
            let other = if target == Target::SceneCamera {
                ("scene_gt.json", seeds::scene_gt_json())
            } else {
                ("scene_camera.json", seeds::scene_camera_json())
            };
            std::fs::copy(file, scratch.0.join(target.file_name())).map_err(s)?;
            std::fs::write(scratch.0.join(other.0), other.1).map_err(s)?;
            let scene = BopScene::read(&scratch.0, true).map_err(s)?;
            let depth = parse_depth_png(Path::new("depth.png"), &seeds::depth_png()).map_err(s)?;
            for camera in scene.cameras.values() {
                let cloud = camera.cloud(&depth)?;
                depth_oracle(&cloud)?;
                predict_on(&cloud, &[seeds::depth_pose()], &seeds::model_dir())?;
            }
            for instances in scene.gt.values() {
                for gt in instances {
                    let pose = gt.cam_from_obj().map_err(s)?;
                    if !pose.translation.vector.iter().all(|v| v.is_finite()) {
                        return Err("a ground-truth pose is not finite".into());
                    }
                }
            }
            Ok(())
        }
        Target::ModelJson | Target::Safetensors => {
            let scratch = Scratch::new()?;
            let seed = seeds::model_dir();
            for name in [
                "model.json",
                "model.safetensors",
                opde_model::PART_FILE,
                opde_model::evidence_store::TABLE_FILE,
            ] {
                if name == target.file_name() {
                    std::fs::copy(file, scratch.0.join(name)).map_err(s)?;
                } else if seed.join(name).exists() {
                    std::fs::copy(seed.join(name), scratch.0.join(name)).map_err(s)?;
                }
            }
            predict_on(&seeds::seed_cloud(), &[seeds::seed_pose()], &scratch.0)?;
            // A model.json that scores by the geometry alone must also load without weights.
            let geometry_only = serde_json::from_slice::<opde_model::ModelMeta>(
                &std::fs::read(scratch.0.join("model.json")).map_err(s)?,
            )
            .is_ok_and(|m| m.geometry_only());
            if geometry_only {
                let _ = std::fs::remove_file(scratch.0.join("model.safetensors"));
                predict_on(&seeds::seed_cloud(), &[seeds::seed_pose()], &scratch.0)?;
            }
            Ok(())
        }
        Target::ServeRequest => {
            let body = std::fs::read(file).map_err(s)?;
            let service =
                opde_serve::Service::load(&opde_serve::ServeConfig::new(vec![seeds::model_dir()]))
                    .map_err(s)?;
            service
                .predict(&body, &std::sync::atomic::AtomicBool::new(false))
                .map(|_| ())
                .map_err(|r| r.message)
        }
        Target::ObjectSpec => {
            let spec = ObjectSpec::read(file).map_err(s)?;
            let frame = spec.frame();
            let k = spec.keypoints();
            if k.is_empty()
                || !frame
                    .obj_from_sym()
                    .translation
                    .vector
                    .iter()
                    .all(|v| v.is_finite())
            {
                return Err("the spec's frame or keypoints are unusable".into());
            }
            Ok(())
        }
    }
}

/// What `opde object MESH` does with a mesh: the axis search and the spec.
fn onboard(mesh: &opde_geom::TriMesh) -> Outcome {
    ObjectSpec::from_mesh(
        mesh,
        "fuzz",
        "fuzz",
        AxisChoice::Auto,
        opde_data::AxisSource::Auto,
        opde_data::object_spec::DEFAULT_KEYPOINTS,
    )
    .map(|_| ())
    .map_err(s)
}

fn depth_predict(depth: &Path, camera: &Path) -> Outcome {
    let camera = read_intrinsics(camera).map_err(s)?;
    let cloud = read_cloud(
        depth,
        &DepthOptions {
            camera: Some(camera),
            depth_scale: None,
        },
    )
    .map_err(s)?;
    depth_oracle(&cloud.cloud)?;
    predict_on(&cloud.cloud, &[seeds::depth_pose()], &seeds::model_dir())
}

/// Loads the model folder and scores each pose on the cloud, as `opde predict` does.
fn predict_on(cloud: &PointCloud, poses: &[Pose], model: &Path) -> Outcome {
    let device = opde_model::device_by_name("cpu").map_err(s)?;
    let predictor = Predictor::load(model, &device).map_err(s)?;
    // Indexed, as `opde predict` crops it.
    let scene = opde_geom::SceneCloud::new(cloud.clone());
    for (i, pose) in poses.iter().enumerate() {
        match predictor.predict(&scene, pose, i as u64) {
            Ok(p) => {
                let mass = [0, 1].map(|r| p.distribution.reflection_mass(r));
                if !mass.iter().all(|m| m.is_finite()) {
                    return Err("a prediction's reflection mass is not finite".into());
                }
            }
            // No decision, as `opde predict` prints it: an answer for this pose.
            Err(opde_model::ModelError::RefinementFailed(_)) => {}
            // A pose far from the points, say: a refusal is an answer.
            Err(e) => return Err(s(e)),
        }
    }
    Ok(())
}
