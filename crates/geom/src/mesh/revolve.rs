//! Surfaces of revolution: the building block of the built-in parts.

use nalgebra::Point3;

use super::TriMesh;

/// Revolves a profile of `(radius, z)` pairs (mm, in order along the part) about the z axis in
/// `segments` steps, giving a closed, outward-facing mesh. Ends whose radius is above zero are
/// closed with a flat cap.
pub fn revolve_profile(profile: &[(f32, f32)], segments: u32) -> TriMesh {
    let seg = segments.max(3);
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    let ring = |vertices: &mut Vec<Point3<f32>>, r: f32, z: f32| {
        let start = vertices.len() as u32;
        for s in 0..seg {
            let phi = s as f32 / seg as f32 * std::f32::consts::TAU;
            // Exact zeros on the axis, so that welding joins the ring into one vertex.
            let (x, y) = if r == 0.0 {
                (0.0, 0.0)
            } else {
                (r * phi.cos(), r * phi.sin())
            };
            vertices.push(Point3::new(x, y, z));
        }
        start
    };
    let rings: Vec<u32> = profile
        .iter()
        .map(|&(r, z)| ring(&mut vertices, r, z))
        .collect();
    // The profile runs along +z when its last z exceeds its first; winding follows from that.
    let upward = profile.last().map(|l| l.1) >= profile.first().map(|f| f.1);
    for w in rings.windows(2) {
        let (a, b) = (w[0], w[1]);
        for s in 0..seg {
            let s1 = (s + 1) % seg;
            let (p, q, r, t) = (a + s, a + s1, b + s1, b + s);
            if upward {
                triangles.push([p, q, r]);
                triangles.push([p, r, t]);
            } else {
                triangles.push([p, r, q]);
                triangles.push([p, t, r]);
            }
        }
    }
    let mut cap = |ring_start: u32, z: f32, facing_down: bool| {
        let centre = vertices.len() as u32;
        vertices.push(Point3::new(0.0, 0.0, z));
        for s in 0..seg {
            let (i, j) = (ring_start + s, ring_start + (s + 1) % seg);
            triangles.push(if facing_down {
                [centre, j, i]
            } else {
                [centre, i, j]
            });
        }
    };
    if let (Some(&(r0, z0)), Some(&(r1, z1))) = (profile.first(), profile.last()) {
        if r0 > 0.0 {
            cap(rings[0], z0, upward);
        }
        if r1 > 0.0 {
            cap(*rings.last().expect("non-empty"), z1, !upward);
        }
    }
    // Degenerate (zero-area) triangles at radius 0 are harmless; drop them to keep the mesh clean.
    let mesh = TriMesh::new(vertices, triangles);
    let keep = (0..mesh.triangles.len())
        .filter(|&t| mesh.triangle_area(t) > 0.0)
        .map(|t| mesh.triangles[t])
        .collect();
    TriMesh::new(mesh.vertices, keep)
}
