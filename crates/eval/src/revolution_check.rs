//! The revolution's second reading: where an independent score of the candidates (a model's
//! geometric evidence, the part's mesh against the crop) puts the revolution. A windowed
//! decision whose window does not hold that reading is refused (docs/robustness.md, "The
//! revolution gate"): the distribution is sure of a revolution the part's geometry does not
//! show, as when the refinement settled beside the part and the network read its cue about a
//! misplaced axis. The reading must lie inside the window, not on its end bins: a reading on
//! the window's edge puts the revolution as near the bins beyond as those within.

use opde_geom::{Bin, CandidateGrid};
use serde::{Deserialize, Serialize};

use crate::policy::{Decision, Outcome};

/// Each reflection half's most likely revolution bin under the second reading, with its score
/// (a log-likelihood; only the order of the two matters).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RevolutionCheck {
    pub peaks: [u32; 2],
    pub scores: [f32; 2],
}

impl RevolutionCheck {
    /// The peaks of `scores` (`[2 · B]`, half `r` at `r·B .. (r+1)·B`); `None` for a grid that
    /// is not two halves. A NaN score is never a peak; a half of NaNs peaks at bin 0 with a NaN
    /// score, which no decision passes.
    pub fn from_scores(scores: &[f32]) -> Option<Self> {
        if scores.is_empty() || !scores.len().is_multiple_of(2) {
            return None;
        }
        let per = scores.len() / 2;
        let peak = |r: usize| {
            scores[r * per..(r + 1) * per]
                .iter()
                .enumerate()
                .filter(|(_, s)| !s.is_nan())
                .fold((0u32, f32::NAN), |best, (a, &s)| {
                    if best.1.is_nan() || s > best.1 {
                        (a as u32, s)
                    } else {
                        best
                    }
                })
        };
        let (p0, p1) = (peak(0), peak(1));
        Some(Self {
            peaks: [p0.0, p1.0],
            scores: [p0.1, p1.1],
        })
    }

    /// The reading among the halves `halves` holds windows in: the higher-scoring half's peak.
    /// `None` when that score is not finite (nothing read).
    fn reading(&self, halves: [bool; 2]) -> Option<Bin> {
        let r = match halves {
            [true, true] => u8::from(self.scores[1] > self.scores[0]),
            [true, false] => 0,
            [false, true] => 1,
            [false, false] => return None,
        };
        self.scores[r as usize].is_finite().then_some(Bin {
            reflection: r,
            revolution: self.peaks[r as usize],
        })
    }

    /// Why `outcome` is refused, if it is: a windowed decision none of whose windows holds the
    /// reading (the higher-scoring peak among the halves the windows lie in) inside its end
    /// bins ([`crate::Window::holds_inside`]). A reflection decision and an uncertain outcome
    /// pass.
    pub fn refusal(&self, outcome: &Outcome, grid: &CandidateGrid) -> Option<String> {
        let windows = match outcome {
            Outcome::Certain(Decision::Pose { window }) => std::slice::from_ref(window),
            Outcome::Certain(Decision::NFold { windows, .. }) => windows.as_slice(),
            Outcome::Certain(Decision::Reflection { .. }) | Outcome::Uncertain { .. } => {
                return None;
            }
        };
        let revolutions = grid.revolutions();
        let halves = [0, 1].map(|r| windows.iter().any(|w| w.reflection == r));
        let reading = self.reading(halves);
        if let Some(bin) = reading
            && windows.iter().any(|w| w.holds_inside(bin, revolutions))
        {
            return None;
        }
        // Refused: only now the words (every decision a rule makes passes through here).
        let deg = |a: u32| a as f32 * grid.step_deg();
        let span = windows
            .iter()
            .map(|w| {
                format!(
                    "{:.0}–{:.0}° of reflection {}",
                    deg(w.start),
                    deg((w.start + w.len - 1) % revolutions),
                    w.reflection
                )
            })
            .collect::<Vec<_>>()
            .join(", ");
        Some(match reading {
            Some(bin) => {
                let where_ = if windows.iter().any(|w| w.contains(bin, revolutions)) {
                    "on the edge of"
                } else {
                    "outside"
                };
                format!(
                    "outside the certificate's envelope: the part's geometry puts the revolution at {:.0}° of reflection {}, {where_} the decided window ({span})",
                    deg(bin.revolution),
                    bin.reflection
                )
            }
            None => format!(
                "outside the certificate's envelope: the part's geometry reads no revolution to confirm the decided window ({span})"
            ),
        })
    }

    /// `outcome`, or the refusal in its place (uncertain, the decision's mass kept).
    pub fn apply(&self, outcome: Outcome, grid: &CandidateGrid) -> Outcome {
        match self.refusal(&outcome, grid) {
            Some(reason) => Outcome::Uncertain {
                best_mass: outcome.confidence(),
                reason,
            },
            None => outcome,
        }
    }
}
