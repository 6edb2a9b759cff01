//! Nearest-neighbour search over a fixed point set (kiddo's immutable k-d tree).

use std::num::NonZeroUsize;

use kiddo::leaf_strategies::VecOfArenas;
use kiddo::{Eytzinger, KdTree, SquaredEuclidean};
use nalgebra::Point3;

use crate::GeomError;
use crate::box_tree::BoxTree;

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

/// The `k` nearest indexed points of every indexed point (itself first unless it has copies),
/// and how far each one's `k`-th lies: a graph, and a certificate for nearest-point queries
/// near a known point.
pub struct KnnGraph {
    points: Vec<Point3<f32>>,
    /// kiddo's index of the points (the graph, and queries from no known point).
    index: KdIndex,
    /// The same points, for the searches the certificate does not settle.
    tree: BoxTree,
    k: usize,
    /// # Shapes: `[n · k]`, point-major.
    rows: Vec<u32>,
    /// # Shapes: `[n]`: squared distance from each point to its `k`-th nearest.
    reach2: Vec<f32>,
}

/// Relative slack on the certificate's squared distances, far above `f32` rounding (~1e-7).
const CERTIFICATE_SLACK: f32 = 1e-4;

impl KnnGraph {
    /// The graph of `points` (finite, non-empty), `k` ≤ the number of points.
    pub fn new(points: &[Point3<f32>], k: usize) -> Result<Self, GeomError> {
        let index = KdIndex::new(points)?;
        if k == 0 || k > points.len() {
            return Err(GeomError::TooFew {
                what: "points for a k-nearest-neighbour graph",
                asked: k,
                available: points.len(),
            });
        }
        let mut rows = Vec::with_capacity(points.len() * k);
        let mut reach2 = Vec::with_capacity(points.len());
        for p in points {
            let row = index.nearest_k(p, k);
            reach2.push(row.last().map_or(0.0, |n| n.dist2));
            rows.extend(row.iter().map(|n| n.index as u32));
        }
        Ok(Self {
            points: points.to_vec(),
            index,
            tree: BoxTree::new(points),
            k,
            rows,
            reach2,
        })
    }

    /// The nearest point to `query`, with no known point to start from.
    pub fn nearest(&self, query: &Point3<f32>) -> Neighbour {
        self.index.nearest(query)
    }

    /// # Shapes: `[n · k]`, point-major: the neighbours of point `i` are `[i · k, (i + 1) · k)`.
    pub fn rows(&self) -> &[u32] {
        &self.rows
    }

    pub fn into_rows(self) -> Vec<u32> {
        self.rows
    }

    /// The nearest point to `query` (a nearest one at equal distances), found from `start`, an
    /// indexed point that may lie near the answer (e.g. the answer to a neighbouring query).
    /// When `query` is less than half as far from `start` as `start`'s `k`-th neighbour, no
    /// point outside `start`'s row can be nearer than `start` itself (triangle inequality), so
    /// the row is searched alone; otherwise a tree search bounded by `start`'s distance from
    /// the outset (for a query far from every point, such as a keypoint on the hidden side of a
    /// part, that ball barely reaches past `start`).
    pub fn nearest_from(&self, query: &Point3<f32>, start: usize) -> Neighbour {
        let start = start.min(self.points.len() - 1);
        let r2 = (query - self.points[start]).norm_squared();
        if 4.0 * r2 * (1.0 + CERTIFICATE_SLACK) >= self.reach2[start] {
            let (index, dist2) = self
                .tree
                .nearest_within(&[query.x, query.y, query.z], (start, r2));
            return Neighbour { index, dist2 };
        }
        let mut best = Neighbour {
            index: start,
            dist2: r2,
        };
        for &j in &self.rows[start * self.k..(start + 1) * self.k] {
            let d = (query - self.points[j as usize]).norm_squared();
            if d < best.dist2 {
                best = Neighbour {
                    index: j as usize,
                    dist2: d,
                };
            }
        }
        best
    }
}
