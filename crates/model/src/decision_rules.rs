//! The decision rules a model folder decides with: `ModelMeta::rules`, the one place a
//! command's thresholds are resolved from the certification model.json keeps (kept apart from
//! `certification.rs`, which defines what model.json holds, so neither depends on the other's
//! user).

use opde_eval::{DEFAULT_TAU, EvalError, Policy, Rule, Threshold};

use crate::certification::not_certified_reason;
use crate::checkpoint::ModelMeta;

impl ModelMeta {
    /// The rules a command decides with, one per label (`reflection`, `pose`, `N-fold`, …) with
    /// the window `window_deg` for windowed rules:
    ///
    /// - `tau` given: every rule at that τ (the user's choice; the header says it overrides);
    /// - else a model with a certification: the certified threshold, or nothing decided where
    ///   the rule was not certified (or was certified under other temperatures or another window);
    /// - else (an uncertified model): τ = 0.99, and the header says it is not certified.
    ///
    /// Each rule is checked against the grid (τ, window, fold) as given.
    pub fn rules(
        &self,
        labels: &[&str],
        window_deg: f32,
        tau: Option<f32>,
    ) -> Result<Vec<Rule>, EvalError> {
        // The model's own grid: a window or fold is checked against the bins it will cover.
        let grid = opde_geom::CandidateGrid::new(self.config.grid_step_deg).unwrap_or_default();
        labels
            .iter()
            .map(|label| {
                let policy = Policy::for_part(
                    label,
                    tau.unwrap_or(DEFAULT_TAU),
                    window_deg,
                    self.object.ends_twin_deg(),
                )?;
                policy.validate(grid.revolutions())?;
                Ok(self.rule_for(policy, tau.is_some(), &grid))
            })
            .collect()
    }

    fn rule_for(&self, policy: Policy, tau_given: bool, grid: &opde_geom::CandidateGrid) -> Rule {
        let Some(cert) = &self.certification else {
            return Rule::given(policy);
        };
        // A merging rule's own temperature, fitted with its certificate (also under a given τ).
        let power = cert
            .rule(&policy.label(), policy.window_deg())
            .and_then(|r| r.revolution_power);
        if tau_given {
            return Rule {
                policy,
                threshold: Threshold::Given {
                    certified_elsewhere: true,
                },
                revolution_power: power,
            };
        }
        let not = |why: String| Rule {
            policy: policy.with_tau(1.0),
            threshold: Threshold::NotCertified { why },
            revolution_power: None,
        };
        let t = self.temperatures();
        if t.revolution != cert.revolution_temperature
            || t.reflection != cert.reflection_temperature
        {
            return not("certified under other temperatures: rerun opde calibrate".into());
        }
        let label = policy.label();
        // A task rule decides exactly as the pose rule whose window is its wholly-inside bins
        // (`task:7.5` and the 15° window on the 1° grid): that certificate holds for it too.
        let same_as_pose = || {
            matches!(policy, Policy::Task { .. })
                .then(|| policy.window_deg_on(grid))
                .flatten()
                .and_then(|w| cert.rule("pose", Some(w)))
        };
        let Some(r) = cert.rule(&label, policy.window_deg()).or_else(same_as_pose) else {
            let claims_an_end = matches!(
                policy,
                Policy::Reflection { .. } | Policy::Pose { .. } | Policy::Task { .. }
            );
            if claims_an_end && self.object.ends_twin_deg().is_some() {
                return not(
                    "the part's ends look alike (the flip test), so no rule can know its end: its revolution up to the flipped twin is the ends-alike rule's"
                        .into(),
                );
            }
            let certified: Vec<String> = cert
                .rules
                .iter()
                .map(|r| match r.window_deg {
                    Some(w) if r.rule != "reflection" => format!("{} (w {w}°)", r.rule),
                    _ => r.rule.clone(),
                })
                .collect();
            return not(format!(
                "calibrate certified {}; rerun it with --rules {label} and this window",
                certified.join(", ")
            ));
        };
        match r.certificate.threshold {
            Some(threshold) => Rule {
                policy: policy.with_tau(threshold),
                threshold: Threshold::Certified {
                    target: r.certificate.target,
                    alpha: r.certificate.alpha,
                    decisions: r.certificate.decisions,
                    errors: r.certificate.errors,
                },
                revolution_power: r.revolution_power,
            },
            None => not(not_certified_reason(r, None)),
        }
    }
}
