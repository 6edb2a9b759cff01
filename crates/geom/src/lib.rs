//! opde's geometry core: poses and frames, the symmetry frame and candidate grid, point clouds,
//! nearest neighbours, normals, filters, farthest point sampling and triangle meshes. No I/O.
//!
//! Units are millimetres, `f32`; frames follow OpenCV (x right, y down, z forward).

mod aabb;
mod box_tree;
mod cloud;
mod error;
pub mod evidence;
mod filter;
mod fps;
mod grid;
mod knn;
pub mod mesh;
mod normals;
mod perturb;
pub mod pose;
pub mod refine;
mod scene;
mod symmetry;

pub use cloud::{Bounds, PointCloud};
pub use error::GeomError;
pub use filter::{
    crop_sphere, crop_sphere_indices, crop_sphere_within, normalise, resample, resample_indices,
    voxel_downsample,
};
pub use fps::farthest_point_sampling;
pub use grid::{Bin, CandidateGrid, MIN_GRID_STEP_DEG};
pub use knn::{KdIndex, KnnGraph, NearestTrack, Neighbour};
pub use mesh::TriMesh;
pub use normals::{DEFAULT_NORMAL_K, add_normals, estimate_normals, estimate_normals_at};
pub use perturb::{PoseNoise, gaussian, perturbed_pose, random_initial_pose};
pub use pose::Pose;
pub use scene::{CropSource, SceneCloud};
pub use symmetry::SymmetryFrame;

pub use nalgebra;
