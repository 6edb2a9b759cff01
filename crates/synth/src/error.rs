//! Typed errors of the synthetic-data generator.

use std::path::PathBuf;

use opde_data::DataError;
use opde_geom::GeomError;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum SynthError {
    #[error("{0}")]
    Data(#[from] DataError),
    #[error("{0}")]
    Geometry(#[from] GeomError),
    #[error(
        "unknown built-in part {0:?}; available: builtin:object-1, builtin:object-2, builtin:shaft"
    )]
    UnknownBuiltin(String),
    #[error(
        "the part ({diameter_mm:.1} mm across) does not fit the bin's {inner_mm:.1} mm interior: use a larger --bin"
    )]
    PartTooLarge { diameter_mm: f32, inner_mm: f32 },
    #[error("{what} must be at least {min}, got {got}")]
    TooFew {
        what: &'static str,
        min: usize,
        got: usize,
    },
    #[error("{what} must be at most {max}, got {got}")]
    TooMany {
        what: &'static str,
        max: usize,
        got: usize,
    },
    #[error("the instance range {lo}..{hi} is empty: the lower bound must not exceed the upper")]
    BadRange { lo: usize, hi: usize },
    #[error("{what} must be within {range}, got {got}")]
    OutOfRange {
        what: &'static str,
        range: &'static str,
        got: f32,
    },
    #[error("cannot write to the output folder {}: {source}", path.display())]
    Unwritable {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("the output folder {} already holds a dataset: pick an empty folder or remove it", .0.display())]
    OutputNotEmpty(PathBuf),
    #[error(
        "{}: its mesh {source_mesh:?} is not the mesh the spec was made from (the hashes differ): the file changed, or moved (a relative path is read from the current folder, then beside the spec); rerun opde object on the part's mesh", spec.display()
    )]
    SpecMismatch { spec: PathBuf, source_mesh: String },
    #[error("scene {scene}: the physics did not settle: {detail}")]
    Unsettled { scene: u32, detail: String },
}
