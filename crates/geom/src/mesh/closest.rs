//! Exact point-to-surface distance through a bounding-volume hierarchy over the triangles.

use nalgebra::{Point3, Vector3};

use super::TriMesh;

const LEAF_SIZE: usize = 4;

#[derive(Debug, Clone, Copy)]
struct Aabb {
    min: Point3<f32>,
    max: Point3<f32>,
}

impl Aabb {
    fn dist2(&self, p: &Point3<f32>) -> f32 {
        let d = (self.min - p).sup(&Vector3::zeros()) + (p - self.max).sup(&Vector3::zeros());
        d.norm_squared()
    }
}

#[derive(Debug, Clone)]
enum Node {
    Leaf {
        bounds: Aabb,
        start: usize,
        end: usize,
    },
    Inner {
        bounds: Aabb,
        left: usize,
        right: usize,
    },
}

impl Node {
    fn bounds(&self) -> &Aabb {
        match self {
            Node::Leaf { bounds, .. } | Node::Inner { bounds, .. } => bounds,
        }
    }
}

/// Closest-point queries against a triangle mesh.
#[derive(Debug, Clone)]
pub struct MeshDistance {
    triangles: Vec<[Point3<f32>; 3]>,
    nodes: Vec<Node>,
}

impl MeshDistance {
    pub fn new(mesh: &TriMesh) -> Self {
        let mut triangles: Vec<[Point3<f32>; 3]> =
            (0..mesh.triangles.len()).map(|t| mesh.corners(t)).collect();
        let mut nodes = Vec::new();
        if !triangles.is_empty() {
            let n = triangles.len();
            build(&mut triangles, 0, n, &mut nodes);
        }
        Self { triangles, nodes }
    }

    /// The distance (mm) from `p` to the nearest point of the surface; infinite for an empty mesh.
    pub fn distance(&self, p: &Point3<f32>) -> f32 {
        self.distance_within(p, f32::INFINITY)
    }

    /// `min(distance(p), limit)`: the search prunes everything farther than `limit`, so points
    /// far from the surface cost a few box tests.
    pub fn distance_within(&self, p: &Point3<f32>, limit: f32) -> f32 {
        if self.nodes.is_empty() {
            return limit;
        }
        let mut best = limit * limit;
        let mut stack = vec![0usize];
        while let Some(i) = stack.pop() {
            if self.nodes[i].bounds().dist2(p) >= best {
                continue;
            }
            match self.nodes[i] {
                Node::Leaf { start, end, .. } => {
                    for tri in &self.triangles[start..end] {
                        let q = closest_on_triangle(p, tri);
                        best = best.min((q - p).norm_squared());
                    }
                }
                Node::Inner { left, right, .. } => {
                    // Visit the nearer child first (pushed last).
                    let (dl, dr) = (
                        self.nodes[left].bounds().dist2(p),
                        self.nodes[right].bounds().dist2(p),
                    );
                    if dl < dr {
                        stack.push(right);
                        stack.push(left);
                    } else {
                        stack.push(left);
                        stack.push(right);
                    }
                }
            }
        }
        best.sqrt().min(limit)
    }
}

fn bounds_of(tris: &[[Point3<f32>; 3]]) -> Aabb {
    let mut min = Point3::from(Vector3::repeat(f32::INFINITY));
    let mut max = Point3::from(Vector3::repeat(f32::NEG_INFINITY));
    for t in tris {
        for v in t {
            min = min.inf(v);
            max = max.sup(v);
        }
    }
    Aabb { min, max }
}

/// Builds the subtree over `tris[start..end]`, returns its node index. Splits at the median
/// centroid along the longest axis.
fn build(tris: &mut [[Point3<f32>; 3]], start: usize, end: usize, nodes: &mut Vec<Node>) -> usize {
    let bounds = bounds_of(&tris[start..end]);
    let me = nodes.len();
    if end - start <= LEAF_SIZE {
        nodes.push(Node::Leaf { bounds, start, end });
        return me;
    }
    nodes.push(Node::Leaf { bounds, start, end });
    let axis = (bounds.max - bounds.min).imax();
    let mid = start + (end - start) / 2;
    let centroid = |t: &[Point3<f32>; 3]| t[0][axis] + t[1][axis] + t[2][axis];
    tris[start..end]
        .select_nth_unstable_by(mid - start, |a, b| centroid(a).total_cmp(&centroid(b)));
    let left = build(tris, start, mid, nodes);
    let right = build(tris, mid, end, nodes);
    nodes[me] = Node::Inner {
        bounds,
        left,
        right,
    };
    me
}

/// The closest point of triangle `abc` to `p` (Ericson, Real-Time Collision Detection, §5.1.5).
pub(crate) fn closest_on_triangle(p: &Point3<f32>, [a, b, c]: &[Point3<f32>; 3]) -> Point3<f32> {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return a + ab * v;
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return a + ac * w;
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return b + (c - b) * w;
    }
    let denom = 1.0 / (va + vb + vc);
    if !denom.is_finite() {
        // Degenerate triangle: fall back to the nearest corner.
        return *[a, b, c]
            .into_iter()
            .min_by(|x, y| (*x - p).norm_squared().total_cmp(&(*y - p).norm_squared()))
            .expect("three corners");
    }
    let v = vb * denom;
    let w = vc * denom;
    a + ab * v + ac * w
}
