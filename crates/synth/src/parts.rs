//! The built-in benchmark parts, generated as closed, outward-facing triangle meshes in mm,
//! modelled on the paper's two objects (Fig. 5):
//!
//! - `object-1`: a screw-like part — a Ø6 × 26 mm body under a Ø10 × 4 mm head, so the head makes
//!   reflection easy; the only revolution cue is a small tack (1.2 × 1.2 × 0.8 mm) on the far end.
//! - `object-2`: a Ø20 × 14 mm cylinder whose one end holds a single 5 × 5 × 2.5 mm square recess,
//!   4.5 mm off the axis: the only cue for both reflection and revolution, so when it faces away
//!   the reflection is ambiguous.
//! - `shaft`: a stepped shaft like the real Misumi part (no cue: revolution-symmetric).
//!
//! Every part's axis is its model z axis through the origin ([`builtin_axis`]).

use nalgebra::{Point3, Vector3};
use opde_geom::TriMesh;
use opde_geom::mesh::{AxisChoice, revolve_profile};

use crate::SynthError;

/// The built-in parts: name and one line about each.
pub const BUILTIN_PARTS: &[(&str, &str)] = &[
    (
        "object-1",
        "screw-like: Ø10 head on a Ø6 × 26 mm body, a 0.8 mm tack on the far end as the revolution cue",
    ),
    (
        "object-2",
        "Ø20 × 14 mm cylinder with one 5 × 5 × 2.5 mm square recess on one end: the only cue",
    ),
    (
        "shaft",
        "stepped shaft, 32 mm, Ø9 head and Ø6 body (like the real Misumi shaft): no cue",
    ),
];

pub const BUILTIN_PREFIX: &str = "builtin:";

/// The exact symmetry axis of every built-in part: each is revolved about its model z axis
/// through the origin, so the spec takes that line rather than one through the surface centroid
/// (which object-2's recess moves 0.15 mm off the axis).
pub fn builtin_axis() -> AxisChoice {
    AxisChoice::Line {
        point: Point3::origin(),
        direction: Vector3::z(),
    }
}

/// The mesh of a built-in part by its name (without the `builtin:` prefix).
pub fn builtin_part(name: &str) -> Result<TriMesh, SynthError> {
    match name {
        "object-1" => Ok(object_1()),
        "object-2" => Ok(object_2()),
        "shaft" => Ok(shaft()),
        other => Err(SynthError::UnknownBuiltin(format!(
            "{BUILTIN_PREFIX}{other}"
        ))),
    }
}

/// Segments around the circumference of the round parts.
const SEGMENTS: u32 = 64;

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
    revolve_profile(&profile, SEGMENTS)
}

/// The tack of object-1: where it sits on the far-end face (z = 0), its size and height.
pub const OBJECT_1_TACK_CENTRE: [f32; 2] = [1.8, 0.0];
const TACK_HALF: f32 = 0.6;
const TACK_HEIGHT: f32 = 0.8;

fn object_1() -> TriMesh {
    // The far end (tip) at z = 0 with a small chamfer, the head at the top (z = 26 … 30).
    let profile = [
        (0.0, 0.0),
        (2.6, 0.0),
        (3.0, 0.4),
        (3.0, 26.0),
        (5.0, 26.0),
        (5.0, 29.4),
        (4.4, 30.0),
        (0.0, 30.0),
    ];
    let mut mesh = revolve_profile(&profile, SEGMENTS);
    let [cx, cy] = OBJECT_1_TACK_CENTRE;
    let tack = cuboid(
        Point3::new(cx - TACK_HALF, cy - TACK_HALF, -TACK_HEIGHT),
        Point3::new(cx + TACK_HALF, cy + TACK_HALF, 0.0),
    );
    append(&mut mesh, &tack);
    mesh
}

/// Object-2's recess: its centre's distance from the axis, half side and depth.
pub const OBJECT_2_RECESS_OFFSET: f32 = 4.5;
const RECESS_HALF: f32 = 2.5;
const RECESS_DEPTH: f32 = 2.5;
const OBJECT_2_RADIUS: f32 = 10.0;
const OBJECT_2_HEIGHT: f32 = 14.0;

/// A cylinder from z = 0 to z = H with a square recess in its top face. Both end faces and the
/// recess share one set of rays from the recess centre, so the mesh is watertight: each ray meets
/// the square's boundary and then the circle.
fn object_2() -> TriMesh {
    let (r, h, d) = (OBJECT_2_RADIUS, OBJECT_2_HEIGHT, RECESS_DEPTH);
    let c = Vector3::new(OBJECT_2_RECESS_OFFSET, 0.0, 0.0);
    let rays = 64usize; // a multiple of 8, so the square's corners (at 45°·k) are on rays
    let mut square = Vec::with_capacity(rays);
    let mut circle = Vec::with_capacity(rays);
    for i in 0..rays {
        let th = i as f32 / rays as f32 * std::f32::consts::TAU;
        let dir = Vector3::new(th.cos(), th.sin(), 0.0);
        let t_sq = RECESS_HALF / dir.x.abs().max(dir.y.abs());
        square.push(c + dir * t_sq);
        let b = c.dot(&dir);
        let t_c = -b + (b * b - c.norm_squared() + r * r).sqrt();
        circle.push(c + dir * t_c);
    }
    let mut b = MeshBuilder::default();
    let at = |v: &Vector3<f32>, z: f32| Point3::new(v.x, v.y, z);
    let centre_axis = Point3::new(0.0, 0.0, 0.0);
    for i in 0..rays {
        let j = (i + 1) % rays;
        // Side wall.
        let out = (circle[i] + circle[j]).normalize();
        b.quad(
            [
                at(&circle[i], 0.0),
                at(&circle[j], 0.0),
                at(&circle[j], h),
                at(&circle[i], h),
            ],
            out,
        );
        // Bottom face: a fan from the axis.
        b.tri(
            [centre_axis, at(&circle[i], 0.0), at(&circle[j], 0.0)],
            -Vector3::z(),
        );
        // Top face: the ring between the square and the circle.
        b.quad(
            [
                at(&square[i], h),
                at(&square[j], h),
                at(&circle[j], h),
                at(&circle[i], h),
            ],
            Vector3::z(),
        );
        // Recess wall: faces the recess centre.
        let inward = -((square[i] + square[j]) * 0.5 - c);
        b.quad(
            [
                at(&square[i], h),
                at(&square[j], h),
                at(&square[j], h - d),
                at(&square[i], h - d),
            ],
            inward,
        );
        // Recess floor: a fan from the recess centre, facing up.
        b.tri(
            [at(&c, h - d), at(&square[i], h - d), at(&square[j], h - d)],
            Vector3::z(),
        );
    }
    b.finish()
}

/// An axis-aligned box as a closed mesh.
pub fn cuboid(lo: Point3<f32>, hi: Point3<f32>) -> TriMesh {
    let mut b = MeshBuilder::default();
    let p = |x: bool, y: bool, z: bool| {
        Point3::new(
            if x { hi.x } else { lo.x },
            if y { hi.y } else { lo.y },
            if z { hi.z } else { lo.z },
        )
    };
    for axis in 0..3 {
        for side in [false, true] {
            let n = Vector3::ith(axis, if side { 1.0 } else { -1.0 });
            let corner = |a: bool, b2: bool| match axis {
                0 => p(side, a, b2),
                1 => p(a, side, b2),
                _ => p(a, b2, side),
            };
            b.quad(
                [
                    corner(false, false),
                    corner(true, false),
                    corner(true, true),
                    corner(false, true),
                ],
                n,
            );
        }
    }
    b.finish()
}

/// Adds `other`'s triangles to `mesh` (two closed meshes stay closed: every edge still joins two
/// triangles).
pub fn append(mesh: &mut TriMesh, other: &TriMesh) {
    let base = mesh.vertices.len() as u32;
    mesh.vertices.extend_from_slice(&other.vertices);
    mesh.triangles
        .extend(other.triangles.iter().map(|t| t.map(|i| i + base)));
}

/// Builds a mesh from triangles and quads, each wound to face a given outward direction.
#[derive(Default)]
struct MeshBuilder {
    vertices: Vec<Point3<f32>>,
    triangles: Vec<[u32; 3]>,
    index: std::collections::HashMap<[u32; 3], u32>,
}

impl MeshBuilder {
    fn vertex(&mut self, p: Point3<f32>) -> u32 {
        // Coordinates are rounded to 1e-5 mm so the same point computed twice is shared.
        let key = [p.x, p.y, p.z].map(|c| ((c * 1e5).round() as i32) as u32);
        *self.index.entry(key).or_insert_with(|| {
            self.vertices.push(p);
            (self.vertices.len() - 1) as u32
        })
    }

    fn tri(&mut self, [a, b, c]: [Point3<f32>; 3], outward: Vector3<f32>) {
        let n = (b - a).cross(&(c - a));
        if n.norm() <= 1e-9 {
            return;
        }
        let (ia, ib, ic) = (self.vertex(a), self.vertex(b), self.vertex(c));
        if ia == ib || ib == ic || ia == ic {
            return;
        }
        self.triangles.push(if n.dot(&outward) >= 0.0 {
            [ia, ib, ic]
        } else {
            [ia, ic, ib]
        });
    }

    fn quad(&mut self, [a, b, c, d]: [Point3<f32>; 4], outward: Vector3<f32>) {
        self.tri([a, b, c], outward);
        self.tri([a, c, d], outward);
    }

    fn finish(self) -> TriMesh {
        TriMesh::new(self.vertices, self.triangles)
    }
}
