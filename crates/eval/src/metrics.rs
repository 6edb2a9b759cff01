//! Coverage and precision per task (the paper's Tables I–III), plus the recall of the most
//! likely reflection and the mean log-likelihood of the true bin.

use opde_geom::Bin;
use serde::{Deserialize, Serialize};

use crate::EvalError;
use crate::distribution::PoseDistribution;
use crate::policy::Policy;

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
}

/// An evaluation of one object under several policies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    pub object: String,
    pub policies: Vec<Policy>,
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
}

/// One row of the paper-style table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    pub object: String,
    pub instances: usize,
    pub task: String,
    pub coverage_pct: f64,
    pub precision_pct: Option<f64>,
}

impl Evaluation {
    pub fn new(object: &str, policies: Vec<Policy>) -> Self {
        let n = policies.len();
        Self {
            object: object.to_string(),
            policies,
            tallies: vec![Tally::default(); n],
            instances: 0,
            reflection_hits: 0,
            log_likelihood_sum: 0.0,
            bins: 0,
            without_distribution: 0,
        }
    }

    /// Adds an instance the model could not score: no decision in every task.
    pub fn add_without_distribution(&mut self) {
        for tally in &mut self.tallies {
            tally.instances += 1;
        }
        self.without_distribution += 1;
    }

    /// Adds one instance: its distribution and its true bin.
    pub fn add(&mut self, d: &PoseDistribution, truth: Bin) -> Result<(), EvalError> {
        let revolutions = d.grid().revolutions();
        for (policy, tally) in self.policies.iter().zip(&mut self.tallies) {
            let outcome = policy.decide(d)?;
            tally.instances += 1;
            if let Some(ok) = outcome.is_correct(truth, revolutions) {
                tally.decisions += 1;
                tally.correct += usize::from(ok);
            }
        }
        self.instances += 1;
        self.bins = d.grid().len();
        let best_r = u8::from(d.reflection_mass(1) > d.reflection_mass(0));
        self.reflection_hits += usize::from(best_r == truth.reflection);
        self.log_likelihood_sum += (d.prob(truth).max(f32::MIN_POSITIVE) as f64).ln();
        Ok(())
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
        self.policies
            .iter()
            .zip(&self.tallies)
            .map(|(p, t)| Row {
                object: self.object.clone(),
                instances: t.instances,
                task: p.label(),
                coverage_pct: 100.0 * t.coverage(),
                precision_pct: t.precision().map(|v| 100.0 * v),
            })
            .collect()
    }

    /// The table as Markdown, with the reflection recall and mean log-likelihood below it.
    pub fn markdown(&self) -> String {
        let mut s = String::from(
            "| object | instances | task | coverage % | precision % |\n|---|---|---|---|---|\n",
        );
        for r in self.rows() {
            let p = r
                .precision_pct
                .map_or("–".to_string(), |v| format!("{v:.1}"));
            s.push_str(&format!(
                "| {} | {} | {} | {:.1} | {p} |\n",
                r.object, r.instances, r.task, r.coverage_pct
            ));
        }
        s.push_str(&format!(
            "\nmost likely reflection correct: {:.1} %; mean log-likelihood of the true bin: {:.3} (uniform: {:.3})\n",
            100.0 * self.reflection_recall(),
            self.mean_log_likelihood(),
            -(self.bins.max(1) as f64).ln()
        ));
        if self.without_distribution > 0 {
            s.push_str(&format!(
                "{} instances had too few points in their crop for a distribution (counted as no decision)\n",
                self.without_distribution
            ));
        }
        s
    }
}
