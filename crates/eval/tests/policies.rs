//! Policies on hand-made distributions: the expected decisions, coverage and precision.

use opde_eval::{Action, Decision, Evaluation, Outcome, Policy, PoseDistribution};
use opde_geom::{Bin, CandidateGrid};
use proptest::prelude::*;

fn grid() -> CandidateGrid {
    CandidateGrid::default()
}

/// A distribution with the given mass at each (reflection, revolution).
fn spikes(mass: &[((u8, u32), f32)]) -> PoseDistribution {
    let g = grid();
    let mut p = vec![0.0; g.len()];
    for &((r, a), m) in mass {
        p[g.index(Bin {
            reflection: r,
            revolution: a,
        })] += m;
    }
    PoseDistribution::from_probs(g, p).expect("sums to 1")
}

fn uniform() -> PoseDistribution {
    PoseDistribution::from_probs(grid(), vec![1.0 / 720.0; 720]).expect("sums to 1")
}

fn bin(r: u8, a: u32) -> Bin {
    Bin {
        reflection: r,
        revolution: a,
    }
}

fn nfold(n: u32, with_reflection: bool) -> Policy {
    Policy::NFold {
        n,
        with_reflection,
        tau: 0.99,
        window_deg: 15.0,
    }
}

#[test]
fn a_spike_is_certain_everywhere() {
    let d = spikes(&[((0, 100), 1.0)]);
    let r = Policy::reflection().decide(&d).expect("valid");
    assert_eq!(
        r,
        Outcome::Certain(Decision::Reflection {
            reflection: 0,
            mass: 1.0
        })
    );
    let p = Policy::pose().decide(&d).expect("valid");
    assert_eq!(p.action(), Action::Act);
    assert_eq!(p.is_correct(bin(0, 100), 360), Some(true));
    assert_eq!(p.is_correct(bin(0, 130), 360), Some(false));
    assert_eq!(p.is_correct(bin(1, 100), 360), Some(false));
    let Outcome::Certain(Decision::Pose { window }) = p else {
        panic!("certain")
    };
    assert_eq!(window.len, 15);
    assert!(window.contains(bin(0, 100), 360));
}

#[test]
fn a_uniform_is_uncertain_everywhere() {
    let d = uniform();
    for policy in [
        Policy::reflection(),
        Policy::pose(),
        nfold(4, false),
        nfold(4, true),
    ] {
        let o = policy.decide(&d).expect("valid");
        assert_eq!(o.action(), Action::Reorient, "{}", policy.label());
        assert_eq!(o.is_correct(bin(0, 0), 360), None);
    }
    let Outcome::Uncertain { best_mass, reason } = Policy::pose().decide(&d).expect("valid") else {
        panic!()
    };
    assert!((best_mass - 15.0 / 720.0).abs() < 1e-5);
    assert!(reason.contains("15° window"), "{reason}");
}

#[test]
fn two_spikes_180_degrees_apart() {
    let d = spikes(&[((0, 10), 0.5), ((0, 190), 0.5)]);
    assert!(Policy::reflection().decide(&d).expect("valid").is_certain());
    assert!(!Policy::pose().decide(&d).expect("valid").is_certain());
    let two = nfold(2, false).decide(&d).expect("valid");
    assert!(two.is_certain());
    assert_eq!(two.is_correct(bin(0, 190), 360), Some(true));
    assert_eq!(two.is_correct(bin(0, 100), 360), Some(false));
    // Four windows 90° apart cover both spikes as well.
    let four = nfold(4, false).decide(&d).expect("valid");
    assert_eq!(four.is_correct(bin(0, 10), 360), Some(true));
}

#[test]
fn mass_split_across_the_reflection() {
    let d = spikes(&[((0, 50), 0.5), ((1, 50), 0.5)]);
    let r = Policy::reflection().decide(&d).expect("valid");
    assert!(!r.is_certain());
    assert!(!Policy::pose().decide(&d).expect("valid").is_certain());
    // A part that may be flipped: one window per half at the same revolution.
    let flip_ok = nfold(1, true).decide(&d).expect("valid");
    assert!(flip_ok.is_certain());
    assert_eq!(flip_ok.is_correct(bin(1, 50), 360), Some(true));
    assert!(!nfold(1, false).decide(&d).expect("valid").is_certain());
}

#[test]
fn an_n_fold_comb() {
    let d = spikes(&[
        ((1, 0), 0.25),
        ((1, 90), 0.25),
        ((1, 180), 0.25),
        ((1, 270), 0.25),
    ]);
    assert!(!Policy::pose().decide(&d).expect("valid").is_certain());
    assert!(!nfold(2, false).decide(&d).expect("valid").is_certain());
    let four = nfold(4, false).decide(&d).expect("valid");
    assert!(four.is_certain());
    assert_eq!(four.is_correct(bin(1, 272), 360), Some(true));
    assert_eq!(four.is_correct(bin(0, 90), 360), Some(false));
    assert_eq!(
        Policy::reflection()
            .decide(&d)
            .expect("valid")
            .is_correct(bin(1, 5), 360),
        Some(true)
    );
}

#[test]
fn windows_wrap_at_360() {
    let d = spikes(&[((0, 359), 0.5), ((0, 2), 0.5)]);
    let Outcome::Certain(Decision::Pose { window }) = Policy::pose().decide(&d).expect("valid")
    else {
        panic!("certain")
    };
    assert!(
        window.contains(bin(0, 359), 360) && window.contains(bin(0, 2), 360),
        "{window:?}"
    );
}

#[test]
fn coverage_and_precision_over_instances() {
    let mut e = Evaluation::new("object-2", vec![Policy::reflection(), Policy::pose()]);
    e.add(&spikes(&[((0, 100), 1.0)]), bin(0, 100))
        .expect("valid"); // both right
    e.add(&spikes(&[((0, 100), 1.0)]), bin(0, 200))
        .expect("valid"); // reflection right, pose wrong
    e.add(&uniform(), bin(1, 5)).expect("valid"); // no decisions
    e.add(&spikes(&[((1, 7), 1.0)]), bin(0, 7)).expect("valid"); // both wrong
    let rows = e.rows();
    assert_eq!(
        (rows[0].task.as_str(), rows[0].instances),
        ("reflection", 4)
    );
    assert!((rows[0].coverage_pct - 75.0).abs() < 1e-9);
    assert!((rows[0].precision_pct.expect("decisions") - 100.0 * 2.0 / 3.0).abs() < 1e-9);
    assert!((rows[1].precision_pct.expect("decisions") - 100.0 / 3.0).abs() < 1e-9);
    // Right on the first two; the uniform's tie goes to reflection 0 (truth 1); the last is wrong.
    assert!((e.reflection_recall() - 0.5).abs() < 1e-12);
    assert!(
        e.markdown()
            .contains("| object-2 | 4 | pose | 0.9900 | 3 | 2 | 75.0 | 33.3 | 0.8–90.6 |"),
        "{}",
        e.markdown()
    );
}

#[test]
fn bad_distributions_and_policies_are_errors() {
    assert!(PoseDistribution::from_probs(grid(), vec![0.5; 720]).is_err());
    assert!(PoseDistribution::from_probs(grid(), vec![1.0; 10]).is_err());
    let mut nan = vec![1.0 / 720.0; 720];
    nan[3] = f32::NAN;
    assert!(PoseDistribution::from_probs(grid(), nan).is_err());
    assert!(
        nfold(7, false).decide(&uniform()).is_err(),
        "7 does not divide 360"
    );
    assert!(
        Policy::Pose {
            tau: 1.5,
            window_deg: 15.0
        }
        .decide(&uniform())
        .is_err()
    );
}

#[test]
fn circular_statistics() {
    let s = spikes(&[((0, 90), 1.0)]).circular(0);
    assert!(
        (s.mean_deg - 90.0).abs() < 1e-3 && (s.resultant - 1.0).abs() < 1e-5 && s.std_deg < 0.1,
        "{s:?}"
    );
    let u = uniform().circular(1);
    assert!(u.resultant < 1e-4 && (u.mass - 0.5).abs() < 1e-5, "{u:?}");
}

proptest! {
    #[test]
    fn softmax_sums_to_one_and_keeps_the_order(logits in prop::collection::vec(-50.0f32..50.0, 720)) {
        let d = PoseDistribution::from_logits(grid(), &logits).expect("finite");
        let sum: f64 = d.probs().iter().map(|&p| p as f64).sum();
        prop_assert!((sum - 1.0).abs() < 1e-5);
        let best = logits.iter().enumerate().fold((0, f32::NEG_INFINITY), |(bi, bv), (i, &v)| if v > bv { (i, v) } else { (bi, bv) }).0;
        prop_assert_eq!(grid().index(d.most_likely()), best);
    }
}
