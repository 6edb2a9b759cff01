//! `opde cell`: the bin-picking cell simulated (opde-cell) for a part and its model, both
//! strategies over the same seeded bins, the paper's bin-picking table, a strip per strategy.

use std::time::Instant;

use anyhow::{Context, Result};
use opde_api::cell::{CellPlan, CellRequest};
use opde_cell::{Episode, Panel, Scorer, Summary, binomial_two_sided, run_episode, write_strip};

use crate::args::CellArgs;
use crate::out::outln;

/// Columns of a strip.
const STRIP_COLUMNS: usize = 5;

fn plan(a: &CellArgs) -> Result<CellPlan> {
    Ok(CellPlan::new(&CellRequest {
        part: a.part.clone(),
        model: a.model.clone(),
        task: a.task.clone(),
        strategy: a.strategy.clone(),
        in_hand_check: a.in_hand_check,
        seeds: a.seeds,
        first_seed: a.first_seed,
        parts: a.parts,
        insertions: a.insertions,
        grasp_budget: a.grasp_budget,
        wrong_reflection: a.wrong_reflection,
        revolution_right: a.revolution_right,
        revolution_sigma: a.revolution_sigma,
        insertable: a.insertable.clone(),
        min_visib: a.min_visib,
        pictures: a.pictures,
    })?)
}

pub fn run(a: CellArgs) -> Result<()> {
    let started = Instant::now();
    let s = plan(&a)?;
    let model = crate::predict_cmd::load_model(&s.model, "cpu")
        .with_context(|| format!("the cell needs a model of the part: {}", s.model.display()))?;
    model.check_object(&s.object.spec)?;
    let predictor = model.predictor();
    let rule = predictor
        .meta()
        .rules(&[s.task.as_str()], a.window_deg, a.tau)?
        .remove(0);
    let window = (s.task == "pose").then_some(a.window_deg);
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("{}: cannot create the output folder", a.out.display()))?;
    let c = &s.config;
    outln!(
        "cell: {} × {} in a {:.0} × {:.0} × {:.0} mm bin, Zivid-like camera, sensor noise on; model {}",
        c.parts,
        s.object.spec.name,
        c.bin.inner_mm[0],
        c.bin.inner_mm[1],
        c.bin.inner_mm[2],
        s.model.display()
    );
    outln!("  task {}: {}", s.task, rule.describe());
    outln!("  {}", opde_api::report::scoring_line(predictor.meta()));
    outln!(
        "  estimator: ends swapped {:.1} %, revolution locked {:.1} % (σ {}°) else uniform, noise {} mm / {}° / {}°",
        100.0 * c.estimator.wrong_reflection,
        100.0 * c.estimator.revolution_right,
        c.estimator.revolution_sigma_deg,
        c.estimator.noise.translation_mm,
        c.estimator.noise.tilt_deg,
        c.estimator.noise.twist_deg
    );
    outln!(
        "  insertable: {}; top-down gripper, ±90° wrist, {} mm finger room; stop at {} correct insertions or {} grasps; bins seeds {}..={}{}",
        c.insertability.describe(),
        c.gripper.finger_mm,
        c.insertions,
        c.grasp_budget,
        s.seeds.start,
        s.seeds.end - 1,
        c.in_hand_check.map_or(String::new(), |r| format!(
            "; baseline with an in-hand check catching {:.0} % of wrong poses",
            100.0 * r
        ))
    );

    let episodes_total = s.strategies.len() as u64 * (s.seeds.end - s.seeds.start);
    let bar = crate::out::bar(
        episodes_total,
        "{spinner} cell [{bar:30}] {pos}/{len} bins, ETA {eta}  {msg}",
    )?;
    let mut all: Vec<(String, Vec<Episode>)> = Vec::new();
    let mut strips = Vec::new();
    for &strategy in &s.strategies {
        let scorer = match strategy {
            "distribution" => Scorer::Distribution {
                predictor,
                rule: rule.clone(),
            },
            _ => Scorer::AsEstimated {
                window_deg: window,
                grid: *predictor.grid(),
            },
        };
        let mut episodes = Vec::new();
        for seed in s.seeds.clone() {
            let pictures = seed - s.seeds.start < s.pictures;
            let mut panels: Vec<Panel> = Vec::new();
            // The in-hand check is the previous system's hardware: the distribution strategy
            // runs without it.
            let mut config = *c;
            if strategy == "distribution" {
                config.in_hand_check = None;
            }
            let ep = run_episode(&s.object, config, &scorer, seed, pictures, |so_far, p| {
                bar.set_message(format!(
                    "{strategy}, bin {seed}: grasp {}, {} right, {} wrong insertions",
                    so_far.grasps, so_far.correct, so_far.incorrect
                ));
                panels.extend(p);
            })
            .with_context(|| format!("{strategy}, bin seed {seed}"))?;
            if !panels.is_empty() {
                let path = a.out.join(format!("strip-{strategy}-seed{seed}.png"));
                let heading = format!(
                    "{} · {strategy} · bin seed {seed}: {} grasps, {} right, {} wrong insertions, {} failures",
                    s.object.spec.name, ep.grasps, ep.correct, ep.incorrect, ep.failures
                );
                write_strip(&path, &heading, &panels, STRIP_COLUMNS)?;
                strips.push(path);
            }
            episodes.push(ep);
            bar.inc(1);
        }
        all.push((strategy.to_string(), episodes));
    }
    bar.finish_and_clear();

    let summaries: Vec<Summary> = all.iter().map(|(n, e)| Summary::of(n, e)).collect();
    outln!();
    let bins = s.seeds.end - s.seeds.start;
    outln!(
        "{bins} bin{} per strategy, mean per bin (range); the rate pooled over all insertions:",
        if bins == 1 { "" } else { "s" }
    );
    outln!("{}", Summary::markdown_header());
    for sm in &summaries {
        outln!("{}", sm.markdown_row());
    }
    if let Some(b) = summaries.iter().find(|x| x.strategy == "baseline") {
        let n = b.incorrect.total + b.correct.total;
        if n > 0 && c.in_hand_check.is_none() {
            let p0 = c.estimator.wrong_rate(window);
            outln!(
                "baseline vs its estimator: {} wrong in {n} insertions, expected rate {:.1} %: exact two-sided binomial p = {:.3}",
                b.incorrect.total,
                100.0 * p0,
                binomial_two_sided(b.incorrect.total, n, p0)
            );
        }
    }
    if let Some(d) = summaries.iter().find(|x| x.strategy == "distribution")
        && d.inserts.total == 0
    {
        outln!(
            "distribution: no pose was certain enough to insert ({}); the strategy flipped until its budget: re-orienting is what it does when in doubt",
            rule.describe()
        );
    }
    let summary_path = a.out.join("summary.json");
    let json = serde_json::json!({ "config": c, "task": s.task, "rule": rule.describe(), "summaries": summaries });
    std::fs::write(&summary_path, serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("{}: cannot write the summary", summary_path.display()))?;
    if let Some(path) = &a.json {
        let steps: Vec<_> = all.iter().flat_map(|(_, e)| e).collect();
        std::fs::write(path, serde_json::to_string_pretty(&steps)?)
            .with_context(|| format!("{}: cannot write the step log", path.display()))?;
        outln!("step log: {}", path.display());
    }
    for p in &strips {
        outln!("strip: {}", p.display());
    }
    outln!(
        "summary: {}; done in {:.1} s",
        summary_path.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
