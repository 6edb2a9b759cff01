//! Rules with their thresholds' sources, reliability diagrams and the ECE, the scene bootstrap
//! and the precision interval that eval prints.

use opde_eval::{
    Evaluation, Outcome, Policy, RELIABILITY_BINS, ReliabilityPanel, Rule, ScoredCase, Tally,
    Threshold, clopper_pearson_lower, clopper_pearson_upper, expected_calibration_error,
    plot_reliability, reliability, scene_bootstrap, score_case,
};
use opde_geom::{Bin, CandidateGrid};

use opde_eval::PoseDistribution;

/// All mass on reflection `r`, revolution 10° (a spike): certain of both.
fn spike(r: u8) -> PoseDistribution {
    let g = CandidateGrid::default();
    let mut p = vec![0.0; g.len()];
    p[g.index(Bin {
        reflection: r,
        revolution: 10,
    })] = 1.0;
    PoseDistribution::from_probs(g, p).expect("sums to 1")
}

fn bin(r: u8, a: u32) -> Bin {
    Bin {
        reflection: r,
        revolution: a,
    }
}

#[test]
fn a_rule_that_is_not_certified_decides_nothing() {
    let d = spike(0);
    let rule = Rule {
        policy: Policy::reflection().with_tau(1.0),
        threshold: Threshold::NotCertified {
            why: "too few cases".into(),
        },
        revolution_power: None,
    };
    assert!(!rule.decides());
    assert_eq!(rule.tau(), None);
    let o = rule.decide(&d).expect("valid");
    assert!(!o.is_certain(), "{o:?}");
    assert_eq!(o.confidence(), 1.0, "the mass is still reported");
    assert!(
        rule.describe()
            .contains("not certified, decides nothing (too few cases)")
    );
    // In an evaluation it counts every instance and decides none.
    let mut e = Evaluation::with_rules("p", vec![rule, Rule::given(Policy::reflection())]);
    e.add(&d, bin(0, 10)).expect("valid");
    assert_eq!(e.tallies[0].decisions, 0);
    assert_eq!(e.tallies[1].decisions, 1);
    assert_eq!(e.rows()[0].tau, None);
    assert!(
        e.markdown()
            .contains("| reflection | not certified | 0 | 0 | 0.0 | – | – |")
    );
}

#[test]
fn a_certified_rule_decides_at_its_threshold_and_says_what_it_rests_on() {
    let rule = Rule {
        policy: Policy::pose().with_tau(0.8),
        threshold: Threshold::Certified {
            target: 0.99,
            alpha: 0.05,
            decisions: 400,
            errors: 1,
        },
        revolution_power: None,
    };
    assert_eq!(rule.tau(), Some(0.8));
    assert_eq!(rule.policy.window_deg(), Some(15.0));
    let text = rule.describe();
    assert!(text.contains("pose: τ 0.8000 certified"), "{text}");
    assert!(text.contains("1 wrong in 400 held-out decisions"), "{text}");
    assert!(rule.decide(&spike(1)).expect("valid").is_certain());
}

#[test]
fn score_case_gives_the_confidence_and_whether_the_decision_is_right() {
    let d = spike(1);
    let c = score_case(&Policy::reflection(), &d, bin(1, 200)).expect("valid");
    assert_eq!((c.confidence, c.correct), (1.0, true));
    let c = score_case(&Policy::pose(), &d, bin(1, 200)).expect("valid");
    assert_eq!(
        (c.confidence, c.correct),
        (1.0, false),
        "window at 10°, truth 200°"
    );
    let c = score_case(&Policy::reflection(), &d, bin(0, 10)).expect("valid");
    assert!(!c.correct);
    // The outcome's confidence is the decided mass.
    let o = Policy::reflection().decide(&d).expect("valid");
    assert!(matches!(o, Outcome::Certain(_)) && o.confidence() == 1.0);
}

fn case(confidence: f32, correct: bool) -> ScoredCase {
    ScoredCase {
        confidence,
        correct,
    }
}

#[test]
fn reliability_bins_and_the_ece_by_hand() {
    // Bin [0.9, 1.0]: confidences 0.95 and 1.0 (mean 0.975), one right: accuracy 0.5.
    // Bin [0.5, 0.6): 0.55 twice, both right: accuracy 1.
    let cases = [
        case(0.95, true),
        case(1.0, false),
        case(0.55, true),
        case(0.55, true),
    ];
    let bins = reliability(&cases, RELIABILITY_BINS);
    assert_eq!(bins.len(), 2);
    assert_eq!((bins[0].count, bins[0].accuracy), (2, 1.0));
    assert!((bins[0].mean_confidence - 0.55).abs() < 1e-6);
    assert_eq!((bins[1].count, bins[1].accuracy), (2, 0.5));
    assert!((bins[1].mean_confidence - 0.975).abs() < 1e-6);
    // ECE = ½ · |1 − 0.55| + ½ · |0.5 − 0.975| = 0.225 + 0.2375.
    let ece = expected_calibration_error(&cases, RELIABILITY_BINS);
    assert!((ece - 0.4625).abs() < 1e-6, "{ece}");
    // A calibrated set in one bin has ECE 0: 0.75 confidence, 3 of 4 right.
    let calibrated = [
        case(0.75, true),
        case(0.75, true),
        case(0.75, true),
        case(0.75, false),
    ];
    assert!(expected_calibration_error(&calibrated, RELIABILITY_BINS) < 1e-6);
    assert_eq!(expected_calibration_error(&[], RELIABILITY_BINS), 0.0);
}

#[test]
fn the_reliability_diagram_is_drawn() {
    let path = std::env::temp_dir().join(format!("opde-reliability-{}.png", std::process::id()));
    let panel = ReliabilityPanel {
        task: "reflection".into(),
        before: vec![case(0.9, true), case(0.6, false)],
        after: vec![case(0.95, true), case(0.55, false)],
    };
    plot_reliability(&path, "test", &[panel.clone(), panel]).expect("draws");
    let bytes = std::fs::read(&path).expect("written");
    assert_eq!(&bytes[1..4], b"PNG");
    let _ = std::fs::remove_file(&path);
}

#[test]
fn the_scene_bootstrap_is_seeded_and_sees_a_bad_scene() {
    // 30 scenes of 20 right decisions each: every resample is all right.
    let good: Vec<(u32, ScoredCase)> = (0..30)
        .flat_map(|s| (0..20).map(move |_| (s, case(0.99, true))))
        .collect();
    let b = scene_bootstrap(&good, 0.9, 0.05, 200, 7).expect("cases");
    assert_eq!((b.reps, b.scenes), (200, 30));
    assert_eq!(b.precision_p05, 1.0);
    // 600 decisions all right: the bound is 0.05^(1/600) in every resample.
    assert!(
        (b.bound_p05 - 0.05f64.powf(1.0 / 600.0)).abs() < 1e-6,
        "{b:?}"
    );
    assert_eq!(Some(b), scene_bootstrap(&good, 0.9, 0.05, 200, 7), "seeded");
    // One scene whose decisions are all wrong: resamples that draw it twice drop the bound.
    let mut bad = good.clone();
    for c in bad.iter_mut().filter(|(s, _)| *s == 0) {
        c.1.correct = false;
    }
    let b2 = scene_bootstrap(&bad, 0.9, 0.05, 200, 7).expect("cases");
    assert!(
        b2.precision_p05 < 0.95 && b2.bound_p05 < b.bound_p05,
        "{b2:?}"
    );
    // Cases below the threshold are not decisions.
    assert_eq!(
        scene_bootstrap(&bad, 0.999, 0.05, 50, 1)
            .expect("cases")
            .precision_p05,
        1.0
    );
    assert_eq!(scene_bootstrap(&[], 0.9, 0.05, 10, 1), None);
}

#[test]
fn the_precision_interval_is_two_sided_clopper_pearson() {
    // 10 of 10: [0.025^(1/10), 1] (Clopper–Pearson's closed form at k = n).
    let t = Tally {
        instances: 20,
        decisions: 10,
        correct: 10,
    };
    let (lo, hi) = t.precision_interval().expect("decisions");
    assert!(
        (lo - 0.025f64.powf(0.1)).abs() < 1e-6 && hi == 1.0,
        "{lo} {hi}"
    );
    assert_eq!(t.wrong(), 0);
    // 0 of 10: [0, 1 − 0.025^(1/10)], the mirror image.
    assert!((clopper_pearson_upper(0, 10, 0.025) - (1.0 - 0.025f64.powf(0.1))).abs() < 1e-6);
    // 5 of 10 (R's binom.test(5, 10): 0.1871 … 0.8129).
    let half = Tally {
        instances: 10,
        decisions: 10,
        correct: 5,
    };
    let (lo, hi) = half.precision_interval().expect("decisions");
    assert!(
        (lo - 0.1871).abs() < 1e-4 && (hi - 0.8129).abs() < 1e-4,
        "{lo} {hi}"
    );
    assert!((clopper_pearson_lower(5, 10, 0.025) - lo).abs() < 1e-12);
    assert_eq!(Tally::default().precision_interval(), None);
}
