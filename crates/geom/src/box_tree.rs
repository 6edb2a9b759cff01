//! A k-d tree whose nodes keep their points' bounding boxes, searched from a known point: its
//! distance bounds the search from the outset, so only the boxes that reach into the ball
//! around the query through that point are opened. For a keypoint on the far side of a part,
//! away from every crop point, that ball barely reaches past the point it came from, where a
//! search that starts from the leaf below the query backtracks through much of the tree.

use nalgebra::Point3;

use crate::aabb::Aabb;

/// Points per leaf at most.
const LEAF: usize = 8;

/// A search stack deep enough for any tree here: each level pushes at most one node, and median
/// splits keep the depth at ⌈log₂(n / LEAF)⌉ + 1 < 64 for any `u32` count.
const STACK: usize = 64;

#[derive(Debug, Clone, Copy)]
struct Node {
    bounds: Aabb,
    /// The node's points are `start..end` in leaf order.
    start: u32,
    end: u32,
    /// The first of the two adjacent children; 0 for a leaf (the root is no one's child).
    children: u32,
}

/// Squared distance between two points.
#[inline]
pub(crate) fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    let (x, y, z) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    x * x + y * y + z * z
}

/// The tree over finite points (the caller checks them).
#[derive(Debug, Clone)]
pub(crate) struct BoxTree {
    /// The points in leaf order, and each one's index in the indexed set.
    points: Vec<[f32; 3]>,
    ids: Vec<u32>,
    nodes: Vec<Node>,
}

impl BoxTree {
    /// Builds the tree: median splits on the widest axis of each node's box.
    pub(crate) fn new(points: &[Point3<f32>]) -> Self {
        let by_id: Vec<[f32; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let mut order: Vec<u32> = (0..points.len() as u32).collect();
        let leaf = |start: usize, end: usize| Node {
            bounds: Aabb::EMPTY,
            start: start as u32,
            end: end as u32,
            children: 0,
        };
        let mut nodes = vec![leaf(0, points.len())];
        let mut todo = vec![0usize];
        while let Some(n) = todo.pop() {
            let (start, end) = (nodes[n].start as usize, nodes[n].end as usize);
            let mut bounds = Aabb::EMPTY;
            for &i in &order[start..end] {
                bounds.add(&points[i as usize]);
            }
            nodes[n].bounds = bounds;
            let Aabb { lo, hi } = bounds;
            if end - start <= LEAF {
                continue;
            }
            let axis = (0..3)
                .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
                .unwrap_or(0);
            let mid = start + (end - start) / 2;
            order[start..end].select_nth_unstable_by(mid - start, |&i, &j| {
                by_id[i as usize][axis].total_cmp(&by_id[j as usize][axis])
            });
            let first = nodes.len();
            nodes[n].children = first as u32;
            nodes.push(leaf(start, mid));
            nodes.push(leaf(mid, end));
            todo.push(first + 1);
            todo.push(first);
        }
        Self {
            points: order.iter().map(|&i| by_id[i as usize]).collect(),
            ids: order,
            nodes,
        }
    }

    /// The nearest point to `q`, as `(index, squared distance)`, searched only among the points
    /// strictly nearer than `start` (an index and its squared distance to `q`), which is the
    /// answer when there is none.
    pub(crate) fn nearest_within(&self, q: &[f32; 3], start: (usize, f32)) -> (usize, f32) {
        let mut best = (start.0 as u32, start.1);
        let mut stack = [(0.0f32, 0u32); STACK];
        let mut sp = 0;
        let mut node = 0usize;
        let mut node_d = self.nodes[0].bounds.dist2(q);
        loop {
            if node_d < best.1 {
                let n = &self.nodes[node];
                if n.children == 0 {
                    for i in n.start as usize..n.end as usize {
                        let d = dist2(q, &self.points[i]);
                        if d < best.1 {
                            best = (self.ids[i], d);
                        }
                    }
                } else {
                    let a = n.children as usize;
                    let (da, db) = (
                        self.nodes[a].bounds.dist2(q),
                        self.nodes[a + 1].bounds.dist2(q),
                    );
                    let (near, nd, far, fd) = if da <= db {
                        (a, da, a + 1, db)
                    } else {
                        (a + 1, db, a, da)
                    };
                    if fd < best.1 {
                        stack[sp] = (fd, far as u32);
                        sp += 1;
                    }
                    node = near;
                    node_d = nd;
                    continue;
                }
            }
            if sp == 0 {
                break;
            }
            sp -= 1;
            (node_d, node) = (stack[sp].0, stack[sp].1 as usize);
        }
        (best.0 as usize, best.1)
    }

    /// Every point within `r2` (squared distance, inclusive) of `q`: its index and coordinates
    /// appended to `ids` and `points`.
    pub(crate) fn within(
        &self,
        q: &[f32; 3],
        r2: f32,
        ids: &mut Vec<u32>,
        points: &mut Vec<[f32; 3]>,
    ) {
        let mut stack = [0u32; STACK];
        let mut sp = 0;
        let mut node = 0usize;
        loop {
            let n = &self.nodes[node];
            if n.bounds.dist2(q) <= r2 {
                if n.children == 0 {
                    for i in n.start as usize..n.end as usize {
                        if dist2(q, &self.points[i]) <= r2 {
                            ids.push(self.ids[i]);
                            points.push(self.points[i]);
                        }
                    }
                } else {
                    stack[sp] = n.children + 1;
                    sp += 1;
                    node = n.children as usize;
                    continue;
                }
            }
            if sp == 0 {
                break;
            }
            sp -= 1;
            node = stack[sp] as usize;
        }
    }

    /// The `k` nearest points of every point (`k` ≤ their number), nearest first, ties by
    /// index: `[n · k]` rows in the indexed order, and each point's squared distance to its
    /// `k`-th. One search per leaf for all its points: a node is opened while its box is
    /// within the largest `k`-th distance of the leaf's points found so far.
    pub(crate) fn knn_rows(&self, k: usize) -> (Vec<u32>, Vec<f32>) {
        let n = self.points.len();
        // Per point in leaf order: its best `k` so far as sorted keys (see `row_key`).
        let mut best = vec![EMPTY_KEY; n * k];
        let mut stack = [0u32; STACK];
        for leaf in self.nodes.iter().filter(|n| n.children == 0) {
            let (s, e) = (leaf.start as usize, leaf.end as usize);
            let mut bound = f32::INFINITY;
            let mut sp = 0;
            let mut node = 0usize;
            loop {
                let nd = &self.nodes[node];
                if nd.bounds.dist2_to(&leaf.bounds) <= bound {
                    if nd.children == 0 {
                        let (bs, be) = (nd.start as usize, nd.end as usize);
                        let mut keys = [0u64; LEAF];
                        for a in s..e {
                            let pa = self.points[a];
                            for ((key, pb), &id) in keys
                                .iter_mut()
                                .zip(&self.points[bs..be])
                                .zip(&self.ids[bs..be])
                            {
                                *key = row_key(dist2(&pa, pb), id);
                            }
                            let row = &mut best[a * k..(a + 1) * k];
                            for &key in &keys[..be - bs] {
                                if key < row[k - 1] {
                                    insert_sorted(row, key);
                                }
                            }
                        }
                        bound = (s..e)
                            .map(|a| key_dist2(best[a * k + k - 1]))
                            .fold(0.0, f32::max);
                    } else {
                        let c = nd.children as usize;
                        let da = self.nodes[c].bounds.dist2_to(&leaf.bounds);
                        let db = self.nodes[c + 1].bounds.dist2_to(&leaf.bounds);
                        let (near, far) = if da <= db { (c, c + 1) } else { (c + 1, c) };
                        stack[sp] = far as u32;
                        sp += 1;
                        node = near;
                        continue;
                    }
                }
                if sp == 0 {
                    break;
                }
                sp -= 1;
                node = stack[sp] as usize;
            }
        }
        let mut rows = vec![0u32; n * k];
        let mut reach2 = vec![0.0f32; n];
        for (a, &id) in self.ids.iter().enumerate() {
            let id = id as usize;
            for (to, &key) in rows[id * k..(id + 1) * k]
                .iter_mut()
                .zip(&best[a * k..(a + 1) * k])
            {
                *to = key as u32;
            }
            reach2[id] = key_dist2(best[a * k + k - 1]);
        }
        (rows, reach2)
    }
}

/// A neighbour as one sortable key: its squared distance's bits above its index. A
/// non-negative `f32`'s bits order as its value does, so the keys order by distance, then
/// index, in one integer comparison.
#[inline]
const fn row_key(d2: f32, id: u32) -> u64 {
    ((d2.to_bits() as u64) << 32) | id as u64
}

/// A row's empty slot: after every neighbour's key (at infinite distance, the largest index).
const EMPTY_KEY: u64 = row_key(f32::INFINITY, u32::MAX);

/// The squared distance of a key.
#[inline]
fn key_dist2(key: u64) -> f32 {
    f32::from_bits((key >> 32) as u32)
}

/// Inserts `key`, which the caller found less than the row's last, into one point's sorted
/// row; the last drops out. One pass without branches or a call: slot `i` becomes
/// `min(max(row[i − 1], key), row[i])` (with `row[−1]` the smallest key), which is `row[i]`
/// before the key's place, the key at it and `row[i − 1]` after it.
#[inline]
fn insert_sorted(row: &mut [u64], key: u64) {
    let mut before = 0;
    for slot in row {
        let here = *slot;
        *slot = before.max(key).min(here);
        before = here;
    }
}
