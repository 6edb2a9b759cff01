//! What a cloud, depth image or mesh file holds, with a units check (`opde info`).

use std::path::{Path, PathBuf};

use opde_data::mesh_io::extension;
use opde_data::ply::read_ply;
use opde_data::{DataError, DepthOptions, LoadedCloud, read_cloud, read_mesh_unchecked};
use opde_geom::{Bounds, TriMesh};
use serde::Serialize;

use crate::error::Result;

/// Data spanning less than this (in file units) are almost surely metres, not millimetres.
const METRES_SUSPECT_BELOW: f32 = 5.0;

#[derive(Debug, Serialize)]
pub struct BoundsJson {
    pub min_mm: [f32; 3],
    pub max_mm: [f32; 3],
    pub extent_mm: [f32; 3],
}

impl From<Bounds> for BoundsJson {
    fn from(b: Bounds) -> Self {
        Self {
            min_mm: b.min.into(),
            max_mm: b.max.into(),
            extent_mm: b.extent().into(),
        }
    }
}

#[derive(Debug, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Report {
    Cloud {
        file: PathBuf,
        points: usize,
        dropped_invalid: usize,
        organised: Option<[u32; 2]>,
        has_normals: bool,
        unit_normals: Option<bool>,
        bounds: BoundsJson,
        warnings: Vec<String>,
    },
    Mesh {
        file: PathBuf,
        vertices: usize,
        triangles: usize,
        area_mm2: f32,
        watertight: bool,
        bounds: BoundsJson,
        warnings: Vec<String>,
    },
}

fn units_warning(b: &Bounds) -> Option<String> {
    let d = b.diagonal();
    (d < METRES_SUSPECT_BELOW).then(|| {
        format!(
            "the data span only {d:.4} units: opde expects millimetres; if these are metres, scale by 1000"
        )
    })
}

fn mesh_report(file: PathBuf, mesh: &TriMesh) -> Result<Report> {
    let Some(bounds) = mesh.bounds() else {
        return Err(DataError::invalid(&file, "the mesh has no vertices").into());
    };
    // A NaN or infinite vertex makes every size and area meaningless: name it instead.
    if let Some(index) = mesh
        .vertices
        .iter()
        .position(|v| !v.iter().all(|c| c.is_finite()))
    {
        return Err(DataError::invalid(
            &file,
            format!(
                "{} (of {} vertices): the mesh is damaged; re-export it from the CAD tool",
                opde_geom::GeomError::NonFiniteVertex { index },
                mesh.vertices.len()
            ),
        )
        .into());
    }
    let mut warnings: Vec<String> = units_warning(&bounds).into_iter().collect();
    if mesh.triangles.is_empty() {
        warnings.push("the mesh has no triangles".into());
    }
    let watertight = mesh.is_watertight();
    if !watertight && !mesh.triangles.is_empty() {
        warnings.push(
            "the mesh is not watertight (some edges do not join exactly two triangles)".into(),
        );
    }
    Ok(Report::Mesh {
        file,
        vertices: mesh.vertices.len(),
        triangles: mesh.triangles.len(),
        area_mm2: mesh.area(),
        watertight,
        bounds: bounds.into(),
        warnings,
    })
}

fn cloud_report(file: PathBuf, loaded: &LoadedCloud) -> Report {
    let (cloud, dropped, organised) = (&loaded.cloud, loaded.dropped, loaded.organised);
    let bounds = cloud
        .bounds()
        .expect("read_cloud returns a non-empty cloud");
    let mut warnings: Vec<String> = units_warning(&bounds).into_iter().collect();
    let unit_normals = cloud
        .normals
        .as_ref()
        .map(|n| n.iter().all(|v| (v.norm() - 1.0).abs() < 1e-3));
    if unit_normals == Some(false) {
        warnings.push("some normals are not unit length".into());
    }
    if loaded.bad_normals > 0 {
        warnings.push(format!(
            "{} normals are zero or not finite: the file's normals are dropped (predict re-estimates them)",
            loaded.bad_normals
        ));
    }
    // Pixels without depth are normal in a depth image; NaN points in a cloud file are not.
    if dropped > 0 && organised.is_none() {
        warnings.push(format!(
            "{dropped} points without valid coordinates were dropped"
        ));
    }
    Report::Cloud {
        file,
        points: cloud.len(),
        dropped_invalid: dropped,
        organised: organised.map(|(w, h)| [w, h]),
        has_normals: cloud.has_normals(),
        unit_normals,
        bounds: bounds.into(),
        warnings,
    }
}

/// Describes `path`: a mesh (STL, OBJ, a PLY with faces) or a cloud (any other format; a depth
/// image with `depth`'s camera).
pub fn describe(path: &Path, depth: &DepthOptions) -> Result<Report> {
    let file = path.to_path_buf();
    Ok(match extension(path).as_str() {
        "stl" | "obj" => mesh_report(file, &read_mesh_unchecked(path)?)?,
        // A PLY with faces is a mesh, without them a cloud: read it once and decide.
        "ply" => {
            let contents = read_ply(path)?;
            if contents.triangles.is_empty() {
                let loaded = LoadedCloud::from_raw(path, contents.cloud, None)?;
                cloud_report(file, &loaded)
            } else {
                mesh_report(file, &contents.into_mesh())?
            }
        }
        _ => cloud_report(file, &read_cloud(path, depth)?),
    })
}
