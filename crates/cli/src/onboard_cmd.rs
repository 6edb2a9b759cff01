//! `opde onboard MESH --out DIR`: a user's part from its mesh to a calibrated, certified,
//! evaluated model in one command. Each stage is the opde command it names (run in this process,
//! listed in the report so a user can rerun any of them); `DIR/onboard.json` records the settings
//! and the finished stages, so rerunning the same command continues where it stopped.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Parser;
use opde_model::{ModelMeta, not_certified_reason};
use serde::{Deserialize, Serialize};

use crate::args::{Cli, OnboardArgs};
use crate::out::outln;

const STATE_FILE: &str = "onboard.json";
/// Seconds per training step of the `cpu` config at 128 candidates on this 2-vCPU machine (5.9
/// steps/s measured in an onboarding run), to plan the cosine decay over the budget.
const SECONDS_PER_STEP: f64 = 0.17;
/// Seed offset of the fresh test scenes.
const TEST_SEED_OFFSET: u64 = 1000;

/// What `onboard.json` holds.
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct State {
    settings: Settings,
    done: Vec<String>,
}

/// The settings a folder was onboarded with (a rerun must give the same).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
struct Settings {
    mesh: String,
    minutes: f64,
    scenes: u32,
    val_scenes: u32,
    cal_scenes: u32,
    test_scenes: u32,
    rules: Vec<String>,
    target: f64,
    axis: String,
    cue_keypoints: usize,
    scale: f32,
    seed: u64,
}

impl Settings {
    fn from_args(a: &OnboardArgs) -> Result<Self> {
        if !(a.minutes.is_finite() && (0.1..=10_000.0).contains(&a.minutes)) {
            bail!("--minutes must be within 0.1..=10000, got {}", a.minutes);
        }
        if a.scenes == 0 || a.val_scenes == 0 || a.cal_scenes == 0 || a.test_scenes == 0 {
            bail!("--scenes, --val-scenes, --cal-scenes and --test-scenes must each be at least 1");
        }
        Ok(Self {
            mesh: a.mesh.clone(),
            minutes: a.minutes,
            scenes: a.scenes,
            val_scenes: a.val_scenes,
            cal_scenes: a.cal_scenes,
            test_scenes: a.test_scenes,
            rules: a.rules.clone(),
            target: a.target,
            axis: a.axis.clone(),
            cue_keypoints: a.cue_keypoints,
            scale: a.scale,
            seed: a.seed,
        })
    }
}

/// One stage: its name, what it does, and the opde command line it runs.
struct Stage {
    name: &'static str,
    what: String,
    argv: Vec<String>,
}

fn argv(parts: &[&dyn std::fmt::Display]) -> Vec<String> {
    parts.iter().map(|p| p.to_string()).collect()
}

fn stages(s: &Settings, dir: &Path, train_resume: Option<f64>) -> Vec<Stage> {
    let d = |p: &str| dir.join(p).display().to_string();
    let rules = s.rules.join(",");
    let also: Vec<String> = s
        .rules
        .iter()
        .filter(|r| *r != "reflection" && *r != "pose")
        .flat_map(|r| ["--also".to_string(), r.clone()])
        .collect();
    let mut train = argv(&[
        &"train",
        &"--data",
        &d("data"),
        &"--out",
        &d("run"),
        &"--seed",
        &s.seed,
        &"--lr",
        &"1e-3",
        &"--warmup",
        &"200",
        &"--decay-steps",
        &((s.minutes * 60.0 / SECONDS_PER_STEP).round() as u64),
        &"--candidates",
        &"128",
    ]);
    match train_resume {
        Some(left) => train.extend(argv(&[&"--resume", &"--minutes", &format!("{left:.3}")])),
        None => train.extend(argv(&[&"--minutes", &s.minutes])),
    }
    let mut eval = argv(&[
        &"eval",
        &"--model",
        &d("model"),
        &"--data",
        &d("test-data"),
        &"--report",
        &d("test-report.md"),
        &"--dump-wrong",
        &d("wrong"),
    ]);
    eval.extend(also);
    vec![
        Stage {
            name: "object",
            what: "find the symmetry axis, radius and keypoints".into(),
            argv: argv(&[
                &"object",
                &s.mesh,
                &"--out",
                &d("object.json"),
                &"--axis",
                &s.axis,
                &"--cue-keypoints",
                &s.cue_keypoints,
                &"--scale",
                &s.scale,
            ]),
        },
        Stage {
            name: "synth",
            what: format!(
                "{} train, {} val and {} cal scenes",
                s.scenes, s.val_scenes, s.cal_scenes
            ),
            argv: argv(&[
                &"synth",
                &"--object",
                &d("object.json"),
                &"--scenes",
                &s.scenes,
                &"--test-fraction",
                &0,
                &"--val-scenes",
                &s.val_scenes,
                &"--cal-scenes",
                &s.cal_scenes,
                &"--seed",
                &s.seed,
                &"--out",
                &d("data"),
            ]),
        },
        Stage {
            name: "train",
            what: format!("{} minutes of training", s.minutes),
            argv: train,
        },
        Stage {
            name: "calibrate",
            what: format!(
                "temperatures on val, thresholds certified on cal ({rules}, precision ≥ {} %)",
                s.target * 100.0
            ),
            argv: argv(&[
                &"calibrate",
                &"--model",
                &d("model"),
                &"--data",
                &d("data"),
                &"--rules",
                &rules,
                &"--target",
                &s.target,
                &"--seed",
                &s.seed,
            ]),
        },
        Stage {
            name: "test-data",
            what: format!(
                "{} fresh test scenes (seed {})",
                s.test_scenes,
                s.seed + TEST_SEED_OFFSET
            ),
            argv: argv(&[
                &"synth",
                &"--object",
                &d("object.json"),
                &"--scenes",
                &s.test_scenes,
                &"--test-fraction",
                &1,
                &"--seed",
                &(s.seed + TEST_SEED_OFFSET),
                &"--out",
                &d("test-data"),
            ]),
        },
        Stage {
            name: "eval",
            what: "coverage and precision on the fresh test scenes, at the certified thresholds"
                .into(),
            argv: eval,
        },
    ]
}

fn read_state(path: &Path) -> Result<Option<State>> {
    match std::fs::read(path) {
        Ok(bytes) => Ok(Some(serde_json::from_slice(&bytes).with_context(|| {
            format!("{}: not an opde onboard state file", path.display())
        })?)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("{}: cannot read", path.display())),
    }
}

fn write_state(path: &Path, state: &State) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(state)? + "\n")
        .with_context(|| format!("{}: cannot write", path.display()))
}

/// A number in one of the run's `last/` checkpoint files (`None` without a checkpoint).
fn checkpoint_number(run: &Path, file: &str, key: &str) -> Option<serde_json::Value> {
    let bytes = std::fs::read(run.join("last").join(file)).ok()?;
    serde_json::from_slice::<serde_json::Value>(&bytes)
        .ok()?
        .get(key)
        .cloned()
}

/// Seconds the run in `run/` has trained so far (0 without a checkpoint).
fn trained_seconds(run: &Path) -> f64 {
    checkpoint_number(run, opde_model::train::run::TIMING_FILE, "elapsed_s")
        .and_then(|v| v.as_f64())
        .unwrap_or(0.0)
}

/// Steps the run in `run/` has taken (0 without a checkpoint).
fn trained_steps(run: &Path) -> u64 {
    checkpoint_number(run, "state.json", "step")
        .and_then(|v| v.as_u64())
        .unwrap_or(0)
}

/// A training session's deadline is checked between steps: this much short of the budget still
/// counts as done.
const BUDGET_SLACK_S: f64 = 30.0;

pub fn run(a: OnboardArgs) -> Result<()> {
    let settings = Settings::from_args(&a)?;
    let dir = a.out.clone();
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("{}: cannot create the folder", dir.display()))?;
    let state_path = dir.join(STATE_FILE);
    let mut state = match read_state(&state_path)? {
        Some(s) if s.settings != settings => bail!(
            "{} was onboarded with other settings ({}): rerun with those to continue, or use another --out",
            dir.display(),
            serde_json::to_string(&s.settings)?
        ),
        Some(s) => s,
        None => {
            if std::fs::read_dir(&dir)?.next().is_some() {
                bail!(
                    "{} is not empty and holds no {STATE_FILE}: pick an empty or new folder",
                    dir.display()
                );
            }
            State {
                settings: settings.clone(),
                done: Vec::new(),
            }
        }
    };
    write_state(&state_path, &state)?;
    let run_dir = dir.join("run");
    let budget_s = settings.minutes * 60.0;
    let all = stages(&settings, &dir, None);
    let n = all.len();
    for (i, stage) in all.into_iter().enumerate() {
        let bar = format!("[{}{}]", "■".repeat(i + 1), "□".repeat(n - i - 1));
        if state.done.iter().any(|d| d == stage.name) {
            outln!("{bar} stage {}/{n} {}: done before", i + 1, stage.name);
            continue;
        }
        let stage = match stage.name {
            // Continue an interrupted training for what is left of its budget.
            "train" if run_dir.join("last").exists() => {
                let left = (budget_s - trained_seconds(&run_dir)) / 60.0;
                stages(&settings, &dir, Some(left.max(0.01)))
                    .into_iter()
                    .nth(i)
                    .expect("the same stages")
            }
            // An interrupted dataset is regenerated whole (synth is deterministic).
            "synth" => {
                remove(&dir.join("data"))?;
                stage
            }
            "test-data" => {
                remove(&dir.join("test-data"))?;
                stage
            }
            "calibrate" => {
                remove(&dir.join("model"))?;
                copy_dir(&run_dir.join("best"), &dir.join("model"))?;
                stage
            }
            _ => stage,
        };
        outln!(
            "{bar} stage {}/{n} {}: {}\n  $ opde {}",
            i + 1,
            stage.name,
            stage.what,
            stage.argv.join(" ")
        );
        let cli = Cli::try_parse_from(std::iter::once("opde".to_string()).chain(stage.argv))
            .context("an onboarding stage's command line")?;
        crate::dispatch(cli.command).with_context(|| format!("stage {}", stage.name))?;
        if stage.name == "train" && trained_seconds(&run_dir) < budget_s - BUDGET_SLACK_S {
            bail!(
                "training stopped after {:.1} of {} minutes: rerun the same opde onboard command to continue",
                trained_seconds(&run_dir) / 60.0,
                settings.minutes
            );
        }
        state.done.push(stage.name.to_string());
        write_state(&state_path, &state)?;
    }
    let report = write_report(&dir, &settings)?;
    outln!(
        "\nonboarded {}: model {}, report {}",
        settings.mesh,
        dir.join("model").display(),
        report.display()
    );
    Ok(())
}

fn remove(path: &Path) -> Result<()> {
    if path.exists() {
        std::fs::remove_dir_all(path)
            .with_context(|| format!("{}: cannot remove the unfinished folder", path.display()))?;
    }
    Ok(())
}

fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).with_context(|| format!("{}: cannot create", to.display()))?;
    for entry in std::fs::read_dir(from).with_context(|| {
        format!(
            "{}: the training left no best model (did it validate once?)",
            from.display()
        )
    })? {
        let path = entry?.path();
        if path.is_file() {
            let target = to.join(path.file_name().expect("a file name"));
            std::fs::copy(&path, &target).with_context(|| {
                format!("cannot copy {} to {}", path.display(), target.display())
            })?;
        }
    }
    Ok(())
}

/// `report.md`: what was made, the certificates, the test table and where the plots are.
fn write_report(dir: &Path, s: &Settings) -> Result<PathBuf> {
    let meta: ModelMeta = serde_json::from_slice(
        &std::fs::read(dir.join("model").join(opde_model::checkpoint::META_FILE))
            .context("the onboarded model's model.json")?,
    )?;
    let o = &meta.object;
    let mut r = format!(
        "# opde onboard: {}\n\nmesh `{}` (sha256 {}…), axis {:?}, radius {:.2} mm, revolution residual {:.2} mm, flip residual {:.2} mm, {} keypoints ({} on the cue)\n\n",
        o.name,
        s.mesh,
        &o.mesh.sha256[..12],
        o.axis_source,
        o.radius_mm,
        o.residuals.revolution_max_mm,
        o.residuals.reflection_max_mm,
        o.keypoints_obj.len(),
        o.cue_keypoints
    );
    r.push_str(&format!(
        "data: {} train, {} val, {} cal scenes (seed {}); {} fresh test scenes (seed {})\n\ntraining: {:.1} min, {} steps, `cpu` config, lr 1e-3 with 200 warm-up steps and cosine decay, 128 candidates\n\n",
        s.scenes,
        s.val_scenes,
        s.cal_scenes,
        s.seed,
        s.test_scenes,
        s.seed + TEST_SEED_OFFSET,
        trained_seconds(&dir.join("run")) / 60.0,
        trained_steps(&dir.join("run"))
    ));
    r.push_str(&format!("{}\n\n", meta.calibration_note()));
    if let Some(c) = &meta.certification {
        r.push_str(&format!(
            "## Certified thresholds (on {}; precision ≥ {:.1} % with {:.0} % confidence)\n\n| rule | τ | decisions | wrong | bound | scene bootstrap 5 % |\n|---|---|---|---|---|---|\n",
            c.data.describe(),
            c.target * 100.0,
            (1.0 - c.alpha) * 100.0
        ));
        for rule in &c.rules {
            let cert = &rule.certificate;
            match cert.threshold {
                Some(t) => r.push_str(&format!(
                    "| {} | {t:.4} | {} | {} | {:.2} % | {} |\n",
                    rule.rule,
                    cert.decisions,
                    cert.errors,
                    100.0 * cert.precision_lower_bound,
                    rule.bootstrap
                        .map_or("–".into(), |b| format!("{:.2} %", 100.0 * b.bound_p05))
                )),
                None => r.push_str(&format!(
                    "| {} | not certified: decides nothing | – | – | – | {} |\n",
                    rule.rule,
                    not_certified_reason(rule, None)
                )),
            }
        }
        r.push('\n');
    }
    let test = std::fs::read_to_string(dir.join("test-report.md")).unwrap_or_default();
    r.push_str("## On the fresh test scenes\n\n");
    r.push_str(test.trim_start_matches("# opde eval\n\n"));
    let wrong = std::fs::read_dir(dir.join("wrong"))
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
                .count()
        })
        .unwrap_or(0);
    r.push_str(&format!(
        "\n## Plots\n\n- `model/reliability.png`: reliability before and after the temperatures, on cal\n- `run/loss.png`: the training and validation loss\n- `wrong/`: {wrong} wrong certain decisions on test (Fig. 1 plot, crop, case each)\n"
    ));
    let path = dir.join("report.md");
    std::fs::write(&path, r).with_context(|| format!("{}: cannot write", path.display()))?;
    Ok(path)
}
