//! Cloud filters: voxel down-sampling, sphere crop, resampling to exactly N points, normalisation.

use std::collections::HashMap;

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{CropSource, GeomError, PointCloud};

/// Replaces the points in each cubic voxel of side `voxel_mm` by their mean (normals averaged
/// and re-normalised). Output order follows the first point of each voxel, so it is deterministic.
pub fn voxel_downsample(cloud: &PointCloud, voxel_mm: f32) -> Result<PointCloud, GeomError> {
    if !(voxel_mm.is_finite() && voxel_mm > 0.0) {
        return Err(GeomError::NotPositive {
            what: "the voxel size",
            value: voxel_mm,
        });
    }
    let mut slot_of: HashMap<[i64; 3], usize> = HashMap::new();
    let mut sums: Vec<(Vector3<f64>, Vector3<f64>, u32)> = Vec::new();
    for (i, p) in cloud.points.iter().enumerate() {
        let key = [0, 1, 2].map(|a| (p[a] / voxel_mm).floor() as i64);
        let slot = *slot_of.entry(key).or_insert_with(|| {
            sums.push((Vector3::zeros(), Vector3::zeros(), 0));
            sums.len() - 1
        });
        let s = &mut sums[slot];
        s.0 += p.coords.cast::<f64>();
        if let Some(n) = &cloud.normals {
            s.1 += n[i].cast::<f64>();
        }
        s.2 += 1;
    }
    let points = sums
        .iter()
        .map(|(p, _, c)| Point3::from((p / *c as f64).cast::<f32>()))
        .collect();
    let normals = cloud.normals.as_ref().map(|_| {
        sums.iter()
            .map(|(_, n, _)| {
                n.try_normalize(0.0)
                    .unwrap_or_else(Vector3::z)
                    .cast::<f32>()
            })
            .collect()
    });
    Ok(PointCloud { points, normals })
}

/// Points tested at once by [`crop_sphere_indices`]: a block with no point inside is skipped
/// after one branch-free pass (in a bin scene nearly every block).
const CROP_BLOCK: usize = 32;

/// Squared distance from `centre`, the one test of every sphere crop here.
#[inline]
pub(crate) fn dist2_from(p: &Point3<f32>, centre: &Point3<f32>) -> f32 {
    let (x, y, z) = (p.x - centre.x, p.y - centre.y, p.z - centre.z);
    x * x + y * y + z * z
}

/// Indices of the points within `radius_mm` of `centre` (inclusive), in cloud order (NaN
/// points never).
pub fn crop_sphere_indices(cloud: &PointCloud, centre: &Point3<f32>, radius_mm: f32) -> Vec<usize> {
    let r2 = radius_mm * radius_mm;
    let mut out = Vec::new();
    for (b, block) in cloud.points.chunks(CROP_BLOCK).enumerate() {
        // The block's nearest squared distance, NaN ignored (a NaN compares false).
        let nearest = block.iter().fold(f32::INFINITY, |m, p| {
            let d = dist2_from(p, centre);
            if d < m { d } else { m }
        });
        if nearest <= r2 {
            let first = b * CROP_BLOCK;
            out.extend(
                block
                    .iter()
                    .enumerate()
                    .filter(|(_, p)| dist2_from(p, centre) <= r2)
                    .map(|(i, _)| first + i),
            );
        }
    }
    out
}

/// The crop of `centre` (`radius_mm`) cut from `near`, the indices of the points within
/// `near_radius_mm` of `near_centre` (in cloud order, e.g. from [`crop_sphere_indices`]): the
/// same indices as [`crop_sphere_indices`] on the whole cloud whenever the crop's ball lies
/// inside `near`'s (else it is cut from the whole cloud), so no crop is ever bounded by where
/// `near` was cut.
pub fn crop_sphere_within(
    source: &(impl CropSource + ?Sized),
    near: &[usize],
    near_centre: &Point3<f32>,
    near_radius_mm: f32,
    centre: &Point3<f32>,
    radius_mm: f32,
) -> Vec<usize> {
    // A thousandth of a millimetre of slack for the rounding at the balls' boundaries.
    if (centre - near_centre).norm() + radius_mm + 1e-3 <= near_radius_mm {
        let r2 = radius_mm * radius_mm;
        let cloud = source.cloud();
        near.iter()
            .copied()
            .filter(|&i| dist2_from(&cloud.points[i], centre) <= r2)
            .collect()
    } else {
        source.crop_indices(centre, radius_mm)
    }
}

/// The points within `radius_mm` of `centre`.
pub fn crop_sphere(cloud: &PointCloud, centre: &Point3<f32>, radius_mm: f32) -> PointCloud {
    cloud.select(&crop_sphere_indices(cloud, centre, radius_mm))
}

/// Exactly `n` indices into `0..available`, seeded: a random subset without repetition when
/// there are enough points, otherwise every index once plus random repeats.
pub fn resample_indices(available: usize, n: usize, seed: u64) -> Result<Vec<usize>, GeomError> {
    if available == 0 {
        return Err(GeomError::EmptyCloud);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut idx: Vec<usize> = (0..available).collect();
    if available >= n {
        // Partial Fisher–Yates: the first n entries become a uniform random subset.
        for i in 0..n {
            let j = rng.random_range(i..available);
            idx.swap(i, j);
        }
        idx.truncate(n);
    } else {
        idx.extend((available..n).map(|_| rng.random_range(0..available)));
    }
    Ok(idx)
}

/// The cloud resampled to exactly `n` points (see [`resample_indices`]).
pub fn resample(cloud: &PointCloud, n: usize, seed: u64) -> Result<PointCloud, GeomError> {
    Ok(cloud.select(&resample_indices(cloud.len(), n, seed)?))
}

/// Centres the points on `centre` and divides by `radius_mm`; normals are unchanged.
pub fn normalise(
    cloud: &PointCloud,
    centre: &Point3<f32>,
    radius_mm: f32,
) -> Result<PointCloud, GeomError> {
    if !(radius_mm.is_finite() && radius_mm > 0.0) {
        return Err(GeomError::NotPositive {
            what: "the normalisation radius",
            value: radius_mm,
        });
    }
    Ok(PointCloud {
        points: cloud
            .points
            .iter()
            .map(|p| Point3::from((p - centre) / radius_mm))
            .collect(),
        normals: cloud.normals.clone(),
    })
}
