//! What the strategy believes about each detected part: opde's distribution and the task's
//! decision, or (the baseline) the estimator's pose taken as it is.

use opde_eval::{Decision, Outcome, Rule, Window};
use opde_geom::refine::AxisHalves;
use opde_geom::{Bin, CandidateGrid, CropSource, Pose, SymmetryFrame};
use opde_model::Predictor;

use crate::CellError;

/// One detected part as the strategy sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Belief {
    /// The decision for the task (certain or not) relative to the initial pose.
    pub outcome: Outcome,
    /// The rule's own confidence (mass) in that decision; 1 for the baseline.
    pub confidence: f32,
    /// The believed pose: the decided candidate when certain, else the initial pose.
    pub cam_from_obj: Pose,
    /// The axes the belief's candidates revolve about (refined by the model, or the initial
    /// pose's own): decisions and their truth are bins about these.
    pub halves: AxisHalves,
    /// The mass of each reflection half (the baseline: all on the estimator's).
    pub reflection_mass: [f32; 2],
    /// The reflection the reflection rule decides at its certified threshold, if any.
    pub reflection_certain: Option<u8>,
    /// The most likely pose within each reflection half (what the part is believed to be if
    /// that end is the one the symmetry axis points out of).
    pub cam_from_obj_by_reflection: [Pose; 2],
    /// The task rule's fixture tolerance (±degrees of revolution): the judge then measures the
    /// true revolution against the decided window's centre, not the grid's bins.
    pub tolerance_deg: Option<f32>,
}

impl Belief {
    pub fn is_certain(&self) -> bool {
        self.outcome.is_certain()
    }

    /// A belief with nothing decided about the part at `cam_from_obj_init` (too few points).
    pub fn uncertain(reason: String, cam_from_obj_init: &Pose, frame: &SymmetryFrame) -> Self {
        let halves = AxisHalves::unrefined(cam_from_obj_init, frame);
        Belief {
            outcome: Outcome::Uncertain {
                reason,
                best_mass: 0.0,
            },
            confidence: 0.0,
            cam_from_obj: *cam_from_obj_init,
            reflection_mass: [0.5, 0.5],
            reflection_certain: None,
            cam_from_obj_by_reflection: half_poses(&halves, frame),
            halves,
            tolerance_deg: None,
        }
    }
}

/// How a detection becomes a belief.
pub enum Scorer<'a> {
    /// opde: the model's distribution, decided by the task's rule (its certified threshold);
    /// the reflection rule (certified) says which parts' ends are known.
    Distribution {
        predictor: &'a Predictor,
        rule: Rule,
        reflection_rule: Rule,
    },
    /// The previous system: the estimator's pose is believed as it is, for a task's window
    /// (`None`: the reflection task) and, for the task rule, its tolerance.
    AsEstimated {
        window_deg: Option<f32>,
        tolerance_deg: Option<f32>,
        grid: CandidateGrid,
    },
}

impl Scorer<'_> {
    /// The grid decisions are made on (and judged against).
    pub fn grid(&self) -> CandidateGrid {
        match self {
            Scorer::Distribution { predictor, .. } => *predictor.grid(),
            Scorer::AsEstimated { grid, .. } => *grid,
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Scorer::Distribution { .. } => "distribution",
            Scorer::AsEstimated { .. } => "baseline",
        }
    }

    /// The belief about the part detected at `cam_from_obj_init` in `cloud`.
    pub fn believe(
        &self,
        cloud: &(impl CropSource + ?Sized),
        cam_from_obj_init: &Pose,
        frame: &SymmetryFrame,
        seed: u64,
    ) -> Result<Belief, CellError> {
        match self {
            Scorer::AsEstimated {
                window_deg,
                tolerance_deg,
                grid,
            } => {
                let decision = match window_deg {
                    None => Decision::Reflection {
                        reflection: 0,
                        mass: 1.0,
                    },
                    Some(w) => Decision::Pose {
                        window: centred_window(grid, *w),
                    },
                };
                let halves = AxisHalves::unrefined(cam_from_obj_init, frame);
                Ok(Belief {
                    outcome: Outcome::Certain(decision),
                    confidence: 1.0,
                    cam_from_obj: *cam_from_obj_init,
                    reflection_mass: [1.0, 0.0],
                    reflection_certain: Some(0),
                    cam_from_obj_by_reflection: half_poses(&halves, frame),
                    halves,
                    tolerance_deg: *tolerance_deg,
                })
            }
            Scorer::Distribution {
                predictor,
                rule,
                reflection_rule,
            } => {
                let grid = *predictor.grid();
                let (d, halves) = match predictor.predict(cloud, cam_from_obj_init, seed) {
                    Ok(p) => (p.distribution, p.halves),
                    // Too few points in the crop, no refined axis: nothing to believe, like a
                    // hidden part. Anything else (damaged weights) stops the cell.
                    Err(e) if e.is_no_decision() => {
                        return Ok(Belief::uncertain(e.to_string(), cam_from_obj_init, frame));
                    }
                    Err(e) => return Err(e.into()),
                };
                let outcome = rule.decide(&d)?;
                let confidence = outcome.confidence();
                let bin = match &outcome {
                    Outcome::Certain(Decision::Reflection { reflection, .. }) => {
                        d.most_likely_in(*reflection)
                    }
                    Outcome::Certain(Decision::Pose { window }) => {
                        window.centre_bin(grid.revolutions())
                    }
                    Outcome::Certain(Decision::NFold { windows, .. }) => {
                        windows[0].centre_bin(grid.revolutions())
                    }
                    Outcome::Uncertain { .. } => Bin {
                        reflection: 0,
                        revolution: 0,
                    },
                };
                let reflection_certain = match reflection_rule.decide(&d)? {
                    Outcome::Certain(Decision::Reflection { reflection, .. }) => Some(reflection),
                    _ => None,
                };
                let pose_of = |bin| halves.candidate(&grid, bin) * frame.sym_from_obj();
                Ok(Belief {
                    cam_from_obj: pose_of(bin),
                    outcome,
                    confidence,
                    reflection_mass: [d.reflection_mass(0), d.reflection_mass(1)],
                    reflection_certain,
                    cam_from_obj_by_reflection: [0, 1].map(|r| pose_of(d.most_likely_in(r))),
                    tolerance_deg: rule.policy.tolerance_deg(),
                    halves,
                })
            }
        }
    }
}

/// Each half's pose at revolution 0 (the part's pose if that end is the one its axis points
/// out of).
fn half_poses(halves: &AxisHalves, frame: &SymmetryFrame) -> [Pose; 2] {
    [0, 1].map(|r| halves.cam_from_sym[r] * frame.sym_from_obj())
}

/// The grid's window of `window_deg` centred on revolution 0 of reflection 0: the
/// estimator's own pose as a pose decision.
fn centred_window(grid: &CandidateGrid, window_deg: f32) -> Window {
    let b = grid.revolutions();
    let len = Window::bins(grid, window_deg);
    Window {
        reflection: 0,
        start: (b - len / 2) % b,
        len,
        mass: 1.0,
    }
}
