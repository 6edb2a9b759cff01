//! Training a model for a budget: a run folder (`run.json`, `last/` with the optimiser state,
//! `best/`), the loss and validation logs (`loss.csv`, `timings.csv`, `validation.csv`,
//! `validation.md`), the loss curve, and a progress callback; resuming continues exactly.
//!
//! ```no_run
//! use std::sync::atomic::AtomicBool;
//! use opde_api::{TrainEvent, TrainSettings, train};
//! # fn main() -> Result<(), opde_api::ApiError> {
//! let mut s = TrainSettings::new("data/obj2".as_ref(), "run".as_ref());
//! s.minutes = Some(30.0);
//! let device = opde_model::device_by_name("cpu")?;
//! let summary = train(&s, &device, &AtomicBool::new(false), &mut |e| {
//!     if let TrainEvent::Checkpoint { step, validation_loss, .. } = e {
//!         println!("step {step}: validation loss {validation_loss:.3}");
//!     }
//! })?;
//! println!("{} steps, best validation loss {:?}", summary.step, summary.best_validation_loss);
//! # Ok(()) }
//! ```

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use opde_data::ObjectSpec;
use opde_data::bop::BopDataset;
use opde_eval::{Curve, plot_curves};
use opde_geom::PoseNoise;
use opde_model::checkpoint::META_FILE;
use opde_model::train::run::{
    RUN_FILE, RunInfo, RunState, ValidationSet, load_checkpoint, read_json, save_checkpoint,
    write_json,
};
use opde_model::train::{PoolSubject, TrainConfig, Trainer, build_pool};
use opde_model::{AxisRefiner, Device, ModelConfig, ModelMeta, save_model};
use opde_synth::object::SynthObject;

use crate::error::{ApiError, Result};

/// Seed offset of the validation cases' initial poses (independent of the training stream).
const VALIDATION_SEED: u64 = 0x005E_ED0F_7E57;
/// Noisy copies of each training image held in the pool (each costs the whole pool's memory again).
pub const MAX_VARIANTS: u32 = 32;
/// Initial poses refined per training view at most (each costs a fit when the pool is built).
pub const MAX_AXIS_DRAWS: u32 = 64;
/// Validation cases scored at each checkpoint (each scores the whole grid).
pub const MAX_VAL_CASES: usize = 100_000;

/// A training run's settings; the defaults are `opde train`'s.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSettings {
    pub data: PathBuf,
    pub out: PathBuf,
    /// The part to check the dataset's against: `builtin:NAME`, a mesh, or an object spec JSON
    /// (whose keypoints the run then uses).
    pub object: Option<String>,
    pub obj_id: Option<u32>,
    /// `cpu` or `paper`.
    pub config: String,
    pub no_offsets: bool,
    pub no_features: bool,
    pub refine_axis: bool,
    pub axis_draws: u32,
    pub key_width: Option<usize>,
    /// The candidate grid's step in degrees (default: the config's, 1°).
    pub grid_step_deg: Option<f32>,
    /// The budget: minutes of this session, or the run's total steps (at least one of them).
    pub minutes: Option<f64>,
    pub steps: Option<u64>,
    pub resume: bool,
    pub seed: u64,
    pub lr: f64,
    pub warmup: u64,
    pub decay_steps: u64,
    pub lr_floor: f64,
    pub batch: usize,
    pub candidates: usize,
    pub aux_weight: f32,
    pub near_negatives: Vec<u32>,
    pub pose_noise: PoseNoise,
    pub no_sampling_correction: bool,
    pub init_from: Option<PathBuf>,
    pub variants: u32,
    pub val_cases: usize,
    pub validate_every: u64,
    pub min_visib: f32,
    /// Recorded in `run.json`: the code the run was trained with.
    pub git_revision: String,
}

impl TrainSettings {
    pub fn new(data: &Path, out: &Path) -> Self {
        Self {
            data: data.to_path_buf(),
            out: out.to_path_buf(),
            object: None,
            obj_id: None,
            config: "cpu".into(),
            no_offsets: false,
            no_features: false,
            refine_axis: false,
            axis_draws: 8,
            key_width: None,
            grid_step_deg: None,
            minutes: None,
            steps: None,
            resume: false,
            seed: 1,
            lr: 1e-4,
            warmup: 0,
            decay_steps: 0,
            lr_floor: 0.1,
            batch: 1,
            candidates: 720,
            aux_weight: 0.0,
            near_negatives: vec![1, 2, 4, 8],
            pose_noise: PoseNoise::default(),
            no_sampling_correction: false,
            init_from: None,
            variants: 2,
            val_cases: 200,
            validate_every: 500,
            min_visib: 0.5,
            git_revision: "unknown".into(),
        }
    }
}

/// What a training reports as it goes.
#[derive(Debug, Clone, PartialEq)]
pub enum TrainEvent {
    /// Cropping (and refining) the training views.
    Pool {
        done: usize,
        total: usize,
        refining: bool,
    },
    /// The pool is built: views, noisy variants of each, validation cases.
    Ready {
        views: usize,
        variants: u32,
        validation_cases: usize,
        /// The step the run starts from (not 0 on resume).
        step: u64,
    },
    /// A step taken: its loss (a running mean), the loss of equal logits, the step rate.
    Step {
        step: u64,
        target: Option<u64>,
        loss: f32,
        uniform: f32,
        steps_per_s: f64,
    },
    /// A checkpoint: validation loss, reflection recall, `coverage/precision` of both rules.
    Checkpoint {
        step: u64,
        validation_loss: f64,
        reflection_recall: f64,
        reflection: String,
        pose: String,
        best: bool,
    },
    Warning(String),
}

/// How a training session ended.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    pub out: PathBuf,
    pub step: u64,
    /// Training wall time over every session of the run (seconds).
    pub elapsed_s: f64,
    pub best_validation_loss: Option<f64>,
    pub interrupted: bool,
}

/// The part given to check against the dataset's spec.
fn given_spec(source: &str) -> Result<ObjectSpec> {
    if source.ends_with(".json") {
        return Ok(ObjectSpec::read(Path::new(source))?);
    }
    Ok(SynthObject::load(source, 1)?.spec)
}

/// `val` when the dataset has one; else `test`, with a warning (old datasets).
fn validation_split(ds: &BopDataset, say: &mut (dyn FnMut(TrainEvent) + Send)) -> String {
    if ds.root.join("val").is_dir() {
        return "val".into();
    }
    say(TrainEvent::Warning(format!(
        "{} has no val/ split: validating on the first test instances, so picking the best checkpoint sees the test split (make one with opde synth --val-scenes N)",
        ds.root.display()
    )));
    "test".into()
}

fn new_run(
    s: &TrainSettings,
    ds: &BopDataset,
    say: &mut (dyn FnMut(TrainEvent) + Send),
) -> Result<RunInfo> {
    let bad = |m: String| Err(ApiError::Settings(m));
    // The options first: a bad number is refused before the dataset is read.
    let train = TrainConfig {
        lr: s.lr,
        warmup_steps: s.warmup,
        decay_steps: s.decay_steps,
        lr_floor: if s.decay_steps > 0 { s.lr_floor } else { 1.0 },
        batch: s.batch,
        candidates: s.candidates,
        seed: s.seed,
        aux_weight: s.aux_weight,
        correct_sampling: !s.no_sampling_correction,
        near_negatives: s.near_negatives.clone(),
        pose_noise: s.pose_noise,
        ..TrainConfig::default()
    };
    train.validate()?;
    if !(1..=MAX_VARIANTS).contains(&s.variants.max(1)) || s.val_cases > MAX_VAL_CASES {
        return bad(format!(
            "--variants ({}) must be at most {MAX_VARIANTS} and --val-cases ({}) at most {MAX_VAL_CASES}: each variant is another noisy copy of every training image in memory",
            s.variants, s.val_cases
        ));
    }
    if s.validate_every == 0 {
        return bad("--validate-every must be at least 1 step".into());
    }
    let (obj_id, mut spec) = ds.object(s.obj_id)?;
    if let Some(source) = &s.object {
        let given = given_spec(source)?;
        if given.mesh.sha256 != spec.mesh.sha256 {
            return bad(format!(
                "--object {source} is not the part of {} (object {obj_id}, {:?}): the meshes differ",
                s.data.display(),
                spec.name
            ));
        }
        if source.ends_with(".json") {
            // A spec of the same part, e.g. with keypoints on its cue: the run uses its keypoints.
            if given.obj_from_sym != spec.obj_from_sym || given.radius_mm != spec.radius_mm {
                return bad(format!(
                    "--object {source}: its symmetry frame or radius differs from the dataset's spec of the part; make it with the axis the dataset used (a built-in part: `opde object builtin:NAME`, its exact axis)"
                ));
            }
            spec = given;
        }
    }
    let model = match &s.init_from {
        // A fine-tune keeps the model's own network; refine_axis switches refinement on.
        Some(dir) => {
            let mut model = read_json::<ModelMeta>(&dir.join(META_FILE))
                .map_err(|e| {
                    ApiError::Settings(format!(
                        "--init-from {}: not a model folder: {e}",
                        dir.display()
                    ))
                })?
                .config;
            model.refine_axis |= s.refine_axis;
            model
        }
        None => {
            let mut model = ModelConfig::by_name(&s.config)?;
            model.use_offsets = !s.no_offsets;
            model.use_features = !s.no_features;
            model.refine_axis = s.refine_axis;
            if let Some(w) = s.key_width {
                model.key_width = w;
            }
            if let Some(step) = s.grid_step_deg {
                model.grid_step_deg = step;
            }
            model
        }
    };
    model.validate()?; // before the pool is built, not a minute later
    if s.no_offsets && s.no_features {
        return bad(
            "--no-offsets and --no-features together leave the head nothing to score".into(),
        );
    }
    if model.refine_axis && !(1..=MAX_AXIS_DRAWS).contains(&s.axis_draws) {
        return bad(format!(
            "--axis-draws must be 1 to {MAX_AXIS_DRAWS} (initial poses refined per view), got {}",
            s.axis_draws
        ));
    }
    // The part's revolution-invariant body from the dataset's mesh, kept in run.json and in
    // the model.
    let revolution_body = if model.refine_axis {
        let path = ds.model_path(obj_id);
        let mesh = opde_data::read_mesh(&path)?;
        let refiner = AxisRefiner::from_mesh(&mesh, &spec.frame())?;
        Some(refiner.profile())
    } else {
        None
    };
    let pool_axis_draws = if model.refine_axis { s.axis_draws } else { 0 };
    Ok(RunInfo {
        model,
        train,
        object: spec,
        obj_id,
        data: s.data.clone(),
        pool_variants: s.variants,
        pool_max_points: 0,
        min_visib: s.min_visib,
        validation_split: validation_split(ds, say),
        validation_cases: s.val_cases,
        git_revision: s.git_revision.clone(),
        init_from: s.init_from.clone(),
        pool_axis_draws,
        revolution_body,
    })
}

fn append(path: &Path, header: &str, line: &str) -> Result<()> {
    let fresh = !path.exists();
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| ApiError::write(path, e))?;
    if fresh {
        writeln!(f, "{header}").map_err(|e| ApiError::write(path, e))?;
    }
    writeln!(f, "{line}").map_err(|e| ApiError::write(path, e))?;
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

/// Trains as `s` says on `device` until the budget is spent or `stop` is set (then it saves a
/// checkpoint and returns); `say` hears every event.
pub fn train(
    s: &TrainSettings,
    device: &Device,
    stop: &AtomicBool,
    say: &mut (dyn FnMut(TrainEvent) + Send),
) -> Result<TrainSummary> {
    if s.steps.is_none() && s.minutes.is_none() {
        return Err(ApiError::settings(
            "give a budget: --steps S (total) or --minutes M (this session)",
        ));
    }
    let ds = BopDataset::new(&s.data);
    let run_file = s.out.join(RUN_FILE);
    let last = s.out.join("last");
    let mut info: RunInfo = if s.resume {
        read_json(&run_file).map_err(|e| {
            ApiError::Settings(format!(
                "--resume: {} is not a run folder: {e}",
                s.out.display()
            ))
        })?
    } else {
        if run_file.exists() {
            return Err(ApiError::Settings(format!(
                "{} already holds a run: pass --resume to continue it, or choose another --out",
                s.out.display()
            )));
        }
        new_run(s, &ds, say)?
    };
    info.pool_max_points = 4 * info.model.points;
    std::fs::create_dir_all(&s.out).map_err(|e| ApiError::write(&s.out, e))?;
    write_json(&run_file, &info)?;

    let refiner = info.refiner()?;
    let refining = info.model.refine_axis;
    let subject = PoolSubject {
        obj_id: info.obj_id,
        spec: &info.object,
        model: &info.model,
        refiner: refiner.as_ref(),
    };
    let pool = {
        let say = std::sync::Mutex::new(&mut *say);
        let progress = |done: usize, total: usize| {
            if let Ok(mut say) = say.lock() {
                say(TrainEvent::Pool {
                    done,
                    total,
                    refining,
                });
            }
        };
        build_pool(&ds, "train", subject, &info.pool(), &progress)?
    };
    if pool.is_empty() {
        return Err(ApiError::Settings(format!(
            "{}: the train split has no instance of object {} visible ≥ {}",
            s.data.display(),
            info.obj_id,
            info.min_visib
        )));
    }
    let val = ValidationSet::build(&ds, &info, info.train.seed ^ VALIDATION_SEED)?;
    let (mut trainer, mut state) = if s.resume {
        load_checkpoint(&last, &info, device)?
    } else {
        let mut t = Trainer::new(
            info.model.clone(),
            info.train.clone(),
            info.object.keypoints_obj.len(),
            device,
        )?;
        if let Some(dir) = &info.init_from {
            t.warm_start(dir, &info.object)?;
        }
        let state = RunState {
            step: 0,
            best_validation_loss: None,
            elapsed_s: 0.0,
        };
        (t, state)
    };
    say(TrainEvent::Ready {
        views: pool.len(),
        variants: info.pool_variants.max(1),
        validation_cases: val.cases.len(),
        step: trainer.step,
    });
    let target = s.steps;
    let deadline = s
        .minutes
        .map(|m| Instant::now() + std::time::Duration::from_secs_f64(m * 60.0));
    let session = Instant::now();
    let elapsed_before = state.elapsed_s;
    let mut ema: Option<f32> = None;
    let mut since_val = 0u64;
    // The loss of equal logits: over the whole grid with the sampling correction, else over
    // the candidates scored.
    let grid_len = info.model.grid()?.len();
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
        if done_steps || out_of_time || interrupted || since_val >= s.validate_every {
            state.step = trainer.step;
            state.elapsed_s = elapsed_before + session.elapsed().as_secs_f64();
            checkpoint(&s.out, &trainer, &info, &mut state, &val, device, say)?;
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
            &s.out.join("loss.csv"),
            "step,loss,lr",
            &format!(
                "{},{loss:.5},{:.3e}",
                trainer.step,
                info.train.lr_at(trainer.step - 1)
            ),
        )?;
        // Wall times apart from the losses, so that two runs of one seed write identical files.
        append(
            &s.out.join("timings.csv"),
            "step,step_s,elapsed_s",
            &format!(
                "{},{dt:.4},{:.1}",
                trainer.step,
                elapsed_before + session.elapsed().as_secs_f64()
            ),
        )?;
        say(TrainEvent::Step {
            step: trainer.step,
            target,
            loss: ema.unwrap_or(loss),
            uniform,
            steps_per_s: 1.0 / dt,
        });
    }
    Ok(TrainSummary {
        out: s.out.clone(),
        step: state.step,
        elapsed_s: state.elapsed_s,
        best_validation_loss: state.best_validation_loss,
        interrupted: stop.load(Ordering::SeqCst),
    })
}

/// Validates, writes the tables and curves, saves last/ and (if better) best/.
fn checkpoint(
    out: &Path,
    trainer: &Trainer,
    info: &RunInfo,
    state: &mut RunState,
    val: &ValidationSet,
    device: &Device,
    say: &mut (dyn FnMut(TrainEvent) + Send),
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
    say(TrainEvent::Checkpoint {
        step: state.step,
        validation_loss: val_loss,
        reflection_recall: eval.reflection_recall(),
        reflection: cell(0).replace(',', "/"),
        pose: cell(1).replace(',', "/"),
        best,
    });
    Ok(())
}

/// How far a run folder has trained: `(steps, seconds)` from its `last/` checkpoint, zero
/// without one.
pub fn trained(run: &Path) -> Result<(u64, f64)> {
    let last = run.join("last");
    if !last.join(opde_model::train::run::STATE_FILE).exists() {
        return Ok((0, 0.0));
    }
    let state = opde_model::train::run::read_state(&last)?;
    Ok((state.step, state.elapsed_s))
}
