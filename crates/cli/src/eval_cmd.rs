//! `opde eval`: coverage and precision of a model on a BOP split, the paper's Table I, with the
//! model's certified thresholds (or `--tau`), each precision with its 95 % interval and the count
//! of wrong certain decisions; `--dump-wrong` writes what a person needs to see why.

use anyhow::Result;
use opde_api::shift::{Shift, ShiftSettings, run_shifts};
use opde_api::{EvalReport, EvalSettings, Model, evaluate};

use crate::args::EvalArgs;
use crate::out::outln;
use crate::predict_cmd::load_model;

fn settings(a: &EvalArgs) -> EvalSettings {
    EvalSettings {
        data: a.data.clone(),
        split: a.split.clone(),
        obj_id: a.obj_id,
        min_visib: a.min_visib,
        poses_per_instance: a.poses_per_instance,
        limit: a.limit,
        rule: opde_api::RuleChoice {
            policy: "pose".into(),
            window_deg: a.window_deg,
            tau: a.tau,
        },
        also: a.also.clone(),
        pose_noise: a.pose_noise,
        seed: a.seed,
        by_view: a.by_view,
        tau_sweep: a.tau_sweep,
        dump_wrong: a.dump_wrong.clone(),
    }
}

/// [`evaluate`] with a progress bar and the noise warning on stderr.
pub fn evaluate_with_bar(model: &Model, s: &EvalSettings) -> Result<EvalReport> {
    s.validate()?;
    let bar = crate::out::bar(
        0,
        "{spinner} eval [{bar:30}] {pos}/{len} instances, {per_sec}, ETA {eta}",
    )?;
    let report = evaluate(model, s, &crate::out::moves(&bar));
    bar.finish_and_clear();
    let report = report?;
    if let Some(w) = &report.noise_warning {
        eprintln!("warning: {w}");
    }
    Ok(report)
}

/// `opde eval --shift`: the suite's table (JSON: `{"shift": …}`).
fn shift(a: &EvalArgs, eval: EvalSettings, model: &Model) -> Result<()> {
    let mut s = ShiftSettings::new(eval, Shift::parse_list(&a.shift)?);
    s.cases_csv = a.cases_csv.clone();
    let bar = crate::out::bar(
        0,
        "{spinner} shift suite [{bar:30}] {pos}/{len} cases, ETA {eta}",
    )?;
    let r = run_shifts(model, &s, &crate::out::moves(&bar));
    bar.finish_and_clear();
    let r = r?;
    match a.json {
        true => outln!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({"shift": r}))?
        ),
        false => crate::out::write_out(format_args!("{}", r.markdown())),
    }
    Ok(())
}

pub fn run(a: EvalArgs) -> Result<()> {
    let s = settings(&a);
    s.validate()?;
    let model = load_model(&a.model, &a.device)?;
    if !a.shift.is_empty() {
        return shift(&a, s, &model);
    }
    let r = evaluate_with_bar(&model, &s)?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&r.json(&s))?);
    } else {
        crate::out::write_out(format_args!("{}", r.printed(model.dir(), &s)));
    }
    if let Some(path) = &a.report {
        r.write_report(path, model.dir(), &s)?;
        if !a.json {
            outln!("report: {}", path.display());
        }
    }
    Ok(())
}
