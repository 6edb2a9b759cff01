//! The envelope's tilt gate (issue 27) on the view it was found on: object-1 in a bin with 5–15
//! distractor blocks, a decoy initial pose 18 mm beside a pin. The fit settled 9.5 mm from every
//! pin with its axis 143° from the nearest one's, and the shipped model decided its end
//! certain (mass 1.000): wrong, the one wrong decoy in 986. The view held the fitted axis's
//! direction only to ±0.68° (the data-alone standard deviation of its tilt), looser than 99.5 %
//! of the fitting split's cases (±0.56°).

use crate::{assert_case_says, envelope_of, one_scene, shipped, suite_case_rows};

use opde_api::shift::Shift;

#[test]
fn regression_a_decoy_fitted_across_clutter_was_decided_end_for_end() {
    // Scene 46 of the fresh split 37011 (session 29: 60 scenes, `--distractors 5..15`).
    let data = one_scene("tilt-gate", "object-1", (60, 37011, 46), |c| {
        c.distractors = (5, 15)
    });
    let mut model = shipped("object-1");
    let envelope = envelope_of(&model);
    assert!(envelope.tilt_sd_deg.is_some(), "shipped with the tilt gate");
    let (report, csv) = suite_case_rows(&model, &data, Shift::Beside);
    assert_eq!(report.rows[0].wrong, 0, "{}", report.markdown());
    assert_case_says(
        &csv,
        "decoy-beside,46,0,26,",
        "outside the certificate's envelope: the view pins the fitted axis's direction only to",
    );

    // Without the tilt gate the end-support gate (session 30) refuses it too: one end of the
    // body fitted across the clutter meets little of the view.
    let mut ungated = envelope;
    ungated.tilt_sd_deg = None;
    model
        .predictor_mut()
        .set_envelope_gate(Some(ungated.clone()));
    let (report, csv) = suite_case_rows(&model, &data, Shift::Beside);
    assert_eq!(report.rows[0].wrong, 0, "{}", report.markdown());
    assert_case_says(&csv, "decoy-beside,46,0,26,", "one end of the fitted part");

    // Without either, the same decoy is decided, and wrongly.
    ungated.end_support = None;
    model.predictor_mut().set_envelope_gate(Some(ungated));
    let (report, _) = suite_case_rows(&model, &data, Shift::Beside);
    assert_eq!(report.rows[0].wrong, 1, "{}", report.markdown());
    let _ = std::fs::remove_dir_all(&data);
}
