//! The geometric evidence's weights, fitted on the fitting split's cases: within a reflection
//! half by −ln p(true revolution | true reflection), and in the halves' masses by the
//! one-standard-error rule (docs/evidence.md).

use opde_eval::{CalibrationCase, Temperatures, fit_temperatures, mean_nlls, paired_difference};
use opde_model::EvidenceTerm;

use super::{CalibrateSettings, HALVES, HeldOut, ReflectionEvidence};
use crate::error::Result;
use crate::model::Model;

/// Evidence weights tried (raw-logit units per nat of evidence; the temperatures scale on
/// top): from nothing to the evidence dominating.
pub const EVIDENCE_WEIGHTS: [f32; 14] = [
    0.0, 1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0,
];

/// One weight within a half: the temperatures refitted and the mean losses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WeightRow {
    pub weight: f32,
    pub temperatures: Temperatures,
    /// Mean −ln p(true bin) and −ln p(true reflection).
    pub bin_nll: f64,
    pub reflection_nll: f64,
}

/// One weight in the halves' masses (`--reflection-evidence fit`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReflectionRow {
    pub weight: f32,
    pub reflection_temperature: f32,
    pub reflection_nll: f64,
    /// Above the lowest mean −ln p(true reflection), and its standard error.
    pub gap: f64,
    pub standard_error: f64,
    pub bin_nll: f64,
}

/// The search and its result.
pub struct WeightSearch {
    pub term: EvidenceTerm,
    pub cases: usize,
    pub within: Vec<WeightRow>,
    pub reflection: Option<Vec<ReflectionRow>>,
}

impl WeightSearch {
    /// The tables and the choice, Markdown (as `opde calibrate` prints them).
    pub fn markdown(&self) -> String {
        let rows: Vec<String> = self
            .within
            .iter()
            .map(|r| {
                format!(
                    "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
                    r.weight,
                    r.temperatures.revolution,
                    r.temperatures.reflection,
                    r.bin_nll,
                    r.reflection_nll,
                    r.bin_nll - r.reflection_nll
                )
            })
            .collect();
        let within = format!(
            "evidence weights ({}), fitted on {} cases.

Within a reflection half (one weight for both, chosen by −ln p(true revolution | reflection)):

| weight | T revolution | T reflection | −ln p(true bin) | −ln p(true reflection) | −ln p(true revolution \\| reflection) |
|---|---|---|---|---|---|
{}
",
            if self.term.network {
                "network + evidence"
            } else {
                "evidence alone"
            },
            self.cases,
            rows.join("\n"),
        );
        match &self.reflection {
            None => format!("{within}\nchosen: {}\n", self.term.describe()),
            Some(rows) => {
                let rows: Vec<String> = rows
                    .iter()
                    .map(|r| {
                        format!(
                            "| {} | {:.3} | {:.3} | {:.4} ± {:.4} | {:.3} |",
                            r.weight,
                            r.reflection_temperature,
                            r.reflection_nll,
                            r.gap,
                            r.standard_error,
                            r.bin_nll
                        )
                    })
                    .collect();
                format!(
                    "{within}\nIn the reflection halves' masses (weight within a half {}; chosen: the smallest within one standard error of the lowest −ln p(true reflection)):

| reflection weight | T reflection | −ln p(true reflection) | above the lowest (± standard error) | −ln p(true bin) |
|---|---|---|---|---|
{}

chosen: {}
",
                    self.term.weight,
                    rows.join("\n"),
                    self.term.describe()
                )
            }
        }
    }
}

/// Under one evidence term: the fitting split's cases, their fitted temperatures, the mean
/// −ln p(true bin) and the mean −ln p(true reflection).
struct Fitted {
    cases: Vec<CalibrationCase>,
    temperatures: Temperatures,
    bin_nll: f64,
    reflection_nll: f64,
}

/// Fits the evidence weights on the fitting split's cases over [`EVIDENCE_WEIGHTS`], the
/// temperatures refitted for every value (with the network, 0 is among the weights, so the
/// evidence is used only where it helps). The weight within a reflection half: by the mean
/// −ln p(true revolution | true reflection) (the bin's −ln p less the reflection's). The weight
/// in the two halves' masses: with the network and `ReflectionEvidence::None`, 0 (the network
/// decides the reflection); by the evidence alone, the same as within; with `Fit`, the smallest
/// whose mean −ln p(true reflection) is within one standard error (of the per-case differences)
/// of the lowest. The evidence's part in the reflection, a sum over hundreds of points, errs
/// confidently when it errs, which a mean −ln p does not see (docs/evidence.md). Leaves the
/// model and the cases with the result. `None` for a model without evidence.
pub(super) fn fit_evidence_weight(
    s: &CalibrateSettings,
    model: &mut Model,
    cases: &mut [HeldOut],
) -> Result<Option<WeightSearch>> {
    let Some(mut term) = model.meta().evidence else {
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
        Ok(Fitted {
            cases: plain,
            temperatures: t,
            bin_nll: bin,
            reflection_nll: reflection,
        })
    };
    let mut within = Vec::new();
    for &w in &weights {
        let f = score(&EvidenceTerm {
            weight: w,
            reflection_weight: None,
            ..term
        })?;
        within.push(WeightRow {
            weight: w,
            temperatures: f.temperatures,
            bin_nll: f.bin_nll,
            reflection_nll: f.reflection_nll,
        });
    }
    let best = within
        .iter()
        .min_by(|a, b| (a.bin_nll - a.reflection_nll).total_cmp(&(b.bin_nll - b.reflection_nll)))
        .expect("at least one weight");
    term.weight = best.weight;
    let reflection = if !term.network || s.reflection_evidence == ReflectionEvidence::None {
        term.reflection_weight = Some(if term.network { 0.0 } else { term.weight });
        None
    } else {
        Some(fit_reflection_weight(&mut term, &weights, &score)?)
    };
    for h in cases.iter_mut() {
        h.case = CalibrationCase::new(h.logits(Some(&term)), h.case.truth)?;
    }
    let predictor = model.predictor_mut();
    let (_, evidence) = predictor
        .take_evidence()
        .expect("the predictor has the evidence");
    predictor.set_evidence(Some((term, evidence)));
    Ok(Some(WeightSearch {
        term,
        cases: cases.len(),
        within,
        reflection,
    }))
}

/// `ReflectionEvidence::Fit`: sets `term`'s reflection weight to the smallest of `weights`
/// whose mean −ln p(true reflection) (temperatures refitted by `score`) is within one standard
/// error of the lowest; returns the search.
fn fit_reflection_weight(
    term: &mut EvidenceTerm,
    weights: &[f32],
    score: &dyn Fn(&EvidenceTerm) -> Result<Fitted>,
) -> Result<Vec<ReflectionRow>> {
    // Per weight: T reflection, −ln p(true bin), −ln p(true reflection) per case.
    let mut searched = Vec::new();
    for &w in weights {
        let f = score(&EvidenceTerm {
            reflection_weight: Some(w),
            ..*term
        })?;
        let per_case: Vec<f64> = f
            .cases
            .iter()
            .map(|c| mean_nlls(std::slice::from_ref(c), HALVES, &f.temperatures).1)
            .collect();
        searched.push((w, f.temperatures.reflection, f.bin_nll, per_case));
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
        rows.push(ReflectionRow {
            weight: *w,
            reflection_temperature: *t_refl,
            reflection_nll: mean(per_case),
            gap,
            standard_error: se,
            bin_nll: *bin,
        });
    }
    term.reflection_weight = Some(chosen.expect("the lowest is within its own error"));
    Ok(rows)
}
