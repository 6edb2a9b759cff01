//! `opde demo`: `opde_api::demo` on a fresh bin — a table, a summary and plots (one Fig. 1 per
//! judged part, and the bin coloured by decision).

use std::time::Instant;

use anyhow::{Context, Result};
use opde_api::demo::{DemoPart, DemoSettings, run_demo};
use opde_api::object::shipped_model;
use opde_eval::{Outcome, Rule, Tally, plot_distribution};
use opde_synth::preview::encode_labelled;

use crate::args::DemoArgs;
use crate::out::outln;
use crate::predict_cmd::{check_policy, rule_choice};

const ACT_CORRECT: [u8; 3] = [40, 200, 60];
const ACT_WRONG: [u8; 3] = [230, 30, 30];
const REFLECTION_SURE: [u8; 3] = [60, 120, 240];
const REORIENT: [u8; 3] = [250, 190, 40];

pub fn run(a: DemoArgs) -> Result<()> {
    let started = Instant::now();
    check_policy(&a.policy)?;
    let settings = DemoSettings {
        part: a.part.clone(),
        seed: a.seed,
        instances: a.instances,
        min_visib: a.min_visib,
        rule: rule_choice(&a.policy),
    };
    let dir = a.model.clone().unwrap_or_else(|| shipped_model("object-2"));
    let model = crate::predict_cmd::load_model(&dir, "cpu")
        .with_context(|| format!("the demo needs the shipped model {}", dir.display()))?;
    let run = run_demo(&model, &settings).with_context(|| {
        format!(
            "the demo's bin holds {}: pass the model's own part with --part (an onboarded model's is DIR/object.json)",
            a.part
        )
    })?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("{}: cannot create the output folder", a.out.display()))?;
    let (policy, reflection) = (&run.rules[0], &run.rules[run.rules.len() - 1]);
    let label = policy.label();
    let name = &run.part;
    outln!(
        "a bin of {} × {name} (Zivid-like camera {}×{}, sensor noise on, seed {}): {} points; model {}, {}",
        a.instances,
        run.camera.width,
        run.camera.height,
        a.seed,
        run.points,
        dir.display(),
        model.meta().calibration_note()
    );
    outln!("{}", opde_api::report::scoring_line(model.meta()));
    for r in &run.rules {
        outln!("  {}", r.describe());
    }
    for part in &run.parts {
        if let Some(j) = &part.judged {
            let plot = a.out.join(format!("part-{:02}.png", part.id));
            plot_distribution(&plot, &j.distribution, &j.outcome, &label)?;
        }
    }
    print_table(&run.parts, &label, a.policy.window_deg, model.grid());
    let colour = |id: u16| {
        let part = run.parts.get((id as usize).checked_sub(1)?)?;
        let j = part.judged.as_ref()?;
        Some(match (j.correct, j.reflection_correct) {
            (Some(true), _) => ACT_CORRECT,
            (Some(false), _) | (None, Some(false)) => ACT_WRONG,
            (None, Some(true)) => REFLECTION_SURE,
            (None, None) => REORIENT,
        })
    };
    let image = a.out.join("scene.png");
    let png = encode_labelled(
        run.camera.width,
        run.camera.height,
        &run.depth,
        &run.ids,
        colour,
    );
    std::fs::write(&image, png)
        .with_context(|| format!("{}: cannot write the scene image", image.display()))?;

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
    let tau = |r: &Rule| {
        r.tau()
            .map_or("not certified".into(), |t| format!("τ = {t:.4}"))
    };
    outln!();
    outln!(
        "{label} task ({}): {}",
        tau(policy),
        pct(&run.eval.tallies[0])
    );
    outln!(
        "reflection task ({}): {}",
        tau(reflection),
        pct(&run.eval.tallies[1])
    );
    outln!(
        "plots: {}/part-NN.png (one per judged part); {} (green: act and right, red: a certain decision that is wrong, blue: re-orient but the reflection is sure and right, amber: re-orient, grey: not judged)",
        a.out.display(),
        image.display()
    );
    outln!("done in {:.1} s", started.elapsed().as_secs_f64());
    Ok(())
}

fn print_table(parts: &[DemoPart], label: &str, window_deg: f32, grid: &opde_geom::CandidateGrid) {
    outln!(
        "{:>4}  {:>6}  {:>10}  {:>20}  {:<28}  right?",
        "part",
        "visib",
        "reflection",
        format!("best {window_deg}° window"),
        format!("{label}: action"),
    );
    for p in parts {
        let Some(j) = &p.judged else {
            outln!(
                "{:>4}  {:>5.0}%  {:>10}  {:>20}  {:<28}  -",
                p.id,
                100.0 * p.visib,
                "-",
                "-",
                p.not_judged_label()
            );
            continue;
        };
        let action = match (&j.outcome, &j.reflection_outcome) {
            (Outcome::Certain(_), _) => "act",
            (_, Outcome::Certain(_)) => "re-orient (reflection sure)",
            _ => "re-orient",
        };
        let right = match (j.correct, j.reflection_correct) {
            (Some(true), _) => "yes",
            (Some(false), _) => "NO",
            (None, Some(true)) => "reflection: yes",
            (None, Some(false)) => "reflection: NO",
            (None, None) => "-",
        };
        let w = j.distribution.best_window(window_deg);
        let window = format!(
            "r{} {:.0}° {:.1} %",
            w.reflection,
            w.centre_deg(grid),
            w.mass * 100.0
        );
        outln!(
            "{:>4}  {:>5.0}%  {:>9.1}%  {window:>20}  {action:<28}  {right}",
            p.id,
            100.0 * p.visib,
            100.0 * j.reflection_mass
        );
    }
}
