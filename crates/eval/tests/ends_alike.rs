//! The ends-alike rule against hand-made distributions: the revolution of a part whose ends
//! look alike, decided up to the flip twin (the flipped candidate at `a` is the unflipped one at
//! `twin − a`).

use opde_eval::{Decision, EvalError, Outcome, Policy, PoseDistribution};
use opde_geom::{Bin, CandidateGrid};

fn rule(twin: Option<f32>) -> Result<Policy, EvalError> {
    Policy::for_part("ends-alike", 0.9, 15.0, twin)
}

/// Mass `m` spread evenly over bins `a−2..=a+2` of half `r` (wrapping), the rest uniform.
fn bump(probs: &mut [f32], r: usize, a: i64, m: f32) {
    for k in -2..=2 {
        probs[r * 360 + (a + k).rem_euclid(360) as usize] += m / 5.0;
    }
}

fn distribution(bumps: &[(usize, i64, f32)]) -> PoseDistribution {
    let rest: f32 = 1.0 - bumps.iter().map(|b| b.2).sum::<f32>();
    let mut probs = vec![rest / 720.0; 720];
    for &(r, a, m) in bumps {
        bump(&mut probs, r, a, m);
    }
    PoseDistribution::from_probs(CandidateGrid::default(), probs).expect("a distribution")
}

fn bin(reflection: u8, revolution: u32) -> Bin {
    Bin {
        reflection,
        revolution,
    }
}

#[test]
fn the_rule_merges_each_window_with_its_flipped_twin() {
    let p = rule(Some(180.0)).expect("a part with a twin");
    assert_eq!(p.label(), "ends-alike");
    // Half the mass at revolution 40 unflipped, half at its twin 180 − 40 = 140 flipped: each
    // half alone is a coin flip, together they are certain.
    let d = distribution(&[(0, 40, 0.48), (1, 140, 0.48)]);
    assert!(
        !Policy::from_name("pose", 0.9, 15.0)
            .expect("pose")
            .decide(&d)
            .expect("decides")
            .is_certain()
    );
    let out = p.decide(&d).expect("decides");
    let Outcome::Certain(Decision::NFold { windows, mass }) = &out else {
        panic!("certain, got {out:?}")
    };
    assert!(*mass > 0.96, "{mass}");
    assert_eq!(windows.len(), 2);
    assert_eq!((windows[0].reflection, windows[1].reflection), (0, 1));
    // Right for the truth at either twin; wrong a flip away from the twin, or a turn away.
    assert_eq!(out.is_correct(bin(0, 40), 360), Some(true));
    assert_eq!(out.is_correct(bin(1, 140), 360), Some(true));
    assert_eq!(out.is_correct(bin(1, 40), 360), Some(false));
    assert_eq!(out.is_correct(bin(0, 100), 360), Some(false));
    // Mass at a bin and the same bin flipped (not its twin) is not merged.
    let d = distribution(&[(0, 40, 0.48), (1, 40, 0.48)]);
    assert!(!p.decide(&d).expect("decides").is_certain());
    // The twin wraps: at 10° the twin of 350 is 20.
    let p = rule(Some(10.0)).expect("a twin");
    let d = distribution(&[(0, 350, 0.5), (1, 20, 0.47)]);
    let out = p.decide(&d).expect("decides");
    assert!(out.is_certain(), "{out:?}");
    assert_eq!(out.is_correct(bin(1, 20), 360), Some(true));
    assert_eq!(out.is_correct(bin(0, 350), 360), Some(true));
}

#[test]
fn a_part_whose_ends_differ_has_no_ends_alike_rule() {
    assert!(matches!(rule(None), Err(EvalError::NoTwin)));
    // Named without the part, it cannot decide.
    let p = Policy::from_name("ends-alike", 0.9, 15.0).expect("the name parses");
    let d = distribution(&[(0, 40, 0.9)]);
    assert!(matches!(p.decide(&d), Err(EvalError::NoTwin)));
    // The other rules ignore a twin.
    assert_eq!(
        Policy::for_part("pose", 0.9, 15.0, Some(180.0)).expect("pose"),
        Policy::from_name("pose", 0.9, 15.0).expect("pose")
    );
}
