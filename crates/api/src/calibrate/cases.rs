//! The held-out cases calibration learns from: every usable instance of a split, one seeded
//! initial pose each (as `opde eval` draws them), its network logits and evidence apart.

use opde_data::bop::BopDataset;
use opde_eval::CalibrationCase;
use opde_model::bop_views::{CaseDraw, split_views};

use super::{CalibrateSettings, HALVES};
use crate::error::Result;
use crate::model::Model;
use opde_model::{EvidenceTerm, FitMeasure};

/// One held-out case, the scene it came from and how many points its crop held; the network's
/// logits and the evidence apart (the weight is fitted), `case` holding their combination.
#[derive(Clone)]
pub struct HeldOut {
    pub scene: u32,
    pub points: usize,
    /// How loosely the view pins the fitted axes (`FitMeasure::position_sd_mm`, the larger of
    /// the halves'; 0 without refinement): what the envelope is fitted on and gates.
    pub position_sd_mm: f32,
    /// How loosely the view pins the fitted axes' direction (`FitMeasure::tilt_sd_deg`, the
    /// larger of the halves'; 0 without refinement).
    pub tilt_sd_deg: f32,
    /// The support of the better-supported half's worse-supported end
    /// (`opde_model::best_half_end_support`; 1 without refinement): what the end-support gate's
    /// lower bound is fitted on.
    pub end_support: f32,
    /// The share of the rays through the fitted part that see behind it (the larger of the
    /// halves'; 0 without refinement).
    pub behind_share: f32,
    /// The same share through the better-fitting half's part (the smaller; 0 without
    /// refinement).
    pub best_half_behind_share: f32,
    /// How coarsely the view samples the part (mm per pixel, the larger of the halves'; 0
    /// without refinement).
    pub pitch_mm: f32,
    /// The better-fitting half's surface residuals (mm RMS; 0 without refinement).
    pub best_half_rms_mm: f32,
    pub network: Vec<f32>,
    pub evidence: Option<Vec<f32>>,
    pub case: CalibrationCase,
}

impl HeldOut {
    /// The case's raw logits under `term` (the network's alone without one).
    pub fn logits(&self, term: Option<&EvidenceTerm>) -> Vec<f32> {
        combined(term, &self.network, self.evidence.as_deref())
    }
}

/// Raw logits under `term`: the network's with the evidence, or the network's alone.
fn combined(term: Option<&EvidenceTerm>, network: &[f32], evidence: Option<&[f32]>) -> Vec<f32> {
    match (term, evidence) {
        (Some(t), Some(e)) => t.combine(network, e, HALVES),
        _ => network.to_vec(),
    }
}

/// The raw logits (whole grid), true bin and scene of every usable instance of `split`.
pub(super) fn held_out(
    model: &Model,
    ds: &BopDataset,
    obj_id: u32,
    split: &str,
    s: &CalibrateSettings,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> Result<Vec<HeldOut>> {
    let predictor = model.predictor();
    let frame = predictor.meta().object.frame();
    let grid = *predictor.grid();
    let images = split_views(ds, split, obj_id, s.min_visib)?;
    let total: usize = images.iter().map(|i| i.views.len()).sum();
    let total = s.limit.map_or(total, |l| l.min(total));
    let mut cases = Vec::with_capacity(total);
    let draw = CaseDraw {
        seed: s.seed,
        per_instance: 1,
        frame: &frame,
        noise: &s.pose_noise,
    };
    let mut done = 0;
    draw.for_each(&images, total, |cloud, case| -> Result<bool> {
        done += 1;
        progress(split, done, total);
        match predictor.prepare(cloud, &case.cam_from_obj_init, case.seed) {
            Ok(x) => {
                let (network, evidence, _) = predictor.scores(&x)?;
                let truth = case.truth(&x.halves, &grid, &frame);
                let logits = combined(
                    predictor.meta().evidence.as_ref(),
                    &network,
                    evidence.as_deref(),
                );
                cases.push(HeldOut {
                    scene: case.scene_id,
                    points: x.points_in_crop,
                    position_sd_mm: opde_model::worse_half(&x.fits, |f| f.position_sd_mm),
                    tilt_sd_deg: opde_model::worse_half(&x.fits, |f| f.tilt_sd_deg),
                    end_support: if x.fits.is_empty() {
                        1.0
                    } else {
                        opde_model::best_half_end_support(&x.fits)
                    },
                    behind_share: opde_model::worse_half(&x.fits, |f| f.behind_share),
                    best_half_behind_share: better_half(
                        &x.fits,
                        opde_model::best_half_behind_share,
                    ),
                    pitch_mm: opde_model::worse_half(&x.fits, |f| f.pitch_mm),
                    best_half_rms_mm: better_half(&x.fits, opde_model::best_half_rms_mm),
                    network,
                    evidence,
                    case: CalibrationCase::new(logits, grid.index(truth))?,
                });
            }
            // Too few points to judge (or no refined axis): never decided, so nothing to
            // certify or learn from.
            Err(e) if e.is_no_decision() => {}
            Err(e) => return Err(e.into()),
        }
        Ok(true)
    })?;
    Ok(cases)
}

/// A better-half measure of a case's fits, 0 without refinement (as `worse_half` gives).
fn better_half(fits: &[FitMeasure], measure: fn(&[FitMeasure]) -> f32) -> f32 {
    if fits.is_empty() { 0.0 } else { measure(fits) }
}
