//! A pool of pre-cropped training views, so that data costs nothing per step: every annotated
//! instance of the train split (visibility ≥ `min_visib`), cut out of `variants` noisy copies of
//! its depth image (the synth crate's sensor noise, seeded), around the true centre with room for
//! the initial-pose noise, and thinned to at most `max_points` points.

use opde_data::ObjectSpec;
use opde_data::bop::BopDataset;
use opde_geom::nalgebra::{Point3, Vector3};
use opde_geom::{Pose, crop_sphere_indices, resample_indices};
use opde_synth::noise::{NoiseConfig, apply_noise_u16};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::bop_views::{ImageViews, case_seed, split_views};
use crate::{ModelConfig, ModelError};

/// Extra crop radius (mm) beyond the model's crop: the initial centre moves with the pose noise.
const CENTRE_MARGIN_MM: f32 = 5.0;

/// One instance seen in one noisy copy of its image.
#[derive(Debug, Clone)]
pub struct PooledView {
    /// Camera frame, mm, with the depth image's normals.
    pub points: Vec<Point3<f32>>,
    pub normals: Vec<Vector3<f32>>,
    pub cam_from_obj_gt: Pose,
}

/// How the pool is made.
#[derive(Debug, Clone, Copy)]
pub struct PoolConfig {
    pub min_visib: f32,
    /// Noisy copies per image (0: the images as written, no added noise).
    pub variants: u32,
    pub max_points: usize,
    pub seed: u64,
}

/// Builds the pool from `split` of the dataset (parallel over images; deterministic).
pub fn build_pool(
    ds: &BopDataset,
    split: &str,
    obj_id: u32,
    spec: &ObjectSpec,
    cfg: &ModelConfig,
    pool: &PoolConfig,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<PooledView>, ModelError> {
    let images = split_views(ds, split, obj_id, pool.min_visib)?;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let per_image: Vec<Vec<PooledView>> = images
        .par_iter()
        .map(|image| {
            let views = image_views(image, spec, cfg, pool);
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
        let cloud = image.cloud_of(&depth)?;
        let normals = cloud.normals.as_ref().expect("depth clouds have normals");
        for view in &image.views {
            let centre = frame.centre_in(&view.cam_from_obj);
            let inside = crop_sphere_indices(&cloud, &centre, radius);
            if inside.len() < cfg.min_points {
                continue;
            }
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
            });
        }
    }
    Ok(out)
}
