//! PCD v0.7 point clouds: ascii, binary and binary_compressed (LZF) data; fields x y z and
//! optionally normal_x normal_y normal_z (other fields are skipped).

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Point3, Vector3};
use opde_geom::PointCloud;

use crate::error::{DataError, Result, read_bytes, write_bytes};
use crate::scalar::Scalar;

const FORMAT: &str = "PCD";
/// Values per field (PCL's COUNT): 1 for x, y, z and normals, 33 for an FPFH histogram, 308 for
/// VFH; more is not a point cloud field.
const MAX_FIELD_COUNT: usize = 1024;

/// How to encode the data section when writing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PcdEncoding {
    Ascii,
    #[default]
    Binary,
}

#[derive(Debug)]
struct Field {
    name: String,
    ty: Scalar,
    count: usize,
}

#[derive(Debug, PartialEq)]
enum DataKind {
    Ascii,
    Binary,
    BinaryCompressed,
}

struct Header {
    fields: Vec<Field>,
    points: usize,
    data: DataKind,
    body_start: usize,
}

pub fn read_pcd(path: &Path) -> Result<PointCloud> {
    parse_pcd(path, &read_bytes(path)?)
}

/// Parses PCD bytes; `path` is used in errors only. Organised clouds keep their NaN points here;
/// callers drop them with `PointCloud::into_finite`.
pub fn parse_pcd(path: &Path, bytes: &[u8]) -> Result<PointCloud> {
    let h = parse_header(path, bytes)?;
    let find = |n: &str| h.fields.iter().position(|f| f.name == n);
    let (Some(x), Some(y), Some(z)) = (find("x"), find("y"), find("z")) else {
        return Err(DataError::malformed(
            path,
            FORMAT,
            "FIELDS lacks one of x, y, z",
        ));
    };
    let normal = match (find("normal_x"), find("normal_y"), find("normal_z")) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    };
    let body = &bytes[h.body_start..];
    let columns = match h.data {
        DataKind::Ascii => ascii_columns(path, &h, body)?,
        DataKind::Binary => binary_columns(path, &h, body)?,
        DataKind::BinaryCompressed => compressed_columns(path, &h, body)?,
    };
    let points = (0..h.points)
        .map(|i| Point3::new(columns[x][i], columns[y][i], columns[z][i]))
        .collect();
    let normals = normal.map(|[a, b, c]| {
        (0..h.points)
            .map(|i| Vector3::new(columns[a][i], columns[b][i], columns[c][i]))
            .collect()
    });
    Ok(PointCloud { points, normals })
}

fn parse_header(path: &Path, bytes: &[u8]) -> Result<Header> {
    let bad = |m: String| DataError::malformed(path, FORMAT, m);
    let mut at = 0usize;
    let (mut names, mut sizes, mut types, mut counts) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut width, mut height, mut points) = (None::<usize>, None::<usize>, None::<usize>);
    loop {
        let Some(len) = bytes[at..].iter().position(|&b| b == b'\n') else {
            return Err(DataError::truncated(path, "the header has no DATA line"));
        };
        let line = std::str::from_utf8(&bytes[at..at + len])
            .map_err(|_| bad("the header is not text".into()))?;
        at += len + 1;
        let words: Vec<&str> = line.split_whitespace().collect();
        let Some((&key, rest)) = words.split_first() else {
            continue;
        };
        let num = |w: &str| {
            w.parse::<usize>()
                .map_err(|_| bad(format!("{key}: {w:?} is not a whole number")))
        };
        match key {
            k if k.starts_with('#') => {}
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" => names = rest.iter().map(|s| s.to_string()).collect(),
            "SIZE" => sizes = rest.iter().map(|w| num(w)).collect::<Result<_>>()?,
            "TYPE" => types = rest.iter().map(|s| s.to_string()).collect(),
            "COUNT" => counts = rest.iter().map(|w| num(w)).collect::<Result<_>>()?,
            "WIDTH" => width = Some(num(rest.first().copied().unwrap_or(""))?),
            "HEIGHT" => height = Some(num(rest.first().copied().unwrap_or(""))?),
            "POINTS" => points = Some(num(rest.first().copied().unwrap_or(""))?),
            "DATA" => {
                let data = match rest.first().copied() {
                    Some("ascii") => DataKind::Ascii,
                    Some("binary") => DataKind::Binary,
                    Some("binary_compressed") => DataKind::BinaryCompressed,
                    other => return Err(bad(format!("unknown DATA kind {other:?}"))),
                };
                if counts.is_empty() {
                    counts = vec![1; names.len()];
                }
                if names.is_empty()
                    || sizes.len() != names.len()
                    || types.len() != names.len()
                    || counts.len() != names.len()
                {
                    return Err(bad(format!(
                        "FIELDS ({}), SIZE ({}), TYPE ({}) and COUNT ({}) disagree in length",
                        names.len(),
                        sizes.len(),
                        types.len(),
                        counts.len()
                    )));
                }
                let mut fields = Vec::new();
                for i in 0..names.len() {
                    let ty = match (types[i].as_str(), sizes[i]) {
                        ("F", 4) => Scalar::F32,
                        ("F", 8) => Scalar::F64,
                        ("I", 1) => Scalar::I8,
                        ("I", 2) => Scalar::I16,
                        ("I", 4) => Scalar::I32,
                        ("U", 1) => Scalar::U8,
                        ("U", 2) => Scalar::U16,
                        ("U", 4) => Scalar::U32,
                        (t, s) => {
                            return Err(bad(format!(
                                "field {} has an unsupported TYPE {t} SIZE {s}",
                                names[i]
                            )));
                        }
                    };
                    if !(1..=MAX_FIELD_COUNT).contains(&counts[i]) {
                        return Err(bad(format!(
                            "field {} has COUNT {}: a field holds 1 to {MAX_FIELD_COUNT} values",
                            names[i], counts[i]
                        )));
                    }
                    fields.push(Field {
                        name: names[i].clone(),
                        ty,
                        count: counts[i],
                    });
                }
                let (w, h) = (width.unwrap_or(0), height.unwrap_or(1));
                let wh = w.checked_mul(h).ok_or_else(|| {
                    bad(format!(
                        "WIDTH × HEIGHT = {w} × {h} is more points than any file holds"
                    ))
                })?;
                let points = points.unwrap_or(wh);
                if width.is_some() && wh != points {
                    return Err(bad(format!(
                        "WIDTH × HEIGHT = {w} × {h} = {wh} but POINTS says {points}"
                    )));
                }
                return Ok(Header {
                    fields,
                    points,
                    data,
                    body_start: at,
                });
            }
            other => return Err(bad(format!("unknown header line {other:?}"))),
        }
    }
}

/// Per field, the first value of each point, as f32.
type Columns = Vec<Vec<f32>>;

/// Bytes per point, and for all points, checked: a header cannot promise more than memory holds.
fn data_size(path: &Path, h: &Header) -> Result<(usize, usize)> {
    let stride: usize = h.fields.iter().map(|f| f.ty.size() * f.count).sum();
    let total = stride.checked_mul(h.points).ok_or_else(|| {
        DataError::malformed(
            path,
            FORMAT,
            format!(
                "POINTS {} of {stride} bytes is more data than any file holds",
                h.points
            ),
        )
    })?;
    Ok((stride, total))
}

fn ascii_columns(path: &Path, h: &Header, body: &[u8]) -> Result<Columns> {
    let text = std::str::from_utf8(body)
        .map_err(|_| DataError::malformed(path, FORMAT, "ascii data is not text"))?;
    // Each value takes at least two bytes of text: never reserve past the data.
    let capacity = h.points.min(body.len() / 2);
    let mut cols: Columns = h
        .fields
        .iter()
        .map(|_| Vec::with_capacity(capacity))
        .collect();
    let mut tokens = text.split_ascii_whitespace();
    for i in 0..h.points {
        for (fi, f) in h.fields.iter().enumerate() {
            for c in 0..f.count {
                let tok = tokens.next().ok_or_else(|| {
                    DataError::truncated(
                        path,
                        format!(
                            "the header promises {} points but point {i} is missing",
                            h.points
                        ),
                    )
                })?;
                let v = if tok.eq_ignore_ascii_case("nan") {
                    f32::NAN
                } else {
                    tok.parse::<f32>().map_err(|_| {
                        DataError::malformed(
                            path,
                            FORMAT,
                            format!("point {i}, field {}: {tok:?} is not a number", f.name),
                        )
                    })?
                };
                if c == 0 {
                    cols[fi].push(v);
                }
            }
        }
    }
    Ok(cols)
}

fn binary_columns(path: &Path, h: &Header, body: &[u8]) -> Result<Columns> {
    let (stride, need) = data_size(path, h)?;
    if body.len() < need {
        return Err(DataError::truncated(
            path,
            format!(
                "the header promises {} points ({need} bytes) but the data holds {} bytes ({} points)",
                h.points,
                body.len(),
                body.len() / stride.max(1)
            ),
        ));
    }
    let mut offset = 0;
    let mut cols = Vec::with_capacity(h.fields.len());
    for f in &h.fields {
        let off = offset;
        cols.push(
            body.chunks_exact(stride)
                .take(h.points)
                .map(|row| f.ty.read_f32(&row[off..], false))
                .collect(),
        );
        offset += f.ty.size() * f.count;
    }
    Ok(cols)
}

fn compressed_columns(path: &Path, h: &Header, body: &[u8]) -> Result<Columns> {
    if body.len() < 8 {
        return Err(DataError::truncated(
            path,
            "binary_compressed data lacks its two size words",
        ));
    }
    let compressed = u32::from_le_bytes(body[0..4].try_into().expect("4 bytes")) as usize;
    let raw_size = u32::from_le_bytes(body[4..8].try_into().expect("4 bytes")) as usize;
    if body.len() < 8 + compressed {
        return Err(DataError::truncated(
            path,
            format!(
                "binary_compressed data promises {compressed} bytes but holds {}",
                body.len() - 8
            ),
        ));
    }
    let (_, need) = data_size(path, h)?;
    if raw_size < need {
        return Err(DataError::truncated(
            path,
            format!(
                "the header promises {} points ({need} bytes) but the compressed data unpacks to {raw_size} bytes",
                h.points
            ),
        ));
    }
    let raw = lzf_decompress(&body[8..8 + compressed], raw_size)
        .map_err(|m| DataError::malformed(path, FORMAT, format!("binary_compressed data: {m}")))?;
    if raw.len() < need {
        return Err(DataError::truncated(
            path,
            format!(
                "the header promises {} points but the decompressed data holds {} of {need} bytes",
                h.points,
                raw.len()
            ),
        ));
    }
    // Column-major: all values of field 0, then field 1, ...
    let mut at = 0;
    let mut cols = Vec::with_capacity(h.fields.len());
    for f in &h.fields {
        let step = f.ty.size() * f.count;
        cols.push(
            (0..h.points)
                .map(|i| f.ty.read_f32(&raw[at + i * step..], false))
                .collect(),
        );
        at += step * h.points;
    }
    Ok(cols)
}

/// LZF decompression (the format of liblzf, used by PCL's binary_compressed).
pub(crate) fn lzf_decompress(input: &[u8], expected: usize) -> Result<Vec<u8>, String> {
    // One LZF byte unpacks to at most 88 (a 3-byte back-reference copies up to 264): a size word
    // promising more is refused before anything is allocated.
    if expected > input.len().saturating_mul(88) {
        return Err(format!(
            "{} compressed bytes cannot unpack to the {expected} bytes promised",
            input.len()
        ));
    }
    let mut out = Vec::with_capacity(expected);
    let mut i = 0;
    while i < input.len() {
        let ctrl = input[i] as usize;
        i += 1;
        if ctrl < 32 {
            let len = ctrl + 1;
            let lit = input
                .get(i..i + len)
                .ok_or("a literal run goes past the end")?;
            out.extend_from_slice(lit);
            i += len;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                len += *input
                    .get(i)
                    .ok_or("a back-reference length goes past the end")?
                    as usize;
                i += 1;
            }
            len += 2;
            let low = *input
                .get(i)
                .ok_or("a back-reference offset goes past the end")? as usize;
            i += 1;
            let back = ((ctrl & 0x1f) << 8) + low + 1;
            if back > out.len() {
                return Err(format!(
                    "a back-reference points {back} bytes back with only {} written",
                    out.len()
                ));
            }
            let start = out.len() - back;
            for k in 0..len {
                out.push(out[start + k]);
            }
        }
        if out.len() > expected {
            return Err(format!(
                "decompresses to more than the {expected} bytes promised"
            ));
        }
    }
    if out.len() != expected {
        return Err(format!(
            "decompresses to {} bytes, not the {expected} promised",
            out.len()
        ));
    }
    Ok(out)
}

/// Writes x y z (and normal_x normal_y normal_z when present) as float32.
pub fn write_pcd(path: &Path, cloud: &PointCloud, encoding: PcdEncoding) -> Result<()> {
    write_bytes(path, &encode_pcd(cloud, encoding))
}

pub fn encode_pcd(cloud: &PointCloud, encoding: PcdEncoding) -> Vec<u8> {
    let with_n = cloud.normals.is_some();
    let (fields, k) = if with_n {
        ("x y z normal_x normal_y normal_z", 6)
    } else {
        ("x y z", 3)
    };
    let ones = vec!["1"; k].join(" ");
    let fours = vec!["4"; k].join(" ");
    let fs = vec!["F"; k].join(" ");
    let data = match encoding {
        PcdEncoding::Ascii => "ascii",
        PcdEncoding::Binary => "binary",
    };
    let n = cloud.len();
    let mut out = format!(
        "# .PCD v0.7 - written by opde\nVERSION 0.7\nFIELDS {fields}\nSIZE {fours}\nTYPE {fs}\nCOUNT {ones}\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    )
    .into_bytes();
    let row = |i: usize| {
        let p = cloud.points[i];
        let mut v = vec![p.x, p.y, p.z];
        if let Some(nm) = &cloud.normals {
            v.extend([nm[i].x, nm[i].y, nm[i].z]);
        }
        v
    };
    match encoding {
        PcdEncoding::Ascii => {
            let mut s = String::new();
            for i in 0..n {
                let r: Vec<String> = row(i).iter().map(|v| v.to_string()).collect();
                let _ = writeln!(s, "{}", r.join(" "));
            }
            out.extend_from_slice(s.as_bytes());
        }
        PcdEncoding::Binary => {
            for i in 0..n {
                for v in row(i) {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
        }
    }
    out
}
