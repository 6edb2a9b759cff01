//! Reading any supported mesh file by its extension, with validation.

use std::path::Path;

use opde_geom::TriMesh;

use crate::error::{DataError, DataErrorKind, Result};
use crate::{obj, ply, stl};

pub const MESH_EXTENSIONS: &str = ".stl, .ply, .obj";

/// Reads an STL, PLY or OBJ mesh in millimetres and checks it (triangles exist, indices valid,
/// finite, has area, not in metres).
pub fn read_mesh(path: &Path) -> Result<TriMesh> {
    let mesh = read_mesh_unchecked(path)?;
    mesh.validate().map_err(|e| DataError::geometry(path, e))?;
    Ok(mesh)
}

/// Reads a mesh without validating it (for `opde info`, which reports what is there).
pub fn read_mesh_unchecked(path: &Path) -> Result<TriMesh> {
    match extension(path).as_str() {
        "stl" => stl::read_stl(path),
        "ply" => Ok(ply::read_ply(path)?.into_mesh()),
        "obj" => obj::read_obj(path),
        other => Err(DataError::new(
            path,
            DataErrorKind::UnknownExtension {
                extension: other.to_string(),
                expected: MESH_EXTENSIONS,
            },
        )),
    }
}

/// The lower-case extension of a path, or "" when it has none.
pub fn extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
}
