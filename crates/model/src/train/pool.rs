//! A pool of pre-cropped training views, so that data costs nothing per step: every annotated
//! instance of the train split (visibility ≥ `min_visib`), cut out of `variants` noisy copies of
//! its depth image (the synth crate's sensor noise, seeded), around the true centre with room for
//! the initial-pose noise, and thinned to at most `max_points` points.
//!
//! For a model that refines the axis, each view also keeps `axis_draws` initial poses with both
//! halves' refined axes, each refined from the full-resolution image cropped around *its own*
//! initial pose (never around the truth, which the refinement must not see). A training sample
//! draws one of them and a random flip and revolution, whose refined halves follow exactly
//! ([`PooledAxes::turned`]).

use opde_data::ObjectSpec;
use opde_data::bop::BopDataset;
use opde_geom::nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use opde_geom::refine::AxisHalves;
use opde_geom::{
    CropSource, Pose, PoseNoise, SceneCloud, crop_sphere_within, perturbed_pose, resample_indices,
};
use opde_synth::noise::{NoiseConfig, apply_noise_u16};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::bop_views::{ImageViews, case_seed, split_views};
use crate::{AxisRefiner, ModelConfig, ModelError};

/// Extra crop radius (mm) beyond the model's crop: the initial centre moves with the pose noise.
const CENTRE_MARGIN_MM: f32 = 5.0;

/// One instance seen in one noisy copy of its image.
#[derive(Debug, Clone)]
pub struct PooledView {
    /// Camera frame, mm, with the depth image's normals.
    pub points: Vec<Point3<f32>>,
    pub normals: Vec<Vector3<f32>>,
    pub cam_from_obj_gt: Pose,
    /// Initial poses with their refined halves (a model that refines the axis; else empty).
    pub axes: Vec<PooledAxes>,
}

/// An initial pose drawn with the training noise (no flip, no revolution) and both halves'
/// axes refined around it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PooledAxes {
    pub cam_from_obj_init: Pose,
    pub halves: AxisHalves,
}

impl PooledAxes {
    /// The initial pose turned end for end (`flip`) and by `revolution_deg` about its axis, and
    /// its refined halves, without refitting: the fit never moves the twist and is the same
    /// whatever the twist, so with `S` the initial symmetry frame and `R_r` the refined halves,
    /// half 0 of `S·Ry(f·180°)·Rz(ψ)` is `R_f·Rz(ψ)` and half 1 is `R_(1−f)·Rz(−ψ)`.
    pub fn turned(
        &self,
        obj_from_sym: &Pose,
        flip: bool,
        revolution_deg: f32,
    ) -> (Pose, AxisHalves) {
        let rz = |deg: f32| {
            Isometry3::from_parts(
                Default::default(),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians()),
            )
        };
        let ry = Isometry3::from_parts(
            Default::default(),
            UnitQuaternion::from_axis_angle(
                &Vector3::y_axis(),
                f32::from(u8::from(flip)) * std::f32::consts::PI,
            ),
        );
        let init = self.cam_from_obj_init
            * obj_from_sym
            * ry
            * rz(revolution_deg)
            * obj_from_sym.inverse();
        let (f, g) = if flip { (1, 0) } else { (0, 1) };
        let halves = AxisHalves {
            cam_from_sym: [
                self.halves.cam_from_sym[f] * rz(revolution_deg),
                self.halves.cam_from_sym[g] * rz(-revolution_deg),
            ],
        };
        (init, halves)
    }
}

/// How the pool is made.
#[derive(Debug, Clone, Copy)]
pub struct PoolConfig {
    pub min_visib: f32,
    /// Noisy copies per image (0: the images as written, no added noise).
    pub variants: u32,
    pub max_points: usize,
    pub seed: u64,
    /// Initial poses refined per view (a model that refines the axis), and their noise.
    pub axis_draws: u32,
    pub pose_noise: PoseNoise,
}

/// What the pool is made for: the dataset's object, its spec, the model config and (for a model
/// that refines the axis) the part's body.
#[derive(Clone, Copy)]
pub struct PoolSubject<'a> {
    pub obj_id: u32,
    pub spec: &'a ObjectSpec,
    pub model: &'a ModelConfig,
    pub refiner: Option<&'a AxisRefiner>,
}

/// Builds the pool from `split` of the dataset (parallel over images; deterministic).
pub fn build_pool(
    ds: &BopDataset,
    split: &str,
    subject: PoolSubject,
    pool: &PoolConfig,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<PooledView>, ModelError> {
    let PoolSubject {
        obj_id,
        spec,
        model: cfg,
        refiner,
    } = subject;
    if cfg.refine_axis != refiner.is_some() {
        return Err(ModelError::InputMismatch(
            "the training pool needs the part's body exactly when the model refines the axis"
                .into(),
        ));
    }
    let images = split_views(ds, split, obj_id, pool.min_visib)?;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let per_image: Vec<Vec<PooledView>> = images
        .par_iter()
        .map(|image| {
            let views = image_views(image, spec, cfg, pool, refiner);
            progress(
                done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                images.len(),
            );
            views
        })
        .collect::<Result<_, _>>()?;
    Ok(per_image.into_iter().flatten().collect())
}

fn image_views(
    image: &ImageViews,
    spec: &ObjectSpec,
    cfg: &ModelConfig,
    pool: &PoolConfig,
    refiner: Option<&AxisRefiner>,
) -> Result<Vec<PooledView>, ModelError> {
    let clean = image.read_depth()?;
    let radius = cfg.crop_factor * spec.radius_mm + CENTRE_MARGIN_MM;
    let frame = spec.frame();
    let mut out = Vec::new();
    for variant in 0..pool.variants.max(1) {
        let mut depth = clean.clone();
        if pool.variants > 0 {
            let seed = case_seed(
                pool.seed,
                image.scene_id,
                image.image_id,
                usize::MAX,
                variant,
            );
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            apply_noise_u16(
                &mut depth,
                image.camera.depth_scale,
                &NoiseConfig::default(),
                &mut rng,
            );
        }
        // Indexed once: every view of the image is cropped from it.
        let cloud = SceneCloud::new(image.cloud_of(&depth)?);
        let normals = cloud.normals.as_ref().expect("depth clouds have normals");
        for view in &image.views {
            let centre = frame.centre_in(&view.cam_from_obj);
            let inside = cloud.crop_indices(&centre, radius);
            if inside.len() < cfg.min_points {
                continue;
            }
            let axes = match refiner {
                None => Vec::new(),
                Some(r) => {
                    let axes =
                        refined_draws(r, &cloud, &inside, image, view, variant, spec, cfg, pool)?;
                    if axes.is_empty() {
                        // Not one initial pose could be refined: the view teaches nothing.
                        continue;
                    }
                    axes
                }
            };
            let keep = if inside.len() > pool.max_points {
                let seed = case_seed(
                    pool.seed,
                    image.scene_id,
                    image.image_id,
                    view.index,
                    variant,
                );
                let mut picked = resample_indices(inside.len(), pool.max_points, seed)?;
                picked.sort_unstable();
                picked.into_iter().map(|i| inside[i]).collect()
            } else {
                inside
            };
            out.push(PooledView {
                points: keep.iter().map(|&i| cloud.points[i]).collect(),
                normals: keep.iter().map(|&i| normals[i]).collect(),
                cam_from_obj_gt: view.cam_from_obj,
                axes,
            });
        }
    }
    Ok(out)
}

/// `pool.axis_draws` initial poses of one view, each refined from `cloud` (the whole noisy image)
/// cropped around that initial pose; draws whose refinement fails are left out, as inference
/// would decide nothing for them. `near` (the view's points within the crop plus
/// [`CENTRE_MARGIN_MM`] of the true centre) holds every crop of an initial centre within the
/// margin, so those crops are cut from it instead of the whole image; a centre farther off is
/// cut from the whole image, so no crop is bounded by the truth (`crop_sphere_within`; pinned by
/// `moving_a_pool_views_centre_by_5_mm_leaves_refined_poses_unchanged`).
#[allow(clippy::too_many_arguments)]
fn refined_draws(
    refiner: &AxisRefiner,
    cloud: &SceneCloud,
    near: &[usize],
    image: &ImageViews,
    view: &crate::bop_views::GtView,
    variant: u32,
    spec: &ObjectSpec,
    cfg: &ModelConfig,
    pool: &PoolConfig,
) -> Result<Vec<PooledAxes>, ModelError> {
    let frame = spec.frame();
    let crop_mm = cfg.crop_factor * spec.radius_mm;
    let mut out = Vec::new();
    for draw in 0..pool.axis_draws {
        // Streams apart from the noise's and the thinning's (draw ≥ 1 << 16).
        let seed = case_seed(
            pool.seed,
            image.scene_id,
            image.image_id,
            view.index,
            (1 << 16) + variant * pool.axis_draws + draw,
        );
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let init = perturbed_pose(
            &view.cam_from_obj,
            &frame,
            false,
            0.0,
            &pool.pose_noise,
            &mut rng,
        );
        let inside = crop_sphere_within(
            cloud,
            near,
            &frame.centre_in(&view.cam_from_obj),
            crop_mm + CENTRE_MARGIN_MM,
            &frame.centre_in(&init),
            crop_mm,
        );
        if inside.len() < cfg.min_points {
            continue;
        }
        match refiner.halves(cloud, &inside, &init, &frame) {
            Ok((halves, _)) => out.push(PooledAxes {
                cam_from_obj_init: init,
                halves,
            }),
            Err(ModelError::RefinementFailed(_)) => {}
            Err(e) => return Err(e),
        }
    }
    Ok(out)
}
