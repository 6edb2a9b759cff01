//! `opde calibrate`: fits a model's two temperatures (revolution and reflection: temperature
//! scaling, `opde_eval::Temperatures`) on a held-out split, then certifies each rule's decision
//! threshold on a second held-out split, `cal/` (fixed-sequence Learn-then-Test,
//! `opde_eval::certify`), and writes both into its `model.json`. Prints coverage and precision
//! before and after, the certificates with their scene bootstrap, the expected calibration
//! error, and draws the reliability diagram.

use anyhow::{Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use opde_data::bop::{BopDataset, SplitDigest};
use opde_eval::{
    CalibrationCase, Evaluation, Policy, PoseDistribution, RELIABILITY_BINS, ReliabilityPanel,
    ScoredCase, Temperatures, certify_at_least, expected_calibration_error, fit_temperatures,
    mean_nlls, paired_difference, plot_reliability, scene_bootstrap,
};
use opde_geom::{Bin, CandidateGrid};
use opde_model::bop_views::{CaseDraw, split_views};
use opde_model::{
    Calibration, Certification, CertifiedRule, DataRef, EvidenceTerm, GeometricEvidence,
    ModelError, Predictor, check_object, device_by_name, not_certified_reason,
};

use crate::args::{CalibrateArgs, EvidenceMode, ReflectionEvidence};
use crate::out::outln;

const HALVES: usize = 2;

/// One held-out case, the scene it came from and how many points its crop held; the network's
/// logits and the evidence apart (the weight is fitted), `case` holding their combination.
#[derive(Clone)]
struct HeldOut {
    scene: u32,
    points: usize,
    network: Vec<f32>,
    evidence: Option<Vec<f32>>,
    case: CalibrationCase,
}

impl HeldOut {
    /// The case's raw logits under `term` (the network's alone without one).
    fn logits(&self, term: Option<&EvidenceTerm>) -> Vec<f32> {
        combined(term, &self.network, self.evidence.as_deref())
    }
}

/// Raw logits under `term`: the network's with the evidence, or the network's alone.
fn combined(term: Option<&EvidenceTerm>, network: &[f32], evidence: Option<&[f32]>) -> Vec<f32> {
    match (term, evidence) {
        (Some(t), Some(e)) => t.combine(network, e, HALVES),
        _ => network.to_vec(),
    }
}

/// Evidence weights tried (raw-logit units per nat of evidence; the temperatures scale on
/// top): from nothing to the evidence dominating.
const EVIDENCE_WEIGHTS: [f32; 14] = [
    0.0, 1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0,
];

pub fn run(a: CalibrateArgs) -> Result<()> {
    check_args(&a)?;
    let policies: Vec<Policy> = a
        .rules
        .iter()
        .map(|r| Policy::from_name(r, a.target as f32, a.window_deg))
        .collect::<Result<_, _>>()?;
    let grid = CandidateGrid::default();
    for p in &policies {
        p.validate(grid.revolutions())?;
    }
    let device = device_by_name(&a.device)?;
    let mut predictor = crate::model_load::load_predictor(&a.model, &device)?;
    let ds = BopDataset::new(&a.data);
    let (obj_id, spec) = ds.object(predictor.meta().obj_id)?;
    check_object(predictor.meta(), &spec)?;
    let part_mesh = set_evidence(&a, &mut predictor, &ds, obj_id, &spec)?;
    let mut meta = predictor.meta().clone();
    let cal_exists = a.data.join(&a.cal_split).is_dir();
    let cal_digest = if cal_exists {
        Some(ds.split_digest(&a.cal_split)?)
    } else {
        None
    };

    // 1. The temperatures, on the fitting split.
    let (temps, fit_cases) = if a.keep_temperatures {
        refuse_fitted_on(&meta, cal_digest.as_ref())?;
        outln!(
            "{}: keeping its temperatures ({})\n",
            a.model.display(),
            meta.calibration_note()
        );
        (meta.temperatures(), None)
    } else {
        let fit_digest = ds.split_digest(&a.split)?;
        if let Some(cal) = &cal_digest
            && cal.sha256 == fit_digest.sha256
        {
            bail!(
                "{}: splits {:?} and {:?} hold the same scenes: the thresholds must be certified on scenes the temperatures were not fitted on",
                a.data.display(),
                a.split,
                a.cal_split
            );
        }
        let mut cases = held_out_cases(&predictor, &ds, obj_id, &a.split, &a)?;
        if let Some(term) = fit_evidence_weight(&a, &mut predictor, &mut cases)? {
            meta.evidence = Some(term);
        }
        let (t, calibration) = fit(&a, &spec.name, &predictor, &policies, &cases, fit_digest)?;
        meta.calibration = Some(calibration);
        (t, Some(cases))
    };

    // 2. The thresholds, on cal/.
    meta.certification = None;
    let (rel_cases, rel_split) = match &cal_digest {
        Some(digest) => {
            let cases = held_out_cases(&predictor, &ds, obj_id, &a.cal_split, &a)?;
            let cert = certify_rules(&a, &policies, &grid, &temps, &cases, digest)?;
            meta.certification = Some(cert);
            (cases, a.cal_split.clone())
        }
        None => {
            let cases = fit_cases.clone().unwrap_or_default();
            no_cal_split(&a, &policies, &grid, &temps, &cases)?;
            (cases, a.split.clone())
        }
    };
    if a.view_temperatures {
        match (&fit_cases, &cal_digest) {
            (Some(fit), Some(_)) => by_crop_points(&a, &policies, &grid, &temps, fit, &rel_cases)?,
            _ => eprintln!(
                "warning: --view-temperatures needs both the fitting split and cal/ (and no --keep-temperatures)"
            ),
        }
    }

    // 3. What calibration did, to look at.
    let panels = reliability_panels(&policies, &grid, &temps, &rel_cases)?;
    for p in &panels {
        outln!(
            "{} on {rel_split}: expected calibration error {:.3} before, {:.3} after ({} cases, {RELIABILITY_BINS} bins)",
            p.task,
            expected_calibration_error(&p.before, RELIABILITY_BINS),
            expected_calibration_error(&p.after, RELIABILITY_BINS),
            p.after.len()
        );
    }
    let plot = a
        .plot
        .clone()
        .or_else(|| (!a.dry_run).then(|| a.model.join("reliability.png")));
    if let Some(path) = plot
        && !panels.is_empty()
    {
        let title = format!(
            "{}: reliability on {rel_split} (T {:.2} revolution, {:.2} reflection)",
            spec.name, temps.revolution, temps.reflection
        );
        plot_reliability(&path, &title, &panels)?;
        outln!("reliability diagram: {}", path.display());
    }
    if a.dry_run {
        outln!("--dry-run: {} left as it was", a.model.display());
        return Ok(());
    }
    match (&part_mesh, predictor.evidence()) {
        (Some(mesh), Some(evidence)) => evidence.save(&a.model, mesh, &spec)?,
        _ => GeometricEvidence::remove(&a.model)?,
    }
    meta.write(&a.model)?;
    outln!(
        "wrote the temperatures{} into {}/model.json",
        if meta.certification.is_some() {
            " and the certified thresholds"
        } else {
            ""
        },
        a.model.display()
    );
    Ok(())
}

/// Sets the predictor's evidence term as `--evidence` asks (or as the model has it) and returns
/// the part's mesh it scores with (from the dataset, checked against the spec's hash).
fn set_evidence(
    a: &CalibrateArgs,
    predictor: &mut Predictor,
    ds: &BopDataset,
    obj_id: u32,
    spec: &opde_data::ObjectSpec,
) -> Result<Option<opde_geom::TriMesh>> {
    let current = predictor.meta().evidence;
    let now = match current {
        None => EvidenceMode::None,
        Some(t) if t.network => EvidenceMode::With,
        Some(_) => EvidenceMode::Only,
    };
    let mode = a.evidence.unwrap_or(now);
    if a.keep_temperatures && mode != now {
        bail!(
            "--keep-temperatures keeps the model's scoring too: its temperatures were fitted with evidence {now:?}, not {mode:?}; refit them (drop --keep-temperatures)"
        );
    }
    let network = match mode {
        EvidenceMode::None => {
            predictor.set_evidence(None);
            return Ok(None);
        }
        EvidenceMode::With => true,
        EvidenceMode::Only => false,
    };
    let mesh = opde_data::read_mesh(&ds.model_path(obj_id))?;
    let term = match current {
        Some(t) if t.network == network => t,
        _ => EvidenceTerm::new(network, 1.0),
    };
    let body = predictor.meta().revolution_body.as_ref();
    let started = std::time::Instant::now();
    let evidence = GeometricEvidence::new(&mesh, spec, body, predictor.grid(), &term)?;
    outln!(
        "geometric evidence: {} (built in {:.2} s)\n",
        evidence.summary(),
        started.elapsed().as_secs_f64()
    );
    predictor.set_evidence(Some((term, evidence)));
    Ok(Some(mesh))
}

/// Under one evidence term: the fitting split's cases, their fitted temperatures, the mean
/// −ln p(true bin) and the mean −ln p(true reflection).
type Fitted = (Vec<CalibrationCase>, Temperatures, f64, f64);

/// Fits the evidence weights on the fitting split's cases over [`EVIDENCE_WEIGHTS`], the
/// temperatures refitted for every value (with the network, 0 is among the weights, so the
/// evidence is used only where it helps). The weight within a reflection half: by the mean
/// −ln p(true revolution | true reflection) (the bin's −ln p less the reflection's). The weight
/// in the two halves' masses: with the network and `--reflection-evidence none`, 0 (the
/// network decides the reflection); by the evidence alone, the same; with `fit`, the smallest
/// whose mean −ln p(true reflection) is within one standard error (of the per-case differences)
/// of the lowest. The evidence's part in the reflection, a sum over hundreds of points, errs
/// confidently when it errs, which a mean −ln p does not see (docs/evidence.md). Prints the
/// searches and leaves the predictor and the cases with the result. `None` for a model without
/// evidence.
fn fit_evidence_weight(
    a: &CalibrateArgs,
    predictor: &mut Predictor,
    cases: &mut [HeldOut],
) -> Result<Option<EvidenceTerm>> {
    let Some(mut term) = predictor.meta().evidence else {
        return Ok(None);
    };
    let weights: Vec<f32> = EVIDENCE_WEIGHTS
        .iter()
        .copied()
        .filter(|&w| w != 0.0 || term.network)
        .collect();
    let score = |term: &EvidenceTerm| -> Result<Fitted> {
        let plain: Vec<CalibrationCase> = cases
            .iter()
            .map(|h| CalibrationCase::new(h.logits(Some(term)), h.case.truth))
            .collect::<Result<_, _>>()?;
        let t = fit_temperatures(&plain, HALVES)?;
        let (bin, reflection) = mean_nlls(&plain, HALVES, &t);
        Ok((plain, t, bin, reflection))
    };
    let mut rows = Vec::new();
    let mut best: Option<(f64, f32)> = None;
    for &w in &weights {
        let (_, t, bin, refl) = score(&EvidenceTerm {
            weight: w,
            reflection_weight: None,
            ..term
        })?;
        rows.push(format!(
            "| {w} | {:.3} | {:.3} | {bin:.3} | {refl:.3} | {:.3} |",
            t.revolution,
            t.reflection,
            bin - refl
        ));
        if best.is_none_or(|(b, _)| bin - refl < b) {
            best = Some((bin - refl, w));
        }
    }
    term.weight = best.expect("at least one weight").1;
    let within = format!(
        "evidence weights ({}), fitted on {} cases.

Within a reflection half (one weight for both, chosen by −ln p(true revolution | reflection)):

| weight | T revolution | T reflection | −ln p(true bin) | −ln p(true reflection) | −ln p(true revolution \\| reflection) |
|---|---|---|---|---|---|
{}
",
        if term.network {
            "network + evidence"
        } else {
            "evidence alone"
        },
        cases.len(),
        rows.join("\n"),
    );
    if !term.network || a.reflection_evidence == ReflectionEvidence::None {
        term.reflection_weight = Some(if term.network { 0.0 } else { term.weight });
        outln!("{within}\nchosen: {}\n", term.describe());
    } else {
        let table = fit_reflection_weight(&mut term, &weights, &score)?;
        outln!("{within}\n{table}\nchosen: {}\n", term.describe());
    }
    for h in cases.iter_mut() {
        h.case = CalibrationCase::new(h.logits(Some(&term)), h.case.truth)?;
    }
    let (_, evidence) = predictor
        .take_evidence()
        .expect("the predictor has the evidence");
    predictor.set_evidence(Some((term, evidence)));
    Ok(Some(term))
}

/// `--reflection-evidence fit`: sets `term`'s reflection weight to the smallest of `weights`
/// whose mean −ln p(true reflection) (temperatures refitted by `score`) is within one standard
/// error of the lowest; returns the search as a table.
fn fit_reflection_weight(
    term: &mut EvidenceTerm,
    weights: &[f32],
    score: &dyn Fn(&EvidenceTerm) -> Result<Fitted>,
) -> Result<String> {
    // Per weight: T reflection, −ln p(true bin), −ln p(true reflection) per case.
    let mut searched = Vec::new();
    for &w in weights {
        let (plain, t, bin, _) = score(&EvidenceTerm {
            reflection_weight: Some(w),
            ..*term
        })?;
        let per_case: Vec<f64> = plain
            .iter()
            .map(|c| mean_nlls(std::slice::from_ref(c), HALVES, &t).1)
            .collect();
        searched.push((w, t.reflection, bin, per_case));
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let lowest = searched
        .iter()
        .min_by(|a, b| mean(&a.3).total_cmp(&mean(&b.3)))
        .expect("at least one weight");
    let mut rows = Vec::new();
    let mut chosen = None;
    for (w, t_refl, bin, per_case) in &searched {
        let (gap, se) = paired_difference(per_case, &lowest.3);
        if chosen.is_none() && gap <= se {
            chosen = Some(*w);
        }
        rows.push(format!(
            "| {w} | {t_refl:.3} | {:.3} | {gap:.4} ± {se:.4} | {bin:.3} |",
            mean(per_case)
        ));
    }
    term.reflection_weight = Some(chosen.expect("the lowest is within its own error"));
    Ok(format!(
        "In the reflection halves' masses (weight within a half {}; chosen: the smallest within one standard error of the lowest −ln p(true reflection)):

| reflection weight | T reflection | −ln p(true reflection) | above the lowest (± standard error) | −ln p(true bin) |
|---|---|---|---|---|
{}
",
        term.weight,
        rows.join("\n")
    ))
}

fn check_args(a: &CalibrateArgs) -> Result<()> {
    let open_unit = |x: f64| x > 0.0 && x < 1.0;
    if !open_unit(a.target) || !open_unit(a.alpha) {
        bail!(
            "--target ({}) and --alpha ({}) must lie strictly between 0 and 1",
            a.target,
            a.alpha
        );
    }
    if !(0.0..=1.0).contains(&a.min_visib) {
        bail!("--min-visib must be within [0, 1], got {}", a.min_visib);
    }
    if !(0.5..1.0).contains(&a.min_tau) {
        bail!("--min-tau must be within [0.5, 1), got {}", a.min_tau);
    }
    if a.bootstrap > 100_000 {
        bail!("--bootstrap must be at most 100000, got {}", a.bootstrap);
    }
    if a.split == "test" && !a.keep_temperatures {
        eprintln!(
            "warning: fitting the temperatures on the test split makes its later coverage/precision optimistic: use a held-out split (opde synth --val-scenes N writes val/)"
        );
    }
    if a.rules.is_empty() {
        bail!("--rules names no rule: give reflection, pose or N-fold");
    }
    let why = match a.cal_split.as_str() {
        "train" => Some("the model was trained on it"),
        "val" => Some(
            "training chose the model's checkpoint on it and calibrate fits the temperatures on it",
        ),
        "test" => Some(
            "the thresholds must be frozen before test is read, and test must stay unseen to report on",
        ),
        s if s == a.split && !a.keep_temperatures => {
            Some("the temperatures are fitted on it (--split)")
        }
        _ => None,
    };
    if let Some(why) = why {
        bail!(
            "refusing to certify thresholds on split {:?}: {why}; certify on a held-out split of its own (opde synth --cal-scenes N writes cal/)",
            a.cal_split
        );
    }
    Ok(())
}

/// With `--keep-temperatures`: refuses a cal split that is the data the temperatures were fitted
/// on.
fn refuse_fitted_on(meta: &opde_model::ModelMeta, cal: Option<&SplitDigest>) -> Result<()> {
    if let (Some(c), Some(cal)) = (&meta.calibration, cal)
        && let DataRef::Digest(fitted) = &c.data
        && fitted.sha256 == cal.sha256
    {
        bail!(
            "refusing to certify on {}/{}: the model's temperatures were fitted on these very scenes",
            cal.dataset,
            cal.split
        );
    }
    Ok(())
}

/// Fits the temperatures and prints the tables before and after at τ = the target.
fn fit(
    a: &CalibrateArgs,
    object: &str,
    predictor: &Predictor,
    policies: &[Policy],
    cases: &[HeldOut],
    digest: SplitDigest,
) -> Result<(Temperatures, Calibration)> {
    if cases.is_empty() {
        bail!(
            "{}: no usable instance in split {:?} to fit the temperatures on",
            a.data.display(),
            a.split
        );
    }
    let plain: Vec<CalibrationCase> = cases.iter().map(|h| h.case.clone()).collect();
    let t = fit_temperatures(&plain, HALVES)?;
    let (before, refl_before) = mean_nlls(&plain, HALVES, &Temperatures::default());
    let (after, refl_after) = mean_nlls(&plain, HALVES, &t);
    let grid = *predictor.grid();
    let table = |t: &Temperatures| -> Result<String> {
        let mut eval = Evaluation::new(object, policies.to_vec());
        for c in &plain {
            let d = PoseDistribution::from_logits(grid, &t.apply(&c.logits, HALVES))?;
            eval.add(&d, grid.bin(c.truth).expect("index from the grid"))?;
        }
        Ok(eval.markdown())
    };
    outln!(
        "temperatures: {} on {} ({}), {} cases\n",
        a.model.display(),
        a.split,
        DataRef::Digest(digest.clone()).describe(),
        plain.len()
    );
    outln!(
        "uncalibrated: mean −ln p(true bin) {before:.3}, −ln p(true reflection) {refl_before:.3}\n\n{}",
        table(&Temperatures::default())?
    );
    outln!(
        "calibrated (revolution T = {:.3}, reflection T = {:.3}): mean −ln p(true bin) {after:.3}, −ln p(true reflection) {refl_after:.3}\n\n{}",
        t.revolution,
        t.reflection,
        table(&t)?
    );
    let calibration = Calibration {
        revolution_temperature: t.revolution,
        reflection_temperature: t.reflection,
        data: DataRef::Digest(digest),
        split: a.split.clone(),
        cases: plain.len(),
        nll_before: before,
        nll_after: after,
        reflection_nll_before: refl_before,
        reflection_nll_after: refl_after,
    };
    Ok((t, calibration))
}

/// Cases per scene among the scenes the cases came from (with `--limit`, not every scene of
/// the split gave cases).
fn cases_per_scene(cases: &[HeldOut]) -> f64 {
    let scenes: std::collections::BTreeSet<u32> = cases.iter().map(|h| h.scene).collect();
    cases.len() as f64 / scenes.len().max(1) as f64
}

/// A held-out case under some temperatures: its scene, calibrated distribution and true bin.
struct Calibrated {
    scene: u32,
    d: PoseDistribution,
    truth: Bin,
}

/// Every case's distribution under its temperatures (`t` per case), computed once for all rules.
fn calibrated(
    grid: &CandidateGrid,
    cases: &[HeldOut],
    t: impl Fn(&HeldOut) -> Temperatures,
) -> Result<Vec<Calibrated>> {
    cases
        .iter()
        .map(|h| {
            Ok(Calibrated {
                scene: h.scene,
                d: PoseDistribution::from_logits(*grid, &t(h).apply(&h.case.logits, HALVES))?,
                truth: grid.bin(h.case.truth).expect("index from the grid"),
            })
        })
        .collect()
}

/// Every case's confidence and correctness under `policy`, with its scene.
fn scored(policy: &Policy, cases: &[Calibrated]) -> Result<Vec<(u32, ScoredCase)>> {
    cases
        .iter()
        .map(|c| Ok((c.scene, opde_eval::score_case(policy, &c.d, c.truth)?)))
        .collect()
}

/// [`scored`] without the scenes.
fn confidences(policy: &Policy, cases: &[Calibrated]) -> Result<Vec<ScoredCase>> {
    Ok(scored(policy, cases)?.into_iter().map(|(_, c)| c).collect())
}

fn certify_rules(
    a: &CalibrateArgs,
    policies: &[Policy],
    grid: &CandidateGrid,
    t: &Temperatures,
    cases: &[HeldOut],
    digest: &SplitDigest,
) -> Result<Certification> {
    if cases.is_empty() {
        bail!(
            "{}: no usable instance in split {:?} to certify on",
            a.data.display(),
            a.cal_split
        );
    }
    let per_scene = cases_per_scene(cases);
    outln!(
        "certification on {} ({}): {} cases ({per_scene:.1} per scene), precision target {:.1} % with {:.0} % confidence (≥ {} decisions all right), no threshold below {}, one initial pose per instance\n",
        a.cal_split,
        DataRef::Digest(digest.clone()).describe(),
        cases.len(),
        a.target * 100.0,
        (1.0 - a.alpha) * 100.0,
        opde_eval::min_decisions(a.target, a.alpha),
        a.min_tau
    );
    outln!(
        "| rule | certified τ | decided | wrong | coverage % | precision ≥ (one-sided {:.0} %) | scene bootstrap: 5th pct. of the bound |\n|---|---|---|---|---|---|---|",
        (1.0 - a.alpha) * 100.0
    );
    let cal = calibrated(grid, cases, |_| *t)?;
    let mut rules = Vec::new();
    for policy in policies {
        let s = scored(policy, &cal)?;
        let plain: Vec<ScoredCase> = s.iter().map(|(_, c)| *c).collect();
        let certificate = certify_at_least(&plain, a.target, a.alpha, a.min_tau)?;
        let bootstrap = certificate
            .threshold
            .and_then(|th| scene_bootstrap(&s, th, a.alpha, a.bootstrap, a.seed));
        let coverage_at_target = plain
            .iter()
            .filter(|c| c.confidence >= a.target as f32)
            .count() as f64
            / plain.len() as f64;
        let rule = CertifiedRule {
            rule: policy.label(),
            window_deg: policy.window_deg(),
            certificate,
            bootstrap,
            coverage_at_target,
        };
        let c = &rule.certificate;
        match c.threshold {
            Some(th) => outln!(
                "| {} | {th:.4} | {} | {} | {:.1} | {:.2} % | {} |",
                rule.rule,
                c.decisions,
                c.errors,
                100.0 * c.decisions as f64 / c.cases as f64,
                100.0 * c.precision_lower_bound,
                bootstrap.map_or("–".into(), |b| format!(
                    "{:.2} % ({} resamples of {} scenes)",
                    100.0 * b.bound_p05,
                    b.reps,
                    b.scenes
                ))
            ),
            None => outln!(
                "| {} | not certified: decides nothing | 0 | 0 | 0.0 | – | {} |",
                rule.rule,
                not_certified_reason(&rule, Some(per_scene))
            ),
        }
        rules.push(rule);
    }
    outln!();
    let t_now = *t;
    Ok(Certification {
        target: a.target,
        alpha: a.alpha,
        min_tau: a.min_tau,
        revolution_temperature: t_now.revolution,
        reflection_temperature: t_now.reflection,
        data: DataRef::Digest(digest.clone()),
        pose_noise: a.pose_noise,
        seed: a.seed,
        min_visib: a.min_visib,
        rules,
    })
}

/// Without a cal split: says that nothing is certified and how many cal scenes would be needed,
/// from the fitting split's coverage at τ = the target.
fn no_cal_split(
    a: &CalibrateArgs,
    policies: &[Policy],
    grid: &CandidateGrid,
    t: &Temperatures,
    cases: &[HeldOut],
) -> Result<()> {
    eprintln!(
        "warning: {} has no {:?} split: the decision thresholds are not certified, and every rule decides at τ = 0.99 unproven",
        a.data.display(),
        a.cal_split
    );
    if cases.is_empty() {
        return Ok(());
    }
    let per_scene = cases_per_scene(cases);
    let need = opde_eval::min_decisions(a.target, a.alpha) as f64;
    let fitted = calibrated(grid, cases, |_| *t)?;
    for policy in policies {
        let s = scored(policy, &fitted)?;
        let coverage = s
            .iter()
            .filter(|(_, c)| c.confidence >= a.target as f32)
            .count() as f64
            / s.len() as f64;
        if coverage > 0.0 {
            eprintln!(
                "  {}: covers {:.1} % of {} at τ {}: certifying it needs ≈ {:.0} cal scenes (opde synth --cal-scenes N, same seed and object)",
                policy.label(),
                coverage * 100.0,
                a.split,
                a.target,
                (need / coverage / per_scene).ceil()
            );
        } else {
            eprintln!(
                "  {}: decides nothing on {} at τ {}: no cal split would certify it yet",
                policy.label(),
                a.split,
                a.target
            );
        }
    }
    Ok(())
}

fn reliability_panels(
    policies: &[Policy],
    grid: &CandidateGrid,
    t: &Temperatures,
    cases: &[HeldOut],
) -> Result<Vec<ReliabilityPanel>> {
    if cases.is_empty() {
        return Ok(Vec::new());
    }
    let before = calibrated(grid, cases, |_| Temperatures::default())?;
    let after = calibrated(grid, cases, |_| *t)?;
    policies
        .iter()
        .map(|p| {
            Ok(ReliabilityPanel {
                task: p.label(),
                before: confidences(p, &before)?,
                after: confidences(p, &after)?,
            })
        })
        .collect()
}

/// The raw logits (whole grid), true bin and scene of every usable instance of `split`, one
/// seeded initial pose each, as `opde eval` draws them.
fn held_out_cases(
    predictor: &Predictor,
    ds: &BopDataset,
    obj_id: u32,
    split: &str,
    a: &CalibrateArgs,
) -> Result<Vec<HeldOut>> {
    let frame = predictor.meta().object.frame();
    let grid = *predictor.grid();
    let images = split_views(ds, split, obj_id, a.min_visib)?;
    let total: usize = images.iter().map(|i| i.views.len()).sum();
    let total = a.limit.map_or(total, |l| l.min(total));
    let bar = ProgressBar::new(total as u64).with_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} scoring {split} [{{bar:30}}] {{pos}}/{{len}} instances, ETA {{eta}}"
        ))?
        .progress_chars("=> "),
    );
    let mut cases = Vec::with_capacity(total);
    let draw = CaseDraw {
        seed: a.seed,
        per_instance: 1,
        frame: &frame,
        noise: &a.pose_noise,
    };
    draw.for_each(&images, total, |cloud, case| -> Result<bool> {
        bar.inc(1);
        match predictor.prepare(cloud, &case.cam_from_obj_init, case.seed) {
            Ok(x) => {
                let (network, evidence, _) = predictor.scores(&x)?;
                let truth = case.truth(&x.halves, &grid, &frame);
                let logits = combined(
                    predictor.meta().evidence.as_ref(),
                    &network,
                    evidence.as_deref(),
                );
                cases.push(HeldOut {
                    scene: case.scene_id,
                    points: x.points_in_crop,
                    network,
                    evidence,
                    case: CalibrationCase::new(logits, grid.index(truth))?,
                });
            }
            // Too few points to judge (or no refined axis): never decided, so nothing to
            // certify or learn from.
            Err(
                ModelError::TooFewPoints { .. }
                | ModelError::EmptyCrop { .. }
                | ModelError::RefinementFailed(_),
            ) => {}
            Err(e) => return Err(e.into()),
        }
        Ok(true)
    })?;
    bar.finish_and_clear();
    Ok(cases)
}

/// Calibration that depends on the view (issue 12, item 3), as a measurement: one pair of
/// temperatures per tercile of the crop's point count (how much of the part the view shows),
/// fitted on the fitting split, against the global pair, judged on cal/ by the NLL, the ECE and
/// the certified coverage. Printed only; model.json keeps the global pair.
fn by_crop_points(
    a: &CalibrateArgs,
    policies: &[Policy],
    grid: &CandidateGrid,
    global: &Temperatures,
    fit_cases: &[HeldOut],
    cal_cases: &[HeldOut],
) -> Result<()> {
    let mut counts: Vec<usize> = fit_cases.iter().map(|h| h.points).collect();
    counts.sort_unstable();
    if counts.len() < 30 {
        eprintln!("warning: --view-temperatures needs at least 30 fitting cases");
        return Ok(());
    }
    let edges = [counts[counts.len() / 3], counts[2 * counts.len() / 3]];
    let bucket = |points: usize| edges.iter().filter(|&&e| points >= e).count();
    let mut temps = Vec::new();
    for b in 0..3 {
        let cases: Vec<CalibrationCase> = fit_cases
            .iter()
            .filter(|h| bucket(h.points) == b)
            .map(|h| h.case.clone())
            .collect();
        temps.push(fit_temperatures(&cases, HALVES)?);
    }
    let per_case = |h: &HeldOut| temps[bucket(h.points)];
    let nll = |t: &dyn Fn(&HeldOut) -> Temperatures| -> f64 {
        cal_cases
            .iter()
            .map(|h| mean_nlls(std::slice::from_ref(&h.case), HALVES, &t(h)).0)
            .sum::<f64>()
            / cal_cases.len().max(1) as f64
    };
    outln!(
        "view-dependent temperatures (crop points < {}, < {}, ≥ {} on {}): {}",
        edges[0],
        edges[1],
        edges[1],
        a.split,
        temps
            .iter()
            .map(|t| format!("T {:.2} / {:.2}", t.revolution, t.reflection))
            .collect::<Vec<_>>()
            .join(", ")
    );
    outln!(
        "on {}: mean −ln p(true bin) {:.4} global, {:.4} by crop points",
        a.cal_split,
        nll(&|_| *global),
        nll(&per_case)
    );
    let (global_cal, view_cal) = (
        calibrated(grid, cal_cases, |_| *global)?,
        calibrated(grid, cal_cases, per_case)?,
    );
    for policy in policies {
        let (g, v) = (
            confidences(policy, &global_cal)?,
            confidences(policy, &view_cal)?,
        );
        let (cg, cv) = (
            certify_at_least(&g, a.target, a.alpha, a.min_tau)?,
            certify_at_least(&v, a.target, a.alpha, a.min_tau)?,
        );
        outln!(
            "  {}: ECE {:.4} global, {:.4} by crop points; certified coverage {:.1} % ({} wrong) global, {:.1} % ({} wrong) by crop points",
            policy.label(),
            expected_calibration_error(&g, RELIABILITY_BINS),
            expected_calibration_error(&v, RELIABILITY_BINS),
            100.0 * cg.decisions as f64 / g.len().max(1) as f64,
            cg.errors,
            100.0 * cv.decisions as f64 / v.len().max(1) as f64,
            cv.errors
        );
    }
    Ok(())
}
