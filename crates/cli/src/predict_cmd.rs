//! `opde predict`: one distribution and decision per initial pose, as a table, JSON and plots.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use opde_data::bop::{BopDataset, BopScene, depth_path};
use opde_data::depth::read_depth_png;
use opde_data::intrinsics::{check_depth_scale, read_intrinsics};
use opde_data::{DepthOptions, InitialPose, read_cloud, read_poses};
use opde_eval::{Outcome, Policy, Rule, plot_distribution};
use opde_geom::PointCloud;
use opde_geom::pose::pose_to_matrix;
use opde_model::{ModelMeta, StageTimes, check_object, device_by_name};
use serde::Serialize;

use crate::args::{PolicyArgs, PredictArgs};
use crate::out::outln;

/// Clouds spanning less than this (mm) are almost surely in metres.
const METRES_SUSPECT_BELOW_MM: f32 = 5.0;

/// Validated settings.
struct Settings {
    model: PathBuf,
    scene: SceneSource,
    poses: PathBuf,
    image: Option<u32>,
    policy: PolicyArgs,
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

/// Checks the rule's name, τ and window before any file is read.
pub fn check_policy(a: &PolicyArgs) -> Result<()> {
    let policy = Policy::from_name(
        &a.policy,
        a.tau.unwrap_or(opde_eval::DEFAULT_TAU),
        a.window_deg,
    )?;
    policy.validate(opde_geom::CandidateGrid::default().revolutions())?;
    Ok(())
}

/// The rules named (the options' own first) as the model decides them: its certified
/// thresholds, or `--tau`.
pub fn rules_of(a: &PolicyArgs, meta: &ModelMeta, also: &[&str]) -> Result<Vec<Rule>> {
    let mut labels = vec![a.policy.as_str()];
    labels.extend(also.iter().filter(|l| **l != a.policy));
    Ok(meta.rules(&labels, a.window_deg, a.tau)?)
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
            policy: a.policy,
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

/// Reads the scene cloud (camera frame, mm) and checks its units.
fn load_scene(source: &SceneSource) -> Result<PointCloud> {
    let cloud = match source {
        SceneSource::Cloud { path, depth } => {
            let loaded = read_cloud(path, depth)?;
            if loaded.bad_normals > 0 {
                eprintln!(
                    "warning: {}: {} normals are zero or not finite; all normals are re-estimated from the points",
                    path.display(),
                    loaded.bad_normals
                );
            }
            loaded.cloud
        }
        SceneSource::Bop { dir, image } => {
            let scene = BopScene::read(dir, false)?;
            let camera = scene.camera(dir, *image)?;
            let depth_file = depth_path(dir, *image);
            camera
                .cloud(&read_depth_png(&depth_file)?)
                .map_err(|m| anyhow::anyhow!("{}: {m}", depth_file.display()))?
        }
    };
    let diagonal = cloud.bounds().map_or(0.0, |b| b.diagonal());
    if diagonal == 0.0 {
        bail!(
            "all {} scene points lie at one place: there is no shape to judge (a stuck sensor or a damaged file?)",
            cloud.len()
        );
    }
    if diagonal < METRES_SUSPECT_BELOW_MM {
        bail!(
            "the scene spans only {diagonal:.4} units: opde expects millimetres; if the cloud is in metres, scale it by 1000"
        );
    }
    Ok(cloud)
}

#[derive(Serialize)]
struct PoseReport {
    pose: usize,
    cam_from_obj_init: [[f32; 4]; 4],
    #[serde(skip_serializing_if = "Option::is_none")]
    result: Option<PoseResult>,
    /// Why there is no distribution for this pose.
    #[serde(skip_serializing_if = "Option::is_none")]
    no_decision: Option<String>,
}

#[derive(Serialize)]
struct PoseResult {
    points_in_crop: usize,
    reflection_mass: [f32; 2],
    best_window: opde_eval::Window,
    best_window_deg: f32,
    outcome: Outcome,
    action: opde_eval::Action,
    /// The most likely candidate as a full pose.
    cam_from_obj_most_likely: [[f32; 4]; 4],
    times_ms: Option<Timings>,
    #[serde(skip_serializing_if = "Option::is_none")]
    plot: Option<PathBuf>,
    /// Index `r · 360 + a`: reflection r, revolution a degrees.
    probs: Vec<f32>,
}

#[derive(Serialize, Clone, Copy)]
struct Timings {
    crop_normals: f64,
    axis_refinement: f64,
    encoder: f64,
    nearest_neighbours: f64,
    aggregator: f64,
    head: f64,
    geometric_evidence: f64,
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

impl From<StageTimes> for Timings {
    fn from(t: StageTimes) -> Self {
        Self {
            crop_normals: ms(t.crop_normals),
            axis_refinement: ms(t.refine),
            encoder: ms(t.encoder),
            nearest_neighbours: ms(t.nearest),
            aggregator: ms(t.aggregator),
            head: ms(t.head),
            geometric_evidence: ms(t.evidence),
        }
    }
}

#[derive(Serialize)]
struct Report {
    model: PathBuf,
    object: String,
    calibration: String,
    scoring: String,
    rule: Rule,
    load_ms: Option<f64>,
    poses: Vec<PoseReport>,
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

/// A BOP scene of a dataset with opde's object specs (`models/opde_objects.json` two folders
/// up, as `opde synth` writes it) must hold the model's part: the model's obj_id there, or the
/// dataset's only object. A plain BOP dataset without the file is not checked.
fn check_dataset_object(scene_dir: &Path, meta: &ModelMeta) -> Result<()> {
    let Some(root) = scene_dir.parent().and_then(Path::parent) else {
        return Ok(());
    };
    let ds = BopDataset::new(root);
    if !ds.objects_path().exists() {
        return Ok(());
    }
    let (obj_id, spec) = ds.object(meta.obj_id)?;
    check_object(meta, &spec).with_context(|| {
        format!(
            "{}: object {obj_id} of this dataset is not the model's part",
            scene_dir.display()
        )
    })?;
    Ok(())
}

pub fn run(a: PredictArgs) -> Result<()> {
    let s = Settings::from_args(a)?;
    let device = device_by_name(&s.device)?;
    let predictor = crate::model_load::load_predictor(&s.model, &device)?;
    if let SceneSource::Bop { dir, .. } = &s.scene {
        check_dataset_object(dir, predictor.meta())?;
    }
    let t_load = Instant::now();
    // Indexed once (part of the load): every pose is cropped from it.
    let cloud = opde_geom::SceneCloud::new(load_scene(&s.scene)?);
    let load = t_load.elapsed();
    let poses: Vec<InitialPose> = read_poses(&s.poses, s.image)?;
    if let Some(id) = predictor.meta().obj_id
        && let Some(other) = poses.iter().filter_map(|p| p.obj_id).find(|&o| o != id)
    {
        bail!(
            "{}: a pose is for obj_id {other} but the model {} is for obj_id {id}: keep only this part's poses or use its model",
            s.poses.display(),
            s.model.display()
        );
    }
    let rule = rules_of(&s.policy, predictor.meta(), &[])?.remove(0);
    let label = rule.label();
    let many = poses.len() > 1;
    let mut reports = Vec::with_capacity(poses.len());
    for (i, p) in poses.iter().enumerate() {
        let init = p.cam_from_obj;
        let mut report = PoseReport {
            pose: i,
            cam_from_obj_init: pose_to_matrix(&init),
            result: None,
            no_decision: None,
        };
        match predictor.predict(&cloud, &init, s.seed) {
            Ok(pred) => {
                let d = &pred.distribution;
                let outcome = rule.decide(d)?;
                let plot = match &s.plot {
                    Some(path) => {
                        let path = numbered(path, i, many);
                        plot_distribution(&path, d, &outcome, &label)?;
                        Some(path)
                    }
                    None => None,
                };
                let window_deg = rule
                    .policy
                    .window_deg()
                    .unwrap_or(opde_eval::DEFAULT_WINDOW_DEG);
                report.result = Some(PoseResult {
                    points_in_crop: pred.points_in_crop,
                    reflection_mass: [d.reflection_mass(0), d.reflection_mass(1)],
                    best_window: d.best_window(window_deg),
                    best_window_deg: window_deg,
                    action: outcome.action(),
                    outcome,
                    cam_from_obj_most_likely: pose_to_matrix(
                        &pred.most_likely_pose(&predictor.meta().object.frame()),
                    ),
                    times_ms: s.timings.then(|| pred.times.into()),
                    plot,
                    probs: d.probs().to_vec(),
                });
            }
            // A pose the model cannot judge gets "no decision" with the reason, not a crash.
            Err(e) => report.no_decision = Some(e.to_string()),
        }
        reports.push(report);
    }
    let report = Report {
        model: s.model.clone(),
        object: predictor.meta().object.name.clone(),
        calibration: predictor.meta().calibration_note(),
        scoring: crate::eval_cmd::scoring_line(predictor.meta()),
        rule,
        load_ms: s.timings.then(|| ms(load)),
        poses: reports,
    };
    if s.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report, predictor.grid());
    }
    Ok(())
}

fn print_table(r: &Report, grid: &opde_geom::CandidateGrid) {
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
        match (&p.result, &p.no_decision) {
            (Some(res), _) => {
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
            (None, reason) => outln!(
                "{:>4}  {:>7}  {:>18}  {:>24}  no decision: {}",
                p.pose,
                "-",
                "-",
                "-",
                reason.as_deref().unwrap_or("")
            ),
        }
    }
    if let Some(load) = r.load_ms {
        outln!("load (read the scene): {load:.1} ms");
    }
}
