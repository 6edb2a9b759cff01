//! The demo: a fresh simulated bin of a part (object-2 unless told) seen by the simulated Zivid,
//! initial poses as a
//! pose estimator errs (the truth with a random reflection and revolution plus the paper's
//! noise), the model's distribution and decision for every visible part, judged against the
//! truth.

use opde_data::bop::SceneCamera;
use opde_data::depth::DepthImage;
use opde_eval::{Evaluation, Outcome, PoseDistribution, Rule, Unscored};
use opde_geom::{PoseNoise, SceneCloud, random_initial_pose};
use opde_model::bop_views::case_seed;
use opde_synth::bin::BinConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::dataset::{DEPTH_SCALE, MAX_PARTS_PER_SCENE};
use opde_synth::noise::NoiseConfig;
use opde_synth::object::SynthObject;
use opde_synth::scene::{SceneRecipe, make_scene};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::{ApiError, Result};
use crate::evaluate::unscored_reason;
use crate::model::{Model, RuleChoice};

/// The demo's part unless told: the part of the README's first command.
pub const PART: &str = "builtin:object-2";

/// A demo's settings; the defaults are `opde demo`'s.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoSettings {
    /// The part dropped into the bin: `builtin:NAME`, a mesh, or an object spec (`.json`; an
    /// onboarded part's `DIR/object.json`). It must be the model's part.
    pub part: String,
    pub seed: u64,
    pub instances: usize,
    pub min_visib: f32,
    pub rule: RuleChoice,
}

impl Default for DemoSettings {
    fn default() -> Self {
        Self {
            part: PART.to_string(),
            seed: 2026,
            instances: 20,
            min_visib: 0.5,
            rule: RuleChoice::default(),
        }
    }
}

/// One part of the bin.
pub struct DemoPart {
    /// 1-based, as the scene image's instance ids.
    pub id: usize,
    pub visib: f32,
    /// `None`: not judged, for the reason in `not_judged`.
    pub judged: Option<Judged>,
    pub not_judged: Option<NotJudged>,
}

/// Why a part of the bin got no distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NotJudged {
    /// Less of it in view than the demo's `min_visib`: not an instance to judge.
    Hidden,
    /// In view, but the model could not judge it (counted in the coverage as no decision).
    Unscored(Unscored),
}

impl DemoPart {
    /// The table's action for a part without a distribution ("" for a judged one).
    pub fn not_judged_label(&self) -> &'static str {
        match self.not_judged {
            None => "",
            Some(NotJudged::Hidden) => "not judged (hidden)",
            Some(NotJudged::Unscored(Unscored::Sparse)) => "no decision: too few points",
            Some(NotJudged::Unscored(Unscored::RefinementFailed)) => "no decision: no refined axis",
            Some(NotJudged::Unscored(Unscored::OutsideEnvelope)) => "no decision: envelope gate",
        }
    }
}

/// A judged part: its distribution, both rules' outcomes and whether they were right.
pub struct Judged {
    pub distribution: PoseDistribution,
    pub reflection_mass: f32,
    pub outcome: Outcome,
    pub reflection_outcome: Outcome,
    pub correct: Option<bool>,
    pub reflection_correct: Option<bool>,
}

/// What the demo saw and decided.
pub struct DemoRun {
    pub camera: CameraConfig,
    pub points: usize,
    /// The part's name.
    pub part: String,
    /// The task's rule, then the reflection rule.
    pub rules: Vec<Rule>,
    pub parts: Vec<DemoPart>,
    /// Coverage and precision of the task's rule and the reflection rule.
    pub eval: Evaluation,
    /// The noisy depth image and the instance id of every pixel (0 for none).
    pub depth: Vec<u16>,
    pub ids: Vec<u16>,
}

/// Runs the demo with `model`, a model of `s.part`.
pub fn run_demo(model: &Model, s: &DemoSettings) -> Result<DemoRun> {
    if !(1..=MAX_PARTS_PER_SCENE).contains(&s.instances) {
        return Err(ApiError::Settings(format!(
            "--instances must be within 1..={MAX_PARTS_PER_SCENE}, got {}",
            s.instances
        )));
    }
    let object = SynthObject::load(&s.part, 1)?;
    model.check_object(&object.spec)?;
    let rules = model.rules(&s.rule, &["reflection"])?;
    let (policy, reflection) = (rules[0].clone(), rules[rules.len() - 1].clone());
    let camera = CameraConfig::zivid();
    let (noise, bin) = (NoiseConfig::default(), BinConfig::default());
    let recipe = SceneRecipe {
        object: &object,
        distractor: None,
        instances: (s.instances, s.instances),
        distractors: (0, 0),
        bin: &bin,
        camera: &camera,
        noise: &noise,
        depth_scale: DEPTH_SCALE,
    };
    let scene = make_scene(&recipe, 0, &mut ChaCha8Rng::seed_from_u64(s.seed))?;
    let depth = DepthImage {
        width: camera.width,
        height: camera.height,
        data: scene.depth.clone(),
    };
    let cam = SceneCamera {
        cam_k: camera.intrinsics.cam_k(),
        depth_scale: DEPTH_SCALE,
        cam_r_w2c: None,
        cam_t_w2c: None,
    };
    // Indexed once: every part of the bin is cropped from it.
    let cloud = SceneCloud::new(cam.cloud(&depth).map_err(ApiError::Settings)?);
    let frame = object.spec.frame();
    let grid = *model.grid();
    let predictor = model.predictor();
    let mut eval =
        Evaluation::with_rules(&object.spec.name, vec![policy.clone(), reflection.clone()]);
    let mut parts = Vec::new();
    for (i, inst) in scene.instances.iter().enumerate() {
        let visib = inst.visib_fract();
        let (judged, not_judged) = if visib < s.min_visib {
            (None, Some(NotJudged::Hidden))
        } else {
            let seed = case_seed(s.seed, 0, 0, i, 0);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let gt = inst.cam_from_obj;
            let init = random_initial_pose(&gt, &frame, &PoseNoise::default(), &mut rng);
            // A part the model cannot judge (too few points, no refined axis, outside the
            // envelope) is a visible instance without a decision, as in eval.
            match predictor.predict(&cloud, &init, seed) {
                Err(e) => {
                    let why = unscored_reason(&e).ok_or(e)?;
                    eval.add_without_distribution(why);
                    (None, Some(NotJudged::Unscored(why)))
                }
                Ok(pred) => {
                    let truth = pred.halves.ground_truth_bin(&grid, &gt, &frame);
                    let d = pred.distribution;
                    eval.add(&d, truth)?;
                    let outcome = policy.decide(&d)?;
                    let reflection_outcome = reflection.decide(&d)?;
                    let judged = Judged {
                        reflection_mass: d.reflection_mass(0).max(d.reflection_mass(1)),
                        correct: outcome.is_correct(truth, grid.revolutions()),
                        reflection_correct: reflection_outcome
                            .is_correct(truth, grid.revolutions()),
                        outcome,
                        reflection_outcome,
                        distribution: d,
                    };
                    (Some(judged), None)
                }
            }
        };
        let part = DemoPart {
            id: i + 1,
            visib,
            judged,
            not_judged,
        };
        parts.push(part);
    }
    Ok(DemoRun {
        part: object.spec.name.clone(),
        camera,
        points: cloud.len(),
        rules,
        parts,
        eval,
        depth: scene.depth,
        ids: scene.clean.ids,
    })
}
