//! Coverage and precision per task (the paper's Tables I–III), plus the recall of the most
//! likely reflection and the mean log-likelihood of the true bin.

use opde_geom::Bin;
use serde::{Deserialize, Serialize};

use crate::EvalError;
use crate::certify::{clopper_pearson_lower, clopper_pearson_upper};
use crate::distribution::PoseDistribution;
use crate::policy::{Outcome, Policy};
use crate::rules::Rule;

/// Counts for one task.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Tally {
    pub instances: usize,
    pub decisions: usize,
    pub correct: usize,
}

impl Tally {
    /// Instances with a decision / instances (0 when there are none).
    pub fn coverage(&self) -> f64 {
        if self.instances == 0 {
            0.0
        } else {
            self.decisions as f64 / self.instances as f64
        }
    }

    /// Correct decisions / decisions (`None` without decisions: precision is undefined).
    pub fn precision(&self) -> Option<f64> {
        (self.decisions > 0).then(|| self.correct as f64 / self.decisions as f64)
    }

    /// Certain decisions that were wrong.
    pub fn wrong(&self) -> usize {
        self.decisions - self.correct
    }

    /// The two-sided 95 % Clopper–Pearson interval on the precision (`None` without decisions).
    pub fn precision_interval(&self) -> Option<(f64, f64)> {
        (self.decisions > 0).then(|| {
            (
                clopper_pearson_lower(self.correct, self.decisions, 0.025),
                clopper_pearson_upper(self.correct, self.decisions, 0.025),
            )
        })
    }
}

/// An evaluation of one object under several policies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    pub object: String,
    pub rules: Vec<Rule>,
    pub tallies: Vec<Tally>,
    pub instances: usize,
    /// Instances whose most likely reflection is the true one.
    pub reflection_hits: usize,
    /// Sum of ln p(true bin).
    pub log_likelihood_sum: f64,
    /// Bins of the grid (set by the first instance), for the uniform baseline.
    pub bins: usize,
    /// Instances without a distribution (too few points in the crop): counted in every task as
    /// "no decision", left out of the reflection recall and the log-likelihood.
    #[serde(default)]
    pub without_distribution: usize,
    /// Of those, the instances whose axis refinement failed.
    #[serde(default)]
    pub refinement_failed: usize,
    /// Of those, the instances outside the certificate's envelope.
    #[serde(default)]
    pub outside_envelope: usize,
}

/// Why an instance has no distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unscored {
    /// Too few (distinct) points in the crop.
    Sparse,
    /// The axis refinement found no axis.
    RefinementFailed,
    /// The case lies outside the certificate's envelope (the gate refused it).
    OutsideEnvelope,
}

/// One row of the paper-style table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    pub object: String,
    pub instances: usize,
    pub task: String,
    /// The threshold in force (`None`: the rule is not certified and decides nothing).
    pub tau: Option<f32>,
    pub decisions: usize,
    pub wrong: usize,
    pub coverage_pct: f64,
    pub precision_pct: Option<f64>,
    /// Two-sided 95 % Clopper–Pearson interval on the precision, percent.
    pub precision_interval_pct: Option<(f64, f64)>,
}

impl Evaluation {
    /// An evaluation of policies at the τ they hold.
    pub fn new(object: &str, policies: Vec<Policy>) -> Self {
        Self::with_rules(object, policies.into_iter().map(Rule::given).collect())
    }

    pub fn with_rules(object: &str, rules: Vec<Rule>) -> Self {
        let n = rules.len();
        Self {
            object: object.to_string(),
            rules,
            tallies: vec![Tally::default(); n],
            instances: 0,
            reflection_hits: 0,
            log_likelihood_sum: 0.0,
            bins: 0,
            without_distribution: 0,
            refinement_failed: 0,
            outside_envelope: 0,
        }
    }

    /// Adds an instance the model could not score: no decision in every task.
    pub fn add_without_distribution(&mut self, why: Unscored) {
        for tally in &mut self.tallies {
            tally.instances += 1;
        }
        self.without_distribution += 1;
        match why {
            Unscored::RefinementFailed => self.refinement_failed += 1,
            Unscored::OutsideEnvelope => self.outside_envelope += 1,
            Unscored::Sparse => {}
        }
    }

    /// Adds one instance: its distribution and its true bin; returns each rule's outcome.
    pub fn add(&mut self, d: &PoseDistribution, truth: Bin) -> Result<Vec<Outcome>, EvalError> {
        let revolutions = d.grid().revolutions();
        let mut outcomes = Vec::with_capacity(self.rules.len());
        for (rule, tally) in self.rules.iter().zip(&mut self.tallies) {
            let outcome = rule.decide(d)?;
            tally.instances += 1;
            if let Some(ok) = outcome.is_correct(truth, revolutions) {
                tally.decisions += 1;
                tally.correct += usize::from(ok);
            }
            outcomes.push(outcome);
        }
        self.instances += 1;
        self.bins = d.grid().len();
        let best_r = u8::from(d.reflection_mass(1) > d.reflection_mass(0));
        self.reflection_hits += usize::from(best_r == truth.reflection);
        self.log_likelihood_sum += (d.prob(truth).max(f32::MIN_POSITIVE) as f64).ln();
        Ok(outcomes)
    }

    /// Instances without a distribution for too few points in their crop (neither a failed
    /// refinement nor outside the envelope).
    pub fn too_few_points(&self) -> usize {
        self.without_distribution - self.refinement_failed - self.outside_envelope
    }

    /// The most likely reflection is the true one, over the instances with a distribution.
    pub fn reflection_recall(&self) -> f64 {
        if self.instances == 0 {
            0.0
        } else {
            self.reflection_hits as f64 / self.instances as f64
        }
    }

    pub fn mean_log_likelihood(&self) -> f64 {
        if self.instances == 0 {
            0.0
        } else {
            self.log_likelihood_sum / self.instances as f64
        }
    }

    pub fn rows(&self) -> Vec<Row> {
        self.rules
            .iter()
            .zip(&self.tallies)
            .map(|(r, t)| Row {
                object: self.object.clone(),
                instances: t.instances,
                task: r.label(),
                tau: r.tau(),
                decisions: t.decisions,
                wrong: t.wrong(),
                coverage_pct: 100.0 * t.coverage(),
                precision_pct: t.precision().map(|v| 100.0 * v),
                precision_interval_pct: t
                    .precision_interval()
                    .map(|(lo, hi)| (100.0 * lo, 100.0 * hi)),
            })
            .collect()
    }

    /// The table as Markdown (τ, decisions, wrong ones, coverage, precision and its 95 %
    /// interval per task), with the reflection recall and mean log-likelihood below it.
    pub fn markdown(&self) -> String {
        let mut s = String::from(
            "| object | instances | task | τ | decided | wrong | coverage % | precision % | 95 % interval |\n|---|---|---|---|---|---|---|---|---|\n",
        );
        for r in self.rows() {
            let p = r
                .precision_pct
                .map_or("–".to_string(), |v| format!("{v:.1}"));
            let ci = r
                .precision_interval_pct
                .map_or("–".to_string(), |(lo, hi)| format!("{lo:.1}–{hi:.1}"));
            let tau = r
                .tau
                .map_or("not certified".to_string(), |t| format!("{t:.4}"));
            s.push_str(&format!(
                "| {} | {} | {} | {tau} | {} | {} | {:.1} | {p} | {ci} |\n",
                r.object, r.instances, r.task, r.decisions, r.wrong, r.coverage_pct
            ));
        }
        s.push_str(&format!(
            "\nmost likely reflection correct: {:.1} %; mean log-likelihood of the true bin: {:.3} (uniform: {:.3})\n",
            100.0 * self.reflection_recall(),
            self.mean_log_likelihood(),
            -(self.bins.max(1) as f64).ln()
        ));
        let sparse = self.too_few_points();
        if sparse > 0 {
            s.push_str(&format!(
                "{sparse} instances had too few points in their crop for a distribution (counted as no decision)\n"
            ));
        }
        if self.refinement_failed > 0 {
            s.push_str(&format!(
                "{} instances: axis refinement failed (counted as no decision)\n",
                self.refinement_failed
            ));
        }
        if self.outside_envelope > 0 {
            s.push_str(&format!(
                "{} instances: outside the certificate's envelope (counted as no decision)\n",
                self.outside_envelope
            ));
        }
        s
    }
}
