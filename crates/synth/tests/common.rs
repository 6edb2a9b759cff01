use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use opde_synth::SynthConfig;
use opde_synth::camera::CameraConfig;

/// A fresh, empty scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "opde-synth-{}-{}-{name}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A tiny, fast dataset: 2 scenes of 5 parts, small camera, the last scene noisy (test split).
pub fn tiny(object: &str, seed: u64) -> SynthConfig {
    let mut cfg = SynthConfig::new(object);
    cfg.scenes = 2;
    cfg.seed = seed;
    cfg.instances = (5, 5);
    cfg.camera = CameraConfig::small();
    cfg.test_fraction = 0.5;
    cfg
}
