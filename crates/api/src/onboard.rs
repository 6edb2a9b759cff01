//! A user's part from its mesh to a calibrated, certified, evaluated model, stage by stage:
//! object → synth → train → calibrate → test data → eval. Each stage is the library call the
//! opde command of the same name makes, with typed settings handed on; `DIR/onboard.json`
//! records the settings and the finished stages, so the same settings continue where a run
//! stopped.
//!
//! Two scorers compete (docs/onboarding.md): the part's geometry alone (the evidence about
//! refined axes; no training, made in seconds) and, with a training budget, the network trained
//! with refined axes plus the evidence at its fitted weight. Each is calibrated and certified on
//! the same cal scenes in `DIR/candidates/NAME`; the one whose certified rules decide more cal
//! cases is copied to `DIR/model`. The test scenes are read after that, for both.
//!
//! ```no_run
//! use opde_api::{Onboard, OnboardSettings, Stage};
//! # fn main() -> Result<(), opde_api::ApiError> {
//! let o = Onboard::open("my-part".as_ref(), OnboardSettings::new("part.stl"))?;
//! for stage in Stage::ALL {
//!     println!("{}: {} (opde {})", stage.name(), o.describe(stage), o.command_line(stage));
//! }
//! # Ok(()) }
//! ```
//!
//! `opde onboard` runs each stage with the settings these methods build (`object_settings`,
//! `synth_config`, `train_settings`, `calibrate_settings`, `test_synth_config`,
//! `eval_settings`) and records it with `finish`.

use std::path::{Path, PathBuf};

use opde_data::ObjectSpec;
use opde_model::{ModelMeta, not_certified_reason};
use opde_synth::SynthConfig;
use serde::{Deserialize, Serialize};

use crate::calibrate::CalibrateSettings;
use crate::calibrate::EvidenceMode;
use crate::error::{ApiError, Result};
use crate::evaluate::{EvalReport, EvalSettings};
use crate::geometry_model::GeometryModelSettings;
use crate::object::ObjectSettings;
use crate::train::{TrainSettings, TrainSummary, trained};

pub const STATE_FILE: &str = "onboard.json";
/// Seconds per training step of the `cpu` config at 128 candidates with refined axes on this
/// 2-vCPU machine, to plan the cosine decay over the budget: 23,285 steps in 30 minutes in the
/// pin-key onboarding of session 20 (12.9 steps/s, beside other jobs; 5.9 before the plain-Rust
/// backward pass).
pub const SECONDS_PER_STEP: f64 = 0.077;
/// Seed offset of the fresh test scenes.
pub const TEST_SEED_OFFSET: u64 = 1000;
/// Onboarding's training: a learning rate with a warm-up and a cosine decay over the budget,
/// fewer candidates per step than `opde train`'s default (faster steps on a CPU).
pub const LEARNING_RATE: f64 = 1e-3;
pub const WARMUP_STEPS: u64 = 200;
pub const CANDIDATES: usize = 128;
/// A training session's deadline is checked between steps: this much short of the budget still
/// counts as done.
const BUDGET_SLACK_S: f64 = 30.0;

/// The settings a folder is onboarded with (a rerun must give the same).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct OnboardSettings {
    pub mesh: String,
    pub minutes: f64,
    pub scenes: u32,
    pub val_scenes: u32,
    pub cal_scenes: u32,
    pub test_scenes: u32,
    /// The rules to certify; none given: the part's own ([`crate::object::part_rules`], from the
    /// object stage's flip test).
    pub rules: Vec<String>,
    pub target: f64,
    /// Per-rule targets (`--target pose=0.995`), by rule name; the rest at `target`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rule_targets: Vec<(String, f64)>,
    pub axis: String,
    pub cue_keypoints: usize,
    pub scale: f32,
    pub seed: u64,
}

impl OnboardSettings {
    /// `opde onboard`'s defaults for `mesh`.
    pub fn new(mesh: &str) -> Self {
        Self {
            mesh: mesh.to_string(),
            minutes: 30.0,
            scenes: 200,
            val_scenes: 30,
            cal_scenes: 150,
            test_scenes: 100,
            rules: Vec::new(),
            target: 0.99,
            rule_targets: Vec::new(),
            axis: "auto".into(),
            cue_keypoints: 0,
            scale: 1.0,
            seed: 1,
        }
    }

    pub fn validate(&self) -> Result<()> {
        if !(self.minutes == 0.0
            || self.minutes.is_finite() && (0.1..=10_000.0).contains(&self.minutes))
        {
            return Err(ApiError::Settings(format!(
                "--minutes must be 0 (no training: the part's geometry alone) or within 0.1..=10000, got {}",
                self.minutes
            )));
        }
        if self.scenes == 0 || self.val_scenes == 0 || self.cal_scenes == 0 || self.test_scenes == 0
        {
            return Err(ApiError::settings(
                "--scenes, --val-scenes, --cal-scenes and --test-scenes must each be at least 1",
            ));
        }
        // The targets as calibrate checks them, before any scene is made.
        let mut c = CalibrateSettings::new(Path::new("."));
        // The part's own rules are known after the object stage: until then a per-rule target
        // may name any rule (calibrate checks it against the chosen ones).
        let rules = match self.rules.is_empty() {
            true => std::iter::once("reflection".to_string())
                .chain(self.rule_targets.iter().map(|(r, _)| r.clone()))
                .collect(),
            false => self.rules.clone(),
        };
        (c.rules, c.target, c.rule_targets) = (rules, self.target, self.rule_targets.clone());
        c.validate()?;
        Ok(())
    }

    /// `--target` as typed: `0.99`, or `0.99,pose=0.995` with per-rule targets.
    pub fn target_text(&self) -> String {
        std::iter::once(self.target.to_string())
            .chain(self.rule_targets.iter().map(|(r, t)| format!("{r}={t}")))
            .collect::<Vec<_>>()
            .join(",")
    }

    /// Whether a network is trained (a budget above 0).
    pub fn trains(&self) -> bool {
        self.minutes > 0.0
    }

    /// The train scenes made: none without training (the geometry alone needs none).
    pub fn train_scenes(&self) -> u32 {
        if self.trains() { self.scenes } else { 0 }
    }

    /// The scorers that compete: the geometry alone, and the network with a budget.
    pub fn scorers(&self) -> Vec<Scorer> {
        let mut s = vec![Scorer::Geometry];
        if self.trains() {
            s.push(Scorer::Network);
        }
        s
    }
}

/// What a candidate model scores with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scorer {
    /// The part's geometry alone: the evidence about refined axes, no network.
    Geometry,
    /// The network trained with refined axes, plus the evidence at its fitted weight.
    Network,
}

impl Scorer {
    pub fn name(self) -> &'static str {
        match self {
            Scorer::Geometry => "geometry",
            Scorer::Network => "network",
        }
    }

    /// What `model.json` says the model scores with.
    pub fn of(meta: &ModelMeta) -> Self {
        if meta.geometry_only() {
            Scorer::Geometry
        } else {
            Scorer::Network
        }
    }

    fn evidence(self) -> (EvidenceMode, &'static str) {
        match self {
            Scorer::Geometry => (EvidenceMode::Only, "only"),
            Scorer::Network => (EvidenceMode::With, "with"),
        }
    }
}

/// The cal cases a calibrated model's certified rules decide, summed over the rules (an
/// uncertified rule decides none): the measure the shipped scorer is chosen by.
pub fn certified_decisions(meta: &ModelMeta) -> usize {
    meta.certification.as_ref().map_or(0, |c| {
        c.rules
            .iter()
            .filter(|r| r.certificate.threshold.is_some())
            .map(|r| r.certificate.decisions)
            .sum()
    })
}

/// The stages, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    Object,
    Synth,
    Train,
    Calibrate,
    TestData,
    Eval,
}

impl Stage {
    pub const ALL: [Stage; 6] = [
        Stage::Object,
        Stage::Synth,
        Stage::Train,
        Stage::Calibrate,
        Stage::TestData,
        Stage::Eval,
    ];

    /// The name `onboard.json` records.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Object => "object",
            Stage::Synth => "synth",
            Stage::Train => "train",
            Stage::Calibrate => "calibrate",
            Stage::TestData => "test-data",
            Stage::Eval => "eval",
        }
    }
}

/// What `onboard.json` holds.
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct State {
    settings: OnboardSettings,
    done: Vec<String>,
}

/// An onboarding folder.
pub struct Onboard {
    pub dir: PathBuf,
    pub settings: OnboardSettings,
    state: State,
}

impl Onboard {
    /// Opens `dir` for `settings`: a new or empty folder, or one onboarded with the same
    /// settings (which then continues).
    pub fn open(dir: &Path, settings: OnboardSettings) -> Result<Self> {
        settings.validate()?;
        std::fs::create_dir_all(dir).map_err(|e| ApiError::write(dir, e))?;
        let path = dir.join(STATE_FILE);
        let state = match read_state(&path)? {
            Some(s) if s.settings != settings => {
                return Err(ApiError::Settings(format!(
                    "{} was onboarded with other settings ({}): rerun with those to continue, or use another --out",
                    dir.display(),
                    serde_json::to_string(&s.settings).unwrap_or_default()
                )));
            }
            Some(s) => s,
            None => {
                let busy = std::fs::read_dir(dir)
                    .map_err(|e| ApiError::write(dir, e))?
                    .next()
                    .is_some();
                if busy {
                    return Err(ApiError::Settings(format!(
                        "{} is not empty and holds no {STATE_FILE}: pick an empty or new folder",
                        dir.display()
                    )));
                }
                State {
                    settings: settings.clone(),
                    done: Vec::new(),
                }
            }
        };
        let onboard = Self {
            dir: dir.to_path_buf(),
            settings,
            state,
        };
        onboard.save()?;
        Ok(onboard)
    }

    fn save(&self) -> Result<()> {
        let path = self.dir.join(STATE_FILE);
        let text =
            serde_json::to_string_pretty(&self.state).map_err(|e| ApiError::write(&path, e))?;
        std::fs::write(&path, text + "\n").map_err(|e| ApiError::write(&path, e))
    }

    pub fn is_done(&self, stage: Stage) -> bool {
        self.state.done.iter().any(|d| d == stage.name())
    }

    /// Records `stage` as finished.
    pub fn finish(&mut self, stage: Stage) -> Result<()> {
        if !self.is_done(stage) {
            self.state.done.push(stage.name().to_string());
        }
        self.save()
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// The object stage's settings.
    pub fn object_settings(&self) -> ObjectSettings {
        ObjectSettings {
            axis: self.settings.axis.clone(),
            cue_keypoints: self.settings.cue_keypoints,
            scale: self.settings.scale,
            ..ObjectSettings::new(&self.settings.mesh)
        }
    }

    /// Writes the object stage's spec where the next stages read it, with the mesh copied beside
    /// it and named by its file name alone: no absolute path goes into the dataset or the model.
    pub fn save_object(&self, spec: &ObjectSpec) -> Result<()> {
        let mut spec = spec.clone();
        let source = Path::new(&spec.mesh.source);
        if !spec
            .mesh
            .source
            .starts_with(opde_synth::parts::BUILTIN_PREFIX)
            && let Some(name) = source.file_name()
        {
            let copy = self.dir.join(name);
            if std::fs::canonicalize(source).ok() != std::fs::canonicalize(&copy).ok() {
                std::fs::copy(source, &copy).map_err(|e| ApiError::write(&copy, e))?;
            }
            spec.mesh.source = name.to_string_lossy().into_owned();
        }
        Ok(spec.write(&self.path("object.json"))?)
    }

    fn object_ref(&self) -> String {
        self.path("object.json").display().to_string()
    }

    /// The training data: train, val and cal scenes (removes an unfinished one).
    pub fn synth_config(&self) -> Result<(SynthConfig, PathBuf)> {
        let s = &self.settings;
        let mut cfg = SynthConfig::new(&self.object_ref());
        cfg.scenes = s.train_scenes();
        cfg.test_fraction = 0.0;
        cfg.val_scenes = s.val_scenes;
        cfg.cal_scenes = s.cal_scenes;
        cfg.seed = s.seed;
        let out = self.path("data");
        remove(&out)?;
        Ok((cfg, out))
    }

    /// The fresh test scenes (removes an unfinished set).
    pub fn test_synth_config(&self) -> Result<(SynthConfig, PathBuf)> {
        let s = &self.settings;
        let mut cfg = SynthConfig::new(&self.object_ref());
        cfg.scenes = s.test_scenes;
        cfg.test_fraction = 1.0;
        cfg.seed = s.seed + TEST_SEED_OFFSET;
        let out = self.path("test-data");
        remove(&out)?;
        Ok((cfg, out))
    }

    /// The model that scores by the part's geometry alone (made in the train stage, always).
    pub fn geometry_settings(&self) -> GeometryModelSettings {
        GeometryModelSettings::new(&self.path("data"), &self.path("geometry"))
    }

    /// The training for what is left of the budget (a new run, or the interrupted one resumed):
    /// refined axes, as the shipped models.
    pub fn train_settings(&self, git_revision: &str) -> Result<TrainSettings> {
        let s = &self.settings;
        let run = self.path("run");
        let mut t = TrainSettings::new(&self.path("data"), &run);
        t.refine_axis = true;
        t.seed = s.seed;
        t.lr = LEARNING_RATE;
        t.warmup = WARMUP_STEPS;
        t.decay_steps = (s.minutes * 60.0 / SECONDS_PER_STEP).round() as u64;
        t.candidates = CANDIDATES;
        t.git_revision = git_revision.to_string();
        if run.join("last").exists() {
            let left = (s.minutes * 60.0 - trained(&run)?.1) / 60.0;
            t.resume = true;
            t.minutes = Some(left.max(0.01));
        } else {
            t.minutes = Some(s.minutes);
        }
        Ok(t)
    }

    /// Refuses a training that stopped short of its budget (an interruption: rerun to go on).
    pub fn check_trained(&self, summary: &TrainSummary) -> Result<()> {
        if summary.elapsed_s < self.settings.minutes * 60.0 - BUDGET_SLACK_S {
            return Err(ApiError::Settings(format!(
                "training stopped after {:.1} of {} minutes: rerun the same opde onboard command to continue",
                summary.elapsed_s / 60.0,
                self.settings.minutes
            )));
        }
        Ok(())
    }

    /// A candidate's folder, `DIR/candidates/NAME`.
    pub fn candidate(&self, scorer: Scorer) -> PathBuf {
        self.path("candidates").join(scorer.name())
    }

    /// The candidate to calibrate: the geometry model, or the run's best checkpoint, copied to
    /// its folder; and how (the evidence alone, or with the network at a fitted weight).
    pub fn calibrate_settings(&self, scorer: Scorer) -> Result<(PathBuf, CalibrateSettings)> {
        let model = self.candidate(scorer);
        remove(&model)?;
        let from = match scorer {
            Scorer::Geometry => self.path("geometry"),
            Scorer::Network => self.path("run").join("best"),
        };
        copy_dir(&from, &model)?;
        let s = &self.settings;
        let mut c = CalibrateSettings::new(&self.path("data"));
        c.rules = self.rules()?;
        c.target = s.target;
        c.rule_targets = s.rule_targets.clone();
        c.seed = s.seed;
        c.evidence = Some(scorer.evidence().0);
        Ok((model, c))
    }

    /// Ships the calibrated candidate whose certified rules decide more cal cases (the geometry
    /// on a tie: no network to run) as `DIR/model`; returns it and a line saying so.
    pub fn ship(&self, calibrated: &[(Scorer, ModelMeta)]) -> Result<(Scorer, String)> {
        let Some((best, _)) = calibrated
            .iter()
            .rev()
            .max_by_key(|(_, m)| certified_decisions(m))
        else {
            return Err(ApiError::settings("no candidate was calibrated"));
        };
        let model = self.path("model");
        remove(&model)?;
        copy_dir(&self.candidate(*best), &model)?;
        let counts: Vec<String> = calibrated
            .iter()
            .map(|(s, m)| format!("{} {}", s.name(), certified_decisions(m)))
            .collect();
        let line = format!(
            "shipped as {}: the {} scorer ({} certified cal decisions over the rules)",
            model.display(),
            best.name(),
            counts.join(", ")
        );
        Ok((*best, line))
    }

    /// What the shipped model (`DIR/model`) scores with.
    pub fn shipped(&self) -> Result<Scorer> {
        let path = self.path("model").join(opde_model::checkpoint::META_FILE);
        let meta: ModelMeta = opde_model::train::run::read_json(&path)?;
        Ok(Scorer::of(&meta))
    }

    /// The evaluations of the eval stage: every scorer on the fresh test scenes, the shipped
    /// one as `DIR/model` (its wrong decisions dumped), the others from their candidate folders.
    pub fn eval_runs(&self) -> Result<Vec<(Scorer, PathBuf, EvalSettings)>> {
        let shipped = self.shipped()?;
        let settings = self.eval_settings()?;
        Ok(self
            .settings
            .scorers()
            .into_iter()
            .map(|scorer| {
                let mut s = settings.clone();
                if scorer == shipped {
                    (scorer, self.path("model"), s)
                } else {
                    s.dump_wrong = None;
                    (scorer, self.candidate(scorer), s)
                }
            })
            .collect())
    }

    /// Writes the shipped scorer's `test-report.md` and `report.md` from the eval stage's
    /// results (each scorer's calibrated metadata and test report); returns `report.md`.
    pub fn write_reports(&self, scorers: &[(Scorer, ModelMeta, EvalReport)]) -> Result<PathBuf> {
        let model = self.path("model");
        let shipped = self.shipped()?;
        let Some((_, meta, test)) = scorers.iter().find(|(s, ..)| *s == shipped) else {
            return Err(ApiError::settings("the shipped scorer was not evaluated"));
        };
        test.write_report(&self.path("test-report.md"), &model, &self.eval_settings()?)?;
        self.write_report(meta, test, scorers)
    }

    /// The evaluation on the fresh test scenes, every rule the part was certified for.
    pub fn eval_settings(&self) -> Result<EvalSettings> {
        let mut e = EvalSettings::new(&self.path("test-data"));
        e.dump_wrong = Some(self.path("wrong"));
        e.by_view = true;
        e.also = self
            .rules()?
            .into_iter()
            .filter(|r| r != "reflection" && r != "pose")
            .collect();
        Ok(e)
    }

    /// The rules certified: `--rules` as given, else the part's own from its spec (the object
    /// stage's, so only after it).
    pub fn rules(&self) -> Result<Vec<String>> {
        if !self.settings.rules.is_empty() {
            return Ok(self.settings.rules.clone());
        }
        let spec = ObjectSpec::read(&self.path("object.json"))?;
        Ok(crate::object::part_rules(&spec.residuals))
    }

    /// The rules as the stage lines print them.
    fn rules_text(&self) -> String {
        match self.rules() {
            Ok(r) => r.join(","),
            Err(_) => "the part's own: ends-alike when its ends look alike, reflection,N-fold for an n-fold part, else reflection,pose".into(),
        }
    }

    /// What each stage does, in words.
    pub fn describe(&self, stage: Stage) -> String {
        let s = &self.settings;
        match stage {
            Stage::Object => "find the symmetry axis, radius and keypoints".into(),
            Stage::Synth => format!(
                "{} train, {} val and {} cal scenes",
                s.train_scenes(),
                s.val_scenes,
                s.cal_scenes
            ),
            Stage::Train if s.trains() => format!(
                "the geometry-alone model, then {} minutes of training with refined axes",
                s.minutes
            ),
            Stage::Train => {
                "no training: the model that scores by the part's geometry alone".into()
            }
            Stage::Calibrate => format!(
                "per scorer ({}): temperatures on val, thresholds certified on cal ({}, precision ≥ {}); the one deciding more cal cases becomes model/",
                s.scorers()
                    .iter()
                    .map(|s| s.name())
                    .collect::<Vec<_>>()
                    .join(", "),
                self.rules_text(),
                s.target_text()
            ),
            Stage::TestData => format!(
                "{} fresh test scenes (seed {})",
                s.test_scenes,
                s.seed + TEST_SEED_OFFSET
            ),
            Stage::Eval => {
                "coverage and precision on the fresh test scenes, at the certified thresholds"
                    .into()
            }
        }
    }

    /// The opde command line a person types to run `stage` alone (for the log and the report).
    pub fn command_line(&self, stage: Stage) -> String {
        let s = &self.settings;
        let d = |p: &str| self.path(p).display().to_string();
        match stage {
            Stage::Object => format!(
                "object {} --out {} --axis {} --cue-keypoints {} --scale {}",
                s.mesh,
                d("object.json"),
                s.axis,
                s.cue_keypoints,
                s.scale
            ),
            Stage::Synth => format!(
                "synth --object {} --scenes {} --test-fraction 0 --val-scenes {} --cal-scenes {} --seed {} --out {}",
                d("object.json"),
                s.train_scenes(),
                s.val_scenes,
                s.cal_scenes,
                s.seed,
                d("data")
            ),
            Stage::Train => {
                let geometry = format!(
                    "train --data {} --out {} --geometry-only",
                    d("data"),
                    d("geometry")
                );
                if !s.trains() {
                    return geometry;
                }
                let budget = match self.train_settings("") {
                    Ok(t) if t.resume => {
                        format!("--resume --minutes {:.3}", t.minutes.unwrap_or(0.0))
                    }
                    _ => format!("--minutes {}", s.minutes),
                };
                format!(
                    "{geometry} && opde train --data {} --out {} --refine-axis --seed {} --lr {LEARNING_RATE:e} --warmup {WARMUP_STEPS} --decay-steps {} --candidates {CANDIDATES} {budget}",
                    d("data"),
                    d("run"),
                    s.seed,
                    (s.minutes * 60.0 / SECONDS_PER_STEP).round() as u64
                )
            }
            Stage::Calibrate => s
                .scorers()
                .iter()
                .map(|&scorer| {
                    format!(
                        "calibrate --model {} --data {} --rules {} --target {} --seed {} --evidence {}",
                        self.candidate(scorer).display(),
                        d("data"),
                        self.rules_text(),
                        s.target_text(),
                        s.seed,
                        scorer.evidence().1
                    )
                })
                .collect::<Vec<_>>()
                .join(" && opde "),
            Stage::TestData => format!(
                "synth --object {} --scenes {} --test-fraction 1 --seed {} --out {}",
                d("object.json"),
                s.test_scenes,
                s.seed + TEST_SEED_OFFSET,
                d("test-data")
            ),
            Stage::Eval => {
                let also: String = self
                    .eval_settings()
                    .map(|e| e.also)
                    .unwrap_or_default()
                    .iter()
                    .map(|r| format!(" --also {r}"))
                    .collect();
                format!(
                    "eval --model {} --data {} --report {} --dump-wrong {}{also}",
                    d("model"),
                    d("test-data"),
                    d("test-report.md"),
                    d("wrong")
                )
            }
        }
    }

    /// `report.md`: what was made, the certificates, the test table of the shipped model (from
    /// the eval stage's report), every scorer on the test scenes, and where the plots are.
    /// `scorers` holds each candidate's calibrated metadata and test report, the shipped one
    /// among them.
    pub fn write_report(
        &self,
        meta: &ModelMeta,
        test: &EvalReport,
        scorers: &[(Scorer, ModelMeta, EvalReport)],
    ) -> Result<PathBuf> {
        let s = &self.settings;
        let o = &meta.object;
        let mut r = format!(
            "# opde onboard: {}\n\nmesh `{}` (sha256 {}…), axis {:?}, radius {:.2} mm, revolution residual {:.2} mm, flip residual {:.2} mm, {} keypoints ({} on the cue)\n\n",
            o.name,
            s.mesh,
            &o.mesh.sha256[..12],
            o.axis_source,
            o.radius_mm,
            o.residuals.revolution_max_mm,
            o.residuals.reflection_max_mm,
            o.keypoints_obj.len(),
            o.cue_keypoints
        );
        r.push_str(&format!(
            "data: {} train, {} val, {} cal scenes (seed {}); {} fresh test scenes (seed {})\n\n",
            s.train_scenes(),
            s.val_scenes,
            s.cal_scenes,
            s.seed,
            s.test_scenes,
            s.seed + TEST_SEED_OFFSET,
        ));
        if s.trains() {
            let (steps, seconds) = trained(&self.path("run"))?;
            r.push_str(&format!(
                "training: {:.1} min, {steps} steps, `cpu` config, refined axes, lr {LEARNING_RATE:e} with {WARMUP_STEPS} warm-up steps and cosine decay, {CANDIDATES} candidates\n\n",
                seconds / 60.0,
            ));
        } else {
            r.push_str("training: none (`--minutes 0`): the part's geometry alone scores\n\n");
        }
        r.push_str(&scorer_table(scorers, Scorer::of(meta)));
        r.push_str(&format!("{}\n\n", meta.calibration_note()));
        if let Some(c) = &meta.certification {
            r.push_str(&format!(
                "## Certified thresholds (on {}; precision ≥ {:.1} % with {:.0} % confidence)\n\n| rule | τ | decisions | wrong | bound | scene bootstrap 5 % |\n|---|---|---|---|---|---|\n",
                c.data.describe(),
                c.target * 100.0,
                (1.0 - c.alpha) * 100.0
            ));
            for rule in &c.rules {
                let cert = &rule.certificate;
                r.push_str(&match cert.threshold {
                    Some(t) => format!(
                        "| {} | {t:.4} | {} | {} | {:.2} % | {} |\n",
                        rule.rule,
                        cert.decisions,
                        cert.errors,
                        100.0 * cert.precision_lower_bound,
                        rule.bootstrap
                            .map_or("–".into(), |b| format!("{:.2} %", 100.0 * b.bound_p05))
                    ),
                    None => format!(
                        "| {} | not certified: decides nothing | – | – | – | {} |\n",
                        rule.rule,
                        not_certified_reason(rule, None)
                    ),
                });
            }
            r.push('\n');
        }
        let ends_alike = ObjectSpec::read(&self.path("object.json"))?
            .residuals
            .twin
            .is_some_and(|t| t.ends_alike());
        r.push_str(&view_support(test, ends_alike));
        r.push_str("## On the fresh test scenes\n\n");
        r.push_str(&test.report_body(&self.path("model"), &self.eval_settings()?));
        r.push_str(&format!(
            "\n## Plots\n\n- `model/reliability.png`: reliability before and after the temperatures, on cal (each candidate's in `candidates/NAME/`)\n{}- `wrong/`: {} wrong certain decisions of the shipped model on test (Fig. 1 plot, crop, case each)\n",
            if s.trains() {
                "- `run/loss.png`: the training and validation loss\n"
            } else {
                ""
            },
            test.dumped
        ));
        let path = self.path("report.md");
        std::fs::write(&path, r).map_err(|e| ApiError::write(&path, e))?;
        Ok(path)
    }
}

/// Share of the views a cue must be seen in for more training to be the lever.
const CUE_SEEN_FLOOR: f64 = 0.2;

/// "What the view supports", per rule of the shipped model on the test scenes: the share of the
/// views whose cue is seen (`eval --by-view`'s definition), the coverage among those and the
/// others, why the rest abstain, and what would help (`ends_alike`: the part's flip test found
/// its ends alike).
fn view_support(test: &EvalReport, ends_alike: bool) -> String {
    let Some([seen, unseen]) = test.by_view.as_ref().and_then(|b| b.cue()) else {
        return String::new();
    };
    let e = &test.eval;
    let mut r = String::from(
        "## What the view supports\n\nThe cue is seen when ≥ 10 crop points only the cue explains (about the true pose). Why the rest abstain, in instances: undecided, outside the certificate's envelope, no refined axis, too few points in the crop.\n\n| rule | cue seen in | coverage where seen | where not seen | undecided (below τ, or not certified) | outside envelope | no refined axis | too few points | what would help |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let all = e.tallies.first().map_or(0, |t| t.instances);
    let share = seen.tallies.first().map_or(0, |t| t.instances) as f64 / all.max(1) as f64;
    let sparse = e.too_few_points();
    for ((rule, t), (s, u)) in e
        .rules
        .iter()
        .zip(&e.tallies)
        .zip(seen.tallies.iter().zip(&unseen.tallies))
    {
        let below = t.instances - t.decisions - e.without_distribution;
        let help = match (rule.policy.label().as_str(), rule.decides()) {
            _ if 2 * e.refinement_failed > all => {
                "the axis refinement fails on most views: the part's body is not a surface of revolution (an n-fold prism?), which the refinement does not fit yet"
            }
            ("reflection" | "pose", false) if ends_alike => {
                "the ends look alike (the flip test): no view tells them apart, so only the revolution up to the twin (ends-alike) can be known"
            }
            ("reflection", true) => "–",
            ("reflection", false) => {
                "the ends are not told apart: a longer training, or more cal scenes (the certificate's line)"
            }
            _ if share < CUE_SEEN_FLOOR => {
                "the cue is rarely in view: another view or a larger cue, not training"
            }
            (_, false) => {
                "the cue is in view but not read with certainty: a longer training, a deeper cue, or more cal scenes (the certificate's line)"
            }
            _ if s.coverage() < 0.05 => "the cue is in view but rarely read: a longer training",
            _ => "read where seen",
        };
        r.push_str(&format!(
            "| {} | {:.1} % | {:.1} % | {:.1} % | {below} | {} | {} | {sparse} | {help} |\n",
            rule.policy.label(),
            100.0 * share,
            100.0 * s.coverage(),
            100.0 * u.coverage(),
            e.outside_envelope,
            e.refinement_failed,
        ));
    }
    r.push('\n');
    r
}

/// Each scorer on cal (certified decisions) and on the fresh test scenes (per rule: decided,
/// wrong, coverage, precision with its 95 % interval), the shipped one marked.
fn scorer_table(scorers: &[(Scorer, ModelMeta, EvalReport)], shipped: Scorer) -> String {
    let mut r = String::from(
        "## The scorers\n\nEach scorer was calibrated and certified on the same cal scenes; the one whose certified rules decide more cal cases is shipped as `model/`. The test scenes were read after that choice.\n\n| scorer | rule | τ | cal decisions | test instances | decided | wrong | coverage % | precision % (95 % CI) |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for (scorer, meta, test) in scorers {
        let mark = if *scorer == shipped { " (shipped)" } else { "" };
        for row in test.eval.rows() {
            let cal = meta
                .certification
                .as_ref()
                .and_then(|c| c.rules.iter().find(|r| r.rule == row.task))
                .filter(|r| r.certificate.threshold.is_some())
                .map_or("–".to_string(), |r| r.certificate.decisions.to_string());
            let precision = match (row.precision_pct, row.precision_interval_pct) {
                (Some(p), Some((lo, hi))) => format!("{p:.1} ({lo:.1}–{hi:.1})"),
                _ => "–".into(),
            };
            r.push_str(&format!(
                "| {}{mark} | {} | {} | {cal} | {} | {} | {} | {:.1} | {precision} |\n",
                scorer.name(),
                row.task,
                row.tau
                    .map_or("not certified".to_string(), |t| format!("{t:.4}")),
                row.instances,
                row.decisions,
                row.wrong,
                row.coverage_pct
            ));
        }
    }
    r.push('\n');
    r
}

fn read_state(path: &Path) -> Result<Option<State>> {
    match std::fs::read(path) {
        Ok(bytes) => Ok(Some(serde_json::from_slice(&bytes).map_err(|e| {
            ApiError::Settings(format!(
                "{}: not an opde onboard state file: {e}",
                path.display()
            ))
        })?)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(ApiError::Settings(format!(
            "{}: cannot read: {e}",
            path.display()
        ))),
    }
}

fn remove(path: &Path) -> Result<()> {
    if path.exists() {
        std::fs::remove_dir_all(path).map_err(|e| {
            ApiError::Settings(format!(
                "{}: cannot remove the unfinished folder: {e}",
                path.display()
            ))
        })?;
    }
    Ok(())
}

fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).map_err(|e| ApiError::write(to, e))?;
    let entries = std::fs::read_dir(from).map_err(|e| {
        ApiError::Settings(format!(
            "{}: the training left no best model (did it validate once?): {e}",
            from.display()
        ))
    })?;
    for entry in entries {
        let path = entry.map_err(|e| ApiError::write(to, e))?.path();
        if path.is_file() {
            let target = to.join(path.file_name().expect("a file name"));
            std::fs::copy(&path, &target).map_err(|e| ApiError::write(&target, e))?;
        }
    }
    Ok(())
}
