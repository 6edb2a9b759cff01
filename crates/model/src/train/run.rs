//! The run folder: `run.json` (configs, object, data, git revision), `last/` and `best/` model
//! folders (`last/` also holds the optimiser state and the step), `loss.csv`, `validation.csv`
//! and `validation.md`. And the fixed validation set, scored on the whole grid.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use opde_data::ObjectSpec;
use opde_data::bop::BopDataset;
use opde_eval::{Evaluation, Policy, PoseDistribution};
use opde_geom::{Bin, CandidateGrid};
use serde::{Deserialize, Serialize};

use crate::bop_views::{CaseDraw, split_views};
use burn::store::{BurnpackStore, ModuleSnapshot};

use crate::checkpoint::{MODEL_FORMAT, ModelMeta, save_model};
use crate::input::{Axes, prepare};
use crate::network::{InputTensors, PoseNet};
use crate::train::pool::PoolConfig;
use crate::train::trainer::{TrainConfig, Trainer};
use crate::{AxisRefiner, BodyProfile, ModelConfig, ModelError, PreparedInput};

pub const RUN_FILE: &str = "run.json";
pub const OPTIMIZER_FILE: &str = "optimizer.bpk";
pub const STATE_FILE: &str = "state.json";
pub const TIMING_FILE: &str = "timing.json";
/// The training weights with their parameter ids (burnpack), which key the optimiser state;
/// safetensors carries no ids, so `model.safetensors` alone cannot resume exactly.
pub const TRAIN_WEIGHTS_FILE: &str = "train-weights.bpk";

/// What `run.json` holds: everything needed to continue or reproduce the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    pub model: ModelConfig,
    pub train: TrainConfig,
    pub object: ObjectSpec,
    pub obj_id: u32,
    pub data: PathBuf,
    pub pool_variants: u32,
    pub pool_max_points: usize,
    pub min_visib: f32,
    pub validation_split: String,
    pub validation_cases: usize,
    pub git_revision: String,
    /// The model folder whose weights the run started from (`opde train --init-from`).
    #[serde(default)]
    pub init_from: Option<PathBuf>,
    /// Initial poses refined per training view, and the part's body (a model that refines the
    /// axis; runs before refinement existed have neither).
    #[serde(default)]
    pub pool_axis_draws: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub revolution_body: Option<BodyProfile>,
}

impl RunInfo {
    pub fn pool(&self) -> PoolConfig {
        PoolConfig {
            min_visib: self.min_visib,
            variants: self.pool_variants,
            max_points: self.pool_max_points,
            seed: self.train.seed,
            axis_draws: self.pool_axis_draws,
            pose_noise: self.train.pose_noise,
        }
    }

    /// The refiner of a run whose model refines the axis (its body from `run.json`).
    pub fn refiner(&self) -> Result<Option<AxisRefiner>, ModelError> {
        match (self.model.refine_axis, &self.revolution_body) {
            (false, _) => Ok(None),
            (true, Some(body)) => Ok(Some(AxisRefiner::from_profile(body)?)),
            (true, None) => Err(ModelError::Training(
                "the model refines the axis but run.json holds no revolution_body".into(),
            )),
        }
    }

    pub fn meta(&self) -> ModelMeta {
        ModelMeta {
            format: MODEL_FORMAT.into(),
            config: self.model.clone(),
            object: self.object.clone(),
            obj_id: Some(self.obj_id),
            calibration: None,
            certification: None,
            revolution_body: self.revolution_body.clone(),
            evidence: None,
        }
    }
}

/// Progress saved with `last/` (`state.json`: what the next step depends on, so two runs of the
/// same seed and data write identical files; the wall time goes to `timing.json` beside it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    pub step: u64,
    pub best_validation_loss: Option<f64>,
    /// Training wall time so far (seconds), over all sessions of the run: `timing.json`
    /// (runs before it kept it here, and are read as they were).
    #[serde(default, skip_serializing)]
    pub elapsed_s: f64,
}

/// `last/timing.json`: how long the run has trained, kept apart from the reproducible files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct Timing {
    elapsed_s: f64,
}

fn io_err(path: &Path, what: &str, e: impl std::fmt::Display) -> ModelError {
    ModelError::Checkpoint {
        path: path.display().to_string(),
        message: format!("cannot {what}: {e}"),
    }
}

pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), ModelError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| io_err(path, "encode", e))?;
    std::fs::write(path, text + "\n").map_err(|e| io_err(path, "write", e))
}

pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, ModelError> {
    let bytes = std::fs::read(path).map_err(|e| io_err(path, "read", e))?;
    serde_json::from_slice(&bytes).map_err(|e| io_err(path, "parse", e))
}

/// Saves the weights (with `model.json`), the optimiser and the state into `dir`, replacing a
/// previous checkpoint only once the new one is complete.
pub fn save_checkpoint(
    dir: &Path,
    trainer: &Trainer,
    info: &RunInfo,
    state: &RunState,
) -> Result<(), ModelError> {
    let tmp = dir.with_extension("tmp");
    let _ = std::fs::remove_dir_all(&tmp);
    save_model(&tmp, &trainer.inference_net(), &info.meta())?;
    let weights = tmp.join(TRAIN_WEIGHTS_FILE);
    let mut store = BurnpackStore::from_file(&weights).overwrite(true);
    trainer
        .net
        .save_into(&mut store)
        .map_err(|e| io_err(&weights, "write the training weights", e))?;
    let opt = tmp.join(OPTIMIZER_FILE);
    trainer
        .optim
        .save(&opt)
        .map_err(|e| io_err(&opt, "write the optimiser state", e))?;
    write_json(&tmp.join(STATE_FILE), state)?;
    write_json(
        &tmp.join(TIMING_FILE),
        &Timing {
            elapsed_s: state.elapsed_s,
        },
    )?;
    let _ = std::fs::remove_dir_all(dir);
    std::fs::rename(&tmp, dir).map_err(|e| io_err(dir, "move the checkpoint into place", e))
}

/// Rebuilds the trainer from a checkpoint folder written by [`save_checkpoint`].
/// The progress a checkpoint folder (`last/`) records, its wall time included.
pub fn read_state(dir: &Path) -> Result<RunState, ModelError> {
    let mut state: RunState = read_json(&dir.join(STATE_FILE))?;
    if dir.join(TIMING_FILE).exists() {
        let t: Timing = read_json(&dir.join(TIMING_FILE))?;
        state.elapsed_s = t.elapsed_s;
    }
    Ok(state)
}

pub fn load_checkpoint(
    dir: &Path,
    info: &RunInfo,
    device: &Device,
) -> Result<(Trainer, RunState), ModelError> {
    let state = read_state(dir)?;
    let mut trainer = Trainer::new(
        info.model.clone(),
        info.train.clone(),
        info.object.keypoints_obj.len(),
        device,
    )?;
    let weights = dir.join(TRAIN_WEIGHTS_FILE);
    let result = trainer
        .net
        .load_from(&mut BurnpackStore::from_file(&weights))
        .map_err(|e| io_err(&weights, "read the training weights", e))?;
    if !result.is_success() || !result.missing.is_empty() {
        return Err(io_err(
            &weights,
            "use the training weights",
            "they do not fit the run's model config",
        ));
    }
    let opt = dir.join(OPTIMIZER_FILE);
    trainer.optim = trainer
        .optim
        .clone()
        .load(&opt)
        .map_err(|e| io_err(&opt, "read the optimiser state", e))?;
    trainer.step = state.step;
    Ok((trainer, state))
}

/// Fixed validation cases: the first `cases` instances of a split (visibility ≥ `min_visib`),
/// each from one seeded random initial pose, prepared once for the whole grid.
pub struct ValidationSet {
    pub cases: Vec<(PreparedInput, Bin)>,
    /// The model's grid, which the cases' true bins index.
    pub grid: CandidateGrid,
}

impl ValidationSet {
    pub fn build(ds: &BopDataset, info: &RunInfo, seed: u64) -> Result<Self, ModelError> {
        let grid = CandidateGrid::new(info.model.grid_step_deg)?;
        let frame = info.object.frame();
        let mut cases = Vec::new();
        let images = split_views(ds, &info.validation_split, info.obj_id, info.min_visib)?;
        let draw = CaseDraw {
            seed,
            per_instance: 1,
            frame: &frame,
            noise: &info.train.pose_noise,
        };
        let refiner = info.refiner()?;
        let axes = refiner.as_ref().map_or(Axes::Initial, Axes::Refine);
        draw.for_each(&images, info.validation_cases, |cloud, case| {
            let init = &case.cam_from_obj_init;
            match prepare(cloud, &info.object, init, &info.model, axes, case.seed) {
                Ok(x) => {
                    let truth = case.truth(&x.halves, &grid, &frame);
                    cases.push((x, truth));
                }
                Err(e) if e.is_no_decision() => return Ok(false),
                Err(e) => return Err(e),
            }
            Ok(true)
        })?;
        Ok(Self { cases, grid })
    }

    /// The mean InfoNCE loss over the whole grid and the coverage/precision table.
    pub fn score(
        &self,
        net: &PoseNet,
        object: &str,
        tau: f32,
        device: &Device,
    ) -> Result<(f64, Evaluation), ModelError> {
        let grid = self.grid;
        let mut eval = Evaluation::new(
            object,
            vec![
                Policy::Reflection { tau },
                Policy::Pose {
                    tau,
                    window_deg: opde_eval::DEFAULT_WINDOW_DEG,
                },
            ],
        );
        for (x, truth) in &self.cases {
            let logits = net
                .forward(&InputTensors::new(x, device))
                .into_data()
                .try_to_vec::<f32>()
                .map_err(|e| ModelError::Numerics(format!("{e:?}")))?;
            let d = PoseDistribution::from_logits(grid, &logits)
                .map_err(|e| ModelError::Numerics(e.to_string()))?;
            eval.add(&d, *truth)
                .map_err(|e| ModelError::Numerics(e.to_string()))?;
        }
        Ok((-eval.mean_log_likelihood(), eval))
    }
}
