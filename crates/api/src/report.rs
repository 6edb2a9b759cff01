//! The document `opde predict --json` writes (and the service answers): the model, its rule and
//! one entry per initial pose. Keys are what callers read; keep them.

use std::path::PathBuf;
use std::time::Duration;

use opde_eval::{Action, Outcome, Rule, Window};
use opde_geom::pose::pose_to_matrix;
use opde_model::{ModelMeta, StageTimes};
use serde::Serialize;

use crate::model::{Model, PoseResult};

/// What the model scores with: the network, the geometric evidence, or both; and whether the
/// candidates revolve about refined axes.
pub fn scoring_line(meta: &ModelMeta) -> String {
    let scores = meta
        .evidence
        .map_or_else(|| "network".to_string(), |t| t.describe());
    let axes = if meta.config.refine_axis {
        "each half's refined axis"
    } else {
        "the initial pose's axis"
    };
    let covers = meta
        .certification
        .as_ref()
        .map_or(String::new(), |c| format!("; {}", c.covers()));
    format!("scores: {scores}, candidates about {axes}{covers}")
}

#[derive(Serialize, Debug, Clone)]
pub struct PredictReport {
    pub model: PathBuf,
    pub object: String,
    pub calibration: String,
    pub scoring: String,
    pub rule: Rule,
    pub load_ms: Option<f64>,
    pub poses: Vec<PoseReport>,
}

#[derive(Serialize, Debug, Clone)]
pub struct PoseReport {
    pub pose: usize,
    pub cam_from_obj_init: [[f32; 4]; 4],
    #[serde(skip_serializing_if = "Option::is_none")]
    pub result: Option<PoseJson>,
    /// Why there is no distribution for this pose.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub no_decision: Option<String>,
}

#[derive(Serialize, Debug, Clone)]
pub struct PoseJson {
    pub points_in_crop: usize,
    pub reflection_mass: [f32; 2],
    pub best_window: Window,
    pub best_window_deg: f32,
    pub outcome: Outcome,
    pub action: Action,
    /// The most likely candidate as a full pose.
    pub cam_from_obj_most_likely: [[f32; 4]; 4],
    pub times_ms: Option<Timings>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plot: Option<PathBuf>,
    /// Index `r · 360 + a`: reflection r, revolution a degrees.
    pub probs: Vec<f32>,
}

/// Stage times in milliseconds.
#[derive(Serialize, Debug, Clone, Copy)]
pub struct Timings {
    pub crop_normals: f64,
    pub axis_refinement: f64,
    pub encoder: f64,
    pub nearest_neighbours: f64,
    pub aggregator: f64,
    pub head: f64,
    pub geometric_evidence: f64,
}

pub fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

impl From<StageTimes> for Timings {
    fn from(t: StageTimes) -> Self {
        Self {
            crop_normals: ms(t.crop_normals),
            axis_refinement: ms(t.refine),
            encoder: ms(t.encoder),
            nearest_neighbours: ms(t.nearest),
            aggregator: ms(t.aggregator),
            head: ms(t.head),
            geometric_evidence: ms(t.evidence),
        }
    }
}

impl PoseReport {
    /// Entry `pose` of the document; stage times when `timings`.
    pub fn new(pose: usize, r: &PoseResult, timings: bool) -> Self {
        let (result, no_decision) = match &r.scored {
            Ok(s) => (
                Some(PoseJson {
                    points_in_crop: s.prediction.points_in_crop,
                    reflection_mass: s.reflection_mass(),
                    best_window: s.best_window,
                    best_window_deg: s.best_window_deg,
                    outcome: s.outcome.clone(),
                    action: s.outcome.action(),
                    cam_from_obj_most_likely: pose_to_matrix(&s.cam_from_obj_most_likely),
                    times_ms: timings.then(|| s.prediction.times.into()),
                    plot: None,
                    probs: s.distribution().probs().to_vec(),
                }),
                None,
            ),
            Err(e) => (None, Some(e.reason.clone())),
        };
        Self {
            pose,
            cam_from_obj_init: pose_to_matrix(&r.cam_from_obj_init),
            result,
            no_decision,
        }
    }
}

impl PredictReport {
    /// The document for `results` of `model` under `rule`; `load` (reading and indexing the
    /// scene) and the stage times when `timings`.
    pub fn new(
        model: &Model,
        rule: Rule,
        results: &[PoseResult],
        load: Option<Duration>,
        timings: bool,
    ) -> Self {
        let meta = model.meta();
        Self {
            model: model.dir().to_path_buf(),
            object: meta.object.name.clone(),
            calibration: meta.calibration_note(),
            scoring: scoring_line(meta),
            rule,
            load_ms: load.filter(|_| timings).map(ms),
            poses: results
                .iter()
                .enumerate()
                .map(|(i, r)| PoseReport::new(i, r, timings))
                .collect(),
        }
    }
}
