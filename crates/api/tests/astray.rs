//! The shift suite's judge of a perturbed initial pose that landed on a neighbour (issue 27), on
//! the views it was found on: object-1 with the depth scale read 0.5 % far. Under three times the
//! paper's noise the pose drawn for instance 22 lay 5.6 mm from its own pin and 2.7 mm from the
//! pin lying against it; the fit went to that pin and decided its end rightly, end for end from
//! the case's own. The suite counted that as a wrong decision; a pose estimator that gave this
//! pose pointed at the neighbour as much as at its own pin, so a decision right for either is
//! right. And the other way round: a decision right for its own pin stays right when a crossing
//! pin's centre lies nearer.

use crate::{one_scene, scored_row, shipped, suite_case_rows};

use opde_api::shift::Shift;
use opde_synth::noise::NoiseConfig;

#[test]
fn regression_a_fit_on_the_neighbour_the_initial_pose_lay_nearer_was_counted_wrong() {
    // Scene 19 of the fresh split 36113 (session 28: 30 scenes, `--noise scale+0.5`).
    let data = one_scene("astray", "object-1", (30, 36113, 19), |c| {
        c.test_noise = NoiseConfig::scale_off(0.005)
    });
    let (report, csv) = suite_case_rows(&shipped("object-1"), &data, Shift::Noise(3.0));
    let row = &report.rows[0];
    assert_eq!(row.rule, "reflection");
    assert_eq!(row.wrong, 0, "{}", report.markdown());
    assert!(row.astray >= 1, "{}", report.markdown());
    // Instance 22: astray, decided, right for the pin it was fitted to, 2.4 mm from that pin's
    // centre (the scale's offset along the view ray).
    let case = scored_row(&csv, "22");
    assert_eq!(case["astray"], "1");
    assert_eq!(case["reflection_decided"], "1");
    assert_eq!(case["reflection_right"], "1");
    let gap: f32 = case["nearest_centre_mm"].parse().unwrap();
    assert!((2.0..3.0).contains(&gap), "{gap}");
    let init_error: f32 = case["init_centre_error_mm"].parse().unwrap();
    assert!(init_error > 5.0, "{init_error}");
    let _ = std::fs::remove_dir_all(&data);
}

/// Instance 17's initial pose (the certificate's noise, 2.5 mm off) lay nearer the centre of a
/// pin crossing it at 31° than its own; the fit stayed on its own pin and decided its end
/// rightly. Judged only as a decoy's, by the part nearest to the decided pose (the crossing
/// pin, whose centre lay 2.1 mm from it), it counted as wrong.
#[test]
fn regression_a_decision_right_for_its_own_part_was_counted_wrong_beside_a_crossing_pin() {
    // Scene 36 of the fresh split 37013 (session 29: 60 scenes, `--noise scale+0.5`).
    let data = one_scene("astray-crossing", "object-1", (60, 37013, 36), |c| {
        c.test_noise = NoiseConfig::scale_off(0.005)
    });
    let (report, csv) = suite_case_rows(&shipped("object-1"), &data, Shift::Noise(1.0));
    assert_eq!(report.rows[0].wrong, 0, "{}", report.markdown());
    let case = scored_row(&csv, "17");
    assert_eq!(case["astray"], "1");
    assert_eq!(case["reflection_decided"], "1");
    assert_eq!(case["reflection_right"], "1");
    let axis: f32 = case["nearest_axis_deg"].parse().unwrap();
    assert!(axis > 10.0, "the nearest pin crosses it: {axis}°");
    let _ = std::fs::remove_dir_all(&data);
}
