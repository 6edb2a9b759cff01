//! A model on a 2° grid (180 revolutions a half), end to end: trained (its validation scored on
//! its grid), calibrated and certified, evaluated, and predicting in one batch call the same as
//! pose by pose. Before the fix, validation, calibration and the rules used the 1° grid.

use crate::scratch;
use std::sync::atomic::AtomicBool;

use opde_api::{
    CalibrateSettings, EvalSettings, Model, RuleChoice, Scene, TrainSettings, calibrate, evaluate,
    train,
};
use opde_synth::SynthConfig;

#[test]
fn regression_a_2_degree_grid_model_trains_calibrates_evaluates_and_predicts() {
    let root = scratch("grid2");
    let data = root.join("data");
    let mut cfg = SynthConfig::new("builtin:object-2");
    cfg.scenes = 3;
    cfg.instances = (6, 6);
    cfg.camera = opde_synth::camera::CameraConfig::small();
    cfg.seed = 2;
    cfg.test_fraction = 0.34;
    cfg.val_scenes = 1;
    cfg.cal_scenes = 1;
    opde_synth::generate(&cfg, &data, &|_| {}).expect("a tiny dataset");

    let mut t = TrainSettings::new(&data, &root.join("run"));
    t.steps = Some(2);
    t.validate_every = 2;
    t.candidates = 32;
    t.val_cases = 3;
    t.variants = 1;
    t.grid_step_deg = Some(2.0);
    let device = opde_model::device_by_name("cpu").expect("cpu");
    let summary = train(&t, &device, &AtomicBool::new(false), &mut |_| {}).expect("trains");
    assert_eq!(summary.step, 2);

    let dir = root.join("run/best");
    let model = Model::load(&dir, &device).expect("loads");
    assert_eq!(model.grid().revolutions(), 180);
    let mut c = CalibrateSettings::new(&data);
    c.limit = Some(20);
    c.bootstrap = 10;
    let run = calibrate(model, &c, &|_, _, _| {}).expect("calibrates on the model's grid");
    assert!(run.written && run.certification.is_some());

    let model = Model::load(&dir, &device).expect("loads calibrated");
    let mut e = EvalSettings::new(&data);
    e.limit = Some(10);
    let report = evaluate(&model, &e, &|_, _| {}).expect("evaluates on the model's grid");
    assert_eq!(report.cases, report.eval.tallies[0].instances);

    // The batch call gives what pose-by-pose calls give, in the poses' order.
    let views =
        opde_model::bop_views::split_views(&opde_data::bop::BopDataset::new(&data), "test", 1, 0.5)
            .expect("views");
    let image = &views[0];
    let scene = Scene::from_cloud(
        image
            .cloud_of(&image.read_depth().expect("depth"))
            .expect("cloud"),
    )
    .expect("a scene");
    let poses: Vec<_> = image.views.iter().map(|v| v.cam_from_obj).collect();
    let rule = model
        .rule(&RuleChoice {
            window_deg: 16.0,
            ..RuleChoice::default()
        })
        .expect("a 16° window is 8 bins of 2°");
    let batch = model.predict(&scene, &poses, &rule, 3).expect("predicts");
    assert_eq!(batch.len(), poses.len());
    for (p, b) in poses.iter().zip(&batch) {
        let one = model.predict_one(&scene, p, &rule, 3).expect("predicts");
        match (&one.scored, &b.scored) {
            (Ok(x), Ok(y)) => {
                assert_eq!(x.distribution().probs(), y.distribution().probs());
                assert_eq!(x.distribution().probs().len(), 360);
                assert_eq!(x.outcome, y.outcome);
            }
            (Err(x), Err(y)) => assert_eq!(x, y),
            _ => panic!("the batch and the single call disagree"),
        }
    }
    let _ = std::fs::remove_dir_all(&root);
}
