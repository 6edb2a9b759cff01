//! `opde calibrate`: fits a model's two temperatures (revolution and reflection: temperature
//! scaling, `opde_eval::Temperatures`) on a held-out split and writes them into its
//! `model.json`; prints coverage and precision before and after.

use anyhow::{Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use opde_data::bop::BopDataset;
use opde_eval::{
    CalibrationCase, Evaluation, Policy, PoseDistribution, Temperatures, fit_temperatures,
    mean_nlls,
};
use opde_model::bop_views::{CaseDraw, split_views};
use opde_model::{Calibration, ModelError, Predictor, check_object, device_by_name};

use crate::args::CalibrateArgs;
use crate::out::outln;

pub fn run(a: CalibrateArgs) -> Result<()> {
    if a.split == "test" {
        eprintln!(
            "warning: calibrating on the test split makes its later coverage/precision optimistic: use a held-out split (opde synth --val-scenes N writes val/)"
        );
    }
    let policies = vec![
        Policy::from_name("reflection", a.tau, a.window_deg)?,
        Policy::from_name("pose", a.tau, a.window_deg)?,
    ];
    let device = device_by_name(&a.device)?;
    let predictor = Predictor::load(&a.model, &device)?;
    let ds = BopDataset::new(&a.data);
    let (obj_id, spec) = ds.object(predictor.meta().obj_id)?;
    check_object(predictor.meta(), &spec)?;
    let cases = held_out_cases(&predictor, &ds, obj_id, &a)?;
    if cases.is_empty() {
        bail!(
            "{}: no usable instance of object {obj_id} in split {:?}",
            a.data.display(),
            a.split
        );
    }
    let halves = 2;
    let plain = Temperatures::default();
    let t = fit_temperatures(&cases, halves)?;
    let (before, refl_before) = mean_nlls(&cases, halves, &plain);
    let (after, refl_after) = mean_nlls(&cases, halves, &t);
    let table = |t: &Temperatures| -> Result<Evaluation> {
        let mut eval = Evaluation::new(&spec.name, policies.clone());
        for c in &cases {
            let d = PoseDistribution::from_logits(*predictor.grid(), &t.apply(&c.logits, halves))?;
            let truth = predictor.grid().bin(c.truth).expect("index from the grid");
            eval.add(&d, truth)?;
        }
        Ok(eval)
    };
    outln!(
        "{} on {} split {:?}: {} cases\n",
        a.model.display(),
        a.data.display(),
        a.split,
        cases.len()
    );
    outln!(
        "uncalibrated: mean −ln p(true bin) {before:.3}, −ln p(true reflection) {refl_before:.3}\n\n{}",
        table(&plain)?.markdown()
    );
    outln!(
        "calibrated (revolution T = {:.3}, reflection T = {:.3}): mean −ln p(true bin) {after:.3}, −ln p(true reflection) {refl_after:.3}\n\n{}",
        t.revolution,
        t.reflection,
        table(&t)?.markdown()
    );
    if a.dry_run {
        outln!("--dry-run: {} left as it was", a.model.display());
        return Ok(());
    }
    let mut meta = predictor.meta().clone();
    meta.calibration = Some(Calibration {
        revolution_temperature: t.revolution,
        reflection_temperature: t.reflection,
        data: a.data.display().to_string(),
        split: a.split.clone(),
        cases: cases.len(),
        nll_before: before,
        nll_after: after,
        reflection_nll_before: refl_before,
        reflection_nll_after: refl_after,
    });
    meta.write(&a.model)?;
    outln!(
        "wrote the temperatures into {}/model.json",
        a.model.display()
    );
    Ok(())
}

/// The raw logits (whole grid) and true bin of every usable instance of the split, one seeded
/// initial pose each, as `opde eval` draws them.
fn held_out_cases(
    predictor: &Predictor,
    ds: &BopDataset,
    obj_id: u32,
    a: &CalibrateArgs,
) -> Result<Vec<CalibrationCase>> {
    let frame = predictor.meta().object.frame();
    let grid = *predictor.grid();
    let images = split_views(ds, &a.split, obj_id, a.min_visib)?;
    let total: usize = images.iter().map(|i| i.views.len()).sum();
    let total = a.limit.map_or(total, |l| l.min(total));
    let bar = ProgressBar::new(total as u64).with_style(
        ProgressStyle::with_template(
            "{spinner} scoring [{bar:30}] {pos}/{len} instances, ETA {eta}",
        )?
        .progress_chars("=> "),
    );
    let mut cases = Vec::with_capacity(total);
    let draw = CaseDraw {
        seed: a.seed,
        per_instance: 1,
        frame: &frame,
        grid: &grid,
        noise: &a.pose_noise,
    };
    draw.for_each(&images, total, |cloud, case| -> Result<bool> {
        bar.inc(1);
        match predictor.prepare(cloud, &case.cam_from_obj_init, case.seed) {
            Ok(x) => {
                let (logits, _) = predictor.logits(&x)?;
                cases.push(CalibrationCase::new(logits, grid.index(case.truth))?);
            }
            // Too few points to judge: the case is seen, and nothing is learnt from it.
            Err(ModelError::TooFewPoints { .. } | ModelError::EmptyCrop { .. }) => {}
            Err(e) => return Err(e.into()),
        }
        Ok(true)
    })?;
    bar.finish_and_clear();
    Ok(cases)
}
