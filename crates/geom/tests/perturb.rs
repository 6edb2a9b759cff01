//! Initial poses made from the ground truth: the chosen reflection and revolution are what the
//! grid's ground-truth bin reads back, and the noise has the stated size.

use opde_geom::{CandidateGrid, PoseNoise, gaussian, perturbed_pose, random_initial_pose};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::common::{camera_pose, frame};

proptest! {
    #[test]
    fn the_true_bin_undoes_the_chosen_reflection_and_revolution(
        gt in camera_pose(),
        f in frame(),
        flip in any::<bool>(),
        rev in 0.0f32..360.0,
        seed in any::<u64>(),
    ) {
        let g = CandidateGrid::default();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let init = perturbed_pose(&gt, &f, flip, rev, &PoseNoise::NONE, &mut rng);
        let truth = g.ground_truth_bin(&init, &gt, &f);
        // The candidate of the true bin is the ground truth to within half a grid step.
        let cand = g.candidate(&init, &f, truth);
        let angle = (cand.rotation.inverse() * gt.rotation).angle().to_degrees();
        prop_assert!(angle <= 0.5 + 1e-2, "candidate {angle}° from the truth");
        // The candidate turns about the axis, so the symmetry origin coincides exactly.
        prop_assert!((f.centre_in(&cand) - f.centre_in(&gt)).norm() < 1e-2);
        // The part's centre does not move under reflection and revolution (no noise).
        prop_assert!((f.centre_in(&init) - f.centre_in(&gt)).norm() < 1e-2);
    }

    #[test]
    fn with_the_papers_noise_the_truth_is_still_the_nearest_bin_within_tolerance(
        gt in camera_pose(),
        f in frame(),
        seed in any::<u64>(),
    ) {
        let g = CandidateGrid::default();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let init = random_initial_pose(&gt, &f, &PoseNoise::default(), &mut rng);
        let truth = g.ground_truth_bin(&init, &gt, &f);
        let cand = g.candidate(&init, &f, truth);
        // Tilt noise (σ 3° per axis) stays in the swing; 6σ bounds what remains.
        let angle = (cand.rotation.inverse() * gt.rotation).angle().to_degrees();
        prop_assert!(angle < 6.0 * 3.0 * 2f32.sqrt() + 0.5 + 6.0 * 0.5, "{angle}°");
    }
}

#[test]
fn noise_has_the_stated_sigma() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let n = 20_000;
    let samples: Vec<f32> = (0..n).map(|_| gaussian(&mut rng, 3.0)).collect();
    let mean = samples.iter().sum::<f32>() / n as f32;
    let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / n as f32;
    assert!(mean.abs() < 0.06, "mean {mean}");
    assert!((var.sqrt() - 3.0).abs() < 0.06, "σ {}", var.sqrt());
}

#[test]
fn the_same_seed_gives_the_same_initial_pose() {
    let gt = opde_geom::Pose::translation(0.0, 0.0, 500.0);
    let f = opde_geom::SymmetryFrame::default();
    let draw = |s| {
        random_initial_pose(
            &gt,
            &f,
            &PoseNoise::default(),
            &mut ChaCha8Rng::seed_from_u64(s),
        )
    };
    assert_eq!(draw(9), draw(9));
    assert_ne!(draw(9), draw(10));
}
