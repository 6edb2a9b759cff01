//! The envelope's revolution gate (issue 27) on the view it was measured on: object-2 with the
//! depth scale read 0.5 % near, twice the paper's initial-pose noise. The shipped model decided
//! the pose certain (mass 0.986) in a window 15° from the true revolution, while the part's
//! geometry (the evidence) put the revolution outside that window.

use crate::{envelope_of, one_scene, shipped};
use std::path::PathBuf;

use opde_api::{RuleChoice, Scene};
use opde_eval::{Action, Outcome};
use opde_synth::noise::NoiseConfig;

/// Scene 6 of `opde synth --object builtin:object-2 --scenes 30 --test-fraction 1 --seed 34024
/// --noise scale-0.5` (a development split of session 27), alone.
fn near_scaled_bin() -> PathBuf {
    one_scene("revolution-gate", "object-2", (30, 34024, 6), |c| {
        c.test_noise = NoiseConfig::scale_off(-0.005)
    })
}

/// The initial pose the shift suite drew for instance 3 under twice the paper's noise
/// (`opde eval --shift noise-x2 --seed 5 --dump-wrong`, the model before the gate), and the
/// seed of its crop. The true bin: reflection 0, revolution 101.
const INIT: [[f32; 4]; 4] = [
    [0.526_209_83, 0.850_323_2, -0.007_326_464, 45.390_99],
    [0.850_048_9, -0.526_232_1, -0.022_287_492, 39.721_46],
    [-0.022_806_99, 0.005_500_045_6, -0.999_724_75, 498.887_9],
    [0.0, 0.0, 0.0, 1.0],
];
const SEED: u64 = 2_798_032_990_524_713_792;
const TRUE_REVOLUTION: u32 = 101;

#[test]
fn regression_a_pose_window_the_parts_geometry_did_not_hold_was_decided_15_degrees_off() {
    let data = near_scaled_bin();
    let mut model = shipped("object-2");
    let scene = Scene::read_bop(&data.join("test/000006"), 0).expect("the bin's cloud");
    let rule = model
        .rule(&RuleChoice {
            policy: "pose".into(),
            ..RuleChoice::default()
        })
        .expect("the pose rule");
    let init = opde_geom::pose::pose_from_matrix(&INIT).expect("a rigid pose");

    let gated = model.predict_one(&scene, &init, &rule, SEED).unwrap();
    let scored = gated.scored.as_ref().expect("a distribution");
    match &scored.outcome {
        Outcome::Uncertain { reason, best_mass } => {
            assert!(
                reason.contains("the part's geometry puts the revolution at"),
                "the reason names the gate: {reason}"
            );
            assert!(*best_mass > 0.95, "the window's mass is kept: {best_mass}");
        }
        o => panic!("expected the revolution gate to refuse the window, got {o:?}"),
    }
    // The reflection is not the gate's to refuse.
    let reflection = model
        .rule(&RuleChoice {
            policy: "reflection".into(),
            ..RuleChoice::default()
        })
        .expect("the reflection rule");
    assert!(scored.decision(&reflection).unwrap().is_certain());

    // Without the revolution gate the same view is decided, certain and off the true revolution.
    let mut envelope = envelope_of(&model);
    assert!(envelope.revolution_agree_share.is_some(), "shipped gated");
    envelope.revolution_agree_share = None;
    model.predictor_mut().set_envelope_gate(Some(envelope));
    let ungated = model.predict_one(&scene, &init, &rule, SEED).unwrap();
    assert_eq!(ungated.action(), Some(Action::Act));
    let Outcome::Certain(opde_eval::Decision::Pose { window }) =
        &ungated.scored.as_ref().unwrap().outcome
    else {
        panic!("expected a pose decision without the gate");
    };
    let truth = opde_geom::Bin {
        reflection: 0,
        revolution: TRUE_REVOLUTION,
    };
    assert!(
        !window.contains(truth, 360),
        "the ungated window {window:?} was expected to miss the true revolution"
    );
    let _ = std::fs::remove_dir_all(&data);
}
