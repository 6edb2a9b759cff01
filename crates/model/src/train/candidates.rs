//! Sub-sampled negatives for training: the true bin first, then its near neighbours (the hard
//! negatives that teach sharpness), the same revolution flipped, and random bins of the grid.
//! Inference always scores the whole grid.

use opde_geom::{Bin, CandidateGrid};
use rand::Rng;

/// Revolution offsets (bins) of the near negatives, both signs.
const NEAR: [u32; 4] = [1, 2, 4, 8];

/// `count` distinct bins, `truth` at index 0. With `count ≥ grid.len()` the whole grid (truth
/// first).
pub fn training_bins(
    grid: &CandidateGrid,
    truth: Bin,
    count: usize,
    rng: &mut impl Rng,
) -> Vec<Bin> {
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
    for d in NEAR {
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
    let want = count.min(grid.len());
    while out.len() < want {
        let i = rng.random_range(0..grid.len());
        if let Some(b) = grid.bin(i) {
            push(b, &mut out);
        }
    }
    out
}
