//! A part ready for synthesis: its mesh, spec, shared physics collider and BOP object id.

use opde_data::{AxisSource, ObjectSpec, read_mesh};
use opde_geom::TriMesh;
use opde_geom::mesh::AxisChoice;
use opde_geom::nalgebra::Vector3;
use std::path::Path;

use crate::SynthError;
use crate::parts::{BUILTIN_PREFIX, builtin_part};
use crate::physics::PhysicsPart;

pub struct SynthObject {
    pub obj_id: u32,
    pub mesh: TriMesh,
    pub spec: ObjectSpec,
    pub physics: PhysicsPart,
    /// True when every edge joins exactly two triangles.
    pub watertight: bool,
}

impl SynthObject {
    /// `source` is `builtin:NAME` or a mesh file in mm. Built-in parts have their axis along z.
    pub fn load(source: &str, obj_id: u32) -> Result<Self, SynthError> {
        let (mesh, name, axis, axis_source) = match source.strip_prefix(BUILTIN_PREFIX) {
            Some(name) => (
                builtin_part(name)?,
                name.to_string(),
                AxisChoice::Direction(Vector3::z()),
                AxisSource::Given,
            ),
            None => {
                let path = Path::new(source);
                let name = path
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .unwrap_or("object")
                    .to_string();
                (read_mesh(path)?, name, AxisChoice::Auto, AxisSource::Auto)
            }
        };
        Self::from_mesh(mesh, &name, source, axis, axis_source, obj_id)
    }

    pub fn from_mesh(
        mesh: TriMesh,
        name: &str,
        source: &str,
        axis: AxisChoice,
        axis_source: AxisSource,
        obj_id: u32,
    ) -> Result<Self, SynthError> {
        mesh.validate()?;
        let spec = ObjectSpec::from_mesh(
            &mesh,
            name,
            source,
            axis,
            axis_source,
            opde_data::object_spec::DEFAULT_KEYPOINTS,
        )?;
        let physics = PhysicsPart::new(&mesh, spec.frame().axis_obj());
        let watertight = mesh.is_watertight();
        Ok(Self {
            obj_id,
            mesh,
            spec,
            physics,
            watertight,
        })
    }

    /// The largest extent of the part (mm): the bin must be wider than this.
    pub fn diameter_mm(&self) -> f32 {
        self.mesh.bounds().map_or(0.0, |b| b.diagonal())
    }
}
