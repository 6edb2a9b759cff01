//! opde's file formats: point clouds (PLY, PCD, NPY, depth PNG + intrinsics), meshes (STL, PLY,
//! OBJ), BOP datasets and the `ObjectSpec`. Every error names the file and what is wrong.

pub mod bop;
pub mod cloud_io;
pub mod depth;
mod error;
pub mod intrinsics;
pub mod mesh_io;
pub mod npy;
pub mod obj;
pub mod object_spec;
pub mod pcd;
pub mod ply;
pub mod poses;
mod scalar;
pub mod stl;

pub use cloud_io::{DepthOptions, LoadedCloud, parse_cloud, read_cloud};
pub use error::{DataError, DataErrorKind, Result};
pub use mesh_io::{read_mesh, read_mesh_unchecked};
pub use object_spec::{AxisSource, ObjectSpec};
pub use poses::{InitialPose, parse_poses, read_poses};
