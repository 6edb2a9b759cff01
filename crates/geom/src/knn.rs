//! Nearest-neighbour search over a fixed point set (kiddo's immutable k-d tree).

use std::num::NonZeroUsize;

use kiddo::leaf_strategies::VecOfArenas;
use kiddo::{Eytzinger, KdTree, SquaredEuclidean};
use nalgebra::Point3;

use crate::GeomError;

/// kiddo's immutable layout with 16-point leaves: 23,040 queries into 4,096 points take 4.5 ms
/// here against 5.4 ms with the default 32 (measured with criterion, see docs/performance.md).
type Tree = KdTree<f32, u32, Eytzinger, VecOfArenas<f32, u32, 3, LEAF>, 3, LEAF>;
const LEAF: usize = 16;

/// A k-d tree over points in mm; items are the points' indices.
pub struct KdIndex {
    tree: Tree,
    len: usize,
}

/// One neighbour: its index in the indexed set and its squared distance (mm²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    pub index: usize,
    pub dist2: f32,
}

impl KdIndex {
    /// Indexes `points`; they must be finite and non-empty (kiddo silently misplaces NaNs).
    pub fn new(points: &[Point3<f32>]) -> Result<Self, GeomError> {
        if points.is_empty() {
            return Err(GeomError::EmptyCloud);
        }
        if points.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(GeomError::NoFinitePoints {
                total: points.len(),
            });
        }
        let coords: Vec<[f32; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree = Tree::new_from_slice(&coords).map_err(|_| GeomError::EmptyCloud)?;
        Ok(Self {
            tree,
            len: points.len(),
        })
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The nearest indexed point to `query`.
    pub fn nearest(&self, query: &Point3<f32>) -> Neighbour {
        let r = self
            .tree
            .query(&[query.x, query.y, query.z])
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute();
        Neighbour {
            index: r.item as usize,
            dist2: r.distance,
        }
    }

    /// The `k` nearest indexed points, nearest first (fewer when the set is smaller).
    pub fn nearest_k(&self, query: &Point3<f32>, k: usize) -> Vec<Neighbour> {
        let Some(k) = NonZeroUsize::new(k.min(self.len)) else {
            return Vec::new();
        };
        self.tree
            .query(&[query.x, query.y, query.z])
            .nearest_n::<SquaredEuclidean<f32>>(k)
            .execute()
            .into_iter()
            .map(|r| Neighbour {
                index: r.item as usize,
                dist2: r.distance,
            })
            .collect()
    }
}
