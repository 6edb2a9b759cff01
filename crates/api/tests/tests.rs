//! opde-api's tests: one module per concern.

mod astray;
mod demo;
mod end_support_gate;
mod ends_gate;
mod grid;
mod onboard;
mod revolution_gate;
mod scene;
mod shift;
mod shift_suite;
mod tilt_gate;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use opde_api::shift::{Shift, ShiftReport, ShiftSettings, run_shifts};
use opde_api::{EvalSettings, Model};
use opde_synth::SynthConfig;

/// A fresh scratch folder for test `name` (removed first if a run left it).
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("opde-api-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Scene `scene` alone of `opde synth --object builtin:PART --scenes SCENES --test-fraction 1
/// --seed SEED` with `tweak` (its noise, clutter) applied, in scratch folder `name`.
pub fn one_scene(
    name: &str,
    part: &str,
    (scenes, seed, scene): (u32, u64, u32),
    tweak: impl FnOnce(&mut SynthConfig),
) -> PathBuf {
    let data = scratch(name);
    let mut cfg = SynthConfig::new(&format!("builtin:{part}"));
    cfg.scenes = scenes;
    cfg.test_fraction = 1.0;
    cfg.seed = seed;
    tweak(&mut cfg);
    opde_synth::generate_scene(&cfg, &data, scene).expect("the scene");
    data
}

/// The shipped model of a built-in part.
pub fn shipped(part: &str) -> Model {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../models/{part}"));
    Model::load_cpu(&dir).expect("the shipped model loads")
}

/// A loaded model's certificate envelope (the shipped models all have one).
pub fn envelope_of(model: &Model) -> opde_model::Envelope {
    model
        .meta()
        .certification
        .as_ref()
        .and_then(|c| c.envelope.clone())
        .expect("the model's envelope")
}

/// One condition of the shift suite on `data` as `opde eval --shift NAME --seed 5 --cases-csv`
/// runs it: the report and the cases CSV's text.
pub fn suite_case_rows(model: &Model, data: &Path, shift: Shift) -> (ShiftReport, String) {
    let mut eval = EvalSettings::new(data);
    eval.seed = 5;
    let mut settings = ShiftSettings::new(eval, vec![shift]);
    let csv = data.join("cases.csv");
    settings.cases_csv = Some(csv.clone());
    let report = run_shifts(model, &settings, &|_, _| {}).expect("the suite runs");
    let text = std::fs::read_to_string(&csv).expect("the cases CSV");
    (report, text)
}

/// Asserts that the cases CSV's row starting `prefix` (`condition,scene,image,instance,`) holds
/// `words` (a refusal's reason).
pub fn assert_case_says(csv: &str, prefix: &str, words: &str) {
    let case = csv
        .lines()
        .find(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("{prefix} was run"));
    assert!(case.contains(words), "{case}");
}

/// The scored row of `instance` in a cases CSV, by column name.
pub fn scored_row<'a>(csv: &'a str, instance: &str) -> HashMap<&'a str, &'a str> {
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().expect("a header").split(',').collect();
    lines
        .map(|l| {
            head.iter()
                .copied()
                .zip(l.split(','))
                .collect::<HashMap<_, _>>()
        })
        .find(|r| r.get("instance") == Some(&instance) && r.get("scored") == Some(&"1"))
        .unwrap_or_else(|| panic!("instance {instance} was scored"))
}
