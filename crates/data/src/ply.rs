//! PLY (ascii, binary little and big endian): point clouds with optional normals, and meshes.
//!
//! Only `vertex` (x y z, optional nx ny nz) and `face` (vertex_indices) are interpreted; any
//! other element or property is skipped. Polygons are triangulated as fans.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Point3, Vector3};
use opde_geom::{PointCloud, TriMesh};

use crate::error::{DataError, Result, read_bytes, write_bytes};
use crate::scalar::Scalar;

const FORMAT: &str = "PLY";
const MAX_HEADER: usize = 1 << 16;

/// What a PLY file holds: its vertices (with normals when present) and its faces as triangles.
#[derive(Debug, Clone, PartialEq)]
pub struct PlyContents {
    pub cloud: PointCloud,
    pub triangles: Vec<[u32; 3]>,
}

impl PlyContents {
    pub fn into_mesh(self) -> TriMesh {
        TriMesh::new(self.cloud.points, self.triangles)
    }
}

/// How to encode a PLY file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlyEncoding {
    Ascii,
    #[default]
    BinaryLittleEndian,
    BinaryBigEndian,
}

#[derive(Debug, Clone)]
enum Property {
    Scalar {
        name: String,
        ty: Scalar,
    },
    List {
        name: String,
        count: Scalar,
        item: Scalar,
    },
}

impl Property {
    fn name(&self) -> &str {
        match self {
            Property::Scalar { name, .. } | Property::List { name, .. } => name,
        }
    }
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

struct Header {
    encoding: PlyEncoding,
    elements: Vec<Element>,
    body_start: usize,
}

/// Reads a PLY file.
pub fn read_ply(path: &Path) -> Result<PlyContents> {
    parse_ply(path, &read_bytes(path)?)
}

/// Parses PLY bytes; `path` is used in errors only.
pub fn parse_ply(path: &Path, bytes: &[u8]) -> Result<PlyContents> {
    let header = parse_header(path, bytes)?;
    let body = &bytes[header.body_start..];
    match header.encoding {
        PlyEncoding::Ascii => read_ascii_body(path, &header, body),
        PlyEncoding::BinaryLittleEndian => read_binary_body(path, &header, body, false),
        PlyEncoding::BinaryBigEndian => read_binary_body(path, &header, body, true),
    }
}

fn scalar_type(name: &str) -> Option<Scalar> {
    Some(match name {
        "char" | "int8" => Scalar::I8,
        "uchar" | "uint8" => Scalar::U8,
        "short" | "int16" => Scalar::I16,
        "ushort" | "uint16" => Scalar::U16,
        "int" | "int32" => Scalar::I32,
        "uint" | "uint32" => Scalar::U32,
        "float" | "float32" => Scalar::F32,
        "double" | "float64" => Scalar::F64,
        _ => return None,
    })
}

fn parse_header(path: &Path, bytes: &[u8]) -> Result<Header> {
    let bad = |m: String| DataError::malformed(path, FORMAT, m);
    if !bytes.starts_with(b"ply") {
        return Err(bad("the file does not start with \"ply\"".into()));
    }
    let marker = b"end_header";
    let end = bytes
        .windows(marker.len())
        .take(MAX_HEADER)
        .position(|w| w == marker)
        .ok_or_else(|| bad("no end_header line in the first 64 KiB".into()))?;
    let mut body_start = end + marker.len();
    // The header ends with a newline (\n, or \r\n from some writers).
    if bytes.get(body_start) == Some(&b'\r') {
        body_start += 1;
    }
    if bytes.get(body_start) == Some(&b'\n') {
        body_start += 1;
    }
    let text =
        std::str::from_utf8(&bytes[..end]).map_err(|_| bad("the header is not text".into()))?;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    for (n, line) in text.lines().enumerate().skip(1) {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            [] | ["comment", ..] | ["obj_info", ..] => {}
            ["format", f, _version] => {
                encoding = Some(match *f {
                    "ascii" => PlyEncoding::Ascii,
                    "binary_little_endian" => PlyEncoding::BinaryLittleEndian,
                    "binary_big_endian" => PlyEncoding::BinaryBigEndian,
                    other => {
                        return Err(bad(format!(
                            "unknown format {other:?} on header line {}",
                            n + 1
                        )));
                    }
                })
            }
            ["element", name, count] => elements.push(Element {
                name: name.to_string(),
                count: count
                    .parse()
                    .map_err(|_| bad(format!("element {name} has a bad count {count:?}")))?,
                properties: Vec::new(),
            }),
            ["property", "list", count, item, name] => {
                let (Some(count), Some(item)) = (scalar_type(count), scalar_type(item)) else {
                    return Err(bad(format!(
                        "unknown list type on header line {}: {line:?}",
                        n + 1
                    )));
                };
                let element = elements.last_mut().ok_or_else(|| {
                    bad(format!(
                        "property before any element on header line {}",
                        n + 1
                    ))
                })?;
                element.properties.push(Property::List {
                    name: name.to_string(),
                    count,
                    item,
                });
            }
            ["property", ty, name] => {
                let ty = scalar_type(ty).ok_or_else(|| {
                    bad(format!(
                        "unknown property type {ty:?} on header line {}",
                        n + 1
                    ))
                })?;
                let element = elements.last_mut().ok_or_else(|| {
                    bad(format!(
                        "property before any element on header line {}",
                        n + 1
                    ))
                })?;
                element.properties.push(Property::Scalar {
                    name: name.to_string(),
                    ty,
                });
            }
            _ => return Err(bad(format!("cannot read header line {}: {line:?}", n + 1))),
        }
    }
    let encoding = encoding.ok_or_else(|| bad("the header has no format line".into()))?;
    Ok(Header {
        encoding,
        elements,
        body_start,
    })
}

/// Where the vertex coordinates and normals are among the vertex element's properties.
struct VertexLayout {
    xyz: [usize; 3],
    normal: Option<[usize; 3]>,
}

fn vertex_layout(path: &Path, element: &Element) -> Result<VertexLayout> {
    let find = |names: &[&str]| {
        element
            .properties
            .iter()
            .position(|p| matches!(p, Property::Scalar { .. }) && names.contains(&p.name()))
    };
    let xyz = match (find(&["x"]), find(&["y"]), find(&["z"])) {
        (Some(x), Some(y), Some(z)) => [x, y, z],
        _ => {
            return Err(DataError::malformed(
                path,
                FORMAT,
                "the vertex element lacks one of the properties x, y, z",
            ));
        }
    };
    let normal = match (
        find(&["nx", "normal_x"]),
        find(&["ny", "normal_y"]),
        find(&["nz", "normal_z"]),
    ) {
        (Some(x), Some(y), Some(z)) => Some([x, y, z]),
        _ => None,
    };
    Ok(VertexLayout { xyz, normal })
}

fn face_list(element: &Element) -> Option<usize> {
    element
        .properties
        .iter()
        .position(|p| matches!(p, Property::List { name, .. } if name == "vertex_indices" || name == "vertex_index"))
}

/// Collects the triangles of one polygon into `out`, checking its size.
fn push_polygon(path: &Path, face: usize, indices: &[u32], out: &mut Vec<[u32; 3]>) -> Result<()> {
    if indices.len() < 3 {
        return Err(DataError::malformed(
            path,
            FORMAT,
            format!(
                "face {face} has {} vertices; a face needs at least 3",
                indices.len()
            ),
        ));
    }
    for k in 1..indices.len() - 1 {
        out.push([indices[0], indices[k], indices[k + 1]]);
    }
    Ok(())
}

struct Builder {
    points: Vec<Point3<f32>>,
    normals: Option<Vec<Vector3<f32>>>,
    triangles: Vec<[u32; 3]>,
}

impl Builder {
    fn finish(self, path: &Path) -> Result<PlyContents> {
        let n = self.points.len();
        if let Some(t) = self
            .triangles
            .iter()
            .position(|t| t.iter().any(|&i| i as usize >= n))
        {
            return Err(DataError::malformed(
                path,
                FORMAT,
                format!("face {t} refers to a vertex past the {n} vertices"),
            ));
        }
        Ok(PlyContents {
            cloud: PointCloud {
                points: self.points,
                normals: self.normals,
            },
            triangles: self.triangles,
        })
    }
}

fn read_binary_body(path: &Path, header: &Header, body: &[u8], big: bool) -> Result<PlyContents> {
    let mut at = 0usize;
    let mut b = Builder {
        points: Vec::new(),
        normals: None,
        triangles: Vec::new(),
    };
    let short = |what: &str, i: usize, count: usize| {
        DataError::truncated(path, format!("{what} {i} of {count} is missing"))
    };
    for element in &header.elements {
        let scalar_only = element
            .properties
            .iter()
            .all(|p| matches!(p, Property::Scalar { .. }));
        let offsets: Vec<usize> = element
            .properties
            .iter()
            .scan(0usize, |off, p| {
                let here = *off;
                if let Property::Scalar { ty, .. } = p {
                    *off += ty.size();
                }
                Some(here)
            })
            .collect();
        if element.name == "vertex" {
            if !scalar_only {
                return Err(DataError::unsupported(
                    path,
                    FORMAT,
                    "list properties on vertices",
                ));
            }
            let layout = vertex_layout(path, element)?;
            let stride: usize = element
                .properties
                .iter()
                .map(|p| match p {
                    Property::Scalar { ty, .. } => ty.size(),
                    Property::List { .. } => 0,
                })
                .sum();
            let need = stride.checked_mul(element.count).ok_or_else(|| {
                DataError::malformed(
                    path,
                    FORMAT,
                    format!(
                        "element vertex promises {} vertices of {stride} bytes: more than any file holds",
                        element.count
                    ),
                )
            })?;
            if body.len() - at < need {
                let have = (body.len() - at) / stride.max(1);
                return Err(short("vertex", have, element.count));
            }
            let ty_of = |i: usize| match element.properties[i] {
                Property::Scalar { ty, .. } => ty,
                Property::List { .. } => unreachable!("vertex properties are scalar"),
            };
            let read3 = |row: &[u8], idx: [usize; 3]| {
                idx.map(|i| ty_of(i).read_f32(&row[offsets[i]..], big))
            };
            let rows = body[at..at + need].chunks_exact(stride.max(1));
            b.points = rows
                .clone()
                .map(|row| Point3::from(read3(row, layout.xyz)))
                .collect();
            b.normals = layout
                .normal
                .map(|nidx| rows.map(|row| Vector3::from(read3(row, nidx))).collect());
            at += need;
        } else if element.name == "face" && face_list(element).is_some() {
            let list = face_list(element).expect("checked");
            // At least one byte per face (its list count): never reserve past the data.
            b.triangles.reserve(element.count.min(body.len() - at));
            let mut indices = Vec::with_capacity(4);
            for f in 0..element.count {
                for (pi, p) in element.properties.iter().enumerate() {
                    match p {
                        Property::Scalar { ty, .. } => {
                            at += ty.size();
                            if at > body.len() {
                                return Err(short("face", f, element.count));
                            }
                        }
                        Property::List { count, item, .. } => {
                            if at + count.size() > body.len() {
                                return Err(short("face", f, element.count));
                            }
                            let n = list_len(path, count.read(&body[at..], big), f)?;
                            at += count.size();
                            if n.saturating_mul(item.size()) > body.len() - at {
                                return Err(short("face", f, element.count));
                            }
                            if pi == list {
                                indices.clear();
                                for k in 0..n {
                                    let v = item.read(&body[at + k * item.size()..], big);
                                    indices.push(vertex_index(path, v, f)?);
                                }
                            }
                            at += n * item.size();
                        }
                    }
                }
                push_polygon(path, f, &indices, &mut b.triangles)?;
            }
        } else if element.properties.is_empty() {
            // An element without properties takes no bytes, however many it counts.
        } else {
            // Skip an element we do not interpret.
            for i in 0..element.count {
                for p in &element.properties {
                    let step = match p {
                        Property::Scalar { ty, .. } => ty.size(),
                        Property::List { count, item, .. } => {
                            if at + count.size() > body.len() {
                                return Err(short(&element.name, i, element.count));
                            }
                            let n = list_len(path, count.read(&body[at..], big), i)?;
                            count.size().saturating_add(n.saturating_mul(item.size()))
                        }
                    };
                    if step > body.len() - at {
                        return Err(short(&element.name, i, element.count));
                    }
                    at += step;
                }
            }
        }
    }
    // A body longer than the header says is not what the header describes (an ascii body under
    // a binary format line, a wrong count): refuse rather than read garbage. A trailing newline
    // or two is tolerated.
    let rest = &body[at..];
    if rest.len() > 2 || rest.iter().any(|b| !b.is_ascii_whitespace()) {
        return Err(DataError::malformed(
            path,
            FORMAT,
            format!(
                "{} bytes follow the last element the header declares: the body does not match the header (ascii data under a binary format line, or a wrong element count?)",
                rest.len()
            ),
        ));
    }
    b.finish(path)
}

/// A list length read from the file: a whole, non-negative number.
fn list_len(path: &Path, v: f64, row: usize) -> Result<usize> {
    whole(path, v, format_args!("row {row}: the list length")).map(|n| n as usize)
}

/// A vertex index read from the file: negative or fractional ones are refused, never rounded
/// to another vertex.
fn vertex_index(path: &Path, v: f64, face: usize) -> Result<u32> {
    whole(path, v, format_args!("face {face} has the vertex index"))
}

/// `v` as a whole number within u32, or an error saying `what` it was.
fn whole(path: &Path, v: f64, what: std::fmt::Arguments<'_>) -> Result<u32> {
    if !(v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f64) {
        return Err(DataError::malformed(
            path,
            FORMAT,
            format!("{what} {v}: it must be a whole number ≥ 0"),
        ));
    }
    Ok(v as u32)
}

fn read_ascii_body(path: &Path, header: &Header, body: &[u8]) -> Result<PlyContents> {
    let text = std::str::from_utf8(body)
        .map_err(|_| DataError::malformed(path, FORMAT, "ascii body is not text"))?;
    let mut tokens = text.split_ascii_whitespace();
    let mut b = Builder {
        points: Vec::new(),
        normals: None,
        triangles: Vec::new(),
    };
    let mut next = |what: &str, i: usize, count: usize| -> Result<f64> {
        let tok = tokens.next().ok_or_else(|| {
            DataError::truncated(path, format!("{what} {i} of {count} is missing"))
        })?;
        tok.parse::<f64>().map_err(|_| {
            DataError::malformed(path, FORMAT, format!("{what} {i}: {tok:?} is not a number"))
        })
    };
    for element in &header.elements {
        let layout = if element.name == "vertex" {
            Some(vertex_layout(path, element)?)
        } else {
            None
        };
        if layout.as_ref().is_some_and(|l| l.normal.is_some()) {
            b.normals.get_or_insert_with(Vec::new);
        }
        let list = (element.name == "face")
            .then(|| face_list(element))
            .flatten();
        if element.properties.is_empty() {
            // Takes no tokens, however many it counts.
            continue;
        }
        let mut values = vec![0.0f64; element.properties.len()];
        let mut indices = Vec::new();
        for i in 0..element.count {
            for (pi, p) in element.properties.iter().enumerate() {
                match p {
                    Property::Scalar { .. } => values[pi] = next(&element.name, i, element.count)?,
                    Property::List { .. } => {
                        let n = list_len(path, next(&element.name, i, element.count)?, i)?;
                        indices.clear();
                        for _ in 0..n {
                            let v = next(&element.name, i, element.count)?;
                            if Some(pi) == list {
                                indices.push(vertex_index(path, v, i)?);
                            }
                        }
                    }
                }
            }
            if let Some(l) = &layout {
                b.points.push(Point3::new(
                    values[l.xyz[0]] as f32,
                    values[l.xyz[1]] as f32,
                    values[l.xyz[2]] as f32,
                ));
                if let Some(n) = l.normal {
                    b.normals.get_or_insert_with(Vec::new).push(Vector3::new(
                        values[n[0]] as f32,
                        values[n[1]] as f32,
                        values[n[2]] as f32,
                    ));
                }
            }
            if list.is_some() {
                push_polygon(path, i, &indices, &mut b.triangles)?;
            }
        }
    }
    if let Some(tok) = tokens.next() {
        return Err(DataError::malformed(
            path,
            FORMAT,
            format!(
                "the body goes on after the last element the header declares (next: {tok:?}): a wrong element count?"
            ),
        ));
    }
    b.finish(path)
}

/// Writes vertices (with normals when the cloud has them) and, when given, triangles.
pub fn write_ply(
    path: &Path,
    cloud: &PointCloud,
    triangles: &[[u32; 3]],
    encoding: PlyEncoding,
) -> Result<()> {
    write_bytes(path, &encode_ply(cloud, triangles, encoding))
}

/// Writes a mesh as PLY (binary little endian).
pub fn write_ply_mesh(path: &Path, mesh: &TriMesh) -> Result<()> {
    write_ply(
        path,
        &PointCloud::new(mesh.vertices.clone()),
        &mesh.triangles,
        PlyEncoding::BinaryLittleEndian,
    )
}

/// Encodes a PLY file in memory.
pub fn encode_ply(cloud: &PointCloud, triangles: &[[u32; 3]], encoding: PlyEncoding) -> Vec<u8> {
    let format = match encoding {
        PlyEncoding::Ascii => "ascii",
        PlyEncoding::BinaryLittleEndian => "binary_little_endian",
        PlyEncoding::BinaryBigEndian => "binary_big_endian",
    };
    let mut h = format!(
        "ply\nformat {format} 1.0\ncomment written by opde\nelement vertex {}\n",
        cloud.len()
    );
    h.push_str("property float x\nproperty float y\nproperty float z\n");
    if cloud.normals.is_some() {
        h.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if !triangles.is_empty() {
        let _ = writeln!(
            h,
            "element face {}\nproperty list uchar int vertex_indices",
            triangles.len()
        );
    }
    h.push_str("end_header\n");
    let mut out = h.into_bytes();
    let normals = cloud.normals.as_deref();
    match encoding {
        PlyEncoding::Ascii => {
            let mut s = String::new();
            for (i, p) in cloud.points.iter().enumerate() {
                let _ = write!(s, "{} {} {}", p.x, p.y, p.z);
                if let Some(n) = normals {
                    let _ = write!(s, " {} {} {}", n[i].x, n[i].y, n[i].z);
                }
                s.push('\n');
            }
            for t in triangles {
                let _ = writeln!(s, "3 {} {} {}", t[0], t[1], t[2]);
            }
            out.extend_from_slice(s.as_bytes());
        }
        PlyEncoding::BinaryLittleEndian | PlyEncoding::BinaryBigEndian => {
            let big = encoding == PlyEncoding::BinaryBigEndian;
            let f = |v: f32| {
                if big {
                    v.to_be_bytes()
                } else {
                    v.to_le_bytes()
                }
            };
            out.reserve(cloud.len() * 24 + triangles.len() * 13);
            for (i, p) in cloud.points.iter().enumerate() {
                for v in [p.x, p.y, p.z] {
                    out.extend_from_slice(&f(v));
                }
                if let Some(n) = normals {
                    for v in [n[i].x, n[i].y, n[i].z] {
                        out.extend_from_slice(&f(v));
                    }
                }
            }
            for t in triangles {
                out.push(3);
                for &v in t {
                    let v = v as i32;
                    out.extend_from_slice(&if big {
                        v.to_be_bytes()
                    } else {
                        v.to_le_bytes()
                    });
                }
            }
        }
    }
    out
}
