//! Certified decision thresholds: the threshold τ of a rule is chosen on held-out cases so that
//! the precision of its certain decisions is at least a target with a stated confidence.
//!
//! The procedure is fixed-sequence Learn-then-Test (Angelopoulos, Bates, Candès, Jordan, Lei:
//! "Learn then Test: Calibrating Predictive Algorithms to Achieve Risk Control", 2021, §3,
//! fixed-sequence testing). The hypotheses are ordered before any label is seen: case by case
//! from the most confident down, the rule "decide when the confidence is at least that of the
//! m-th case" is tested for m = the fewest decisions that can pass, then more. Each null
//! hypothesis "the precision is below `target`" is tested with the exact binomial p-value
//! P(Binom(m, 1 − target) ≤ errors); the sequence stops at the first test that fails, and the
//! loosest threshold that passed is certified. Each test at level α controls the family-wise
//! error at α, so with probability ≥ 1 − α the certified rule's precision is ≥ `target`.
//!
//! Clopper–Pearson bounds (Clopper & Pearson 1934, "The use of confidence or fiducial limits
//! illustrated in the case of the binomial", Biometrika 26) are computed from the same binomial
//! tails by bisection.

use serde::{Deserialize, Serialize};

use crate::EvalError;

/// One held-out case of one rule: the confidence the rule compares with τ (the decided
/// reflection's mass, or the best window's) and whether the decision it would make is right.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoredCase {
    pub confidence: f32,
    pub correct: bool,
}

/// What certification concluded for one rule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Certificate {
    /// The certified threshold: decide when the confidence is at least this. `None`: nothing
    /// can be certified on these cases (the rule must decide nothing).
    pub threshold: Option<f32>,
    /// Precision target and the error level α of the guarantee.
    pub target: f64,
    pub alpha: f64,
    /// Held-out cases, and how many of them the certified rule decides and gets wrong.
    pub cases: usize,
    pub decisions: usize,
    pub errors: usize,
    /// The binomial p-value of the certified threshold's test.
    pub p_value: f64,
    /// The one-sided (1 − α) Clopper–Pearson lower bound on its precision.
    pub precision_lower_bound: f64,
    /// The fewest decisions any threshold needs to be certified (all of them right).
    pub min_decisions: usize,
}

/// The fewest decisions, all right, that certify `target` at level `alpha`:
/// ⌈ln α / ln target⌉ (299 for 99 % at α = 0.05, 598 for 99.5 %).
pub fn min_decisions(target: f64, alpha: f64) -> usize {
    (alpha.ln() / target.ln()).ceil() as usize
}

/// P(Binom(n, p) ≤ k): the pmf terms `C(n, j) pʲ (1 − p)ⁿ⁻ʲ`, j = 0..=k, from the recurrence
/// `t(j+1) = t(j) · (n − j)/(j + 1) · p/(1 − p)` in log space, summed with log-sum-exp.
pub fn binomial_cdf(k: usize, n: usize, p: f64) -> f64 {
    if k >= n {
        return 1.0;
    }
    if p <= 0.0 {
        return 1.0;
    }
    if p >= 1.0 {
        return 0.0;
    }
    let (lp, lq) = (p.ln(), (1.0 - p).ln());
    let mut term = n as f64 * lq;
    let mut max = term;
    let mut terms = Vec::with_capacity(k + 1);
    terms.push(term);
    for j in 0..k {
        term += ((n - j) as f64).ln() - ((j + 1) as f64).ln() + lp - lq;
        terms.push(term);
        max = max.max(term);
    }
    let sum: f64 = terms.iter().map(|t| (t - max).exp()).sum();
    (max + sum.ln()).exp().min(1.0)
}

/// The one-sided `1 − alpha` Clopper–Pearson lower bound on a rate seen `k` times in `n`: the
/// `p` with P(Binom(n, p) ≥ k) = alpha (0 when k = 0).
pub fn clopper_pearson_lower(k: usize, n: usize, alpha: f64) -> f64 {
    if k == 0 || n == 0 {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        // P(X ≥ k) rises with p.
        let upper_tail = 1.0 - binomial_cdf(k - 1, n, mid);
        if upper_tail < alpha {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Certifies a threshold for one rule (see the module docs).
pub fn certify(cases: &[ScoredCase], target: f64, alpha: f64) -> Result<Certificate, EvalError> {
    let open_unit = |x: f64| x > 0.0 && x < 1.0;
    if !(open_unit(target) && open_unit(alpha)) {
        return Err(EvalError::Invalid(format!(
            "the precision target ({target}) and α ({alpha}) must lie strictly between 0 and 1"
        )));
    }
    if let Some(c) = cases.iter().find(|c| !c.confidence.is_finite()) {
        return Err(EvalError::Invalid(format!(
            "a case has the confidence {}: every confidence must be finite",
            c.confidence
        )));
    }
    let mut sorted = cases.to_vec();
    sorted.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
    let need = min_decisions(target, alpha);
    let mut best: Option<(f32, usize, usize, f64)> = None;
    let mut errors = 0;
    let mut m = 0;
    while m < sorted.len() {
        // All cases tied with the m-th decide together.
        let threshold = sorted[m].confidence;
        while m < sorted.len() && sorted[m].confidence >= threshold {
            errors += usize::from(!sorted[m].correct);
            m += 1;
        }
        if m < need {
            continue;
        }
        let p = binomial_cdf(errors, m, 1.0 - target);
        if p > alpha {
            break;
        }
        best = Some((threshold, m, errors, p));
    }
    Ok(match best {
        Some((threshold, decisions, errors, p_value)) => Certificate {
            threshold: Some(threshold),
            target,
            alpha,
            cases: cases.len(),
            decisions,
            errors,
            p_value,
            precision_lower_bound: clopper_pearson_lower(decisions - errors, decisions, alpha),
            min_decisions: need,
        },
        None => Certificate {
            threshold: None,
            target,
            alpha,
            cases: cases.len(),
            decisions: 0,
            errors: 0,
            p_value: 1.0,
            precision_lower_bound: 0.0,
            min_decisions: need,
        },
    })
}
