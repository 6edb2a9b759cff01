//! The revolution-invariant body of a part: its surface as a profile in the `(ρ, z)` half-plane
//! of the symmetry frame, keeping only what most revolutions share, so that a cue (a recess, a
//! tack, a flat) is left out. The axis refinement fits this body to a view without knowing the
//! revolution.
//!
//! Built by cutting the mesh with half-planes through the axis at [`CUT_ANGLES`] angles: a cell of
//! the `(ρ, z)` grid belongs to the body when at least half of the cuts pass through it or a
//! neighbouring cell, and a quarter through the cell itself. Each body cell keeps the mean position and outward normal of the cuts in
//! it, and a second normal where two faces meet (a crease: a rim, an edge between the side and
//! an end).

use std::collections::HashMap;

use nalgebra::{Point3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::mesh::TriMesh;
use crate::{GeomError, SymmetryFrame};

/// Half-planes the mesh is cut with (≤ 128: one bit each).
pub const CUT_ANGLES: usize = 72;
/// Finest profile cell (mm); large parts get coarser cells ([`MAX_CELLS_PER_SIDE`]).
const MIN_CELL_MM: f32 = 0.05;
const MAX_CELLS_PER_SIDE: f32 = 1200.0;
/// How far from the body the nearest-point lookup reaches (mm).
pub const BODY_REACH_MM: f32 = 3.0;
/// Cells of the nearest-point lookup at most (8 bytes each while it is built).
const MAX_LOOKUP_CELLS: usize = 16 << 20;
/// Spacing of the profile points the contour is drawn from (mm, at least).
const CONTOUR_SPACING_MM: f32 = 0.2;
/// Two normals in one cell closer than this (cosine) are one face.
const SAME_FACE_COS: f32 = 0.9;

/// One point of the body's profile: `(ρ, z)` in the symmetry frame (mm) and its outward normal
/// in that half-plane; `crease` holds the second face's normal where two faces meet.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProfilePoint {
    pub rho: f32,
    pub z: f32,
    pub normal: Vector2<f32>,
    pub crease: Option<Vector2<f32>>,
}

impl ProfilePoint {
    /// The point in the symmetry frame at revolution angle `phi` (radians).
    pub fn at(&self, phi: f32) -> Point3<f32> {
        let (s, c) = phi.sin_cos();
        Point3::new(self.rho * c, self.rho * s, self.z)
    }

    /// A profile normal turned to revolution angle `phi`.
    pub fn normal_at(n: &Vector2<f32>, phi: f32) -> Vector3<f32> {
        let (s, c) = phi.sin_cos();
        Self::normal_turned(n, c, s)
    }

    /// A profile normal turned to the angle whose cosine and sine are `c`, `s`.
    #[inline]
    pub fn normal_turned(n: &Vector2<f32>, c: f32, s: f32) -> Vector3<f32> {
        Vector3::new(n.x * c, n.x * s, n.y)
    }
}

/// The part's revolution-invariant surface with a nearest-point lookup.
#[derive(Debug, Clone)]
pub struct RevolutionBody {
    points: Vec<ProfilePoint>,
    /// The profile cell size (mm) the points were made on.
    pub cell: f32,
    /// Indices of `points` thinned to [`CONTOUR_SPACING_MM`]: where contours are drawn from.
    contour: Vec<u32>,
    /// Lookup grid over `ρ ∈ [0, ρ₀ + reach]`, `z ∈ [z₀ − reach, z₁ + reach]`.
    lookup_cell: f32,
    z_origin: f32,
    cols: usize,
    rows: usize,
    nearest: Vec<u32>,
    /// The body's extent along the axis (mm, symmetry frame) and its largest radius.
    pub z_range: (f32, f32),
    pub rho_max: f32,
}

#[derive(Default)]
struct CellAcc {
    angles: u128,
    sum: Vector2<f64>,
    count: u32,
    face_a: Vector2<f32>,
    face_b: Vector2<f32>,
    count_b: u32,
}

const NONE: u32 = u32::MAX;

impl RevolutionBody {
    /// The body of `mesh` (object frame, mm) about `frame`'s axis.
    pub fn new(mesh: &TriMesh, frame: &SymmetryFrame) -> Result<Self, GeomError> {
        mesh.validate()?;
        let sym_from_obj = frame.sym_from_obj();
        let verts: Vec<Point3<f32>> = mesh.vertices.iter().map(|v| sym_from_obj * v).collect();
        let rho_max = verts
            .iter()
            .map(|p| p.xy().coords.norm())
            .fold(0.0, f32::max);
        let (z0, z1) = verts
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), p| {
                (a.min(p.z), b.max(p.z))
            });
        let span = rho_max.max(z1 - z0);
        let cell = MIN_CELL_MM.max(span / MAX_CELLS_PER_SIDE);
        let cells = cut_cells(mesh, &verts, cell);

        let mut points = Vec::new();
        for (&(i, j), acc) in &cells {
            let mut seen = 0u128;
            for di in -1..=1 {
                for dj in -1..=1 {
                    if let Some(n) = cells.get(&(i + di, j + dj)) {
                        seen |= n.angles;
                    }
                }
            }
            // Half of the cuts through the cell or its neighbours (a faceted mesh wanders across
            // cell borders), and a quarter through the cell itself (so the side of a cue next to
            // the body does not borrow the body's cuts).
            if (seen.count_ones() as usize) * 2 < CUT_ANGLES
                || (acc.angles.count_ones() as usize) * 4 < CUT_ANGLES
            {
                continue;
            }
            let mean = acc.sum / acc.count as f64;
            let normal = acc.face_a.try_normalize(1e-6).unwrap_or(Vector2::y());
            // A second face counts when at least a fifth of the cuts through the cell saw it.
            let crease = (acc.count_b * 5 >= acc.count)
                .then(|| acc.face_b.try_normalize(1e-6))
                .flatten();
            points.push(ProfilePoint {
                rho: (mean.x as f32).max(0.0),
                z: mean.y as f32,
                normal,
                crease,
            });
        }
        if points.is_empty() {
            return Err(GeomError::TooFew {
                what: "revolution-invariant surface cells",
                asked: 1,
                available: 0,
            });
        }
        Self::from_profile(points, cell)
    }

    /// The body from its profile points (as [`RevolutionBody::points`] gives them, e.g. kept in
    /// a model folder) and the cell size they were made on (mm).
    pub fn from_profile(mut points: Vec<ProfilePoint>, cell: f32) -> Result<Self, GeomError> {
        let finite = points.iter().all(|p| {
            [p.rho, p.z, p.normal.x, p.normal.y]
                .iter()
                .all(|v| v.is_finite())
                && p.rho > -1e-3
                && p.crease.is_none_or(|c| c.iter().all(|v| v.is_finite()))
        });
        if points.is_empty() || !finite {
            return Err(GeomError::TooFew {
                what: "finite revolution-invariant profile points",
                asked: 1,
                available: if finite {
                    0
                } else {
                    points.iter().filter(|p| p.rho.is_finite()).count()
                },
            });
        }
        if !(cell.is_finite() && cell > 0.0 && cell < 10.0) {
            return Err(GeomError::NotPositive {
                what: "the profile's cell size (mm, below 10)",
                value: cell,
            });
        }
        // Deterministic order whatever the hash map's.
        points.sort_by(|a, b| a.z.total_cmp(&b.z).then(a.rho.total_cmp(&b.rho)));
        let rho_max = points.iter().map(|p| p.rho).fold(0.0, f32::max);
        let (z0, z1) = points
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), p| {
                (a.min(p.z), b.max(p.z))
            });
        // A damaged or hostile profile (a point a kilometre off) must not size the lookup grid.
        let extent_mm = rho_max.max(z1 - z0);
        if extent_mm > crate::mesh::MAX_PART_DIAGONAL_MM {
            return Err(GeomError::MeshTooLarge {
                extent_mm,
                limit_mm: crate::mesh::MAX_PART_DIAGONAL_MM,
            });
        }
        let spacing = CONTOUR_SPACING_MM.max(2.0 * cell);
        let mut taken = HashMap::new();
        let mut contour = Vec::new();
        for (i, p) in points.iter().enumerate() {
            // Creases and smooth points thinned apart, so a rim keeps its crease point.
            let k = (
                (p.rho / spacing).floor() as i32,
                ((p.z - z0) / spacing).floor() as i32,
                p.crease.is_some(),
            );
            if taken.insert(k, i).is_none() {
                contour.push(i as u32);
            }
        }

        let lookup_cell = (2.0 * cell).max(0.1);
        let z_origin = z0 - BODY_REACH_MM;
        let cols = ((rho_max + BODY_REACH_MM) / lookup_cell).ceil() as usize + 1;
        let rows = ((z1 - z0 + 2.0 * BODY_REACH_MM) / lookup_cell).ceil() as usize + 1;
        if cols * rows > MAX_LOOKUP_CELLS {
            return Err(GeomError::TooFew {
                what: "lookup cells for a profile this large (coarser cells needed)",
                asked: cols * rows,
                available: MAX_LOOKUP_CELLS,
            });
        }
        let mut nearest = vec![NONE; cols * rows];
        let mut best = vec![f32::INFINITY; cols * rows];
        let reach = (BODY_REACH_MM / lookup_cell).ceil() as i64;
        for (idx, p) in points.iter().enumerate() {
            let ci = (p.rho / lookup_cell).floor() as i64;
            let cj = ((p.z - z_origin) / lookup_cell).floor() as i64;
            for j in (cj - reach).max(0)..=(cj + reach).min(rows as i64 - 1) {
                for i in (ci - reach).max(0)..=(ci + reach).min(cols as i64 - 1) {
                    let c = Vector2::new(
                        (i as f32 + 0.5) * lookup_cell,
                        z_origin + (j as f32 + 0.5) * lookup_cell,
                    );
                    let d2 = (c - Vector2::new(p.rho, p.z)).norm_squared();
                    let at = j as usize * cols + i as usize;
                    if d2 < best[at] && d2 <= BODY_REACH_MM * BODY_REACH_MM {
                        best[at] = d2;
                        nearest[at] = idx as u32;
                    }
                }
            }
        }
        Ok(Self {
            points,
            cell,
            contour,
            lookup_cell,
            z_origin,
            cols,
            rows,
            nearest,
            z_range: (z0, z1),
            rho_max,
        })
    }

    pub fn points(&self) -> &[ProfilePoint] {
        &self.points
    }

    /// The profile points contours are drawn from.
    pub fn contour_points(&self) -> impl Iterator<Item = &ProfilePoint> {
        self.contour.iter().map(|&i| &self.points[i as usize])
    }

    /// The body point nearest to `(ρ, z)` (within [`BODY_REACH_MM`], to the lookup's cell).
    #[inline]
    pub fn nearest(&self, rho: f32, z: f32) -> Option<&ProfilePoint> {
        let i = (rho / self.lookup_cell) as usize;
        let jf = (z - self.z_origin) / self.lookup_cell;
        if jf < 0.0 || i >= self.cols {
            return None;
        }
        let j = jf as usize;
        if j >= self.rows {
            return None;
        }
        let k = self.nearest[j * self.cols + i];
        (k != NONE).then(|| &self.points[k as usize])
    }

    /// Whether the flip `Ry(180°)` (z → −z) maps the body onto itself within `tolerance_mm`:
    /// then both reflection halves fit the same axis and one fit serves both.
    pub fn is_flip_symmetric(&self, tolerance_mm: f32) -> bool {
        self.contour_points().all(|p| {
            self.nearest(p.rho, -p.z)
                .is_some_and(|q| (q.rho - p.rho).abs().max((q.z + p.z).abs()) <= tolerance_mm)
        })
    }
}

/// Cuts the mesh (vertices `verts` in the symmetry frame) with [`CUT_ANGLES`] half-planes and
/// accumulates, per `(ρ, z)` cell, which cuts pass it and their positions and normals.
fn cut_cells(mesh: &TriMesh, verts: &[Point3<f32>], cell: f32) -> HashMap<(i32, i32), CellAcc> {
    let z0 = verts.iter().map(|p| p.z).fold(f32::INFINITY, f32::min);
    let mut cells: HashMap<(i32, i32), CellAcc> = HashMap::new();
    for a in 0..CUT_ANGLES {
        let phi = a as f32 / CUT_ANGLES as f32 * std::f32::consts::TAU;
        let dir = Vector3::new(phi.cos(), phi.sin(), 0.0);
        let across = Vector3::new(-phi.sin(), phi.cos(), 0.0);
        for tri in &mesh.triangles {
            let p = tri.map(|i| verts[i as usize]);
            let s = p.map(|v| across.dot(&v.coords));
            let n3 = (p[1] - p[0]).cross(&(p[2] - p[0]));
            let Some(n3) = n3.try_normalize(1e-12) else {
                continue;
            };
            let n2 = Vector2::new(n3.dot(&dir), n3.z);
            // A face lying in the cut plane (a radial wall) has no normal in it.
            let Some(n2) = n2.try_normalize(0.2) else {
                continue;
            };
            let mut ends: Vec<Point3<f32>> = Vec::with_capacity(2);
            for (e0, e1) in [(0, 1), (1, 2), (2, 0)] {
                let (a0, a1) = (s[e0], s[e1]);
                if (a0 < 0.0) != (a1 < 0.0) {
                    let t = a0 / (a0 - a1);
                    ends.push(p[e0] + (p[e1] - p[e0]) * t);
                }
            }
            if ends.len() != 2 {
                continue;
            }
            let (mut q0, mut q1) = (ends[0], ends[1]);
            let (d0, d1) = (dir.dot(&q0.coords), dir.dot(&q1.coords));
            if d0 < 0.0 && d1 < 0.0 {
                continue;
            }
            // Keep the half-plane ρ ≥ 0 of the cut.
            if d0 < 0.0 {
                q0 = q0 + (q1 - q0) * (d0 / (d0 - d1));
            } else if d1 < 0.0 {
                q1 = q1 + (q0 - q1) * (d1 / (d1 - d0));
            }
            let a2 = Vector2::new(dir.dot(&q0.coords), q0.z);
            let b2 = Vector2::new(dir.dot(&q1.coords), q1.z);
            let steps = (((b2 - a2).norm() / (cell / 3.0)).ceil() as usize).max(1);
            for k in 0..=steps {
                let x = a2 + (b2 - a2) * (k as f32 / steps as f32);
                let key = (
                    (x.x / cell).floor() as i32,
                    ((x.y - z0) / cell).floor() as i32,
                );
                let acc = cells.entry(key).or_default();
                acc.angles |= 1u128 << a;
                acc.sum += Vector2::new(x.x as f64, x.y as f64);
                acc.count += 1;
                if acc.count == 1 || acc.face_a.normalize().dot(&n2) >= SAME_FACE_COS {
                    acc.face_a += n2;
                } else {
                    acc.face_b += n2;
                    acc.count_b += 1;
                }
            }
        }
    }
    cells
}
