//! `opde train`: a run folder, a progress bar, checkpoints (last, best), the loss curve and the
//! validation table at each checkpoint; `--resume` continues exactly; Ctrl-C saves and stops.
//! The loop is `opde_api::train`.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use opde_api::geometry_model::{GeometryModelSettings, geometry_model};
use opde_api::{TrainEvent, TrainSettings, TrainSummary, train};
use opde_model::device_by_name;

use crate::args::TrainArgs;
use crate::out::outln;

/// Without a terminal (a log file), a status line every this many steps.
const LOG_EVERY: u64 = 100;

/// The commit the binary was built from (build.rs), "-dirty" with uncommitted changes.
pub const GIT_REVISION: &str = env!("OPDE_GIT_REVISION");

fn settings(a: &TrainArgs) -> TrainSettings {
    TrainSettings {
        data: a.data.clone(),
        out: a.out.clone(),
        object: a.object.clone(),
        obj_id: a.obj_id,
        config: a.config.clone(),
        no_offsets: a.no_offsets,
        no_features: a.no_features,
        refine_axis: a.refine_axis,
        axis_draws: a.axis_draws,
        key_width: a.key_width,
        grid_step_deg: None,
        minutes: a.minutes,
        steps: a.steps,
        resume: a.resume,
        seed: a.seed,
        lr: a.lr,
        warmup: a.warmup,
        decay_steps: a.decay_steps,
        lr_floor: a.lr_floor,
        batch: a.batch,
        candidates: a.candidates,
        aux_weight: a.aux_weight,
        near_negatives: a.near_negatives.clone(),
        pose_noise: a.pose_noise,
        no_sampling_correction: a.no_sampling_correction,
        init_from: a.init_from.clone(),
        variants: a.variants,
        val_cases: a.val_cases,
        validate_every: a.validate_every,
        min_visib: a.min_visib,
        git_revision: GIT_REVISION.into(),
    }
}

/// A line above the bar, or on stderr when the bar is hidden (output to a log file).
fn say(bar: &ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
}

/// [`train`] on the CPU (or `device`) with progress bars; Ctrl-C stops it after a checkpoint.
pub fn train_with_bars(s: &TrainSettings, device: &str) -> Result<TrainSummary> {
    let device = device_by_name(device)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // A second Ctrl-C while saving falls through to the default (the handler is set once).
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let pool_bar = ProgressBar::new(1).with_style(ProgressStyle::with_template(
        "{spinner} {msg} [{bar:30}] {pos}/{len}",
    )?);
    let bar = ProgressBar::new(0);
    bar.set_style(ProgressStyle::with_template(
        "{spinner} step {pos}{msg} [{elapsed_precise}, ETA {eta}]",
    )?);
    let mut on_event = |e: TrainEvent| match e {
        TrainEvent::Pool {
            done,
            total,
            refining,
        } => {
            pool_bar.set_message(if refining {
                "cropping training views, refining their axes"
            } else {
                "cropping training views"
            });
            pool_bar.set_length(total as u64);
            pool_bar.set_position(done as u64);
        }
        TrainEvent::Ready {
            views,
            variants,
            validation_cases,
            step,
        } => {
            pool_bar.finish_and_clear();
            eprintln!(
                "{views} training views ({variants} variants), {validation_cases} validation cases"
            );
            bar.set_length(s.steps.unwrap_or(0).max(step));
            bar.set_position(step);
        }
        TrainEvent::Step {
            step,
            target,
            loss,
            uniform,
            steps_per_s,
        } => {
            bar.set_position(step);
            if target.is_none() {
                bar.set_length(step);
            }
            let status =
                format!(", loss {loss:.3} (uniform {uniform:.3}), {steps_per_s:.2} steps/s");
            if bar.is_hidden() && step % LOG_EVERY == 0 {
                eprintln!("step {step}{status}");
            }
            bar.set_message(status);
        }
        TrainEvent::Checkpoint {
            step,
            validation_loss,
            reflection_recall,
            reflection,
            pose,
            best,
        } => say(
            &bar,
            format!(
                "step {step}: validation loss {validation_loss:.3}, reflection recall {:.1} %, coverage/precision reflection {reflection} pose {pose}{}",
                100.0 * reflection_recall,
                if best { " (best)" } else { "" }
            ),
        ),
        TrainEvent::Warning(w) => eprintln!("warning: {w}"),
    };
    let summary = train(s, &device, &stop, &mut on_event);
    pool_bar.finish_and_clear();
    bar.finish_and_clear();
    let summary = summary?;
    let how = if summary.interrupted {
        "interrupted; "
    } else {
        ""
    };
    let out = summary.out.display();
    outln!(
        "{how}run {out} at step {}: {:.1} min of training in all; best validation loss {}; models in {out}/last and {out}/best",
        summary.step,
        summary.elapsed_s / 60.0,
        summary
            .best_validation_loss
            .map_or("–".into(), |v| format!("{v:.3}")),
    );
    Ok(summary)
}

pub fn run(a: TrainArgs) -> Result<()> {
    if let Some(n) = a.threads {
        if n == 0 {
            bail!("--threads must be at least 1");
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .map_err(|e| anyhow::anyhow!("cannot set up {n} threads: {e}"))?;
    }
    if a.geometry_only {
        let mut s = GeometryModelSettings::new(&a.data, &a.out);
        (s.obj_id, s.config) = (a.obj_id, a.config.clone());
        let meta = geometry_model(&s)?;
        let (out, data) = (a.out.display(), a.data.display());
        let name = &meta.object.name;
        outln!(
            "{out}: {name} scored by its geometry alone; next: opde calibrate --model {out} --data {data}"
        );
        return Ok(());
    }
    train_with_bars(&settings(&a), &a.device)?;
    Ok(())
}
