//! Writes the test parts of `docs/results.md` ("Onboarding parts opde has never seen", issues 12
//! and 30) as binary STL files in mm, and checks what each was designed to be:
//!
//! - `pin-key.stl`: a Ø8 × 24 mm pin under a Ø11 mm flange, a 1.6 × 2 × 1 mm key on its side near
//!   the tip: the revolution cue is ≤ 2 mm; the flange tells the ends apart.
//! - `cap-4.stl`: a Ø24 × 8 mm cap, chamfered on top, with four 3 × 3 × 1.5 mm bosses at 90° on
//!   its top face: 4-fold in revolution (the `4-fold` rule), the bosses and chamfer tell top
//!   from bottom.
//! - `spacer.stl`: a Ø14 × 20 mm spacer chamfered alike at both ends with one 3 × 3 × 1.5 mm boss
//!   at mid-height: its two ends look alike (a half-turn about the boss's direction maps it onto
//!   itself), so no reflection may ever be certified; the boss fixes the revolution.
//! - `rib-shaft.stl`: a Ø10 × 20 mm shaft under a Ø14 flange with a 3 × 10 mm rib standing
//!   1.5 mm proud along its side: a revolution cue of 1.5 mm, seen from most sides of a lying
//!   shaft; the flange tells the ends apart.
//! - `hex-nut.stl`: a solid hex "nut", 10 mm across flats and 5 mm thick, chamfered 1 mm on one
//!   side only: 6-fold in revolution, the chamfer tells the faces apart.
//!
//! `cargo run --release -p opde-synth --example test_parts -- DIR` (default docs/test-parts).

use std::path::PathBuf;

use opde_geom::TriMesh;
use opde_geom::mesh::revolve_profile;
use opde_geom::nalgebra::{Point3, Rotation3, Vector3};
use opde_synth::parts::{append, cuboid};

fn pin_key() -> TriMesh {
    let profile = [
        (0.0, 0.0),
        (3.4, 0.0),
        (4.0, 0.6),
        (4.0, 24.0),
        (5.5, 24.0),
        (5.5, 26.5),
        (0.0, 26.5),
    ];
    let mut mesh = revolve_profile(&profile, 64);
    // The key: 1.0 mm proud of the Ø8 body, 1.6 mm wide, 2 mm long, 3 mm above the tip.
    append(
        &mut mesh,
        &cuboid(Point3::new(3.7, -0.8, 3.0), Point3::new(5.0, 0.8, 5.0)),
    );
    mesh
}

fn cap_4() -> TriMesh {
    let profile = [
        (0.0, 0.0),
        (12.0, 0.0),
        (12.0, 6.5),
        (10.5, 8.0),
        (0.0, 8.0),
    ];
    let mut mesh = revolve_profile(&profile, 64);
    for (x, y) in [(7.0, 0.0), (0.0, 7.0), (-7.0, 0.0), (0.0, -7.0)] {
        append(
            &mut mesh,
            &cuboid(
                Point3::new(x - 1.5, y - 1.5, 7.9),
                Point3::new(x + 1.5, y + 1.5, 9.5),
            ),
        );
    }
    mesh
}

fn spacer() -> TriMesh {
    let profile = [
        (0.0, 0.0),
        (6.0, 0.0),
        (7.0, 1.0),
        (7.0, 19.0),
        (6.0, 20.0),
        (0.0, 20.0),
    ];
    let mut mesh = revolve_profile(&profile, 64);
    append(
        &mut mesh,
        &cuboid(Point3::new(6.8, -1.5, 8.5), Point3::new(8.5, 1.5, 11.5)),
    );
    mesh
}

fn rib_shaft() -> TriMesh {
    let profile = [
        (0.0, 0.0),
        (4.5, 0.0),
        (5.0, 0.5),
        (5.0, 20.0),
        (7.0, 20.0),
        (7.0, 23.0),
        (0.0, 23.0),
    ];
    let mut mesh = revolve_profile(&profile, 64);
    // The rib: 1.5 mm proud of the Ø10 body, 3 mm wide, 10 mm long, 4 mm above the tip.
    append(
        &mut mesh,
        &cuboid(Point3::new(4.8, -1.5, 4.0), Point3::new(6.5, 1.5, 14.0)),
    );
    mesh
}

fn hex_nut() -> TriMesh {
    // Six segments make the hexagon (corners at 5.77 mm: 10 mm across flats); the chamfer is on
    // the top face only.
    let profile = [
        (0.0, 0.0),
        (5.774, 0.0),
        (5.774, 4.0),
        (4.62, 5.0),
        (0.0, 5.0),
    ];
    revolve_profile(&profile, 6)
}

/// The largest distance from `mesh`'s vertices to the nearest vertex of `other`.
fn vertex_distance(mesh: &TriMesh, other: &TriMesh) -> f32 {
    mesh.vertices
        .iter()
        .map(|p| {
            other
                .vertices
                .iter()
                .map(|q| (p - q).norm())
                .fold(f32::INFINITY, f32::min)
        })
        .fold(0.0, f32::max)
}

fn transformed(mesh: &TriMesh, f: impl Fn(&Point3<f32>) -> Point3<f32>) -> TriMesh {
    TriMesh::new(
        mesh.vertices.iter().map(f).collect(),
        mesh.triangles.clone(),
    )
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args()
        .nth(1)
        .map_or_else(|| PathBuf::from("docs/test-parts"), PathBuf::from);
    std::fs::create_dir_all(&dir)?;
    let parts = [
        ("pin-key", pin_key()),
        ("cap-4", cap_4()),
        ("spacer", spacer()),
        ("rib-shaft", rib_shaft()),
        ("hex-nut", hex_nut()),
    ];
    for (name, mesh) in &parts {
        mesh.validate()?;
        assert!(mesh.is_watertight(), "{name} must be closed");
        let path = dir.join(format!("{name}.stl"));
        opde_data::stl::write_stl(&path, mesh)?;
        println!("{}: {} triangles", path.display(), mesh.triangles.len());
    }
    // What each was designed to be, checked on the meshes themselves.
    let [(_, pin), (_, cap), (_, spacer), (_, rib), (_, nut)] = &parts;
    let quarter = Rotation3::from_axis_angle(&Vector3::z_axis(), std::f32::consts::FRAC_PI_2);
    let cap_turned = transformed(cap, |p| quarter * p);
    assert!(
        vertex_distance(&cap_turned, cap) < 1e-3,
        "cap-4 must map onto itself under a quarter turn"
    );
    // A half-turn about the boss's direction (x) through mid-height maps the spacer onto itself.
    let flipped = transformed(spacer, |p| Point3::new(p.x, -p.y, 20.0 - p.z));
    assert!(
        vertex_distance(&flipped, spacer) < 1e-3,
        "the spacer's two ends must look alike"
    );
    let pin_flipped = transformed(pin, |p| Point3::new(p.x, -p.y, 26.5 - p.z));
    assert!(
        vertex_distance(&pin_flipped, pin) > 1.0,
        "the pin's ends must differ"
    );
    let sixth = Rotation3::from_axis_angle(&Vector3::z_axis(), std::f32::consts::FRAC_PI_3);
    assert!(
        vertex_distance(&transformed(nut, |p| sixth * p), nut) < 1e-3,
        "hex-nut must map onto itself under a sixth of a turn"
    );
    let nut_flipped = transformed(nut, |p| Point3::new(p.x, -p.y, 5.0 - p.z));
    assert!(
        vertex_distance(&nut_flipped, nut) > 0.5,
        "the nut's faces must differ"
    );
    let rib_flipped = transformed(rib, |p| Point3::new(p.x, -p.y, 23.0 - p.z));
    assert!(
        vertex_distance(&rib_flipped, rib) > 1.0,
        "the rib shaft's ends must differ"
    );
    println!(
        "checked: cap-4 is 4-fold, hex-nut 6-fold, the spacer's ends alike, the pin's, the rib shaft's and the nut's ends different"
    );
    Ok(())
}
