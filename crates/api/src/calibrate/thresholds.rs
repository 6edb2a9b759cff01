//! Certified decision thresholds on the cal split, what a missing cal split would need, and the
//! view-dependent temperatures measured against the global pair.

use opde_data::bop::SplitDigest;
use opde_eval::{
    CalibrationCase, Policy, PoseDistribution, RELIABILITY_BINS, RevolutionCheck, ScoredCase,
    Temperatures, certify_at_least, expected_calibration_error, fit_revolution_power,
    fit_temperatures, mean_nlls, scene_bootstrap,
};
use opde_geom::{Bin, CandidateGrid};
use opde_model::{Certification, CertifiedRule, DataRef, Envelope, not_certified_reason};

use super::{CalibrateSettings, HALVES, HeldOut};
use crate::error::Result;

/// Cases per scene among the scenes the cases came from (with a limit, not every scene of the
/// split gave cases).
fn cases_per_scene(cases: &[HeldOut]) -> f64 {
    let scenes: std::collections::BTreeSet<u32> = cases.iter().map(|h| h.scene).collect();
    cases.len() as f64 / scenes.len().max(1) as f64
}

/// Each case's distribution checked against its evidence's revolution peaks, as
/// `Predictor::score` checks it under an envelope that gates the revolution (`cases`: the
/// held-out cases `calibrated` came from, in order). A case without evidence gets no check
/// (the envelope's fit gives no revolution gate then).
fn with_revolution_checks(calibrated: Vec<Calibrated>, cases: &[HeldOut]) -> Vec<Calibrated> {
    calibrated
        .into_iter()
        .zip(cases)
        .map(
            |(c, h)| match h.evidence.as_deref().and_then(RevolutionCheck::from_scores) {
                Some(check) => Calibrated {
                    d: c.d.with_revolution_check(check),
                    ..c
                },
                None => c,
            },
        )
        .collect()
}

/// A held-out case under some temperatures: its scene, calibrated distribution and true bin.
pub(super) struct Calibrated {
    scene: u32,
    d: PoseDistribution,
    truth: Bin,
}

/// Every case's distribution under its temperatures (`t` per case), computed once for all rules.
pub(super) fn calibrated(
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

/// The cases with each half's revolution raised to the power `k` (a rule's own temperature).
fn with_power(cases: &[Calibrated], k: f32) -> Vec<Calibrated> {
    cases
        .iter()
        .map(|c| Calibrated {
            scene: c.scene,
            d: c.d.with_revolution_power(k),
            truth: c.truth,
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
pub(super) fn confidences(policy: &Policy, cases: &[Calibrated]) -> Result<Vec<ScoredCase>> {
    Ok(scored(policy, cases)?.into_iter().map(|(_, c)| c).collect())
}

/// The certificate of every rule on cal, as model.json keeps it, with what it was made on.
pub struct CertificationTable {
    pub split: String,
    pub cases: usize,
    pub per_scene: f64,
    pub certification: Certification,
}

impl CertificationTable {
    /// The header and the table, as `opde calibrate` prints them.
    pub fn markdown(&self) -> String {
        let c = &self.certification;
        let mut out = format!(
            "certification on {} ({}): {} cases ({:.1} per scene), precision target {:.1} % with {:.0} % confidence (≥ {} decisions all right), no threshold below {}, one initial pose per instance\n\n",
            self.split,
            c.data.describe(),
            self.cases,
            self.per_scene,
            c.target * 100.0,
            (1.0 - c.alpha) * 100.0,
            opde_eval::min_decisions(c.target, c.alpha),
            c.min_tau
        ) + &format!("{}\n\n", c.covers());
        out.push_str(&format!(
            "| rule | certified τ | decided | wrong | coverage % | precision ≥ (one-sided {:.0} %) | scene bootstrap: 5th pct. of the bound |\n|---|---|---|---|---|---|---|\n",
            (1.0 - c.alpha) * 100.0
        ));
        for rule in &c.rules {
            let cert = &rule.certificate;
            let mut name = rule.rule.clone();
            if cert.target != c.target {
                name.push_str(&format!(" (target {:.1} %)", cert.target * 100.0));
            }
            if let Some(k) = rule.revolution_power {
                name.push_str(&format!(" (own temperature: revolution ×{k:.2})"));
            }
            out.push_str(&match cert.threshold {
                Some(th) => format!(
                    "| {name} | {th:.4} | {} | {} | {:.1} | {:.2} % | {} |\n",
                    cert.decisions,
                    cert.errors,
                    100.0 * cert.decisions as f64 / cert.cases as f64,
                    100.0 * cert.precision_lower_bound,
                    rule.bootstrap.map_or("–".into(), |b| format!(
                        "{:.2} % ({} resamples of {} scenes)",
                        100.0 * b.bound_p05,
                        b.reps,
                        b.scenes
                    ))
                ),
                None => format!(
                    "| {name} | not certified: decides nothing | 0 | 0 | 0.0 | – | {} |\n",
                    not_certified_reason(rule, Some(self.per_scene))
                ),
            });
        }
        out
    }
}

/// What certification runs on: the cal cases behind the envelope's gates (none certifies
/// nothing), the fitting split's cases (none with kept temperatures) and the envelope the
/// certificate covers.
pub(super) struct CertifyOn<'a> {
    pub cal: &'a [HeldOut],
    pub fit: Option<&'a [HeldOut]>,
    pub envelope: Option<&'a Envelope>,
    pub digest: &'a SplitDigest,
}

/// Each rule's certificate on the cal cases of `on`, their windowed decisions checked as the
/// envelope's revolution gate checks them where it has one (a refused one never decides); a
/// rule that merges bins first gets its own revolution temperature, fitted on the fitting
/// split's cases, and is certified with it.
pub(super) fn certify_rules(
    s: &CalibrateSettings,
    policies: &[Policy],
    grid: &CandidateGrid,
    t: &Temperatures,
    on: CertifyOn<'_>,
) -> Result<CertificationTable> {
    let CertifyOn {
        cal: cases,
        fit,
        envelope,
        digest,
    } = on;
    let mut cal = calibrated(grid, cases, |_| *t)?;
    if envelope.is_some_and(|e| e.revolution_agree_share.is_some()) {
        cal = with_revolution_checks(cal, cases);
    }
    let fitted: Vec<(PoseDistribution, Bin)> = match fit {
        Some(f) => calibrated(grid, f, |_| *t)?
            .into_iter()
            .map(|c| (c.d, c.truth))
            .collect(),
        None => Vec::new(),
    };
    let mut rules = Vec::new();
    for (policy, name) in policies.iter().zip(&s.rules) {
        let target = s.target_for(name);
        let revolution_power = fit_revolution_power(policy, &fitted);
        let sc = match revolution_power {
            Some(k) => scored(policy, &with_power(&cal, k))?,
            None => scored(policy, &cal)?,
        };
        let plain: Vec<ScoredCase> = sc.iter().map(|(_, c)| *c).collect();
        let certificate = certify_at_least(&plain, target, s.alpha, s.min_tau)?;
        let bootstrap = certificate
            .threshold
            .and_then(|th| scene_bootstrap(&sc, th, s.alpha, s.bootstrap, s.seed));
        let coverage_at_target = plain
            .iter()
            .filter(|c| c.confidence >= target as f32)
            .count() as f64
            / plain.len().max(1) as f64;
        rules.push(CertifiedRule {
            rule: policy.label(),
            window_deg: policy.window_deg(),
            certificate,
            bootstrap,
            coverage_at_target,
            revolution_power,
        });
    }
    Ok(CertificationTable {
        split: s.cal_split.clone(),
        cases: cases.len(),
        per_scene: cases_per_scene(cases),
        certification: Certification {
            target: s.target,
            alpha: s.alpha,
            min_tau: s.min_tau,
            revolution_temperature: t.revolution,
            reflection_temperature: t.reflection,
            data: DataRef::Digest(digest.clone()),
            pose_noise: s.pose_noise,
            seed: s.seed,
            min_visib: s.min_visib,
            rules,
            envelope: envelope.cloned(),
        },
    })
}

/// Without a cal split nothing is certified; per rule, its coverage at τ = the target on the
/// fitting split and the cal scenes certifying it would need.
pub struct NoCalSplit {
    pub data: std::path::PathBuf,
    pub cal_split: String,
    pub fit_split: String,
    pub target: f64,
    /// `(rule, coverage, cal scenes needed)`; no count where the rule decides nothing.
    pub rules: Vec<(String, f64, Option<f64>)>,
}

impl NoCalSplit {
    /// The warning, one line per rule after the first.
    pub fn lines(&self) -> Vec<String> {
        let mut out = vec![format!(
            "{} has no {:?} split: the decision thresholds are not certified, and every rule decides at τ = 0.99 unproven",
            self.data.display(),
            self.cal_split
        )];
        for (label, coverage, need) in &self.rules {
            out.push(match need {
                Some(n) => format!(
                    "  {label}: covers {:.1} % of {} at τ {}: certifying it needs ≈ {n:.0} cal scenes (opde synth --cal-scenes N, same seed and object)",
                    coverage * 100.0,
                    self.fit_split,
                    self.target
                ),
                None => format!(
                    "  {label}: decides nothing on {} at τ {}: no cal split would certify it yet",
                    self.fit_split, self.target
                ),
            });
        }
        out
    }
}

pub(super) fn no_cal_split(
    s: &CalibrateSettings,
    policies: &[Policy],
    grid: &CandidateGrid,
    t: &Temperatures,
    cases: &[HeldOut],
) -> Result<NoCalSplit> {
    let mut out = NoCalSplit {
        data: s.data.clone(),
        cal_split: s.cal_split.clone(),
        fit_split: s.split.clone(),
        target: s.target,
        rules: Vec::new(),
    };
    if cases.is_empty() {
        return Ok(out);
    }
    let per_scene = cases_per_scene(cases);
    let fitted = calibrated(grid, cases, |_| *t)?;
    for (policy, name) in policies.iter().zip(&s.rules) {
        let target = s.target_for(name);
        let need = opde_eval::min_decisions(target, s.alpha) as f64;
        let sc = scored(policy, &fitted)?;
        let coverage = sc
            .iter()
            .filter(|(_, c)| c.confidence >= target as f32)
            .count() as f64
            / sc.len() as f64;
        let scenes = (coverage > 0.0).then(|| (need / coverage / per_scene).ceil());
        out.rules.push((policy.label(), coverage, scenes));
    }
    Ok(out)
}

/// Temperatures by tercile of the crop's point count against the global pair, on cal.
pub struct ViewTemperatures {
    pub text: String,
}

/// Calibration that depends on the view (issue 12, item 3), as a measurement: one pair of
/// temperatures per tercile of the crop's point count (how much of the part the view shows),
/// fitted on the fitting split, against the global pair, judged on cal/ by the NLL, the ECE and
/// the certified coverage. Reported only; model.json keeps the global pair. `None` with fewer
/// than 30 fitting cases.
pub(super) fn by_crop_points(
    s: &CalibrateSettings,
    policies: &[Policy],
    grid: &CandidateGrid,
    global: &Temperatures,
    fit_cases: &[HeldOut],
    cal_cases: &[HeldOut],
) -> Result<Option<ViewTemperatures>> {
    let mut counts: Vec<usize> = fit_cases.iter().map(|h| h.points).collect();
    counts.sort_unstable();
    if counts.len() < 30 {
        return Ok(None);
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
    let mut text = format!(
        "view-dependent temperatures (crop points < {}, < {}, ≥ {} on {}): {}\n",
        edges[0],
        edges[1],
        edges[1],
        s.split,
        temps
            .iter()
            .map(|t| format!("T {:.2} / {:.2}", t.revolution, t.reflection))
            .collect::<Vec<_>>()
            .join(", ")
    );
    text.push_str(&format!(
        "on {}: mean −ln p(true bin) {:.4} global, {:.4} by crop points\n",
        s.cal_split,
        nll(&|_| *global),
        nll(&per_case)
    ));
    let (global_cal, view_cal) = (
        calibrated(grid, cal_cases, |_| *global)?,
        calibrated(grid, cal_cases, per_case)?,
    );
    for (policy, name) in policies.iter().zip(&s.rules) {
        let target = s.target_for(name);
        let (g, v) = (
            confidences(policy, &global_cal)?,
            confidences(policy, &view_cal)?,
        );
        let (cg, cv) = (
            certify_at_least(&g, target, s.alpha, s.min_tau)?,
            certify_at_least(&v, target, s.alpha, s.min_tau)?,
        );
        text.push_str(&format!(
            "  {}: ECE {:.4} global, {:.4} by crop points; certified coverage {:.1} % ({} wrong) global, {:.1} % ({} wrong) by crop points\n",
            policy.label(),
            expected_calibration_error(&g, RELIABILITY_BINS),
            expected_calibration_error(&v, RELIABILITY_BINS),
            100.0 * cg.decisions as f64 / g.len().max(1) as f64,
            cg.errors,
            100.0 * cv.decisions as f64 / v.len().max(1) as f64,
            cv.errors
        ));
    }
    Ok(Some(ViewTemperatures { text }))
}
