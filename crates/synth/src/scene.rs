//! One synthetic scene: drop, render, measure visibility, add noise.

use std::time::{Duration, Instant};

use opde_geom::{Pose, TriMesh};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::SynthError;
use crate::bin::BinConfig;
use crate::camera::CameraConfig;
use crate::noise::{NoiseConfig, apply_noise, quantise};
use crate::object::SynthObject;
use crate::physics::{PhysicsPart, Settled, drop_until_settled};
use crate::render::{Coverage, Frame, NO_PART, Rasteriser, coverage};

/// Id in the instance image of distractor parts (rendered, not annotated).
pub const DISTRACTOR_ID: u16 = u16::MAX;

/// What a scene is made of.
pub struct SceneRecipe<'a> {
    pub object: &'a SynthObject,
    pub distractor: Option<(&'a TriMesh, &'a PhysicsPart)>,
    /// Inclusive ranges of how many copies to drop.
    pub instances: (usize, usize),
    pub distractors: (usize, usize),
    pub bin: &'a BinConfig,
    pub camera: &'a CameraConfig,
    pub noise: &'a NoiseConfig,
    /// mm per depth unit in the written PNG.
    pub depth_scale: f32,
}

/// One annotated instance.
#[derive(Debug, Clone, PartialEq)]
pub struct Instance {
    pub cam_from_obj: Pose,
    /// Pixels the part covers alone.
    pub full: Coverage,
    /// Pixels where it is the nearest surface.
    pub visible: usize,
    /// Pixels of `full` with depth in the final (noisy) image.
    pub valid: usize,
    pub bbox_visib: [i32; 4],
}

impl Instance {
    pub fn visib_fract(&self) -> f32 {
        let all = self.full.count();
        if all == 0 {
            0.0
        } else {
            self.visible as f32 / all as f32
        }
    }
}

/// Time spent in each stage of one scene.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    pub physics: Duration,
    pub render: Duration,
    pub noise: Duration,
    pub write: Duration,
}

impl std::ops::AddAssign for StageTimes {
    fn add_assign(&mut self, o: Self) {
        self.physics += o.physics;
        self.render += o.render;
        self.noise += o.noise;
        self.write += o.write;
    }
}

pub struct Scene {
    pub cam_from_world: Pose,
    /// The noise-free render (depth in mm, ids: 0 none, i + 1 instance i, distractors MAX).
    pub clean: Frame,
    /// The written depth image (noisy unless the noise is off).
    pub depth: Vec<u16>,
    pub instances: Vec<Instance>,
    /// The depth-scale factor the noise applied (1 without): truth about the sensor, written to
    /// `scene_noise.json` for evaluations, never read by the pipeline.
    pub depth_factor: f32,
    pub times: StageTimes,
    pub physics_steps: usize,
    /// Drops it took to get a pile at rest.
    pub drops: u32,
}

/// The noise-free frame of the bin (floor, walls, table; id [`NO_PART`]) and the given parts,
/// each `(mesh, cam_from_obj, id)`, seen by `camera` from `cam_from_world`.
pub fn render_bin<'m>(
    bin: &BinConfig,
    camera: &CameraConfig,
    cam_from_world: &Pose,
    parts: impl IntoIterator<Item = (&'m TriMesh, Pose, u16)>,
) -> Frame {
    let mut raster = Rasteriser::new(camera.width, camera.height, camera.intrinsics);
    for m in bin.render_meshes() {
        raster.draw(&m, cam_from_world, NO_PART);
    }
    for (mesh, cam_from_obj, id) in parts {
        raster.draw(mesh, &cam_from_obj, id);
    }
    raster.finish()
}

pub fn make_scene(
    r: &SceneRecipe,
    scene_id: u32,
    rng: &mut ChaCha8Rng,
) -> Result<Scene, SynthError> {
    let mut times = StageTimes::default();
    let t = Instant::now();
    let n = rng.random_range(r.instances.0..=r.instances.1);
    let nd = if r.distractor.is_some() {
        rng.random_range(r.distractors.0..=r.distractors.1)
    } else {
        0
    };
    let mut parts: Vec<&PhysicsPart> = vec![&r.object.physics];
    if let Some((_, p)) = r.distractor {
        parts.push(p);
    }
    let (pile, rest, attempt) =
        drop_until_settled(&parts, &[n, nd][..parts.len()], r.bin, scene_id, rng)?;
    let settled = Settled::in_bin(&pile, rest);
    times.physics = t.elapsed();

    let t = Instant::now();
    let cam_from_world = r.camera.sample_pose(rng);
    let (w, h, k) = (r.camera.width, r.camera.height, r.camera.intrinsics);
    let mut annotated = Vec::new();
    let mut drawn = Vec::new();
    for (pose, &kind) in settled.poses.iter().zip(&settled.kinds) {
        let cam_from_obj = cam_from_world * pose;
        if kind == 0 {
            annotated.push(cam_from_obj);
            drawn.push((&r.object.mesh, cam_from_obj, annotated.len() as u16));
        } else if let Some((mesh, _)) = r.distractor {
            drawn.push((mesh, cam_from_obj, DISTRACTOR_ID));
        }
    }
    let clean = render_bin(r.bin, r.camera, &cam_from_world, drawn);
    let fulls: Vec<Coverage> = annotated
        .iter()
        .map(|p| coverage(&r.object.mesh, p, &k, w, h))
        .collect();
    times.render = t.elapsed();

    let t = Instant::now();
    let mut noisy = clean.depth_mm.clone();
    let depth_factor = if r.noise.is_none() {
        1.0
    } else {
        apply_noise(&mut noisy, w, h, r.noise, rng)
    };
    let depth = quantise(&noisy, r.depth_scale);
    times.noise = t.elapsed();

    let instances = annotated
        .into_iter()
        .zip(fulls)
        .enumerate()
        .map(|(i, (cam_from_obj, full))| {
            let id = (i + 1) as u16;
            let (mut visible, mut x0, mut y0, mut x1, mut y1) =
                (0, i32::MAX, i32::MAX, i32::MIN, i32::MIN);
            let [bx, by, bw, bh] = full.bbox;
            let mut valid = 0;
            for y in by..by + bh {
                for x in bx..bx + bw {
                    let p = (y as u32 * w + x as u32) as usize;
                    if clean.ids[p] == id {
                        visible += 1;
                        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
                    }
                    if full.contains(x, y) && depth[p] > 0 {
                        valid += 1;
                    }
                }
            }
            let bbox_visib = if visible > 0 {
                [x0, y0, x1 - x0 + 1, y1 - y0 + 1]
            } else {
                [-1, -1, 0, 0]
            };
            Instance {
                cam_from_obj,
                full,
                visible,
                valid,
                bbox_visib,
            }
        })
        .collect();
    Ok(Scene {
        cam_from_world,
        clean,
        depth,
        instances,
        depth_factor,
        times,
        physics_steps: settled.steps,
        drops: attempt,
    })
}
