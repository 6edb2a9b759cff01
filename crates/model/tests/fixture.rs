//! The test part shared by the model's tests and benchmarks: a stepped shaft (Ø10 × 3 mm head,
//! Ø6 body, 30 mm long) and clouds of its posed surface.

use opde_data::{AxisSource, ObjectSpec};
use opde_geom::mesh::{AxisChoice, revolve_profile, sample_surface};
use opde_geom::{PointCloud, Pose, TriMesh};

pub fn stepped_shaft() -> TriMesh {
    let profile = [
        (0.0, 0.0),
        (5.0, 0.0),
        (5.0, 3.0),
        (3.0, 3.0),
        (3.0, 30.0),
        (0.0, 30.0),
    ];
    revolve_profile(&profile, 48)
}

/// The spec of a mesh with an automatically found axis and 32 keypoints.
pub fn spec_of(mesh: &TriMesh) -> ObjectSpec {
    ObjectSpec::from_mesh(
        mesh,
        "shaft",
        "test",
        AxisChoice::Auto,
        AxisSource::Auto,
        32,
    )
    .expect("valid mesh")
}

/// `n` seeded samples of the whole surface seen through `cam_from_obj`, with outward normals.
pub fn seen_by(mesh: &TriMesh, cam_from_obj: &Pose, n: usize, seed: u64) -> PointCloud {
    let s = sample_surface(mesh, n, seed).expect("has area");
    PointCloud::with_normals(
        s.points.iter().map(|p| cam_from_obj * p).collect(),
        s.normals
            .iter()
            .map(|v| cam_from_obj.rotation * v)
            .collect(),
    )
    .expect("matching")
}
