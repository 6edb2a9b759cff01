//! Depth images (16-bit PNG, BOP convention: value × depth_scale = mm; 0 = no data) and their
//! organised point clouds in the camera frame, with normals.

use std::path::Path;

use nalgebra::{Point3, Vector3};
use opde_geom::PointCloud;
use rayon::prelude::*;

use crate::error::{DataError, Result, read_bytes, write_bytes};
use crate::intrinsics::Intrinsics;

const FORMAT: &str = "depth PNG";
/// The largest depth image read: 64 Mpx (a Zivid 2+ is 5 Mpx), 128 MiB of 16-bit data.
pub const MAX_DEPTH_PIXELS: u64 = 64 << 20;

/// A 16-bit depth image, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u16>,
}

impl DepthImage {
    pub fn at(&self, u: u32, v: u32) -> u16 {
        self.data[(v * self.width + u) as usize]
    }
}

/// A point per pixel (NaN where there is no depth) with normals, camera frame, mm.
#[derive(Debug, Clone, PartialEq)]
pub struct OrganisedCloud {
    pub width: u32,
    pub height: u32,
    pub points: Vec<Point3<f32>>,
    pub normals: Vec<Vector3<f32>>,
}

impl OrganisedCloud {
    pub fn valid_count(&self) -> usize {
        self.points.iter().filter(|p| p.z.is_finite()).count()
    }

    /// The valid points as an unorganised cloud.
    pub fn to_cloud(&self) -> PointCloud {
        let keep: Vec<usize> = (0..self.points.len())
            .filter(|&i| self.points[i].z.is_finite())
            .collect();
        PointCloud {
            points: keep.iter().map(|&i| self.points[i]).collect(),
            normals: Some(keep.iter().map(|&i| self.normals[i]).collect()),
        }
    }
}

pub fn read_depth_png(path: &Path) -> Result<DepthImage> {
    parse_depth_png(path, &read_bytes(path)?)
}

pub fn parse_depth_png(path: &Path, bytes: &[u8]) -> Result<DepthImage> {
    let bad = |m: String| DataError::malformed(path, FORMAT, m);
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().map_err(|e| bad(e.to_string()))?;
    let info = reader.info();
    let (width, height, interlaced) = (info.width, info.height, info.interlaced);
    if info.color_type != png::ColorType::Grayscale || info.bit_depth != png::BitDepth::Sixteen {
        return Err(DataError::unsupported(
            path,
            FORMAT,
            format!(
                "{:?} {:?}-bit; a depth image must be 16-bit grayscale",
                info.color_type, info.bit_depth as u8
            ),
        ));
    }
    let pixels = width as u64 * height as u64;
    if pixels > MAX_DEPTH_PIXELS {
        return Err(DataError::unsupported(
            path,
            FORMAT,
            format!(
                "a {width}×{height} image ({pixels} pixels) is larger than any depth sensor's ({MAX_DEPTH_PIXELS} at most)"
            ),
        ));
    }
    let short = |e: png::DecodingError| match e {
        png::DecodingError::IoError(io) => DataError::truncated(path, io.to_string()),
        other => bad(other.to_string()),
    };
    let mut data: Vec<u16> = Vec::new();
    if interlaced {
        let mut buf = vec![
            0u8;
            reader
                .output_buffer_size()
                .ok_or_else(|| bad("the image is too large".into()))?
        ];
        let frame = reader.next_frame(&mut buf).map_err(short)?;
        data.extend(
            buf[..frame.buffer_size()]
                .chunks_exact(2)
                .map(|b| u16::from_be_bytes([b[0], b[1]])),
        );
    } else {
        // Row by row: memory grows with the rows the file really holds, not with its header.
        while let Some(row) = reader.next_row().map_err(short)? {
            data.extend(
                row.data()
                    .chunks_exact(2)
                    .map(|b| u16::from_be_bytes([b[0], b[1]])),
            );
        }
        // A whole PNG ends with its IEND chunk: a cut file is refused, not half trusted.
        reader.finish().map_err(short)?;
    }
    if data.len() as u64 != pixels {
        return Err(DataError::truncated(
            path,
            format!("the image holds {} of its {pixels} pixels", data.len()),
        ));
    }

    Ok(DepthImage {
        width,
        height,
        data,
    })
}

pub fn write_depth_png(path: &Path, depth: &DepthImage) -> Result<()> {
    write_bytes(path, &encode_depth_png(depth))
}

pub fn encode_depth_png(depth: &DepthImage) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, depth.width, depth.height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        let mut w = enc.write_header().expect("writing to memory cannot fail");
        let bytes: Vec<u8> = depth.data.iter().flat_map(|v| v.to_be_bytes()).collect();
        w.write_image_data(&bytes)
            .expect("writing to memory cannot fail");
    }
    out
}

/// Back-projects every pixel with depth: `z = d · depth_scale`, `x = (u − cx)·z/fx`,
/// `y = (v − cy)·z/fy`. Normals come from the cross product of central differences of the
/// neighbouring pixels (one-sided where a neighbour is missing or lies across a depth jump of
/// more than `JUMP_FRACTION` of the depth), oriented toward the camera; a pixel with no usable
/// neighbour gets the direction toward the camera.
pub fn depth_to_cloud(depth: &DepthImage, k: &Intrinsics, depth_scale: f32) -> OrganisedCloud {
    let (w, h) = (depth.width as usize, depth.height as usize);
    let points: Vec<Point3<f32>> = (0..w * h)
        .into_par_iter()
        .map(|i| {
            let d = depth.data[i];
            if d == 0 {
                return Point3::new(f32::NAN, f32::NAN, f32::NAN);
            }
            let (u, v) = ((i % w) as f32, (i / w) as f32);
            let z = d as f32 * depth_scale;
            k.back_project(u, v, z)
        })
        .collect();
    let normals = (0..w * h)
        .into_par_iter()
        .map(|i| pixel_normal(&points, w, h, i))
        .collect();
    OrganisedCloud {
        width: depth.width,
        height: depth.height,
        points,
        normals,
    }
}

/// Neighbours farther apart in depth than this fraction of the depth are not on one surface.
const JUMP_FRACTION: f32 = 0.02;

fn pixel_normal(points: &[Point3<f32>], w: usize, h: usize, i: usize) -> Vector3<f32> {
    let p = points[i];
    if !p.z.is_finite() {
        return Vector3::new(f32::NAN, f32::NAN, f32::NAN);
    }
    let toward_camera = -p.coords.normalize();
    let (u, v) = (i % w, i / w);
    let usable = |j: usize| {
        let q = points[j];
        q.z.is_finite() && (q.z - p.z).abs() <= JUMP_FRACTION * p.z
    };
    let diff = |minus: Option<usize>, plus: Option<usize>| -> Option<Vector3<f32>> {
        let m = minus.filter(|&j| usable(j));
        let pl = plus.filter(|&j| usable(j));
        match (m, pl) {
            (Some(a), Some(b)) => Some(points[b] - points[a]),
            (None, Some(b)) => Some(points[b] - p),
            (Some(a), None) => Some(p - points[a]),
            (None, None) => None,
        }
    };
    let du = diff((u > 0).then(|| i - 1), (u + 1 < w).then(|| i + 1));
    let dv = diff((v > 0).then(|| i - w), (v + 1 < h).then(|| i + w));
    let n = match (du, dv) {
        (Some(a), Some(b)) => a.cross(&b).try_normalize(1e-12),
        _ => None,
    };
    match n {
        Some(n) if n.dot(&toward_camera) < 0.0 => -n,
        Some(n) => n,
        None => toward_camera,
    }
}
