//! The envelope's ends gate (issue 27) on the view it was made for: object-1 in a bin with
//! distractor clutter, a block against the part's plain end, which the network read as the
//! part's head with a mass of 1.000 and which the shipped model decided, wrongly, before the gate.

use crate::{one_scene, shipped};
use std::path::{Path, PathBuf};

use opde_api::{RuleChoice, Scene};
use opde_geom::nalgebra::Vector3;
use opde_model::ModelError;

/// Scene 17 of `opde synth --object builtin:object-1 --scenes 30 --test-fraction 1 --seed
/// 34011 --distractors 5..15` (a development split of session 27: 5 to 15 distractor blocks),
/// alone.
fn cluttered_bin() -> PathBuf {
    one_scene("ends-gate", "object-1", (30, 34011, 17), |c| {
        c.distractors = (5, 15)
    })
}

/// The initial pose the shift suite drew for instance 2 under twice the paper's noise
/// (`opde eval --shift noise-x2 --seed 5 --dump-wrong`), and the seed of its crop.
const INIT: [[f32; 4]; 4] = [
    [0.244_548_5, 0.142_795_09, 0.959_065_1, 52.847_427],
    [-0.926_807_4, -0.256_295_2, 0.274_483, 28.814_47],
    [0.284_998_57, -0.955_993, 0.069_666_97, 456.214_14],
    [0.0, 0.0, 0.0, 1.0],
];
const SEED: u64 = 9_771_405_742_443_707_521;

/// The part's true axis (camera frame): instance 2's rotation applied to the object's z.
fn true_axis(data: &Path) -> Vector3<f32> {
    let text = std::fs::read_to_string(data.join("test/000017/scene_gt.json")).unwrap();
    let gt: serde_json::Value = serde_json::from_str(&text).unwrap();
    let r: Vec<f32> = gt["0"][2]["cam_R_m2c"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect();
    Vector3::new(r[2], r[5], r[8])
}

#[test]
fn regression_a_block_against_the_plain_end_was_read_as_the_head() {
    let data = cluttered_bin();
    let mut model = shipped("object-1");
    let scene = Scene::read_bop(&data.join("test/000017"), 0).expect("the bin's cloud");
    let rule = model
        .rule(&RuleChoice {
            policy: "reflection".into(),
            ..RuleChoice::default()
        })
        .expect("the reflection rule");
    let init = opde_geom::pose::pose_from_matrix(&INIT).expect("a rigid pose");

    let gated = model.predict_one(&scene, &init, &rule, SEED).unwrap();
    let refusal = gated.scored.expect_err("the ends gate refuses the pose");
    let ModelError::EndsDisagree { margin_nats } = refusal.error else {
        panic!("refused by another gate: {}", refusal.reason);
    };
    assert!(
        margin_nats < -100.0,
        "the evidence favours the other end by only {margin_nats} nats"
    );
    assert!(
        refusal
            .reason
            .contains("the crop's geometry favours the other"),
        "the reason names the gate: {}",
        refusal.reason
    );

    // Without the envelope the same view is decided, certain and the wrong way round.
    model.predictor_mut().set_envelope_gate(None);
    let ungated = model.predict_one(&scene, &init, &rule, SEED).unwrap();
    let scored = ungated
        .scored
        .as_ref()
        .expect("a distribution without the envelope");
    assert_eq!(ungated.action(), Some(opde_eval::Action::Act));
    let frame = model.meta().object.frame();
    let decided = scored.cam_from_obj_most_likely.rotation * frame.axis_obj();
    assert!(
        decided.dot(&true_axis(&data)) < -0.9,
        "the ungated decision was expected to read the part end for end"
    );
    let _ = std::fs::remove_dir_all(&data);
}
