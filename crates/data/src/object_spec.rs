//! `ObjectSpec`: everything opde knows about a part, saved as JSON (`object.json`) and checked
//! on load. A model stores the spec it was trained for, so it can never silently serve another part.

use std::path::Path;

use nalgebra::Point3;
use opde_geom::mesh::MAX_PART_DIAGONAL_MM;
use opde_geom::mesh::{AxisChoice, SymmetryResiduals, analyse_mesh, cue_keypoints};
use opde_geom::pose::{pose_from_matrix, pose_to_matrix};
use opde_geom::{GeomError, SymmetryFrame, TriMesh};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::error::{DataError, Result, read_json, write_json};

pub const OBJECT_FORMAT: &str = "opde-object/1";
pub const DEFAULT_KEYPOINTS: usize = 32;
/// The most keypoints a spec may hold: every candidate scores each, so 720 × this rows.
pub const MAX_KEYPOINTS: usize = 1_024;
/// Seed of the surface samples behind keypoints and residuals (fixed: a spec is reproducible).
const ANALYSIS_SEED: u64 = 0x6f70_6465;

/// Where the symmetry axis came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AxisSource {
    /// Principal axis of the surface inertia.
    Auto,
    /// Given by the user.
    Given,
    /// A BOP `symmetries_continuous` axis.
    Bop,
    /// Known by construction: a built-in part, revolved about its model z axis through the
    /// origin (exact, whatever its cue does to the surface centroid).
    Builtin,
}

/// The mesh a spec was made from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeshRef {
    /// A file path, or `builtin:NAME`.
    pub source: String,
    /// SHA-256 of the triangle corners as little-endian f32, in triangle order.
    pub sha256: String,
    pub vertices: usize,
    pub triangles: usize,
    /// Millimetres per unit of the source file (`opde object --scale`); the hash is of the
    /// scaled mesh.
    #[serde(default = "unit_scale", skip_serializing_if = "is_unit_scale")]
    pub scale: f32,
}

fn unit_scale() -> f32 {
    1.0
}

fn is_unit_scale(s: &f32) -> bool {
    *s == 1.0
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectSpec {
    pub format: String,
    pub name: String,
    pub units: String,
    pub mesh: MeshRef,
    /// Row-major 4×4; z is the revolution axis, the origin the middle of the part on it.
    pub obj_from_sym: [[f32; 4]; 4],
    pub axis_source: AxisSource,
    /// Largest distance of the mesh from the symmetry-frame origin (mm).
    pub radius_mm: f32,
    /// Extent along the axis in the symmetry frame, [min z, max z] (mm).
    pub axis_extent_mm: [f32; 2],
    /// Largest distance of the mesh from the axis (mm).
    pub axis_radius_mm: f32,
    /// Object-frame bounds of the mesh, [[min x, y, z], [max x, y, z]] (mm).
    pub bounds_mm: [[f32; 3]; 2],
    pub residuals: SymmetryResiduals,
    /// Farthest-point-sampled keypoints, object frame (mm): spread over the surface, the last
    /// `cue_keypoints` of them on the revolution cue.
    pub keypoints_obj: Vec<[f32; 3]>,
    /// How many keypoints were placed on the revolution cue (`opde object --cue-keypoints`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub cue_keypoints: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// SHA-256 of a mesh's triangle corners (independent of file format and vertex sharing).
pub fn mesh_sha256(mesh: &TriMesh) -> String {
    let mut h = Sha256::new();
    for t in 0..mesh.triangles.len() {
        for p in mesh.corners(t) {
            for c in [p.x, p.y, p.z] {
                h.update(c.to_le_bytes());
            }
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

impl ObjectSpec {
    /// The flip twin's revolution (degrees) of a part whose ends look alike
    /// (`opde_geom::mesh::FlipTwin::ends_alike`); `None` when they differ or a spec made before
    /// the flip test does not say.
    pub fn ends_twin_deg(&self) -> Option<f32> {
        self.residuals
            .twin
            .filter(|t| t.ends_alike())
            .map(|t| t.revolution_deg)
    }

    /// Analyses a mesh (mm) and builds its spec.
    pub fn from_mesh(
        mesh: &TriMesh,
        name: &str,
        source: &str,
        axis: AxisChoice,
        axis_source: AxisSource,
        keypoints: usize,
    ) -> Result<Self, GeomError> {
        if !(1..=MAX_KEYPOINTS).contains(&keypoints) {
            return Err(GeomError::OutOfRange {
                what: "the number of keypoints",
                value: keypoints,
                min: 1,
                max: MAX_KEYPOINTS,
            });
        }
        let a = analyse_mesh(mesh, axis, keypoints, ANALYSIS_SEED)?;
        let b = mesh.bounds().ok_or(GeomError::EmptyMesh)?;
        Ok(Self {
            format: OBJECT_FORMAT.to_string(),
            name: name.to_string(),
            units: "mm".to_string(),
            mesh: MeshRef {
                source: source.to_string(),
                sha256: mesh_sha256(mesh),
                vertices: mesh.vertices.len(),
                triangles: mesh.triangles.len(),
                scale: 1.0,
            },
            obj_from_sym: pose_to_matrix(&a.frame.obj_from_sym()),
            axis_source,
            radius_mm: a.radius_mm,
            axis_extent_mm: [a.axis_extent_mm.0, a.axis_extent_mm.1],
            axis_radius_mm: a.axis_radius_mm,
            bounds_mm: [b.min.into(), b.max.into()],
            residuals: a.residuals,
            keypoints_obj: a.keypoints_obj.iter().map(|p| [p.x, p.y, p.z]).collect(),
            cue_keypoints: 0,
        })
    }

    /// The same spec with its keypoints redrawn so that `on_cue` of them lie on the revolution
    /// cue ([`cue_keypoints`]); the count stays. `mesh` is the mesh the spec was made from.
    pub fn with_cue_keypoints(mut self, mesh: &TriMesh, on_cue: usize) -> Result<Self, GeomError> {
        let total = self.keypoints_obj.len();
        let (k, placed) = cue_keypoints(mesh, &self.frame(), total, on_cue, ANALYSIS_SEED)?;
        self.keypoints_obj = k.iter().map(|p| [p.x, p.y, p.z]).collect();
        self.cue_keypoints = placed;
        Ok(self)
    }

    /// The symmetry frame. Every way a spec enters opde checks it ([`ObjectSpec::validate`]:
    /// `read`, a model folder's load, a dataset's `opde_objects.json`), so this holds for any
    /// spec opde uses; an unchecked, non-rigid one gives the identity.
    pub fn frame(&self) -> SymmetryFrame {
        SymmetryFrame::from_obj_from_sym(pose_from_matrix(&self.obj_from_sym).unwrap_or_default())
    }

    pub fn keypoints(&self) -> Vec<Point3<f32>> {
        self.keypoints_obj
            .iter()
            .map(|k| Point3::from(*k))
            .collect()
    }

    pub fn read(path: &Path) -> Result<Self> {
        let spec: Self = read_json(path)?;
        spec.validate().map_err(|m| DataError::invalid(path, m))?;
        Ok(spec)
    }

    pub fn write(&self, path: &Path) -> Result<()> {
        write_json(path, self)
    }

    /// What must hold for a spec to be usable.
    pub fn validate(&self) -> Result<(), String> {
        if self.format != OBJECT_FORMAT {
            return Err(format!(
                "format is {:?}; this opde reads {OBJECT_FORMAT:?}",
                self.format
            ));
        }
        if self.units != "mm" {
            return Err(format!(
                "units are {:?}; opde works in \"mm\" (re-create the spec from a mesh in mm)",
                self.units
            ));
        }
        if let Err(e) = pose_from_matrix(&self.obj_from_sym) {
            return Err(format!(
                "obj_from_sym is {e} (it must be an orthonormal rotation with det +1, finite, last row 0 0 0 1)"
            ));
        }
        let max_radius = MAX_PART_DIAGONAL_MM / 2.0;
        if !(self.radius_mm > 0.0 && self.radius_mm <= max_radius) {
            return Err(format!(
                "radius_mm must be positive and at most {max_radius} mm, got {} (re-create the spec with opde object)",
                self.radius_mm
            ));
        }
        if self.keypoints_obj.is_empty()
            || self.keypoints_obj.len() > MAX_KEYPOINTS
            || self.keypoints_obj.iter().flatten().any(|v| !v.is_finite())
        {
            return Err(format!(
                "keypoints_obj must be a list of 1 to {MAX_KEYPOINTS} finite [x, y, z], got {}",
                self.keypoints_obj.len()
            ));
        }
        if self.cue_keypoints > self.keypoints_obj.len() {
            return Err(format!(
                "cue_keypoints ({}) is more than the {} keypoints",
                self.cue_keypoints,
                self.keypoints_obj.len()
            ));
        }
        Ok(())
    }
}
