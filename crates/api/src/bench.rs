//! The network's speed, per repetition and stage, as `opde bench` reports it in the layout of
//! the PyTorch reference (`../shared/anchors/pytorch_same_net.py`; docs/performance.md). Random
//! weights (the cost does not depend on their values); the input is a prepared crop of a sampled
//! view of `builtin:object-2`.

use std::time::{Duration, Instant};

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

use crate::error::{ApiError, Result};

/// Inference (one forward pass) or one training step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BenchMode {
    Infer,
    Train,
}

/// opde's plain-Rust passes, or burn's (autodiff for training).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BenchImpl {
    Opde,
    Burn,
}

#[derive(Debug, Clone, PartialEq)]
pub struct BenchSettings {
    pub mode: BenchMode,
    pub backend: BenchImpl,
    /// `cpu` or `paper`.
    pub config: String,
    /// Candidates per training step.
    pub candidates: usize,
    pub warmup: usize,
    pub reps: usize,
}

/// One repetition: `(stage, time)` in pipeline order.
pub type Row = Vec<(&'static str, Duration)>;

/// Times `warmup + reps` repetitions and keeps the last `reps`.
pub fn bench(a: &BenchSettings) -> Result<Vec<Row>> {
    if a.reps == 0 {
        return Err(ApiError::settings("--reps must be at least 1"));
    }
    /// Points of the sampled view the crop is cut from.
    const VIEW_POINTS: usize = 30_000;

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
            repeat(a, || {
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
            repeat(a, || {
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
    Ok(rows)
}

/// `warmup + reps` runs of `f`, the last `reps` kept, with a progress line on stderr.
fn repeat(a: &BenchSettings, mut f: impl FnMut() -> Result<Row>) -> Result<Vec<Row>> {
    let mut rows = Vec::with_capacity(a.reps);
    for i in 0..a.warmup + a.reps {
        let row = f()?;
        if i >= a.warmup {
            rows.push(row);
        }
    }
    Ok(rows)
}
