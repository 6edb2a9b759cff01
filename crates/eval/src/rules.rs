//! A decision rule as a command applies it: a policy at a threshold, and where that threshold
//! comes from (certified on held-out data, given on the command line, or the uncertified
//! default). A rule that could not be certified decides nothing.

use serde::{Deserialize, Serialize};

use crate::EvalError;
use crate::distribution::PoseDistribution;
use crate::policy::{Decision, Outcome, Policy};

/// Where a rule's threshold comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "source", rename_all = "kebab-case")]
pub enum Threshold {
    /// Certified on held-out data (`opde calibrate`): precision ≥ `target` with confidence
    /// 1 − `alpha`, from `decisions` held-out decisions of which `errors` were wrong.
    Certified {
        target: f64,
        alpha: f64,
        decisions: usize,
        errors: usize,
    },
    /// Certification was run and could not certify this rule: it decides nothing.
    NotCertified { why: String },
    /// Given by the user (`--tau`), or the default of a model that has no certification.
    Given { certified_elsewhere: bool },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rule {
    pub policy: Policy,
    pub threshold: Threshold,
    /// The rule's own revolution temperature, as a power on the model's calibrated revolution
    /// ([`PoseDistribution::with_revolution_power`]): a rule that merges bins (n-fold,
    /// ends-alike) is calibrated on its merged mass (`opde calibrate`). `None`: the model's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub revolution_power: Option<f32>,
}

impl Rule {
    /// A policy at the τ it holds, given by the user.
    pub fn given(policy: Policy) -> Self {
        Self {
            policy,
            threshold: Threshold::Given {
                certified_elsewhere: false,
            },
            revolution_power: None,
        }
    }

    pub fn label(&self) -> String {
        self.policy.label()
    }

    /// Whether the rule can decide at all.
    pub fn decides(&self) -> bool {
        !matches!(self.threshold, Threshold::NotCertified { .. })
    }

    /// The threshold in force (`None`: decides nothing).
    pub fn tau(&self) -> Option<f32> {
        self.decides().then(|| self.policy.tau())
    }

    /// One line for output headers: the rule, its threshold and what that rests on.
    pub fn describe(&self) -> String {
        let label = self.label();
        match &self.threshold {
            Threshold::Certified {
                target,
                alpha,
                decisions,
                errors,
            } => format!(
                "{label}: τ {:.4} certified (precision ≥ {:.1} % with {:.0} % confidence; {errors} wrong in {decisions} held-out decisions)",
                self.policy.tau(),
                target * 100.0,
                (1.0 - alpha) * 100.0
            ),
            Threshold::NotCertified { why } => {
                format!("{label}: not certified, decides nothing ({why})")
            }
            Threshold::Given {
                certified_elsewhere: true,
            } => format!(
                "{label}: τ {} given with --tau (overrides the certified threshold)",
                self.policy.tau()
            ),
            Threshold::Given {
                certified_elsewhere: false,
            } => format!("{label}: τ {} (not certified)", self.policy.tau()),
        }
    }

    pub fn decide(&self, d: &PoseDistribution) -> Result<Outcome, EvalError> {
        let outcome = match self.revolution_power {
            Some(k) => self.policy.decide(&d.with_revolution_power(k))?,
            None => self.policy.decide(d)?,
        };
        if self.decides() {
            return Ok(outcome);
        }
        Ok(Outcome::Uncertain {
            reason: format!(
                "the {} rule is not certified for this model (decides nothing)",
                self.label()
            ),
            best_mass: outcome.confidence(),
        })
    }
}

impl Outcome {
    /// The mass the rule compared with τ: the decided reflection's, the best window's, or the
    /// best n windows' together.
    pub fn confidence(&self) -> f32 {
        match self {
            Outcome::Certain(Decision::Reflection { mass, .. }) => *mass,
            Outcome::Certain(Decision::Pose { window }) => window.mass,
            Outcome::Certain(Decision::NFold { mass, .. }) => *mass,
            Outcome::Uncertain { best_mass, .. } => *best_mass,
        }
    }
}

impl Policy {
    pub fn tau(&self) -> f32 {
        match *self {
            Policy::Reflection { tau }
            | Policy::Pose { tau, .. }
            | Policy::EndsAlike { tau, .. }
            | Policy::NFold { tau, .. }
            | Policy::Task { tau, .. } => tau,
        }
    }

    /// The same rule at another threshold.
    pub fn with_tau(mut self, t: f32) -> Self {
        match &mut self {
            Policy::Reflection { tau }
            | Policy::Pose { tau, .. }
            | Policy::EndsAlike { tau, .. }
            | Policy::NFold { tau, .. }
            | Policy::Task { tau, .. } => *tau = t,
        }
        self
    }

    /// The window of a windowed rule (`None` for the reflection rule, and for the task rule,
    /// whose window depends on the grid: [`Policy::window_deg_on`]).
    pub fn window_deg(&self) -> Option<f32> {
        match *self {
            Policy::Reflection { .. } | Policy::Task { .. } => None,
            Policy::Pose { window_deg, .. }
            | Policy::EndsAlike { window_deg, .. }
            | Policy::NFold { window_deg, .. } => Some(window_deg),
        }
    }

    /// The fixture tolerance of a task rule (±degrees of revolution; `None` for the others).
    pub fn tolerance_deg(&self) -> Option<f32> {
        match *self {
            Policy::Task { tolerance_deg, .. } => Some(tolerance_deg),
            _ => None,
        }
    }

    /// The window the rule decides on `grid`, degrees: a task rule's wholly-inside bins
    /// ([`crate::policy::task_window_bins`]), else [`Policy::window_deg`].
    pub fn window_deg_on(&self, grid: &opde_geom::CandidateGrid) -> Option<f32> {
        match *self {
            Policy::Task { tolerance_deg, .. } => {
                crate::policy::task_window_bins(grid, tolerance_deg)
                    .map(|len| len as f32 * grid.step_deg())
            }
            _ => self.window_deg(),
        }
    }
}
