//! One synthetic scene end to end (20 parts: physics, rendering, noise, BOP writing) at the small
//! 640 × 480 and the Zivid 1944 × 1200 camera, single-threaded.

use criterion::{Criterion, criterion_group, criterion_main};
use opde_synth::bin::BinConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::noise::NoiseConfig;
use opde_synth::object::SynthObject;
use opde_synth::scene::{SceneRecipe, make_scene};
use opde_synth::writer::write_scene;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn scene(c: &mut Criterion) {
    let object = SynthObject::load("builtin:object-2", 1).expect("built in");
    let bin = BinConfig::default();
    let noise = NoiseConfig::default();
    let dir = std::env::temp_dir().join(format!("opde-bench-synth-{}", std::process::id()));
    let mut g = c.benchmark_group("synth_scene_20_parts");
    g.sample_size(10);
    for (name, camera) in [
        ("640x480", CameraConfig::small()),
        ("1944x1200", CameraConfig::zivid()),
    ] {
        let recipe = SceneRecipe {
            object: &object,
            distractor: None,
            instances: (20, 20),
            distractors: (0, 0),
            bin: &bin,
            camera: &camera,
            noise: &noise,
            depth_scale: 0.1,
        };
        let mut seed = 0u64;
        g.bench_function(name, |b| {
            b.iter(|| {
                seed += 1;
                let s =
                    make_scene(&recipe, 0, &mut ChaCha8Rng::seed_from_u64(seed)).expect("scene");
                write_scene(&dir, &s, &camera, 0.1, 1).expect("writes");
            })
        });
    }
    g.finish();
}

criterion_group!(benches, scene);
criterion_main!(benches);
