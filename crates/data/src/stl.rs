//! STL meshes, binary and ascii. Corners shared between triangles are welded on reading.

use std::path::Path;

use nalgebra::Point3;
use opde_geom::TriMesh;

use crate::error::{DataError, Result, read_bytes, write_bytes};

const FORMAT: &str = "STL";

pub fn read_stl(path: &Path) -> Result<TriMesh> {
    parse_stl(path, &read_bytes(path)?)
}

/// Parses STL bytes. A file is binary when its size matches the triangle count in its header
/// (some binary files start with "solid" too); otherwise it must be ascii.
pub fn parse_stl(path: &Path, bytes: &[u8]) -> Result<TriMesh> {
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes(bytes[80..84].try_into().expect("4 bytes")) as usize;
        if bytes.len() == 84 + 50 * n {
            return Ok(binary(bytes, n));
        }
    }
    if bytes.trim_ascii_start().starts_with(b"solid") {
        return ascii(path, bytes);
    }
    if bytes.len() < 84 {
        return Err(DataError::truncated(
            path,
            format!(
                "{} bytes is shorter than a binary STL header (84)",
                bytes.len()
            ),
        ));
    }
    let n = u32::from_le_bytes(bytes[80..84].try_into().expect("4 bytes")) as usize;
    Err(DataError::truncated(
        path,
        format!(
            "the header promises {n} triangles ({} bytes) but the file has {} bytes",
            84 + 50 * n,
            bytes.len()
        ),
    ))
}

fn binary(bytes: &[u8], n: usize) -> TriMesh {
    let mut vertices = Vec::with_capacity(3 * n);
    for rec in bytes[84..].chunks_exact(50) {
        for c in 0..3 {
            let at = 12 + 12 * c;
            let f = |k: usize| {
                f32::from_le_bytes(rec[at + 4 * k..at + 4 * k + 4].try_into().expect("4 bytes"))
            };
            vertices.push(Point3::new(f(0), f(1), f(2)));
        }
    }
    let triangles = (0..n as u32)
        .map(|t| [3 * t, 3 * t + 1, 3 * t + 2])
        .collect();
    TriMesh::new(vertices, triangles).welded()
}

fn ascii(path: &Path, bytes: &[u8]) -> Result<TriMesh> {
    let text = std::str::from_utf8(bytes)
        .map_err(|_| DataError::malformed(path, FORMAT, "ascii STL is not text"))?;
    let mut vertices = Vec::new();
    let (mut facets_closed, mut last) = (0, "");
    for (n, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        let first = words.next();
        if first.is_some() {
            last = line;
        }
        if first == Some("endfacet") {
            facets_closed += 1;
        } else if first == Some("vertex") {
            let c: Vec<f32> = words
                .map(|w| w.parse::<f32>())
                .collect::<Result<_, _>>()
                .map_err(|_| {
                    DataError::malformed(
                        path,
                        FORMAT,
                        format!("line {}: a vertex needs three numbers: {line:?}", n + 1),
                    )
                })?;
            if c.len() != 3 {
                return Err(DataError::malformed(
                    path,
                    FORMAT,
                    format!("line {}: a vertex needs three numbers: {line:?}", n + 1),
                ));
            }
            vertices.push(Point3::new(c[0], c[1], c[2]));
        }
    }
    if vertices.len() % 3 != 0 {
        return Err(DataError::truncated(
            path,
            format!("{} vertices do not make whole triangles", vertices.len()),
        ));
    }
    // A complete ascii STL closes every facet and ends with `endsolid`: a file cut at a facet
    // boundary would otherwise onboard part of a part.
    if !last.trim_start().starts_with("endsolid") || facets_closed != vertices.len() / 3 {
        return Err(DataError::truncated(
            path,
            format!(
                "the ascii STL does not end with a closed facet and an endsolid line ({} triangles read, {facets_closed} closed)",
                vertices.len() / 3
            ),
        ));
    }
    let triangles = (0..(vertices.len() / 3) as u32)
        .map(|t| [3 * t, 3 * t + 1, 3 * t + 2])
        .collect();
    Ok(TriMesh::new(vertices, triangles).welded())
}

/// Writes a binary STL with facet normals.
pub fn write_stl(path: &Path, mesh: &TriMesh) -> Result<()> {
    let mut out = Vec::with_capacity(84 + 50 * mesh.triangles.len());
    let mut header = [b' '; 80];
    header[..18].copy_from_slice(b"written by opde mm");
    out.extend_from_slice(&header);
    out.extend_from_slice(&(mesh.triangles.len() as u32).to_le_bytes());
    for t in 0..mesh.triangles.len() {
        let n = mesh.cross(t).try_normalize(0.0).unwrap_or_default();
        for v in std::iter::once(n).chain(mesh.corners(t).map(|p| p.coords)) {
            for c in [v.x, v.y, v.z] {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        out.extend_from_slice(&[0, 0]);
    }
    write_bytes(path, &out)
}
