//! The envelope's tilt gate (issue 27) on the view it was found on: object-1 in a bin with 5–15
//! distractor blocks, a decoy initial pose 18 mm beside a pin. The fit settled 9.5 mm from every
//! pin with its axis 143° from the nearest one's, and the shipped model decided its end
//! certain (mass 1.000): wrong, the one wrong decoy in 986. The view held the fitted axis's
//! direction only to ±0.68° (the data-alone standard deviation of its tilt), looser than 99.5 %
//! of the fitting split's cases (±0.56°).

use crate::scratch;
use std::path::{Path, PathBuf};

use opde_api::shift::{Shift, ShiftSettings, run_shifts};
use opde_api::{EvalSettings, Model};
use opde_synth::SynthConfig;

/// Scene 46 of `opde synth --object builtin:object-1 --scenes 60 --test-fraction 1 --seed 37011
/// --distractors 5..15` (a fresh split of session 29), alone.
fn cluttered_bin() -> PathBuf {
    let data = scratch("tilt-gate");
    let mut cfg = SynthConfig::new("builtin:object-1");
    cfg.scenes = 60;
    cfg.test_fraction = 1.0;
    cfg.seed = 37011;
    cfg.distractors = (5, 15);
    opde_synth::generate_scene(&cfg, &data, 46).expect("scene 46 of the clutter split");
    data
}

#[test]
fn regression_a_decoy_fitted_across_clutter_was_decided_end_for_end() {
    let data = cluttered_bin();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/object-1");
    let model = Model::load_cpu(&dir).expect("the shipped object-1 model loads");
    let envelope = model
        .meta()
        .certification
        .as_ref()
        .and_then(|c| c.envelope.clone())
        .expect("the shipped model's envelope");
    assert!(envelope.tilt_sd_deg.is_some(), "shipped with the tilt gate");
    let mut eval = EvalSettings::new(&data);
    eval.seed = 5;
    let mut settings = ShiftSettings::new(eval, vec![Shift::Beside]);
    let csv = data.join("cases.csv");
    settings.cases_csv = Some(csv.clone());
    let report = run_shifts(&model, &settings, &|_, _| {}).expect("the suite runs");
    assert_eq!(report.rows[0].wrong, 0, "{}", report.markdown());
    let text = std::fs::read_to_string(&csv).expect("the cases CSV");
    let case = text
        .lines()
        .find(|l| l.starts_with("decoy-beside,46,0,26,"))
        .expect("instance 26 was run");
    assert!(
        case.contains(
            "outside the certificate's envelope: the view pins the fitted axis's direction only to"
        ),
        "{case}"
    );

    // Without the tilt gate the same decoy is decided, and wrongly.
    let mut model = model;
    let mut ungated = envelope;
    ungated.tilt_sd_deg = None;
    model.predictor_mut().set_envelope_gate(Some(ungated));
    let report = run_shifts(&model, &settings, &|_, _| {}).expect("the suite runs");
    assert_eq!(report.rows[0].wrong, 1, "{}", report.markdown());
    let _ = std::fs::remove_dir_all(&data);
}
