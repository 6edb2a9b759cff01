//! `opde calibrate`: fits a model's temperatures (and evidence weights) on a held-out split and
//! certifies each rule's threshold on `cal/` (`opde_api::calibrate`), then prints what it did.

use anyhow::Result;
use opde_api::calibrate::{EvidenceMode, ReflectionEvidence};
use opde_api::{CalibrateSettings, CalibrationRun, Model, calibrate};

use crate::args::{self, CalibrateArgs};
use crate::out::outln;
use crate::predict_cmd::load_model;

fn settings(a: &CalibrateArgs) -> CalibrateSettings {
    CalibrateSettings {
        data: a.data.clone(),
        split: a.split.clone(),
        cal_split: a.cal_split.clone(),
        keep_temperatures: a.keep_temperatures,
        evidence: a.evidence.map(|e| match e {
            args::EvidenceMode::None => EvidenceMode::None,
            args::EvidenceMode::With => EvidenceMode::With,
            args::EvidenceMode::Only => EvidenceMode::Only,
        }),
        reflection_evidence: match a.reflection_evidence {
            args::ReflectionEvidence::None => ReflectionEvidence::None,
            args::ReflectionEvidence::Fit => ReflectionEvidence::Fit,
        },
        target: a.target.all,
        rule_targets: a.target.rules.clone(),
        alpha: a.alpha,
        min_tau: a.min_tau,
        rules: a.rules.clone(),
        window_deg: a.window_deg,
        bootstrap: a.bootstrap,
        plot: a.plot.clone(),
        limit: a.limit,
        min_visib: a.min_visib,
        seed: a.seed,
        pose_noise: a.pose_noise,
        view_temperatures: a.view_temperatures,
        envelope: a.envelope.0,
        dry_run: a.dry_run,
    }
}

/// [`calibrate`] with a progress bar per split scored.
pub fn calibrate_with_bar(model: Model, s: &CalibrateSettings) -> Result<CalibrationRun> {
    let bar = crate::out::bar(
        0,
        "{spinner} scoring {msg} [{bar:30}] {pos}/{len} instances, ETA {eta}",
    )?;
    let run = calibrate(model, s, &|split, done, total| {
        if done <= 1 {
            bar.reset();
            bar.set_message(split.to_string());
        }
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    });
    bar.finish_and_clear();
    Ok(run?)
}

/// What a calibration did, as `opde calibrate` prints it (and onboard's calibrate stage).
pub fn print(dir: &std::path::Path, r: &CalibrationRun) {
    for w in &r.warnings {
        eprintln!("warning: {w}");
    }
    if let Some((summary, secs)) = &r.evidence_built {
        outln!("geometric evidence: {summary} (built in {secs:.2} s)\n");
    }
    if let Some(note) = &r.kept {
        outln!("{}: keeping its temperatures ({note})\n", dir.display());
    }
    if let Some(w) = &r.weights {
        outln!("{}", w.markdown());
    }
    if let Some(f) = &r.fit {
        let c = &f.calibration;
        outln!(
            "temperatures: {} on {} ({}), {} cases\n",
            dir.display(),
            f.split,
            f.data.describe(),
            f.cases
        );
        outln!(
            "uncalibrated: mean −ln p(true bin) {:.3}, −ln p(true reflection) {:.3}\n\n{}",
            c.nll_before,
            c.reflection_nll_before,
            f.before.markdown()
        );
        outln!(
            "calibrated (revolution T = {:.3}, reflection T = {:.3}): mean −ln p(true bin) {:.3}, −ln p(true reflection) {:.3}\n\n{}",
            f.temperatures.revolution,
            f.temperatures.reflection,
            c.nll_after,
            c.reflection_nll_after,
            f.after.markdown()
        );
    }
    if let Some(t) = &r.certification {
        outln!("{}", t.markdown());
    }
    if let Some(n) = &r.no_cal_split {
        for (i, line) in n.lines().iter().enumerate() {
            match i {
                0 => eprintln!("warning: {line}"),
                _ => eprintln!("{line}"),
            }
        }
    }
    if let Some(v) = &r.view_temperatures {
        crate::out::write_out(format_args!("{}", v.text));
    }
    for l in &r.reliability {
        outln!(
            "{} on {}: expected calibration error {:.3} before, {:.3} after ({} cases, {} bins)",
            l.task,
            r.reliability_split,
            l.before,
            l.after,
            l.cases,
            opde_eval::RELIABILITY_BINS
        );
    }
    if let Some(p) = &r.plot {
        outln!("reliability diagram: {}", p.display());
    }
    if r.written {
        outln!(
            "wrote the temperatures{} into {}/model.json",
            if r.meta.certification.is_some() {
                " and the certified thresholds"
            } else {
                ""
            },
            dir.display()
        );
    } else {
        outln!("--dry-run: {} left as it was", dir.display());
    }
}

pub fn run(a: CalibrateArgs) -> Result<()> {
    let s = settings(&a);
    s.validate()?;
    let model = load_model(&a.model, &a.device)?;
    let r = calibrate_with_bar(model, &s)?;
    print(&a.model, &r);
    Ok(())
}
