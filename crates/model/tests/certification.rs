//! The rules a model decides with: certified thresholds from model.json by default, nothing
//! decided where certification failed, `--tau` overriding; old model.json files still read.

use opde_data::bop::SplitDigest;
use opde_eval::{Certificate, Threshold};
use opde_geom::PoseNoise;
use opde_model::{Calibration, Certification, CertifiedRule, DataRef, ModelConfig, ModelMeta};

use crate::fixture::{spec_of, stepped_shaft};

fn certificate(threshold: Option<f32>) -> Certificate {
    Certificate {
        threshold,
        target: 0.99,
        alpha: 0.05,
        cases: 1000,
        decisions: if threshold.is_some() { 450 } else { 0 },
        errors: usize::from(threshold.is_some()),
        p_value: 0.03,
        precision_lower_bound: 0.99,
        min_decisions: 299,
    }
}

fn meta(certification: Option<Certification>) -> ModelMeta {
    ModelMeta {
        format: opde_model::checkpoint::MODEL_FORMAT.into(),
        config: ModelConfig::cpu(),
        object: spec_of(&stepped_shaft()),
        obj_id: Some(1),
        calibration: Some(Calibration {
            revolution_temperature: 0.9,
            reflection_temperature: 0.8,
            data: DataRef::Legacy("old".into()),
            split: "val".into(),
            cases: 10,
            nll_before: 1.0,
            nll_after: 1.0,
            reflection_nll_before: 0.5,
            reflection_nll_after: 0.5,
        }),
        certification,
        revolution_body: None,
        evidence: None,
    }
}

pub fn certification(revolution_temperature: f32) -> Certification {
    Certification {
        target: 0.99,
        alpha: 0.05,
        min_tau: 0.9,
        revolution_temperature,
        reflection_temperature: 0.8,
        data: DataRef::Digest(SplitDigest {
            dataset: "d".into(),
            split: "cal".into(),
            seed: Some(3),
            scenes: 50,
            files: 200,
            sha256: "ab".repeat(32),
        }),
        pose_noise: PoseNoise::default(),
        seed: 1,
        min_visib: 0.5,
        envelope: None,
        rules: vec![
            CertifiedRule {
                rule: "reflection".into(),
                window_deg: None,
                certificate: certificate(Some(0.93)),
                bootstrap: None,
                coverage_at_target: 0.4,
                revolution_power: None,
            },
            CertifiedRule {
                rule: "pose".into(),
                window_deg: Some(15.0),
                certificate: certificate(None),
                bootstrap: None,
                coverage_at_target: 0.0,
                revolution_power: None,
            },
        ],
    }
}

#[test]
fn an_uncertified_model_decides_at_the_default_tau() {
    let rules = meta(None)
        .rules(&["reflection", "pose"], 15.0, None)
        .expect("valid");
    assert!(rules.iter().all(|r| r.tau() == Some(0.99)));
    assert!(
        rules[0].describe().contains("not certified"),
        "{}",
        rules[0].describe()
    );
    assert!(matches!(
        rules[0].threshold,
        Threshold::Given {
            certified_elsewhere: false
        }
    ));
}

#[test]
fn certified_thresholds_are_used_and_a_failed_rule_decides_nothing() {
    let m = meta(Some(certification(0.9)));
    let rules = m
        .rules(&["reflection", "pose", "4-fold"], 15.0, None)
        .expect("valid");
    assert_eq!(rules[0].tau(), Some(0.93));
    assert!(matches!(
        rules[0].threshold,
        Threshold::Certified {
            decisions: 450,
            errors: 1,
            ..
        }
    ));
    assert_eq!(rules[1].tau(), None, "pose could not be certified");
    assert!(
        rules[1].describe().contains("≥ 299 decisions"),
        "{}",
        rules[1].describe()
    );
    assert_eq!(rules[2].tau(), None, "a rule calibrate did not certify");
    assert!(
        rules[2].describe().contains("--rules 4-fold"),
        "{}",
        rules[2].describe()
    );
    // Another window than the certified one is not certified either.
    let other = m.rules(&["pose"], 30.0, None).expect("valid");
    assert_eq!(other[0].tau(), None);
    // --tau overrides, and says so.
    let given = m
        .rules(&["reflection", "pose"], 15.0, Some(0.7))
        .expect("valid");
    assert!(given.iter().all(|r| r.tau() == Some(0.7)));
    assert!(
        given[0]
            .describe()
            .contains("overrides the certified threshold")
    );
}

#[test]
fn thresholds_certified_under_other_temperatures_decide_nothing() {
    let rules = meta(Some(certification(1.5)))
        .rules(&["reflection"], 15.0, None)
        .expect("valid");
    assert_eq!(rules[0].tau(), None);
    assert!(
        rules[0].describe().contains("other temperatures"),
        "{}",
        rules[0].describe()
    );
}

#[test]
fn model_json_round_trips_and_old_files_still_read() {
    let m = meta(Some(certification(0.9)));
    let json = serde_json::to_string(&m).expect("encodes");
    let back: ModelMeta = serde_json::from_str(&json).expect("decodes");
    assert_eq!(back, m);
    // Before digests, calibration named its data by a folder path (a string).
    let mut v: serde_json::Value = serde_json::from_str(&json).expect("JSON");
    v.as_object_mut().expect("object").remove("certification");
    v["calibration"]["data"] = "/tmp/ds-o2v".into();
    let old: ModelMeta = serde_json::from_value(v).expect("an old model.json reads");
    assert_eq!(
        old.calibration.expect("kept").data,
        DataRef::Legacy("/tmp/ds-o2v".into())
    );
    assert_eq!(old.certification, None);
}

/// A rule's own revolution temperature reaches the rule a command decides with, and a damaged
/// one (NaN, out of the fitted range) makes the certification unusable rather than silently
/// sharpening every decision.
#[test]
fn a_rules_own_temperature_is_used_and_checked() {
    let mut c = certification(0.9);
    c.rules[0].revolution_power = Some(2.0);
    assert_eq!(c.invalid(), None);
    let rules = meta(Some(c.clone()))
        .rules(&["reflection", "pose"], 15.0, None)
        .expect("valid");
    assert_eq!(rules[0].revolution_power, Some(2.0));
    assert_eq!(rules[1].revolution_power, None);
    for bad in [f32::NAN, 0.0, 100.0] {
        c.rules[0].revolution_power = Some(bad);
        let why = c.invalid().expect("refused");
        assert!(why.contains("revolution power"), "{why}");
    }
}

/// A part whose ends look alike: the rules that claim an end are not certified, and say why
/// (no rule can know it), rather than asking for a calibration that could not certify them.
#[test]
fn an_ends_alike_part_says_why_no_end_is_decided() {
    let mut c = certification(0.9);
    c.rules = vec![CertifiedRule {
        rule: "ends-alike".into(),
        window_deg: Some(15.0),
        certificate: certificate(Some(0.95)),
        bootstrap: None,
        coverage_at_target: 0.3,
        revolution_power: Some(1.0),
    }];
    let mut m = meta(Some(c));
    m.object.residuals.twin = Some(opde_geom::mesh::FlipTwin {
        revolution_deg: 180.0,
        rms_mm: 0.0,
        max_mm: 0.0,
    });
    let rules = m
        .rules(&["reflection", "pose", "ends-alike"], 15.0, None)
        .expect("valid");
    for r in &rules[..2] {
        let Threshold::NotCertified { why } = &r.threshold else {
            panic!("{:?} decided", r.policy);
        };
        assert!(why.contains("ends look alike"), "{why}");
    }
    assert!(matches!(rules[2].threshold, Threshold::Certified { .. }));
}
