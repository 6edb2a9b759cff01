//! Temperature scaling (Guo et al., "On Calibration of Modern Neural Networks", ICML 2017,
//! § 4.2), in two factors: the distribution over the grid is `p(r, a) = p(r) · p(a | r)`, and
//! each factor gets its own temperature, fitted on held-out cases by the negative log-likelihood
//! of the truth. With logits `l`:
//!
//! - `s = l / T` (the revolution temperature), `z_r = logsumexp_a s(r, a)`;
//! - `ln p(a | r) = s(r, a) − z_r`, `ln p(r) = log-softmax(z / T_r)` (the reflection temperature).
//!
//! With `T_r = 1` this is plain temperature scaling. A second factor is needed because one
//! temperature is fitted mostly to the revolution (hundreds of bins) and leaves the reflection,
//! a two-way choice, as under- or over-confident as it was. Neither moves an argmax within its
//! factor: calibration changes how often a rule is certain, not what it decides.

use crate::EvalError;

/// The fitted temperatures lie within this range.
pub const TEMPERATURE_RANGE: (f64, f64) = (0.05, 20.0);

/// One held-out case: the logits over the whole grid and the index of the true bin.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationCase {
    pub logits: Vec<f32>,
    pub truth: usize,
}

/// The two temperatures (1 and 1: the raw softmax).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Temperatures {
    pub revolution: f32,
    pub reflection: f32,
}

impl Default for Temperatures {
    fn default() -> Self {
        Self {
            revolution: 1.0,
            reflection: 1.0,
        }
    }
}

/// `ln Σ exp(v)`, stable (−∞ for nothing or all −∞).
pub fn log_sum_exp(v: impl Iterator<Item = f64> + Clone) -> f64 {
    let max = v.clone().fold(f64::NEG_INFINITY, f64::max);
    if max == f64::NEG_INFINITY {
        return max;
    }
    max + v.map(|x| (x - max).exp()).sum::<f64>().ln()
}

/// Per half `r` of a grid of `halves × (logits.len() / halves)` bins: `(z_r, s(r, ·))`.
fn factors(logits: &[f32], halves: usize, t: &Temperatures) -> Vec<(f64, Vec<f64>)> {
    let per = logits.len() / halves;
    logits
        .chunks(per)
        .map(|half| {
            let s: Vec<f64> = half
                .iter()
                .map(|&l| l as f64 / t.revolution as f64)
                .collect();
            (log_sum_exp(s.iter().copied()), s)
        })
        .collect()
}

impl Temperatures {
    /// Calibrated log-probabilities over the grid (index `r · B + a`, `halves` reflections), to
    /// use as logits: their softmax is the calibrated distribution.
    pub fn apply(&self, logits: &[f32], halves: usize) -> Vec<f32> {
        let f = factors(logits, halves, self);
        let tr = self.reflection as f64;
        let norm = log_sum_exp(f.iter().map(|(z, _)| z / tr));
        f.iter()
            .flat_map(|(z, s)| {
                let log_pr = z / tr - norm;
                s.iter().map(move |x| (log_pr + x - z) as f32)
            })
            .collect()
    }

    /// `(−ln p(true bin), −ln p(true reflection))` of one case.
    fn nll(&self, case: &CalibrationCase, halves: usize) -> (f64, f64) {
        let f = factors(&case.logits, halves, self);
        let per = case.logits.len() / halves;
        let (r, a) = (case.truth / per, case.truth % per);
        let tr = self.reflection as f64;
        let norm = log_sum_exp(f.iter().map(|(z, _)| z / tr));
        let log_pr = f[r].0 / tr - norm;
        let log_pa = f[r].1[a] - f[r].0;
        (-(log_pr + log_pa), -log_pr)
    }
}

impl CalibrationCase {
    pub fn new(logits: Vec<f32>, truth: usize) -> Result<Self, EvalError> {
        if truth >= logits.len() {
            return Err(EvalError::WrongLength {
                expected: truth + 1,
                got: logits.len(),
            });
        }
        if let Some((index, &value)) = logits.iter().enumerate().find(|(_, l)| !l.is_finite()) {
            return Err(EvalError::BadValue { index, value });
        }
        Ok(Self { logits, truth })
    }
}

/// Mean `−ln p(true bin)` and mean `−ln p(true reflection)` of the cases under the
/// temperatures, over a grid of `halves` reflections, in one pass.
pub fn mean_nlls(cases: &[CalibrationCase], halves: usize, t: &Temperatures) -> (f64, f64) {
    let (bin, reflection) = cases.iter().fold((0.0, 0.0), |(b, r), c| {
        let (nb, nr) = t.nll(c, halves);
        (b + nb, r + nr)
    });
    let n = cases.len().max(1) as f64;
    (bin / n, reflection / n)
}

/// Mean `−ln p(true bin)`.
pub fn mean_nll(cases: &[CalibrationCase], halves: usize, t: &Temperatures) -> f64 {
    mean_nlls(cases, halves, t).0
}

/// Mean `−ln p(true reflection)`.
pub fn mean_reflection_nll(cases: &[CalibrationCase], halves: usize, t: &Temperatures) -> f64 {
    mean_nlls(cases, halves, t).1
}

/// The mean of the paired differences `a[i] − b[i]` and its standard error (`sd / √n`, the
/// sample standard deviation): how far one setting's per-case losses lie above another's on the
/// same cases, and how sure that is. `(0, 0)` for fewer than two pairs.
pub fn paired_difference(a: &[f64], b: &[f64]) -> (f64, f64) {
    let n = a.len().min(b.len());
    if n < 2 {
        return (0.0, 0.0);
    }
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    let mean = d.iter().sum::<f64>() / n as f64;
    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, (var / n as f64).sqrt())
}

/// The minimum of a convex function of `β = 1/T` over [`TEMPERATURE_RANGE`], by golden-section
/// search; returns `T`.
fn golden_temperature(f: impl Fn(f64) -> f64) -> f32 {
    let (mut lo, mut hi) = (1.0 / TEMPERATURE_RANGE.1, 1.0 / TEMPERATURE_RANGE.0);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut fa, mut fb) = (f(a), f(b));
    while hi - lo > 1e-5 * (1.0 + lo) {
        if fa <= fb {
            hi = b;
            (b, fb) = (a, fa);
            a = hi - g * (hi - lo);
            fa = f(a);
        } else {
            lo = a;
            (a, fa) = (b, fb);
            b = lo + g * (hi - lo);
            fb = f(b);
        }
    }
    (2.0 / (lo + hi)) as f32
}

/// Fits the revolution temperature by the mean NLL of the true revolution given the true
/// reflection, then the reflection temperature by the mean NLL of the true reflection. The NLL of
/// the true bin is the sum of the two, so together they minimise it over both temperatures. Each
/// loss is convex in its `β = 1/T` (a log-sum-exp of linear functions minus a linear one), so
/// golden-section search finds each minimum.
pub fn fit_temperatures(
    cases: &[CalibrationCase],
    halves: usize,
) -> Result<Temperatures, EvalError> {
    if cases.is_empty() {
        return Err(EvalError::OutOfRange {
            what: "the number of calibration cases",
            range: "≥ 1",
            got: 0.0,
        });
    }
    if halves == 0 || cases.iter().any(|c| c.logits.len() % halves != 0) {
        return Err(EvalError::WrongLength {
            expected: halves,
            got: cases[0].logits.len(),
        });
    }
    // −ln p(a | r) of the true half does not depend on T_r.
    let revolution = golden_temperature(|beta| {
        let t = Temperatures {
            revolution: (1.0 / beta) as f32,
            reflection: 1.0,
        };
        let (bin, reflection) = mean_nlls(cases, halves, &t);
        bin - reflection
    });
    let reflection = golden_temperature(|beta| {
        let t = Temperatures {
            revolution,
            reflection: (1.0 / beta) as f32,
        };
        mean_reflection_nll(cases, halves, &t)
    });
    Ok(Temperatures {
        revolution,
        reflection,
    })
}

/// A merging rule's own revolution temperature, as the power on the calibrated revolution that
/// minimises the mean −ln of the truth's merged probability ([`Policy::merged_truth_prob`]) over
/// `cases` (calibrated distributions and true bins of the fitting split): 2^(j/8) for
/// j = −24..=24 (⅛ to 8, the range of [`TEMPERATURE_RANGE`] about a fitted temperature). A
/// fold-merged mass fitted with the whole grid's temperature is under-confident (docs/results.md,
/// cap-4). `None` for a rule that merges nothing, or without cases.
pub fn fit_revolution_power(
    policy: &crate::Policy,
    cases: &[(crate::PoseDistribution, opde_geom::Bin)],
) -> Option<f32> {
    let (d0, t0) = cases.first()?;
    policy.merged_truth_prob(d0, *t0)?;
    let nll = |k: f32| -> f64 {
        cases
            .iter()
            .map(|(d, truth)| {
                let q = policy
                    .merged_truth_prob(&d.with_revolution_power(k), *truth)
                    .unwrap_or(0.0);
                -(q.max(1e-30) as f64).ln()
            })
            .sum::<f64>()
            / cases.len() as f64
    };
    (-24..=24)
        .map(|j| 2f32.powf(j as f32 / 8.0))
        .map(|k| (k, nll(k)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| k)
}
