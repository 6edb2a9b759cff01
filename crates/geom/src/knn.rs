//! Nearest-neighbour search over a fixed point set: kiddo's immutable k-d tree for single
//! queries, and a k-nearest graph whose rows and tracked queries run on the box tree.

use std::num::NonZeroUsize;

use kiddo::leaf_strategies::VecOfArenas;
use kiddo::{Eytzinger, KdTree, SquaredEuclidean};
use nalgebra::Point3;

use crate::GeomError;
use crate::box_tree::{BoxTree, dist2};

/// kiddo's immutable layout with 16-point leaves: 23,040 queries into 4,096 points take 4.5 ms
/// here against 5.4 ms with the default 32 (measured with criterion, see docs/performance.md).
type Tree = KdTree<f32, u32, Eytzinger, VecOfArenas<f32, u32, 3, LEAF>, 3, LEAF>;
const LEAF: usize = 16;

/// Refuses an empty set or one with a non-finite coordinate (kiddo silently misplaces NaNs; the
/// box tree's boxes would hold them nowhere).
fn check_indexable(points: &[Point3<f32>]) -> Result<(), GeomError> {
    if points.is_empty() {
        return Err(GeomError::EmptyCloud);
    }
    if points.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(GeomError::NoFinitePoints {
            total: points.len(),
        });
    }
    Ok(())
}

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
        check_indexable(points)?;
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
    /// The same points: the graph's rows, and the searches the certificate does not settle.
    tree: BoxTree,
    k: usize,
    /// # Shapes: `[n · k]`, point-major.
    rows: Vec<u32>,
    /// # Shapes: `[n]`: squared distance from each point to its `k`-th nearest.
    reach2: Vec<f32>,
}

/// Relative slack on the certificate's squared distances, far above `f32` rounding (~1e-7).
const CERTIFICATE_SLACK: f32 = 1e-4;

/// A sequence of nearest-point queries into one graph that move a little each time (one
/// keypoint of the candidates in grid order), from [`KnnGraph::track`]: the last answer, and a
/// ball of points kept from the last tree search.
#[derive(Clone)]
pub struct NearestTrack<'g> {
    graph: &'g KnnGraph,
    last: Option<usize>,
    /// Every point within `reach` of `anchor` (indices and coordinates).
    anchor: [f32; 3],
    reach: f32,
    ids: Vec<u32>,
    points: Vec<[f32; 3]>,
}

/// How far the ball a tree search keeps reaches beyond the answer's distance (the graph's
/// units; 0.1 of the unit-radius input frame): tuned on the Zivid bin's object-2 scene bench
/// (0.02, 0.1, 0.15, 0.3 and growths in proportion to the distance tried, docs/performance.md).
const BALL_MARGIN: f32 = 0.1;

impl KnnGraph {
    /// The graph of `points` (finite, non-empty), `k` ≤ the number of points.
    pub fn new(points: &[Point3<f32>], k: usize) -> Result<Self, GeomError> {
        check_indexable(points)?;
        if k == 0 || k > points.len() {
            return Err(GeomError::TooFew {
                what: "points for a k-nearest-neighbour graph",
                asked: k,
                available: points.len(),
            });
        }
        let tree = BoxTree::new(points);
        let (rows, reach2) = tree.knn_rows(k);
        Ok(Self {
            points: points.to_vec(),
            tree,
            k,
            rows,
            reach2,
        })
    }

    /// # Shapes: `[n · k]`, point-major: the neighbours of point `i` are `[i · k, (i + 1) · k)`.
    pub fn rows(&self) -> &[u32] {
        &self.rows
    }

    pub fn into_rows(self) -> Vec<u32> {
        self.rows
    }

    /// The nearest of `start` (at squared distance `r2`) and its row.
    fn row_nearest(&self, query: &Point3<f32>, start: usize, r2: f32) -> Neighbour {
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

    /// A new sequence of nearest-point queries (see [`NearestTrack::nearest`]).
    pub fn track(&self) -> NearestTrack<'_> {
        NearestTrack {
            graph: self,
            last: None,
            anchor: [0.0; 3],
            reach: 0.0,
            ids: Vec::new(),
            points: Vec::new(),
        }
    }
}

impl NearestTrack<'_> {
    /// The nearest point to `query` (a nearest one at equal distances), for one of a sequence
    /// of queries that move a little each time. From the last answer `s`: when `query` is less
    /// than half as far from `s` as `s`'s `k`-th neighbour, no point outside `s`'s row can be
    /// nearer than `s` itself (triangle inequality), so the row settles it. Else the ball the
    /// last tree search kept: every point outside it lies beyond `reach − δ` from the query (δ
    /// its distance from the ball's centre), so the ball's nearest point is the answer when it
    /// lies within that. Else a tree search bounded by `s`'s distance from the outset (for a
    /// query far from every point, such as a keypoint on the hidden side of a part, that bound
    /// barely reaches past `s`), which keeps a new ball. The first query of a track starts
    /// from the graph's point 0.
    pub fn nearest(&mut self, query: &Point3<f32>) -> Neighbour {
        let graph = self.graph;
        let q = [query.x, query.y, query.z];
        let found = match self.last {
            None => self.search(&q, 0, (query - graph.points[0]).norm_squared()),
            Some(start) => {
                let r2 = (query - graph.points[start]).norm_squared();
                if 4.0 * r2 * (1.0 + CERTIFICATE_SLACK) < graph.reach2[start] {
                    graph.row_nearest(query, start, r2)
                } else if let Some(n) = self.ball_nearest(&q) {
                    n
                } else {
                    self.search(&q, start, r2)
                }
            }
        };
        self.last = Some(found.index);
        found
    }

    /// The tree search bounded by `start` (at squared distance `r2` from `q`), keeping the
    /// ball of every point within the answer's distance plus [`BALL_MARGIN`] of `q`.
    fn search(&mut self, q: &[f32; 3], start: usize, r2: f32) -> Neighbour {
        let tree = &self.graph.tree;
        let (index, dist2) = tree.nearest_within(q, (start, r2));
        self.anchor = *q;
        self.reach = dist2.sqrt() + BALL_MARGIN;
        self.ids.clear();
        self.points.clear();
        tree.within(q, self.reach * self.reach, &mut self.ids, &mut self.points);
        Neighbour { index, dist2 }
    }

    /// The nearest point of the ball when it is provably the nearest of all.
    fn ball_nearest(&self, q: &[f32; 3]) -> Option<Neighbour> {
        let room = self.reach * (1.0 - CERTIFICATE_SLACK) - dist2(q, &self.anchor).sqrt();
        if room <= 0.0 {
            return None;
        }
        let mut best = (usize::MAX, f32::INFINITY);
        for (i, p) in self.points.iter().enumerate() {
            let d2 = dist2(q, p);
            if d2 < best.1 {
                best = (i, d2);
            }
        }
        (best.1 <= room * room).then(|| Neighbour {
            index: self.ids[best.0] as usize,
            dist2: best.1,
        })
    }
}
