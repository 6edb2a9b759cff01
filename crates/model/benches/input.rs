//! Inference for one part by stage, for the `cpu` (N = 1024) and `paper` (N = 4096) configs on
//! the Flex CPU backend: the input stage (crop + normals, candidate keypoints and their nearest
//! crop points), the whole forward pass over the 720 candidates, and the scoring part (the
//! aggregator and the head) per 1,000 candidates; and the plain-Rust forward pass of the same
//! weights (`CpuNet`, what the predictor runs on the CPU) beside burn's.
//!
//! The axis refinement (docs/refinement.md) on a generated Zivid bin of each built-in part on
//! its exact axis: both halves (view + fits) from the crop, and the `cpu` input stage with and
//! without it (the crop scanning the whole 2.3 M-point cloud, or through the scene's index, and
//! the index's one-off cost per image), and the geometric evidence
//! of all 720 candidates about the refined halves (docs/evidence.md); and the default pipeline
//! end to end (crop, refinement, the `cpu` network, the evidence, the distribution).
//!
//! `OPDE_BENCH_CONFIGS=cpu` limits the configs; `OPDE_BENCH_KEY_WIDTH=32` overrides the key
//! width (to measure a lighter `cpu`).

use burn::prelude::*;
use criterion::{Criterion, criterion_group, criterion_main};
use opde_geom::nalgebra::{Isometry3, Translation3, UnitQuaternion};
use opde_geom::{Bin, CandidateGrid, SceneCloud};
use opde_model::{Axes, InputTensors, ModelConfig, prepare, prepare_for};
use std::hint::black_box;

#[path = "../tests/fixture.rs"]
mod fixture;

fn configs() -> Vec<ModelConfig> {
    let names = std::env::var("OPDE_BENCH_CONFIGS").unwrap_or_else(|_| "cpu,paper".into());
    names
        .split(',')
        .map(|n| {
            let mut cfg = ModelConfig::by_name(n.trim()).expect("cpu or paper");
            if let Some(w) = std::env::var("OPDE_BENCH_KEY_WIDTH")
                .ok()
                .and_then(|w| w.parse().ok())
            {
                cfg.key_width = w;
                cfg.name = format!("{}_key{w}", cfg.name);
            }
            cfg
        })
        .collect()
}

fn inference(c: &mut Criterion) {
    let mesh = fixture::stepped_shaft();
    let spec = fixture::spec_of(&mesh);
    let init = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 480.0),
        UnitQuaternion::from_euler_angles(1.0, 0.4, -0.7),
    );
    let cloud = fixture::seen_by(&mesh, &init, 30_000, 1);
    opde_model::keep_freed_memory();
    let device = Device::flex();
    for cfg in configs() {
        let name = &cfg.name;
        c.bench_function(&format!("prepare_input_{name}"), |b| {
            b.iter(|| {
                black_box(prepare(&cloud, &spec, &init, &cfg, Axes::Initial, 1).expect("prepares"))
            })
        });
        // Freshly initialised weights: the cost does not depend on their values.
        let x = prepare(&cloud, &spec, &init, &cfg, Axes::Initial, 1).expect("prepares");
        let net = cfg.init(32, &device).expect("valid");
        let t = InputTensors::new(&x, &device);
        let mut g = c.benchmark_group("network");
        g.sample_size(10);
        g.bench_function(format!("forward_720_candidates_{name}"), |b| {
            b.iter(|| black_box(net.forward(&t).into_data()))
        });
        // The same weights through the plain-Rust forward pass (what `Predictor` runs on the
        // CPU): burn's pass above is the before, this the after, in one run.
        let cpu_net = opde_model::CpuNet::of(&net).expect("weights");
        g.bench_function(format!("cpu_forward_720_candidates_{name}"), |b| {
            b.iter(|| black_box(cpu_net.forward(&x).expect("fits")))
        });
        // The scoring part alone: the same pass on 1,000 vs 0 extra candidates isolates it,
        // so time 1,000 candidates (the grid's bins repeated) against the encoder-only cost.
        let grid = CandidateGrid::default();
        let all: Vec<Bin> = grid.bins().collect();
        let bins: Vec<Bin> = all.iter().copied().cycle().take(1000).collect();
        let x1000 =
            prepare_for(&cloud, &spec, &init, &cfg, Axes::Initial, &bins, 1).expect("prepares");
        let t1000 = InputTensors::new(&x1000, &device);
        g.bench_function(format!("forward_1000_candidates_{name}"), |b| {
            b.iter(|| black_box(net.forward(&t1000).into_data()))
        });
        let x1 = prepare_for(&cloud, &spec, &init, &cfg, Axes::Initial, &bins[..1], 1)
            .expect("prepares");
        let t1 = InputTensors::new(&x1, &device);
        g.bench_function(format!("forward_1_candidate_{name}"), |b| {
            b.iter(|| black_box(net.forward(&t1).into_data()))
        });
        g.finish();
        // One timed pass by stage, printed for docs/performance.md (medians come from criterion).
        let mut rows = Vec::new();
        for _ in 0..9 {
            let (_, times) = net.forward_timed(&t);
            rows.push((x.times, times));
        }
        rows.sort_by_key(|(_, n)| n.encoder + n.aggregator + n.head);
        let (input, net_times) = rows[rows.len() / 2];
        println!("stages_{name} (median of 9 by total): {input:?} {net_times:?}");
        let mut rows: Vec<_> = (0..9)
            .map(|_| cpu_net.forward(&x).expect("fits").1)
            .collect();
        rows.sort_by_key(|n| n.encoder + n.aggregator + n.head);
        println!("cpu_stages_{name} (median of 9 by total): {:?}", rows[4]);
    }
}

fn refinement(c: &mut Criterion) {
    let mut g = c.benchmark_group("refinement");
    g.sample_size(20);
    for part in ["object-2", "object-1"] {
        let object = fixture::builtin(part);
        let frame = object.spec.frame();
        let refiner = opde_model::AxisRefiner::from_mesh(&object.mesh, &frame).expect("a body");
        let (scene, cloud) = fixture::zivid_bin(&object, 5);
        let inst = scene
            .instances
            .iter()
            .find(|i| i.visib_fract() >= 0.9)
            .expect("a part in full view");
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
        let init = opde_geom::random_initial_pose(
            &inst.cam_from_obj,
            &frame,
            &opde_geom::PoseNoise::default(),
            &mut rng,
        );
        let mut cfg = ModelConfig::cpu();
        let crop_mm = cfg.crop_factor * object.spec.radius_mm;
        let inside = opde_geom::crop_sphere_indices(&cloud, &frame.centre_in(&init), crop_mm);
        g.bench_function(format!("both_halves_{part}"), |b| {
            b.iter(|| {
                black_box(
                    refiner
                        .halves(&cloud, &inside, &init, &frame)
                        .expect("fits"),
                )
            })
        });
        // The crop scans the whole cloud (the before of the scene index) ...
        g.bench_function(format!("prepare_input_cpu_{part}"), |b| {
            b.iter(|| {
                black_box(
                    prepare(&cloud, &object.spec, &init, &cfg, Axes::Initial, 1).expect("prepares"),
                )
            })
        });
        // ... or the scene's index, built once per image (its cost, then a crop through it).
        g.bench_function(format!("scene_index_{part}"), |b| {
            b.iter_batched(
                || cloud.clone(),
                |c| black_box(SceneCloud::new(c)),
                criterion::BatchSize::LargeInput,
            )
        });
        let scene = SceneCloud::new(cloud.clone());
        g.bench_function(format!("prepare_input_cpu_scene_{part}"), |b| {
            b.iter(|| {
                black_box(
                    prepare(&scene, &object.spec, &init, &cfg, Axes::Initial, 1).expect("prepares"),
                )
            })
        });
        cfg.refine_axis = true;
        g.bench_function(format!("prepare_input_cpu_refined_{part}"), |b| {
            b.iter(|| {
                black_box(
                    prepare(&scene, &object.spec, &init, &cfg, Axes::Refine(&refiner), 1)
                        .expect("prepares"),
                )
            })
        });
        // The geometric evidence of all 720 candidates about the refined halves.
        let x = prepare(&scene, &object.spec, &init, &cfg, Axes::Refine(&refiner), 1)
            .expect("prepares");
        let grid = CandidateGrid::new(cfg.grid_step_deg).expect("grid");
        let evidence = opde_model::GeometricEvidence::new(
            &object.mesh,
            &object.spec,
            Some(&refiner.profile()),
            &grid,
            &opde_model::EvidenceTerm::new(true, 1.0),
        )
        .expect("evidence");
        g.bench_function(format!("evidence_720_candidates_{part}"), |b| {
            b.iter(|| black_box(evidence.log_likelihoods(&x)))
        });
        // The default pipeline end to end, as `opde predict` runs a shipped model: crop,
        // refinement, the cpu network over the 720 candidates, the evidence, the distribution.
        let device = Device::flex();
        let meta = opde_model::ModelMeta {
            format: opde_model::checkpoint::MODEL_FORMAT.into(),
            config: cfg.clone(),
            object: object.spec.clone(),
            obj_id: Some(1),
            calibration: None,
            certification: None,
            revolution_body: Some(refiner.profile()),
            evidence: None,
        };
        let net = cfg
            .init(object.spec.keypoints_obj.len(), &device)
            .expect("valid");
        let mut predictor =
            opde_model::Predictor::new(Some(net), meta, &device).expect("a predictor");
        predictor.set_evidence(Some((opde_model::EvidenceTerm::new(true, 0.1), evidence)));
        g.bench_function(format!("pipeline_cpu_{part}"), |b| {
            b.iter(|| black_box(predictor.predict(&scene, &init, 1).expect("predicts")))
        });
    }
    g.finish();
}

criterion_group!(benches, inference, refinement);
criterion_main!(benches);
