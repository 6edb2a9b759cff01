//! The simulated bin-picking cell's run as `opde cell` makes it: a request checked into a plan
//! (the part, its model, the task, the strategies, the cell's configuration, the bins' seeds),
//! and the plan run over its bins, a strip of pictures per strategy for the first ones.

use std::path::{Path, PathBuf};

use opde_cell::{
    CellConfig, Contender, Episode, Estimator, Gripper, Insertability, Panel, Scorer, StrategyKind,
    run_episode, write_strip,
};
use opde_eval::{Policy, Rule};
use opde_model::Predictor;
use opde_synth::bin::BinConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::noise::NoiseConfig;
use opde_synth::object::SynthObject;

use crate::error::{ApiError, Result};
use crate::object::shipped_model;

/// The distribution strategy's recheck level by default: none. A certain part whose mass is
/// below the level is looked at again on the open floor before it is inserted; at 0.97 it cost
/// 2.4 grasps per bin on the test bins and caught no wrong insertion (docs/cell.md, "The
/// recheck").
pub const DEFAULT_RECHECK_BELOW: f32 = 0.0;

/// The distribution strategy's least seen share by default: a certain part the camera sees
/// less of (a neighbour over part of it) is looked at again on the open floor before it is
/// inserted. Both wrong insertions of issue 32's bins were of one part, seen 64 %; on object-2's
/// tuning bins no certain part was seen less than 90.5 %, and 0.9 cost no grasp there
/// (docs/cell.md, "The seen share").
pub const DEFAULT_MIN_SEEN: f32 = 0.9;

/// What a caller asks of the cell (`opde cell`'s options).
#[derive(Debug, Clone, PartialEq)]
pub struct CellRequest {
    /// `builtin:NAME`, a mesh, or an object spec.
    pub part: String,
    /// Default: a built-in part's shipped model.
    pub model: Option<PathBuf>,
    /// `reflection`, `pose` or `task:N` (default: pose for object-2, else reflection).
    pub task: Option<String>,
    /// `both`, `all`, or a comma list of `distribution`, `paper`, `baseline`,
    /// `baseline+check`.
    pub strategy: String,
    pub in_hand_check: Option<f32>,
    /// The distribution strategy's recheck level ([`DEFAULT_RECHECK_BELOW`]; 0: none).
    pub recheck_below: f32,
    /// The distribution strategy's least seen share ([`DEFAULT_MIN_SEEN`]; 0: none).
    pub min_seen: f32,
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
    pub strategies: Vec<Entry>,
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
        let task_ok = task == "reflection"
            || task == "pose"
            || (task.starts_with("task:")
                && Policy::from_name(&task, 0.99, 15.0).is_ok_and(|p| p.validate(360).is_ok()));
        if !task_ok {
            return Err(ApiError::Settings(format!(
                "--task must be reflection, pose or task:N (±N° of revolution, N > 0), got {task:?}"
            )));
        }
        let strategies = Entry::parse_list(&a.strategy)?;
        if a.in_hand_check.is_some_and(|r| !(0.0..=1.0).contains(&r)) {
            return Err(ApiError::settings("--in-hand-check must be within 0–1"));
        }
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
            recheck_below: a.recheck_below,
            min_seen: a.min_seen,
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

/// One row of the table: a strategy on a scorer, by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Entry {
    /// opde's distribution, used beyond act / re-orient (`StrategyKind::Distribution`).
    Distribution,
    /// opde's distribution under the paper's strategy (act / align / flip).
    Paper,
    /// The estimator's pose believed as it is, the paper's strategy (the previous system).
    Baseline,
    /// The baseline with the previous system's in-hand check.
    BaselineCheck,
}

impl Entry {
    const ALL: [Entry; 4] = [
        Entry::Distribution,
        Entry::Paper,
        Entry::Baseline,
        Entry::BaselineCheck,
    ];

    pub fn name(&self) -> &'static str {
        match self {
            Entry::Distribution => "distribution",
            Entry::Paper => "paper",
            Entry::Baseline => "baseline",
            Entry::BaselineCheck => "baseline+check",
        }
    }

    /// `both` (distribution and baseline), `all`, or names joined by commas.
    pub fn parse_list(s: &str) -> Result<Vec<Entry>> {
        let list = match s {
            "both" => vec![Entry::Distribution, Entry::Baseline],
            "all" => Entry::ALL.to_vec(),
            _ => s
                .split(',')
                .map(|n| {
                    Entry::ALL
                        .into_iter()
                        .find(|e| e.name() == n.trim())
                        .ok_or_else(|| {
                            ApiError::Settings(format!(
                                "--strategy must be both, all, or a comma list of distribution, paper, baseline, baseline+check; got {n:?}"
                            ))
                        })
                })
                .collect::<Result<Vec<_>>>()?,
        };
        Ok(list)
    }

    /// Whether it believes opde's distribution (else the estimator's pose).
    pub fn uses_model(&self) -> bool {
        matches!(self, Entry::Distribution | Entry::Paper)
    }
}

/// The rules the cell decides with: the task's, and the certified reflection rule that says
/// whose ends are known.
pub struct CellRules {
    pub task: Rule,
    pub reflection: Rule,
}

/// What a run of the plan made: each strategy's episodes and the strips drawn.
pub struct CellRun {
    pub episodes: Vec<(Entry, Vec<Episode>)>,
    pub strips: Vec<PathBuf>,
}

/// Columns of a strip.
const STRIP_COLUMNS: usize = 5;

impl CellPlan {
    /// The baseline's pose decision for the task: the estimator's pose as the decided window
    /// (`None`: the reflection task), and the task rule's tolerance.
    fn as_estimated(&self, rule: &Rule, predictor: &Predictor) -> Scorer<'static> {
        Scorer::AsEstimated {
            window_deg: self.task_window(rule, predictor),
            tolerance_deg: rule.policy.tolerance_deg(),
            grid: *predictor.grid(),
        }
    }

    /// The estimator's wrong rate per task: what a pose taken as it is gets wrong.
    pub fn baseline_wrong_rate(&self, rule: &Rule, predictor: &Predictor) -> f64 {
        self.config
            .estimator
            .wrong_rate(self.task_window(rule, predictor))
    }

    /// The window an insertion's revolution must fall in (`None`: the reflection task).
    fn task_window(&self, rule: &Rule, predictor: &Predictor) -> Option<f32> {
        (self.task != "reflection")
            .then(|| rule.policy.window_deg_on(predictor.grid()))
            .flatten()
    }

    /// Runs every strategy over every bin; the first `pictures` bins of each are drawn as a
    /// strip into `out`. `on_step` sees the strategy, the bin's seed and the episode so far
    /// after each grasp; `on_bin` is called after each bin.
    pub fn run(
        &self,
        predictor: &Predictor,
        rules: &CellRules,
        out: &Path,
        mut on_step: impl FnMut(Entry, u64, &Episode),
        mut on_bin: impl FnMut(),
    ) -> Result<CellRun> {
        let mut episodes = Vec::new();
        let mut strips = Vec::new();
        for &entry in &self.strategies {
            let contender = Contender {
                name: entry.name().into(),
                strategy: match entry {
                    Entry::Distribution => StrategyKind::Distribution,
                    _ => StrategyKind::Paper,
                },
                scorer: match entry.uses_model() {
                    true => Scorer::Distribution {
                        predictor,
                        rule: rules.task.clone(),
                        reflection_rule: rules.reflection.clone(),
                    },
                    false => self.as_estimated(&rules.task, predictor),
                },
            };
            // The in-hand check is the previous system's hardware: only the baseline has it.
            let mut config = self.config;
            config.in_hand_check = match entry {
                Entry::Baseline => self.config.in_hand_check,
                Entry::BaselineCheck => Some(self.config.in_hand_check.unwrap_or(1.0)),
                _ => None,
            };
            let mut mine = Vec::new();
            for seed in self.seeds.clone() {
                let pictures = seed - self.seeds.start < self.pictures;
                let mut panels: Vec<Panel> = Vec::new();
                let ep = run_episode(&self.object, config, &contender, seed, pictures, |e, p| {
                    on_step(entry, seed, e);
                    panels.extend(p);
                })
                .map_err(|source| ApiError::Cell {
                    at: format!("{}, bin seed {seed}", entry.name()),
                    source,
                })?;
                if !panels.is_empty() {
                    let path = out.join(format!("strip-{}-seed{seed}.png", entry.name()));
                    let heading = format!(
                        "{} · {} · bin seed {seed}: {} grasps, {} right, {} wrong insertions, {} failures",
                        self.object.spec.name,
                        entry.name(),
                        ep.grasps,
                        ep.correct,
                        ep.incorrect,
                        ep.failures
                    );
                    write_strip(&path, &heading, &panels, STRIP_COLUMNS).map_err(|source| {
                        ApiError::Cell {
                            at: path.display().to_string(),
                            source,
                        }
                    })?;
                    strips.push(path);
                }
                mine.push(ep);
                on_bin();
            }
            episodes.push((entry, mine));
        }
        Ok(CellRun { episodes, strips })
    }
}
