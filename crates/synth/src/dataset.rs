//! A whole synthetic BOP dataset: models, train and test scenes, in parallel over scenes.
//!
//! Layout (DESIGN.md): `models/obj_NNNNNN.ply`, `models/models_info.json`,
//! `models/opde_objects.json` (opde's symmetry frames), `train/NNNNNN/`, `test/NNNNNN/`, plus
//! `camera.json` and `opde_synth.json` (the settings, for provenance). Scene `i` of `N` goes to
//! `test/` when `i ≥ N − round(N · test_fraction)`; the `val_scenes` extra scenes `N, N + 1, …`
//! go to `val/`, the `cal_scenes` after them to `cal/`. Noise discipline: train scenes are written with `train_noise` (none by default:
//! the trainer adds noise on the fly), test, val and cal scenes with `test_noise` (the fixed, seeded
//! default).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use opde_data::bop::{BopDataset, ContinuousSymmetry, ModelInfo, write_models_info};
use opde_data::ply::write_ply_mesh;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::SynthError;
use crate::bin::BinConfig;
use crate::camera::CameraConfig;
use crate::noise::NoiseConfig;
use crate::object::SynthObject;
use crate::parts::cuboid;
use crate::physics::PhysicsPart;
use crate::scene::{SceneRecipe, StageTimes, make_scene};
use crate::writer::write_scene;

/// Parts whose surface moves less than this under revolution get `symmetries_continuous`.
const SYMMETRIC_BELOW_MM: f32 = 0.5;
/// Depth PNGs store 0.1 mm per unit (up to 6.5 m), as the Zivid data.
pub const DEPTH_SCALE: f32 = 0.1;

/// The most parts one bin is dropped with (the paper's bins hold about 20; physics and rendering
/// grow with the count, and 100,000 would run for days).
pub const MAX_PARTS_PER_SCENE: usize = 500;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthConfig {
    /// `builtin:NAME` or a mesh path.
    pub object: String,
    pub obj_id: u32,
    pub scenes: u32,
    pub seed: u64,
    pub camera: CameraConfig,
    pub bin: BinConfig,
    /// Inclusive range of copies per scene.
    pub instances: (usize, usize),
    /// Inclusive range of distractor blocks per scene (rendered, not annotated).
    pub distractors: (usize, usize),
    pub train_noise: NoiseConfig,
    pub test_noise: NoiseConfig,
    pub test_fraction: f32,
    /// Extra scenes after the `scenes` ones, written to `val/` with the test noise: held out
    /// from training and from the test split, for choosing checkpoints and calibrating. The
    /// train and test scenes do not depend on it (each scene has its own random stream).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub val_scenes: u32,
    /// Extra scenes after the val ones, written to `cal/` with the test noise: held out from
    /// training, from checkpoint choice and temperature fitting (val) and from test, for
    /// certifying decision thresholds. The other splits do not depend on it.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub cal_scenes: u32,
}

/// Settings files of datasets without val (or cal) scenes stay as they were before the field existed.
fn is_zero(n: &u32) -> bool {
    *n == 0
}

impl SynthConfig {
    pub fn new(object: &str) -> Self {
        Self {
            object: object.to_string(),
            obj_id: 1,
            scenes: 10,
            seed: 7,
            camera: CameraConfig::zivid(),
            bin: BinConfig::default(),
            instances: (5, 30),
            distractors: (0, 0),
            train_noise: NoiseConfig::none(),
            test_noise: NoiseConfig::default(),
            test_fraction: 0.1,
            val_scenes: 0,
            cal_scenes: 0,
        }
    }

    pub fn validate(&self) -> Result<(), SynthError> {
        // No train or test scenes is fine when val or cal ones are made (a model that needs no
        // training is calibrated on them: `opde onboard --minutes 0`).
        if self.total_scenes() == 0 {
            return Err(SynthError::TooFew {
                what: "the number of scenes (train and test, val and cal together)",
                min: 1,
                got: 0,
            });
        }
        let (lo, hi) = self.instances;
        if hi == 0 {
            return Err(SynthError::TooFew {
                what: "the number of instances per scene",
                min: 1,
                got: 0,
            });
        }
        if lo > hi {
            return Err(SynthError::BadRange { lo, hi });
        }
        for (what, got) in [
            ("the number of instances per scene", hi),
            ("the number of distractors per scene", self.distractors.1),
        ] {
            if got > MAX_PARTS_PER_SCENE {
                return Err(SynthError::TooMany {
                    what,
                    max: MAX_PARTS_PER_SCENE,
                    got,
                });
            }
        }
        if lo == 0 {
            return Err(SynthError::TooFew {
                what: "the smallest number of instances per scene",
                min: 1,
                got: 0,
            });
        }
        if self.distractors.0 > self.distractors.1 {
            return Err(SynthError::BadRange {
                lo: self.distractors.0,
                hi: self.distractors.1,
            });
        }
        if !(0.0..=1.0).contains(&self.test_fraction) {
            return Err(SynthError::OutOfRange {
                what: "the test fraction",
                range: "0–1",
                got: self.test_fraction,
            });
        }
        self.bin.validate()
    }

    pub fn test_scenes(&self) -> u32 {
        (self.scenes as f32 * self.test_fraction).round() as u32
    }

    /// All scenes generated: train and test, then val, then cal.
    pub fn total_scenes(&self) -> u32 {
        self.scenes + self.val_scenes + self.cal_scenes
    }

    pub fn split_of(&self, scene: u32) -> &'static str {
        if scene >= self.scenes + self.val_scenes {
            "cal"
        } else if scene >= self.scenes {
            "val"
        } else if scene >= self.scenes - self.test_scenes() {
            "test"
        } else {
            "train"
        }
    }
}

/// What happened to one scene (for progress reports).
#[derive(Debug, Clone, PartialEq)]
pub struct SceneReport {
    pub scene: u32,
    pub split: &'static str,
    pub instances: usize,
    pub visible_half: usize,
    pub times: StageTimes,
    /// Drops it took to get the pile at rest.
    pub drops: u32,
}

/// The closing summary of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub scenes: u32,
    pub train_scenes: u32,
    pub test_scenes: u32,
    pub val_scenes: u32,
    pub cal_scenes: u32,
    pub instances: usize,
    /// Instances with visibility ≥ 0.5 (the ones training and evaluation use).
    pub visible_half: usize,
    pub wall: Duration,
    /// Summed over scenes (threads run in parallel, so these can exceed the wall time).
    pub times: StageTimes,
    pub warnings: Vec<String>,
    pub convex_pieces: usize,
    /// Scenes whose first pile did not settle and was dropped again.
    pub redropped: u32,
}

/// The distractor: a 20 × 12 × 8 mm block.
fn distractor_mesh() -> opde_geom::TriMesh {
    cuboid(
        opde_geom::nalgebra::Point3::new(-10.0, -6.0, -4.0),
        opde_geom::nalgebra::Point3::new(10.0, 6.0, 4.0),
    )
}

/// Checks that `out` can be written and holds no dataset yet; creates it.
fn prepare_output(out: &Path) -> Result<(), SynthError> {
    if ["models", "train", "test", "val", "cal"]
        .iter()
        .any(|d| out.join(d).exists())
    {
        return Err(SynthError::OutputNotEmpty(out.to_path_buf()));
    }
    std::fs::create_dir_all(out.join("models")).map_err(|source| SynthError::Unwritable {
        path: out.to_path_buf(),
        source,
    })?;
    let probe = out.join(".opde-write-test");
    std::fs::write(&probe, b"").map_err(|source| SynthError::Unwritable {
        path: out.to_path_buf(),
        source,
    })?;
    let _ = std::fs::remove_file(probe);
    Ok(())
}

fn write_models(out: &Path, cfg: &SynthConfig, object: &SynthObject) -> Result<(), SynthError> {
    let ds = BopDataset::new(out);
    write_ply_mesh(&ds.model_path(cfg.obj_id), &object.mesh)?;
    let mut info = ModelInfo::from_mesh(&object.mesh);
    if object.spec.residuals.revolution_max_mm < SYMMETRIC_BELOW_MM {
        let frame = object.spec.frame();
        info.symmetries_continuous.push(ContinuousSymmetry {
            axis: frame.axis_obj().into(),
            offset: frame.origin_obj().coords.into(),
        });
    }
    write_models_info(
        &ds.models_info_path(),
        &BTreeMap::from([(cfg.obj_id, info)]),
    )?;
    let specs = BTreeMap::from([(cfg.obj_id.to_string(), &object.spec)]);
    std::fs::write(ds.models_dir().join("opde_objects.json"), pretty(&specs)).map_err(
        |source| SynthError::Unwritable {
            path: ds.models_dir(),
            source,
        },
    )?;
    let camera = serde_json::json!({
        "cam_K": cfg.camera.intrinsics.cam_k(),
        "depth_scale": DEPTH_SCALE,
        "width": cfg.camera.width,
        "height": cfg.camera.height,
    });
    std::fs::write(out.join("camera.json"), pretty(&camera)).map_err(|source| {
        SynthError::Unwritable {
            path: out.to_path_buf(),
            source,
        }
    })?;
    std::fs::write(out.join("opde_synth.json"), pretty(cfg)).map_err(|source| {
        SynthError::Unwritable {
            path: out.to_path_buf(),
            source,
        }
    })?;
    Ok(())
}

/// Pretty JSON with a trailing newline.
fn pretty<T: Serialize>(value: &T) -> String {
    let mut s = serde_json::to_string_pretty(value).expect("plain data serialises");
    s.push('\n');
    s
}

/// Generates the dataset into `out`. `progress` is called once per finished scene, from the
/// worker threads.
pub fn generate(
    cfg: &SynthConfig,
    out: &Path,
    progress: &(dyn Fn(&SceneReport) + Sync),
) -> Result<Summary, SynthError> {
    let start = Instant::now();
    let (object, warnings) = prepare(cfg, out)?;
    let parts = Parts::of(cfg, &object);
    let results: Vec<Result<SceneReport, SynthError>> = (0..cfg.total_scenes())
        .into_par_iter()
        .map(|scene| {
            let report = parts.scene(cfg, out, scene)?;
            progress(&report);
            Ok(report)
        })
        .collect();
    let mut summary = Summary {
        scenes: cfg.total_scenes(),
        train_scenes: cfg.scenes - cfg.test_scenes(),
        test_scenes: cfg.test_scenes(),
        val_scenes: cfg.val_scenes,
        cal_scenes: cfg.cal_scenes,
        instances: 0,
        visible_half: 0,
        wall: Duration::ZERO,
        times: StageTimes::default(),
        warnings,
        convex_pieces: object.physics.pieces(),
        redropped: 0,
    };
    for r in results {
        let r = r?;
        summary.instances += r.instances;
        summary.visible_half += r.visible_half;
        summary.times += r.times;
        summary.redropped += u32::from(r.drops > 1);
    }
    summary.wall = start.elapsed();
    Ok(summary)
}

/// Generates scene `scene` of the dataset `cfg` describes into `out`, alone: the same bytes as
/// that scene of the whole dataset (each scene draws from its own stream of the seed), with the
/// dataset's models and camera files; to reproduce one scene, e.g. a failure, without the rest.
pub fn generate_scene(
    cfg: &SynthConfig,
    out: &Path,
    scene: u32,
) -> Result<SceneReport, SynthError> {
    cfg.validate()?;
    if scene >= cfg.total_scenes() {
        return Err(SynthError::TooMany {
            what: "the scene to generate",
            max: cfg.total_scenes() as usize - 1,
            got: scene as usize,
        });
    }
    let (object, _) = prepare(cfg, out)?;
    Parts::of(cfg, &object).scene(cfg, out, scene)
}

/// Checks the settings, loads the part, and writes the output's models and camera files; the
/// part and the warnings about it.
fn prepare(cfg: &SynthConfig, out: &Path) -> Result<(SynthObject, Vec<String>), SynthError> {
    cfg.validate()?;
    let object = SynthObject::load(&cfg.object, cfg.obj_id)?;
    cfg.bin.check_fits(object.diameter_mm())?;
    let mut warnings = Vec::new();
    if !object.watertight {
        warnings.push(format!(
            "{} is not watertight: rendering and physics still work, but visibility counts near open edges may be off",
            cfg.object
        ));
    }
    prepare_output(out)?;
    write_models(out, cfg, &object)?;
    Ok((object, warnings))
}

/// What every scene is made of: the part and, with clutter, the distractor block.
struct Parts<'a> {
    object: &'a SynthObject,
    distractor: Option<(opde_geom::TriMesh, PhysicsPart)>,
}

impl<'a> Parts<'a> {
    fn of(cfg: &SynthConfig, object: &'a SynthObject) -> Self {
        let distractor = (cfg.distractors.1 > 0).then(|| {
            let mesh = distractor_mesh();
            let physics = PhysicsPart::new(&mesh, opde_geom::nalgebra::Vector3::z());
            (mesh, physics)
        });
        Self { object, distractor }
    }

    /// Makes and writes scene `scene`.
    fn scene(&self, cfg: &SynthConfig, out: &Path, scene: u32) -> Result<SceneReport, SynthError> {
        let split = cfg.split_of(scene);
        let recipe = SceneRecipe {
            object: self.object,
            distractor: self.distractor.as_ref().map(|(m, p)| (m, p)),
            instances: cfg.instances,
            distractors: cfg.distractors,
            bin: &cfg.bin,
            camera: &cfg.camera,
            noise: if split != "train" {
                &cfg.test_noise
            } else {
                &cfg.train_noise
            },
            depth_scale: DEPTH_SCALE,
        };
        // One independent stream per scene: the output does not depend on thread order.
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        rng.set_stream(scene as u64);
        let mut s = make_scene(&recipe, scene, &mut rng)?;
        let t = Instant::now();
        write_scene(
            &scene_dir(out, cfg, scene),
            &s,
            &cfg.camera,
            DEPTH_SCALE,
            cfg.obj_id,
        )?;
        s.times.write = t.elapsed();
        Ok(SceneReport {
            scene,
            split,
            instances: s.instances.len(),
            visible_half: s
                .instances
                .iter()
                .filter(|i| i.visib_fract() >= 0.5)
                .count(),
            times: s.times,
            drops: s.drops,
        })
    }
}

/// The scene folder of scene `id` in a dataset made with `cfg`.
pub fn scene_dir(out: &Path, cfg: &SynthConfig, id: u32) -> PathBuf {
    BopDataset::new(out).scene_dir(cfg.split_of(id), id)
}
