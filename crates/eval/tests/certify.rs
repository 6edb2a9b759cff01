//! The certifier: exact binomial numbers against hand-computed and published values, and the
//! controls issue 12 asks for (a calibrated model's certified threshold meets its target on
//! fresh data; an over-sharpened model's wrong decisions are not certified).

use crate::common::Rng;
use opde_eval::{ScoredCase, binomial_cdf, certify, clopper_pearson_lower, min_decisions};

/// Cases of a calibrated model: a confidence c, right with probability exactly c.
fn calibrated(n: usize, rng: &mut Rng) -> Vec<ScoredCase> {
    (0..n)
        .map(|_| {
            // Confidence spread like a model's decided masses: many near 1, the rest lower.
            let c = 1.0 - 0.5 * rng.next_f64().powi(6);
            ScoredCase {
                confidence: c as f32,
                correct: rng.next_f64() < c,
            }
        })
        .collect()
}

#[test]
fn binomial_numbers_match_hand_computed_values() {
    // P(Binom(10, 0.5) ≤ 3) = (1 + 10 + 45 + 120) / 1024.
    assert!((binomial_cdf(3, 10, 0.5) - 176.0 / 1024.0).abs() < 1e-12);
    // Zero errors in n: 0.99ⁿ; 299 is the first n with 0.99ⁿ ≤ 0.05 (issue 12's number).
    assert!((binomial_cdf(0, 299, 0.01) - 0.99f64.powi(299)).abs() < 1e-12);
    assert_eq!(min_decisions(0.99, 0.05), 299);
    assert_eq!(min_decisions(0.995, 0.05), 598);
    assert_eq!(binomial_cdf(5, 5, 0.3), 1.0);
    // Clopper–Pearson, all n of n right: the lower bound is α^(1/n) (closed form).
    let lb = clopper_pearson_lower(100, 100, 0.05);
    assert!((lb - 0.05f64.powf(0.01)).abs() < 1e-9, "{lb}");
    // 95 of 100 right, one-sided 95 %: the Beta(0.05; 95, 6) quantile, 0.8977466 (computed
    // independently by bisection on the exact tail Σ C(100, j) pʲ(1 − p)¹⁰⁰⁻ʲ, j ≥ 95, with
    // Python's integer math.comb).
    let lb = clopper_pearson_lower(95, 100, 0.05);
    assert!((lb - 0.897_746_6).abs() < 1e-6, "{lb}");
}

#[test]
fn too_few_cases_certify_nothing_and_say_how_many_are_needed() {
    let cases: Vec<ScoredCase> = (0..298)
        .map(|_| ScoredCase {
            confidence: 0.999,
            correct: true,
        })
        .collect();
    let c = certify(&cases, 0.99, 0.05).expect("valid");
    assert_eq!(c.threshold, None);
    assert_eq!(c.min_decisions, 299);
    let mut more = cases.clone();
    more.push(cases[0]);
    let c = certify(&more, 0.99, 0.05).expect("valid");
    assert_eq!(c.threshold, Some(0.999));
    assert_eq!((c.decisions, c.errors), (299, 0));
    assert!(
        c.p_value <= 0.05 && c.precision_lower_bound >= 0.99,
        "{c:?}"
    );
    assert!(certify(&more, 1.0, 0.05).is_err());
    let nan = [ScoredCase {
        confidence: f32::NAN,
        correct: true,
    }];
    assert!(certify(&nan, 0.99, 0.05).is_err());
}

/// Positive control: on a calibrated model with n = 3,000 held-out cases, the certified
/// threshold meets the 99 % target in at least 95 % of 200 repetitions. The target is judged
/// on the population, exactly: with c = 1 − u⁶/2 (u uniform) right with probability c, the
/// precision of the rule c ≥ τ is E[c | c ≥ τ] = 1 − (1 − τ)/7; and on a fresh draw of 3,000
/// cases the rule's decisions are tallied too.
#[test]
fn certified_thresholds_hold_on_fresh_draws() {
    let mut rng = Rng(12);
    let (mut held, mut certified, mut fresh_wrong, mut fresh_decided) = (0, 0, 0, 0);
    for _ in 0..200 {
        let c = certify(&calibrated(3000, &mut rng), 0.99, 0.05).expect("valid");
        let Some(tau) = c.threshold else { continue };
        certified += 1;
        if 1.0 - (1.0 - tau as f64) / 7.0 >= 0.99 {
            held += 1;
        }
        for case in calibrated(3000, &mut rng) {
            if case.confidence >= tau {
                fresh_decided += 1;
                fresh_wrong += usize::from(!case.correct);
            }
        }
    }
    assert!(certified >= 190, "certified only {certified} of 200");
    assert!(
        held as f64 >= 0.95 * certified as f64,
        "{held} of {certified} held"
    );
    // Over all fresh draws together, the certified rules' precision is above the target.
    let precision = 1.0 - fresh_wrong as f64 / fresh_decided as f64;
    assert!(
        precision >= 0.99,
        "{precision} over {fresh_decided} fresh decisions"
    );
}

/// Negative control: an over-sharpened model (a tiny temperature) is confident everywhere and
/// wrong 5 % of the time; no threshold may pass, or only one above every wrong decision.
#[test]
fn an_over_sharpened_model_is_not_certified() {
    let mut rng = Rng(7);
    let cases: Vec<ScoredCase> = (0..3000)
        .map(|_| ScoredCase {
            confidence: (1.0 - 1e-6 * rng.next_f64()) as f32,
            correct: rng.next_f64() > 0.05,
        })
        .collect();
    let c = certify(&cases, 0.99, 0.05).expect("valid");
    match c.threshold {
        None => {}
        Some(_) => assert!(
            c.errors as f64 / c.decisions as f64 <= 0.01,
            "wrong decisions certified: {c:?}"
        ),
    }
}

#[test]
fn a_floor_keeps_the_least_confident_decisions_out() {
    // 1000 right decisions at 0.99, then 200 at 0.6 of which 2 are wrong: together 99.8 % right,
    // so the plain certifier decides all; with a floor of 0.9 only the confident ones decide.
    let mut cases: Vec<ScoredCase> = (0..1000)
        .map(|_| ScoredCase {
            confidence: 0.99,
            correct: true,
        })
        .collect();
    cases.extend((0..200).map(|i| ScoredCase {
        confidence: 0.6,
        correct: i >= 2,
    }));
    let plain = certify(&cases, 0.99, 0.05).expect("valid");
    assert_eq!(
        (plain.threshold, plain.decisions, plain.errors),
        (Some(0.6), 1200, 2)
    );
    let floored = opde_eval::certify_at_least(&cases, 0.99, 0.05, 0.9).expect("valid");
    assert_eq!(
        (floored.threshold, floored.decisions, floored.errors),
        (Some(0.99), 1000, 0)
    );
    // A floor above every confidence certifies nothing.
    let none = opde_eval::certify_at_least(&cases, 0.99, 0.05, 0.995).expect("valid");
    assert_eq!(none.threshold, None);
}

/// Regression (the spacer's ends-alike rule, issue 30): one confident error among the 17 most
/// confident of 821 cases at confidence ≥ 0.99 (2 wrong in all) failed the single sequence's
/// first test and with it the whole rule. The sequence now resumes at the rule's own claim.
#[test]
fn regression_spacer_one_confident_error_among_the_top_17_ends_nothing() {
    let case = |confidence: f32, correct: bool| ScoredCase {
        confidence,
        correct,
    };
    let mut cases = Vec::new();
    for i in 0..821 {
        // Most confident first; wrong at ranks 9 and 600.
        cases.push(case(1.0 - 1e-5 * i as f32, i != 9 && i != 600));
    }
    // Below the claim: 300 cases at 0.95, 10 % wrong.
    cases.extend((0..300).map(|i| case(0.95, i % 10 != 0)));
    let c = certify(&cases, 0.99, 0.05).expect("valid");
    assert_eq!(c.threshold, Some(1.0 - 1e-5 * 820.0), "{c:?}");
    assert_eq!((c.decisions, c.errors), (821, 2));
    assert!(
        c.p_value <= 0.025 && c.precision_lower_bound > 0.99,
        "{c:?}"
    );
    assert_eq!(c.min_decisions, min_decisions(0.99, 0.025));
}

/// The split costs nothing when the most confident cases are right: the sequence runs on from
/// the claim at the full α, exactly where the single sequence would stop.
#[test]
fn an_unbroken_sequence_certifies_what_the_single_one_did() {
    let case = |confidence: f32, correct: bool| ScoredCase {
        confidence,
        correct,
    };
    // 1000 right above the claim, then 400 below it of which every 40th is wrong.
    let mut cases: Vec<ScoredCase> = (0..1000)
        .map(|i| case(1.0 - 1e-6 * i as f32, true))
        .collect();
    cases.extend((0..400).map(|i| case(0.98 - 1e-5 * i as f32, i % 40 != 39)));
    let c = certify(&cases, 0.99, 0.05).expect("valid");
    // The single sequence at α: the loosest m with P(Binom(m, 0.01) ≤ errors) ≤ 0.05.
    let mut want = None;
    let mut errors = 0;
    for m in 1..=cases.len() {
        errors += usize::from(!cases[m - 1].correct);
        if m >= 299 {
            if binomial_cdf(errors, m, 0.01) > 0.05 {
                break;
            }
            want = Some(m);
        }
    }
    assert_eq!(Some(c.decisions), want, "{c:?}");
    assert!(c.decisions > 1000, "{c:?}");
}

/// The guarantee with the second start: a model whose decisions are 98.9 % right everywhere,
/// with every confidence above the target (so the second start is the whole set), is certified
/// at 99 % in at most α of 400 repetitions (measured: 10 of 400).
#[test]
fn the_second_start_keeps_false_certificates_under_alpha() {
    let mut rng = Rng(2412);
    let mut false_certificates = 0;
    for _ in 0..400 {
        let cases: Vec<ScoredCase> = (0..2000)
            .map(|_| ScoredCase {
                confidence: (0.99 + 0.0099 * rng.next_f64()) as f32,
                correct: rng.next_f64() < 0.989,
            })
            .collect();
        if certify(&cases, 0.99, 0.05)
            .expect("valid")
            .threshold
            .is_some()
        {
            false_certificates += 1;
        }
    }
    assert!(
        false_certificates <= 20,
        "{false_certificates} of 400 certified a 98.9 % rule at 99 %"
    );
}
