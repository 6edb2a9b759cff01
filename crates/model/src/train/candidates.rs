//! Sub-sampled negatives for training: the true bin first, then its near neighbours (the hard
//! negatives that teach sharpness), the same revolution flipped, and random bins of the grid.
//! Inference always scores the whole grid.
//!
//! A softmax over a sample of the grid sees only part of the far bins' mass, so a model trained
//! on it learns to leave too much there: over the whole grid it is under-confident. Each random
//! bin stands for `rest / drawn` bins of the grid (uniform sampling without replacement), so
//! adding `ln(rest / drawn)` to its logit makes the sampled partition function an unbiased
//! estimate of the whole grid's (the "logQ" correction of sampled softmax: Bengio & Senécal,
//! IEEE TNN 19(4), 2008; Jean et al., ACL 2015, § 3). The fixed bins stand for themselves.

use opde_geom::{Bin, CandidateGrid};
use rand::Rng;

/// Revolution offsets (bins) of the near negatives, both signs, unless a run sets its own.
pub const DEFAULT_NEAR: [u32; 4] = [1, 2, 4, 8];

/// The candidates of one training sample and the log-weight of each.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingBins {
    /// Distinct bins, the truth at index 0.
    pub bins: Vec<Bin>,
    /// `ln` of how many bins of the grid each candidate stands for: 0 for the truth, its near
    /// neighbours and its flipped twin; `ln(rest / drawn)` for the random ones.
    pub log_weights: Vec<f32>,
}

/// `count` distinct bins, the truth first, then the truth's revolution neighbours at `near` bins
/// (both signs). With `count ≥ grid.len()` the whole grid (truth first, every log-weight 0).
pub fn training_bins(
    grid: &CandidateGrid,
    truth: Bin,
    count: usize,
    near: &[u32],
    rng: &mut impl Rng,
) -> TrainingBins {
    let n = grid.revolutions();
    let mut taken = vec![false; grid.len()];
    let mut out = Vec::with_capacity(count.min(grid.len()));
    let mut push = |b: Bin, out: &mut Vec<Bin>| {
        let i = grid.index(b);
        if out.len() < count && !taken[i] {
            taken[i] = true;
            out.push(b);
        }
    };
    push(truth, &mut out);
    for &d in near {
        for a in [
            (truth.revolution + d) % n,
            (truth.revolution + n - d % n) % n,
        ] {
            push(
                Bin {
                    reflection: truth.reflection,
                    revolution: a,
                },
                &mut out,
            );
        }
    }
    push(
        Bin {
            reflection: 1 - truth.reflection,
            revolution: truth.revolution,
        },
        &mut out,
    );
    let fixed = out.len();
    let want = count.min(grid.len());
    while out.len() < want {
        let i = rng.random_range(0..grid.len());
        if let Some(b) = grid.bin(i) {
            push(b, &mut out);
        }
    }
    let drawn = want - fixed;
    let random_weight = if drawn == 0 {
        0.0
    } else {
        ((grid.len() - fixed) as f32 / drawn as f32).ln()
    };
    let mut log_weights = vec![0.0; fixed];
    log_weights.resize(want, random_weight);
    TrainingBins {
        bins: out,
        log_weights,
    }
}
