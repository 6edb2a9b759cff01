//! The test part shared by the model's tests and benchmarks: a stepped shaft (Ø10 × 3 mm head,
//! Ø6 body, 30 mm long) and clouds of its posed surface; built-in parts on their exact axis in
//! generated Zivid bins.

use opde_data::depth::{DepthImage, depth_to_cloud};
use opde_data::{AxisSource, ObjectSpec};
use opde_geom::mesh::{AxisChoice, revolve_profile, sample_surface};
use opde_geom::{PointCloud, Pose, TriMesh};
use opde_synth::bin::BinConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::dataset::DEPTH_SCALE;
use opde_synth::noise::NoiseConfig;
use opde_synth::object::SynthObject;
use opde_synth::scene::{Scene, SceneRecipe, make_scene};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub fn stepped_shaft() -> TriMesh {
    let profile = [
        (0.0, 0.0),
        (5.0, 0.0),
        (5.0, 3.0),
        (3.0, 3.0),
        (3.0, 30.0),
        (0.0, 30.0),
    ];
    revolve_profile(&profile, 48)
}

/// The spec of a mesh with an automatically found axis and 32 keypoints.
pub fn spec_of(mesh: &TriMesh) -> ObjectSpec {
    ObjectSpec::from_mesh(
        mesh,
        "shaft",
        "test",
        AxisChoice::Auto,
        AxisSource::Auto,
        32,
    )
    .expect("valid mesh")
}

/// `n` seeded samples of the whole surface seen through `cam_from_obj`, with outward normals.
pub fn seen_by(mesh: &TriMesh, cam_from_obj: &Pose, n: usize, seed: u64) -> PointCloud {
    let s = sample_surface(mesh, n, seed).expect("has area");
    PointCloud::with_normals(
        s.points.iter().map(|p| cam_from_obj * p).collect(),
        s.normals
            .iter()
            .map(|v| cam_from_obj.rotation * v)
            .collect(),
    )
    .expect("matching")
}

/// A built-in part as `opde synth` loads it (its exact axis: the mesh's z through the origin).
pub fn builtin(name: &str) -> SynthObject {
    SynthObject::load(&format!("builtin:{name}"), 1).unwrap()
}

/// One generated Zivid bin of 12 `object`s with the default noise (seeded by `scene_id`), and
/// its camera-frame cloud with the depth image's normals.
pub fn zivid_bin(object: &SynthObject, scene_id: u32) -> (Scene, PointCloud) {
    bin_seen_by(
        object,
        scene_id,
        &CameraConfig::zivid(),
        &NoiseConfig::default(),
    )
}

/// [`zivid_bin`] seen by `camera` with the sensor noise `noise`.
pub fn bin_seen_by(
    object: &SynthObject,
    scene_id: u32,
    camera: &CameraConfig,
    noise: &NoiseConfig,
) -> (Scene, PointCloud) {
    let recipe = SceneRecipe {
        object,
        distractor: None,
        instances: (12, 12),
        distractors: (0, 0),
        bin: &BinConfig::default(),
        camera,
        noise,
        depth_scale: DEPTH_SCALE,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(40 + scene_id as u64);
    let scene = make_scene(&recipe, scene_id, &mut rng).unwrap();
    let organised = depth_to_cloud(
        &DepthImage {
            width: camera.width,
            height: camera.height,
            data: scene.depth.clone(),
        },
        &camera.intrinsics,
        DEPTH_SCALE,
    );
    let (points, normals): (Vec<_>, Vec<_>) = organised
        .points
        .iter()
        .zip(&organised.normals)
        .filter(|(p, _)| p.z.is_finite())
        .map(|(p, n)| (*p, *n))
        .unzip();
    (scene, PointCloud::with_normals(points, normals).unwrap())
}
