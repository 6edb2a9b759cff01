//! Onboarding's frames: the spec `opde onboard` makes of a mesh is the one `opde synth --object
//! MESH` makes (the axis the refinement and the evidence need is the dataset's axis), and the
//! geometry-alone model refines about it.

use std::path::Path;

use opde_api::object::{ObjectSettings, load_part, make_spec};
use opde_synth::object::SynthObject;

fn test_part(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../docs/test-parts")
        .join(format!("{name}.stl"))
        .display()
        .to_string()
}

#[test]
fn onboard_and_synth_give_bit_identical_frames_for_a_mesh() {
    for part in ["pin-key", "cap-4", "spacer"] {
        let mesh = test_part(part);
        let s = ObjectSettings::new(&mesh);
        let onboarded = make_spec(&s, &load_part(&s).expect("a mesh")).expect("a spec");
        let synth = SynthObject::load(&mesh, 1).expect("a mesh").spec;
        assert_eq!(
            onboarded.obj_from_sym, synth.obj_from_sym,
            "{part}: the frames differ"
        );
        assert_eq!(onboarded.radius_mm, synth.radius_mm, "{part}");
        assert_eq!(onboarded.mesh.sha256, synth.mesh.sha256, "{part}");
    }
}

/// `--target`'s grammar: one precision for every rule, per-rule ones by the rule names of
/// `--rules`, or both; anything else refused with what to type.
#[test]
fn per_rule_targets_parse_and_are_checked_against_the_rules() {
    use opde_api::CalibrateSettings;
    use opde_api::calibrate::Targets;
    let t: Targets = "0.99".parse().expect("plain");
    assert_eq!((t.all, t.rules.len()), (0.99, 0));
    let t: Targets = "pose=0.995, reflection=0.99".parse().expect("per rule");
    assert_eq!(t.all, 0.99, "the rest at 0.99");
    assert_eq!(
        t.rules,
        vec![
            ("pose".to_string(), 0.995),
            ("reflection".to_string(), 0.99)
        ]
    );
    let t: Targets = "0.98,task:10=0.995".parse().expect("both");
    assert_eq!((t.all, t.rules[0].0.as_str()), (0.98, "task:10"));
    for (bad, says) in [
        ("pose=high", "not a number"),
        ("0.9,0.95", "two targets for every rule"),
        ("pose=0.9,pose=0.95", "twice"),
        ("", "no target"),
    ] {
        let e = bad.parse::<Targets>().expect_err(bad);
        assert!(e.to_string().contains(says), "{bad}: {e}");
    }
    let mut s = CalibrateSettings::new(Path::new("data"));
    s.rule_targets = vec![("pose".into(), 0.995)];
    s.validate().expect("pose is certified");
    assert_eq!(
        (s.target_for("pose"), s.target_for("reflection")),
        (0.995, 0.99)
    );
    s.rule_targets = vec![("4-fold".into(), 0.995)];
    let e = s.validate().expect_err("not among --rules");
    assert!(e.to_string().contains("not among the rules"), "{e}");
    s.rule_targets = vec![("pose".into(), 1.0)];
    assert!(s.validate().is_err(), "a target of 1");
}

/// Without `--rules`, onboarding certifies the rules the part's symmetry supports: the spacer's
/// ends look alike, so its revolution up to the twin (`ends-alike`) and nothing that claims an
/// end; the pin's ends differ, so the reflection and the pose; cap-4 is 4-fold, so the
/// reflection and the pose up to the fold. Given rules are kept as given.
#[test]
fn onboard_chooses_the_parts_own_rules_unless_told() {
    use opde_api::{Onboard, OnboardSettings};
    let root = std::env::temp_dir().join(format!("opde-onboard-rules-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    for (part, want) in [
        ("spacer", vec!["ends-alike"]),
        ("pin-key", vec!["reflection", "pose"]),
        ("cap-4", vec!["reflection", "4-fold"]),
    ] {
        let o = Onboard::open(&root.join(part), OnboardSettings::new(&test_part(part)))
            .expect("a new folder");
        assert!(o.rules().is_err(), "{part}: no spec yet, no rules");
        let s = o.object_settings();
        let spec = make_spec(&s, &load_part(&s).expect("a mesh")).expect("a spec");
        o.save_object(&spec).expect("written");
        assert_eq!(o.rules().expect("from the spec"), want, "{part}");
        assert_eq!(
            o.eval_settings().expect("settings").also,
            want.iter()
                .filter(|r| **r != "reflection" && **r != "pose")
                .map(|r| r.to_string())
                .collect::<Vec<_>>()
        );
    }
    let mut told = OnboardSettings::new(&test_part("spacer"));
    told.rules = vec!["reflection".into()];
    let o = Onboard::open(&root.join("told"), told).expect("a new folder");
    assert_eq!(o.rules().expect("as given"), ["reflection"]);
    let _ = std::fs::remove_dir_all(&root);
}
