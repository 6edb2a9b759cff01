//! The task rule (the paper's acceptable uncertainty from the task): it decides as the window
//! rule when the tolerance is the window, and its certified threshold keeps the failure rate of
//! the insertions it acts on within ε in at least 1 − α of seeded synthetic repeats.

use crate::common::Rng;
use opde_eval::{Decision, Outcome, Policy, PoseDistribution, ScoredCase, certify, score_case};
use opde_geom::{Bin, CandidateGrid};

fn task(tolerance_deg: f32, tau: f32) -> Policy {
    Policy::from_name(&format!("task:{tolerance_deg}"), tau, 0.0).expect("a task rule")
}

#[test]
fn the_task_rule_is_named_parsed_and_checked() {
    let p = task(7.5, 0.9);
    assert_eq!(
        p,
        Policy::Task {
            tolerance_deg: 7.5,
            tau: 0.9
        }
    );
    assert_eq!(p.label(), "task:7.5");
    assert!(Policy::from_name("task:wide", 0.9, 15.0).is_err());
    for bad in [0.0, -3.0, 200.0, f32::NAN] {
        assert!(task(bad, 0.9).validate(360).is_err(), "{bad}");
    }
    // Under half a bin no candidate lies wholly inside the tolerance: refused, not decided.
    let d = PoseDistribution::from_probs(CandidateGrid::default(), vec![1.0 / 720.0; 720])
        .expect("uniform");
    assert!(task(0.4, 0.9).decide(&d).is_err());
    let grid = CandidateGrid::default();
    assert_eq!(task(7.5, 0.9).window_deg_on(&grid), Some(15.0));
    assert_eq!(task(5.0, 0.9).window_deg_on(&grid), Some(9.0));
    assert_eq!(task(0.5, 0.9).window_deg_on(&grid), Some(1.0));
}

/// A random peaked distribution on `grid`: a few bumps of random width and weight over a floor.
fn peaked(grid: CandidateGrid, rng: &mut Rng) -> PoseDistribution {
    let n = grid.len();
    let mut p = vec![rng.next_f64() * 1e-4; n];
    for _ in 0..1 + rng.below(3) {
        let (centre, width, weight) = (rng.below(n), 0.5 + 8.0 * rng.next_f64(), rng.next_f64());
        let b = grid.revolutions() as usize;
        let (half, at) = (centre / b, centre % b);
        for k in 0..b {
            let d = (k as f64 - at as f64)
                .abs()
                .min(b as f64 - (k as f64 - at as f64).abs());
            p[half * b + k] += weight * (-0.5 * (d / width).powi(2)).exp();
        }
    }
    let s: f64 = p.iter().sum();
    PoseDistribution::from_probs(grid, p.iter().map(|v| (v / s) as f32).collect())
        .expect("normalised")
}

/// With the tolerance the window's half (±7.5° and 15° on the 1° grid), the task rule decides
/// exactly as the window rule: the same windows, the same masses, certain at the same τ.
#[test]
fn the_task_rule_matches_the_window_rule_when_the_tolerance_is_the_window() {
    let grid = CandidateGrid::default();
    let mut rng = Rng(7);
    for i in 0..200 {
        let d = peaked(grid, &mut rng);
        let tau = 0.3 + 0.69 * rng.next_f64() as f32;
        let by_task = task(7.5, tau).decide(&d).expect("valid");
        let by_window = Policy::Pose {
            tau,
            window_deg: 15.0,
        }
        .decide(&d)
        .expect("valid");
        assert_eq!(by_task.is_certain(), by_window.is_certain(), "case {i}");
        assert_eq!(by_task.confidence(), by_window.confidence(), "case {i}");
        if let (Outcome::Certain(a), Outcome::Certain(b)) = (&by_task, &by_window) {
            assert_eq!(a, b, "case {i}");
        }
    }
}

/// One synthetic case: a model that puts `c` on a commanded bin and its neighbours and is
/// over-confident — the truth is the commanded bin with probability 1 − 4 (1 − c), else
/// outside the tolerance. Returns the distribution, the true bin and the exact probability that
/// an insertion acting on it fails.
fn overconfident_case(grid: CandidateGrid, rng: &mut Rng) -> (PoseDistribution, Bin, f64) {
    let (n, b) = (grid.len(), grid.revolutions());
    let c = 1.0 - 0.05 * rng.next_f64().powi(2);
    let fail = (4.0 * (1.0 - c)).min(1.0);
    let m = rng.below(n);
    let (half, at) = ((m / b as usize) as u8, (m % b as usize) as u32);
    let mut p = vec![(1.0 - c) / (n - 3) as f64; n];
    for (k, share) in [(b - 1, 0.1), (0, 0.8), (1, 0.1)] {
        p[half as usize * b as usize + ((at + k) % b) as usize] = c * share;
    }
    let revolution = if rng.next_f64() < fail {
        // Anywhere more than one bin away: outside ±1 bin of the commanded one.
        (at + 2 + rng.below(b as usize - 3) as u32) % b
    } else {
        at
    };
    let d = PoseDistribution::from_probs(grid, p.iter().map(|&v| v as f32).collect())
        .expect("normalised");
    (
        d,
        Bin {
            reflection: half,
            revolution,
        },
        fail,
    )
}

/// LTT's promise for the task rule: certified at precision 1 − ε (ε = 1 %, α = 5 %) on 3,000
/// cal cases of an over-confident model, the insertions it then acts on fail at most ε of the
/// time in at least 95 % of 200 seeded repeats — where acting on the model's own probability
/// (P(fail) ≤ ε) fails more often than ε.
#[test]
fn the_task_rules_certification_keeps_the_failure_rate_within_epsilon() {
    // A 10° grid (72 bins) keeps 200 repeats fast; ±15° counts the commanded bin and its two
    // neighbours.
    let grid = CandidateGrid::new(10.0).expect("grid");
    let rule = task(15.0, 0.5);
    let (epsilon, alpha) = (0.01, 0.05);
    // The failure rate of a threshold, exactly: the mean failure probability of the test cases
    // it decides.
    let mut rng = Rng(2026);
    let test: Vec<(f32, f64)> = (0..5000)
        .map(|_| {
            let (d, _, fail) = overconfident_case(grid, &mut rng);
            let outcome = rule.with_tau(f32::MIN_POSITIVE).decide(&d).expect("valid");
            let Outcome::Certain(Decision::Pose { window }) = &outcome else {
                panic!("decides at the smallest τ");
            };
            assert_eq!(window.len, 3);
            (outcome.confidence(), fail)
        })
        .collect();
    let failure_rate = |tau: f32| {
        let decided: Vec<f64> = test
            .iter()
            .filter(|(c, _)| *c >= tau)
            .map(|&(_, f)| f)
            .collect();
        (
            decided.iter().sum::<f64>() / decided.len().max(1) as f64,
            decided.len(),
        )
    };
    let (naive, naive_n) = failure_rate(1.0 - epsilon as f32);
    assert!(
        naive > epsilon && naive_n > 500,
        "acting on P(fail) ≤ ε must fail more than ε here: {naive} over {naive_n}"
    );
    let (mut within, mut certified) = (0, 0);
    for repeat in 0..200u64 {
        let mut rng = Rng(1000 + repeat);
        let cases: Vec<ScoredCase> = (0..3000)
            .map(|_| {
                let (d, truth, _) = overconfident_case(grid, &mut rng);
                score_case(&rule, &d, truth).expect("valid")
            })
            .collect();
        let cert = certify(&cases, 1.0 - epsilon, alpha).expect("certifies");
        let rate = match cert.threshold {
            Some(t) => {
                certified += 1;
                failure_rate(t).0
            }
            None => 0.0,
        };
        within += usize::from(rate <= epsilon);
    }
    // Measured: 133 of 200 certified, 199 within ε. A single sequence at the full α certified
    // 160 (197 within): the fallback's first test runs at α/2, and on this over-confident model
    // the second start (confidence ≥ 1 − ε) fails, so its half of α buys nothing here.
    assert!(
        certified >= 120,
        "only {certified} of 200 repeats certified"
    );
    assert!(within >= 190, "{within} of 200 repeats within ε");
}
