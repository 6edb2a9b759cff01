//! Inference for one part: a loaded model scores every candidate of the grid for an initial
//! pose and returns the pose distribution with the per-stage times of the paper's Table IV.

use std::path::Path;
use std::time::Duration;

use burn::prelude::*;
use opde_eval::{PoseDistribution, Temperatures};
use opde_geom::nalgebra::Point3;
use opde_geom::refine::AxisHalves;
use opde_geom::{CandidateGrid, PointCloud, Pose, SymmetryFrame};

use crate::checkpoint::{ModelMeta, load_model};
use crate::input::{Axes, prepare};
use crate::network::{InputTensors, NetTimes, PoseNet};
use crate::{AxisRefiner, ModelError, PreparedInput};

/// Wall time of each inference stage once the scene is loaded.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    pub crop_normals: Duration,
    pub refine: Duration,
    pub encoder: Duration,
    pub nearest: Duration,
    pub aggregator: Duration,
    pub head: Duration,
}

impl StageTimes {
    pub fn total(&self) -> Duration {
        self.crop_normals + self.refine + self.encoder + self.nearest + self.aggregator + self.head
    }

    /// `(name, time)` rows in pipeline order.
    pub fn rows(&self) -> [(&'static str, Duration); 6] {
        [
            ("crop + normals", self.crop_normals),
            ("axis refinement", self.refine),
            ("encoder", self.encoder),
            ("nearest neighbours", self.nearest),
            ("aggregator", self.aggregator),
            ("head", self.head),
        ]
    }
}

/// One initial pose's result.
#[derive(Debug, Clone)]
pub struct Prediction {
    pub distribution: PoseDistribution,
    /// Scene points within the crop (before resampling to N).
    pub points_in_crop: usize,
    /// The crop centre, camera frame (mm).
    pub centre_cam: Point3<f32>,
    /// The axes the candidates revolved about (refined, or the initial pose's own).
    pub halves: AxisHalves,
    pub times: StageTimes,
}

impl Prediction {
    /// The most likely pose, `cam_from_obj`: the most likely candidate about its half's axis.
    pub fn most_likely_pose(&self, frame: &SymmetryFrame) -> Pose {
        let grid = self.distribution.grid();
        self.halves.candidate(grid, self.distribution.most_likely()) * frame.sym_from_obj()
    }
}

/// A model ready to score: weights, metadata and the device they live on.
pub struct Predictor {
    net: PoseNet,
    meta: ModelMeta,
    grid: CandidateGrid,
    refiner: Option<AxisRefiner>,
    device: Device,
}

impl Predictor {
    /// Loads a model folder (`model.safetensors` + `model.json`).
    pub fn load(dir: &Path, device: &Device) -> Result<Self, ModelError> {
        let (net, meta) = load_model(dir, device)?;
        Self::new(net, meta, device)
    }

    pub fn new(net: PoseNet, meta: ModelMeta, device: &Device) -> Result<Self, ModelError> {
        let grid = CandidateGrid::new(meta.config.grid_step_deg)?;
        let refiner = match (&meta.config.refine_axis, &meta.revolution_body) {
            (false, _) => None,
            (true, Some(body)) => Some(AxisRefiner::from_profile(body)?),
            (true, None) => {
                return Err(ModelError::Config(
                    "the model refines the axis but its model.json holds no revolution_body: the folder is damaged or was edited by hand; re-save it with `opde train`".into(),
                ));
            }
        };
        Ok(Self {
            net,
            meta,
            grid,
            refiner,
            device: device.clone(),
        })
    }

    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    pub fn grid(&self) -> &CandidateGrid {
        &self.grid
    }

    /// The distribution over the grid for one initial pose. `seed` fixes the resampling of the
    /// crop, so the same inputs give the same output.
    pub fn predict(
        &self,
        cloud: &PointCloud,
        cam_from_obj_init: &Pose,
        seed: u64,
    ) -> Result<Prediction, ModelError> {
        self.score(&self.prepare(cloud, cam_from_obj_init, seed)?)
    }

    /// The network's input for one initial pose: the model's crop, keypoints and offsets.
    pub fn prepare(
        &self,
        cloud: &PointCloud,
        cam_from_obj_init: &Pose,
        seed: u64,
    ) -> Result<PreparedInput, ModelError> {
        prepare(
            cloud,
            &self.meta.object,
            cam_from_obj_init,
            &self.meta.config,
            self.refiner.as_ref().map_or(Axes::Initial, Axes::Refine),
            seed,
        )
    }

    /// The network's raw logits over the whole grid (before calibration) and its times.
    pub fn logits(&self, x: &PreparedInput) -> Result<(Vec<f32>, NetTimes), ModelError> {
        let tensors = InputTensors::new(x, &self.device);
        let (logits, net_times) = self.net.forward_timed(&tensors);
        let logits = logits
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| ModelError::Config(format!("logits are not f32: {e:?}")))?;
        Ok((logits, net_times))
    }

    /// Scores a prepared input (the whole grid), with the model's calibrated temperatures.
    pub fn score(&self, x: &PreparedInput) -> Result<Prediction, ModelError> {
        let (mut logits, net_times) = self.logits(x)?;
        let t = self.meta.temperatures();
        if t != Temperatures::default() {
            logits = t.apply(&logits, 2);
        }
        let distribution = PoseDistribution::from_logits(self.grid, &logits)
            .map_err(|e| ModelError::Numerics(e.to_string()))?;
        Ok(Prediction {
            distribution,
            points_in_crop: x.points_in_crop,
            centre_cam: x.centre_cam,
            halves: x.halves,
            times: StageTimes {
                crop_normals: x.times.crop_normals,
                refine: x.times.refine,
                encoder: net_times.encoder,
                nearest: x.times.nearest,
                aggregator: net_times.aggregator,
                head: net_times.head,
            },
        })
    }
}
