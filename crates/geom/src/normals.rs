//! Normal estimation by PCA over the k nearest neighbours, oriented toward a viewpoint.

use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};
use rayon::prelude::*;

use crate::{GeomError, KdIndex, PointCloud};

/// Default neighbourhood size.
pub const DEFAULT_NORMAL_K: usize = 30;

/// Estimates a unit normal for every point from its `k` nearest neighbours (itself included):
/// the eigenvector of the neighbourhood covariance with the smallest eigenvalue, flipped to face
/// `viewpoint` (the camera origin for camera-frame clouds). Points whose neighbourhood is
/// degenerate (all neighbours coincide) get the direction toward the viewpoint.
pub fn estimate_normals(
    points: &[Point3<f32>],
    k: usize,
    viewpoint: Point3<f32>,
) -> Result<Vec<Vector3<f32>>, GeomError> {
    estimate_normals_at(points, points, k, viewpoint)
}

/// Like [`estimate_normals`], but for `queries` only, each from its `k` nearest `support` points
/// (a query that is itself a support point counts itself). Cheap when few points need normals.
pub fn estimate_normals_at(
    support: &[Point3<f32>],
    queries: &[Point3<f32>],
    k: usize,
    viewpoint: Point3<f32>,
) -> Result<Vec<Vector3<f32>>, GeomError> {
    if k < 3 {
        return Err(GeomError::TooFew {
            what: "neighbours for a normal",
            asked: k,
            available: 3,
        });
    }
    let index = KdIndex::new(support)?;
    Ok(queries
        .par_iter()
        .map(|p| {
            let neighbours = index.nearest_k(p, k);
            let normal = pca_normal(neighbours.iter().map(|n| &support[n.index]));
            orient_toward(normal, p, &viewpoint)
        })
        .collect())
}

/// Estimates normals in place, replacing any the cloud had.
pub fn add_normals(
    cloud: &mut PointCloud,
    k: usize,
    viewpoint: Point3<f32>,
) -> Result<(), GeomError> {
    cloud.normals = Some(estimate_normals(&cloud.points, k, viewpoint)?);
    Ok(())
}

fn pca_normal<'a>(
    neighbours: impl Iterator<Item = &'a Point3<f32>> + Clone,
) -> Option<Vector3<f32>> {
    let mut n = 0.0f32;
    let mut sum = Vector3::zeros();
    for p in neighbours.clone() {
        sum += p.coords;
        n += 1.0;
    }
    let mean = sum / n;
    let mut cov = Matrix3::zeros();
    for p in neighbours {
        let d = p.coords - mean;
        cov += d * d.transpose();
    }
    if cov.norm() <= f32::EPSILON * mean.norm().max(1.0) {
        return None;
    }
    let eig = SymmetricEigen::new(cov);
    let smallest = eig.eigenvalues.imin();
    let v = eig.eigenvectors.column(smallest).into_owned();
    let len = v.norm();
    (len > 0.0 && len.is_finite()).then(|| v / len)
}

fn orient_toward(
    normal: Option<Vector3<f32>>,
    p: &Point3<f32>,
    viewpoint: &Point3<f32>,
) -> Vector3<f32> {
    let to_view = viewpoint - p;
    match normal {
        Some(n) if n.dot(&to_view) < 0.0 => -n,
        Some(n) => n,
        None => to_view.try_normalize(0.0).unwrap_or_else(Vector3::z),
    }
}
