//! Built-in parts, usable wherever a mesh is asked for as `builtin:NAME`.

use std::path::Path;

use anyhow::{Result, bail};
use opde_geom::TriMesh;
use opde_geom::mesh::revolve_profile;

pub const PREFIX: &str = "builtin:";

/// Names and one-line descriptions of the built-in parts.
pub const BUILTINS: &[(&str, &str)] = &[(
    "shaft",
    "stepped shaft, 32 mm long, Ø9 mm head and Ø6 mm body (like a Misumi stepped shaft)",
)];

/// A stepped shaft: a Ø9 × 2 mm head, a Ø8 × 0.5 mm step, a Ø6 mm body to 32 mm with a 0.5 mm
/// chamfer at the tip. Revolution-symmetric, reflection-asymmetric (the head marks one end).
fn shaft() -> TriMesh {
    let profile = [
        (0.0, 0.0),
        (4.5, 0.0),
        (4.5, 2.0),
        (4.0, 2.0),
        (4.0, 2.5),
        (3.0, 2.5),
        (3.0, 31.5),
        (2.5, 32.0),
        (0.0, 32.0),
    ];
    revolve_profile(&profile, 64)
}

/// The mesh named by `spec` when it is `builtin:NAME`; `None` for a file path.
pub fn builtin_mesh(spec: &str) -> Result<Option<TriMesh>> {
    let Some(name) = spec.strip_prefix(PREFIX) else {
        return Ok(None);
    };
    match name {
        "shaft" => Ok(Some(shaft())),
        _ => {
            let names: Vec<String> = BUILTINS
                .iter()
                .map(|(n, _)| format!("{PREFIX}{n}"))
                .collect();
            bail!(
                "unknown built-in part {spec:?}; available: {}",
                names.join(", ")
            )
        }
    }
}

/// The name a spec gets by default: the built-in's name or the file's stem.
pub fn default_name(spec: &str) -> String {
    spec.strip_prefix(PREFIX)
        .map(str::to_string)
        .unwrap_or_else(|| {
            Path::new(spec)
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("object")
                .to_string()
        })
}
