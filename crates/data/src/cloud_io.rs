//! Reading any supported point-cloud file by its extension: PLY, PCD, NPY, or a depth PNG with
//! intrinsics. Non-finite points are dropped (and counted); a cloud with none left is an error.

use std::path::Path;

use opde_geom::PointCloud;

use crate::depth::{DepthImage, depth_to_cloud, read_depth_png};
use crate::error::{DataError, DataErrorKind, Result};
use crate::intrinsics::{CameraFile, check_depth_scale};
use crate::mesh_io::extension;
use crate::{npy, pcd, ply};

pub const CLOUD_EXTENSIONS: &str = ".ply, .pcd, .npy, .png (depth, with intrinsics)";

/// Extra inputs a depth image needs.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DepthOptions {
    pub camera: Option<CameraFile>,
    /// mm per depth unit; overrides the camera file's; BOP's default is 1.0.
    pub depth_scale: Option<f32>,
}

/// A cloud as read, with what was learnt on the way.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedCloud {
    pub cloud: PointCloud,
    /// Points dropped because a coordinate was NaN or infinite, or a depth was 0.
    pub dropped: usize,
    /// Normals the file gave that were zero or non-finite: when there are any, the file's
    /// normals are all discarded and re-estimated from the points (say so to the user).
    pub bad_normals: usize,
    /// (width, height) for depth images.
    pub organised: Option<(u32, u32)>,
}

pub fn read_cloud(path: &Path, depth: &DepthOptions) -> Result<LoadedCloud> {
    let (raw, organised) = match extension(path).as_str() {
        "ply" => (ply::read_ply(path)?.cloud, None),
        "pcd" => (pcd::read_pcd(path)?, None),
        "npy" => (npy::read_npy(path)?, None),
        "png" => {
            let image = read_depth_png(path)?;
            let size = (image.width, image.height);
            (depth_image_cloud(path, &image, depth)?, Some(size))
        }
        other => {
            return Err(DataError::new(
                path,
                DataErrorKind::UnknownExtension {
                    extension: other.to_string(),
                    expected: CLOUD_EXTENSIONS,
                },
            ));
        }
    };
    LoadedCloud::from_raw(path, raw, organised)
}

/// A cloud held in memory (a request's body): `format` is `ply`, `pcd`, `npy` or `png` (a depth
/// image with `depth`'s camera); `name` names it in errors.
pub fn parse_cloud(
    name: &Path,
    format: &str,
    bytes: &[u8],
    depth: &DepthOptions,
) -> Result<LoadedCloud> {
    let (raw, organised) = match format {
        "ply" => (ply::parse_ply(name, bytes)?.cloud, None),
        "pcd" => (pcd::parse_pcd(name, bytes)?, None),
        "npy" => (npy::parse_npy(name, bytes)?, None),
        "png" => {
            let image = crate::depth::parse_depth_png(name, bytes)?;
            let size = (image.width, image.height);
            (depth_image_cloud(name, &image, depth)?, Some(size))
        }
        other => {
            return Err(DataError::new(
                name,
                DataErrorKind::UnknownExtension {
                    extension: other.to_string(),
                    expected: CLOUD_EXTENSIONS,
                },
            ));
        }
    };
    LoadedCloud::from_raw(name, raw, organised)
}

impl LoadedCloud {
    /// Drops non-finite points of a cloud read from `path`; an all-invalid cloud is an error.
    /// `organised` is the image size of a depth image, whose invalid pixels count as dropped.
    pub fn from_raw(
        path: &Path,
        mut raw: PointCloud,
        organised: Option<(u32, u32)>,
    ) -> Result<Self> {
        let total = match organised {
            Some((w, h)) => w as usize * h as usize,
            None => raw.len(),
        };
        // Normals are optional: bad ones are dropped (and re-estimated later), never the points.
        let mut bad_normals = 0;
        if let Some(normals) = &raw.normals {
            bad_normals = normals
                .iter()
                .zip(&raw.points)
                .filter(|(n, p)| {
                    p.iter().all(|c| c.is_finite())
                        && !(n.iter().all(|c| c.is_finite()) && n.norm() > 1e-6)
                })
                .count();
            if bad_normals > 0 || normals.len() != raw.points.len() {
                raw.normals = None;
            }
        }
        let (cloud, _) = raw.into_finite().map_err(|e| match e {
            opde_geom::GeomError::NoFinitePoints { .. } => {
                DataError::geometry(path, opde_geom::GeomError::NoFinitePoints { total })
            }
            other => DataError::geometry(path, other),
        })?;
        Ok(Self {
            dropped: total - cloud.len(),
            bad_normals,
            cloud,
            organised,
        })
    }
}

fn depth_image_cloud(path: &Path, image: &DepthImage, opts: &DepthOptions) -> Result<PointCloud> {
    let camera = opts.camera.ok_or_else(|| {
        DataError::invalid(
            path,
            "a depth image needs intrinsics: pass --intrinsics FILE.json (cam_K or camera_mat)",
        )
    })?;
    if let Some((w, h)) = camera.image_size
        && (w, h) != (image.width, image.height)
    {
        return Err(DataError::invalid(
            path,
            format!(
                "the image is {}×{} but the intrinsics are for {w}×{h}",
                image.width, image.height
            ),
        ));
    }
    let scale = opts.depth_scale.or(camera.depth_scale).unwrap_or(1.0);
    check_depth_scale(scale).map_err(|m| DataError::invalid(path, m))?;
    camera
        .intrinsics
        .check_for_depth_image(image.width, image.height)
        .map_err(|m| DataError::invalid(path, m))?;
    Ok(depth_to_cloud(image, &camera.intrinsics, scale).to_cloud())
}
