//! NumPy `.npy` arrays of shape N×3 (xyz) or N×6 (xyz + normal), float32 or float64, either
//! byte order, C or Fortran order.

use std::path::Path;

use nalgebra::{Point3, Vector3};
use opde_geom::PointCloud;

use crate::error::{DataError, Result, read_bytes, write_bytes};
use crate::scalar::Scalar;

const FORMAT: &str = "NPY";
const MAGIC: &[u8] = b"\x93NUMPY";

pub fn read_npy(path: &Path) -> Result<PointCloud> {
    parse_npy(path, &read_bytes(path)?)
}

pub fn parse_npy(path: &Path, bytes: &[u8]) -> Result<PointCloud> {
    let bad = |m: String| DataError::malformed(path, FORMAT, m);
    if !bytes.starts_with(MAGIC) || bytes.len() < 10 {
        return Err(bad("the file does not start with the NPY magic".into()));
    }
    let major = bytes[6];
    let (hlen, hstart) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(DataError::truncated(path, "the header length is cut off"));
            }
            (
                u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes")) as usize,
                12,
            )
        }
        v => {
            return Err(DataError::unsupported(
                path,
                FORMAT,
                format!("format version {v}"),
            ));
        }
    };
    let header = bytes
        .get(hstart..hstart + hlen)
        .ok_or_else(|| DataError::truncated(path, "the header is cut off"))?;
    let header = std::str::from_utf8(header).map_err(|_| bad("the header is not text".into()))?;
    let descr =
        dict_value(header, "descr").ok_or_else(|| bad("the header has no 'descr'".into()))?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    let (big, ty) = match descr {
        "<f4" => (false, Scalar::F32),
        ">f4" => (true, Scalar::F32),
        "<f8" => (false, Scalar::F64),
        ">f8" => (true, Scalar::F64),
        other => {
            return Err(DataError::unsupported(
                path,
                FORMAT,
                format!("dtype {other:?}; expected float32 or float64 (<f4, <f8)"),
            ));
        }
    };
    let fortran = dict_value(header, "fortran_order").is_some_and(|v| v.starts_with("True"));
    let shape =
        dict_value(header, "shape").ok_or_else(|| bad("the header has no 'shape'".into()))?;
    let dims: Vec<usize> = shape
        .trim_start_matches('(')
        .split(')')
        .next()
        .unwrap_or("")
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| {
            s.trim()
                .parse::<usize>()
                .map_err(|_| bad(format!("bad shape {shape:?}")))
        })
        .collect::<Result<_>>()?;
    let (n, k) = match dims.as_slice() {
        [n, k] if *k == 3 || *k == 6 => (*n, *k),
        _ => {
            return Err(DataError::unsupported(
                path,
                FORMAT,
                format!("shape {dims:?}; expected (N, 3) for xyz or (N, 6) for xyz + normal"),
            ));
        }
    };
    let data = &bytes[hstart + hlen..];
    let size = ty.size();
    let need = n
        .checked_mul(k * size)
        .ok_or_else(|| bad(format!("shape ({n}, {k}) is more data than any file holds")))?;
    if data.len() < need {
        return Err(DataError::truncated(
            path,
            format!(
                "shape ({n}, {k}) needs {need} bytes but the data holds {}",
                data.len()
            ),
        ));
    }
    let at = |i: usize, j: usize| {
        let idx = if fortran { j * n + i } else { i * k + j };
        ty.read_f32(&data[idx * size..], big)
    };
    let points = (0..n)
        .map(|i| Point3::new(at(i, 0), at(i, 1), at(i, 2)))
        .collect();
    let normals = (k == 6).then(|| {
        (0..n)
            .map(|i| Vector3::new(at(i, 3), at(i, 4), at(i, 5)))
            .collect()
    });
    Ok(PointCloud { points, normals })
}

/// The text after `'key':` in a Python dict literal, up to the next top-level comma.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pat = format!("'{key}':");
    let start = header.find(&pat)? + pat.len();
    let rest = header[start..].trim_start();
    let mut depth = 0;
    for (i, c) in rest.char_indices() {
        match c {
            '(' => depth += 1,
            ')' => depth -= 1,
            ',' | '}' if depth == 0 => return Some(rest[..i].trim()),
            _ => {}
        }
    }
    Some(rest.trim())
}

/// Writes an N×3 (or N×6 with normals) little-endian float32 array.
pub fn write_npy(path: &Path, cloud: &PointCloud) -> Result<()> {
    write_bytes(path, &encode_npy(cloud))
}

pub fn encode_npy(cloud: &PointCloud) -> Vec<u8> {
    let k = if cloud.normals.is_some() { 6 } else { 3 };
    let mut header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {k}), }}",
        cloud.len()
    );
    // Pad so that the data starts on a multiple of 64 bytes, ending with a newline.
    let total = MAGIC.len() + 4 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = MAGIC.to_vec();
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for (i, p) in cloud.points.iter().enumerate() {
        let mut row = vec![p.x, p.y, p.z];
        if let Some(n) = &cloud.normals {
            row.extend([n[i].x, n[i].y, n[i].z]);
        }
        for v in row {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}
