//! The geometric evidence term (docs/evidence.md): every candidate's log-likelihood of the crop
//! under the part's mesh posed as the candidate (`opde_geom::evidence`), added to the network's
//! logits with a weight `opde calibrate --evidence` fits on held-out data (a product of
//! experts), or used alone as the geometric reference. The mesh lives in the model folder as
//! `part.ply`, checked against the spec's hash when the model loads; the cue band's cost table
//! beside it as `part-evidence.bin` (`evidence_store`), rebuilt from the mesh when it is
//! missing, stale or damaged.

use std::path::Path;

use opde_data::ObjectSpec;
use opde_eval::log_sum_exp;
use opde_geom::evidence::{EvidenceConfig, PartEvidence};
use opde_geom::nalgebra::Point3;
use opde_geom::refine::RevolutionBody;
use opde_geom::{CandidateGrid, TriMesh};
use serde::{Deserialize, Serialize};

use crate::evidence_store::{self, NotStored, TableKey};
use crate::{BodyProfile, ModelError, PreparedInput};

/// The part's mesh in a model folder with an evidence term.
pub const PART_FILE: &str = "part.ply";

/// How a model scores with the evidence: `model.json`'s `evidence`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvidenceTerm {
    /// Whether the network's logits are part of the score (false: the geometric reference,
    /// the evidence alone).
    pub network: bool,
    /// The evidence's weight in the raw logits (before the temperatures): the revolution within
    /// each reflection half, and the halves' masses unless `reflection_weight` is set.
    pub weight: f32,
    /// The evidence's weight in the two reflection halves' masses: `opde calibrate` sets 0 (the
    /// network weighs the halves) unless `--reflection-evidence fit` searches it; absent in
    /// models calibrated before it, which use `weight` for both.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reflection_weight: Option<f32>,
    /// A point's cost stops growing at this distance (mm).
    pub clip_mm: f32,
    /// The scale of a point's squared distance (mm).
    pub sigma_mm: f32,
}

impl EvidenceTerm {
    /// The term with `weight` and the default distances.
    pub fn new(network: bool, weight: f32) -> Self {
        let d = EvidenceConfig::default();
        Self {
            network,
            weight,
            reflection_weight: None,
            clip_mm: d.clip_mm,
            sigma_mm: d.sigma_mm,
        }
    }

    fn config(&self) -> EvidenceConfig {
        EvidenceConfig {
            clip_mm: self.clip_mm,
            sigma_mm: self.sigma_mm,
        }
    }

    /// The evidence's weight in the reflection halves' masses.
    pub fn reflection_weight(&self) -> f32 {
        self.reflection_weight.unwrap_or(self.weight)
    }

    /// The raw logits over a grid of `halves` reflection halves (the network's left out when
    /// the term says so): within each half `network + weight · evidence`, shifted so that the
    /// half's log-sum-exp is that of `network + reflection_weight · evidence`. The revolution
    /// within a half then follows `weight`, the halves' masses `reflection_weight`; with one
    /// weight this is plainly `network + weight · evidence`.
    ///
    /// # Shapes
    /// `network`, `evidence`, the result: `[halves · B]`, half `r`'s bins at `r·B .. (r+1)·B`.
    pub fn combine(&self, network: &[f32], evidence: &[f32], halves: usize) -> Vec<f32> {
        let score = |w: f32, i: usize, e: f32| {
            let n = if self.network { network[i] } else { 0.0 };
            n + w * e
        };
        let mut out: Vec<f32> = evidence
            .iter()
            .enumerate()
            .map(|(i, &e)| score(self.weight, i, e))
            .collect();
        let w_refl = self.reflection_weight();
        // (`is_multiple_of(0)` is false for a non-empty grid; an empty one has no halves)
        if w_refl == self.weight || out.is_empty() || !out.len().is_multiple_of(halves) {
            return out;
        }
        let per = out.len() / halves;
        for (r, half) in out.chunks_mut(per).enumerate() {
            let masses = (r * per..(r + 1) * per).map(|i| score(w_refl, i, evidence[i]) as f64);
            let shift = log_sum_exp(masses) - log_sum_exp(half.iter().map(|&l| l as f64));
            if !shift.is_finite() {
                continue;
            }
            for l in half {
                *l = (*l as f64 + shift) as f32;
            }
        }
        out
    }

    /// One line for the output.
    pub fn describe(&self) -> String {
        let weights = match self.reflection_weight {
            Some(r) if r != self.weight => {
                format!("weight {:.4}, in the reflection {r:.4}", self.weight)
            }
            _ => format!("weight {:.4}", self.weight),
        };
        if self.network {
            format!("network + geometric evidence ({weights})")
        } else {
            format!("geometric evidence alone ({weights})")
        }
    }
}

/// The geometric evidence's log-odds (nats) of end `likelier` against the other: the log-sum-exp
/// of the evidence's log-likelihoods over that reflection half's revolutions minus the other
/// half's (`evidence`: `[2 · B]`, half `r` at `r·B .. (r+1)·B`). Positive when the part's
/// geometry favours that end too; NaN for a grid that is not two halves, a NaN score, or both
/// halves impossible.
///
/// The envelope's ends gate (`Envelope::ends_agree_share`, [`ends_gate`]) refuses a distribution whose likelier end
/// the evidence does not favour: the network read the end from something the mesh does not
/// explain (a block of clutter or a neighbour against the part's plain end, taken for its cue).
pub fn ends_margin_nats(likelier: usize, evidence: &[f32]) -> f32 {
    if likelier > 1 || evidence.is_empty() || !evidence.len().is_multiple_of(2) {
        return f32::NAN;
    }
    let per = evidence.len() / 2;
    let half = |r: usize| log_sum_exp(evidence[r * per..(r + 1) * per].iter().map(|&e| e as f64));
    // Both halves −∞ (nothing explained either way) give NaN: no evidence for the end.
    (half(likelier) - half(1 - likelier)) as f32
}

/// The ends gate on a margin (`ends_margin_nats`): the evidence must not favour the other end;
/// a NaN margin (no evidence either way) is outside too.
pub fn ends_gate(margin_nats: f32) -> Result<(), ModelError> {
    if margin_nats >= 0.0 {
        Ok(())
    } else {
        Err(ModelError::EndsDisagree { margin_nats })
    }
}

/// Where a model's cost table came from when it loaded.
#[derive(Debug, Clone, PartialEq)]
pub enum TableSource {
    /// Built from the mesh here (a new evidence term).
    Built,
    /// Read from the folder's `part-evidence.bin`.
    Stored,
    /// Rebuilt from `part.ply` because the stored one was not usable (`saved`: whether the new
    /// one could be written back).
    Rebuilt { why: NotStored, saved: bool },
}

/// A part's evidence, ready to score prepared inputs.
#[derive(Debug, Clone)]
pub struct GeometricEvidence {
    part: PartEvidence,
    key: TableKey,
    source: TableSource,
}

impl GeometricEvidence {
    /// From the part's mesh (object frame) and spec; the body from the model's profile when it
    /// has one, else cut from the mesh.
    pub fn new(
        mesh: &TriMesh,
        spec: &ObjectSpec,
        body: Option<&BodyProfile>,
        grid: &CandidateGrid,
        term: &EvidenceTerm,
    ) -> Result<Self, ModelError> {
        check_mesh(mesh, spec, "the mesh")?;
        Self::of_checked(mesh, spec, body, grid, term)
    }

    /// [`GeometricEvidence::new`] for a mesh whose hash is already checked against the spec.
    fn of_checked(
        mesh: &TriMesh,
        spec: &ObjectSpec,
        body: Option<&BodyProfile>,
        grid: &CandidateGrid,
        term: &EvidenceTerm,
    ) -> Result<Self, ModelError> {
        let frame = spec.frame();
        let body = body_of(mesh, spec, body)?;
        Ok(Self {
            part: PartEvidence::new(mesh, &frame, body, grid, term.config())?,
            key: TableKey::new(spec, grid.revolutions() as usize, term.clip_mm),
            source: TableSource::Built,
        })
    }

    /// The evidence of a model folder: its `part.ply`, checked against `spec`, and its stored
    /// cost table when that was built for this mesh, frame, grid and clip (else the table is
    /// built, and written back where the folder allows: [`GeometricEvidence::source`] says
    /// which).
    pub fn load(
        dir: &Path,
        spec: &ObjectSpec,
        body: Option<&BodyProfile>,
        grid: &CandidateGrid,
        term: &EvidenceTerm,
    ) -> Result<Self, ModelError> {
        let path = dir.join(PART_FILE);
        let mesh = opde_data::read_mesh_unchecked(&path).map_err(|e| {
            ModelError::DamagedModel(format!(
                "the model scores with geometric evidence but its part mesh cannot be read ({e}): restore {} or recalibrate with --evidence none",
                path.display()
            ))
        })?;
        if opde_data::object_spec::mesh_sha256(&mesh) != spec.mesh.sha256 {
            return Err(ModelError::DamagedModel(format!(
                "{} is not the mesh of {:?} (its sha256 differs from the model's spec): restore the folder's own part.ply, or recalibrate with --evidence with on the part's data",
                path.display(),
                spec.name
            )));
        }
        let key = TableKey::new(spec, grid.revolutions() as usize, term.clip_mm);
        let why = match evidence_store::read(dir, &key) {
            Ok(band) => {
                let body = body_of(&mesh, spec, body)?;
                return Ok(Self {
                    part: PartEvidence::from_parts(body, band, grid, term.config())?,
                    key,
                    source: TableSource::Stored,
                });
            }
            Err(why) => why,
        };
        let mut e = Self::of_checked(&mesh, spec, body, grid, term)?;
        let saved = evidence_store::write(dir, &e.key, e.part.cue_table()).is_ok();
        e.source = TableSource::Rebuilt { why, saved };
        Ok(e)
    }

    /// Writes the part's mesh (`part.ply`) and the evidence's cost table
    /// (`part-evidence.bin`) into a model folder.
    pub fn save(&self, dir: &Path, mesh: &TriMesh, spec: &ObjectSpec) -> Result<(), ModelError> {
        check_mesh(mesh, spec, "the mesh")?;
        if TableKey::new(spec, self.key.revolutions, self.key.clip_mm) != self.key {
            return Err(ModelError::WrongObject {
                model: spec.name.clone(),
                given: "this evidence".into(),
                what: "frames",
            });
        }
        opde_data::ply::write_ply_mesh(&dir.join(PART_FILE), mesh)?;
        evidence_store::write(dir, &self.key, self.part.cue_table()).map_err(|e| {
            ModelError::Checkpoint {
                path: dir.join(evidence_store::TABLE_FILE).display().to_string(),
                message: format!("cannot write: {e}"),
            }
        })
    }

    /// Removes a folder's evidence files (a model calibrated without evidence).
    pub fn remove(dir: &Path) -> std::io::Result<()> {
        for f in [PART_FILE, evidence_store::TABLE_FILE] {
            match std::fs::remove_file(dir.join(f)) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
                _ => {}
            }
        }
        Ok(())
    }

    /// Where the cost table came from.
    pub fn source(&self) -> &TableSource {
        &self.source
    }

    /// One line about the evidence: the cue band and the size of its cost table.
    pub fn summary(&self) -> String {
        match self.part.band() {
            None => "no cue: every revolution of a half scores alike".into(),
            Some(b) => {
                let n = self.part.table_entries();
                format!(
                    "cue band ρ {:.2}–{:.2} mm, z {:.2}–{:.2} mm (symmetry frame); cost table {n} entries ({:.1} MB)",
                    b.rho.0,
                    b.rho.1,
                    b.z.0,
                    b.z.1,
                    n as f64 * 4.0 / 1e6
                )
            }
        }
    }

    /// How many of the crop points `crop_cam` (camera frame, mm: [`PreparedInput::crop_cam`],
    /// or [`Predictor::crop`](crate::Predictor::crop) where no input could be prepared) the cue
    /// alone explains for the part at `cam_from_sym` (e.g. the truth, for a breakdown by cue
    /// visibility).
    pub fn cue_points(&self, crop_cam: &[Point3<f32>], cam_from_sym: &opde_geom::Pose) -> usize {
        self.part.cue_points(crop_cam, cam_from_sym)
    }

    /// Every candidate's log-likelihood of the input's crop (grid index order).
    pub fn log_likelihoods(&self, x: &PreparedInput) -> Vec<f32> {
        self.part.log_likelihoods(&x.crop_cam, &x.halves)
    }
}

fn body_of(
    mesh: &TriMesh,
    spec: &ObjectSpec,
    body: Option<&BodyProfile>,
) -> Result<RevolutionBody, ModelError> {
    Ok(match body {
        Some(p) => RevolutionBody::from_profile(p.points.clone(), p.cell_mm)?,
        None => RevolutionBody::new(mesh, &spec.frame())?,
    })
}

fn check_mesh(mesh: &TriMesh, spec: &ObjectSpec, what: &str) -> Result<(), ModelError> {
    if opde_data::object_spec::mesh_sha256(mesh) != spec.mesh.sha256 {
        return Err(ModelError::WrongObject {
            model: spec.name.clone(),
            given: what.into(),
            what: "meshes",
        });
    }
    Ok(())
}
