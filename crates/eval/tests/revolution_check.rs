//! The revolution gate's check (`RevolutionCheck`): a windowed decision stands only when a window
//! holds the second reading's peak inside its end bins; reflection decisions and uncertain outcomes are untouched;
//! certification never counts a refused decision.

use opde_eval::{Decision, Outcome, Policy, PoseDistribution, RevolutionCheck, Window, score_case};
use opde_geom::{Bin, CandidateGrid};
use proptest::prelude::*;

const B: usize = 360;

/// A distribution with `mass` in a bump about `(r, a)` (halving per bin out to ±20, so the best
/// window of any odd length is the one centred on `a`) and the rest spread evenly.
fn peaked(r: u8, a: u32, mass: f32) -> PoseDistribution {
    let g = CandidateGrid::default();
    let mut p = vec![(1.0 - mass) / (2 * B) as f32; 2 * B];
    let w = |d: i64| 0.5f32.powi(d.abs() as i32);
    let total: f32 = (-20..=20).map(w).sum();
    for d in -20i64..=20 {
        p[r as usize * B + (a as i64 + d).rem_euclid(B as i64) as usize] += mass * w(d) / total;
    }
    PoseDistribution::from_probs(g, p).expect("sums to 1")
}

/// Evidence scores peaking at revolution `a` of half `r` (the other half lower everywhere).
fn evidence_at(r: usize, a: usize) -> Vec<f32> {
    (0..2 * B)
        .map(|i| {
            let (half, rev) = (i / B, i % B);
            let off = (rev as i64 - a as i64)
                .rem_euclid(B as i64)
                .min((a as i64 - rev as i64).rem_euclid(B as i64)) as f32;
            -off - if half == r { 0.0 } else { 50.0 }
        })
        .collect()
}

fn check_at(r: usize, a: usize) -> RevolutionCheck {
    RevolutionCheck::from_scores(&evidence_at(r, a)).expect("two halves")
}

#[test]
fn the_peaks_are_each_halfs_best_bin_and_a_nan_is_never_one() {
    let c = check_at(1, 200);
    assert_eq!(c.peaks, [200, 200]);
    assert!(c.scores[1] > c.scores[0]);
    let mut e = evidence_at(0, 10);
    e[10] = f32::NAN;
    let c = RevolutionCheck::from_scores(&e).unwrap();
    assert!(c.peaks[0] == 9 || c.peaks[0] == 11, "{:?}", c.peaks);
    assert_eq!(RevolutionCheck::from_scores(&[0.0; 3]), None);
    assert_eq!(RevolutionCheck::from_scores(&[]), None);
}

#[test]
fn a_pose_decision_whose_window_misses_the_evidence_peak_is_refused_with_the_reason() {
    let d = peaked(0, 100, 0.999);
    let pose = Policy::pose().with_tau(0.9);
    assert!(pose.decide(&d).unwrap().is_certain());
    // The evidence agrees: the decision stands.
    let agreeing = d.clone().with_revolution_check(check_at(0, 103));
    assert!(pose.decide(&agreeing).unwrap().is_certain());
    // The evidence reads 20° away: refused, the window's mass kept.
    let refusing = d.clone().with_revolution_check(check_at(0, 120));
    match pose.decide(&refusing).unwrap() {
        Outcome::Uncertain { reason, best_mass } => {
            assert!(reason.contains("120°"), "{reason}");
            assert!(
                reason.contains("outside the certificate's envelope"),
                "{reason}"
            );
            assert!(best_mass > 0.99);
        }
        o => panic!("expected a refusal, got {o:?}"),
    }
    // The reflection decision on the same distribution is untouched.
    let refl = Policy::reflection().with_tau(0.9);
    assert!(matches!(
        refl.decide(&refusing).unwrap(),
        Outcome::Certain(Decision::Reflection { reflection: 0, .. })
    ));
    // So is a task rule whose wider window holds the peak (±10°: 19 bins about 100).
    let task = Policy::Task {
        tolerance_deg: 10.0,
        tau: 0.9,
    };
    let near = d.with_revolution_check(check_at(0, 108));
    assert!(task.decide(&near).unwrap().is_certain());
    assert!(!pose.decide(&near).unwrap().is_certain());
}

/// Object-2 on a depth-scale split (36023, scene 27, instance 13, at the certificate's noise):
/// the window 200–214° at mass 0.988, the evidence's peak at 200° on its first bin, the true
/// revolution 199°, one bin outside. A reading on the edge bin leaves the truth as likely just
/// beyond the window as within it.
#[test]
fn regression_a_pose_window_whose_edge_bin_held_the_geometrys_revolution_missed_the_truth() {
    let d = peaked(0, 207, 0.999);
    let pose = Policy::pose().with_tau(0.9);
    match pose.decide(&d).unwrap() {
        Outcome::Certain(Decision::Pose { window }) => assert_eq!(window.start, 200),
        o => panic!("expected a pose decision, got {o:?}"),
    }
    for edge in [200, 214] {
        match pose
            .decide(&d.clone().with_revolution_check(check_at(0, edge)))
            .unwrap()
        {
            Outcome::Uncertain { reason, .. } => {
                assert!(
                    reason.contains("on the edge of the decided window"),
                    "{reason}"
                )
            }
            o => panic!("expected a refusal at {edge}°, got {o:?}"),
        }
    }
    for inner in [201, 207, 213] {
        assert!(
            pose.decide(&d.clone().with_revolution_check(check_at(0, inner)))
                .unwrap()
                .is_certain(),
            "{inner}° is inside the window"
        );
    }
}

#[test]
fn a_window_holds_inside_what_it_contains_less_its_end_bins() {
    let w = Window {
        reflection: 1,
        start: 355,
        len: 15,
        mass: 0.9,
    };
    let bin = |revolution| Bin {
        reflection: 1,
        revolution,
    };
    assert!(w.contains(bin(355), 360) && !w.holds_inside(bin(355), 360));
    assert!(w.contains(bin(9), 360) && !w.holds_inside(bin(9), 360));
    assert!(w.holds_inside(bin(356), 360) && w.holds_inside(bin(8), 360));
    assert!(w.holds_inside(bin(0), 360));
    assert!(!w.holds_inside(
        Bin {
            reflection: 0,
            revolution: 0
        },
        360
    ));
    // A window of one or two bins keeps them all.
    let narrow = Window { len: 2, ..w };
    assert!(narrow.holds_inside(bin(355), 360) && narrow.holds_inside(bin(356), 360));
}

#[test]
fn a_peak_in_the_other_half_refuses_a_window_in_this_one() {
    let d = peaked(0, 100, 0.999).with_revolution_check(check_at(1, 100));
    // Within the decided half the evidence's own peak is still bin 100: it agrees.
    assert!(
        Policy::pose()
            .with_tau(0.9)
            .decide(&d)
            .unwrap()
            .is_certain()
    );
    // A flat half reads nothing better than its first bin.
    let mut e = evidence_at(1, 100);
    e[..B].fill(f32::NEG_INFINITY);
    let none =
        peaked(0, 100, 0.999).with_revolution_check(RevolutionCheck::from_scores(&e).unwrap());
    match Policy::pose().with_tau(0.9).decide(&none).unwrap() {
        Outcome::Uncertain { reason, .. } => {
            assert!(reason.contains("reads no revolution"), "{reason}")
        }
        o => panic!("expected a refusal, got {o:?}"),
    }
}

#[test]
fn certification_never_counts_a_refused_decision() {
    let truth = Bin {
        reflection: 0,
        revolution: 100,
    };
    let d = peaked(0, 100, 0.999);
    let plain = score_case(&Policy::pose(), &d, truth).unwrap();
    assert!(plain.correct && plain.confidence > 0.99);
    let refused = score_case(
        &Policy::pose(),
        &d.with_revolution_check(check_at(0, 140)),
        truth,
    )
    .unwrap();
    assert_eq!(refused.confidence, 0.0);
    assert!(!refused.correct);
}

#[test]
fn the_check_survives_a_rules_own_temperature_and_serde() {
    let d = peaked(0, 100, 0.999).with_revolution_check(check_at(0, 140));
    let powered = d.with_revolution_power(0.5);
    assert_eq!(powered.revolution_check(), d.revolution_check());
    let json = serde_json::to_string(&d).unwrap();
    let back: PoseDistribution = serde_json::from_str(&json).unwrap();
    assert_eq!(back, d);
    // A distribution written without a check reads back without one.
    let bare = serde_json::to_string(&peaked(0, 100, 0.999)).unwrap();
    assert!(!bare.contains("revolution_check"));
}

proptest! {
    /// A pose decision stands exactly when its window holds the evidence's peak in its half,
    /// inside its end bins.
    #[test]
    fn a_pose_decision_stands_iff_its_window_holds_the_peak_inside(
        r in 0u8..2, a in 0u32..360, peak in 0usize..360, other in 0usize..2,
    ) {
        let d = peaked(r, a, 0.999);
        let pose = Policy::pose().with_tau(0.9);
        let window = match pose.decide(&d).unwrap() {
            Outcome::Certain(Decision::Pose { window }) => window,
            o => panic!("expected a pose decision, got {o:?}"),
        };
        let check = check_at(other, peak);
        let inside = window.holds_inside(
            Bin { reflection: r, revolution: check.peaks[r as usize] },
            360,
        );
        let decided = pose.decide(&d.with_revolution_check(check)).unwrap();
        prop_assert_eq!(decided.is_certain(), inside);
    }

    /// Inside is within: never a bin the window does not contain, and only its ends dropped.
    #[test]
    fn holding_inside_is_containing_less_the_two_end_bins(
        start in 0u32..360, len in 1u32..40, r in 0u8..2, a in 0u32..360,
    ) {
        let w = Window { reflection: r, start, len, mass: 0.5 };
        let bin = Bin { reflection: r, revolution: a };
        let at = (a + 360 - start) % 360;
        let expected = if len < 3 { at < len } else { at >= 1 && at + 1 < len };
        prop_assert_eq!(w.holds_inside(bin, 360), expected);
        prop_assert!(!w.holds_inside(bin, 360) || w.contains(bin, 360));
    }

    /// A refusal keeps the decision's mass; certain or not, an uncertain outcome stays as it was.
    #[test]
    fn the_check_never_makes_a_decision(a in 0u32..360, peak in 0usize..360, mass in 0.0f32..0.5) {
        let d = peaked(0, a, mass).with_revolution_check(check_at(0, peak));
        let pose = Policy::pose().with_tau(0.9);
        let checked = pose.decide(&d).unwrap();
        let unchecked = pose.decide_unchecked(&d).unwrap();
        prop_assert!(!checked.is_certain());
        prop_assert_eq!(checked, unchecked);
    }
}
