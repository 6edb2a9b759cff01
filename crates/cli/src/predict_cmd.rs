//! `opde predict`: one distribution and decision per initial pose, as a table, JSON and plots.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use opde_api::report::PoseReport;
use opde_api::{Model, PredictReport, RuleChoice, Scene};
use opde_data::intrinsics::{check_depth_scale, read_intrinsics};
use opde_data::{DepthOptions, read_poses};
use opde_eval::{Outcome, plot_distribution};
use opde_model::device_by_name;

use crate::args::{PolicyArgs, PredictArgs};
use crate::out::outln;

/// Validated settings.
struct Settings {
    model: PathBuf,
    scene: SceneSource,
    poses: PathBuf,
    image: Option<u32>,
    rule: RuleChoice,
    plot: Option<PathBuf>,
    json: bool,
    timings: bool,
    device: String,
    seed: u64,
}

enum SceneSource {
    Cloud { path: PathBuf, depth: DepthOptions },
    Bop { dir: PathBuf, image: u32 },
}

/// The rule options as the library names a rule.
pub fn rule_choice(a: &PolicyArgs) -> RuleChoice {
    RuleChoice {
        policy: a.policy.clone(),
        window_deg: a.window_deg,
        tau: a.tau,
    }
}

/// Checks the rule's name, τ and window before any file is read (against the 1° grid; the
/// model's own grid is checked once it is loaded).
pub fn check_policy(a: &PolicyArgs) -> Result<()> {
    rule_choice(a).check(&opde_geom::CandidateGrid::default())?;
    Ok(())
}

impl Settings {
    fn from_args(a: PredictArgs) -> Result<Self> {
        let scene = match (a.cloud, a.bop) {
            (Some(path), None) => {
                if let Some(s) = a.depth_scale {
                    check_depth_scale(s).map_err(|m| anyhow::anyhow!("--depth-scale: {m}"))?;
                }
                let camera = a.intrinsics.as_deref().map(read_intrinsics).transpose()?;
                SceneSource::Cloud {
                    path,
                    depth: DepthOptions {
                        camera,
                        depth_scale: a.depth_scale,
                    },
                }
            }
            (None, Some(dir)) => SceneSource::Bop {
                dir,
                image: a.image.context("--bop needs --image ID")?,
            },
            _ => bail!("give the scene as --cloud FILE or as --bop SCENE_DIR --image ID"),
        };
        check_policy(&a.policy)?;
        Ok(Self {
            rule: rule_choice(&a.policy),
            model: a.model,
            scene,
            poses: a.poses,
            image: a.image,
            plot: a.plot,
            json: a.json,
            timings: a.timings,
            device: a.device,
            seed: a.seed,
        })
    }
}

/// Loads a model folder for a command, with a note on stderr where its evidence table is
/// rebuilt at every load.
pub fn load_model(dir: &Path, device: &str) -> Result<Model> {
    let model = Model::load(dir, &device_by_name(device)?)?;
    if let Some(note) = model.table_note() {
        eprintln!("note: {note}");
    }
    Ok(model)
}

/// Reads the scene cloud (camera frame, mm), checked for units.
fn load_scene(source: &SceneSource) -> Result<Scene> {
    match source {
        SceneSource::Cloud { path, depth } => {
            let scene = Scene::read(path, depth)?;
            if scene.bad_normals > 0 {
                eprintln!(
                    "warning: {}: {} normals are zero or not finite; all normals are re-estimated from the points",
                    path.display(),
                    scene.bad_normals
                );
            }
            Ok(scene)
        }
        SceneSource::Bop { dir, image } => Ok(Scene::read_bop(dir, *image)?),
    }
}

/// `out.png` → `out-003.png` when there are several poses.
pub fn numbered(path: &Path, i: usize, many: bool) -> PathBuf {
    if !many {
        return path.to_path_buf();
    }
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("plot");
    let ext = path.extension().and_then(|s| s.to_str()).unwrap_or("png");
    path.with_file_name(format!("{stem}-{i:03}.{ext}"))
}

pub fn run(a: PredictArgs) -> Result<()> {
    let s = Settings::from_args(a)?;
    let model = load_model(&s.model, &s.device)?;
    if let SceneSource::Bop { dir, .. } = &s.scene {
        model.check_bop_scene(dir)?;
    }
    let t_load = Instant::now();
    // Indexed once (part of the load): every pose is cropped from it.
    let scene = load_scene(&s.scene)?;
    let load = t_load.elapsed();
    let poses = read_poses(&s.poses, s.image)?;
    model
        .check_poses(&poses)
        .with_context(|| s.poses.display().to_string())?;
    let rule = model.rule(&s.rule)?;
    let label = rule.label();
    let inits: Vec<_> = poses.iter().map(|p| p.cam_from_obj).collect();
    let results = model.predict(&scene, &inits, &rule, s.seed)?;
    let mut report = PredictReport::new(&model, rule, &results, Some(load), s.timings);
    if let Some(path) = &s.plot {
        let many = results.len() > 1;
        for (i, (r, p)) in results.iter().zip(&mut report.poses).enumerate() {
            if let (Ok(scored), Some(json)) = (&r.scored, &mut p.result) {
                let path = numbered(path, i, many);
                plot_distribution(&path, scored.distribution(), &scored.outcome, &label)?;
                json.plot = Some(path);
            }
        }
    }
    if s.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report, model.grid());
    }
    Ok(())
}

fn print_table(r: &PredictReport, grid: &opde_geom::CandidateGrid) {
    outln!(
        "model {} ({}; {})\n{}\nrule {}",
        r.model.display(),
        r.object,
        r.calibration,
        r.scoring,
        r.rule.describe()
    );
    outln!(
        "{:>4}  {:>7}  {:>18}  {:>24}  decision",
        "pose",
        "points",
        "reflection",
        "best window"
    );
    for p in &r.poses {
        print_pose(p, grid);
    }
    if let Some(load) = r.load_ms {
        outln!("load (read the scene): {load:.1} ms");
    }
}

fn print_pose(p: &PoseReport, grid: &opde_geom::CandidateGrid) {
    let Some(res) = &p.result else {
        outln!(
            "{:>4}  {:>7}  {:>18}  {:>24}  no decision: {}",
            p.pose,
            "-",
            "-",
            "-",
            p.no_decision.as_deref().unwrap_or("")
        );
        return;
    };
    let [m0, m1] = res.reflection_mass;
    let (refl, mass) = if m1 > m0 { (1, m1) } else { (0, m0) };
    let w = &res.best_window;
    let centre = w.centre_deg(grid);
    let decision = match &res.outcome {
        Outcome::Certain(_) => "act".to_string(),
        Outcome::Uncertain { reason, .. } => format!("re-orient ({reason})"),
    };
    outln!(
        "{:>4}  {:>7}  {:>18}  {:>24}  {decision}",
        p.pose,
        res.points_in_crop,
        format!("{refl} ({:.1} %)", mass * 100.0),
        format!(
            "r{} {centre:.0}°±{:.1}° {:.1} %",
            w.reflection,
            res.best_window_deg / 2.0,
            w.mass * 100.0
        ),
    );
    if let Some(plot) = &res.plot {
        outln!("      plot: {}", plot.display());
    }
    if let Some(t) = &res.times_ms {
        outln!(
            "      ms: crop + normals {:.1}, axis refinement {:.1}, encoder {:.1}, nearest neighbours {:.1}, aggregator {:.1}, head {:.1}, geometric evidence {:.1}",
            t.crop_normals,
            t.axis_refinement,
            t.encoder,
            t.nearest_neighbours,
            t.aggregator,
            t.head,
            t.geometric_evidence
        );
    }
}
