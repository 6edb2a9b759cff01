use std::path::PathBuf;

use opde_cell::{CellConfig, Contender, Estimator, Gripper, Insertability, Scorer, StrategyKind};
use opde_synth::bin::BinConfig;
use opde_synth::camera::CameraConfig;
use opde_synth::noise::NoiseConfig;

/// A tiny cell: a few parts in a small bin under the small camera, so an episode takes seconds.
pub fn tiny(parts: usize, insertability: Insertability) -> CellConfig {
    CellConfig {
        parts,
        insertions: parts,
        grasp_budget: 3 * parts,
        min_visib: 0.5,
        estimator: Estimator::coin_flip(),
        gripper: Gripper::default(),
        insertability,
        in_hand_check: None,
        recheck_below: 0.0,
        min_seen: 0.0,
        camera: CameraConfig::small(),
        noise: NoiseConfig::default(),
        bin: BinConfig {
            inner_mm: [120.0, 90.0, 40.0],
            wall_mm: 5.0,
        },
    }
}

/// An estimator that is always right (no swapped ends, the revolution exact, no noise).
pub fn perfect() -> Estimator {
    Estimator {
        wrong_reflection: 0.0,
        revolution_right: 1.0,
        revolution_sigma_deg: 0.0,
        noise: opde_geom::PoseNoise::NONE,
    }
}

pub fn shipped(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../models")
        .join(name)
}

/// `scorer` under the paper's strategy (a baseline when the scorer is), named by the scorer.
pub fn paper(scorer: Scorer<'_>) -> Contender<'_> {
    Contender {
        name: scorer.name().into(),
        strategy: StrategyKind::Paper,
        scorer,
    }
}

/// `scorer` under the distribution strategy.
pub fn distribution(scorer: Scorer<'_>) -> Contender<'_> {
    Contender {
        name: "distribution".into(),
        strategy: StrategyKind::Distribution,
        scorer,
    }
}

/// A shipped model, on the CPU.
pub fn shipped_predictor(name: &str) -> opde_model::Predictor {
    let cpu = opde_model::device_by_name("cpu").expect("cpu");
    opde_model::Predictor::load(&shipped(name), &cpu).expect("the shipped model")
}

/// A model's rule `label` at its certified threshold.
pub fn certified_rule(predictor: &opde_model::Predictor, label: &str) -> opde_eval::Rule {
    predictor
        .meta()
        .rules(&[label], 15.0, None)
        .expect("rules")
        .remove(0)
}

/// opde's beliefs with a model's certified `task` rule and reflection rule.
pub fn opde_scorer<'a>(predictor: &'a opde_model::Predictor, task: &str) -> Scorer<'a> {
    Scorer::Distribution {
        predictor,
        rule: certified_rule(predictor, task),
        reflection_rule: certified_rule(predictor, "reflection"),
    }
}
