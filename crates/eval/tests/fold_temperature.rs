//! A merging rule's own temperature: the power on the calibrated revolution fitted to the
//! truth's merged probability, sharper where the merged mass is under-confident, flatter where
//! it is over-confident; the power keeps each half's mass.

use opde_eval::{Policy, PoseDistribution, Rule, fit_revolution_power};
use opde_geom::{Bin, CandidateGrid};

/// Four fold copies of a bump at `a` (90° apart, 7 bins wide) in half 0 with `m` of the mass,
/// the rest spread evenly.
fn four_fold(a: u32, m: f32) -> PoseDistribution {
    let mut probs = vec![(1.0 - m) / 720.0; 720];
    for k in 0..4 {
        for w in -3i64..=3 {
            let b = (a as i64 + 90 * k + w).rem_euclid(360) as usize;
            probs[b] += m / 28.0;
        }
    }
    PoseDistribution::from_probs(CandidateGrid::default(), probs).expect("a distribution")
}

fn bin(revolution: u32) -> Bin {
    Bin {
        reflection: 0,
        revolution,
    }
}

#[test]
fn the_power_keeps_each_halfs_mass_and_sharpens_or_flattens() {
    let d = four_fold(10, 0.6);
    let same = d.with_revolution_power(1.0);
    for (a, b) in d.probs().iter().zip(same.probs()) {
        assert!((a - b).abs() < 1e-6);
    }
    let sharp = d.with_revolution_power(3.0);
    assert!((sharp.reflection_mass(0) - d.reflection_mass(0)).abs() < 1e-5);
    assert!(sharp.prob(bin(10)) > d.prob(bin(10)));
    let flat = d.with_revolution_power(0.25);
    assert!(flat.prob(bin(10)) < d.prob(bin(10)));
    assert!((flat.probs().iter().sum::<f32>() - 1.0).abs() < 1e-4);
}

#[test]
fn the_fold_rule_gets_its_own_temperature() {
    let rule = Policy::from_name("4-fold", 0.9, 15.0).expect("4-fold");
    // The truth is always one of the fold copies: the merged mass (0.6) is under-confident.
    let right: Vec<(PoseDistribution, Bin)> = (0..40)
        .map(|i| (four_fold(5 * i, 0.6), bin(5 * i + 90 * (i % 4))))
        .collect();
    let k = fit_revolution_power(&rule, &right).expect("a merging rule");
    assert!(k > 1.5, "sharper: {k}");
    // Half of the time the truth is between the copies: the bumps are over-confident.
    let half: Vec<(PoseDistribution, Bin)> = (0..40)
        .map(|i| {
            (
                four_fold(5 * i, 0.95),
                bin(5 * i + if i % 2 == 0 { 0 } else { 45 }),
            )
        })
        .collect();
    let k = fit_revolution_power(&rule, &half).expect("a merging rule");
    assert!(k < 1.0, "flatter: {k}");
    // The pose rule merges nothing: no temperature of its own.
    let pose = Policy::from_name("pose", 0.9, 15.0).expect("pose");
    assert_eq!(fit_revolution_power(&pose, &right), None);
    // A rule decides with its power: certain only once the merged mass is sharpened.
    let d = four_fold(10, 0.6);
    let mut r = Rule::given(rule.with_tau(0.75)); // half 1 keeps its 0.2
    assert!(!r.decide(&d).expect("decides").is_certain());
    r.revolution_power = Some(8.0);
    assert!(r.decide(&d).expect("decides").is_certain());
}
