//! The cue band's costs in cylindrical coordinates: for every `(ρ, z)` cell of the band, the
//! clipped squared distance to the mesh at each revolution bin of the candidate grid. A point
//! of the crop then costs every revolution at once: one row, shifted by the point's own angle.

use nalgebra::Point3;
use rayon::prelude::*;

use super::CueBand;
use crate::mesh::{MeshDistance, TriMesh};

use crate::GeomError;

/// Finest `(ρ, z)` cell of the table (mm).
const MIN_CELL_MM: f32 = 0.1;
/// Table entries at most (4 bytes each): a larger band gets coarser cells.
const MAX_ENTRIES: f32 = 8.0e6;
/// Entries a stored table may hold (the cells are rounded up, so a little over [`MAX_ENTRIES`]).
pub const MAX_STORED_ENTRIES: usize = 9_000_000;

/// Where a table's cells lie: its layout without the values, for storing it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableLayout {
    /// The first cell's `ρ` and `z` (mm, symmetry frame).
    pub rho0: f32,
    pub z0: f32,
    /// A cell's side (mm).
    pub cell: f32,
    pub n_rho: usize,
    pub n_z: usize,
    /// Angle bins over the circle.
    pub bins: usize,
}

/// `min(d, clip)²` of the mesh (symmetry frame) over the band, `[z][ρ][angle]`.
#[derive(Debug, Clone)]
pub struct CueTable {
    rho0: f32,
    z0: f32,
    cell: f32,
    n_rho: usize,
    n_z: usize,
    /// Angle bins over the circle (the grid's revolutions).
    bins: usize,
    /// # Shapes: `[n_z · n_rho · bins]`; entry `m` of a row is the angle `−m · 360° / bins`
    /// (rows stored reversed, so a point's shift is one contiguous add).
    values: Vec<f32>,
}

impl CueTable {
    /// The table of `mesh` (symmetry frame) over `band`, `bins` angles round the axis.
    pub fn new(mesh: &TriMesh, band: &CueBand, bins: usize, clip_mm: f32) -> Self {
        let (rho_len, z_len) = (band.rho.1 - band.rho.0, band.z.1 - band.z.0);
        let cell = MIN_CELL_MM.max((rho_len * z_len * bins as f32 / MAX_ENTRIES).sqrt());
        let n_rho = (rho_len / cell).ceil() as usize + 1;
        let n_z = (z_len / cell).ceil() as usize + 1;
        let distance = MeshDistance::new(mesh);
        let step = std::f32::consts::TAU / bins as f32;
        let values = (0..n_z * n_rho)
            .into_par_iter()
            .flat_map_iter(|cell_index| {
                let (j, i) = (cell_index / n_rho, cell_index % n_rho);
                let (rho, z) = (band.rho.0 + i as f32 * cell, band.z.0 + j as f32 * cell);
                let distance = &distance;
                (0..bins).map(move |m| {
                    let (s, c) = (-(m as f32) * step).sin_cos();
                    let d = distance.distance_within(&Point3::new(rho * c, rho * s, z), clip_mm);
                    d.powi(2)
                })
            })
            .collect();
        Self {
            rho0: band.rho.0,
            z0: band.z.0,
            cell,
            n_rho,
            n_z,
            bins,
            values,
        }
    }

    /// A stored table: its layout and values (`[z][ρ][angle]`, rows reversed), each value a
    /// clipped squared distance, so within `0..=clip_mm²`. Refuses anything else.
    pub fn from_parts(
        layout: TableLayout,
        values: Vec<f32>,
        clip_mm: f32,
    ) -> Result<Self, GeomError> {
        let bad = |why: String| Err(GeomError::BadEvidenceTable(why));
        let TableLayout {
            rho0,
            z0,
            cell,
            n_rho,
            n_z,
            bins,
        } = layout;
        if !(rho0.is_finite() && rho0 >= 0.0 && z0.is_finite() && cell.is_finite() && cell > 0.0) {
            return bad(format!("its layout {layout:?} is not finite and positive"));
        }
        let entries = n_rho
            .checked_mul(n_z)
            .and_then(|n| n.checked_mul(bins))
            .filter(|&n| n > 0 && n <= MAX_STORED_ENTRIES);
        if entries != Some(values.len()) {
            return bad(format!(
                "its layout {layout:?} does not fit its {} values (at most {MAX_STORED_ENTRIES})",
                values.len()
            ));
        }
        let top = clip_mm * clip_mm;
        if let Some(v) = values.iter().find(|v| !(**v >= 0.0 && **v <= top)) {
            return bad(format!(
                "a value {v} is not a clipped squared distance (0 to {top})"
            ));
        }
        Ok(Self {
            rho0,
            z0,
            cell,
            n_rho,
            n_z,
            bins,
            values,
        })
    }

    pub fn layout(&self) -> TableLayout {
        TableLayout {
            rho0: self.rho0,
            z0: self.z0,
            cell: self.cell,
            n_rho: self.n_rho,
            n_z: self.n_z,
            bins: self.bins,
        }
    }

    /// The values, `[z][ρ][angle]` with every row reversed.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    pub fn bins(&self) -> usize {
        self.bins
    }

    /// Adds the costs of the point `(ρ, φ, z)` (symmetry frame of a half, `phi` in radians) to
    /// `costs[a]` for every revolution `a` of the half: the point, seen from the candidate
    /// turned by `a`, lies at angle `φ − a`. Linear between angle bins, nearest `(ρ, z)` cell.
    /// False (nothing added) outside the table.
    #[inline]
    pub fn add_costs(&self, rho: f32, phi: f32, z: f32, costs: &mut [f32]) -> bool {
        let i = ((rho - self.rho0) / self.cell).round();
        let j = ((z - self.z0) / self.cell).round();
        if !(i >= 0.0 && j >= 0.0) || i as usize >= self.n_rho || j as usize >= self.n_z {
            return false;
        }
        let b = self.bins;
        let row = &self.values[(j as usize * self.n_rho + i as usize) * b..][..b];
        let f = phi.rem_euclid(std::f32::consts::TAU) / std::f32::consts::TAU * b as f32;
        let k0 = (f as usize).min(b - 1);
        let t = f - k0 as f32;
        // The angle φ − a lies between bins k0 − a and k0 + 1 − a; reversed rows hold bin
        // (k0 − a) at index (a − k0) mod b.
        for (k, w) in [(k0, 1.0 - t), ((k0 + 1) % b, t)] {
            let s = (b - k) % b;
            let (head, tail) = costs.split_at_mut(b - s);
            for (c, v) in head.iter_mut().zip(&row[s..]) {
                *c += w * v;
            }
            for (c, v) in tail.iter_mut().zip(&row[..s]) {
                *c += w * v;
            }
        }
        true
    }

    /// The cost of the point `(ρ, φ, z)` as the half's own frame sees it (revolution 0),
    /// nearest cell and angle bin; `None` outside the table.
    pub fn cost(&self, rho: f32, phi: f32, z: f32) -> Option<f32> {
        let i = ((rho - self.rho0) / self.cell).round();
        let j = ((z - self.z0) / self.cell).round();
        if !(i >= 0.0 && j >= 0.0) || i as usize >= self.n_rho || j as usize >= self.n_z {
            return None;
        }
        let b = self.bins;
        let f = phi.rem_euclid(std::f32::consts::TAU) / std::f32::consts::TAU * b as f32;
        let k = (f.round() as usize) % b;
        // Reversed rows: bin k at index (b − k) mod b.
        Some(self.values[(j as usize * self.n_rho + i as usize) * b + (b - k) % b])
    }

    /// Table entries in all (memory: 4 bytes each).
    pub fn entries(&self) -> usize {
        self.values.len()
    }
}
