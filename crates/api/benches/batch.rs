//! The batch call for a 20-pose Zivid bin of object-2 (1944 × 1200 depth PNG), by stage —
//! decode (read the PNG, back-project), index (the scene's blocks), predict and decide (20
//! poses in one call) and all three together — and the same work through `opde predict` as a
//! process (warm: the binary and the model files in the page cache), beside it. Ten samples
//! each; criterion prints the medians.
//!
//! `cargo build --release -p opde && cargo bench -p opde-api --bench batch`

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::process::Command;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use opde_api::object::shipped_model;
use opde_api::{Model, RuleChoice, Scene};
use opde_data::bop::SceneCamera;
use opde_data::depth::{DepthImage, write_depth_png};
use opde_data::intrinsics::read_intrinsics;
use opde_data::{DepthOptions, read_cloud, read_poses};
use opde_geom::pose::pose_to_matrix;
use opde_geom::{PoseNoise, random_initial_pose};
use opde_synth::bin::BinConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::dataset::DEPTH_SCALE;
use opde_synth::noise::NoiseConfig;
use opde_synth::object::SynthObject;
use opde_synth::scene::{SceneRecipe, make_scene};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const PARTS: usize = 20;

/// Writes a 20-part Zivid bin (depth PNG, camera, one initial pose per part) into `dir`.
fn write_bin(dir: &Path) {
    let object = SynthObject::load("builtin:object-2", 1).expect("built-in");
    let camera = CameraConfig::zivid();
    let (noise, bin) = (NoiseConfig::default(), BinConfig::default());
    let recipe = SceneRecipe {
        object: &object,
        distractor: None,
        instances: (PARTS, PARTS),
        distractors: (0, 0),
        bin: &bin,
        camera: &camera,
        noise: &noise,
        depth_scale: DEPTH_SCALE,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let scene = make_scene(&recipe, 0, &mut rng).expect("a bin");
    std::fs::create_dir_all(dir).expect("a folder");
    let depth = DepthImage {
        width: camera.width,
        height: camera.height,
        data: scene.depth.clone(),
    };
    write_depth_png(&dir.join("depth.png"), &depth).expect("written");
    let cam = SceneCamera {
        cam_k: camera.intrinsics.cam_k(),
        depth_scale: DEPTH_SCALE,
        cam_r_w2c: None,
        cam_t_w2c: None,
    };
    std::fs::write(
        dir.join("camera.json"),
        serde_json::to_string(&cam).expect("JSON"),
    )
    .expect("written");
    let frame = object.spec.frame();
    let poses: Vec<_> = scene
        .instances
        .iter()
        .map(|i| {
            let init =
                random_initial_pose(&i.cam_from_obj, &frame, &PoseNoise::default(), &mut rng);
            serde_json::json!({"cam_from_obj": pose_to_matrix(&init)})
        })
        .collect();
    std::fs::write(
        dir.join("poses.json"),
        serde_json::to_string(&poses).expect("JSON"),
    )
    .expect("written");
}

fn opde_binary() -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let bin = exe.parent()?.parent()?.join("opde");
    bin.exists().then_some(bin)
}

fn batch(c: &mut Criterion) {
    // What an embedding program does first (as the binary and the Python module do).
    opde_model::keep_freed_memory();
    let dir = std::env::temp_dir().join("opde-bench-batch");
    write_bin(&dir);
    let png = dir.join("depth.png");
    let depth = DepthOptions {
        camera: Some(read_intrinsics(&dir.join("camera.json")).expect("camera")),
        depth_scale: None,
    };
    let poses: Vec<_> = read_poses(&dir.join("poses.json"), None)
        .expect("poses")
        .into_iter()
        .map(|p| p.cam_from_obj)
        .collect();
    let model = Model::load_cpu(&shipped_model("object-2")).expect("the shipped model");
    let rule = model.rule(&RuleChoice::default()).expect("a rule");

    let mut g = c.benchmark_group("batch_20_poses_zivid_bin");
    g.sample_size(10);
    g.bench_function("decode", |b| {
        b.iter(|| black_box(read_cloud(&png, &depth).expect("read")))
    });
    let cloud = read_cloud(&png, &depth).expect("read").cloud;
    g.bench_function("index", |b| {
        b.iter_batched(
            || cloud.clone(),
            |c| black_box(Scene::from_cloud(c).expect("a scene")),
            BatchSize::LargeInput,
        )
    });
    let scene = Scene::read(&png, &depth).expect("a scene");
    g.bench_function("predict_and_decide", |b| {
        b.iter(|| black_box(model.predict(&scene, &poses, &rule, 0).expect("predicts")))
    });
    g.bench_function("read_index_predict_decide", |b| {
        b.iter(|| {
            let scene = Scene::read(&png, &depth).expect("a scene");
            black_box(model.predict(&scene, &poses, &rule, 0).expect("predicts"))
        })
    });
    match opde_binary() {
        Some(bin) => {
            let run = || {
                let out = Command::new(&bin)
                    .args(["predict", "--json", "--model"])
                    .arg(model.dir())
                    .arg("--cloud")
                    .arg(&png)
                    .arg("--intrinsics")
                    .arg(dir.join("camera.json"))
                    .arg("--poses")
                    .arg(dir.join("poses.json"))
                    .output()
                    .expect("runs");
                assert!(
                    out.status.success(),
                    "{}",
                    String::from_utf8_lossy(&out.stderr)
                );
            };
            run(); // warm
            g.bench_function("opde_predict_process", |b| b.iter(run));
        }
        None => eprintln!(
            "opde_predict_process skipped: build the binary first (cargo build --release -p opde)"
        ),
    }
    g.finish();
}

criterion_group!(benches, batch);
criterion_main!(benches);
