//! `opde demo`: a fresh simulated bin of object-2 seen by the simulated Zivid, initial poses as a
//! pose estimator would err (the ground truth with a random reflection and revolution plus the
//! paper's noise), the shipped model's distribution and decision for every visible part, checked
//! against the ground truth; a table, a summary and plots.

use std::time::Instant;

use anyhow::{Context, Result, bail};
use opde_data::bop::SceneCamera;
use opde_data::depth::DepthImage;
use opde_eval::{Evaluation, Outcome, Rule, Tally, plot_distribution};
use opde_geom::{PoseNoise, random_initial_pose};
use opde_model::bop_views::case_seed;
use opde_model::{check_object, device_by_name};
use opde_synth::bin::BinConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::dataset::{DEPTH_SCALE, MAX_PARTS_PER_SCENE};
use opde_synth::noise::NoiseConfig;
use opde_synth::object::SynthObject;
use opde_synth::preview::encode_labelled;
use opde_synth::scene::{SceneRecipe, make_scene};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::args::DemoArgs;
use crate::builtin::shipped_model;
use crate::out::outln;
use crate::predict_cmd::{check_policy, rules_of};

const PART: &str = "builtin:object-2";
const ACT_CORRECT: [u8; 3] = [40, 200, 60];
const ACT_WRONG: [u8; 3] = [230, 30, 30];
const REFLECTION_SURE: [u8; 3] = [60, 120, 240];
const REORIENT: [u8; 3] = [250, 190, 40];

struct Row {
    id: usize,
    visib: f32,
    judged: Option<Judged>,
}

struct Judged {
    reflection_mass: f32,
    window: String,
    outcome: Outcome,
    reflection_outcome: Outcome,
    correct: Option<bool>,
    reflection_correct: Option<bool>,
}

pub fn run(a: DemoArgs) -> Result<()> {
    let started = Instant::now();
    if !(1..=MAX_PARTS_PER_SCENE).contains(&a.instances) {
        bail!(
            "--instances must be within 1..={MAX_PARTS_PER_SCENE}, got {}",
            a.instances
        );
    }
    check_policy(&a.policy)?;
    let model = a.model.clone().unwrap_or_else(|| shipped_model("object-2"));
    let predictor = crate::model_load::load_predictor(&model, &device_by_name("cpu")?)
        .with_context(|| format!("the demo needs the shipped model {}", model.display()))?;
    let object = SynthObject::load(PART, 1)?;
    check_object(predictor.meta(), &object.spec)?;
    // The task's rule, then the reflection rule (the summary's two lines).
    let rules = rules_of(&a.policy, predictor.meta(), &["reflection"])?;
    let (policy, reflection) = (rules[0].clone(), rules[rules.len() - 1].clone());
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("{}: cannot create the output folder", a.out.display()))?;

    let camera = CameraConfig::zivid();
    let noise = NoiseConfig::default();
    let bin = BinConfig::default();
    let recipe = SceneRecipe {
        object: &object,
        distractor: None,
        instances: (a.instances, a.instances),
        distractors: (0, 0),
        bin: &bin,
        camera: &camera,
        noise: &noise,
        depth_scale: DEPTH_SCALE,
    };
    let scene = make_scene(&recipe, 0, &mut ChaCha8Rng::seed_from_u64(a.seed))?;
    let depth = DepthImage {
        width: camera.width,
        height: camera.height,
        data: scene.depth.clone(),
    };
    let cam = SceneCamera {
        cam_k: camera.intrinsics.cam_k(),
        depth_scale: DEPTH_SCALE,
        cam_r_w2c: None,
        cam_t_w2c: None,
    };
    // Indexed once: every part of the bin is cropped from it.
    let cloud = opde_geom::SceneCloud::new(cam.cloud(&depth).map_err(anyhow::Error::msg)?);
    outln!(
        "a bin of {} × {} (Zivid-like camera {}×{}, sensor noise on, seed {}): {} points; model {}, {}",
        a.instances,
        object.spec.name,
        camera.width,
        camera.height,
        a.seed,
        cloud.len(),
        model.display(),
        predictor.meta().calibration_note()
    );
    outln!("{}", crate::eval_cmd::scoring_line(predictor.meta()));

    let frame = object.spec.frame();
    let grid = *predictor.grid();
    let label = policy.label();
    let mut rows = Vec::new();
    // The summary's coverage and precision: the pose rule, then the reflection rule.
    for r in &rules {
        outln!("  {}", r.describe());
    }
    let mut eval =
        Evaluation::with_rules(&object.spec.name, vec![policy.clone(), reflection.clone()]);
    for (i, inst) in scene.instances.iter().enumerate() {
        let visib = inst.visib_fract();
        let mut row = Row {
            id: i + 1,
            visib,
            judged: None,
        };
        if visib >= a.min_visib {
            let seed = case_seed(a.seed, 0, 0, i, 0);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let gt = inst.cam_from_obj;
            let init = random_initial_pose(&gt, &frame, &PoseNoise::default(), &mut rng);
            // Too few points for a distribution counts as "not judged", like a hidden part.
            if let Ok(pred) = predictor.predict(&cloud, &init, seed) {
                let truth = pred.halves.ground_truth_bin(&grid, &gt, &frame);
                let d = &pred.distribution;
                eval.add(d, truth)?;
                let outcome = policy.decide(d)?;
                let reflection_outcome = reflection.decide(d)?;
                let plot = a.out.join(format!("part-{:02}.png", i + 1));
                plot_distribution(&plot, d, &outcome, &label)?;
                let w = d.best_window(a.policy.window_deg);
                row.judged = Some(Judged {
                    reflection_mass: d.reflection_mass(0).max(d.reflection_mass(1)),
                    window: format!(
                        "r{} {:.0}° {:.1} %",
                        w.reflection,
                        w.centre_deg(&grid),
                        w.mass * 100.0
                    ),
                    correct: outcome.is_correct(truth, grid.revolutions()),
                    reflection_correct: reflection_outcome.is_correct(truth, grid.revolutions()),
                    outcome,
                    reflection_outcome,
                });
            }
        }
        rows.push(row);
    }

    print_table(&rows, &label, a.policy.window_deg);
    let colour = |id: u16| {
        let row = rows.get((id as usize).checked_sub(1)?)?;
        let j = row.judged.as_ref()?;
        Some(match (j.correct, j.reflection_correct) {
            (Some(true), _) => ACT_CORRECT,
            (Some(false), _) | (None, Some(false)) => ACT_WRONG,
            (None, Some(true)) => REFLECTION_SURE,
            (None, None) => REORIENT,
        })
    };
    let image = a.out.join("scene.png");
    let png = encode_labelled(
        camera.width,
        camera.height,
        &scene.depth,
        &scene.clean.ids,
        colour,
    );
    std::fs::write(&image, png)
        .with_context(|| format!("{}: cannot write the scene image", image.display()))?;

    let (pose_tally, refl_tally) = (eval.tallies[0], eval.tallies[1]);
    let pct = |t: &Tally| {
        format!(
            "coverage {:.0} % ({} of {}), precision {}",
            100.0 * t.coverage(),
            t.decisions,
            t.instances,
            t.precision().map_or("– (no decision)".into(), |p| format!(
                "{:.0} %",
                100.0 * p
            ))
        )
    };
    outln!();
    let tau = |r: &Rule| {
        r.tau()
            .map_or("not certified".into(), |t| format!("τ = {t:.4}"))
    };
    outln!("{label} task ({}): {}", tau(&policy), pct(&pose_tally));
    outln!(
        "reflection task ({}): {}",
        tau(&reflection),
        pct(&refl_tally)
    );
    outln!(
        "plots: {}/part-NN.png (one per judged part); {} (green: act and right, red: a certain decision that is wrong, blue: re-orient but the reflection is sure and right, amber: re-orient, grey: not judged)",
        a.out.display(),
        image.display()
    );
    outln!("done in {:.1} s", started.elapsed().as_secs_f64());
    Ok(())
}

fn print_table(rows: &[Row], label: &str, window_deg: f32) {
    outln!(
        "{:>4}  {:>6}  {:>10}  {:>20}  {:<28}  right?",
        "part",
        "visib",
        "reflection",
        format!("best {window_deg}° window"),
        format!("{label}: action"),
    );
    for r in rows {
        let Some(j) = &r.judged else {
            outln!(
                "{:>4}  {:>5.0}%  {:>10}  {:>20}  {:<28}  -",
                r.id,
                100.0 * r.visib,
                "-",
                "-",
                "not judged (hidden)"
            );
            continue;
        };
        let action = match (&j.outcome, &j.reflection_outcome) {
            (Outcome::Certain(_), _) => "act".to_string(),
            (_, Outcome::Certain(_)) => "re-orient (reflection sure)".to_string(),
            _ => "re-orient".to_string(),
        };
        let right = match (j.correct, j.reflection_correct) {
            (Some(true), _) => "yes",
            (Some(false), _) => "NO",
            (None, Some(true)) => "reflection: yes",
            (None, Some(false)) => "reflection: NO",
            (None, None) => "-",
        };
        outln!(
            "{:>4}  {:>5.0}%  {:>9.1}%  {:>20}  {:<28}  {right}",
            r.id,
            100.0 * r.visib,
            100.0 * j.reflection_mass,
            j.window,
            action
        );
    }
}
