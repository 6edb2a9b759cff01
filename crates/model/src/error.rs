use opde_geom::GeomError;
use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    #[error(
        "no scene point lies within {radius_mm:.1} mm of the initial pose's centre ({centre_mm:?} mm): the pose is far from the cloud (wrong pose, wrong camera frame, or a cloud in metres?)"
    )]
    EmptyCrop { centre_mm: [f32; 3], radius_mm: f32 },
    #[error(
        "only {found} scene points lie within {radius_mm:.1} mm of the initial pose's centre; at least {needed} are needed for a distribution"
    )]
    TooFewPoints {
        found: usize,
        needed: usize,
        radius_mm: f32,
    },
    #[error("the scene cloud has no normals: estimate them first (opde-geom add_normals)")]
    NoNormals,
    #[error("{0}")]
    Geometry(#[from] GeomError),
    #[error("invalid model config: {0}")]
    Config(String),
    #[error("{path}: {message}")]
    Checkpoint { path: String, message: String },
    #[error(
        "the model was trained for object {model:?} but is used with {given:?} ({what} differ): use the model made for this part, or train one"
    )]
    WrongObject {
        model: String,
        given: String,
        what: &'static str,
    },
}
