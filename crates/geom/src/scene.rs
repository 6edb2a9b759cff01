//! A scene's cloud with an index for its crops, built once per scene: every part of a bin is cut
//! from the same cloud, and a scan of a Zivid image's 2.3 M points per part costs more than the
//! rest of the input stage.

use std::ops::Deref;

use nalgebra::Point3;

use crate::PointCloud;
use crate::filter::{crop_sphere_indices, dist2_from};

/// Consecutive points per block, and blocks per group: a crop tests each group's box, then the
/// boxes of the blocks in the groups its ball touches, then the points of the blocks it touches.
/// Clouds from depth images are row-major, so a block is a short run of a pixel row and a crop
/// touches a few dozen blocks.
const BLOCK: usize = 32;
const GROUP: usize = 32;

/// Where a cloud's crops come from: the cloud, and the indices of its points inside a ball.
pub trait CropSource {
    fn cloud(&self) -> &PointCloud;

    /// Indices of the points within `radius_mm` of `centre` (inclusive), in cloud order: the
    /// same as [`crop_sphere_indices`].
    fn crop_indices(&self, centre: &Point3<f32>, radius_mm: f32) -> Vec<usize>;
}

/// A plain cloud scans every point per crop.
impl CropSource for PointCloud {
    fn cloud(&self) -> &PointCloud {
        self
    }

    fn crop_indices(&self, centre: &Point3<f32>, radius_mm: f32) -> Vec<usize> {
        crop_sphere_indices(self, centre, radius_mm)
    }
}

/// An axis-aligned box; empty (`lo > hi`) when it holds no finite point.
#[derive(Debug, Clone, Copy)]
struct Aabb {
    lo: [f32; 3],
    hi: [f32; 3],
}

impl Aabb {
    const EMPTY: Self = Self {
        lo: [f32::INFINITY; 3],
        hi: [f32::NEG_INFINITY; 3],
    };

    /// A NaN coordinate leaves its axis as it was; the point's other
    /// coordinates may widen the box, which only costs a scan (no crop takes a NaN point).
    fn add(&mut self, p: &Point3<f32>) {
        for a in 0..3 {
            // One compare-and-select each (a NaN compares false).
            if p[a] < self.lo[a] {
                self.lo[a] = p[a];
            }
            if p[a] > self.hi[a] {
                self.hi[a] = p[a];
            }
        }
    }

    fn join(&mut self, other: &Self) {
        for a in 0..3 {
            self.lo[a] = self.lo[a].min(other.lo[a]);
            self.hi[a] = self.hi[a].max(other.hi[a]);
        }
    }

    /// Whether some point of the box lies within `r2` (squared) of `c`; never for an empty box.
    fn touches(&self, c: &Point3<f32>, r2: f32) -> bool {
        let mut d = 0.0;
        for a in 0..3 {
            if self.lo[a] > self.hi[a] {
                return false;
            }
            let e = (self.lo[a] - c[a]).max(c[a] - self.hi[a]).max(0.0);
            d += e * e;
        }
        d <= r2
    }
}

/// A cloud and the boxes of its blocks of consecutive points, fixed once built (the cloud can
/// be read, not changed, so the boxes stay true).
#[derive(Debug, Clone)]
pub struct SceneCloud {
    cloud: PointCloud,
    blocks: Vec<Aabb>,
    groups: Vec<Aabb>,
}

impl SceneCloud {
    /// Indexes `cloud`: one pass over its points.
    pub fn new(cloud: PointCloud) -> Self {
        let blocks: Vec<Aabb> = cloud
            .points
            .chunks(BLOCK)
            .map(|block| {
                let mut b = Aabb::EMPTY;
                block.iter().for_each(|p| b.add(p));
                b
            })
            .collect();
        let groups = blocks
            .chunks(GROUP)
            .map(|group| {
                let mut g = Aabb::EMPTY;
                group.iter().for_each(|b| g.join(b));
                g
            })
            .collect();
        Self {
            cloud,
            blocks,
            groups,
        }
    }

    pub fn into_cloud(self) -> PointCloud {
        self.cloud
    }
}

impl From<PointCloud> for SceneCloud {
    fn from(cloud: PointCloud) -> Self {
        Self::new(cloud)
    }
}

impl Deref for SceneCloud {
    type Target = PointCloud;

    fn deref(&self) -> &PointCloud {
        &self.cloud
    }
}

impl CropSource for SceneCloud {
    fn cloud(&self) -> &PointCloud {
        &self.cloud
    }

    fn crop_indices(&self, centre: &Point3<f32>, radius_mm: f32) -> Vec<usize> {
        let r2 = radius_mm * radius_mm;
        // A NaN centre or radius takes no point: every comparison below is false, as in the scan.
        let mut out = Vec::new();
        let points = &self.cloud.points;
        for (g, group) in self.groups.iter().enumerate() {
            if !group.touches(centre, r2) {
                continue;
            }
            let first_block = g * GROUP;
            let last_block = (first_block + GROUP).min(self.blocks.len());
            for b in first_block..last_block {
                if !self.blocks[b].touches(centre, r2) {
                    continue;
                }
                let start = b * BLOCK;
                let end = (start + BLOCK).min(points.len());
                out.extend((start..end).filter(|&i| dist2_from(&points[i], centre) <= r2));
            }
        }
        out
    }
}
