//! Calibrating and certifying a model: its two temperatures (and, for a model with the
//! geometric evidence, the evidence's weights) fitted on one held-out split, each rule's decision
//! threshold certified on another, `cal/` (fixed-sequence Learn-then-Test,
//! `opde_eval::certify`), both written into its `model.json`; the reliability diagram and the
//! expected calibration error before and after.
//!
//! ```no_run
//! use opde_api::{CalibrateSettings, Model, calibrate};
//! # fn main() -> Result<(), opde_api::ApiError> {
//! let model = Model::load_cpu("run/best".as_ref())?;
//! let run = calibrate(model, &CalibrateSettings::new("data/obj2".as_ref()), &|_, _, _| {})?;
//! if let Some(table) = &run.certification {
//!     print!("{}", table.markdown()); // each rule's certified τ, or why it is not
//! }
//! # Ok(()) }
//! ```

mod cases;
mod envelope;
mod thresholds;
mod weights;

use std::path::{Path, PathBuf};

use opde_data::bop::{BopDataset, SplitDigest};
use opde_eval::{
    CalibrationCase, Evaluation, Policy, PoseDistribution, RELIABILITY_BINS, ReliabilityPanel,
    Temperatures, expected_calibration_error, fit_temperatures, mean_nlls, plot_reliability,
};
use opde_geom::PoseNoise;
use opde_model::{Calibration, DataRef, EvidenceTerm, GeometricEvidence, ModelMeta};

pub use cases::HeldOut;
pub use thresholds::{CertificationTable, NoCalSplit, ViewTemperatures};
pub use weights::{ReflectionRow, WeightRow, WeightSearch};

use crate::error::{ApiError, Result};
use crate::model::Model;

const HALVES: usize = 2;

/// How calibration sets a model's geometric evidence term.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EvidenceMode {
    /// The network alone.
    None,
    /// The network's logits plus the weighted evidence.
    With,
    /// The evidence alone: the geometric reference.
    Only,
}

/// Whether the evidence weighs the reflection halves (with the network).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReflectionEvidence {
    /// The network alone weighs the halves (reflection weight 0).
    None,
    /// The halves' weight is fitted on the fitting split.
    Fit,
}

/// The share of the fitting split's cases the envelope covers by default: on o2-cert/val (the
/// shipped object-2's fitting split; 653 cases per condition), the largest of 0.90, 0.93,
/// 0.95, 0.97, 0.98 and 0.99 that added no wrong decision to any condition of the shift suite
/// (0.98 added one reflection at ×1 and with heavy tails, 0.99 one under ×2 and one under ×3;
/// docs/robustness.md). Chosen there, never on a test split.
pub const DEFAULT_ENVELOPE: f32 = 0.97;

pub use envelope::{EnvelopeShares, PITCH_SLACK};

/// `--target`: the precision every rule must reach and per-rule ones.
#[derive(Debug, Clone, PartialEq)]
pub struct Targets {
    pub all: f64,
    pub rules: Vec<(String, f64)>,
}

impl std::str::FromStr for Targets {
    type Err = ApiError;

    /// A precision for every rule (`0.99`), per-rule ones (`pose=0.995`), or both
    /// (`0.99,pose=0.995`), in the rule names of `--rules`; every rule not named gets 0.99 when
    /// no plain number is given.
    fn from_str(text: &str) -> Result<Self> {
        let (all, rules) = parse_targets(text)?;
        Ok(Self { all, rules })
    }
}

fn parse_targets(text: &str) -> Result<(f64, Vec<(String, f64)>)> {
    let bad = |m: String| Err(ApiError::Settings(m));
    let number = |t: &str| -> Result<f64> {
        t.trim().parse::<f64>().map_err(|_| {
            ApiError::Settings(format!(
                "--target {text:?}: {t:?} is not a number (give 0.99, or RULE=0.995 per rule)"
            ))
        })
    };
    let (mut default, mut rules) = (None, Vec::<(String, f64)>::new());
    for item in text.split(',').map(str::trim).filter(|i| !i.is_empty()) {
        match item.split_once('=') {
            Some((rule, t)) => {
                let rule = rule.trim().to_string();
                if rules.iter().any(|(r, _)| *r == rule) {
                    return bad(format!("--target {text:?} names {rule:?} twice"));
                }
                rules.push((rule, number(t)?));
            }
            None if default.is_some() => {
                return bad(format!(
                    "--target {text:?} gives two targets for every rule"
                ));
            }
            None => default = Some(number(item)?),
        }
    }
    if default.is_none() && rules.is_empty() {
        return bad(format!("--target {text:?} gives no target"));
    }
    Ok((default.unwrap_or(0.99), rules))
}

/// What to calibrate on and how; the defaults are `opde calibrate`'s.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrateSettings {
    pub data: PathBuf,
    /// The split the temperatures are fitted on.
    pub split: String,
    /// The split the thresholds are certified on.
    pub cal_split: String,
    pub keep_temperatures: bool,
    /// `None`: as the model has it.
    pub evidence: Option<EvidenceMode>,
    pub reflection_evidence: ReflectionEvidence,
    /// The precision every rule must reach unless `rule_targets` names it.
    pub target: f64,
    /// Per-rule targets (`--target pose=0.995,reflection=0.99`), by the rule's name in `rules`.
    pub rule_targets: Vec<(String, f64)>,
    pub alpha: f64,
    pub min_tau: f32,
    pub rules: Vec<String>,
    pub window_deg: f32,
    pub bootstrap: usize,
    /// The reliability diagram (default: `model/reliability.png`, none on a dry run).
    pub plot: Option<PathBuf>,
    pub limit: Option<usize>,
    pub min_visib: f32,
    pub seed: u64,
    pub pose_noise: PoseNoise,
    pub view_temperatures: bool,
    /// The envelope (docs/robustness.md): the share of the fitting split's scored cases whose
    /// view pins the axis at least as well as the gate then demands; `None`: no envelope.
    pub envelope: Option<EnvelopeShares>,
    /// Compute and report, but leave the model folder as it was.
    pub dry_run: bool,
}

impl CalibrateSettings {
    pub fn new(data: &Path) -> Self {
        Self {
            data: data.to_path_buf(),
            split: "val".into(),
            cal_split: "cal".into(),
            keep_temperatures: false,
            evidence: None,
            reflection_evidence: ReflectionEvidence::None,
            target: 0.99,
            rule_targets: Vec::new(),
            alpha: 0.05,
            min_tau: 0.9,
            rules: vec!["reflection".into(), "pose".into()],
            window_deg: opde_eval::DEFAULT_WINDOW_DEG,
            bootstrap: 1000,
            plot: None,
            limit: None,
            min_visib: 0.5,
            seed: 1,
            pose_noise: PoseNoise::default(),
            view_temperatures: false,
            envelope: Some(EnvelopeShares::both(DEFAULT_ENVELOPE)),
            dry_run: false,
        }
    }

    /// The precision `rule` (a name of `rules`) must reach: its own target, else `target`.
    pub fn target_for(&self, rule: &str) -> f64 {
        self.rule_targets
            .iter()
            .find(|(r, _)| r == rule)
            .map_or(self.target, |(_, t)| *t)
    }

    /// Checks the numbers and the split policy (a threshold is never certified on data the
    /// model was trained, checkpointed or calibrated on, nor on test); returns warnings.
    pub fn validate(&self) -> Result<Vec<String>> {
        let bad = |m: String| Err(ApiError::Settings(m));
        let open_unit = |x: f64| x > 0.0 && x < 1.0;
        if !open_unit(self.target) || !open_unit(self.alpha) {
            return bad(format!(
                "--target ({}) and --alpha ({}) must lie strictly between 0 and 1",
                self.target, self.alpha
            ));
        }
        for (rule, t) in &self.rule_targets {
            if !open_unit(*t) {
                return bad(format!(
                    "--target {rule}={t}: a precision target lies strictly between 0 and 1"
                ));
            }
            if !self.rules.contains(rule) {
                return bad(format!(
                    "--target {rule}={t}: {rule:?} is not among the rules certified (--rules {})",
                    self.rules.join(",")
                ));
            }
        }
        if !(0.0..=1.0).contains(&self.min_visib) {
            return bad(format!(
                "--min-visib must be within [0, 1], got {}",
                self.min_visib
            ));
        }
        if !(0.5..1.0).contains(&self.min_tau) {
            return bad(format!(
                "--min-tau must be within [0.5, 1), got {}",
                self.min_tau
            ));
        }
        if self.bootstrap > 100_000 {
            return bad(format!(
                "--bootstrap must be at most 100000, got {}",
                self.bootstrap
            ));
        }
        let mut warnings = Vec::new();
        if self.split == "test" && !self.keep_temperatures {
            warnings.push("fitting the temperatures on the test split makes its later coverage/precision optimistic: use a held-out split (opde synth --val-scenes N writes val/)".to_string());
        }
        if self.rules.is_empty() {
            return bad("--rules names no rule: give reflection, pose or N-fold".into());
        }
        let why = match self.cal_split.as_str() {
            "train" => Some("the model was trained on it"),
            "val" => Some(
                "training chose the model's checkpoint on it and calibrate fits the temperatures on it",
            ),
            "test" => Some(
                "the thresholds must be frozen before test is read, and test must stay unseen to report on",
            ),
            s if s == self.split && !self.keep_temperatures => {
                Some("the temperatures are fitted on it (--split)")
            }
            _ => None,
        };
        if let Some(why) = why {
            return bad(format!(
                "refusing to certify thresholds on split {:?}: {why}; certify on a held-out split of its own (opde synth --cal-scenes N writes cal/)",
                self.cal_split
            ));
        }
        Ok(warnings)
    }
}

/// The temperatures fitted, with the tables before and after at τ = the target.
pub struct TemperatureFit {
    pub split: String,
    pub data: DataRef,
    pub cases: usize,
    pub temperatures: Temperatures,
    pub calibration: Calibration,
    pub before: Evaluation,
    pub after: Evaluation,
}

/// One rule's expected calibration error before and after, on the split it was judged on.
pub struct ReliabilityLine {
    pub task: String,
    pub before: f64,
    pub after: f64,
    pub cases: usize,
}

/// Everything a calibration did, in the order it did it.
pub struct CalibrationRun {
    pub warnings: Vec<String>,
    /// The evidence's description and how long its table took to build.
    pub evidence_built: Option<(String, f64)>,
    /// With `keep_temperatures`: the model's calibration note.
    pub kept: Option<String>,
    pub weights: Option<WeightSearch>,
    pub fit: Option<TemperatureFit>,
    pub certification: Option<CertificationTable>,
    pub no_cal_split: Option<NoCalSplit>,
    pub view_temperatures: Option<ViewTemperatures>,
    /// The envelope fitted on the fitting split (the thresholds were certified behind it).
    pub envelope: Option<opde_model::Envelope>,
    /// The split the reliability was judged on.
    pub reliability_split: String,
    pub reliability: Vec<ReliabilityLine>,
    pub plot: Option<PathBuf>,
    /// The model's metadata as calibrated (written unless a dry run).
    pub meta: ModelMeta,
    /// Whether model.json was written.
    pub written: bool,
}

/// Calibrates `model` (loaded from its folder, which receives the result unless a dry run);
/// `progress(split, done, total)` while the held-out cases are scored.
pub fn calibrate(
    mut model: Model,
    s: &CalibrateSettings,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> Result<CalibrationRun> {
    let mut warnings = s.validate()?;
    let grid = *model.grid();
    let twin = model.meta().object.ends_twin_deg();
    let policies: Vec<Policy> = s
        .rules
        .iter()
        .map(|r| Policy::for_part(r, s.target_for(r) as f32, s.window_deg, twin))
        .collect::<Result<_, _>>()?;
    for p in &policies {
        p.validate(grid.revolutions())?;
    }
    let dir = model.dir().to_path_buf();
    let ds = BopDataset::new(&s.data);
    let (obj_id, spec) = ds.object(model.meta().obj_id)?;
    model.check_object(&spec)?;
    let (part_mesh, evidence_built) = set_evidence(s, &mut model, &ds, obj_id, &spec)?;
    // Cases are measured without the old envelope's gate: a new one is fitted below.
    model.predictor_mut().set_envelope_gate(None);
    let mut meta = model.meta().clone();
    let cal_exists = s.data.join(&s.cal_split).is_dir();
    let cal_digest = if cal_exists {
        Some(ds.split_digest(&s.cal_split)?)
    } else {
        None
    };
    let mut run = CalibrationRun {
        warnings: Vec::new(),
        evidence_built,
        kept: None,
        weights: None,
        fit: None,
        certification: None,
        no_cal_split: None,
        view_temperatures: None,
        envelope: None,
        reliability_split: String::new(),
        reliability: Vec::new(),
        plot: None,
        meta: meta.clone(),
        written: false,
    };

    // 1. The temperatures, on the fitting split.
    let (temps, fit_cases) = if s.keep_temperatures {
        refuse_fitted_on(&meta, cal_digest.as_ref())?;
        run.kept = Some(meta.calibration_note());
        (meta.temperatures(), None)
    } else {
        let fit_digest = ds.split_digest(&s.split)?;
        if let Some(cal) = &cal_digest
            && cal.sha256 == fit_digest.sha256
        {
            return Err(ApiError::Settings(format!(
                "{}: splits {:?} and {:?} hold the same scenes: the thresholds must be certified on scenes the temperatures were not fitted on",
                s.data.display(),
                s.split,
                s.cal_split
            )));
        }
        let mut cases = cases::held_out(&model, &ds, obj_id, &s.split, s, progress)?;
        if let Some(search) = weights::fit_evidence_weight(s, &mut model, &mut cases)? {
            meta.evidence = Some(search.term);
            run.weights = Some(search);
        }
        let fit = fit(s, &spec.name, &grid, &policies, &cases, fit_digest)?;
        meta.calibration = Some(fit.calibration.clone());
        let t = fit.temperatures;
        run.fit = Some(fit);
        (t, Some(cases))
    };

    // 2. The envelope, on the fitting split; the thresholds behind it, on cal/.
    meta.certification = None;
    let envelope = match (s.envelope, &cal_digest) {
        (Some(q), Some(_)) if meta.config.refine_axis => {
            let fitted = match &fit_cases {
                Some(c) => envelope::fit(c, q, &temps, &grid, ds.split_digest(&s.split)?)?,
                None => envelope::fit(
                    &cases::held_out(&model, &ds, obj_id, &s.split, s, progress)?,
                    q,
                    &temps,
                    &grid,
                    ds.split_digest(&s.split)?,
                )?,
            };
            if q.ends && fitted.ends_agree_share.is_none() {
                warnings.push(
                    "no ends gate: the model scores without the geometric evidence, which the gate compares the network's end with".into(),
                );
            }
            if q.revolution && fitted.revolution_agree_share.is_none() {
                warnings.push(
                    "no revolution gate: the model scores without the geometric evidence, whose revolution the gate compares a decided window with".into(),
                );
            }
            run.envelope = Some(fitted.clone());
            Some(fitted)
        }
        (Some(_), Some(_)) => {
            warnings.push(
                "no envelope: the model does not refine the axis, whose fit the envelope gates"
                    .into(),
            );
            None
        }
        _ => None,
    };
    let (rel_cases, rel_split) = match &cal_digest {
        Some(digest) => {
            let mut cases = cases::held_out(&model, &ds, obj_id, &s.cal_split, s, progress)?;
            if cases.is_empty() {
                return Err(ApiError::Settings(format!(
                    "{}: no usable instance in split {:?} to certify on",
                    s.data.display(),
                    s.cal_split
                )));
            }
            if let Some(e) = &envelope {
                // Gated cases are never decided: certified on the cases the gate lets through.
                cases.retain(|c| envelope::inside(c, e, &temps));
                if cases.is_empty() {
                    warnings.push(format!(
                        "every case of {:?} lies outside the envelope: nothing is certified (the model decides nothing)",
                        s.cal_split
                    ));
                }
            }
            let table = thresholds::certify_rules(
                s,
                &policies,
                &grid,
                &temps,
                thresholds::CertifyOn {
                    cal: &cases,
                    fit: fit_cases.as_deref(),
                    envelope: envelope.as_ref(),
                    digest,
                },
            )?;
            meta.certification = Some(table.certification.clone());
            run.certification = Some(table);
            (cases, s.cal_split.clone())
        }
        None => {
            let cases = fit_cases.clone().unwrap_or_default();
            run.no_cal_split = Some(thresholds::no_cal_split(
                s, &policies, &grid, &temps, &cases,
            )?);
            (cases, s.split.clone())
        }
    };
    if s.view_temperatures {
        match (&fit_cases, &cal_digest) {
            (Some(fit), Some(_)) => {
                match thresholds::by_crop_points(s, &policies, &grid, &temps, fit, &rel_cases)? {
                    Some(v) => run.view_temperatures = Some(v),
                    None => warnings
                        .push("--view-temperatures needs at least 30 fitting cases".into()),
                }
            }
            _ => warnings.push("--view-temperatures needs both the fitting split and cal/ (and no --keep-temperatures)".into()),
        }
    }

    // 3. What calibration did, to look at.
    let panels = reliability_panels(&policies, &grid, &temps, &rel_cases)?;
    run.reliability = panels
        .iter()
        .map(|p| ReliabilityLine {
            task: p.task.clone(),
            before: expected_calibration_error(&p.before, RELIABILITY_BINS),
            after: expected_calibration_error(&p.after, RELIABILITY_BINS),
            cases: p.after.len(),
        })
        .collect();
    let plot = s
        .plot
        .clone()
        .or_else(|| (!s.dry_run).then(|| dir.join("reliability.png")));
    if let Some(path) = plot
        && !panels.is_empty()
    {
        let title = format!(
            "{}: reliability on {rel_split} (T {:.2} revolution, {:.2} reflection)",
            spec.name, temps.revolution, temps.reflection
        );
        plot_reliability(&path, &title, &panels)?;
        run.plot = Some(path);
    }
    run.reliability_split = rel_split;
    if !s.dry_run {
        match (&part_mesh, model.predictor().evidence()) {
            (Some(mesh), Some(evidence)) => evidence.save(&dir, mesh, &spec)?,
            _ => GeometricEvidence::remove(&dir).map_err(|e| ApiError::write(&dir, e))?,
        }
        meta.write(&dir)?;
        run.written = true;
    }
    run.warnings = warnings;
    run.meta = meta;
    Ok(run)
}

/// Sets the model's evidence term as the settings ask (or as the model has it); returns the
/// part's mesh it scores with (from the dataset, checked against the spec's hash) and the
/// evidence's description with its build time.
#[allow(clippy::type_complexity)]
fn set_evidence(
    s: &CalibrateSettings,
    model: &mut Model,
    ds: &BopDataset,
    obj_id: u32,
    spec: &opde_data::ObjectSpec,
) -> Result<(Option<opde_geom::TriMesh>, Option<(String, f64)>)> {
    let predictor = model.predictor_mut();
    let current = predictor.meta().evidence;
    let now = match current {
        None => EvidenceMode::None,
        Some(t) if t.network => EvidenceMode::With,
        Some(_) => EvidenceMode::Only,
    };
    let mode = s.evidence.unwrap_or(now);
    if mode != EvidenceMode::Only && !predictor.has_network() {
        return Err(ApiError::Settings(format!(
            "--evidence {}: this model has no network (it scores by the part's geometry alone, made without training); calibrate it with --evidence only",
            match mode {
                EvidenceMode::None => "none",
                _ => "with",
            }
        )));
    }
    if s.keep_temperatures && mode != now {
        return Err(ApiError::Settings(format!(
            "--keep-temperatures keeps the model's scoring too: its temperatures were fitted with evidence {now:?}, not {mode:?}; refit them (drop --keep-temperatures)"
        )));
    }
    let network = match mode {
        EvidenceMode::None => {
            predictor.set_evidence(None);
            return Ok((None, None));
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
    let built = (evidence.summary(), started.elapsed().as_secs_f64());
    predictor.set_evidence(Some((term, evidence)));
    Ok((Some(mesh), Some(built)))
}

/// With `keep_temperatures`: refuses a cal split that is the data the temperatures were fitted
/// on.
fn refuse_fitted_on(meta: &ModelMeta, cal: Option<&SplitDigest>) -> Result<()> {
    if let (Some(c), Some(cal)) = (&meta.calibration, cal)
        && let DataRef::Digest(fitted) = &c.data
        && fitted.sha256 == cal.sha256
    {
        return Err(ApiError::Settings(format!(
            "refusing to certify on {}/{}: the model's temperatures were fitted on these very scenes",
            cal.dataset, cal.split
        )));
    }
    Ok(())
}

/// Fits the temperatures, with the tables before and after at τ = the target.
fn fit(
    s: &CalibrateSettings,
    object: &str,
    grid: &opde_geom::CandidateGrid,
    policies: &[Policy],
    cases: &[HeldOut],
    digest: SplitDigest,
) -> Result<TemperatureFit> {
    if cases.is_empty() {
        return Err(ApiError::Settings(format!(
            "{}: no usable instance in split {:?} to fit the temperatures on",
            s.data.display(),
            s.split
        )));
    }
    let plain: Vec<CalibrationCase> = cases.iter().map(|h| h.case.clone()).collect();
    let t = fit_temperatures(&plain, HALVES)?;
    let (before, refl_before) = mean_nlls(&plain, HALVES, &Temperatures::default());
    let (after, refl_after) = mean_nlls(&plain, HALVES, &t);
    let table = |t: &Temperatures| -> Result<Evaluation> {
        let mut eval = Evaluation::new(object, policies.to_vec());
        for c in &plain {
            let d = PoseDistribution::from_logits(*grid, &t.apply(&c.logits, HALVES))?;
            eval.add(&d, grid.bin(c.truth).expect("index from the grid"))?;
        }
        Ok(eval)
    };
    let calibration = Calibration {
        revolution_temperature: t.revolution,
        reflection_temperature: t.reflection,
        data: DataRef::Digest(digest),
        split: s.split.clone(),
        cases: plain.len(),
        nll_before: before,
        nll_after: after,
        reflection_nll_before: refl_before,
        reflection_nll_after: refl_after,
    };
    Ok(TemperatureFit {
        split: s.split.clone(),
        data: calibration.data.clone(),
        cases: plain.len(),
        temperatures: t,
        before: table(&Temperatures::default())?,
        after: table(&t)?,
        calibration,
    })
}

fn reliability_panels(
    policies: &[Policy],
    grid: &opde_geom::CandidateGrid,
    t: &Temperatures,
    cases: &[HeldOut],
) -> Result<Vec<ReliabilityPanel>> {
    if cases.is_empty() {
        return Ok(Vec::new());
    }
    let before = thresholds::calibrated(grid, cases, |_| Temperatures::default())?;
    let after = thresholds::calibrated(grid, cases, |_| *t)?;
    policies
        .iter()
        .map(|p| {
            Ok(ReliabilityPanel {
                task: p.label(),
                before: thresholds::confidences(p, &before)?,
                after: thresholds::confidences(p, &after)?,
            })
        })
        .collect()
}
