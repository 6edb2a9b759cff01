//! A loaded model folder and the batch call a cell makes: many initial poses against one
//! scene, each with its distribution, decision and the reason for any abstention.

use std::path::{Path, PathBuf};

use opde_data::bop::BopDataset;
use opde_data::{InitialPose, ObjectSpec};
use opde_eval::{Outcome, Policy, Rule, Window};
use opde_geom::{CandidateGrid, Pose};
use opde_model::evidence_store::NotStored;
use opde_model::{Device, ModelError, ModelMeta, Prediction, Predictor, TableSource, check_object};
use rayon::prelude::*;

use crate::error::{ApiError, Result};
use crate::scene::Scene;

/// Which rule decides, as a caller names it: a policy (`reflection`, `pose`, `N-fold`,
/// `N-fold-reflection`), the pose window, and an optional τ that overrides the certified one.
#[derive(Debug, Clone, PartialEq)]
pub struct RuleChoice {
    pub policy: String,
    pub window_deg: f32,
    pub tau: Option<f32>,
}

impl Default for RuleChoice {
    fn default() -> Self {
        Self {
            policy: "pose".into(),
            window_deg: opde_eval::DEFAULT_WINDOW_DEG,
            tau: None,
        }
    }
}

impl RuleChoice {
    /// Checks the rule's name, τ and window against `grid` before anything is read.
    pub fn check(&self, grid: &CandidateGrid) -> Result<()> {
        let policy = Policy::from_name(
            &self.policy,
            self.tau.unwrap_or(opde_eval::DEFAULT_TAU),
            self.window_deg,
        )?;
        policy.validate(grid.revolutions())?;
        Ok(())
    }
}

/// A model folder loaded to predict.
pub struct Model {
    dir: PathBuf,
    predictor: Predictor,
}

/// Why a model's evidence table is rebuilt at every load, when it is (a read-only folder).
#[derive(Debug, Clone, PartialEq)]
pub struct TableNote {
    pub dir: PathBuf,
    pub why: String,
}

impl std::fmt::Display for TableNote {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}/{} ({}) was rebuilt from part.ply and could not be stored there (read-only folder?): every load will rebuild it (about 2 s)",
            self.dir.display(),
            opde_model::evidence_store::TABLE_FILE,
            self.why
        )
    }
}

impl Model {
    /// Loads `dir` (`model.json`, `model.safetensors` unless the model scores by the geometry
    /// alone, the evidence files) onto `device`.
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        Ok(Self {
            dir: dir.to_path_buf(),
            predictor: Predictor::load(dir, device)?,
        })
    }

    /// Loads `dir` on the CPU.
    pub fn load_cpu(dir: &Path) -> Result<Self> {
        Self::load(dir, &opde_model::device_by_name("cpu")?)
    }

    /// Wraps a predictor built elsewhere (training, calibration).
    pub fn from_predictor(dir: &Path, predictor: Predictor) -> Self {
        Self {
            dir: dir.to_path_buf(),
            predictor,
        }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn meta(&self) -> &ModelMeta {
        self.predictor.meta()
    }

    pub fn grid(&self) -> &CandidateGrid {
        self.predictor.grid()
    }

    pub fn predictor(&self) -> &Predictor {
        &self.predictor
    }

    pub fn predictor_mut(&mut self) -> &mut Predictor {
        &mut self.predictor
    }

    pub fn into_predictor(self) -> Predictor {
        self.predictor
    }

    /// Set where the evidence table had to be rebuilt and could not be stored.
    pub fn table_note(&self) -> Option<TableNote> {
        let Some(TableSource::Rebuilt { why, saved: false }) =
            self.predictor.evidence().map(|e| e.source())
        else {
            return None;
        };
        let why = match why {
            NotStored::Missing => "missing".to_string(),
            NotStored::Stale => "built for another part or grid".to_string(),
            NotStored::Damaged(w) => format!("damaged: {w}"),
        };
        Some(TableNote {
            dir: self.dir.clone(),
            why,
        })
    }

    /// Refuses a part other than the model's (mesh, frame or radius differ).
    pub fn check_object(&self, spec: &ObjectSpec) -> Result<()> {
        check_object(self.meta(), spec)?;
        Ok(())
    }

    /// The rules `choice` names, its own first, then each of `also` not yet named, as the model
    /// decides them: its certified thresholds, or the choice's τ.
    pub fn rules(&self, choice: &RuleChoice, also: &[&str]) -> Result<Vec<Rule>> {
        let mut labels = vec![choice.policy.as_str()];
        labels.extend(also.iter().filter(|l| **l != choice.policy));
        let rules = self.meta().rules(&labels, choice.window_deg, choice.tau)?;
        for r in &rules {
            r.policy.validate(self.grid().revolutions())?;
        }
        Ok(rules)
    }

    /// The rule `choice` names, as the model decides it.
    pub fn rule(&self, choice: &RuleChoice) -> Result<Rule> {
        Ok(self.rules(choice, &[])?.remove(0))
    }

    /// Refuses poses whose obj_id is not the model's.
    pub fn check_poses(&self, poses: &[InitialPose]) -> Result<()> {
        if let Some(id) = self.meta().obj_id
            && let Some(other) = poses.iter().filter_map(|p| p.obj_id).find(|&o| o != id)
        {
            return Err(ApiError::WrongPart {
                given: other,
                model: id,
            });
        }
        Ok(())
    }

    /// A BOP scene of a dataset with opde's object specs (`models/opde_objects.json` two folders
    /// up, as `opde synth` writes it) must hold the model's part: the model's obj_id there, or
    /// the dataset's only object. A plain BOP dataset without the file is not checked.
    pub fn check_bop_scene(&self, scene_dir: &Path) -> Result<()> {
        let Some(root) = scene_dir.parent().and_then(Path::parent) else {
            return Ok(());
        };
        let ds = BopDataset::new(root);
        if !ds.objects_path().exists() {
            return Ok(());
        }
        let (obj_id, spec) = ds.object(self.meta().obj_id)?;
        self.check_object(&spec).map_err(|e| {
            ApiError::Settings(format!(
                "{}: object {obj_id} of this dataset is not the model's part: {e}",
                scene_dir.display()
            ))
        })
    }

    /// One initial pose against `scene` under `rule`. A pose the model cannot judge (too few
    /// points, the refinement refused it) gives a result without a distribution and its reason;
    /// an error only for what no pose can change (a broken rule).
    pub fn predict_one(
        &self,
        scene: &Scene,
        cam_from_obj_init: &Pose,
        rule: &Rule,
        seed: u64,
    ) -> Result<PoseResult> {
        let scored = match self
            .predictor
            .predict(scene.cloud(), cam_from_obj_init, seed)
        {
            Ok(prediction) => Ok(Scored::new(prediction, rule, &self.meta().object.frame())?),
            Err(e) => Err(NoDecision::from(e)),
        };
        Ok(PoseResult {
            cam_from_obj_init: *cam_from_obj_init,
            scored,
        })
    }

    /// Every initial pose against one scene (indexed once, in [`Scene`]) under `rule`, in
    /// parallel where cores allow; the results in the poses' order, each the same as
    /// [`Model::predict_one`] gives it with the same seed, whatever the thread count.
    pub fn predict(
        &self,
        scene: &Scene,
        poses: &[Pose],
        rule: &Rule,
        seed: u64,
    ) -> Result<Vec<PoseResult>> {
        poses
            .par_iter()
            .map(|p| self.predict_one(scene, p, rule, seed))
            .collect()
    }

    /// [`Model::predict`] that stops early, with [`ApiError::Cancelled`], once `cancel` is set
    /// (a service's client went away): poses not yet started are skipped.
    pub fn predict_cancellable(
        &self,
        scene: &Scene,
        poses: &[Pose],
        rule: &Rule,
        seed: u64,
        cancel: &std::sync::atomic::AtomicBool,
    ) -> Result<Vec<PoseResult>> {
        poses
            .par_iter()
            .map(|p| {
                if cancel.load(std::sync::atomic::Ordering::Relaxed) {
                    return Err(ApiError::Cancelled);
                }
                self.predict_one(scene, p, rule, seed)
            })
            .collect()
    }
}

/// Why a pose got no distribution.
#[derive(Debug, Clone, PartialEq)]
pub struct NoDecision {
    /// The sentence a person reads (the JSON's `no_decision`).
    pub reason: String,
    pub error: ModelError,
}

impl From<ModelError> for NoDecision {
    fn from(error: ModelError) -> Self {
        let reason = error
            .envelope_gate()
            .map_or_else(|| error.to_string(), ToString::to_string);
        Self { reason, error }
    }
}

/// One initial pose's result.
#[derive(Debug, Clone)]
pub struct PoseResult {
    pub cam_from_obj_init: Pose,
    pub scored: std::result::Result<Scored, NoDecision>,
}

impl PoseResult {
    /// The action under the result's rule: `Some(Act)` only for a certain decision; `None`
    /// when there is no distribution.
    pub fn action(&self) -> Option<opde_eval::Action> {
        self.scored.as_ref().ok().map(|s| s.outcome.action())
    }
}

/// A scored pose: the distribution and what the rule makes of it.
#[derive(Debug, Clone)]
pub struct Scored {
    pub prediction: Prediction,
    pub outcome: Outcome,
    /// The best window of the rule's width (the default 15° for rules without one).
    pub best_window: Window,
    pub best_window_deg: f32,
    /// The most likely candidate as a full pose, about its half's refined axis.
    pub cam_from_obj_most_likely: Pose,
}

impl Scored {
    fn new(prediction: Prediction, rule: &Rule, frame: &opde_geom::SymmetryFrame) -> Result<Self> {
        let d = &prediction.distribution;
        let outcome = rule.decide(d)?;
        let best_window_deg = rule
            .policy
            .window_deg_on(d.grid())
            .unwrap_or(opde_eval::DEFAULT_WINDOW_DEG);
        Ok(Self {
            best_window: d.best_window(best_window_deg),
            best_window_deg,
            cam_from_obj_most_likely: prediction.most_likely_pose(frame),
            outcome,
            prediction,
        })
    }

    pub fn distribution(&self) -> &opde_eval::PoseDistribution {
        &self.prediction.distribution
    }

    /// The two reflection halves' masses.
    pub fn reflection_mass(&self) -> [f32; 2] {
        let d = self.distribution();
        [d.reflection_mass(0), d.reflection_mass(1)]
    }

    /// The same distribution decided under another rule.
    pub fn decision(&self, rule: &Rule) -> Result<Outcome> {
        Ok(rule.decide(self.distribution())?)
    }
}
