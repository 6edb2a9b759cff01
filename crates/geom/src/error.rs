//! Typed errors of the geometry core. Every variant says what is wrong and what to do.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum GeomError {
    #[error(
        "the point cloud is empty: there is nothing to work on (check the file, the crop or the depth range)"
    )]
    EmptyCloud,
    #[error(
        "all {total} points are NaN or infinite: the cloud holds no valid point (check the sensor's invalid-value convention)"
    )]
    NoFinitePoints { total: usize },
    #[error("normals have {normals} entries but the cloud has {points} points")]
    NormalCountMismatch { points: usize, normals: usize },
    #[error("the mesh has no triangles: an object needs a surface")]
    EmptyMesh,
    #[error("the mesh has zero surface area: every triangle is degenerate")]
    ZeroAreaMesh,
    #[error(
        "triangle {triangle} refers to vertex {index}, but the mesh has only {vertices} vertices"
    )]
    BadTriangleIndex {
        triangle: usize,
        index: u32,
        vertices: usize,
    },
    #[error("vertex {index} is NaN or infinite")]
    NonFiniteVertex { index: usize },
    #[error(
        "the mesh is only {extent_mm:.4} mm across: it looks like it is in metres, not millimetres (scale it by 1000)"
    )]
    MeshLooksLikeMetres { extent_mm: f32 },
    #[error("the grid step {step_deg}° does not divide 360° into a whole number of revolutions")]
    BadGridStep { step_deg: f32 },
    #[error(
        "the grid step {step_deg}° is finer than the 0.1° opde supports (3,600 revolutions): a damaged or mistyped config"
    )]
    GridTooFine { step_deg: f32 },
    #[error("the symmetry axis must be a non-zero, finite direction, got {axis:?}")]
    BadAxis { axis: [f32; 3] },
    #[error("{what} must be positive and finite, got {value}")]
    NotPositive { what: &'static str, value: f32 },
    #[error("{what} must be within {min}..={max}, got {value}")]
    OutOfRange {
        what: &'static str,
        value: usize,
        min: usize,
        max: usize,
    },
    #[error("not a rigid transform: {0}")]
    NotRigid(String),
    #[error(
        "the mesh is {extent_mm:.0} mm across, more than the {limit_mm:.0} mm a part for bin picking can be: check its units (a mesh in µm?) and for stray vertices"
    )]
    MeshTooLarge { extent_mm: f32, limit_mm: f32 },
    #[error("asked for {asked} {what} but only {available} are available")]
    TooFew {
        what: &'static str,
        asked: usize,
        available: usize,
    },
    #[error("evidence settings must have positive, finite distances: {0}")]
    BadEvidenceConfig(String),
    #[error("a stored evidence table is unusable: {0}")]
    BadEvidenceTable(String),
}
