//! One cell step's perception and decision on the default object-1 cell (30 parts, Zivid
//! 1944 × 1200, sensor noise): render + noise + detections + initial poses (`observe`), opde's
//! distribution and decision for every detection (`believe`, the shipped model), and the
//! strategy's choice; single-threaded. The physics of acting is measured by the synth bench.

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use opde_cell::{
    Cell, CellConfig, Estimator, Gripper, Insertability, Scorer, Strategy, StrategyKind,
};
use opde_model::{Predictor, device_by_name};
use opde_synth::bin::BinConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::noise::NoiseConfig;
use opde_synth::object::SynthObject;

fn step(c: &mut Criterion) {
    let object = SynthObject::load("builtin:object-1", 1).expect("built in");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/object-1");
    let predictor = Predictor::load(&model, &device_by_name("cpu").expect("cpu")).expect("model");
    let rule = predictor
        .meta()
        .rules(&["reflection"], 15.0, None)
        .expect("rules")
        .remove(0);
    let scorer = Scorer::Distribution {
        predictor: &predictor,
        reflection_rule: rule.clone(),
        rule,
    };
    let config = CellConfig {
        parts: 30,
        insertions: 10,
        grasp_budget: 40,
        min_visib: 0.5,
        estimator: Estimator::coin_flip(),
        gripper: Gripper::default(),
        insertability: Insertability::Lying { max_deg: 30.0 },
        in_hand_check: None,
        recheck_below: 0.0,
        min_seen: 0.0,
        camera: CameraConfig::zivid(),
        noise: NoiseConfig::default(),
        bin: BinConfig::default(),
    };
    let mut cell = Cell::new(&object, config, *predictor.grid(), 1).expect("drops");
    let frame = object.spec.frame();
    let mut g = c.benchmark_group("cell_step_object_1_30_parts");
    g.sample_size(10);
    g.bench_function("observe", |b| b.iter(|| cell.observe().expect("observes")));
    let obs = cell.observe().expect("observes");
    g.bench_function("believe_all_detections", |b| {
        b.iter(|| {
            obs.detections
                .iter()
                .map(|d| scorer.believe(&obs.cloud, &d.cam_from_obj_init, &frame, 7))
                .collect::<Result<Vec<_>, _>>()
                .expect("believes")
        })
    });
    let beliefs: Vec<_> = obs
        .detections
        .iter()
        .map(|d| scorer.believe(&obs.cloud, &d.cam_from_obj_init, &frame, 7))
        .collect::<Result<_, _>>()
        .expect("believes");
    // Without and with the least seen share (the CLI's default 0.9): its silhouettes' cost.
    for (name, share) in [("choose", 0.0), ("choose_min_seen_0.9", 0.9)] {
        g.bench_function(name, |b| {
            b.iter(|| {
                Strategy::new(
                    StrategyKind::Distribution,
                    config.insertability,
                    config.gripper,
                    3,
                )
                .with_min_seen(share)
                .choose(&obs, &beliefs, &cell.geometry(), config.bin.inner_mm)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, step);
criterion_main!(benches);
