//! `opde bench`: the network's speed on this machine, per repetition and stage, in the layout
//! of the PyTorch reference (`../shared/anchors/pytorch_same_net.py`), so that the two can be
//! run interleaved in one sitting and compared (docs/performance.md). Random weights (the cost
//! does not depend on their values); the input is a prepared crop of a sampled view of
//! `builtin:object-2`.

use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use opde_geom::mesh::sample_surface;
use opde_geom::nalgebra::{Isometry3, Translation3, UnitQuaternion};
use opde_geom::{Bin, CandidateGrid, PointCloud};
use opde_model::train::Trainer;
use opde_model::train::candidates::training_bins;
use opde_model::train::trainer::{Sample, TrainConfig};
use opde_model::{Axes, CpuNet, InputTensors, ModelConfig, prepare, prepare_for};
use opde_synth::object::SynthObject;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use crate::args::{BenchArgs, BenchImpl, BenchMode};
use crate::out::outln;

/// Points of the sampled view the crop is cut from.
const VIEW_POINTS: usize = 30_000;

pub fn run(a: BenchArgs) -> Result<()> {
    if a.reps == 0 {
        bail!("--reps must be at least 1");
    }
    if a.threads == 0 {
        bail!("--threads must be at least 1");
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads)
        .build_global()
        .map_err(|e| anyhow::anyhow!("cannot set up {} threads: {e}", a.threads))?;
    let cfg = ModelConfig::by_name(&a.config)?;
    let object = SynthObject::load("builtin:object-2", 1)?;
    let cam_from_obj = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 480.0),
        UnitQuaternion::from_euler_angles(1.0, 0.4, -0.7),
    );
    let surface = sample_surface(&object.mesh, VIEW_POINTS, 1)?.points;
    let cloud = PointCloud::new(surface.iter().map(|p| cam_from_obj * p).collect());
    let keypoints = object.spec.keypoints_obj.len();
    let device = opde_model::device_by_name("cpu")?;
    let rows = match a.mode {
        BenchMode::Infer => {
            let x = prepare(&cloud, &object.spec, &cam_from_obj, &cfg, Axes::Initial, 1)?;
            let net = cfg.init(keypoints, &device)?;
            let cpu = CpuNet::of(&net)?;
            let tensors = InputTensors::new(&x, &device);
            repeat(&a, || {
                let start = Instant::now();
                let times = match a.backend {
                    BenchImpl::Opde => cpu.forward(&x)?.1,
                    BenchImpl::Burn => {
                        let (logits, times) = net.forward_timed(&tensors);
                        let _ = logits.into_data();
                        times
                    }
                };
                let total = start.elapsed();
                let input = prepare(&cloud, &object.spec, &cam_from_obj, &cfg, Axes::Initial, 1)?;
                Ok(vec![
                    ("encoder", times.encoder),
                    ("aggregator", times.aggregator),
                    ("head", times.head),
                    ("total", total),
                    ("input_crop_normals", input.times.crop_normals),
                    ("input_nearest", input.times.nearest),
                ])
            })?
        }
        BenchMode::Train => {
            let train = TrainConfig {
                candidates: a.candidates,
                ..TrainConfig::default()
            };
            let grid = CandidateGrid::new(cfg.grid_step_deg)?;
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let truth = Bin {
                reflection: 0,
                revolution: 0,
            };
            let bins = training_bins(
                &grid,
                truth,
                train.candidates,
                &train.near_negatives,
                &mut rng,
            );
            let input = prepare_for(
                &cloud,
                &object.spec,
                &cam_from_obj,
                &cfg,
                Axes::Initial,
                &bins.bins,
                1,
            )?;
            let sample = Sample {
                input,
                aux_targets: Vec::new(),
                aux_weights: Vec::new(),
                log_weights: bins.log_weights,
            };
            let mut trainer = Trainer::new(cfg.clone(), train, keypoints, &device)?;
            if a.backend == BenchImpl::Burn {
                trainer = trainer.with_autodiff();
            }
            let samples = [sample];
            repeat(&a, || {
                let masks = [trainer.masks(samples[0].input.candidates, &mut rng)];
                let start = Instant::now();
                let step = trainer.learn(&samples, &masks)?;
                let total = start.elapsed();
                Ok(vec![
                    ("gradients", step.gradients),
                    ("update", step.update),
                    ("total", total),
                ])
            })?
        }
    };
    report(&a, &rows);
    Ok(())
}

type Row = Vec<(&'static str, Duration)>;

/// `warmup + reps` runs of `f`, the last `reps` kept, with a progress line on stderr.
fn repeat(a: &BenchArgs, mut f: impl FnMut() -> Result<Row>) -> Result<Vec<Row>> {
    let mut rows = Vec::with_capacity(a.reps);
    for i in 0..a.warmup + a.reps {
        let row = f()?;
        if i >= a.warmup {
            rows.push(row);
        }
    }
    Ok(rows)
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn report(a: &BenchArgs, rows: &[Row]) {
    let backend = match a.backend {
        BenchImpl::Opde => "opde",
        BenchImpl::Burn => "burn",
    };
    let mode = match a.mode {
        BenchMode::Infer => "infer",
        BenchMode::Train => "train",
    };
    if a.json {
        let rows: Vec<serde_json::Value> = rows
            .iter()
            .map(|r| {
                serde_json::Value::Object(
                    r.iter()
                        .map(|(k, d)| (k.to_string(), json!(ms(*d))))
                        .collect(),
                )
            })
            .collect();
        outln!(
            "{}",
            json!({"impl": backend, "mode": mode, "config": a.config, "threads": a.threads, "rows": rows})
        );
        return;
    }
    outln!(
        "opde bench: {mode}, {} config, {backend}, {} thread(s), {} repetitions after {} warm-up (ms)",
        a.config,
        a.threads,
        a.reps,
        a.warmup
    );
    outln!("| stage | min | median | max |");
    outln!("|---|---|---|---|");
    for (i, (name, _)) in rows[0].iter().enumerate() {
        let mut v: Vec<f64> = rows.iter().map(|r| ms(r[i].1)).collect();
        v.sort_by(f64::total_cmp);
        outln!(
            "| {name} | {:.2} | {:.2} | {:.2} |",
            v[0],
            v[v.len() / 2],
            v[v.len() - 1]
        );
    }
}
