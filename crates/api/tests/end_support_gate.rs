//! The envelope's end-support gate (issue 27) on the view it was found on: object-1 in a bin with
//! 5–15 distractor blocks, a decoy initial pose beside a pin. The fit slid 13.5 mm along the
//! pin's axis and lay end for end on it (axis 179.6° from the pin's, tilt pinned to ±0.27°, so
//! the tilt gate let it through), and the shipped model decided its end certain (mass 1.000):
//! wrong, the one wrong decoy in 999. Only 5 % of the rays through the better half's
//! worse-supported end met the body's depth there; the fitting split's 99.8 % meet at least 16 %.

use crate::{assert_case_says, envelope_of, one_scene, shipped, suite_case_rows};

use opde_api::shift::Shift;

#[test]
fn regression_a_decoy_slid_along_a_pin_in_clutter_was_decided_end_for_end() {
    // Scene 40 of the split 37111 (session 29: 60 scenes, `--distractors 5..15`).
    let data = one_scene("end-support-gate", "object-1", (60, 37111, 40), |c| {
        c.distractors = (5, 15)
    });
    let mut model = shipped("object-1");
    let envelope = envelope_of(&model);
    assert!(
        envelope.end_support.is_some(),
        "shipped with the end-support gate"
    );
    let (report, csv) = suite_case_rows(&model, &data, Shift::Beside);
    assert_eq!(report.rows[0].wrong, 0, "{}", report.markdown());
    assert_case_says(
        &csv,
        "decoy-beside,40,0,19,",
        "of the rays through one end of the fitted part meet it",
    );
    // The reason as predict's JSON gives it (not "refinement failed: outside …").
    assert_case_says(
        &csv,
        "decoy-beside,40,0,19,",
        ",0,\"outside the certificate's envelope: only ",
    );

    // Without the end-support gate the same decoy is decided, and wrongly.
    let mut ungated = envelope;
    ungated.end_support = None;
    model.predictor_mut().set_envelope_gate(Some(ungated));
    let (report, _) = suite_case_rows(&model, &data, Shift::Beside);
    assert_eq!(report.rows[0].wrong, 1, "{}", report.markdown());
    let _ = std::fs::remove_dir_all(&data);
}
