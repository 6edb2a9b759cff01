//! `opde eval`: coverage and precision of a model on a BOP split, the paper's Table I, with the
//! model's certified thresholds (or `--tau`), each precision with its 95 % interval and the count
//! of wrong certain decisions; `--dump-wrong` writes what a person needs to see why.

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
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
    let bar = ProgressBar::new(0).with_style(
        ProgressStyle::with_template(
            "{spinner} eval [{bar:30}] {pos}/{len} instances, {per_sec}, ETA {eta}",
        )?
        .progress_chars("=> "),
    );
    let report = evaluate(model, s, &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    });
    bar.finish_and_clear();
    let report = report?;
    if let Some(w) = &report.noise_warning {
        eprintln!("warning: {w}");
    }
    Ok(report)
}

/// The table as `opde eval` prints it (and onboard's eval stage).
pub fn print(model: &Model, s: &EvalSettings, r: &EvalReport) {
    outln!(
        "{} on {} split {:?}, object {}: {} cases ({}), {:.0} ms each\n{}\n",
        model.dir().display(),
        s.data.display(),
        s.split,
        r.obj_id,
        r.cases,
        s.noise_words(),
        r.ms_per_case,
        r.header()
    );
    crate::out::write_out(format_args!("{}", r.eval.markdown()));
    if let Some(v) = &r.by_view {
        crate::out::write_out(format_args!("\n{}", v.markdown()));
    }
    if let Some(t) = &r.tau_sweep {
        crate::out::write_out(format_args!("\n{}", t.markdown()));
    }
    if let Some(dir) = &s.dump_wrong {
        outln!(
            "wrong certain decisions: {}, written to {} (plot, crop, case per decision)",
            r.dumped,
            dir.display()
        );
    }
}

/// Writes `--report`.
pub fn write_report(
    path: &std::path::Path,
    model: &Model,
    s: &EvalSettings,
    r: &EvalReport,
) -> Result<()> {
    std::fs::write(path, r.report_text(model.dir(), s))
        .map_err(|e| anyhow::anyhow!("{}: cannot write the report: {e}", path.display()))
}

pub fn run(a: EvalArgs) -> Result<()> {
    let s = settings(&a);
    s.validate()?;
    let model = load_model(&a.model, &a.device)?;
    let r = evaluate_with_bar(&model, &s)?;
    if a.json {
        let n = s.pose_noise;
        let out = serde_json::json!({
            "run": {"data": s.data, "split": s.split, "obj_id": r.obj_id, "seed": s.seed,
                "pose_noise": {"translation_mm": n.translation_mm, "tilt_deg": n.tilt_deg, "twist_deg": n.twist_deg}},
            "scoring": r.scoring,
            "rules": r.rules.iter().map(opde_eval::Rule::describe).collect::<Vec<_>>(),
            "rows": r.eval.rows(),
            "reflection_recall": r.eval.reflection_recall(),
            "mean_log_likelihood": r.eval.mean_log_likelihood(),
            "evaluation": r.eval,
            "ms_per_instance": r.ms_per_case,
            "by_view": r.by_view.as_ref().map(opde_api::evaluate::ByView::rows),
            "tau_sweep": r.tau_sweep.as_ref().map(opde_api::evaluate::TauSweep::markdown),
        });
        outln!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print(&model, &s, &r);
    }
    if let Some(path) = &a.report {
        write_report(path, &model, &s, &r)?;
        if !a.json {
            outln!("report: {}", path.display());
        }
    }
    Ok(())
}
