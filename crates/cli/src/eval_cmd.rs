//! `opde eval`: coverage and precision of a model on a BOP split, the paper's Table I.

use std::time::Instant;

use anyhow::{Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use opde_data::bop::BopDataset;
use opde_eval::{Evaluation, Policy};
use opde_model::bop_views::{CaseDraw, split_views};
use opde_model::{ModelError, Predictor, check_object, device_by_name};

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
    let mut policies = vec![
        Policy::from_name("reflection", a.tau, a.window_deg)?,
        Policy::from_name("pose", a.tau, a.window_deg)?,
    ];
    for name in &a.also {
        policies.push(Policy::from_name(name, a.tau, a.window_deg)?);
    }
    let grid = opde_geom::CandidateGrid::default();
    for p in &policies {
        p.validate(grid.revolutions())?;
    }
    let device = device_by_name(&a.device)?;
    let predictor = Predictor::load(&a.model, &device)?;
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
    let summary = serde_json::json!({"data": a.data, "split": a.split, "obj_id": obj_id, "seed": a.seed,
        "pose_noise": {"translation_mm": n.translation_mm, "tilt_deg": n.tilt_deg, "twist_deg": n.twist_deg}});
    let result = evaluate(&predictor, &images, &policies, &a, total)?;
    let eval = result.0;
    if a.json {
        let out = serde_json::json!({
            "run": summary,
            "rows": eval.rows(),
            "reflection_recall": eval.reflection_recall(),
            "mean_log_likelihood": eval.mean_log_likelihood(),
            "evaluation": eval,
            "ms_per_instance": result.1,
        });
        outln!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        outln!(
            "{} on {} split {:?}, object {obj_id}: {total} cases ({noise}), {:.0} ms each\n",
            a.model.display(),
            a.data.display(),
            a.split,
            result.1
        );
        crate::out::write_out(format_args!("{}", eval.markdown()));
    }
    if let Some(path) = &a.report {
        let text = format!(
            "# opde eval\n\nmodel `{}`, data `{}`, split `{}`, object {obj_id}, seed {}, {} case(s) per instance, {noise}, τ = {}, w = {}°\n\n{}",
            a.model.display(),
            a.data.display(),
            a.split,
            a.seed,
            a.poses_per_instance,
            a.tau,
            a.window_deg,
            eval.markdown()
        );
        std::fs::write(path, text)
            .map_err(|e| anyhow::anyhow!("{}: cannot write the report: {e}", path.display()))?;
        if !a.json {
            outln!("report: {}", path.display());
        }
    }
    Ok(())
}

/// Runs every case; returns the evaluation and the mean milliseconds per case.
fn evaluate(
    predictor: &Predictor,
    images: &[opde_model::bop_views::ImageViews],
    policies: &[Policy],
    a: &EvalArgs,
    total: usize,
) -> Result<(Evaluation, f64)> {
    let object = &predictor.meta().object;
    let frame = object.frame();
    let grid = *predictor.grid();
    let mut eval = Evaluation::new(&object.name, policies.to_vec());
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
        grid: &grid,
        noise: &a.pose_noise,
    };
    let done = draw.for_each(images, total, |cloud, case| -> Result<bool> {
        match predictor.predict(cloud, &case.cam_from_obj_init, case.seed) {
            Ok(p) => eval.add(&p.distribution, case.truth)?,
            Err(ModelError::TooFewPoints { .. } | ModelError::EmptyCrop { .. }) => {
                eval.add_without_distribution()
            }
            Err(e) => return Err(e.into()),
        }
        bar.inc(1);
        Ok(true)
    })?;
    bar.finish_and_clear();
    let ms = started.elapsed().as_secs_f64() * 1e3 / done.max(1) as f64;
    Ok((eval, ms))
}
