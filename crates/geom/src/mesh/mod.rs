//! Triangle meshes in millimetres: validation, area-weighted sampling, closest-point queries,
//! and the object analysis behind `opde object` (symmetry axis, radius, residuals).

mod analysis;
mod closest;
mod revolve;
mod sample;

pub use analysis::{
    AxisChoice, CUE_MIN_MM, ENDS_ALIKE_MAX_MM, FlipTwin, Fold, MAX_FOLD, MeshAnalysis,
    SymmetryResiduals, analyse_mesh, cue_keypoints, flip_twin, fold, symmetry_residuals,
};
pub use closest::MeshDistance;
pub use revolve::revolve_profile;
pub use sample::{SurfaceSamples, sample_surface};

use nalgebra::{Point3, Vector3};

use crate::{Bounds, GeomError, Pose};

/// Smallest bounding-box diagonal (mm) accepted for a part; anything smaller is almost surely a
/// mesh stored in metres.
pub const MIN_PART_DIAGONAL_MM: f32 = 1.0;
/// Meshes spanning more than this (mm) are not a part a bin-picking cell grasps (a bin is about
/// 600 mm across): a unit error or a stray vertex, which would also make the axis search run on
/// a 10¹² mm "part".
pub const MAX_PART_DIAGONAL_MM: f32 = 5_000.0;

#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    pub vertices: Vec<Point3<f32>>,
    /// Counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    pub fn new(vertices: Vec<Point3<f32>>, triangles: Vec<[u32; 3]>) -> Self {
        Self {
            vertices,
            triangles,
        }
    }

    /// Checks what every later step relies on: triangles exist, indices are in range, vertices
    /// are finite, the surface has area, and the size is plausible for millimetres.
    pub fn validate(&self) -> Result<(), GeomError> {
        if self.triangles.is_empty() {
            return Err(GeomError::EmptyMesh);
        }
        if let Some(index) = self
            .vertices
            .iter()
            .position(|v| !v.iter().all(|c| c.is_finite()))
        {
            return Err(GeomError::NonFiniteVertex { index });
        }
        for (t, tri) in self.triangles.iter().enumerate() {
            if let Some(&index) = tri.iter().find(|&&i| i as usize >= self.vertices.len()) {
                return Err(GeomError::BadTriangleIndex {
                    triangle: t,
                    index,
                    vertices: self.vertices.len(),
                });
            }
        }
        if self.area() <= 0.0 {
            return Err(GeomError::ZeroAreaMesh);
        }
        let extent_mm = self.bounds().map_or(0.0, |b| b.diagonal());
        if extent_mm < MIN_PART_DIAGONAL_MM {
            return Err(GeomError::MeshLooksLikeMetres { extent_mm });
        }
        if extent_mm.is_nan() || extent_mm > MAX_PART_DIAGONAL_MM {
            return Err(GeomError::MeshTooLarge {
                extent_mm,
                limit_mm: MAX_PART_DIAGONAL_MM,
            });
        }
        Ok(())
    }

    pub fn corners(&self, t: usize) -> [Point3<f32>; 3] {
        self.triangles[t].map(|i| self.vertices[i as usize])
    }

    /// Twice-area-weighted normal direction of triangle `t` (not normalised).
    pub fn cross(&self, t: usize) -> Vector3<f32> {
        let [a, b, c] = self.corners(t);
        (b - a).cross(&(c - a))
    }

    pub fn triangle_area(&self, t: usize) -> f32 {
        0.5 * self.cross(t).norm()
    }

    pub fn area(&self) -> f32 {
        (0..self.triangles.len())
            .map(|t| self.triangle_area(t) as f64)
            .sum::<f64>() as f32
    }

    /// Bounds of the vertices that triangles use.
    pub fn bounds(&self) -> Option<Bounds> {
        Bounds::of(&self.vertices)
    }

    /// The mesh with every vertex mapped by `pose`.
    pub fn transformed(&self, pose: &Pose) -> Self {
        Self {
            vertices: self.vertices.iter().map(|v| pose * v).collect(),
            triangles: self.triangles.clone(),
        }
    }

    /// The mesh with every coordinate multiplied by `factor` (e.g. 1000 for metres → mm).
    pub fn scaled(&self, factor: f32) -> Self {
        Self {
            vertices: self
                .vertices
                .iter()
                .map(|v| Point3::from(v.coords * factor))
                .collect(),
            triangles: self.triangles.clone(),
        }
    }

    /// Whether every edge joins exactly two triangles once equal vertices are welded (a closed
    /// surface, as rendering and visibility counts assume).
    pub fn is_watertight(&self) -> bool {
        let welded = self.welded();
        let mut uses: std::collections::HashMap<(u32, u32), u32> = std::collections::HashMap::new();
        for t in &welded.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *uses.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        !uses.is_empty() && uses.values().all(|&n| n == 2)
    }

    /// Welds vertices that coincide exactly (STL stores each triangle's corners separately).
    pub fn welded(&self) -> Self {
        let mut index_of: std::collections::HashMap<[u32; 3], u32> =
            std::collections::HashMap::new();
        let mut vertices = Vec::new();
        let remap: Vec<u32> = self
            .vertices
            .iter()
            .map(|v| {
                // `+ 0.0` maps −0.0 to 0.0, which compare equal but differ in bits.
                let key = [v.x + 0.0, v.y + 0.0, v.z + 0.0].map(f32::to_bits);
                *index_of.entry(key).or_insert_with(|| {
                    vertices.push(*v);
                    (vertices.len() - 1) as u32
                })
            })
            .collect();
        let triangles = self
            .triangles
            .iter()
            .map(|t| t.map(|i| remap[i as usize]))
            .collect();
        Self {
            vertices,
            triangles,
        }
    }
}
