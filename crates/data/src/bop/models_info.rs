//! `models/models_info.json`: per object its size and symmetries.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::error::{Result, read_json, write_json};

/// A continuous symmetry: rotation about `axis` through `offset` (mm, model frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContinuousSymmetry {
    pub axis: [f32; 3],
    pub offset: [f32; 3],
}

/// One object's entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelInfo {
    pub diameter: f32,
    pub min_x: f32,
    pub min_y: f32,
    pub min_z: f32,
    pub size_x: f32,
    pub size_y: f32,
    pub size_z: f32,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub symmetries_continuous: Vec<ContinuousSymmetry>,
    /// Row-major 4×4 transforms.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub symmetries_discrete: Vec<[f32; 16]>,
}

impl ModelInfo {
    /// The axis of the first continuous symmetry, if any. Only its direction is used: BOP's
    /// `offset` is any point on the axis, while opde centres its frame on the part itself.
    pub fn continuous_axis(&self) -> Option<Vector3<f32>> {
        self.symmetries_continuous
            .first()
            .map(|s| Vector3::from(s.axis))
    }
}

pub type ModelsInfo = BTreeMap<u32, ModelInfo>;

pub fn read_models_info(path: &Path) -> Result<ModelsInfo> {
    read_json(path)
}

pub fn write_models_info(path: &Path, info: &ModelsInfo) -> Result<()> {
    write_json(path, info)
}

impl ModelInfo {
    /// Size and diameter (largest vertex-to-vertex distance) of a mesh, without symmetries.
    pub fn from_mesh(mesh: &opde_geom::TriMesh) -> Self {
        let b = mesh.bounds().unwrap_or(opde_geom::Bounds {
            min: nalgebra::Point3::origin(),
            max: nalgebra::Point3::origin(),
        });
        let v = &mesh.vertices;
        let mut d2 = 0.0f32;
        for i in 0..v.len() {
            for j in i + 1..v.len() {
                d2 = d2.max((v[i] - v[j]).norm_squared());
            }
        }
        let e = b.extent();
        Self {
            diameter: d2.sqrt(),
            min_x: b.min.x,
            min_y: b.min.y,
            min_z: b.min.z,
            size_x: e.x,
            size_y: e.y,
            size_z: e.z,
            symmetries_continuous: Vec::new(),
            symmetries_discrete: Vec::new(),
        }
    }
}

/// For a BOP model file `…/models/obj_NNNNNN.ply`, the continuous-symmetry axis that the
/// `models_info.json` beside it gives for object NNNNNN; `None` when the name is not a BOP model
/// name, the file is absent, or the object has no continuous symmetry.
pub fn continuous_axis_beside(model_path: &Path) -> Result<Option<Vector3<f32>>> {
    let stem = model_path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("");
    let Some(id) = stem
        .strip_prefix("obj_")
        .and_then(|n| n.parse::<u32>().ok())
    else {
        return Ok(None);
    };
    let info_path = model_path.with_file_name("models_info.json");
    if !info_path.exists() {
        return Ok(None);
    }
    Ok(read_models_info(&info_path)?
        .get(&id)
        .and_then(ModelInfo::continuous_axis))
}
