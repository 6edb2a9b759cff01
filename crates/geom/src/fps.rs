//! Farthest point sampling.

use nalgebra::Point3;

use crate::GeomError;

/// Picks `k` indices of `points` by farthest point sampling: the first is the point farthest
/// from the centroid (so the result does not depend on point order beyond ties), then each next
/// point is the one farthest from all picked so far.
pub fn farthest_point_sampling(points: &[Point3<f32>], k: usize) -> Result<Vec<usize>, GeomError> {
    if points.len() < k {
        return Err(GeomError::TooFew {
            what: "points for farthest point sampling",
            asked: k,
            available: points.len(),
        });
    }
    if k == 0 {
        return Ok(Vec::new());
    }
    let centroid = points
        .iter()
        .fold(nalgebra::Vector3::zeros(), |s, p| s + p.coords)
        / points.len() as f32;
    let first = argmax(points.iter().map(|p| (p.coords - centroid).norm_squared()));
    let mut picked = vec![first];
    let mut min_d2: Vec<f32> = points
        .iter()
        .map(|p| (p - points[first]).norm_squared())
        .collect();
    while picked.len() < k {
        let next = argmax(min_d2.iter().copied());
        picked.push(next);
        let q = points[next];
        for (d, p) in min_d2.iter_mut().zip(points) {
            *d = d.min((p - q).norm_squared());
        }
    }
    Ok(picked)
}

fn argmax(values: impl Iterator<Item = f32>) -> usize {
    values
        .enumerate()
        .fold((0, f32::NEG_INFINITY), |(bi, bv), (i, v)| {
            if v > bv { (i, v) } else { (bi, bv) }
        })
        .0
}
