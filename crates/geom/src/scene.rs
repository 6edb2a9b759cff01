//! A scene's cloud with an index for its crops, built once per scene: every part of a bin is cut
//! from the same cloud, and a scan of a Zivid image's 2.3 M points per part costs more than the
//! rest of the input stage.

use std::ops::Deref;

use nalgebra::Point3;

use crate::PointCloud;
use crate::aabb::Aabb;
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
        let c = [centre.x, centre.y, centre.z];
        let reaches = |b: &Aabb| b.dist2(&c) <= r2;
        let points = &self.cloud.points;
        // A NaN centre or radius takes no point: the points' tests are false, as in the scan.
        let mut out = Vec::new();
        for (g, _) in self.groups.iter().enumerate().filter(|(_, g)| reaches(g)) {
            let blocks = g * GROUP..((g + 1) * GROUP).min(self.blocks.len());
            for b in blocks.filter(|&b| reaches(&self.blocks[b])) {
                let rows = b * BLOCK..((b + 1) * BLOCK).min(points.len());
                out.extend(rows.filter(|&i| dist2_from(&points[i], centre) <= r2));
            }
        }
        out
    }
}
