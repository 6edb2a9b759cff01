//! The training loop's state: the network on an autodiff device, Adam, the step counter, and
//! one step = `batch` samples, each an instance of the pool seen from a random initial pose.
//!
//! Every random draw of step `s` comes from a generator seeded by `(seed, s)`, so a run resumed
//! from a checkpoint at step `s` continues exactly as an uninterrupted run would.

use burn::module::{ModuleMapper, Param, ParamId};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::TensorData;
use opde_data::ObjectSpec;
use opde_geom::nalgebra::Point3;
use opde_geom::{CandidateGrid, PointCloud, PoseNoise, random_initial_pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::input::{Axes, prepare_for};
use crate::network::{CpuGrads, CpuNet, DropoutMasks, InputTensors, LossTerms, PoseNet};
use crate::train::candidates::{DEFAULT_NEAR, training_bins};
use crate::train::loss::info_nce_weighted;
use crate::train::pool::PooledView;
use crate::{ModelConfig, ModelError};

/// How to train (saved in the run folder beside the model config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Peak learning rate of Adam (paper: 1e-4).
    pub lr: f64,
    /// Linear warm-up steps to the peak, then cosine decay to `lr_floor · lr` at `decay_steps`.
    pub warmup_steps: u64,
    pub decay_steps: u64,
    pub lr_floor: f64,
    /// Samples per step (paper: 1).
    pub batch: usize,
    /// Candidates scored per training sample, the true one included (the whole grid: 720).
    pub candidates: usize,
    /// Per-axis scale jitter of the crop, uniform in `1 ± scale_jitter`.
    pub scale_jitter: f32,
    pub pose_noise: PoseNoise,
    pub seed: u64,
    /// Weight of the dense auxiliary loss (0: the paper's InfoNCE alone): every crop point on
    /// the part regresses its axial coordinate and the cos/sin of its azimuth in the symmetry
    /// frame, known exactly from the ground truth.
    #[serde(default)]
    pub aux_weight: f32,
    /// Shift each sub-sampled random negative's logit by `ln(rest / drawn)` (the logQ
    /// correction, `crate::train::candidates`), so the sampled loss estimates the whole grid's
    /// and the model is not under-confident over the whole grid. Runs saved before it existed
    /// read `false` and resume as they were.
    #[serde(default)]
    pub correct_sampling: bool,
    /// Revolution offsets (bins, both signs) of the near negatives every sample scores.
    #[serde(default = "default_near")]
    pub near_negatives: Vec<u32>,
}

fn default_near() -> Vec<u32> {
    DEFAULT_NEAR.to_vec()
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            lr: 1e-4,
            warmup_steps: 0,
            decay_steps: 0,
            lr_floor: 1.0,
            batch: 1,
            candidates: 720,
            scale_jitter: 0.05,
            pose_noise: PoseNoise::default(),
            seed: 1,
            aux_weight: 0.0,
            correct_sampling: true,
            near_negatives: default_near(),
        }
    }
}

impl TrainConfig {
    /// The learning rate at `step`.
    pub fn lr_at(&self, step: u64) -> f64 {
        if step < self.warmup_steps {
            return self.lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        if self.decay_steps <= self.warmup_steps {
            return self.lr;
        }
        let t = ((step - self.warmup_steps) as f64 / (self.decay_steps - self.warmup_steps) as f64)
            .min(1.0);
        let cos = 0.5 * (1.0 + (std::f64::consts::PI * t).cos());
        self.lr * (self.lr_floor + (1.0 - self.lr_floor) * cos)
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |m: String| Err(ModelError::Training(m));
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!(
                "the learning rate must be positive, got {}",
                self.lr
            ));
        }
        if self.batch == 0 || self.candidates < 2 {
            return bad("batch must be ≥ 1 and candidates ≥ 2".into());
        }
        if self.batch > MAX_BATCH || self.candidates > MAX_CANDIDATES {
            return bad(format!(
                "batch ({}) must be at most {MAX_BATCH} and candidates ({}) at most {MAX_CANDIDATES}",
                self.batch, self.candidates
            ));
        }
        if self.near_negatives.contains(&0) {
            return bad("near negatives are revolution offsets ≥ 1 bin (0 is the truth)".into());
        }
        if !(0.0..1.0).contains(&self.scale_jitter) || !(0.0..=1.0).contains(&self.lr_floor) {
            return bad("scale_jitter must be in [0, 1) and lr_floor in [0, 1]".into());
        }
        Ok(())
    }
}

/// One training sample, ready for the network.
pub struct Sample {
    pub input: crate::PreparedInput,
    /// # Shapes: `[N, 3]` dense targets (axial coordinate / radius, cos φ, sin φ) and `[N, 3]`
    /// weights (0 off the part; the azimuth terms fade out near the axis).
    pub aux_targets: Vec<f32>,
    pub aux_weights: Vec<f32>,
    /// Per candidate, the log of how many grid bins it stands for (all 0 without the
    /// correction).
    pub log_weights: Vec<f32>,
}

/// Dense targets of the crop points (norm frame) of an input whose ground truth is `gt`;
/// `unjitter` maps a crop point (camera frame) back to where the sensor saw it.
fn aux_targets(
    input: &crate::PreparedInput,
    spec: &ObjectSpec,
    gt: &opde_geom::Pose,
    unjitter: impl Fn(Point3<f32>) -> Point3<f32>,
) -> (Vec<f32>, Vec<f32>) {
    let sym_from_cam = (gt * spec.frame().obj_from_sym()).inverse();
    let r = spec.radius_mm;
    let [z_lo, z_hi] = spec.axis_extent_mm;
    let mut targets = Vec::with_capacity(3 * input.points_norm.len());
    let mut weights = Vec::with_capacity(3 * input.points_norm.len());
    for p in &input.points_norm {
        let q = sym_from_cam * unjitter(input.centre_cam + p.coords * input.radius_mm);
        let rho = q.x.hypot(q.y);
        let on_part = q.coords.norm() <= 1.02 * r
            && q.z >= z_lo - AUX_MARGIN_MM
            && q.z <= z_hi + AUX_MARGIN_MM
            && rho <= spec.axis_radius_mm + AUX_MARGIN_MM;
        let phi = q.y.atan2(q.x);
        targets.extend([q.z / r, phi.cos(), phi.sin()]);
        let w = if on_part { 1.0 } else { 0.0 };
        let w_phi = w * (rho / (0.3 * spec.axis_radius_mm)).min(1.0);
        weights.extend([w, w_phi, w_phi]);
    }
    (targets, weights)
}

/// Points this close outside the part's extent still count as on it (sensor noise).
const AUX_MARGIN_MM: f32 = 0.5;

/// Draws sample `b` of step `step`: a pooled view, a random initial pose with the paper's noise,
/// the true bin first among the candidates, and the scale jitter.
pub fn draw_sample(
    pool: &[PooledView],
    spec: &ObjectSpec,
    model: &ModelConfig,
    train: &TrainConfig,
    rng: &mut impl Rng,
) -> Result<Sample, ModelError> {
    let grid = CandidateGrid::new(model.grid_step_deg)?;
    let frame = spec.frame();
    for _ in 0..16 {
        let view = &pool[rng.random_range(0..pool.len())];
        let gt = view.cam_from_obj_gt;
        let (init, axes) = if model.refine_axis {
            if view.axes.is_empty() {
                continue;
            }
            // A refined draw of this view, turned by a random flip and revolution.
            let drawn = view.axes[rng.random_range(0..view.axes.len())];
            let flip = rng.random::<bool>();
            let (init, halves) =
                drawn.turned(&frame.obj_from_sym(), flip, rng.random::<f32>() * 360.0);
            (init, Axes::Given(halves))
        } else {
            let init = random_initial_pose(&gt, &frame, &train.pose_noise, rng);
            (init, Axes::Initial)
        };
        let truth = match axes {
            Axes::Given(halves) => halves.ground_truth_bin(&grid, &gt, &frame),
            _ => grid.ground_truth_bin(&init, &gt, &frame),
        };
        let candidates = training_bins(&grid, truth, train.candidates, &train.near_negatives, rng);
        let centre = frame.centre_in(&gt);
        // Per-axis scale jitter would tilt the part off its refined axis: a model that refines
        // gets one scale for all three axes, about the centre on the axis (the axis stays).
        let s: [f32; 3] = if model.refine_axis {
            [1.0 + train.scale_jitter * (2.0 * rng.random::<f32>() - 1.0); 3]
        } else {
            std::array::from_fn(|_| 1.0 + train.scale_jitter * (2.0 * rng.random::<f32>() - 1.0))
        };
        let points = view
            .points
            .iter()
            .map(|p| {
                let d = p - centre;
                Point3::new(
                    centre.x + s[0] * d.x,
                    centre.y + s[1] * d.y,
                    centre.z + s[2] * d.z,
                )
            })
            .collect();
        let cloud = PointCloud::with_normals(points, view.normals.clone())?;
        match prepare_for(
            &cloud,
            spec,
            &init,
            model,
            axes,
            &candidates.bins,
            rng.random(),
        ) {
            Ok(input) => {
                let unjitter = |p: Point3<f32>| {
                    let d = p - centre;
                    Point3::new(
                        centre.x + d.x / s[0],
                        centre.y + d.y / s[1],
                        centre.z + d.z / s[2],
                    )
                };
                let (aux_targets, aux_weights) = aux_targets(&input, spec, &gt, unjitter);
                let log_weights = if train.correct_sampling {
                    candidates.log_weights
                } else {
                    vec![0.0; candidates.bins.len()]
                };
                return Ok(Sample {
                    input,
                    aux_targets,
                    aux_weights,
                    log_weights,
                });
            }
            // The noise moved the crop off a sparse view: draw another.
            Err(e) if e.is_no_decision() => continue,
            Err(e) => return Err(e),
        }
    }
    Err(ModelError::Training(
        "16 draws in a row found too few points in the crop: the training views are too sparse"
            .into(),
    ))
}

/// The generator of step `step` of a run seeded `seed`.
pub fn step_rng(seed: u64, step: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(step);
    rng
}

/// The network, its optimiser and how far they are.
pub struct Trainer {
    pub net: PoseNet,
    pub optim: ModuleOptimizer,
    pub step: u64,
    pub model: ModelConfig,
    pub train: TrainConfig,
    pub device: Device,
    /// On the CPU, steps run [`CpuNet`]'s hand-written backward pass (burn's autodiff
    /// elsewhere; both feed burn's Adam the same gradients).
    cpu: bool,
}

/// What one step took.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Learned {
    /// The batch's mean loss.
    pub loss: f32,
    /// Forward and backward passes (the gradients).
    pub gradients: std::time::Duration,
    /// The optimiser's update.
    pub update: std::time::Duration,
}

/// Largest batch of one step (memory grows with it; the shipped runs use 1).
pub const MAX_BATCH: usize = 256;
/// Most candidates scored per sample (the finest grid, 0.1°, has 7,200).
pub const MAX_CANDIDATES: usize = 7_200;

/// Renumbers a module's parameters 1, 2, … in visit order.
struct StableIds(u64);

impl ModuleMapper for StableIds {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        self.0 += 1;
        let (_, value, mapper) = param.consume();
        Param::from_mapped_value(ParamId::from(self.0), value, mapper)
    }
}

impl Trainer {
    /// A fresh run: weights initialised from the run's seed.
    pub fn new(
        model: ModelConfig,
        train: TrainConfig,
        keypoints: usize,
        device: &Device,
    ) -> Result<Self, ModelError> {
        train.validate()?;
        let cpu = *device == Device::flex();
        let device = device.clone().autodiff();
        // burn draws parameter ids at random; a run's ids are its own, numbered in module order,
        // so the same seed and data give byte-identical checkpoints (ids key the Adam state).
        let net = model
            .init_seeded(keypoints, &device, train.seed)?
            .map(&mut StableIds(0));
        Ok(Self {
            net,
            optim: AdamConfig::new().init(),
            step: 0,
            model,
            train,
            device,
            cpu,
        })
    }

    /// Starts from the weights of a model folder instead of the seed's (a warm start, with a fresh
    /// optimiser and this run's schedule). The folder must hold this run's network (its model
    /// config, whether it refines the axis aside) and the same part (mesh); its symmetry frame
    /// may differ, e.g. a model made before its part's spec took the exact axis: the fine-tune
    /// learns the new frame, which moves the body by a fraction of the initial-pose noise.
    pub fn warm_start(
        &mut self,
        dir: &std::path::Path,
        spec: &ObjectSpec,
    ) -> Result<(), ModelError> {
        let (Some(net), meta) = crate::load_model(dir, &self.device)? else {
            return Err(ModelError::Training(format!(
                "{}: the model has no network to start from (it scores by the geometry alone); train from scratch (drop --init-from)",
                dir.display()
            )));
        };
        let network = |c: &ModelConfig| ModelConfig {
            refine_axis: false,
            ..c.clone()
        };
        if network(&meta.config) != network(&self.model) {
            return Err(ModelError::Training(format!(
                "{} was made with another model config than this run's ({:?} vs {:?}; compare its model.json with the run's flags)",
                dir.display(),
                meta.config.name,
                self.model.name
            )));
        }
        if meta.object.mesh.sha256 != spec.mesh.sha256 {
            return Err(ModelError::WrongObject {
                model: meta.object.name.clone(),
                given: spec.name.clone(),
                what: "meshes",
            });
        }
        self.net = net;
        Ok(())
    }

    /// One optimisation step on `batch` fresh samples; returns the mean loss.
    pub fn step(&mut self, pool: &[PooledView], spec: &ObjectSpec) -> Result<f32, ModelError> {
        if pool.is_empty() {
            return Err(ModelError::Training("the training pool is empty".into()));
        }
        let mut rng = step_rng(self.train.seed, self.step);
        let mut samples = Vec::with_capacity(self.train.batch);
        let mut masks = Vec::with_capacity(self.train.batch);
        for _ in 0..self.train.batch {
            let sample = draw_sample(pool, spec, &self.model, &self.train, &mut rng)?;
            masks.push(self.masks(sample.input.candidates, &mut rng));
            samples.push(sample);
        }
        Ok(self.learn(&samples, &masks)?.loss)
    }

    /// Steps by burn's autodiff even on the CPU (to compare the two: benchmarks, tests).
    pub fn with_autodiff(mut self) -> Self {
        self.cpu = false;
        self
    }

    /// Dropout masks for a sample of `candidates` candidates.
    pub fn masks(&self, candidates: usize, rng: &mut impl Rng) -> DropoutMasks {
        DropoutMasks::sample(rng, candidates, &self.net, &self.model)
    }

    /// One optimisation step on these samples and masks (their mean loss): on the CPU by the
    /// hand-written backward pass, elsewhere by burn's autodiff. A non-finite loss is an error
    /// and leaves the weights as they were.
    pub fn learn(
        &mut self,
        samples: &[Sample],
        masks: &[DropoutMasks],
    ) -> Result<Learned, ModelError> {
        if samples.is_empty() || samples.len() != masks.len() {
            return Err(ModelError::InputMismatch(format!(
                "a step needs at least one sample and one set of masks per sample ({} samples, {} masks)",
                samples.len(),
                masks.len()
            )));
        }
        let batch = samples.iter().zip(masks);
        let start = std::time::Instant::now();
        let scale = 1.0 / samples.len() as f32;
        let (loss, grads) = if self.cpu {
            let (total, grads) = self.cpu_batch_gradients(batch, scale)?;
            (finite(total * scale)?, grads)
        } else {
            let mut total: Option<Tensor<1>> = None;
            for (s, m) in batch {
                let loss = self.loss(s, m);
                total = Some(match total {
                    Some(t) => t + loss,
                    None => loss,
                });
            }
            let loss = total.expect("batch ≥ 1").mul_scalar(scale);
            let value = scalar(&loss)?;
            (
                value,
                GradientsParams::from_grads(loss.backward(), &self.net),
            )
        };
        let gradients = start.elapsed();
        self.update(grads);
        Ok(Learned {
            loss,
            gradients,
            update: start.elapsed() - gradients,
        })
    }

    fn terms<'a>(&self, s: &'a Sample) -> LossTerms<'a> {
        LossTerms {
            log_weights: &s.log_weights,
            aux: (self.train.aux_weight != 0.0).then_some((
                s.aux_targets.as_slice(),
                s.aux_weights.as_slice(),
                self.train.aux_weight,
            )),
        }
    }

    /// The loss of one sample on burn's autodiff (drawing its dropout masks from `rng`):
    /// InfoNCE with the true candidate first (each logit shifted by its log-weight), plus
    /// `aux_weight` × the dense loss.
    pub fn sample_loss(&self, sample: &Sample, rng: &mut impl Rng) -> Tensor<1> {
        let masks = self.masks(sample.input.candidates, rng);
        self.loss(sample, &masks)
    }

    /// [`Self::sample_loss`] with given masks.
    pub fn loss(&self, sample: &Sample, masks: &DropoutMasks) -> Tensor<1> {
        let t = InputTensors::new(&sample.input, &self.device);
        let (logits, aux) = self
            .net
            .forward_train(&t, masks, self.train.aux_weight != 0.0);
        let loss = info_nce_weighted(logits, &sample.log_weights);
        let Some(aux) = aux else {
            return loss;
        };
        let n = sample.input.points_norm.len();
        let target = Tensor::<2>::from_data(
            TensorData::new(sample.aux_targets.clone(), [n, 3]),
            &self.device,
        );
        let weight = Tensor::<2>::from_data(
            TensorData::new(sample.aux_weights.clone(), [n, 3]),
            &self.device,
        );
        let on_part: f32 = sample.aux_weights.iter().step_by(3).sum::<f32>().max(1.0);
        let dense = ((aux - target).powi_scalar(2) * weight).sum() / on_part;
        loss + dense.mul_scalar(self.train.aux_weight)
    }

    /// The gradients of one sample's loss by the hand-written CPU backward pass, as burn's
    /// `GradientsParams` (what [`Self::learn`] feeds Adam; for comparing with
    /// `GradientsParams::from_grads(self.loss(..).backward(), &self.net)`).
    pub fn cpu_gradients(
        &self,
        sample: &Sample,
        masks: &DropoutMasks,
    ) -> Result<(f32, GradientsParams), ModelError> {
        self.cpu_batch_gradients(std::iter::once((sample, masks)), 1.0)
    }

    /// The samples' summed losses and, each scaled by `scale`, their summed gradients by the
    /// hand-written CPU backward pass.
    fn cpu_batch_gradients<'a>(
        &self,
        batch: impl Iterator<Item = (&'a Sample, &'a DropoutMasks)>,
        scale: f32,
    ) -> Result<(f32, GradientsParams), ModelError> {
        let net = CpuNet::of(&self.net)?;
        let mut grads = CpuGrads::zeros(&net);
        let mut total = 0.0f32;
        for (s, m) in batch {
            total += net.learn(&s.input, m, &self.terms(s), scale, &mut grads)?;
        }
        Ok((total, grads.into_params(&self.net, &Device::flex())))
    }

    /// Back-propagates `loss` (burn's autodiff) and takes one Adam step.
    pub fn apply(&mut self, loss: Tensor<1>) {
        self.update(GradientsParams::from_grads(loss.backward(), &self.net));
    }

    /// One Adam step with these gradients.
    fn update(&mut self, grads: GradientsParams) {
        let lr = self.train.lr_at(self.step);
        let net = self.net.clone();
        self.net = self.optim.step(lr, net, grads);
        self.step += 1;
        if self.cpu {
            sweep_autodiff_graphs(&self.device);
        }
    }

    /// The weights for inference (no autodiff).
    pub fn inference_net(&self) -> PoseNet {
        self.net.valid()
    }
}

/// Frees the autodiff graphs of parameters that no longer exist. Adam hands back every
/// parameter as a new tensor that requires a gradient, and burn registers each one as the root
/// of a graph that it only sweeps after a backward pass; the hand-written CPU step never runs
/// one, so without this the graphs of every step's replaced parameters stayed (about 0.4 MB a
/// step in resident memory: a 60-minute run grew past 24 GB and was killed). A backward pass
/// through a one-element tensor triggers burn's sweep of the orphaned graphs (the live
/// parameters' graphs are kept: their tensors are still referenced).
fn sweep_autodiff_graphs(device: &Device) {
    let probe = Tensor::<1>::zeros([1], device).require_grad();
    drop(probe.sum().backward());
}

/// `loss`, or an error where training has diverged.
fn finite(loss: f32) -> Result<f32, ModelError> {
    if loss.is_finite() {
        Ok(loss)
    } else {
        Err(ModelError::Numerics(format!(
            "the loss is {loss}: lower the learning rate"
        )))
    }
}

/// The value of a one-element tensor.
pub fn scalar(t: &Tensor<1>) -> Result<f32, ModelError> {
    let v = t
        .clone()
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| ModelError::Numerics(format!("{e:?}")))?;
    let value = v
        .first()
        .copied()
        .ok_or_else(|| ModelError::Numerics("the loss tensor is empty".into()))?;
    finite(value)
}
