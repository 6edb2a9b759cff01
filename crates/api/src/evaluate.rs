//! Evaluating a model on a BOP split, the paper's Table I: every usable instance with seeded
//! initial poses, decided by the model's certified rules (or a τ the caller names), counted into
//! coverage and precision; optionally tabulated by view and against τ, and every wrong certain
//! decision written out for a person to see why.
//!
//! ```no_run
//! use opde_api::{EvalSettings, Model, evaluate};
//! # fn main() -> Result<(), opde_api::ApiError> {
//! let model = Model::load_cpu("models/object-2".as_ref())?;
//! let report = evaluate(&model, &EvalSettings::new("data/obj2".as_ref()), &|done, total| {
//!     eprint!("\r{done}/{total}")
//! })?;
//! print!("{}", report.eval.markdown()); // coverage, wrong, precision with its interval
//! # Ok(()) }
//! ```

use std::path::{Path, PathBuf};
use std::time::Instant;

use opde_data::bop::BopDataset;
use opde_eval::{
    Evaluation, Outcome, PoseDistribution, Rule, ScoredCase, Unscored, plot_distribution,
};
use opde_geom::refine::ViewClass;
use opde_geom::{Bin, PointCloud, PoseNoise, crop_sphere};
use opde_model::bop_views::{Case, CaseDraw, ImageViews, split_views};
use opde_model::{ModelError, Prediction, Predictor};

use crate::error::{ApiError, Result};
use crate::model::{Model, RuleChoice};

/// What to evaluate and how.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalSettings {
    pub data: PathBuf,
    pub split: String,
    /// The object (default: the model's, or the dataset's only one).
    pub obj_id: Option<u32>,
    pub min_visib: f32,
    pub poses_per_instance: u32,
    pub limit: Option<usize>,
    /// The pose rule's window and a τ overriding the certified thresholds.
    pub rule: RuleChoice,
    /// Extra rules beside reflection and pose (e.g. `4-fold`).
    pub also: Vec<String>,
    pub pose_noise: PoseNoise,
    pub seed: u64,
    pub by_view: bool,
    pub tau_sweep: bool,
    /// A folder for the wrong certain decisions (plot, crop, case each).
    pub dump_wrong: Option<PathBuf>,
}

impl EvalSettings {
    /// The defaults of `opde eval` on `data`'s test split.
    pub fn new(data: &Path) -> Self {
        Self {
            data: data.to_path_buf(),
            split: "test".into(),
            obj_id: None,
            min_visib: 0.5,
            poses_per_instance: 1,
            limit: None,
            rule: RuleChoice::default(),
            also: Vec::new(),
            pose_noise: PoseNoise::default(),
            seed: 1,
            by_view: false,
            tau_sweep: false,
            dump_wrong: None,
        }
    }

    pub fn validate(&self) -> Result<()> {
        if !(0.0..=1.0).contains(&self.min_visib) {
            return Err(ApiError::settings(format!(
                "--min-visib must be within [0, 1], got {}",
                self.min_visib
            )));
        }
        if !(1..=1000).contains(&self.poses_per_instance) {
            return Err(ApiError::settings(format!(
                "--poses-per-instance must be within 1..=1000, got {}",
                self.poses_per_instance
            )));
        }
        Ok(())
    }

    /// The initial poses' noise in words.
    pub fn noise_words(&self) -> String {
        let n = self.pose_noise;
        format!(
            "initial-pose noise σ {} mm, {}° tilt, {}° twist",
            n.translation_mm, n.tilt_deg, n.twist_deg
        )
    }
}

/// What an evaluation found.
pub struct EvalReport {
    pub obj_id: u32,
    /// What the model scores with (`report::scoring_line`).
    pub scoring: String,
    /// Cases run (instances × poses per instance, up to the limit).
    pub cases: usize,
    pub rules: Vec<Rule>,
    pub eval: Evaluation,
    pub by_view: Option<ByView>,
    pub tau_sweep: Option<TauSweep>,
    /// Mean milliseconds per case.
    pub ms_per_case: f64,
    /// Wrong certain decisions written to `dump_wrong`.
    pub dumped: usize,
    /// Set when the run's initial-pose noise is not the one the thresholds were certified
    /// under (the certified precision then does not hold).
    pub noise_warning: Option<String>,
}

/// The header lines naming each rule's threshold and what it rests on.
pub fn rule_lines(rules: &[Rule]) -> String {
    rules
        .iter()
        .map(|r| format!("  {}", r.describe()))
        .collect::<Vec<_>>()
        .join("\n")
}

impl EvalReport {
    /// The scoring line and each rule's threshold.
    pub fn header(&self) -> String {
        format!("{}\n{}", self.scoring, rule_lines(&self.rules))
    }

    /// The report a file gets (`opde eval --report`) below its title: the run, the header, the
    /// table, and the by-view and τ tables when made.
    pub fn report_body(&self, model: &Path, s: &EvalSettings) -> String {
        format!(
            "model `{}`, data `{}`, split `{}`, object {}, seed {}, {} case(s) per instance, {}, w = {}°\n\n{}\n\n{}",
            model.display(),
            s.data.display(),
            s.split,
            self.obj_id,
            s.seed,
            s.poses_per_instance,
            s.noise_words(),
            s.rule.window_deg,
            self.header(),
            self.eval.markdown()
        ) + &self
            .by_view
            .as_ref()
            .map_or(String::new(), |v| format!("\n{}", v.markdown()))
            + &self
                .tau_sweep
                .as_ref()
                .map_or(String::new(), |t| format!("\n{}", t.markdown()))
    }

    /// What `opde eval` prints: the run, the header, the table, the by-view and τ tables when
    /// made, and where the wrong decisions went.
    pub fn printed(&self, model: &Path, s: &EvalSettings) -> String {
        let mut out = format!(
            "{} on {} split {:?}, object {}: {} cases ({}), {:.0} ms each\n{}\n\n{}",
            model.display(),
            s.data.display(),
            s.split,
            self.obj_id,
            self.cases,
            s.noise_words(),
            self.ms_per_case,
            self.header(),
            self.eval.markdown()
        );
        for extra in [
            self.by_view.as_ref().map(ByView::markdown),
            self.tau_sweep.as_ref().map(TauSweep::markdown),
        ]
        .into_iter()
        .flatten()
        {
            out.push_str(&format!("\n{extra}"));
        }
        if let Some(dir) = &s.dump_wrong {
            out.push_str(&format!(
                "wrong certain decisions: {}, written to {} (plot, crop, case per decision)\n",
                self.dumped,
                dir.display()
            ));
        }
        out
    }

    /// `opde eval --json`'s document: `rows` are the default decisions.
    pub fn json(&self, s: &EvalSettings) -> serde_json::Value {
        let n = s.pose_noise;
        serde_json::json!({
            "run": {"data": s.data, "split": s.split, "obj_id": self.obj_id, "seed": s.seed,
                "pose_noise": {"translation_mm": n.translation_mm, "tilt_deg": n.tilt_deg, "twist_deg": n.twist_deg}},
            "scoring": self.scoring,
            "rules": self.rules.iter().map(Rule::describe).collect::<Vec<_>>(),
            "rows": self.eval.rows(),
            "reflection_recall": self.eval.reflection_recall(),
            "mean_log_likelihood": self.eval.mean_log_likelihood(),
            "evaluation": self.eval,
            "ms_per_instance": self.ms_per_case,
            "by_view": self.by_view.as_ref().map(ByView::rows),
            "tau_sweep": self.tau_sweep.as_ref().map(TauSweep::markdown),
        })
    }

    /// Writes the `--report` file to `path`.
    pub fn write_report(&self, path: &Path, model: &Path, s: &EvalSettings) -> Result<()> {
        std::fs::write(path, self.report_text(model, s)).map_err(|e| ApiError::write(path, e))
    }

    /// The whole `--report` file.
    pub fn report_text(&self, model: &Path, s: &EvalSettings) -> String {
        format!("# opde eval\n\n{}", self.report_body(model, s))
    }
}

/// Evaluates `model` as `s` says; `progress(done, total)` after every case.
pub fn evaluate(
    model: &Model,
    s: &EvalSettings,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<EvalReport> {
    s.validate()?;
    let predictor = model.predictor();
    // The default rules, the part's symmetry rules the model was certified for (an onboarded
    // cap's 4-fold, a spacer's ends-alike), then the extra ones asked for.
    let mut labels = vec!["reflection", "pose"];
    let certified = predictor.meta().certification.iter().flat_map(|c| &c.rules);
    for name in certified
        .map(|r| r.rule.as_str())
        .chain(s.also.iter().map(String::as_str))
    {
        let symmetry = opde_eval::Policy::from_name(name, 0.5, s.rule.window_deg)
            .is_ok_and(|p| p.merges_bins());
        let asked = s.also.iter().any(|a| a == name);
        if (symmetry || asked) && !labels.contains(&name) {
            labels.push(name);
        }
    }
    let rules = predictor
        .meta()
        .rules(&labels, s.rule.window_deg, s.rule.tau)?;
    let ds = BopDataset::new(&s.data);
    let (obj_id, spec) = ds.object(s.obj_id.or(predictor.meta().obj_id))?;
    model.check_object(&spec)?;
    let images = split_views(&ds, &s.split, obj_id, s.min_visib)?;
    let total: usize =
        images.iter().map(|i| i.views.len()).sum::<usize>() * s.poses_per_instance as usize;
    let total = s.limit.map_or(total, |l| l.min(total));
    if total == 0 {
        return Err(ApiError::settings(format!(
            "{}: no instance of object {obj_id} in split {:?} is visible ≥ {}",
            s.data.display(),
            s.split,
            s.min_visib
        )));
    }
    let n = s.pose_noise;
    let noise_warning = match &predictor.meta().certification {
        Some(c) if c.pose_noise != n && s.rule.tau.is_none() => {
            let certified = c.pose_noise;
            let gentler = n.translation_mm <= certified.translation_mm
                && n.tilt_deg <= certified.tilt_deg
                && n.twist_deg <= certified.twist_deg;
            let consequence = if gentler {
                "gentler than certified: the precision is expected to hold (a worse estimator's cases are harder), but it was proven for the certified noise"
            } else {
                "the certified precision holds for the noise it was certified under (certify with --pose-noise in opde calibrate)"
            };
            Some(format!(
                "the thresholds were certified with initial-pose noise {} mm, {}° tilt, {}° twist, and this run draws {} mm, {}°, {}°: {consequence}",
                certified.translation_mm,
                certified.tilt_deg,
                certified.twist_deg,
                n.translation_mm,
                n.tilt_deg,
                n.twist_deg
            ))
        }
        _ => None,
    };
    if let Some(dir) = &s.dump_wrong {
        std::fs::create_dir_all(dir).map_err(|e| ApiError::write(dir, e))?;
    }
    let run = run_cases(predictor, &images, rules.clone(), s, total, progress)?;
    Ok(EvalReport {
        obj_id,
        scoring: crate::report::scoring_line(predictor.meta()),
        cases: total,
        rules,
        eval: run.eval,
        by_view: run.by_view,
        tau_sweep: run.tau_sweep,
        ms_per_case: run.ms_per_case,
        dumped: run.dumped,
        noise_warning,
    })
}

/// What running the cases found (the rest of an [`EvalReport`] is known before).
struct Ran {
    eval: Evaluation,
    by_view: Option<ByView>,
    tau_sweep: Option<TauSweep>,
    ms_per_case: f64,
    dumped: usize,
}

/// Runs every case.
fn run_cases(
    predictor: &Predictor,
    images: &[ImageViews],
    rules: Vec<Rule>,
    s: &EvalSettings,
    total: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Ran> {
    let object = &predictor.meta().object;
    let frame = object.frame();
    let grid = *predictor.grid();
    let mut eval = Evaluation::with_rules(&object.name, rules);
    let started = Instant::now();
    let draw = CaseDraw {
        seed: s.seed,
        per_instance: s.poses_per_instance,
        frame: &frame,
        noise: &s.pose_noise,
    };
    let mut dumped = 0;
    let mut views = ByView::new(&object.name, &eval.rules, predictor.evidence().is_some());
    let mut sweep = TauSweep::new(&eval.rules);
    let mut done = 0;
    let counted = draw.for_each(images, total, |cloud, case| -> Result<bool> {
        let scored = predictor
            .prepare(cloud, &case.cam_from_obj_init, case.seed)
            .and_then(|x| Ok((predictor.score(&x)?, x)));
        let class = ViewClass::of(&(case.cam_from_obj_gt * frame.obj_from_sym()));
        match scored {
            Ok((p, x)) => {
                let truth = case.truth(&p.halves, &grid, &frame);
                let outcomes = eval.add(&p.distribution, truth)?;
                if s.tau_sweep {
                    sweep.add(&eval.rules, &p.distribution, truth)?;
                }
                if s.by_view {
                    // The truth as the sensor saw it: the true half's refined axis at the true
                    // revolution.
                    let seen = predictor.evidence().map(|e| {
                        e.cue_points(&x.crop_cam, &p.halves.candidate(&grid, truth)) >= CUE_SEEN
                    });
                    views.add(class, seen, &p.distribution, truth)?;
                }
                if let Some(dir) = &s.dump_wrong {
                    for (rule, outcome) in eval.rules.iter().zip(&outcomes) {
                        if outcome.is_correct(truth, grid.revolutions()) == Some(false) {
                            let wrong = Wrong {
                                case,
                                truth,
                                rule: &rule.label(),
                                outcome,
                            };
                            dump_wrong(dir, predictor, cloud, &p, &wrong)?;
                            dumped += 1;
                        }
                    }
                }
            }
            // Poses the model cannot judge: counted, never decided. By view, the cue is looked
            // for in the same crop about the true pose (no refined axis to put it on), so that
            // "cue seen" is the share of all views, not of the scored ones.
            Err(e) => {
                let why = unscored_reason(&e).ok_or(e)?;
                eval.add_without_distribution(why);
                sweep.add_unscored();
                if s.by_view {
                    let cam_from_sym_gt = case.cam_from_obj_gt * frame.obj_from_sym();
                    let seen = predictor.evidence().map(|evidence| {
                        let crop = predictor.crop(cloud, &case.cam_from_obj_init);
                        evidence.cue_points(&crop, &cam_from_sym_gt) >= CUE_SEEN
                    });
                    views.add_unscored(class, seen, why);
                }
            }
        }
        done += 1;
        progress(done, total);
        Ok(true)
    })?;
    Ok(Ran {
        eval,
        by_view: s.by_view.then_some(views),
        tau_sweep: s.tau_sweep.then_some(sweep),
        ms_per_case: started.elapsed().as_secs_f64() * 1e3 / counted.max(1) as f64,
        dumped,
    })
}

/// Why the model could not judge a pose, for an error that means "no decision here" (too few
/// points, no refined axis, outside the certificate's envelope); `None` for an error that must
/// stop the run.
pub(crate) fn unscored_reason(e: &ModelError) -> Option<Unscored> {
    match e {
        e if e.envelope_gate().is_some() => Some(Unscored::OutsideEnvelope),
        ModelError::RefinementFailed(_) => Some(Unscored::RefinementFailed),
        e if e.is_no_decision() => Some(Unscored::Sparse),
        _ => None,
    }
}

/// Thresholds the sweep tabulates.
const SWEEP_TAUS: [f32; 9] = [0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98, 0.99, 0.999];

/// Every rule's confidence and correctness per case, to tabulate coverage against τ.
pub struct TauSweep {
    labels: Vec<String>,
    cases: Vec<Vec<ScoredCase>>,
    unscored: usize,
}

impl TauSweep {
    fn new(rules: &[Rule]) -> Self {
        Self {
            labels: rules.iter().map(Rule::label).collect(),
            cases: vec![Vec::new(); rules.len()],
            unscored: 0,
        }
    }

    fn add(&mut self, rules: &[Rule], d: &PoseDistribution, truth: Bin) -> Result<()> {
        for (rule, cases) in rules.iter().zip(&mut self.cases) {
            cases.push(opde_eval::score_case(&rule.policy, d, truth)?);
        }
        Ok(())
    }

    fn add_unscored(&mut self) {
        self.unscored += 1;
    }

    /// The table, Markdown.
    pub fn markdown(&self) -> String {
        let mut out = String::from(
            "coverage against τ (every instance counted, the unscored ones undecided):\n\n| task | τ | decided | wrong | coverage % |\n|---|---|---|---|---|\n",
        );
        for (label, cases) in self.labels.iter().zip(&self.cases) {
            let n = cases.len() + self.unscored;
            for tau in SWEEP_TAUS {
                let decided: Vec<_> = cases.iter().filter(|c| c.confidence >= tau).collect();
                let wrong = decided.iter().filter(|c| !c.correct).count();
                out.push_str(&format!(
                    "| {label} | {tau} | {} | {wrong} | {:.1} |\n",
                    decided.len(),
                    100.0 * decided.len() as f64 / n.max(1) as f64
                ));
            }
        }
        out
    }
}

/// Crop points only the cue explains from which a view counts as showing the cue.
pub const CUE_SEEN: usize = 10;

/// The evaluation split by view: the true axis's angle to the ray, and whether the cue shows.
pub struct ByView {
    orientation: Vec<(ViewClass, Evaluation)>,
    /// `[seen, not seen]`, for a model with the evidence.
    cue: Option<[Evaluation; 2]>,
}

impl ByView {
    fn new(object: &str, rules: &[Rule], with_cue: bool) -> Self {
        let eval = |what: &str| Evaluation::with_rules(&format!("{object} {what}"), rules.to_vec());
        Self {
            orientation: ViewClass::ALL
                .iter()
                .map(|&c| (c, eval(c.name())))
                .collect(),
            cue: with_cue.then(|| [eval("cue seen"), eval("cue not seen")]),
        }
    }

    fn add(
        &mut self,
        class: ViewClass,
        cue_seen: Option<bool>,
        d: &PoseDistribution,
        truth: Bin,
    ) -> Result<()> {
        let mut targets: Vec<&mut Evaluation> = Vec::new();
        if let Some((_, e)) = self.orientation.iter_mut().find(|(c, _)| *c == class) {
            targets.push(e);
        }
        if let (Some(cue), Some(seen)) = (&mut self.cue, cue_seen) {
            targets.push(&mut cue[usize::from(!seen)]);
        }
        for e in targets {
            e.add(d, truth)?;
        }
        Ok(())
    }

    fn add_unscored(&mut self, class: ViewClass, cue_seen: Option<bool>, why: Unscored) {
        if let Some((_, e)) = self.orientation.iter_mut().find(|(c, _)| *c == class) {
            e.add_without_distribution(why);
        }
        if let (Some(cue), Some(seen)) = (&mut self.cue, cue_seen) {
            cue[usize::from(!seen)].add_without_distribution(why);
        }
    }

    /// The cue seen and not seen (`[seen, not seen]`; for a model with the evidence).
    pub fn cue(&self) -> Option<&[Evaluation; 2]> {
        self.cue.as_ref()
    }

    /// Every table: by orientation, then cue seen and not seen.
    pub fn evaluations(&self) -> impl Iterator<Item = &Evaluation> {
        self.orientation
            .iter()
            .map(|(_, e)| e)
            .chain(self.cue.iter().flatten())
    }

    /// Every table's rows, JSON.
    pub fn rows(&self) -> serde_json::Value {
        serde_json::Value::Array(
            self.evaluations()
                .map(|e| serde_json::json!(e.rows()))
                .collect(),
        )
    }

    /// The tables, Markdown.
    pub fn markdown(&self) -> String {
        let mut out = String::from(
            "by view (the true axis to the view ray; the cue seen: ≥ 10 crop points only the cue explains, about the truth):\n\n",
        );
        for e in self.evaluations() {
            out.push_str(&e.markdown());
            out.push('\n');
        }
        out
    }
}

/// A wrong certain decision: the case, its true bin, the rule and what it decided.
pub(crate) struct Wrong<'a> {
    pub(crate) case: &'a Case,
    pub(crate) truth: Bin,
    pub(crate) rule: &'a str,
    pub(crate) outcome: &'a Outcome,
}

/// Writes one wrong certain decision: `<scene>-<image>-<instance>-<seed>-<rule>.png` (Fig. 1),
/// `….ply` (the crop the model saw, camera frame, mm) and `….json` (the case).
pub(crate) fn dump_wrong(
    dir: &Path,
    predictor: &Predictor,
    cloud: &PointCloud,
    p: &Prediction,
    wrong: &Wrong,
) -> Result<()> {
    let Wrong {
        case,
        truth,
        rule,
        outcome,
    } = *wrong;
    let stem = format!(
        "scene{:06}-image{:06}-instance{:03}-{:016x}-{rule}",
        case.scene_id, case.image_id, case.instance, case.seed
    );
    let meta = predictor.meta();
    let label = format!(
        "{} scene {} image {} instance {} (true: r{} {}°)",
        meta.object.name,
        case.scene_id,
        case.image_id,
        case.instance,
        truth.reflection,
        truth.revolution as f32 * predictor.grid().step_deg()
    );
    plot_distribution(
        &dir.join(format!("{stem}.png")),
        &p.distribution,
        outcome,
        &label,
    )?;
    let crop = crop_sphere(
        cloud,
        &p.centre_cam,
        meta.config.crop_factor * meta.object.radius_mm,
    );
    opde_data::ply::write_ply(
        &dir.join(format!("{stem}.ply")),
        &crop,
        &[],
        opde_data::ply::PlyEncoding::BinaryLittleEndian,
    )?;
    let json = serde_json::json!({
        "scene_id": case.scene_id,
        "image_id": case.image_id,
        "instance": case.instance,
        "seed": case.seed,
        "rule": rule,
        "outcome": outcome,
        "true_bin": {"reflection": truth.reflection, "revolution": truth.revolution},
        "cam_from_obj_init": opde_geom::pose::pose_to_matrix(&case.cam_from_obj_init),
        "points_in_crop": p.points_in_crop,
    });
    let path = dir.join(format!("{stem}.json"));
    let text = serde_json::to_string_pretty(&json).map_err(|e| ApiError::write(&path, e))? + "\n";
    std::fs::write(&path, text).map_err(|e| ApiError::write(&path, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use opde_eval::Policy;
    use opde_geom::refine::RefineError;

    use super::*;

    /// A view the refinement failed on used to count as "cue not seen" whatever it showed, so
    /// that for a part whose refinement mostly fails (the hex nut) "cue seen" was the share of
    /// the scored views; it is the share of all views.
    #[test]
    fn regression_cue_seen_counts_views_the_refinement_failed_on() {
        let rules = [Rule::given(Policy::Reflection { tau: 0.9 })];
        let mut views = ByView::new("part", &rules, true);
        let unscored = [
            (Some(true), Unscored::RefinementFailed),
            (Some(true), Unscored::OutsideEnvelope),
            (Some(false), Unscored::RefinementFailed),
        ];
        for (seen, why) in unscored {
            views.add_unscored(ViewClass::SideOn, seen, why);
        }
        let [seen, unseen] = views
            .cue()
            .expect("a model with the evidence tabulates the cue");
        assert_eq!(seen.tallies[0].instances, 2);
        assert_eq!(unseen.tallies[0].instances, 1);
        assert_eq!(seen.tallies[0].decisions + unseen.tallies[0].decisions, 0);
        // Without the evidence there is no cue table, and nothing to count into.
        let mut plain = ByView::new("part", &rules, false);
        plain.add_unscored(ViewClass::EndOn, None, Unscored::Sparse);
        assert!(plain.cue().is_none());
    }

    /// A crop of copies of a few points stopped `opde eval`, `opde demo` and `opde calibrate`
    /// with an error, where `--shift` and `opde predict` abstained; every caller now abstains
    /// on what `ModelError::is_no_decision` names, and stops on the rest.
    #[test]
    fn regression_a_degenerate_crop_stopped_eval() {
        let degenerate = ModelError::DegenerateCrop {
            distinct: 3,
            needed: 16,
        };
        assert_eq!(unscored_reason(&degenerate), Some(Unscored::Sparse));
        let gated = ModelError::RefinementFailed(RefineError::NotThere {
            share: 0.5,
            limit: 0.04,
        });
        assert_eq!(unscored_reason(&gated), Some(Unscored::OutsideEnvelope));
        let damaged = ModelError::Numerics("NaN logits".into());
        assert!(!damaged.is_no_decision());
        assert_eq!(unscored_reason(&damaged), None);
    }
}
