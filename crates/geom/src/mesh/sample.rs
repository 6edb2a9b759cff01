//! Area-weighted uniform sampling of a mesh surface.

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::TriMesh;
use crate::GeomError;

/// Points on the surface with the normal of the triangle each lies on.
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceSamples {
    pub points: Vec<Point3<f32>>,
    pub normals: Vec<Vector3<f32>>,
    /// The triangle each sample lies on.
    pub triangles: Vec<u32>,
}

/// `n` points uniformly distributed over the surface area, seeded.
pub fn sample_surface(mesh: &TriMesh, n: usize, seed: u64) -> Result<SurfaceSamples, GeomError> {
    if mesh.triangles.is_empty() {
        return Err(GeomError::EmptyMesh);
    }
    let mut cdf = Vec::with_capacity(mesh.triangles.len());
    let mut total = 0.0f64;
    for t in 0..mesh.triangles.len() {
        total += mesh.triangle_area(t) as f64;
        cdf.push(total);
    }
    if total <= 0.0 {
        return Err(GeomError::ZeroAreaMesh);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = SurfaceSamples {
        points: Vec::with_capacity(n),
        normals: Vec::with_capacity(n),
        triangles: Vec::with_capacity(n),
    };
    for _ in 0..n {
        let u = rng.random::<f64>() * total;
        let t = cdf.partition_point(|&c| c <= u).min(cdf.len() - 1);
        let [a, b, c] = mesh.corners(t);
        // Uniform barycentric sample (Osada et al. 2002, shape distributions, eq. 1).
        let r1 = rng.random::<f32>().sqrt();
        let r2 = rng.random::<f32>();
        let p = a.coords * (1.0 - r1) + b.coords * (r1 * (1.0 - r2)) + c.coords * (r1 * r2);
        out.points.push(Point3::from(p));
        out.normals
            .push(mesh.cross(t).try_normalize(0.0).unwrap_or_else(Vector3::z));
        out.triangles.push(t as u32);
    }
    Ok(out)
}
