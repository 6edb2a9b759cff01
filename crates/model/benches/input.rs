//! The input stage for one initial pose: crop, resample, normalise, 720 × 32 candidate keypoints
//! and their nearest crop points; and the network's forward pass over all 720 candidates; for
//! the `cpu` (N = 1024) and `paper` (N = 4096) configs, on the Flex CPU backend.

use burn::prelude::*;
use criterion::{Criterion, criterion_group, criterion_main};
use opde_geom::nalgebra::{Isometry3, Translation3, UnitQuaternion};
use opde_model::{InputTensors, ModelConfig, prepare};
use std::hint::black_box;

#[path = "../tests/fixture.rs"]
mod fixture;

fn input(c: &mut Criterion) {
    let mesh = fixture::stepped_shaft();
    let spec = fixture::spec_of(&mesh);
    let init = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 480.0),
        UnitQuaternion::from_euler_angles(1.0, 0.4, -0.7),
    );
    let cloud = fixture::seen_by(&mesh, &init, 30_000, 1);
    let device = Device::flex();
    for cfg in [ModelConfig::cpu(), ModelConfig::paper()] {
        c.bench_function(&format!("prepare_input_{}", cfg.name), |b| {
            b.iter(|| black_box(prepare(&cloud, &spec, &init, &cfg, 1).expect("prepares")))
        });
        // Freshly initialised weights: the cost does not depend on their values.
        let x = prepare(&cloud, &spec, &init, &cfg, 1).expect("prepares");
        let net = cfg.init(32, &device).expect("valid");
        let t = InputTensors::new(&x, &device);
        let mut g = c.benchmark_group("network");
        g.sample_size(10);
        g.bench_function(format!("forward_720_candidates_{}", cfg.name), |b| {
            b.iter(|| black_box(net.forward(&t).into_data()))
        });
        g.finish();
    }
}

criterion_group!(benches, input);
criterion_main!(benches);
