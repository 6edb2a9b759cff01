//! `opde cell`: the bin-picking cell simulated (opde-cell) for a part and its model, the
//! strategies over the same seeded bins, the paper's bin-picking table, a strip per strategy.

use std::time::Instant;

use anyhow::{Context, Result};
use opde_api::cell::{CellPlan, CellRequest, CellRules, Entry};
use opde_cell::{Summary, binomial_two_sided};

use crate::args::CellArgs;
use crate::out::outln;

fn plan(a: &CellArgs) -> Result<CellPlan> {
    Ok(CellPlan::new(&CellRequest {
        part: a.part.clone(),
        model: a.model.clone(),
        task: a.task.clone(),
        strategy: a.strategy.clone(),
        in_hand_check: a.in_hand_check,
        recheck_below: a.recheck_below,
        min_seen: a.min_seen,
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
    let meta = predictor.meta();
    let rules = CellRules {
        task: meta
            .rules(&[s.task.as_str()], a.window_deg, a.tau)?
            .remove(0),
        reflection: meta.rules(&["reflection"], a.window_deg, None)?.remove(0),
    };
    let rule = &rules.task;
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
    if s.strategies.contains(&Entry::Distribution) && s.task != "reflection" {
        outln!("  ends known by {}", rules.reflection.describe());
    }
    outln!("  {}", opde_api::report::scoring_line(meta));
    if s.strategies.contains(&Entry::Distribution) {
        outln!(
            "  {}",
            recheck_line(c.recheck_below, c.min_seen, rule.tau())
        );
    }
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
        "  insertable: {}; top-down two-finger gripper ({} mm wide, {} mm room beyond the part, closing along any heading: ±90° wrist), release tilt ≤ 90°; stop at {} correct insertions or {} grasps; bins seeds {}..={}",
        c.insertability.describe(),
        c.gripper.finger_width_mm,
        c.gripper.finger_mm,
        c.insertions,
        c.grasp_budget,
        s.seeds.start,
        s.seeds.end - 1,
    );

    let bins = s.seeds.end - s.seeds.start;
    let bar = crate::out::bar(
        s.strategies.len() as u64 * bins,
        "{spinner} cell [{bar:30}] {pos}/{len} bins, ETA {eta}  {msg}",
    )?;
    let run = s.run(
        predictor,
        &rules,
        &a.out,
        |entry, seed, so_far| {
            bar.set_message(format!(
                "{}, bin {seed}: grasp {}, {} right, {} wrong insertions",
                entry.name(),
                so_far.grasps,
                so_far.correct,
                so_far.incorrect
            ))
        },
        || bar.inc(1),
    )?;
    bar.finish_and_clear();

    let summaries: Vec<Summary> = run
        .episodes
        .iter()
        .map(|(n, e)| Summary::of(n.name(), e))
        .collect();
    outln!();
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
            let p0 = s.baseline_wrong_rate(rule, predictor);
            outln!(
                "baseline vs its estimator: {} wrong in {n} insertions, expected rate {:.1} %: exact two-sided binomial p = {:.3}",
                b.incorrect.total,
                100.0 * p0,
                binomial_two_sided(b.incorrect.total, n, p0)
            );
        }
    }
    for d in summaries.iter().filter(|x| x.inserts.total == 0) {
        if d.strategy == "distribution" || d.strategy == "paper" {
            outln!(
                "{}: no pose was certain enough to insert ({}); the strategy re-placed until its budget: re-orienting is what it does when in doubt",
                d.strategy,
                rule.describe()
            );
        }
    }
    let summary_path = a.out.join("summary.json");
    let json = serde_json::json!({ "config": c, "task": s.task, "rule": rule.describe(), "summaries": summaries });
    std::fs::write(&summary_path, serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("{}: cannot write the summary", summary_path.display()))?;
    if let Some(path) = &a.json {
        let steps: Vec<_> = run.episodes.iter().flat_map(|(_, e)| e).collect();
        std::fs::write(path, serde_json::to_string_pretty(&steps)?)
            .with_context(|| format!("{}: cannot write the step log", path.display()))?;
        outln!("step log: {}", path.display());
    }
    for p in &run.strips {
        outln!("strip: {}", p.display());
    }
    outln!(
        "summary: {}; done in {:.1} s",
        summary_path.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// What the distribution strategy's recheck level and least seen share do in this run, for the
/// header.
fn recheck_line(level: f32, min_seen: f32, tau: Option<f32>) -> String {
    let below = tau
        .filter(|t| level > *t)
        .map(|_| format!("below {:.0} %", 100.0 * level));
    let hidden = (min_seen > 0.0).then(|| format!("seen less than {:.0} %", 100.0 * min_seen));
    let why = match (below, hidden) {
        (None, None) => {
            return "recheck: none (every certain part is inserted where it lies; --recheck-below and --min-seen set when it is looked at again first)".into();
        }
        (Some(b), None) => b,
        (None, Some(h)) => h,
        (Some(b), Some(h)) => format!("{b} or {h}"),
    };
    format!(
        "recheck: a certain part {why} is set down on the open floor, turned {}° about the vertical, and inserted only from a later view that is certain{} and sees enough of it",
        opde_cell::RECHECK_TWIST_DEG,
        tau.map(|t| format!(" (τ {t:.4})")).unwrap_or_default()
    )
}
