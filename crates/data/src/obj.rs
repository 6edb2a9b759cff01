//! Wavefront OBJ meshes (geometry only; materials are ignored), through `tobj`.

use std::path::Path;

use nalgebra::Point3;
use opde_geom::TriMesh;

use crate::error::{DataError, Result};

pub fn read_obj(path: &Path) -> Result<TriMesh> {
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
    };
    let (models, _materials) = tobj::load_obj(path, &options).map_err(|e| match e {
        tobj::LoadError::OpenFileFailed | tobj::LoadError::ReadError => {
            DataError::io(path, "read the file", std::io::Error::other(e.to_string()))
        }
        other => DataError::malformed(path, "OBJ", other.to_string()),
    })?;
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for m in models {
        let base = vertices.len() as u32;
        vertices.extend(
            m.mesh
                .positions
                .chunks_exact(3)
                .map(|c| Point3::new(c[0], c[1], c[2])),
        );
        triangles.extend(
            m.mesh
                .indices
                .chunks_exact(3)
                .map(|c| [base + c[0], base + c[1], base + c[2]]),
        );
    }
    Ok(TriMesh::new(vertices, triangles))
}
