//! Decision rules (paper § Applying the Pose Distribution): is the pose certain enough to act on?

use opde_geom::Bin;
use serde::{Deserialize, Serialize};

use crate::EvalError;
use crate::distribution::{PoseDistribution, Window};

/// Default certainty threshold τ.
pub const DEFAULT_TAU: f32 = 0.99;
/// Default window w (degrees) of the pose rule.
pub const DEFAULT_WINDOW_DEG: f32 = 15.0;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "rule", rename_all = "kebab-case")]
pub enum Policy {
    /// The more probable reflection half holds ≥ τ.
    Reflection { tau: f32 },
    /// Some window of `window_deg` within one half holds ≥ τ.
    Pose { tau: f32, window_deg: f32 },
    /// The union of `n` windows at `k·360°/n` holds ≥ τ — within one half, or with
    /// `with_reflection` over both halves at the same offsets (for parts that may be flipped).
    NFold {
        n: u32,
        with_reflection: bool,
        tau: f32,
        window_deg: f32,
    },
    /// The paper's acceptable uncertainty from the task: act when the probability that an
    /// insertion into a fixture of ±`tolerance_deg` of revolution fails (the wrong reflection,
    /// or a revolution off the commanded one by more than the tolerance) is at most 1 − τ. The
    /// success mass counts only the bins wholly inside the tolerance ([`task_window_bins`]), so
    /// a decision right on the grid is right to within the tolerance; the commanded revolution
    /// is the decided window's centre. `task:7.5` on the 1° grid decides exactly as the pose
    /// rule's 15° window.
    Task { tolerance_deg: f32, tau: f32 },
    /// For a part whose two ends look alike: some window of `window_deg` in half 0 together with
    /// its twin in half 1 holds ≥ τ. The flipped candidate at revolution `a` shows the same
    /// surface as the unflipped one at `twin_deg − a` (the spec's flip twin,
    /// `opde_geom::mesh::FlipTwin`), so the revolution is known up to that twin and the part may
    /// be inserted either end first. `twin_deg` comes from the part's spec
    /// ([`Policy::with_twin`]); a rule without it cannot decide.
    EndsAlike {
        twin_deg: Option<f32>,
        tau: f32,
        window_deg: f32,
    },
}

/// The bins a task rule of ±`tolerance_deg` counts as success about a commanded bin: those
/// whose every angle lies within the tolerance of the commanded bin's centre, `2k + 1` with
/// `k = ⌊tolerance / step − ½⌋` (a true revolution rounds to its nearest bin, so it lies within
/// half a step of it). `None` when the tolerance is under half a step: no bin is wholly inside.
pub fn task_window_bins(grid: &opde_geom::CandidateGrid, tolerance_deg: f32) -> Option<u32> {
    let k = (tolerance_deg / grid.step_deg() - 0.5 + 1e-4).floor();
    (k >= 0.0).then(|| (2 * k as u32 + 1).min(grid.revolutions()))
}

/// A window rule's conclusion: certain when the window holds at least τ, else uncertain for
/// the reason `why` gives.
fn window_outcome(w: Window, tau: f32, why: impl FnOnce(&Window) -> String) -> Outcome {
    if w.mass >= tau {
        Outcome::Certain(Decision::Pose { window: w })
    } else {
        Outcome::Uncertain {
            reason: why(&w),
            best_mass: w.mass,
        }
    }
}

/// What a policy concludes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "outcome", rename_all = "kebab-case")]
pub enum Outcome {
    Certain(Decision),
    Uncertain { reason: String, best_mass: f32 },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "decision", rename_all = "kebab-case")]
pub enum Decision {
    Reflection {
        reflection: u8,
        mass: f32,
    },
    Pose {
        window: Window,
    },
    /// The accepted windows (one per fold and, with reflection, per half) and their total mass.
    NFold {
        windows: Vec<Window>,
        mass: f32,
    },
}

/// The robot-facing action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Action {
    Act,
    Reorient,
}

impl Outcome {
    pub fn action(&self) -> Action {
        match self {
            Outcome::Certain(_) => Action::Act,
            Outcome::Uncertain { .. } => Action::Reorient,
        }
    }

    pub fn is_certain(&self) -> bool {
        matches!(self, Outcome::Certain(_))
    }

    /// Whether a certain outcome is right about the true bin (`None` when uncertain).
    pub fn is_correct(&self, truth: Bin, revolutions: u32) -> Option<bool> {
        match self {
            Outcome::Uncertain { .. } => None,
            Outcome::Certain(Decision::Reflection { reflection, .. }) => {
                Some(*reflection == truth.reflection)
            }
            Outcome::Certain(Decision::Pose { window }) => {
                Some(window.contains(truth, revolutions))
            }
            Outcome::Certain(Decision::NFold { windows, .. }) => {
                Some(windows.iter().any(|w| w.contains(truth, revolutions)))
            }
        }
    }
}

impl Policy {
    pub fn reflection() -> Self {
        Policy::Reflection { tau: DEFAULT_TAU }
    }

    pub fn pose() -> Self {
        Policy::Pose {
            tau: DEFAULT_TAU,
            window_deg: DEFAULT_WINDOW_DEG,
        }
    }

    /// Whether the rule merges bins that look alike (`N-fold`, `ends-alike`): a rule of the
    /// part's symmetry rather than of the task.
    pub fn merges_bins(&self) -> bool {
        matches!(self, Policy::NFold { .. } | Policy::EndsAlike { .. })
    }

    /// A policy by name: `reflection`, `pose`, `N-fold`, `N-fold+reflection` or `task:N` (±N°
    /// of revolution; as [`label`] writes them), with τ and the window w in degrees (used by
    /// `pose` and the n-fold rules).
    ///
    /// [`label`]: Self::label
    pub fn from_name(name: &str, tau: f32, window_deg: f32) -> Result<Self, EvalError> {
        let unknown = || EvalError::UnknownPolicy(name.to_string());
        Ok(match name {
            "reflection" => Policy::Reflection { tau },
            "pose" => Policy::Pose { tau, window_deg },
            "ends-alike" => Policy::EndsAlike {
                twin_deg: None,
                tau,
                window_deg,
            },
            _ if name.starts_with("task:") => Policy::Task {
                tolerance_deg: name["task:".len()..].parse().map_err(|_| unknown())?,
                tau,
            },
            _ => {
                let (fold, with_reflection) = match name.strip_suffix("+reflection") {
                    Some(f) => (f, true),
                    None => (name, false),
                };
                let n = fold
                    .strip_suffix("-fold")
                    .and_then(|n| n.parse().ok())
                    .ok_or_else(unknown)?;
                Policy::NFold {
                    n,
                    with_reflection,
                    tau,
                    window_deg,
                }
            }
        })
    }

    /// [`Policy::from_name`] for a part whose flip twin is `twin` (degrees; `None` when its
    /// ends differ): the ends-alike rule of a part without a twin is refused.
    pub fn for_part(
        name: &str,
        tau: f32,
        window_deg: f32,
        twin: Option<f32>,
    ) -> Result<Self, EvalError> {
        let policy = Self::from_name(name, tau, window_deg)?.with_twin(twin);
        if matches!(policy, Policy::EndsAlike { twin_deg: None, .. }) {
            return Err(EvalError::NoTwin);
        }
        Ok(policy)
    }

    /// The probability a merging rule gives the truth's class: the true bin together with the
    /// bins the rule cannot tell it from (its fold copies; with reflection, in both halves; its
    /// flipped twin). `None` for the rules that merge nothing (reflection, pose, task), and for
    /// an ends-alike rule without its twin. What a rule's own temperature is fitted to.
    pub fn merged_truth_prob(&self, d: &PoseDistribution, truth: Bin) -> Option<f32> {
        let n = d.grid().revolutions();
        let p = |r: u8, a: i64| {
            d.prob(Bin {
                reflection: r,
                revolution: a.rem_euclid(n as i64) as u32,
            })
        };
        let a = truth.revolution as i64;
        match *self {
            Policy::NFold {
                n: folds,
                with_reflection,
                ..
            } => {
                let period = (n / folds.max(1)) as i64;
                let halves: &[u8] = if with_reflection {
                    &[0, 1]
                } else {
                    std::slice::from_ref(&truth.reflection)
                };
                Some(
                    halves
                        .iter()
                        .flat_map(|&r| (0..folds as i64).map(move |k| (r, a + k * period)))
                        .map(|(r, b)| p(r, b))
                        .sum(),
                )
            }
            Policy::EndsAlike {
                twin_deg: Some(twin),
                ..
            } => {
                let twin = (twin / d.grid().step_deg()).round() as i64;
                Some(p(truth.reflection, a) + p(1 - truth.reflection, twin - a))
            }
            _ => None,
        }
    }

    /// The rule with the part's flip twin (degrees; `None`: its ends differ or were never
    /// compared); only the ends-alike rule uses it.
    pub fn with_twin(self, twin: Option<f32>) -> Self {
        match self {
            Policy::EndsAlike {
                tau, window_deg, ..
            } => Policy::EndsAlike {
                twin_deg: twin,
                tau,
                window_deg,
            },
            other => other,
        }
    }

    /// A short name for tables: `reflection`, `pose`, `4-fold`, `4-fold+reflection`.
    pub fn label(&self) -> String {
        match self {
            Policy::Reflection { .. } => "reflection".into(),
            Policy::Pose { .. } => "pose".into(),
            Policy::EndsAlike { .. } => "ends-alike".into(),
            Policy::Task { tolerance_deg, .. } => format!("task:{tolerance_deg}"),
            Policy::NFold {
                n, with_reflection, ..
            } => {
                format!(
                    "{n}-fold{}",
                    if *with_reflection { "+reflection" } else { "" }
                )
            }
        }
    }

    pub fn validate(&self, revolutions: u32) -> Result<(), EvalError> {
        let (tau, window) = match *self {
            Policy::Reflection { tau } => (tau, None),
            Policy::Pose { tau, window_deg }
            | Policy::EndsAlike {
                tau, window_deg, ..
            } => (tau, Some(window_deg)),
            Policy::Task { tolerance_deg, tau } => {
                if !(tolerance_deg.is_finite() && tolerance_deg > 0.0 && tolerance_deg <= 180.0) {
                    return Err(EvalError::OutOfRange {
                        what: "the task's tolerance",
                        range: "(0, 180] degrees",
                        got: tolerance_deg,
                    });
                }
                (tau, None)
            }
            Policy::NFold {
                n, tau, window_deg, ..
            } => {
                if n == 0 || !revolutions.is_multiple_of(n) {
                    return Err(EvalError::BadFold { n, revolutions });
                }
                (tau, Some(window_deg))
            }
        };
        if !(tau > 0.0 && tau <= 1.0) {
            return Err(EvalError::OutOfRange {
                what: "τ",
                range: "(0, 1]",
                got: tau,
            });
        }
        if let Some(w) = window
            && !(w > 0.0 && w <= 360.0)
        {
            return Err(EvalError::OutOfRange {
                what: "the window",
                range: "(0, 360] degrees",
                got: w,
            });
        }
        Ok(())
    }

    /// The policy's outcome on `d`; a windowed decision that `d`'s revolution check refuses
    /// ([`PoseDistribution::with_revolution_check`]) comes out uncertain with the check's reason.
    pub fn decide(&self, d: &PoseDistribution) -> Result<Outcome, EvalError> {
        let outcome = self.decide_unchecked(d)?;
        Ok(match d.revolution_check() {
            Some(check) => check.apply(outcome, d.grid()),
            None => outcome,
        })
    }

    /// The policy's outcome on `d`'s masses alone, its revolution check not applied.
    pub fn decide_unchecked(&self, d: &PoseDistribution) -> Result<Outcome, EvalError> {
        let revolutions = d.grid().revolutions();
        self.validate(revolutions)?;
        Ok(match *self {
            Policy::Reflection { tau } => {
                let (m0, m1) = (d.reflection_mass(0), d.reflection_mass(1));
                let (reflection, mass) = if m1 > m0 { (1, m1) } else { (0, m0) };
                if mass >= tau {
                    Outcome::Certain(Decision::Reflection { reflection, mass })
                } else {
                    Outcome::Uncertain {
                        reason: format!(
                            "reflection {reflection} holds only {:.1} % (τ = {:.1} %)",
                            mass * 100.0,
                            tau * 100.0
                        ),
                        best_mass: mass,
                    }
                }
            }
            Policy::Pose { tau, window_deg } => {
                window_outcome(d.best_window(window_deg), tau, |w| {
                    format!(
                        "the best {window_deg}° window holds only {:.1} % (τ = {:.1} %)",
                        w.mass * 100.0,
                        tau * 100.0
                    )
                })
            }
            Policy::EndsAlike {
                twin_deg,
                tau,
                window_deg,
            } => {
                let Some(twin_deg) = twin_deg else {
                    return Err(EvalError::NoTwin);
                };
                let n = revolutions as i64;
                let len = d.window_bins(window_deg);
                let twin = (twin_deg / d.grid().step_deg()).round() as i64;
                let pair = |s: u32| -> [Window; 2] {
                    let twin_start = (twin - s as i64 - len as i64 + 1).rem_euclid(n) as u32;
                    [(0, s), (1, twin_start)].map(|(reflection, start)| Window {
                        reflection,
                        start,
                        len,
                        mass: d.window_mass(reflection, start, len),
                    })
                };
                let (mass, windows) = (0..revolutions)
                    .map(|s| {
                        let w = pair(s);
                        (w[0].mass + w[1].mass, w)
                    })
                    .fold((f32::NEG_INFINITY, None), |best, (m, w)| {
                        if m > best.0 { (m, Some(w)) } else { best }
                    });
                let windows = windows.expect("at least one revolution").to_vec();
                if mass >= tau {
                    Outcome::Certain(Decision::NFold { windows, mass })
                } else {
                    Outcome::Uncertain {
                        reason: format!(
                            "the best {window_deg}° window and its flipped twin hold only {:.1} % (τ = {:.1} %)",
                            mass * 100.0,
                            tau * 100.0
                        ),
                        best_mass: mass,
                    }
                }
            }
            Policy::Task { tolerance_deg, tau } => {
                let Some(len) = task_window_bins(d.grid(), tolerance_deg) else {
                    return Err(EvalError::OutOfRange {
                        what: "the task's tolerance",
                        range: "at least half a grid step",
                        got: tolerance_deg,
                    });
                };
                window_outcome(d.best_window_of(len), tau, |w| {
                    format!(
                        "an insertion within ±{tolerance_deg}° would fail with probability {:.1} % (ε = {:.1} %)",
                        (1.0 - w.mass) * 100.0,
                        (1.0 - tau) * 100.0
                    )
                })
            }
            Policy::NFold {
                n,
                with_reflection,
                tau,
                window_deg,
            } => {
                let len = d.window_bins(window_deg);
                let period = revolutions / n;
                let windows_at = |r: u8, s: u32| -> Vec<Window> {
                    (0..n)
                        .map(|k| {
                            let start = (s + k * period) % revolutions;
                            Window {
                                reflection: r,
                                start,
                                len,
                                mass: d.window_mass(r, start, len),
                            }
                        })
                        .collect()
                };
                let mut best: (f32, Vec<Window>) = (f32::NEG_INFINITY, Vec::new());
                for s in 0..period {
                    let candidates: Vec<Vec<Window>> = if with_reflection {
                        vec![[windows_at(0, s), windows_at(1, s)].concat()]
                    } else {
                        vec![windows_at(0, s), windows_at(1, s)]
                    };
                    for ws in candidates {
                        let m = ws.iter().map(|w| w.mass).sum::<f32>();
                        if m > best.0 {
                            best = (m, ws);
                        }
                    }
                }
                let (mass, windows) = best;
                if mass >= tau {
                    Outcome::Certain(Decision::NFold { windows, mass })
                } else {
                    Outcome::Uncertain {
                        reason: format!(
                            "the best {n} windows of {window_deg}° hold only {:.1} % (τ = {:.1} %)",
                            mass * 100.0,
                            tau * 100.0
                        ),
                        best_mass: mass,
                    }
                }
            }
        })
    }
}
