//! Point clouds in millimetres, camera frame, with optional unit normals.

use nalgebra::{Point3, Vector3};

use crate::GeomError;

#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    pub points: Vec<Point3<f32>>,
    /// Unit normals, one per point, when known.
    pub normals: Option<Vec<Vector3<f32>>>,
}

/// Axis-aligned bounds in mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub min: Point3<f32>,
    pub max: Point3<f32>,
}

impl Bounds {
    pub fn of<'a>(points: impl IntoIterator<Item = &'a Point3<f32>>) -> Option<Self> {
        let mut it = points.into_iter();
        let first = *it.next()?;
        let (min, max) = it.fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
        Some(Self { min, max })
    }

    pub fn extent(&self) -> Vector3<f32> {
        self.max - self.min
    }

    pub fn diagonal(&self) -> f32 {
        self.extent().norm()
    }

    pub fn centre(&self) -> Point3<f32> {
        nalgebra::center(&self.min, &self.max)
    }
}

impl PointCloud {
    pub fn new(points: Vec<Point3<f32>>) -> Self {
        Self {
            points,
            normals: None,
        }
    }

    pub fn with_normals(
        points: Vec<Point3<f32>>,
        normals: Vec<Vector3<f32>>,
    ) -> Result<Self, GeomError> {
        if points.len() != normals.len() {
            return Err(GeomError::NormalCountMismatch {
                points: points.len(),
                normals: normals.len(),
            });
        }
        Ok(Self {
            points,
            normals: Some(normals),
        })
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    pub fn has_normals(&self) -> bool {
        self.normals.is_some()
    }

    pub fn bounds(&self) -> Option<Bounds> {
        Bounds::of(&self.points)
    }

    /// The sub-cloud at `indices` (in that order, repeats allowed).
    pub fn select(&self, indices: &[usize]) -> Self {
        Self {
            points: indices.iter().map(|&i| self.points[i]).collect(),
            normals: self
                .normals
                .as_ref()
                .map(|n| indices.iter().map(|&i| n[i]).collect()),
        }
    }

    /// Drops points with a NaN or infinite coordinate (or normal). Returns the cleaned cloud and
    /// how many points were dropped; an empty or all-invalid cloud is an error.
    pub fn into_finite(self) -> Result<(Self, usize), GeomError> {
        let total = self.len();
        if total == 0 {
            return Err(GeomError::EmptyCloud);
        }
        let finite = |i: usize| {
            let p_ok = self.points[i].iter().all(|v| v.is_finite());
            let n_ok = self
                .normals
                .as_ref()
                .is_none_or(|n| n[i].iter().all(|v| v.is_finite()));
            p_ok && n_ok
        };
        // Most clouds are all finite: no index list for them.
        if (0..total).all(finite) {
            return Ok((self, 0));
        }
        let keep: Vec<usize> = (0..total).filter(|&i| finite(i)).collect();
        if keep.is_empty() {
            return Err(GeomError::NoFinitePoints { total });
        }
        if keep.len() == total {
            return Ok((self, 0));
        }
        let cleaned = self.select(&keep);
        Ok((cleaned, total - keep.len()))
    }
}
