//! The simulated bin-picking cell's run as `opde cell` makes it: a request checked into a plan
//! (the part, its model, the task, the strategies, the cell's configuration, the bins' seeds).

use std::path::PathBuf;

use opde_cell::{CellConfig, Estimator, Gripper, Insertability};
use opde_synth::bin::BinConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::noise::NoiseConfig;
use opde_synth::object::SynthObject;

use crate::error::{ApiError, Result};
use crate::object::shipped_model;

/// What a caller asks of the cell (`opde cell`'s options).
#[derive(Debug, Clone, PartialEq)]
pub struct CellRequest {
    /// `builtin:NAME`, a mesh, or an object spec.
    pub part: String,
    /// Default: a built-in part's shipped model.
    pub model: Option<PathBuf>,
    /// `reflection` or `pose` (default: pose for object-2, else reflection).
    pub task: Option<String>,
    /// `both`, `distribution` or `baseline`.
    pub strategy: String,
    pub in_hand_check: Option<f32>,
    pub seeds: u64,
    pub first_seed: u64,
    pub parts: usize,
    pub insertions: usize,
    pub grasp_budget: Option<usize>,
    pub wrong_reflection: Option<f32>,
    pub revolution_right: Option<f32>,
    pub revolution_sigma: f32,
    pub insertable: Option<String>,
    pub min_visib: f32,
    /// Bins (from the first) whose steps are drawn as a strip.
    pub pictures: u64,
}

/// The validated settings of one `opde cell` run.
pub struct CellPlan {
    pub object: SynthObject,
    pub model: PathBuf,
    pub task: String,
    pub strategies: Vec<&'static str>,
    pub config: CellConfig,
    pub seeds: std::ops::Range<u64>,
    pub pictures: u64,
}

impl CellPlan {
    /// Checks the request and builds the cell's configuration.
    pub fn new(a: &CellRequest) -> Result<Self> {
        let object = SynthObject::load(&a.part, 1)?;
        let name = object.spec.name.clone();
        let builtin = a.part.starts_with(opde_synth::parts::BUILTIN_PREFIX);
        let model = match (&a.model, builtin) {
            (Some(m), _) => m.clone(),
            (None, true) => shipped_model(&name),
            (None, false) => {
                return Err(ApiError::settings(
                    "--model is needed for a part that is not built in",
                ));
            }
        };
        let task = a.task.clone().unwrap_or_else(|| {
            if name == "object-2" {
                "pose"
            } else {
                "reflection"
            }
            .into()
        });
        if task != "reflection" && task != "pose" {
            return Err(ApiError::Settings(format!(
                "--task must be reflection or pose, got {task:?}"
            )));
        }
        let strategies = match a.strategy.as_str() {
            "both" => vec!["distribution", "baseline"],
            "distribution" => vec!["distribution"],
            "baseline" => vec!["baseline"],
            s => {
                return Err(ApiError::Settings(format!(
                    "--strategy must be both, distribution or baseline, got {s:?}"
                )));
            }
        };
        if a.seeds == 0 || a.seeds > 10_000 {
            return Err(ApiError::Settings(format!(
                "--seeds must be within 1..=10000, got {}",
                a.seeds
            )));
        }
        let mut estimator = Estimator::coin_flip();
        if let Some(w) = a.wrong_reflection {
            estimator.wrong_reflection = w;
            estimator.revolution_right = 1.0 - w;
        }
        if let Some(r) = a.revolution_right {
            estimator.revolution_right = r;
        }
        estimator.revolution_sigma_deg = a.revolution_sigma;
        let [lo, hi] = object.spec.axis_extent_mm;
        let insertability = match &a.insertable {
            Some(s) => Insertability::parse(s)
                .map_err(|m| ApiError::Settings(format!("--insertable: {m}")))?,
            None => Insertability::for_shape(hi - lo, object.spec.axis_radius_mm),
        };
        let config = CellConfig {
            parts: a.parts,
            insertions: a.insertions,
            grasp_budget: a.grasp_budget.unwrap_or(4 * a.insertions),
            min_visib: a.min_visib,
            estimator,
            gripper: Gripper::default(),
            insertability,
            in_hand_check: a.in_hand_check,
            camera: CameraConfig::zivid(),
            noise: NoiseConfig::default(),
            bin: BinConfig::default(),
        };
        config
            .validate()
            .map_err(|e| ApiError::Settings(e.to_string()))?;
        Ok(Self {
            object,
            model,
            task,
            strategies,
            config,
            seeds: a.first_seed..a.first_seed.saturating_add(a.seeds),
            pictures: a.pictures,
        })
    }
}
