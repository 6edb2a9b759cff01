//! InfoNCE: the cross-entropy of the candidates' logits against the true candidate.

use burn::prelude::*;
use burn::tensor::activation::log_softmax;

/// `−log softmax(logits)[target]`.
/// # Shapes: logits `[C]` → `[1]`.
pub fn info_nce(logits: Tensor<1>, target: usize) -> Tensor<1> {
    log_softmax(logits, 0).slice(target..target + 1).neg()
}
