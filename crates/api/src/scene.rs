//! A scene to predict in: a camera-frame cloud in millimetres, checked for units and shape, and
//! indexed once so that every initial pose crops it without a scan.
//!
//! ```
//! use opde_api::{ApiError, Scene, SceneError};
//! let metres = [[0.0, 0.0, 0.5], [0.001, 0.0, 0.5], [0.0, 0.001, 0.5]];
//! assert!(matches!(
//!     Scene::from_points(&metres, None),
//!     Err(ApiError::Scene(SceneError::LooksLikeMetres { .. }))
//! ));
//! ```

use std::path::Path;

use opde_data::bop::{BopScene, depth_path};
use opde_data::depth::{DepthImage, depth_to_cloud, read_depth_png};
use opde_data::intrinsics::{Intrinsics, check_depth_scale};
use opde_data::{DataError, DepthOptions, read_cloud};
use opde_geom::nalgebra::{Point3, Vector3};
use opde_geom::{PointCloud, SceneCloud};
use thiserror::Error;

use crate::error::Result;

/// Clouds spanning less than this (mm) are almost surely in metres.
pub const METRES_SUSPECT_BELOW_MM: f32 = 5.0;

/// Why a cloud is no scene to judge.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SceneError {
    #[error("the scene holds no point: there is nothing to judge")]
    Empty,
    #[error(
        "all {total} points are NaN or infinite: the cloud holds no valid point (check the sensor's invalid-value convention)"
    )]
    NoFinitePoints { total: usize },
    #[error(
        "all {points} scene points lie at one place: there is no shape to judge (a stuck sensor or a damaged file?)"
    )]
    AtOnePlace { points: usize },
    #[error(
        "the scene spans only {span_mm:.4} units: opde expects millimetres; if the cloud is in metres, scale it by 1000"
    )]
    LooksLikeMetres { span_mm: f32 },
    #[error("{points} points but {normals} normals: give one normal per point, or none")]
    NormalCount { points: usize, normals: usize },
    #[error("the depth scale {0}")]
    DepthScale(String),
    #[error("the camera: {0}")]
    Camera(String),
}

/// A checked, indexed scene.
pub struct Scene {
    cloud: SceneCloud,
    /// Normals the input gave that were zero or not finite: all were dropped and are
    /// re-estimated from the points.
    pub bad_normals: usize,
    /// Points dropped on the way in (a non-finite coordinate, a zero depth).
    pub dropped: usize,
}

impl Scene {
    /// A scene of a cloud (camera frame, mm): refused when it is empty, lies at one place or
    /// spans less than [`METRES_SUSPECT_BELOW_MM`] (metres given for millimetres).
    pub fn from_cloud(cloud: PointCloud) -> Result<Self, SceneError> {
        let diagonal = cloud.bounds().map(|b| b.diagonal());
        match diagonal {
            None => return Err(SceneError::Empty),
            Some(0.0) => {
                return Err(SceneError::AtOnePlace {
                    points: cloud.len(),
                });
            }
            Some(d) if d < METRES_SUSPECT_BELOW_MM => {
                return Err(SceneError::LooksLikeMetres { span_mm: d });
            }
            Some(_) => {}
        }
        Ok(Self {
            cloud: SceneCloud::new(cloud),
            bad_normals: 0,
            dropped: 0,
        })
    }

    /// A scene of points (mm, camera frame) with optional normals, one per point. Points with a
    /// non-finite coordinate are dropped (and counted in [`Scene::dropped`]); normals that are
    /// zero or not finite make all normals re-estimated (counted in [`Scene::bad_normals`]).
    pub fn from_points(points: &[[f32; 3]], normals: Option<&[[f32; 3]]>) -> Result<Self> {
        Self::from_vecs(
            points.iter().map(|p| Point3::from(*p)).collect(),
            normals.map(|n| n.iter().map(|v| Vector3::from(*v)).collect()),
        )
    }

    /// [`Scene::from_points`] taking the vectors (no copy).
    pub fn from_vecs(points: Vec<Point3<f32>>, normals: Option<Vec<Vector3<f32>>>) -> Result<Self> {
        if points.is_empty() {
            return Err(SceneError::Empty.into());
        }
        let raw = match normals {
            Some(n) if n.len() != points.len() => {
                return Err(SceneError::NormalCount {
                    points: points.len(),
                    normals: n.len(),
                }
                .into());
            }
            Some(n) => PointCloud::with_normals(points, n)?,
            None => PointCloud::new(points),
        };
        let loaded = opde_data::LoadedCloud::from_raw(Path::new("<points>"), raw, None).map_err(
            |e| match e.kind {
                opde_data::DataErrorKind::Geometry(opde_geom::GeomError::NoFinitePoints {
                    total,
                }) => SceneError::NoFinitePoints { total }.into(),
                _ => crate::ApiError::from(e),
            },
        )?;
        Self::from_loaded(loaded)
    }

    /// A scene of a depth image seen through `intrinsics`, `depth_scale` mm per unit.
    pub fn from_depth(
        depth: &DepthImage,
        intrinsics: &Intrinsics,
        depth_scale: f32,
    ) -> Result<Self> {
        check_depth_scale(depth_scale).map_err(SceneError::DepthScale)?;
        intrinsics
            .check_for_depth_image(depth.width, depth.height)
            .map_err(SceneError::Camera)?;
        let raw = depth_to_cloud(depth, intrinsics, depth_scale).to_cloud();
        let organised = Some((depth.width, depth.height));
        Self::from_loaded(opde_data::LoadedCloud::from_raw(
            Path::new("<depth image>"),
            raw,
            organised,
        )?)
    }

    /// Any cloud file opde reads (PLY, PCD, NPY, or a depth PNG with `depth`'s intrinsics).
    pub fn read(path: &Path, depth: &DepthOptions) -> Result<Self> {
        Self::from_loaded(read_cloud(path, depth)?)
    }

    /// A cloud held in memory (`ply`, `pcd`, `npy`, or a depth `png` with `depth`'s camera);
    /// `name` names it in errors.
    pub fn parse(name: &Path, format: &str, bytes: &[u8], depth: &DepthOptions) -> Result<Self> {
        Self::from_loaded(opde_data::parse_cloud(name, format, bytes, depth)?)
    }

    /// One image of a BOP scene folder (its `scene_camera.json` entry and depth PNG).
    pub fn read_bop(dir: &Path, image: u32) -> Result<Self> {
        let scene = BopScene::read(dir, false)?;
        let camera = scene.camera(dir, image)?;
        let depth_file = depth_path(dir, image);
        let cloud = camera
            .cloud(&read_depth_png(&depth_file)?)
            .map_err(|m| DataError::invalid(&depth_file, m))?;
        Ok(Self::from_cloud(cloud)?)
    }

    fn from_loaded(loaded: opde_data::LoadedCloud) -> Result<Self> {
        let mut scene = Self::from_cloud(loaded.cloud)?;
        scene.bad_normals = loaded.bad_normals;
        scene.dropped = loaded.dropped;
        Ok(scene)
    }

    /// The indexed cloud, what the model crops from.
    pub fn cloud(&self) -> &SceneCloud {
        &self.cloud
    }

    pub fn len(&self) -> usize {
        self.cloud.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cloud.is_empty()
    }
}
