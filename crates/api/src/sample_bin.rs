//! A synthetic bin as a cell hands it to opde: one depth image from the simulated Zivid, its
//! camera, and one initial pose per part drawn the way a pose estimator errs (the truth with a
//! random reflection and revolution plus the paper's noise). What the examples, the batch bench
//! and the service's load test send, so all of them measure the same request.

use std::path::{Path, PathBuf};

use opde_data::bop::SceneCamera;
use opde_data::depth::{DepthImage, encode_depth_png};
use opde_geom::pose::pose_to_matrix;
use opde_geom::{Pose, PoseNoise, random_initial_pose};
use opde_synth::bin::BinConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::dataset::DEPTH_SCALE;
use opde_synth::noise::NoiseConfig;
use opde_synth::object::SynthObject;
use opde_synth::scene::{SceneRecipe, make_scene};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::{ApiError, Result};

/// A bin of parts seen by the simulated Zivid (1944 × 1200), with one initial pose per part.
#[derive(Debug, Clone)]
pub struct SampleBin {
    pub depth: DepthImage,
    pub camera: SceneCamera,
    /// One initial pose per part, in the order of `cam_from_obj_true`.
    pub cam_from_obj_init: Vec<Pose>,
    pub cam_from_obj_true: Vec<Pose>,
}

/// Where [`SampleBin::write`] put the files `opde predict` reads.
#[derive(Debug, Clone)]
pub struct SampleBinFiles {
    pub depth_png: PathBuf,
    pub camera_json: PathBuf,
    pub poses_json: PathBuf,
}

impl SampleBin {
    /// `parts` copies of `part` (a built-in name or a mesh path) dropped into the default bin;
    /// the same seed gives the same bin and poses.
    pub fn zivid(part: &str, parts: usize, seed: u64) -> Result<Self> {
        if parts == 0 {
            return Err(ApiError::settings("a sample bin needs at least one part"));
        }
        let object = SynthObject::load(part, 1)?;
        let camera = CameraConfig::zivid();
        let (noise, bin) = (NoiseConfig::default(), BinConfig::default());
        let recipe = SceneRecipe {
            object: &object,
            distractor: None,
            instances: (parts, parts),
            distractors: (0, 0),
            bin: &bin,
            camera: &camera,
            noise: &noise,
            depth_scale: DEPTH_SCALE,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let scene = make_scene(&recipe, 0, &mut rng)?;
        let frame = object.spec.frame();
        let cam_from_obj_true: Vec<Pose> = scene.instances.iter().map(|i| i.cam_from_obj).collect();
        let cam_from_obj_init = cam_from_obj_true
            .iter()
            .map(|t| random_initial_pose(t, &frame, &PoseNoise::default(), &mut rng))
            .collect();
        Ok(Self {
            depth: DepthImage {
                width: camera.width,
                height: camera.height,
                data: scene.depth,
            },
            camera: SceneCamera {
                cam_k: camera.intrinsics.cam_k(),
                depth_scale: DEPTH_SCALE,
                cam_r_w2c: None,
                cam_t_w2c: None,
            },
            cam_from_obj_init,
            cam_from_obj_true,
        })
    }

    /// The depth image as the 16-bit PNG a camera driver writes.
    pub fn depth_png(&self) -> Vec<u8> {
        encode_depth_png(&self.depth)
    }

    /// The initial poses as `opde predict --poses` reads them.
    pub fn poses_json(&self) -> serde_json::Value {
        self.cam_from_obj_init
            .iter()
            .map(|p| serde_json::json!({"cam_from_obj": pose_to_matrix(p)}))
            .collect()
    }

    /// Writes `depth.png`, `camera.json` (an `--intrinsics` file) and `poses.json` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<SampleBinFiles> {
        std::fs::create_dir_all(dir).map_err(|e| ApiError::write(dir, e))?;
        let files = SampleBinFiles {
            depth_png: dir.join("depth.png"),
            camera_json: dir.join("camera.json"),
            poses_json: dir.join("poses.json"),
        };
        let camera = serde_json::to_string(&self.camera).map_err(|e| ApiError::write(dir, e))?;
        for (path, bytes) in [
            (&files.depth_png, self.depth_png()),
            (&files.camera_json, camera.into_bytes()),
            (
                &files.poses_json,
                self.poses_json().to_string().into_bytes(),
            ),
        ] {
            std::fs::write(path, bytes).map_err(|e| ApiError::write(path, e))?;
        }
        Ok(files)
    }
}
