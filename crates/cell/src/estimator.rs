//! The pose estimator the cell runs before opde: it finds every visible part and gives it a pose
//! that is right up to the errors a real estimator makes on a rotationally symmetric part — a
//! wrong reflection at a given rate, a revolution that is either locked onto the part's cue or
//! anywhere, and the paper's small noise. Unlike evaluation's uniform draw (reflection and
//! revolution both random), these rates are the estimator's, so the baseline that trusts it is
//! wrong exactly as often as that estimator would be.

use opde_geom::{Pose, PoseNoise, SymmetryFrame, gaussian, perturbed_pose};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{CellError, check_range};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimator {
    /// Probability that the initial pose has the part's ends swapped.
    pub wrong_reflection: f32,
    /// Probability that the revolution is locked onto the truth (error Gaussian with
    /// `revolution_sigma_deg`); otherwise it is uniform over 360°.
    pub revolution_right: f32,
    pub revolution_sigma_deg: f32,
    /// Small Gaussian noise on top (translation, tilt, twist).
    pub noise: PoseNoise,
}

impl Estimator {
    /// The default for any part: the ends swapped on half the poses — its body is symmetric, so
    /// an estimator that matches the body cannot tell them apart (the paper's previous system
    /// made 8 incorrect insertions in 18 grasps, 44 %; its estimator's measured wrong-reflection
    /// rates, 86.4 % for object-1 and 53.8 % for object-2, are one option away) — and the
    /// revolution right as often as the reflection (on object-2 one recess decides both),
    /// within σ 3° (the paper's tilt noise), else anywhere.
    pub fn coin_flip() -> Self {
        Self {
            wrong_reflection: 0.5,
            revolution_right: 0.5,
            revolution_sigma_deg: 3.0,
            noise: PoseNoise::default(),
        }
    }

    pub fn validate(&self) -> Result<(), CellError> {
        check_range(
            self.wrong_reflection.into(),
            0.0,
            1.0,
            "the wrong-reflection rate",
            "0–1",
        )?;
        check_range(
            self.revolution_right.into(),
            0.0,
            1.0,
            "the right-revolution rate",
            "0–1",
        )?;
        check_range(
            self.revolution_sigma_deg.into(),
            0.0,
            180.0,
            "the revolution σ",
            "0–180°",
        )?;
        for (v, what) in [
            (self.noise.translation_mm, "the translation noise σ"),
            (self.noise.tilt_deg, "the tilt noise σ"),
            (self.noise.twist_deg, "the twist noise σ"),
        ] {
            check_range(v.into(), 0.0, 30.0, what, "0–30 (mm or °)")?;
        }
        Ok(())
    }

    /// An initial pose for a part truly at `cam_from_obj_gt`.
    pub fn initial_pose(
        &self,
        cam_from_obj_gt: &Pose,
        frame: &SymmetryFrame,
        rng: &mut impl Rng,
    ) -> Pose {
        let flip = rng.random::<f32>() < self.wrong_reflection;
        let revolution_deg = if rng.random::<f32>() < self.revolution_right {
            gaussian(rng, self.revolution_sigma_deg)
        } else {
            rng.random::<f32>() * 360.0
        };
        perturbed_pose(
            cam_from_obj_gt,
            frame,
            flip,
            revolution_deg,
            &self.noise,
            rng,
        )
    }

    /// The probability that a pose of this estimator, taken as it is, is wrong for a task:
    /// the reflection (`window_deg` `None`), or the reflection and the revolution within a
    /// window of `window_deg` centred on it. What the baseline's incorrect insertions are
    /// tested against.
    pub fn wrong_rate(&self, window_deg: Option<f32>) -> f64 {
        let right_reflection = 1.0 - self.wrong_reflection as f64;
        let Some(w) = window_deg else {
            return 1.0 - right_reflection;
        };
        // The revolution error: locked (Gaussian, widened by the twist noise) or uniform.
        let half = w as f64 / 2.0;
        let sigma = (self.revolution_sigma_deg as f64).hypot(self.noise.twist_deg as f64);
        let locked = if sigma == 0.0 {
            1.0
        } else {
            erf(half / (sigma * std::f64::consts::SQRT_2))
        };
        let p_rev = self.revolution_right as f64 * locked
            + (1.0 - self.revolution_right as f64) * (w as f64 / 360.0);
        1.0 - right_reflection * p_rev
    }
}

/// The error function (Abramowitz & Stegun 7.1.26, |error| ≤ 1.5e-7).
fn erf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let y = 1.0 - poly * (-x * x).exp();
    if x < 0.0 { -y } else { y }
}
