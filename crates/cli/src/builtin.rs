//! `builtin:NAME` parts, usable wherever a mesh is asked for (the meshes live in opde-synth).

use std::path::{Path, PathBuf};

use anyhow::Result;
use opde_geom::TriMesh;
use opde_synth::parts::{BUILTIN_PREFIX, builtin_part};

/// The mesh named by `spec` when it is `builtin:NAME`; `None` for a file path.
pub fn builtin_mesh(spec: &str) -> Result<Option<TriMesh>> {
    match spec.strip_prefix(BUILTIN_PREFIX) {
        Some(name) => Ok(Some(builtin_part(name)?)),
        None => Ok(None),
    }
}

/// The name a spec gets by default: the built-in's name or the file's stem.
pub fn default_name(spec: &str) -> String {
    spec.strip_prefix(BUILTIN_PREFIX)
        .map(str::to_string)
        .unwrap_or_else(|| {
            Path::new(spec)
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("object")
                .to_string()
        })
}

/// The shipped model of a built-in part: `models/NAME` in the working directory, else in this
/// source tree.
pub fn shipped_model(name: &str) -> PathBuf {
    let local = Path::new("models").join(name);
    if local.join("model.json").exists() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models")
        .join(name)
}
