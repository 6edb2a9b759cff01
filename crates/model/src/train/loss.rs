//! InfoNCE: the cross-entropy of the candidates' logits against the true candidate.

use burn::prelude::*;
use burn::tensor::TensorData;
use burn::tensor::activation::log_softmax;

/// `−log softmax(logits)[target]`.
/// # Shapes: logits `[C]` → `[1]`.
pub fn info_nce(logits: Tensor<1>, target: usize) -> Tensor<1> {
    log_softmax(logits, 0).slice(target..target + 1).neg()
}

/// InfoNCE of sub-sampled candidates, the truth first, each logit shifted by the log of how many
/// bins it stands for (`crate::train::candidates`): an estimate of the whole grid's loss.
/// # Shapes: logits `[C]`, `log_weights` C values → `[1]`.
pub fn info_nce_weighted(logits: Tensor<1>, log_weights: &[f32]) -> Tensor<1> {
    let shift = Tensor::<1>::from_data(
        TensorData::new(log_weights.to_vec(), [log_weights.len()]),
        &logits.device(),
    );
    info_nce(logits + shift, 0)
}
