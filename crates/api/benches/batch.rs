//! The batch call for a 20-pose Zivid bin of object-2 (1944 × 1200 depth PNG), by stage —
//! decode (read the PNG, back-project), index (the scene's blocks), predict and decide (20
//! poses in one call) and all three together — and the same work through `opde predict` as a
//! process (warm: the binary and the model files in the page cache), beside it. Ten samples
//! each; criterion prints the medians.
//!
//! `cargo build --release -p opde && cargo bench -p opde-api --bench batch`

use std::hint::black_box;
use std::path::PathBuf;
use std::process::Command;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use opde_api::object::shipped_model;
use opde_api::sample_bin::SampleBin;
use opde_api::{Model, RuleChoice, Scene};
use opde_data::intrinsics::read_intrinsics;
use opde_data::{DepthOptions, read_cloud, read_poses};

const PARTS: usize = 20;

fn opde_binary() -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let bin = exe.parent()?.parent()?.join("opde");
    bin.exists().then_some(bin)
}

fn batch(c: &mut Criterion) {
    // What an embedding program does first (as the binary and the Python module do).
    opde_model::keep_freed_memory();
    let dir = std::env::temp_dir().join("opde-bench-batch");
    SampleBin::zivid("builtin:object-2", PARTS, 77)
        .and_then(|bin| bin.write(&dir))
        .expect("a bin written");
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
