//! The demo with the shipped object-2 model: every part in view is an instance of its coverage,
//! and a part the model cannot judge says why.

use std::path::Path;

use opde_api::Model;
use opde_api::demo::{DemoSettings, NotJudged, run_demo};

/// A part in full view whose axis the refinement could not fit was printed as "not judged
/// (hidden)" and left out of the coverage, so a bin of hex nuts (no refined axis on 18 of 20
/// parts) read "coverage 100 % (2 of 2)". Every part in view is now an instance, and one without
/// a distribution names the reason (too few points, no refined axis, the envelope gate).
#[test]
fn regression_demo_called_a_part_in_view_it_could_not_judge_hidden() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/object-2");
    let model = Model::load_cpu(&dir).expect("the shipped object-2 model loads");
    // Every part counts as in view, so the ones hidden under others cannot be judged.
    let s = DemoSettings {
        instances: 30,
        min_visib: 0.0,
        seed: 7,
        ..DemoSettings::default()
    };
    let run = run_demo(&model, &s).expect("the demo runs");
    let unscored = run
        .parts
        .iter()
        .filter(|p| matches!(p.not_judged, Some(NotJudged::Unscored(_))))
        .count();
    assert!(
        unscored >= 1,
        "a bin of 30 holds some part that cannot be judged"
    );
    for p in &run.parts {
        assert_eq!(p.judged.is_some(), p.not_judged.is_none(), "part {}", p.id);
        assert_ne!(p.not_judged, Some(NotJudged::Hidden), "part {}", p.id);
        if p.judged.is_none() {
            assert!(
                p.not_judged_label().starts_with("no decision: "),
                "part {}",
                p.id
            );
        }
    }
    for tally in &run.eval.tallies {
        assert_eq!(tally.instances, run.parts.len());
    }
}
