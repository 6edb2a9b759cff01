//! `opde train`: a run folder, a progress bar, checkpoints (last, best), the loss curve and the
//! validation table at each checkpoint; `--resume` continues exactly; Ctrl-C saves and stops.

use std::io::Write;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use opde_data::ObjectSpec;
use opde_data::bop::BopDataset;
use opde_eval::{Curve, plot_curves};
use opde_model::checkpoint::META_FILE;
use opde_model::train::run::{
    RUN_FILE, RunInfo, RunState, ValidationSet, load_checkpoint, read_json, save_checkpoint,
    write_json,
};
use opde_model::train::{PoolSubject, TrainConfig, Trainer, build_pool};
use opde_model::{AxisRefiner, ModelConfig, ModelMeta, device_by_name, save_model};
use opde_synth::object::SynthObject;

use crate::args::TrainArgs;
use crate::out::outln;

/// Seed offset of the validation cases' initial poses (independent of the training stream).
const VALIDATION_SEED: u64 = 0x005E_ED0F_7E57;
/// Without a terminal (a log file), a status line every this many steps.
const LOG_EVERY: u64 = 100;

/// The commit the binary was built from (build.rs), "-dirty" with uncommitted changes.
const GIT_REVISION: &str = env!("OPDE_GIT_REVISION");

/// The part given on the command line, to check against the dataset's spec.
fn given_spec(source: &str) -> Result<ObjectSpec> {
    if source.ends_with(".json") {
        return Ok(ObjectSpec::read(Path::new(source))?);
    }
    Ok(SynthObject::load(source, 1)?.spec)
}

/// `val` when the dataset has one; else `test`, with a warning (old datasets).
fn validation_split(ds: &BopDataset) -> String {
    if ds.root.join("val").is_dir() {
        return "val".into();
    }
    eprintln!(
        "warning: {} has no val/ split: validating on the first test instances, so picking the best checkpoint sees the test split (make one with opde synth --val-scenes N)",
        ds.root.display()
    );
    "test".into()
}

fn new_run(a: &TrainArgs, ds: &BopDataset) -> Result<RunInfo> {
    // The options first: a bad number is refused before the dataset is read.
    let train = TrainConfig {
        lr: a.lr,
        warmup_steps: a.warmup,
        decay_steps: a.decay_steps,
        lr_floor: if a.decay_steps > 0 { a.lr_floor } else { 1.0 },
        batch: a.batch,
        candidates: a.candidates,
        seed: a.seed,
        aux_weight: a.aux_weight,
        correct_sampling: !a.no_sampling_correction,
        near_negatives: a.near_negatives.clone(),
        pose_noise: a.pose_noise,
        ..TrainConfig::default()
    };
    train.validate()?;
    if !(1..=MAX_VARIANTS).contains(&a.variants.max(1)) || a.val_cases > MAX_VAL_CASES {
        bail!(
            "--variants ({}) must be at most {MAX_VARIANTS} and --val-cases ({}) at most {MAX_VAL_CASES}: each variant is another noisy copy of every training image in memory",
            a.variants,
            a.val_cases
        );
    }
    if a.validate_every == 0 {
        bail!("--validate-every must be at least 1 step");
    }
    let (obj_id, mut spec) = ds.object(a.obj_id)?;
    if let Some(source) = &a.object {
        let given = given_spec(source)?;
        if given.mesh.sha256 != spec.mesh.sha256 {
            bail!(
                "--object {source} is not the part of {} (object {obj_id}, {:?}): the meshes differ",
                a.data.display(),
                spec.name
            );
        }
        if source.ends_with(".json") {
            // A spec of the same part, e.g. with keypoints on its cue: the run uses its keypoints.
            if given.obj_from_sym != spec.obj_from_sym || given.radius_mm != spec.radius_mm {
                bail!(
                    "--object {source}: its symmetry frame or radius differs from the dataset's spec of the part; make it with the axis the dataset used (a built-in part: `opde object builtin:NAME`, its exact axis)"
                );
            }
            spec = given;
        }
    }
    let model = match &a.init_from {
        // A fine-tune keeps the model's own network; --refine-axis switches refinement on.
        Some(dir) => {
            let mut model = read_json::<ModelMeta>(&dir.join(META_FILE))
                .with_context(|| format!("--init-from {}: not a model folder", dir.display()))?
                .config;
            model.refine_axis |= a.refine_axis;
            model
        }
        None => {
            let mut model = ModelConfig::by_name(&a.config)?;
            model.use_offsets = !a.no_offsets;
            model.use_features = !a.no_features;
            model.refine_axis = a.refine_axis;
            if let Some(w) = a.key_width {
                model.key_width = w;
            }
            model
        }
    };
    model.validate()?; // before the pool is built, not a minute later
    if a.no_offsets && a.no_features {
        bail!("--no-offsets and --no-features together leave the head nothing to score");
    }
    if model.refine_axis && !(1..=MAX_AXIS_DRAWS).contains(&a.axis_draws) {
        bail!(
            "--axis-draws must be 1 to {MAX_AXIS_DRAWS} (initial poses refined per view), got {}",
            a.axis_draws
        );
    }
    // The part's revolution-invariant body from the dataset's mesh, kept in run.json and in
    // the model.
    let revolution_body = if model.refine_axis {
        let path = ds.model_path(obj_id);
        let mesh = opde_data::read_mesh(&path)?;
        let refiner = AxisRefiner::from_mesh(&mesh, &spec.frame())
            .with_context(|| format!("{}: the part's revolution-invariant body", path.display()))?;
        Some(refiner.profile())
    } else {
        None
    };
    let pool_axis_draws = if model.refine_axis { a.axis_draws } else { 0 };
    Ok(RunInfo {
        model,
        train,
        object: spec,
        obj_id,
        data: a.data.clone(),
        pool_variants: a.variants,
        pool_max_points: 0,
        min_visib: a.min_visib,
        validation_split: validation_split(ds),
        validation_cases: a.val_cases,
        git_revision: GIT_REVISION.into(),
        init_from: a.init_from.clone(),
        pool_axis_draws,
        revolution_body,
    })
}

/// Noisy copies of each training image held in the pool (each costs the whole pool's memory again).
const MAX_VARIANTS: u32 = 32;
/// Initial poses refined per training view at most (each costs a fit when the pool is built).
const MAX_AXIS_DRAWS: u32 = 64;
/// Validation cases scored at each checkpoint (each scores the whole grid).
const MAX_VAL_CASES: usize = 100_000;

fn append(path: &Path, header: &str, line: &str) -> Result<()> {
    let fresh = !path.exists();
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("{}: cannot open", path.display()))?;
    if fresh {
        writeln!(f, "{header}")?;
    }
    writeln!(f, "{line}")?;
    Ok(())
}

/// Reads back `step,value…` CSV columns for the plot.
fn read_column(path: &Path, col: usize) -> Vec<(f32, f32)> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .skip(1)
        .filter_map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            Some((v.first()?.parse().ok()?, v.get(col)?.parse().ok()?))
        })
        .collect()
}

/// A running mean over `window` points, for a readable training curve.
fn smooth(points: &[(f32, f32)], window: usize) -> Vec<(f32, f32)> {
    let w = window.max(1);
    points
        .chunks(w)
        .map(|c| {
            let n = c.len() as f32;
            (
                c.iter().map(|p| p.0).sum::<f32>() / n,
                c.iter().map(|p| p.1).sum::<f32>() / n,
            )
        })
        .collect()
}

fn plot_loss(out: &Path) -> Result<()> {
    let train = read_column(&out.join("loss.csv"), 1);
    let val = read_column(&out.join("validation.csv"), 1);
    let window = (train.len() / 200).max(1);
    plot_curves(
        &out.join("loss.png"),
        "opde train: InfoNCE loss",
        "loss (nats)",
        &[
            Curve {
                name: format!("training (mean of {window} steps, sub-sampled candidates)"),
                points: smooth(&train, window),
            },
            Curve {
                name: "validation (whole grid)".into(),
                points: val,
            },
        ],
    )?;
    Ok(())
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
    let device = device_by_name(&a.device)?;
    let ds = BopDataset::new(&a.data);
    let run_file = a.out.join(RUN_FILE);
    let last = a.out.join("last");
    let mut info: RunInfo = if a.resume {
        read_json(&run_file)
            .with_context(|| format!("--resume: {} is not a run folder", a.out.display()))?
    } else {
        if run_file.exists() {
            bail!(
                "{} already holds a run: pass --resume to continue it, or choose another --out",
                a.out.display()
            );
        }
        new_run(&a, &ds)?
    };
    info.pool_max_points = 4 * info.model.points;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("{}: cannot create the run folder", a.out.display()))?;
    write_json(&run_file, &info)?;

    let bar = ProgressBar::new(1).with_style(ProgressStyle::with_template(
        "{spinner} {msg} [{bar:30}] {pos}/{len}",
    )?);
    bar.set_message(if info.model.refine_axis {
        "cropping training views, refining their axes"
    } else {
        "cropping training views"
    });
    let refiner = info.refiner()?;
    let progress = |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    };
    let subject = PoolSubject {
        obj_id: info.obj_id,
        spec: &info.object,
        model: &info.model,
        refiner: refiner.as_ref(),
    };
    let pool = build_pool(&ds, "train", subject, &info.pool(), &progress)?;
    bar.finish_and_clear();
    if pool.is_empty() {
        bail!(
            "{}: the train split has no instance of object {} visible ≥ {}",
            a.data.display(),
            info.obj_id,
            info.min_visib
        );
    }
    let val = ValidationSet::build(&ds, &info, info.train.seed ^ VALIDATION_SEED)?;
    eprintln!(
        "{} training views ({} variants), {} validation cases",
        pool.len(),
        info.pool_variants.max(1),
        val.cases.len()
    );

    let (mut trainer, mut state) = if a.resume {
        load_checkpoint(&last, &info, &device)?
    } else {
        let mut t = Trainer::new(
            info.model.clone(),
            info.train.clone(),
            info.object.keypoints_obj.len(),
            &device,
        )?;
        if let Some(dir) = &info.init_from {
            t.warm_start(dir, &info.object)
                .with_context(|| format!("--init-from {}", dir.display()))?;
        }
        let s = RunState {
            step: 0,
            best_validation_loss: None,
            elapsed_s: 0.0,
        };
        (t, s)
    };

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        // A second Ctrl-C while saving falls through to the default (the handler is set once).
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let target = a.steps;
    let deadline = a
        .minutes
        .map(|m| Instant::now() + std::time::Duration::from_secs_f64(m * 60.0));
    if target.is_none() && deadline.is_none() {
        bail!("give a budget: --steps S (total) or --minutes M (this session)");
    }
    let bar = ProgressBar::new(target.unwrap_or(0).max(trainer.step));
    bar.set_style(ProgressStyle::with_template(
        "{spinner} step {pos}{msg} [{elapsed_precise}, ETA {eta}]",
    )?);
    bar.set_position(trainer.step);
    let session = Instant::now();
    let elapsed_before = state.elapsed_s;
    let mut ema: Option<f32> = None;
    let mut since_val = 0u64;
    // The loss of equal logits: over the whole grid with the sampling correction, else over
    // the candidates scored.
    let grid_len = opde_geom::CandidateGrid::new(info.model.grid_step_deg)?.len();
    let uniform = if info.train.correct_sampling {
        grid_len as f32
    } else {
        info.train.candidates.min(grid_len) as f32
    }
    .ln();
    loop {
        let done_steps = target.is_some_and(|t| trainer.step >= t);
        let out_of_time = deadline.is_some_and(|d| Instant::now() >= d);
        let interrupted = stop.load(Ordering::SeqCst);
        if done_steps || out_of_time || interrupted || since_val >= a.validate_every {
            state.step = trainer.step;
            state.elapsed_s = elapsed_before + session.elapsed().as_secs_f64();
            checkpoint(&a.out, &trainer, &info, &mut state, &val, &device, &bar)?;
            since_val = 0;
            if done_steps || out_of_time || interrupted {
                break;
            }
        }
        let t0 = Instant::now();
        let loss = trainer.step(&pool, &info.object)?;
        let dt = t0.elapsed().as_secs_f64();
        ema = Some(ema.map_or(loss, |e| 0.98 * e + 0.02 * loss));
        since_val += 1;
        append(
            &a.out.join("loss.csv"),
            "step,loss,lr",
            &format!(
                "{},{loss:.5},{:.3e}",
                trainer.step,
                info.train.lr_at(trainer.step - 1)
            ),
        )?;
        // Wall times apart from the losses, so that two runs of one seed write identical files.
        append(
            &a.out.join("timings.csv"),
            "step,step_s,elapsed_s",
            &format!(
                "{},{dt:.4},{:.1}",
                trainer.step,
                elapsed_before + session.elapsed().as_secs_f64()
            ),
        )?;
        bar.set_position(trainer.step);
        if target.is_none() {
            bar.set_length(trainer.step);
        }
        let status = format!(
            ", loss {:.3} (uniform {uniform:.3}), {:.2} steps/s",
            ema.unwrap_or(loss),
            1.0 / dt
        );
        if bar.is_hidden() && trainer.step % LOG_EVERY == 0 {
            eprintln!("step {}{status}", trainer.step);
        }
        bar.set_message(status);
    }
    bar.finish_and_clear();
    let how = if stop.load(Ordering::SeqCst) {
        "interrupted; "
    } else {
        ""
    };
    outln!(
        "{how}run {} at step {}: {:.1} min of training in all; best validation loss {}; models in {}/last and {}/best",
        a.out.display(),
        state.step,
        state.elapsed_s / 60.0,
        state
            .best_validation_loss
            .map_or("–".into(), |v| format!("{v:.3}")),
        a.out.display(),
        a.out.display()
    );
    Ok(())
}

/// A line above the bar, or on stderr when the bar is hidden (output to a log file).
fn say(bar: &ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
}

/// Validates, writes the tables and curves, saves last/ and (if better) best/.
fn checkpoint(
    out: &Path,
    trainer: &Trainer,
    info: &RunInfo,
    state: &mut RunState,
    val: &ValidationSet,
    device: &opde_model::Device,
    bar: &ProgressBar,
) -> Result<()> {
    let net = trainer.inference_net();
    let (val_loss, eval) = val.score(&net, &info.object.name, opde_eval::DEFAULT_TAU, device)?;
    let rows = eval.rows();
    let cell = |i: usize| {
        rows.get(i).map_or(",".to_string(), |r| {
            format!(
                "{:.2},{}",
                r.coverage_pct,
                r.precision_pct.map_or(String::new(), |p| format!("{p:.2}"))
            )
        })
    };
    append(
        &out.join("validation.csv"),
        "step,val_loss,reflection_recall,reflection_coverage,reflection_precision,pose_coverage,pose_precision",
        &format!(
            "{},{val_loss:.5},{:.4},{},{}",
            state.step,
            eval.reflection_recall(),
            cell(0),
            cell(1)
        ),
    )?;
    append(
        &out.join("validation.md"),
        "# Validation at each checkpoint (whole grid, τ = 0.99, w = 15°)\n",
        &format!(
            "## step {}, validation loss {val_loss:.3}\n\n{}",
            state.step,
            eval.markdown()
        ),
    )?;
    let best = state.best_validation_loss.is_none_or(|b| val_loss < b);
    if best {
        state.best_validation_loss = Some(val_loss);
        save_model(&out.join("best"), &net, &info.meta())?;
    }
    save_checkpoint(&out.join("last"), trainer, info, state)?;
    plot_loss(out)?;
    say(
        bar,
        format!(
            "step {}: validation loss {val_loss:.3}, reflection recall {:.1} %, coverage/precision reflection {} pose {}{}",
            state.step,
            100.0 * eval.reflection_recall(),
            cell(0).replace(',', "/"),
            cell(1).replace(',', "/"),
            if best { " (best)" } else { "" }
        ),
    );
    Ok(())
}
