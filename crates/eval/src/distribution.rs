//! `PoseDistribution`: probabilities over the candidate grid (2 reflections × B revolutions),
//! with marginals, windows, the most likely pose and circular statistics.

use opde_geom::{Bin, CandidateGrid};
use serde::{Deserialize, Serialize};

use crate::EvalError;
use crate::revolution_check::RevolutionCheck;

/// Probabilities summing to 1 over a `CandidateGrid`, index `r·B + a`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseDistribution {
    grid: CandidateGrid,
    probs: Vec<f32>,
    /// The second reading a windowed decision must agree with (`None`: decisions unchecked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    revolution_check: Option<RevolutionCheck>,
}

/// Circular statistics of one reflection half.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CircularStats {
    /// Probability mass of the half.
    pub mass: f32,
    /// Circular mean revolution (degrees, 0–360) of the half's conditional distribution.
    pub mean_deg: f32,
    /// Mean resultant length (0: spread evenly, 1: a single bin).
    pub resultant: f32,
    /// Circular standard deviation `sqrt(−2 ln R)` in degrees (infinite for R = 0).
    pub std_deg: f32,
}

/// A run of consecutive revolution bins within one reflection half (wrapping at 360°).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Window {
    pub reflection: u8,
    /// First revolution bin of the run.
    pub start: u32,
    /// Number of bins.
    pub len: u32,
    pub mass: f32,
}

impl Window {
    /// Whether `bin` lies in the window (same reflection, revolution within the wrapped run).
    pub fn contains(&self, bin: Bin, revolutions: u32) -> bool {
        bin.reflection == self.reflection
            && (bin.revolution + revolutions - self.start) % revolutions < self.len
    }

    /// Whether `bin` lies in the window's inner bins: one bin in from either end for a window of
    /// three bins or more (the whole window otherwise).
    pub fn holds_inside(&self, bin: Bin, revolutions: u32) -> bool {
        if self.len < 3 {
            return self.contains(bin, revolutions);
        }
        Self {
            start: (self.start + 1) % revolutions,
            len: self.len - 2,
            ..*self
        }
        .contains(bin, revolutions)
    }

    /// The number of bins a window of `window_deg` degrees spans on `grid`, `⌈w / step⌉` (at
    /// least 1, at most a whole turn).
    pub fn bins(grid: &CandidateGrid, window_deg: f32) -> u32 {
        ((window_deg / grid.step_deg()).ceil() as u32).clamp(1, grid.revolutions())
    }

    /// The window's middle bin (for an even length, the later of the two middle ones).
    pub fn centre_bin(&self, revolutions: u32) -> Bin {
        Bin {
            reflection: self.reflection,
            revolution: (self.start + self.len / 2) % revolutions,
        }
    }

    /// The window's centre in degrees.
    pub fn centre_deg(&self, grid: &CandidateGrid) -> f32 {
        ((self.start as f32 + (self.len as f32 - 1.0) / 2.0) * grid.step_deg()) % 360.0
    }
}

impl PoseDistribution {
    /// A distribution from probabilities; they must be finite, ≥ 0 and sum to 1 within 1e-3
    /// (they are then renormalised exactly).
    pub fn from_probs(grid: CandidateGrid, probs: Vec<f32>) -> Result<Self, EvalError> {
        check_len(&grid, probs.len())?;
        if let Some((index, &value)) = probs
            .iter()
            .enumerate()
            .find(|(_, p)| !(p.is_finite() && **p >= 0.0))
        {
            return Err(EvalError::BadValue { index, value });
        }
        let sum: f64 = probs.iter().map(|&p| p as f64).sum();
        if (sum - 1.0).abs() > 1e-3 {
            return Err(EvalError::NotNormalised { sum: sum as f32 });
        }
        let probs = probs.iter().map(|&p| (p as f64 / sum) as f32).collect();
        Ok(Self {
            grid,
            probs,
            revolution_check: None,
        })
    }

    /// The softmax of logits over the whole grid.
    pub fn from_logits(grid: CandidateGrid, logits: &[f32]) -> Result<Self, EvalError> {
        check_len(&grid, logits.len())?;
        if let Some((index, &value)) = logits.iter().enumerate().find(|(_, l)| !l.is_finite()) {
            return Err(EvalError::BadValue { index, value });
        }
        let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let exps: Vec<f64> = logits.iter().map(|&l| ((l - max) as f64).exp()).collect();
        let sum: f64 = exps.iter().sum();
        Ok(Self {
            grid,
            probs: exps.iter().map(|e| (e / sum) as f32).collect(),
            revolution_check: None,
        })
    }

    pub fn grid(&self) -> &CandidateGrid {
        &self.grid
    }

    /// The revolution within each half raised to the power `k` and renormalised, each half's
    /// mass kept: `p'(r, a) = p(r) · p(a | r)^k / Σ_b p(b | r)^k`. On calibrated probabilities
    /// this is the revolution temperature divided by `k` (a rule's own temperature).
    pub fn with_revolution_power(&self, k: f32) -> Self {
        if k == 1.0 {
            return self.clone();
        }
        let n = self.grid.revolutions() as usize;
        let mut probs = vec![0.0f32; self.probs.len()];
        for (half, out) in self.probs.chunks(n).zip(probs.chunks_mut(n)) {
            let mass: f64 = half.iter().map(|&p| p as f64).sum();
            let max = half.iter().copied().fold(0.0f32, f32::max) as f64;
            if mass <= 0.0 || max <= 0.0 {
                continue;
            }
            let powered: Vec<f64> = half
                .iter()
                .map(|&p| {
                    if p > 0.0 {
                        (((p as f64).ln() - max.ln()) * k as f64).exp()
                    } else {
                        0.0
                    }
                })
                .collect();
            let sum: f64 = powered.iter().sum();
            for (o, q) in out.iter_mut().zip(&powered) {
                *o = (mass * q / sum) as f32;
            }
        }
        Self {
            grid: self.grid,
            probs,
            revolution_check: self.revolution_check,
        }
    }

    /// The same distribution, its windowed decisions checked against `check`
    /// ([`RevolutionCheck::refusal`]).
    pub fn with_revolution_check(mut self, check: RevolutionCheck) -> Self {
        self.revolution_check = Some(check);
        self
    }

    /// The check its windowed decisions must pass, if any.
    pub fn revolution_check(&self) -> Option<&RevolutionCheck> {
        self.revolution_check.as_ref()
    }

    /// All probabilities, index `r·B + a`.
    pub fn probs(&self) -> &[f32] {
        &self.probs
    }

    pub fn prob(&self, bin: Bin) -> f32 {
        self.probs[self.grid.index(bin)]
    }

    /// The probabilities of one reflection half, by revolution bin.
    pub fn half(&self, reflection: u8) -> &[f32] {
        let b = self.grid.revolutions() as usize;
        &self.probs[reflection as usize * b..(reflection as usize + 1) * b]
    }

    /// Total mass of one reflection half.
    pub fn reflection_mass(&self, reflection: u8) -> f32 {
        self.half(reflection).iter().map(|&p| p as f64).sum::<f64>() as f32
    }

    /// The most probable bin (the first, on ties).
    pub fn most_likely(&self) -> Bin {
        let i = self
            .probs
            .iter()
            .enumerate()
            .fold((0, f32::NEG_INFINITY), |(bi, bp), (i, &p)| {
                if p > bp { (i, p) } else { (bi, bp) }
            })
            .0;
        self.grid.bin(i).expect("index within grid")
    }

    /// The most probable bin within one reflection half (the first, on ties).
    pub fn most_likely_in(&self, reflection: u8) -> Bin {
        let half = self.half(reflection);
        let a = (0..half.len())
            .max_by(|&i, &j| half[i].total_cmp(&half[j]))
            .unwrap_or(0);
        Bin {
            reflection,
            revolution: a as u32,
        }
    }

    /// Mass of `len` consecutive bins from `start` in one half, wrapping.
    pub fn window_mass(&self, reflection: u8, start: u32, len: u32) -> f32 {
        let half = self.half(reflection);
        let b = half.len() as u32;
        (0..len.min(b))
            .map(|k| half[((start + k) % b) as usize] as f64)
            .sum::<f64>() as f32
    }

    /// The number of bins a window of `window_deg` degrees spans, `⌈w / step⌉` (at least 1).
    pub fn window_bins(&self, window_deg: f32) -> u32 {
        Window::bins(&self.grid, window_deg)
    }

    /// The run of `⌈w/step⌉` consecutive bins within one half holding the most mass (DESIGN.md).
    pub fn best_window(&self, window_deg: f32) -> Window {
        self.best_window_of(self.window_bins(window_deg))
    }

    /// The run of `len` consecutive bins within one half holding the most mass.
    pub fn best_window_of(&self, len: u32) -> Window {
        let mut best = Window {
            reflection: 0,
            start: 0,
            len,
            mass: f32::NEG_INFINITY,
        };
        for r in 0..2u8 {
            for start in 0..self.grid.revolutions() {
                let m = self.window_mass(r, start, len);
                if m > best.mass {
                    best = Window {
                        reflection: r,
                        start,
                        len,
                        mass: m,
                    };
                }
            }
        }
        best
    }

    /// Circular statistics of one reflection half.
    pub fn circular(&self, reflection: u8) -> CircularStats {
        let half = self.half(reflection);
        let mass: f64 = half.iter().map(|&p| p as f64).sum();
        let (mut c, mut s) = (0.0f64, 0.0f64);
        for (a, &p) in half.iter().enumerate() {
            let th = (a as f64 * self.grid.step_deg() as f64).to_radians();
            c += p as f64 * th.cos();
            s += p as f64 * th.sin();
        }
        let (c, s) = if mass > 0.0 {
            (c / mass, s / mass)
        } else {
            (0.0, 0.0)
        };
        let r = (c * c + s * s).sqrt().min(1.0);
        let mean = s.atan2(c).to_degrees().rem_euclid(360.0);
        let std = if r > 0.0 {
            (-2.0 * r.ln()).sqrt().to_degrees()
        } else {
            f64::INFINITY
        };
        CircularStats {
            mass: mass as f32,
            mean_deg: mean as f32,
            resultant: r as f32,
            std_deg: std as f32,
        }
    }
}

fn check_len(grid: &CandidateGrid, got: usize) -> Result<(), EvalError> {
    if got != grid.len() {
        return Err(EvalError::WrongLength {
            expected: grid.len(),
            got,
        });
    }
    Ok(())
}
