//! `opde eval`: coverage and precision of a model on a BOP split, the paper's Table I, with the
//! model's certified thresholds (or `--tau`), each precision with its 95 % interval and the count
//! of wrong certain decisions; `--dump-wrong` writes what a person needs to see why.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use opde_data::bop::BopDataset;
use opde_eval::{Evaluation, Outcome, Rule, Unscored, plot_distribution};
use opde_geom::refine::ViewClass;
use opde_geom::{Bin, PointCloud, crop_sphere};
use opde_model::bop_views::{Case, CaseDraw, split_views};
use opde_model::{ModelError, Prediction, Predictor, check_object, device_by_name};

use crate::args::EvalArgs;
use crate::out::outln;

pub fn run(a: EvalArgs) -> Result<()> {
    if !(0.0..=1.0).contains(&a.min_visib) {
        bail!("--min-visib must be within [0, 1], got {}", a.min_visib);
    }
    if !(1..=1000).contains(&a.poses_per_instance) {
        bail!(
            "--poses-per-instance must be within 1..=1000, got {}",
            a.poses_per_instance
        );
    }
    let device = device_by_name(&a.device)?;
    let predictor = crate::model_load::load_predictor(&a.model, &device)?;
    let mut labels = vec!["reflection", "pose"];
    labels.extend(a.also.iter().map(String::as_str));
    let rules = predictor.meta().rules(&labels, a.window_deg, a.tau)?;
    let ds = BopDataset::new(&a.data);
    let (obj_id, spec) = ds.object(a.obj_id.or(predictor.meta().obj_id))?;
    check_object(predictor.meta(), &spec)?;
    let images = split_views(&ds, &a.split, obj_id, a.min_visib)?;
    let total: usize =
        images.iter().map(|i| i.views.len()).sum::<usize>() * a.poses_per_instance as usize;
    let total = a.limit.map_or(total, |l| l.min(total));
    if total == 0 {
        bail!(
            "{}: no instance of object {obj_id} in split {:?} is visible ≥ {}",
            a.data.display(),
            a.split,
            a.min_visib
        );
    }
    let n = a.pose_noise;
    let noise = format!(
        "initial-pose noise σ {} mm, {}° tilt, {}° twist",
        n.translation_mm, n.tilt_deg, n.twist_deg
    );
    if let Some(c) = &predictor.meta().certification
        && c.pose_noise != n
        && a.tau.is_none()
    {
        eprintln!(
            "warning: the thresholds were certified with initial-pose noise {} mm, {}° tilt, {}° twist, and this run draws {} mm, {}°, {}°: the certified precision holds for the noise it was certified under (certify with --pose-noise in opde calibrate)",
            c.pose_noise.translation_mm,
            c.pose_noise.tilt_deg,
            c.pose_noise.twist_deg,
            n.translation_mm,
            n.tilt_deg,
            n.twist_deg
        );
    }
    let summary = serde_json::json!({"data": a.data, "split": a.split, "obj_id": obj_id, "seed": a.seed,
        "pose_noise": {"translation_mm": n.translation_mm, "tilt_deg": n.tilt_deg, "twist_deg": n.twist_deg}});
    if let Some(dir) = &a.dump_wrong {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create the folder", dir.display()))?;
    }
    let Evaluated {
        eval,
        views,
        sweep,
        ms,
        dumped,
    } = evaluate(&predictor, &images, rules.clone(), &a, total)?;
    let scoring = scoring_line(predictor.meta());
    let header = format!("{scoring}\n{}", rule_lines(&rules));
    if a.json {
        let out = serde_json::json!({
            "run": summary,
            "scoring": scoring,
            "rules": rules.iter().map(Rule::describe).collect::<Vec<_>>(),
            "rows": eval.rows(),
            "reflection_recall": eval.reflection_recall(),
            "mean_log_likelihood": eval.mean_log_likelihood(),
            "evaluation": eval,
            "ms_per_instance": ms,
            "by_view": views.as_ref().map(ByView::rows),
            "tau_sweep": sweep,
        });
        outln!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        outln!(
            "{} on {} split {:?}, object {obj_id}: {total} cases ({noise}), {ms:.0} ms each\n{header}\n",
            a.model.display(),
            a.data.display(),
            a.split,
        );
        crate::out::write_out(format_args!("{}", eval.markdown()));
        if let Some(v) = &views {
            crate::out::write_out(format_args!("\n{}", v.markdown()));
        }
        if let Some(t) = &sweep {
            crate::out::write_out(format_args!("\n{t}"));
        }
        if let Some(dir) = &a.dump_wrong {
            outln!(
                "wrong certain decisions: {dumped}, written to {} (plot, crop, case per decision)",
                dir.display()
            );
        }
    }
    if let Some(path) = &a.report {
        let text = format!(
            "# opde eval\n\nmodel `{}`, data `{}`, split `{}`, object {obj_id}, seed {}, {} case(s) per instance, {noise}, w = {}°\n\n{header}\n\n{}",
            a.model.display(),
            a.data.display(),
            a.split,
            a.seed,
            a.poses_per_instance,
            a.window_deg,
            eval.markdown()
        ) + &views
            .as_ref()
            .map_or(String::new(), |v| format!("\n{}", v.markdown()))
            + &sweep.as_ref().map_or(String::new(), |t| format!("\n{t}"));
        std::fs::write(path, text)
            .map_err(|e| anyhow::anyhow!("{}: cannot write the report: {e}", path.display()))?;
        if !a.json {
            outln!("report: {}", path.display());
        }
    }
    Ok(())
}

/// What the model scores with: the network, the geometric evidence, or both; and whether the
/// candidates revolve about refined axes.
pub fn scoring_line(meta: &opde_model::ModelMeta) -> String {
    let scores = meta
        .evidence
        .map_or_else(|| "network".to_string(), |t| t.describe());
    let axes = if meta.config.refine_axis {
        "each half's refined axis"
    } else {
        "the initial pose's axis"
    };
    format!("scores: {scores}, candidates about {axes}")
}

/// The header lines naming each rule's threshold and what it rests on.
pub fn rule_lines(rules: &[Rule]) -> String {
    rules
        .iter()
        .map(|r| format!("  {}", r.describe()))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Runs every case.
fn evaluate(
    predictor: &Predictor,
    images: &[opde_model::bop_views::ImageViews],
    rules: Vec<Rule>,
    a: &EvalArgs,
    total: usize,
) -> Result<Evaluated> {
    let object = &predictor.meta().object;
    let frame = object.frame();
    let grid = *predictor.grid();
    let mut eval = Evaluation::with_rules(&object.name, rules);
    let bar = ProgressBar::new(total as u64).with_style(
        ProgressStyle::with_template(
            "{spinner} eval [{bar:30}] {pos}/{len} instances, {per_sec}, ETA {eta}",
        )?
        .progress_chars("=> "),
    );
    let started = Instant::now();
    let draw = CaseDraw {
        seed: a.seed,
        per_instance: a.poses_per_instance,
        frame: &frame,
        noise: &a.pose_noise,
    };
    let mut dumped = 0;
    let mut views = ByView::new(&object.name, &eval.rules, predictor.evidence().is_some());
    let mut sweep = TauSweep::new(&eval.rules);
    let done = draw.for_each(images, total, |cloud, case| -> Result<bool> {
        let scored = predictor
            .prepare(cloud, &case.cam_from_obj_init, case.seed)
            .and_then(|x| Ok((predictor.score(&x)?, x)));
        let class = ViewClass::of(&(case.cam_from_obj_gt * frame.obj_from_sym()));
        match scored {
            Ok((p, x)) => {
                let truth = case.truth(&p.halves, &grid, &frame);
                let outcomes = eval.add(&p.distribution, truth)?;
                if a.tau_sweep {
                    sweep.add(&eval.rules, &p.distribution, truth)?;
                }
                if a.by_view {
                    // The truth as the sensor saw it: the true half's refined axis at the true
                    // revolution.
                    let seen = predictor
                        .evidence()
                        .map(|e| e.cue_points(&x, &p.halves.candidate(&grid, truth)) >= CUE_SEEN);
                    views.add(class, seen, &p.distribution, truth)?;
                }
                if let Some(dir) = &a.dump_wrong {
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
            // Poses the model cannot judge: counted, never decided (by view: the cue unseen).
            Err(e @ (ModelError::TooFewPoints { .. } | ModelError::EmptyCrop { .. }))
            | Err(e @ ModelError::RefinementFailed(_)) => {
                let why = match e {
                    ModelError::RefinementFailed(_) => Unscored::RefinementFailed,
                    _ => Unscored::Sparse,
                };
                eval.add_without_distribution(why);
                sweep.add_unscored();
                if a.by_view {
                    views.add_unscored(class, why);
                }
            }
            Err(e) => return Err(e.into()),
        }
        bar.inc(1);
        Ok(true)
    })?;
    bar.finish_and_clear();
    let ms = started.elapsed().as_secs_f64() * 1e3 / done.max(1) as f64;
    let views = a.by_view.then_some(views);
    let sweep = a.tau_sweep.then(|| sweep.markdown());
    Ok(Evaluated {
        eval,
        views,
        sweep,
        ms,
        dumped,
    })
}

/// What [`evaluate`] found: the evaluation, its tables by view and against τ (when asked for),
/// the mean milliseconds per case and how many wrong certain decisions were dumped.
struct Evaluated {
    eval: Evaluation,
    views: Option<ByView>,
    sweep: Option<String>,
    ms: f64,
    dumped: usize,
}

/// Thresholds the sweep tabulates.
const SWEEP_TAUS: [f32; 9] = [0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98, 0.99, 0.999];

/// Every rule's confidence and correctness per case, to tabulate coverage against τ.
struct TauSweep {
    labels: Vec<String>,
    cases: Vec<Vec<opde_eval::ScoredCase>>,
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

    fn add(
        &mut self,
        rules: &[Rule],
        d: &opde_eval::PoseDistribution,
        truth: opde_geom::Bin,
    ) -> Result<()> {
        for (rule, cases) in rules.iter().zip(&mut self.cases) {
            cases.push(opde_eval::score_case(&rule.policy, d, truth)?);
        }
        Ok(())
    }

    fn add_unscored(&mut self) {
        self.unscored += 1;
    }

    fn markdown(&self) -> String {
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
const CUE_SEEN: usize = 10;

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
        d: &opde_eval::PoseDistribution,
        truth: opde_geom::Bin,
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

    fn add_unscored(&mut self, class: ViewClass, why: Unscored) {
        if let Some((_, e)) = self.orientation.iter_mut().find(|(c, _)| *c == class) {
            e.add_without_distribution(why);
        }
        if let Some(cue) = &mut self.cue {
            cue[1].add_without_distribution(why);
        }
    }

    /// Every table's rows, JSON.
    fn rows(&self) -> serde_json::Value {
        let all = self
            .orientation
            .iter()
            .map(|(_, e)| e)
            .chain(self.cue.iter().flatten());
        serde_json::Value::Array(all.map(|e| serde_json::json!(e.rows())).collect())
    }

    /// The tables, Markdown.
    pub fn markdown(&self) -> String {
        let mut out = String::from(
            "by view (the true axis to the view ray; the cue seen: ≥ 10 crop points only the cue explains, about the truth):\n\n",
        );
        for (_, e) in &self.orientation {
            out.push_str(&e.markdown());
            out.push('\n');
        }
        for e in self.cue.iter().flatten() {
            out.push_str(&e.markdown());
            out.push('\n');
        }
        out
    }
}

/// Writes one wrong certain decision: `<scene>-<image>-<instance>-<seed>-<rule>.png` (Fig. 1),
/// `….ply` (the crop the model saw, camera frame, mm) and `….json` (the case).
/// A wrong certain decision: the case, its true bin, the rule and what it decided.
struct Wrong<'a> {
    case: &'a Case,
    truth: Bin,
    rule: &'a str,
    outcome: &'a Outcome,
}

fn dump_wrong(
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
    std::fs::write(
        dir.join(format!("{stem}.json")),
        serde_json::to_string_pretty(&json)? + "\n",
    )
    .with_context(|| format!("{}: cannot write", dir.display()))?;
    Ok(())
}
