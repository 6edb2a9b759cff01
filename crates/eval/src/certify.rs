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
//! A single sequence from the most confident case down is fragile: one confident error among
//! the first few hundred cases fails its first test and ends it, however right the rest are
//! (the spacer's ends-alike rule on cal: 819 of 821 right at confidence ≥ 0.99, one error among
//! the 17 most confident). So when the rule's own claim — "decide when the confidence is at
//! least the target" — decides enough cases, the sequence gets a second start there: the
//! fallback procedure (Wiens 2003, "A fixed sequence Bonferroni procedure for testing multiple
//! endpoints", Pharmaceutical Statistics 2; Wiens & Dmitrienko 2005, J. Biopharm. Stat. 15),
//! with weight α/2 on the first test and α/2 on the rule's claim. A test that passes hands its
//! level on to the next; a test that fails hands on nothing, and the sequence resumes at the
//! rule's claim with its own α/2. Unbroken, the tests from the claim on run at the full α, as
//! a single sequence would. The fallback procedure is a closed weighted-Bonferroni test, so its
//! family-wise error stays ≤ α under any dependence between the tests, and the guarantee above
//! holds unchanged. The start is fixed from the confidences alone, before any label is read.
//!
//! Clopper–Pearson bounds (Clopper & Pearson 1934, "The use of confidence or fiducial limits
//! illustrated in the case of the binomial", Biometrika 26) are computed from the same binomial
//! tails by bisection.

use serde::{Deserialize, Serialize};

use crate::EvalError;
use crate::distribution::PoseDistribution;
use crate::policy::Policy;
use opde_geom::Bin;

/// One held-out case of one rule: the confidence the rule compares with τ (the decided
/// reflection's mass, or the best window's) and whether the decision it would make is right.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoredCase {
    pub confidence: f32,
    pub correct: bool,
}

/// A case of `policy`: the confidence it compares with τ, and whether the decision it makes
/// when that confidence suffices is right about `truth`. A decision `d`'s revolution check
/// refuses never decides (confidence 0).
pub fn score_case(
    policy: &Policy,
    d: &PoseDistribution,
    truth: Bin,
) -> Result<ScoredCase, EvalError> {
    let outcome = policy.with_tau(f32::MIN_POSITIVE).decide_unchecked(d)?;
    // A decision the revolution check refuses is refused at every τ (the best window does not
    // depend on τ): it never decides.
    if d.revolution_check()
        .and_then(|c| c.refusal(&outcome, d.grid()))
        .is_some()
    {
        return Ok(ScoredCase {
            confidence: 0.0,
            correct: false,
        });
    }
    Ok(ScoredCase {
        confidence: outcome.confidence(),
        // A mass below the smallest τ never decides: as if wrong.
        correct: outcome
            .is_correct(truth, d.grid().revolutions())
            .unwrap_or(false),
    })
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

/// The one-sided `1 − alpha` Clopper–Pearson upper bound on a rate seen `k` times in `n` (1
/// when k = n).
pub fn clopper_pearson_upper(k: usize, n: usize, alpha: f64) -> f64 {
    if n == 0 {
        return 1.0;
    }
    1.0 - clopper_pearson_lower(n - k, n, alpha)
}

/// Certifies a threshold for one rule (see the module docs).
pub fn certify(cases: &[ScoredCase], target: f64, alpha: f64) -> Result<Certificate, EvalError> {
    certify_at_least(cases, target, alpha, f32::NEG_INFINITY)
}

/// Like [`certify`], with no threshold looser than `floor`: the fixed sequence stops before the
/// first threshold below it. The precision guarantee is the same (a shorter fixed sequence), and
/// no single decision rests on a confidence below `floor` — a set of decisions can be 99 % right
/// while its least confident members are near coin flips, and those are the ones to re-orient.
pub fn certify_at_least(
    cases: &[ScoredCase],
    target: f64,
    alpha: f64,
    floor: f32,
) -> Result<Certificate, EvalError> {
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
    let steps = sequence(cases, floor);
    let tests = Tests::plan(&steps, target, alpha);
    let mut best: Option<(Step, f64)> = None;
    // The level the previous test handed on: its own when it passed, nothing when it failed.
    let mut carried = 0.0;
    for (i, step) in steps.iter().enumerate().skip(tests.first) {
        let level = carried + tests.weight(i);
        if level <= 0.0 {
            if i > tests.resume {
                break;
            }
            continue;
        }
        let p = binomial_cdf(step.errors, step.decisions, 1.0 - target);
        if p <= level {
            best = Some((*step, p));
            carried = level;
        } else {
            carried = 0.0;
        }
    }
    let need = tests.need;
    Ok(match best {
        Some((step, p_value)) => Certificate {
            threshold: Some(step.threshold),
            target,
            alpha,
            cases: cases.len(),
            decisions: step.decisions,
            errors: step.errors,
            p_value,
            precision_lower_bound: clopper_pearson_lower(
                step.decisions - step.errors,
                step.decisions,
                alpha,
            ),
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

/// One threshold of the fixed sequence: decide when the confidence is at least `threshold`,
/// which decides the `decisions` most confident cases (ties together), `errors` of them wrong.
#[derive(Debug, Clone, Copy)]
struct Step {
    threshold: f32,
    decisions: usize,
    errors: usize,
}

/// The thresholds from the most confident case down, none below `floor`.
fn sequence(cases: &[ScoredCase], floor: f32) -> Vec<Step> {
    let mut sorted = cases.to_vec();
    sorted.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
    let (mut steps, mut errors, mut m) = (Vec::new(), 0, 0);
    while m < sorted.len() {
        // All cases tied with the m-th decide together.
        let threshold = sorted[m].confidence;
        if threshold < floor {
            break;
        }
        while m < sorted.len() && sorted[m].confidence >= threshold {
            errors += usize::from(!sorted[m].correct);
            m += 1;
        }
        steps.push(Step {
            threshold,
            decisions: m,
            errors,
        });
    }
    steps
}

/// Where the sequence's tests start and with what weight (see the module docs).
struct Tests {
    /// The first step tested, with weight `first_weight`.
    first: usize,
    first_weight: f64,
    /// The step that decides at the rule's own claim (confidence ≥ target), given the weight
    /// `resume_weight` when it comes after the first; `first` otherwise.
    resume: usize,
    resume_weight: f64,
    /// The fewest decisions, all right, the first test needs.
    need: usize,
}

impl Tests {
    fn plan(steps: &[Step], target: f64, alpha: f64) -> Tests {
        let first_at = |need: usize| {
            steps
                .iter()
                .position(|s| s.decisions >= need)
                .unwrap_or(steps.len())
        };
        let half_need = min_decisions(target, alpha / 2.0);
        let first = first_at(half_need);
        let claim = steps.iter().rposition(|s| s.threshold >= target as f32);
        match claim {
            Some(resume) if resume > first => Tests {
                first,
                first_weight: alpha / 2.0,
                resume,
                resume_weight: alpha / 2.0,
                need: half_need,
            },
            // The claim decides too few to split the level: one sequence at α.
            _ => {
                let first = first_at(min_decisions(target, alpha));
                Tests {
                    first,
                    first_weight: alpha,
                    resume: first,
                    resume_weight: 0.0,
                    need: min_decisions(target, alpha),
                }
            }
        }
    }

    fn weight(&self, step: usize) -> f64 {
        if step == self.first {
            self.first_weight
        } else if step == self.resume {
            self.resume_weight
        } else {
            0.0
        }
    }
}

/// A scene-level bootstrap of a certified threshold: instances of one scene share its lighting,
/// clutter and noise, so they are not independent. Scenes are resampled with replacement and
/// the decisions at the threshold recounted; the spread of the resampled Clopper–Pearson bound
/// and precision is what the one-shot bound does not show.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bootstrap {
    pub reps: usize,
    pub scenes: usize,
    /// 5th percentile and median of the (1 − α) lower bound on precision over the resamples.
    pub bound_p05: f64,
    pub bound_median: f64,
    /// 5th percentile of the resampled precision itself.
    pub precision_p05: f64,
}

/// Bootstraps `threshold` over the scenes of `cases` (`(scene, case)`), `reps` resamples from
/// `seed`. `None` without cases.
pub fn scene_bootstrap(
    cases: &[(u32, ScoredCase)],
    threshold: f32,
    alpha: f64,
    reps: usize,
    seed: u64,
) -> Option<Bootstrap> {
    let mut per_scene: std::collections::BTreeMap<u32, (usize, usize)> = Default::default();
    for (scene, c) in cases {
        let e = per_scene.entry(*scene).or_default();
        if c.confidence >= threshold {
            e.0 += 1;
            e.1 += usize::from(!c.correct);
        }
    }
    let scenes: Vec<(usize, usize)> = per_scene.into_values().collect();
    if scenes.is_empty() || reps == 0 {
        return None;
    }
    let mut state = seed;
    let mut bounds = Vec::with_capacity(reps);
    let mut precisions = Vec::with_capacity(reps);
    for _ in 0..reps {
        let (mut decisions, mut errors) = (0, 0);
        for _ in 0..scenes.len() {
            let (d, e) = scenes[(split_mix(&mut state) % scenes.len() as u64) as usize];
            decisions += d;
            errors += e;
        }
        bounds.push(clopper_pearson_lower(decisions - errors, decisions, alpha));
        precisions.push(if decisions == 0 {
            1.0
        } else {
            (decisions - errors) as f64 / decisions as f64
        });
    }
    let quantile = |v: &mut Vec<f64>, q: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * q).round() as usize]
    };
    Some(Bootstrap {
        reps,
        scenes: scenes.len(),
        bound_p05: quantile(&mut bounds, 0.05),
        bound_median: quantile(&mut bounds, 0.5),
        precision_p05: quantile(&mut precisions, 0.05),
    })
}

/// SplitMix64 (Steele, Lea, Flood: "Fast splittable pseudorandom number generators", OOPSLA
/// 2014): enough for resampling, and no dependency for it.
fn split_mix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
