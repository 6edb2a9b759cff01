//! Geometric evidence for every candidate: how well the part, posed as the candidate, explains
//! the crop's points (a robust sum of their squared distances to its surface). The reference
//! for what a view says about the revolution, and a term the learned score can be combined with.
//!
//! Exact and fast by the part's symmetry: a candidate `(r, a)` is half `r`'s refined axis
//! turned by `a`, so a point's `(ρ, z)` in half `r`'s symmetry frame is the same for all its
//! revolutions. Points outside the **cue band** (the `(ρ, z)` ranges where the surface is not
//! revolution-invariant, widened by the clip distance) are as far from every revolution's
//! surface as from the revolution-invariant body: one body lookup per point and half. A band
//! point costs every revolution at once through the [`CueTable`] (its costs at each angle of
//! the grid, precomputed from the mesh): one shifted row per point.

mod table;

pub use table::{CueTable, MAX_STORED_ENTRIES, TableLayout};

use nalgebra::{Point3, UnitQuaternion, Vector3};

use crate::mesh::{MeshDistance, TriMesh, sample_surface};
use crate::refine::{AxisHalves, RevolutionBody};
use crate::{CandidateGrid, GeomError, SymmetryFrame};

/// Revolutions (degrees) a surface sample is turned by to test whether it lies on a cue; off
/// the common n-fold angles so that a single cue cannot hide.
const CUE_TEST_DEG: [f32; 6] = [29.0, 73.0, 131.0, 180.0, 227.0, 307.0];
/// A sample is on a cue when one of those revolutions moves it this far off the surface (mm).
const CUE_MIN_MM: f32 = 0.3;
/// Surface samples the cue band is found from.
const CUE_SAMPLES: usize = 20_000;
const CUE_SEED: u64 = 0x6576_6964;
/// Bumped whenever the band or the table would come out differently for the same mesh, frame,
/// grid and clip: a stored table of another version is rebuilt.
pub const TABLE_VERSION: u32 = 1;
/// A crop point on the cue: this close to the mesh and farther than this from the body (mm).
pub const CUE_POINT_MM: f32 = 0.3;

/// How the evidence weighs a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvidenceConfig {
    /// The distance a point's cost stops growing at (mm): a neighbour's point or an outlier
    /// costs every candidate the same.
    pub clip_mm: f32,
    /// The scale of a point's squared distance (mm): cost `min(d, clip)² / (2 σ²)`.
    pub sigma_mm: f32,
}

impl Default for EvidenceConfig {
    fn default() -> Self {
        Self {
            clip_mm: 1.0,
            sigma_mm: 0.25,
        }
    }
}

/// The `(ρ, z)` ranges (mm, symmetry frame) where a point may be nearer some revolution's
/// surface than the body's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CueBand {
    pub rho: (f32, f32),
    pub z: (f32, f32),
}

impl CueBand {
    #[inline]
    fn holds(&self, rho: f32, z: f32) -> bool {
        rho >= self.rho.0 && rho <= self.rho.1 && z >= self.z.0 && z <= self.z.1
    }
}

/// A part's geometric evidence: its body, its cue band and the band's cost table, all in the
/// symmetry frame, for one candidate grid.
#[derive(Debug, Clone)]
pub struct PartEvidence {
    body: RevolutionBody,
    /// `None` for a part without a cue: every revolution then explains the view alike.
    band: Option<(CueBand, CueTable)>,
    grid: CandidateGrid,
    cfg: EvidenceConfig,
}

impl PartEvidence {
    /// The evidence of `mesh` (object frame, mm) about `frame`'s axis, with its body, for the
    /// candidates of `grid`: finds the cue band and builds its cost table.
    pub fn new(
        mesh: &TriMesh,
        frame: &SymmetryFrame,
        body: RevolutionBody,
        grid: &CandidateGrid,
        cfg: EvidenceConfig,
    ) -> Result<Self, GeomError> {
        mesh.validate()?;
        check_config(&cfg)?;
        let sym_mesh = mesh.transformed(&frame.sym_from_obj());
        let band = cue_band(&sym_mesh, &cfg)?.map(|band| {
            let table = CueTable::new(&sym_mesh, &band, grid.revolutions() as usize, cfg.clip_mm);
            (band, table)
        });
        Ok(Self {
            body,
            band,
            grid: *grid,
            cfg,
        })
    }

    /// The evidence from a band and table built before (by [`PartEvidence::new`] for the same
    /// mesh, frame, grid and clip, e.g. stored beside a model): checks that they fit the grid
    /// and the clip, not that they are the mesh's.
    pub fn from_parts(
        body: RevolutionBody,
        band: Option<(CueBand, CueTable)>,
        grid: &CandidateGrid,
        cfg: EvidenceConfig,
    ) -> Result<Self, GeomError> {
        check_config(&cfg)?;
        if let Some((b, t)) = &band {
            let finite = [b.rho.0, b.rho.1, b.z.0, b.z.1]
                .iter()
                .all(|v| v.is_finite());
            if !(finite && b.rho.0 >= 0.0 && b.rho.0 <= b.rho.1 && b.z.0 <= b.z.1) {
                return Err(GeomError::BadEvidenceTable(format!(
                    "its band {b:?} is empty or not finite"
                )));
            }
            if t.bins() != grid.revolutions() as usize {
                return Err(GeomError::BadEvidenceTable(format!(
                    "it has {} angle bins but the grid {} revolutions",
                    t.bins(),
                    grid.revolutions()
                )));
            }
        }
        Ok(Self {
            body,
            band,
            grid: *grid,
            cfg,
        })
    }

    /// The cue band and its table, `None` for a part without a cue.
    pub fn cue_table(&self) -> Option<(CueBand, &CueTable)> {
        self.band.as_ref().map(|(b, t)| (*b, t))
    }

    /// The cue band, `None` for a part without a cue.
    pub fn band(&self) -> Option<CueBand> {
        self.band.as_ref().map(|(b, _)| *b)
    }

    /// Entries of the cue band's cost table (4 bytes each; 0 without a cue).
    pub fn table_entries(&self) -> usize {
        self.band.as_ref().map_or(0, |(_, t)| t.entries())
    }

    pub fn config(&self) -> &EvidenceConfig {
        &self.cfg
    }

    /// How many of `points_cam` the cue alone explains for the part at `cam_from_sym`: within
    /// [`CUE_POINT_MM`] of the mesh and farther than that from the revolution-invariant body
    /// (a recess floor, a tack's top). A view with a handful of them shows the cue.
    pub fn cue_points(&self, points_cam: &[Point3<f32>], cam_from_sym: &crate::Pose) -> usize {
        let Some((band, table)) = &self.band else {
            return 0;
        };
        let sym_from_cam = cam_from_sym.inverse();
        points_cam
            .iter()
            .filter(|p| {
                let q = sym_from_cam * *p;
                let rho = q.x.hypot(q.y);
                if !band.holds(rho, q.z) {
                    return false;
                }
                let on_mesh = table
                    .cost(rho, q.y.atan2(q.x), q.z)
                    .is_some_and(|c| c < CUE_POINT_MM * CUE_POINT_MM);
                let off_body = self
                    .body
                    .nearest(rho, q.z)
                    .is_none_or(|b| (rho - b.rho).hypot(q.z - b.z) > CUE_POINT_MM);
                on_mesh && off_body
            })
            .count()
    }

    /// The log-likelihood of every candidate of the grid (its index order), up to one
    /// constant: `−Σ min(d, clip)² / (2σ²)` over `points_cam` (the crop, camera frame, mm), `d`
    /// the point's distance to the part posed as the candidate about `halves`.
    pub fn log_likelihoods(&self, points_cam: &[Point3<f32>], halves: &AxisHalves) -> Vec<f32> {
        let clip = self.cfg.clip_mm;
        let scale = -1.0 / (2.0 * self.cfg.sigma_mm * self.cfg.sigma_mm);
        let revolutions = self.grid.revolutions() as usize;
        let mut out = vec![0.0f32; self.grid.len()];
        for (r, cam_from_sym) in halves.cam_from_sym.iter().enumerate() {
            let sym_from_cam = cam_from_sym.inverse();
            let half = &mut out[r * revolutions..(r + 1) * revolutions];
            let mut body_cost = 0.0f32;
            for p in points_cam {
                let q = sym_from_cam * p;
                let rho = q.x.hypot(q.y);
                if let Some((band, table)) = &self.band
                    && band.holds(rho, q.z)
                    && table.add_costs(rho, q.y.atan2(q.x), q.z, half)
                {
                    continue;
                }
                let d = self
                    .body
                    .nearest(rho, q.z)
                    .map_or(clip, |b| (rho - b.rho).hypot(q.z - b.z));
                body_cost += d.min(clip).powi(2);
            }
            for c in half.iter_mut() {
                *c = scale * (*c + body_cost);
            }
        }
        out
    }
}

fn check_config(cfg: &EvidenceConfig) -> Result<(), GeomError> {
    let positive = |v: f32| v.is_finite() && v > 0.0;
    if !(positive(cfg.clip_mm) && positive(cfg.sigma_mm)) {
        return Err(GeomError::BadEvidenceConfig(format!("{cfg:?}")));
    }
    Ok(())
}

/// The `(ρ, z)` ranges of `sym_mesh`'s surface (symmetry frame) that some revolution moves off
/// the surface, widened by the clip; `None` for a mesh without a cue.
fn cue_band(sym_mesh: &TriMesh, cfg: &EvidenceConfig) -> Result<Option<CueBand>, GeomError> {
    let distance = MeshDistance::new(sym_mesh);
    let samples = sample_surface(sym_mesh, CUE_SAMPLES, CUE_SEED)?.points;
    let turns: Vec<UnitQuaternion<f32>> = CUE_TEST_DEG
        .iter()
        .map(|d| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), d.to_radians()))
        .collect();
    let mut band: Option<CueBand> = None;
    for p in &samples {
        if turns
            .iter()
            .any(|t| distance.distance(&(t * p)) >= CUE_MIN_MM)
        {
            let rho = p.x.hypot(p.y);
            let b = band.get_or_insert(CueBand {
                rho: (rho, rho),
                z: (p.z, p.z),
            });
            b.rho = (b.rho.0.min(rho), b.rho.1.max(rho));
            b.z = (b.z.0.min(p.z), b.z.1.max(p.z));
        }
    }
    let w = cfg.clip_mm;
    Ok(band.map(|b| CueBand {
        rho: ((b.rho.0 - w).max(0.0), b.rho.1 + w),
        z: (b.z.0 - w, b.z.1 + w),
    }))
}
