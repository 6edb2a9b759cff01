//! The certificate's envelope (docs/robustness.md), fitted on the fitting split: the view must
//! pin the fitted axis at least as tightly as it did for a given share of those cases. The
//! thresholds are then certified on cal/ behind the gate, and the test split is never looked at.

use opde_data::bop::SplitDigest;
use opde_model::{DataRef, Envelope};

use super::cases::HeldOut;
use crate::error::{ApiError, Result};

/// The envelope covering share `quantile` of `cases` (the fitting split's scored cases).
pub fn fit(cases: &[HeldOut], quantile: f32, data: SplitDigest) -> Result<Envelope> {
    if !(quantile > 0.0 && quantile <= 1.0) {
        return Err(ApiError::settings(format!(
            "--envelope must be within (0, 1], got {quantile}"
        )));
    }
    let position_sd_mm = quantile_of(cases.iter().map(|c| c.position_sd_mm).collect(), quantile)
        .ok_or_else(|| {
            ApiError::settings(
                "the fitting split has no scored case to fit the envelope on: add val scenes, or calibrate with --envelope none",
            )
        })?;
    let behind_share = quantile_of(cases.iter().map(|c| c.behind_share).collect(), quantile);
    Ok(Envelope {
        position_sd_mm,
        behind_share,
        quantile,
        data: DataRef::Digest(data),
    })
}

/// The smallest value at or below which share `q` of `values` lie (the order statistic
/// ⌈q·n⌉); infinite values sort last. `None` without values.
pub fn quantile_of(mut values: Vec<f32>, q: f32) -> Option<f32> {
    values.retain(|v| !v.is_nan());
    if values.is_empty() {
        return None;
    }
    values.sort_by(f32::total_cmp);
    let k = ((q as f64 * values.len() as f64).ceil() as usize).clamp(1, values.len());
    Some(values[k - 1])
}

/// Whether a held-out case lies inside `e` (the gate's own comparisons).
pub fn inside(c: &HeldOut, e: &Envelope) -> bool {
    c.position_sd_mm <= e.position_sd_mm && e.behind_share.is_none_or(|b| c.behind_share <= b)
}
