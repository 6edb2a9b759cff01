//! What the axis refinement sees of a scene: the crop's points laid back onto the camera's pixel
//! grid (a depth patch), its occluding edges, and a map from each pixel to the nearest edge.
//!
//! The grid is the camera's own when the cloud came from a depth image (its intrinsics given),
//! so every point returns to its pixel; for a loose cloud a virtual pinhole with the cloud's own
//! angular spacing ([`Pinhole::for_spacing`]). Only the crop's points are used: nothing outside
//! the sphere around the initial pose reaches the fit.

use nalgebra::{Point2, Point3, Vector2, Vector3};

use crate::GeomError;

/// A pinhole projection (pixels): `u = fx·x/z + cx`, `v = fy·y/z + cy`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

impl Pinhole {
    #[inline]
    pub fn project(&self, p: &Point3<f32>) -> Point2<f32> {
        Point2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }

    /// The pixel grid a camera-frame crop was made on. A cloud back-projected from a depth image
    /// keeps its pixels' ratios `x/z = (u − cx)/fx` on a lattice: its step and offset give the
    /// grid back exactly (the offset only fixes where pixel centres fall). A loose cloud, off any
    /// lattice, gets a virtual pinhole with its median angular spacing between neighbours.
    pub fn for_cloud(points: &[Point3<f32>]) -> Result<Self, GeomError> {
        // Up to 4,096 points spread through the crop: every pixel column and row of a crop
        // appears among them, and the sort stays cheap.
        let stride = points.len().div_ceil(LATTICE_SAMPLE).max(1);
        let ratios = |f: fn(&Point3<f32>) -> f32| -> Vec<f32> {
            points
                .iter()
                .step_by(stride)
                .filter(|p| p.z > 1e-3 && p.coords.iter().all(|c| c.is_finite()))
                .map(|p| f(p) / p.z)
                .collect()
        };
        let (a, b) = (ratios(|p| p.x), ratios(|p| p.y));
        if a.len() < 16 {
            return Err(GeomError::TooFew {
                what: "finite points in front of the camera to find the pixel grid",
                asked: 16,
                available: a.len(),
            });
        }
        match (lattice(&a), lattice(&b)) {
            (Some((sa, oa)), Some((sb, ob))) => Ok(Self {
                fx: 1.0 / sa,
                fy: 1.0 / sb,
                cx: -oa / sa,
                cy: -ob / sb,
            }),
            _ => Self::for_spacing(median_spacing(&a, &b)),
        }
    }

    /// A virtual camera whose pixels are `spacing_rad` apart (the angle between neighbouring
    /// points of a loose cloud), centred on the optical axis.
    pub fn for_spacing(spacing_rad: f32) -> Result<Self, GeomError> {
        if !(spacing_rad.is_finite() && spacing_rad > 1e-6 && spacing_rad < 0.1) {
            return Err(GeomError::NotPositive {
                what: "the cloud's angular point spacing (radians, below 0.1)",
                value: spacing_rad,
            });
        }
        let f = 1.0 / spacing_rad;
        Ok(Self {
            fx: f,
            fy: f,
            cx: 0.0,
            cy: 0.0,
        })
    }
}

/// Points the pixel grid is found from, at most.
const LATTICE_SAMPLE: usize = 4096;

/// The step and offset of a lattice that all of `values` lie on (within 2 % of a step), if
/// there is one: the median gap between neighbouring distinct values is the step candidate.
fn lattice(values: &[f32]) -> Option<(f32, f32)> {
    let mut v = values.to_vec();
    // Unstable is exact here: values equal under total_cmp are the same bits.
    v.sort_unstable_by(|a, b| a.total_cmp(b));
    let lo = v[0];
    let mut gaps: Vec<f32> = v
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|&g| g > 1e-7)
        .collect();
    if gaps.len() < 4 {
        return None;
    }
    let mid = gaps.len() / 2;
    let step = *gaps.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
    let on = v
        .iter()
        .filter(|&&x| {
            let k = (x - lo) / step;
            (k - k.round()).abs() < 0.02
        })
        .count();
    (on * 100 >= v.len() * 99).then_some((step, lo))
}

/// The median distance (radians) from a point's ratios `(x/z, y/z)` to its nearest neighbour's,
/// over up to 256 points spread through the cloud.
fn median_spacing(a: &[f32], b: &[f32]) -> f32 {
    let step = (a.len() / 256).max(1);
    let mut nearest: Vec<f32> = (0..a.len())
        .step_by(step)
        .map(|i| {
            (0..a.len())
                .filter(|&j| j != i)
                .map(|j| (a[j] - a[i]).hypot(b[j] - b[i]))
                .filter(|&d| d > 1e-9)
                .fold(f32::INFINITY, f32::min)
        })
        .collect();
    let mid = nearest.len() / 2;
    *nearest.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
}

/// A depth step across neighbouring pixels at least this large (mm) can be an occluding edge …
pub const EDGE_STEP_MM: f32 = 1.5;
/// … when it is this many times the depth change on the near pixel's other side (a slope is not
/// an edge).
const EDGE_STEP_RATIO: f32 = 2.5;
/// The nearest-edge map reaches this far (pixels).
pub const EDGE_REACH_PX: i32 = 8;

/// The near side of an occluding edge: where the surface in front ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgePoint {
    /// Halfway between the near and the far pixel's points, projected (pixels).
    pub at: Point2<f32>,
    /// Depth of the near point (mm).
    pub depth: f32,
    /// Unit direction in the image from the near side to the far side.
    pub outward: Vector2<f32>,
}

const NONE: u32 = u32::MAX;

/// The crop on its pixel grid.
#[derive(Debug, Clone)]
pub struct ObservedView {
    pub pinhole: Pinhole,
    u0: i32,
    v0: i32,
    width: usize,
    height: usize,
    /// Per pixel: the index of the nearest point that falls in it, or none.
    pixel: Vec<u32>,
    pub points: Vec<Point3<f32>>,
    pub normals: Vec<Vector3<f32>>,
    pub edges: Vec<EdgePoint>,
    nearest_edge: Vec<u32>,
}

impl ObservedView {
    /// Lays `points` (camera frame, mm) onto the grid of `pinhole`, with their unit normals
    /// toward the camera, or, without them, normals from the neighbouring pixels. Points behind
    /// the camera are dropped.
    pub fn new(
        points: &[Point3<f32>],
        normals: Option<&[Vector3<f32>]>,
        pinhole: Pinhole,
    ) -> Result<Self, GeomError> {
        if let Some(n) = normals
            && n.len() != points.len()
        {
            return Err(GeomError::NormalCountMismatch {
                points: points.len(),
                normals: n.len(),
            });
        }
        let normal_of = |i: usize| normals.map_or_else(Vector3::zeros, |n| n[i]);
        let keep: Vec<usize> = (0..points.len())
            .filter(|&i| points[i].z > 1e-3 && points[i].coords.iter().all(|c| c.is_finite()))
            .collect();
        if keep.is_empty() {
            return Err(GeomError::EmptyCloud);
        }
        let uv: Vec<Point2<f32>> = keep.iter().map(|&i| pinhole.project(&points[i])).collect();
        let (mut u0, mut v0, mut u1, mut v1) = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
        for p in &uv {
            let (u, v) = (p.x.round() as i32, p.y.round() as i32);
            u0 = u0.min(u);
            v0 = v0.min(v);
            u1 = u1.max(u);
            v1 = v1.max(v);
        }
        let (width, height) = ((u1 - u0 + 1) as usize, (v1 - v0 + 1) as usize);
        if width.saturating_mul(height) > 16_000_000 {
            return Err(GeomError::OutOfRange {
                what: "pixels in the refinement's depth patch (the crop is too wide for its point spacing)",
                value: width.saturating_mul(height),
                min: 1,
                max: 16_000_000,
            });
        }
        let mut pixel = vec![NONE; width * height];
        let mut kept_points: Vec<Point3<f32>> = Vec::with_capacity(keep.len());
        let mut kept_normals: Vec<Vector3<f32>> = Vec::with_capacity(keep.len());
        for (k, &i) in keep.iter().enumerate() {
            let at = (uv[k].y.round() as i32 - v0) as usize * width
                + (uv[k].x.round() as i32 - u0) as usize;
            let slot = &mut pixel[at];
            if *slot == NONE || points[i].z < kept_points[*slot as usize].z {
                if *slot == NONE {
                    *slot = kept_points.len() as u32;
                    kept_points.push(points[i]);
                    kept_normals.push(normal_of(i));
                } else {
                    kept_points[*slot as usize] = points[i];
                    kept_normals[*slot as usize] = normal_of(i);
                }
            }
        }
        let mut view = Self {
            pinhole,
            u0,
            v0,
            width,
            height,
            pixel,
            points: kept_points,
            normals: kept_normals,
            edges: Vec::new(),
            nearest_edge: Vec::new(),
        };
        if normals.is_none() {
            view.grid_normals();
        }
        view.find_edges();
        view.map_edges();
        Ok(view)
    }

    /// Normals from the cross product of the differences to the neighbouring pixels (one-sided
    /// where a neighbour is missing or across a depth step), toward the camera.
    fn grid_normals(&mut self) {
        let mut normals = vec![Vector3::zeros(); self.points.len()];
        for v in 0..self.height as i32 {
            for u in 0..self.width as i32 {
                let k = self.pixel[v as usize * self.width + u as usize];
                if k == NONE {
                    continue;
                }
                let p = self.points[k as usize];
                let near = |du: i32, dv: i32| {
                    self.point_at(u + du, v + dv)
                        .filter(|q| (q.z - p.z).abs() < EDGE_STEP_MM)
                        .copied()
                };
                let diff =
                    |minus: Option<Point3<f32>>, plus: Option<Point3<f32>>| match (minus, plus) {
                        (Some(a), Some(b)) => Some(b - a),
                        (None, Some(b)) => Some(b - p),
                        (Some(a), None) => Some(p - a),
                        (None, None) => None,
                    };
                let toward = -p.coords.normalize();
                let n = match (diff(near(-1, 0), near(1, 0)), diff(near(0, -1), near(0, 1))) {
                    (Some(a), Some(b)) => a.cross(&b).try_normalize(1e-12).unwrap_or(toward),
                    _ => toward,
                };
                normals[k as usize] = if n.dot(&toward) < 0.0 { -n } else { n };
            }
        }
        self.normals = normals;
    }

    fn point_at(&self, u: i32, v: i32) -> Option<&Point3<f32>> {
        if u < 0 || v < 0 || u as usize >= self.width || v as usize >= self.height {
            return None;
        }
        let k = self.pixel[v as usize * self.width + u as usize];
        (k != NONE).then(|| &self.points[k as usize])
    }

    /// Indices of the points whose pixels lie in the image box `lo..=hi` (pixels), row by row.
    pub fn points_in_box(&self, lo: Point2<f32>, hi: Point2<f32>) -> Vec<usize> {
        let u0 = ((lo.x.floor() as i32) - self.u0).max(0);
        let v0 = ((lo.y.floor() as i32) - self.v0).max(0);
        let u1 = ((hi.x.ceil() as i32) - self.u0).min(self.width as i32 - 1);
        let v1 = ((hi.y.ceil() as i32) - self.v0).min(self.height as i32 - 1);
        let mut out = Vec::new();
        for v in v0..=v1 {
            for u in u0..=u1 {
                let k = self.pixel[v as usize * self.width + u as usize];
                if k != NONE {
                    out.push(k as usize);
                }
            }
        }
        out
    }

    /// The observed point at image position `uv` (pixels), if its pixel has one.
    #[inline]
    pub fn observed_at(&self, uv: &Point2<f32>) -> Option<&Point3<f32>> {
        self.point_at(uv.x.round() as i32 - self.u0, uv.y.round() as i32 - self.v0)
    }

    fn find_edges(&mut self) {
        let mut edges = Vec::new();
        for v in 0..self.height as i32 {
            for u in 0..self.width as i32 {
                let Some(p) = self.point_at(u, v) else {
                    continue;
                };
                for (du, dv) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                    let Some(q) = self.point_at(u + du, v + dv) else {
                        continue;
                    };
                    let step = q.z - p.z;
                    if step < EDGE_STEP_MM {
                        continue;
                    }
                    let slope = self
                        .point_at(u - du, v - dv)
                        .map_or(0.0, |b| (p.z - b.z).abs());
                    if step < EDGE_STEP_RATIO * slope {
                        continue;
                    }
                    let (a, b) = (self.pinhole.project(p), self.pinhole.project(q));
                    let Some(outward) = (b - a).try_normalize(1e-6) else {
                        continue;
                    };
                    edges.push(EdgePoint {
                        at: a + (b - a) * 0.5,
                        depth: p.z,
                        outward,
                    });
                }
            }
        }
        self.edges = edges;
    }

    fn map_edges(&mut self) {
        let mut nearest = vec![NONE; self.width * self.height];
        let mut best = vec![f32::INFINITY; self.width * self.height];
        let r = EDGE_REACH_PX;
        for (k, e) in self.edges.iter().enumerate() {
            let (cu, cv) = (
                e.at.x.round() as i32 - self.u0,
                e.at.y.round() as i32 - self.v0,
            );
            for v in (cv - r).max(0)..=(cv + r).min(self.height as i32 - 1) {
                for u in (cu - r).max(0)..=(cu + r).min(self.width as i32 - 1) {
                    let centre = Point2::new((u + self.u0) as f32, (v + self.v0) as f32);
                    let d2 = (centre - e.at).norm_squared();
                    let at = v as usize * self.width + u as usize;
                    if d2 < best[at] && d2 <= (r * r) as f32 {
                        best[at] = d2;
                        nearest[at] = k as u32;
                    }
                }
            }
        }
        self.nearest_edge = nearest;
    }

    /// The edge point nearest to image position `uv` (pixels), within [`EDGE_REACH_PX`].
    #[inline]
    pub fn nearest_edge(&self, uv: &Point2<f32>) -> Option<&EdgePoint> {
        let (u, v) = (uv.x.round() as i32 - self.u0, uv.y.round() as i32 - self.v0);
        if u < 0 || v < 0 || u as usize >= self.width || v as usize >= self.height {
            return None;
        }
        let k = self.nearest_edge[v as usize * self.width + u as usize];
        (k != NONE).then(|| &self.edges[k as usize])
    }
}
