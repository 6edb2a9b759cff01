//! Temperature scaling (Guo et al., "On Calibration of Modern Neural Networks", ICML 2017,
//! § 4.2): one scalar `T` divides every logit. Fitted on held-out cases by the mean negative
//! log-likelihood of the true bin, it makes the probabilities honest without moving any argmax,
//! so it changes how often a rule is certain, not what it decides.

use crate::EvalError;

/// The fitted temperature lies within this range.
pub const TEMPERATURE_RANGE: (f64, f64) = (0.05, 20.0);

/// One held-out case: the logits over the whole grid and the index of the true bin.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationCase {
    pub logits: Vec<f32>,
    pub truth: usize,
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

    /// `−ln softmax(β · logits)[truth]`, in f64.
    fn nll(&self, beta: f64) -> f64 {
        let max = self
            .logits
            .iter()
            .copied()
            .fold(f32::NEG_INFINITY, f32::max) as f64;
        let sum: f64 = self
            .logits
            .iter()
            .map(|&l| (beta * (l as f64 - max)).exp())
            .sum();
        sum.ln() - beta * (self.logits[self.truth] as f64 - max)
    }
}

/// Mean `−ln p(true bin)` of the cases with every logit divided by `temperature`.
pub fn mean_nll(cases: &[CalibrationCase], temperature: f64) -> f64 {
    let beta = 1.0 / temperature;
    cases.iter().map(|c| c.nll(beta)).sum::<f64>() / cases.len().max(1) as f64
}

/// The temperature within [`TEMPERATURE_RANGE`] that minimises [`mean_nll`]. The loss is convex
/// in `β = 1/T` (a log-sum-exp of linear functions minus a linear one), so a golden-section
/// search on β finds its minimum.
pub fn fit_temperature(cases: &[CalibrationCase]) -> Result<f32, EvalError> {
    if cases.is_empty() {
        return Err(EvalError::OutOfRange {
            what: "the number of calibration cases",
            range: "≥ 1",
            got: 0.0,
        });
    }
    let nll = |beta: f64| mean_nll(cases, 1.0 / beta);
    let (mut lo, mut hi) = (1.0 / TEMPERATURE_RANGE.1, 1.0 / TEMPERATURE_RANGE.0);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut fa, mut fb) = (nll(a), nll(b));
    while hi - lo > 1e-5 * (1.0 + lo) {
        if fa <= fb {
            hi = b;
            (b, fb) = (a, fa);
            a = hi - g * (hi - lo);
            fa = nll(a);
        } else {
            lo = a;
            (a, fa) = (b, fb);
            b = lo + g * (hi - lo);
            fb = nll(b);
        }
    }
    Ok((2.0 / (lo + hi)) as f32)
}
