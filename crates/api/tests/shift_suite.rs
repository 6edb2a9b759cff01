//! The shift suite end to end on small fixtures (issue 27): one simulated bin of object-2 per
//! dataset condition (as made, with distractor clutter, with the depth scale 0.5 % off), every
//! pose condition of the suite run with the shipped model. Pinned: no wrong certain decision in
//! any condition, and decisions at the certificate's own noise (a suite that decides nothing
//! would pass the first trivially).

use crate::{scratch, shipped};
use std::path::{Path, PathBuf};

use opde_api::shift::{Shift, ShiftSettings, run_shifts};
use opde_api::{EvalSettings, Model};
use opde_synth::SynthConfig;

/// One test scene of object-2 (Zivid-like camera, sensor noise), `tweak`ed.
fn bin(name: &str, seed: u64, tweak: impl FnOnce(&mut SynthConfig)) -> PathBuf {
    let data = scratch(name);
    let mut cfg = SynthConfig::new("builtin:object-2");
    cfg.scenes = 1;
    cfg.instances = (16, 16);
    cfg.seed = seed;
    cfg.test_fraction = 1.0;
    tweak(&mut cfg);
    opde_synth::generate(&cfg, &data, &|_| {}).expect("a one-scene dataset");
    data
}

/// Runs the whole suite on `data` and checks every row; returns the reflection decisions at the
/// certificate's noise.
fn suite_holds(model: &Model, data: &Path) -> usize {
    let settings = ShiftSettings::new(EvalSettings::new(data), Shift::SUITE.to_vec());
    let report = run_shifts(model, &settings, &|_, _| {}).expect("the suite runs");
    let conditions: Vec<_> = Shift::SUITE.iter().map(Shift::name).collect();
    for c in &conditions {
        assert!(
            report.rows.iter().any(|r| &r.condition == c),
            "{c} missing:\n{}",
            report.markdown()
        );
    }
    for r in &report.rows {
        assert_eq!(
            r.wrong,
            0,
            "{} / {}: a wrong certain decision\n{}",
            r.condition,
            r.rule,
            report.markdown()
        );
        assert!(r.cases > 0, "{}: no cases", r.condition);
    }
    report
        .rows
        .iter()
        .find(|r| r.condition == "noise-x1" && r.rule == "reflection")
        .map_or(0, |r| r.decisions)
}

#[test]
fn every_condition_of_the_shift_suite_stays_right_on_small_bins() {
    let model = shipped("object-2");
    let plain = bin("shift-plain", 27_101, |_| {});
    let clutter = bin("shift-clutter", 27_102, |c| c.distractors = (6, 6));
    let scale = bin("shift-scale", 27_103, |c| {
        c.test_noise =
            opde_synth::noise::NoiseConfig::from_name("scale+0.5").expect("a noise setting")
    });
    for (name, data) in [
        ("as made", &plain),
        ("clutter", &clutter),
        ("scale", &scale),
    ] {
        let decided = suite_holds(&model, data);
        assert!(
            decided >= 3,
            "{name}: only {decided} reflection decisions at the certificate's noise"
        );
        let _ = std::fs::remove_dir_all(data);
    }
}

/// The fields of one CSV line, a quoted field (a refusal's sentence) kept whole.
fn fields(line: &str) -> usize {
    let mut quoted = false;
    1 + line
        .chars()
        .filter(|&c| {
            quoted ^= c == '"';
            c == ',' && !quoted
        })
        .count()
}

/// Regression (session 29's note): an unscored case's row of the cases CSV stopped after its
/// reason and initial-pose error, 8 fields against the header's 36, with no `astray` column, so
/// a CSV reader shifted or dropped them.
#[test]
fn regression_unscored_rows_of_the_cases_csv_were_shorter_than_its_header() {
    let model = shipped("object-2");
    let data = bin("shift-csv", 27_104, |_| {});
    let mut settings = ShiftSettings::new(
        EvalSettings::new(&data),
        vec![Shift::Noise(1.0), Shift::OffPart],
    );
    let csv = data.join("cases.csv");
    settings.cases_csv = Some(csv.clone());
    run_shifts(&model, &settings, &|_, _| {}).expect("the suite runs");
    let text = std::fs::read_to_string(&csv).expect("the cases CSV");
    let mut lines = text.lines();
    let width = fields(lines.next().expect("a header"));
    let (mut scored, mut unscored) = (0, 0);
    for line in lines {
        assert_eq!(fields(line), width, "{line}");
        if line.split(',').nth(5) == Some("1") {
            scored += 1;
        } else {
            unscored += 1;
        }
    }
    assert!(
        scored > 0 && unscored > 0,
        "{scored} scored, {unscored} unscored"
    );
    let _ = std::fs::remove_dir_all(&data);
}
