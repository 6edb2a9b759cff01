//! The shift suite's judge of a perturbed initial pose that landed on a neighbour (issue 27), on
//! the view it was found on: object-1 with the depth scale read 0.5 % far, three times the
//! paper's initial-pose noise. The pose drawn for instance 22 lay 5.6 mm from its own pin and
//! 2.7 mm from the pin lying against it; the fit went to that pin and decided its end rightly,
//! end for end from the case's own. The suite counted that as a wrong decision; a pose
//! estimator that gave this pose pointed at the neighbour as much as at its own pin, so a
//! decision right for either is right. And the other way round: a decision right for its own
//! pin stays right when a crossing pin's centre lies nearer.

use crate::scratch;
use std::path::{Path, PathBuf};

use opde_api::shift::{Shift, ShiftSettings, run_shifts};
use opde_api::{EvalSettings, Model};
use opde_synth::SynthConfig;
use opde_synth::noise::NoiseConfig;

/// Scene 19 of `opde synth --object builtin:object-1 --scenes 30 --test-fraction 1 --seed 36113
/// --noise scale+0.5` (a fresh split of session 28), alone.
fn far_scaled_bin() -> PathBuf {
    let data = scratch("astray");
    let mut cfg = SynthConfig::new("builtin:object-1");
    cfg.scenes = 30;
    cfg.test_fraction = 1.0;
    cfg.seed = 36113;
    cfg.test_noise = NoiseConfig::scale_off(0.005);
    opde_synth::generate_scene(&cfg, &data, 19).expect("scene 19 of the scale split");
    data
}

#[test]
fn regression_a_fit_on_the_neighbour_the_initial_pose_lay_nearer_was_counted_wrong() {
    let data = far_scaled_bin();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/object-1");
    let model = Model::load_cpu(&dir).expect("the shipped object-1 model loads");
    let mut eval = EvalSettings::new(&data);
    eval.seed = 5;
    let mut settings = ShiftSettings::new(eval, vec![Shift::Noise(3.0)]);
    let csv = data.join("cases.csv");
    settings.cases_csv = Some(csv.clone());
    let report = run_shifts(&model, &settings, &|_, _| {}).expect("the suite runs");
    let row = &report.rows[0];
    assert_eq!(row.rule, "reflection");
    assert_eq!(row.wrong, 0, "{}", report.markdown());
    assert!(row.astray >= 1, "{}", report.markdown());

    // Instance 22's row: astray, decided, right for the pin it was fitted to, 2.4 mm from that
    // pin's centre (the scale's offset along the view ray).
    let text = std::fs::read_to_string(&csv).expect("the cases CSV");
    let head: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).expect(name);
    let case = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .find(|c| c[col("instance")] == "22")
        .expect("instance 22 was run");
    assert_eq!(case[col("scored")], "1");
    assert_eq!(case[col("astray")], "1");
    assert_eq!(case[col("reflection_decided")], "1");
    assert_eq!(case[col("reflection_right")], "1");
    let gap: f32 = case[col("nearest_centre_mm")].parse().unwrap();
    assert!((2.0..3.0).contains(&gap), "{gap}");
    let init_error: f32 = case[col("init_centre_error_mm")].parse().unwrap();
    assert!(init_error > 5.0, "{init_error}");
    let _ = std::fs::remove_dir_all(&data);
}

/// Scene 36 of `opde synth --object builtin:object-1 --scenes 60 --test-fraction 1 --seed 37013
/// --noise scale+0.5` (a fresh split of session 29), alone.
fn crossing_pins_bin() -> PathBuf {
    let data = scratch("astray-crossing");
    let mut cfg = SynthConfig::new("builtin:object-1");
    cfg.scenes = 60;
    cfg.test_fraction = 1.0;
    cfg.seed = 37013;
    cfg.test_noise = NoiseConfig::scale_off(0.005);
    opde_synth::generate_scene(&cfg, &data, 36).expect("scene 36 of the scale split");
    data
}

/// Instance 17's initial pose (the certificate's noise, 2.5 mm off) lay nearer the centre of a
/// pin crossing it at 31° than its own; the fit stayed on its own pin and decided its end
/// rightly. Judged only as a decoy's, by the part nearest to the decided pose (the crossing
/// pin, whose centre lay 2.1 mm from it), it counted as wrong.
#[test]
fn regression_a_decision_right_for_its_own_part_was_counted_wrong_beside_a_crossing_pin() {
    let data = crossing_pins_bin();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/object-1");
    let model = Model::load_cpu(&dir).expect("the shipped object-1 model loads");
    let mut eval = EvalSettings::new(&data);
    eval.seed = 5;
    let mut settings = ShiftSettings::new(eval, vec![Shift::Noise(1.0)]);
    let csv = data.join("cases.csv");
    settings.cases_csv = Some(csv.clone());
    let report = run_shifts(&model, &settings, &|_, _| {}).expect("the suite runs");
    assert_eq!(report.rows[0].wrong, 0, "{}", report.markdown());
    let text = std::fs::read_to_string(&csv).expect("the cases CSV");
    let head: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).expect(name);
    let case = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .find(|c| c[col("instance")] == "17")
        .expect("instance 17 was run");
    assert_eq!(case[col("astray")], "1");
    assert_eq!(case[col("reflection_decided")], "1");
    assert_eq!(case[col("reflection_right")], "1");
    let axis: f32 = case[col("nearest_axis_deg")].parse().unwrap();
    assert!(axis > 10.0, "the nearest pin crosses it: {axis}°");
    let _ = std::fs::remove_dir_all(&data);
}
