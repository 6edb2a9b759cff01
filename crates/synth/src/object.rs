//! A part ready for synthesis: its mesh, spec, shared physics collider and BOP object id.

use opde_data::{AxisSource, ObjectSpec, read_mesh};
use opde_geom::TriMesh;
use opde_geom::mesh::AxisChoice;
use std::path::Path;

use crate::SynthError;
use crate::parts::{BUILTIN_PREFIX, builtin_axis, builtin_part};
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
    /// `source` is `builtin:NAME`, a mesh file in mm, or an object spec (`.json`, from `opde
    /// object`: its frame and keypoints are kept). Built-in parts have their exact axis, the
    /// model z axis through the origin ([`builtin_axis`]), as `opde object builtin:NAME` gives.
    pub fn load(source: &str, obj_id: u32) -> Result<Self, SynthError> {
        if source.to_ascii_lowercase().ends_with(".json") {
            return Self::from_spec(Path::new(source), obj_id);
        }
        let (mesh, name, axis, axis_source) = match source.strip_prefix(BUILTIN_PREFIX) {
            Some(name) => (
                builtin_part(name)?,
                name.to_string(),
                builtin_axis(),
                AxisSource::Builtin,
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

    /// The part of an object spec: its mesh read from the spec's source (as given, else beside
    /// the spec), scaled as the spec says and checked against its hash; the spec kept as it is,
    /// so the frame a user onboarded is the frame the dataset uses.
    pub fn from_spec(path: &Path, obj_id: u32) -> Result<Self, SynthError> {
        let spec = ObjectSpec::read(path)?;
        let source = &spec.mesh.source;
        let mesh = match source.strip_prefix(BUILTIN_PREFIX) {
            Some(name) => builtin_part(name)?,
            None => {
                let given = Path::new(source);
                let beside = path.parent().map(|d| d.join(given));
                let file = match beside {
                    Some(b) if !given.exists() && b.exists() => b,
                    _ => given.to_path_buf(),
                };
                let m = opde_data::read_mesh_unchecked(&file)?;
                if spec.mesh.scale == 1.0 {
                    m
                } else {
                    m.scaled(spec.mesh.scale)
                }
            }
        };
        if opde_data::object_spec::mesh_sha256(&mesh) != spec.mesh.sha256 {
            return Err(SynthError::SpecMismatch {
                spec: path.to_path_buf(),
                source_mesh: source.clone(),
            });
        }
        mesh.validate()?;
        Ok(Self::assemble(mesh, spec, obj_id))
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
        Ok(Self::assemble(mesh, spec, obj_id))
    }

    /// A checked mesh and its spec, with the physics collider about the spec's axis.
    fn assemble(mesh: TriMesh, spec: ObjectSpec, obj_id: u32) -> Self {
        let physics = PhysicsPart::new(&mesh, spec.frame().axis_obj());
        let watertight = mesh.is_watertight();
        Self {
            obj_id,
            mesh,
            spec,
            physics,
            watertight,
        }
    }

    /// The largest extent of the part (mm): the bin must be wider than this.
    pub fn diameter_mm(&self) -> f32 {
        self.mesh.bounds().map_or(0.0, |b| b.diagonal())
    }
}
