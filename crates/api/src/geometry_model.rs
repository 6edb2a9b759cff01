//! A model without training: the part's geometry alone scores the candidates (the geometric
//! evidence about refined axes, docs/evidence.md). Made from a dataset's part in seconds, with no
//! network and no weights file, then calibrated and certified like any model (`opde calibrate`
//! fits its temperatures and certifies its thresholds; its evidence stays alone). This is
//! `opde onboard --minutes 0` and `opde train --geometry-only`.
//!
//! ```no_run
//! use opde_api::geometry_model::{GeometryModelSettings, geometry_model};
//! # fn main() -> Result<(), opde_api::ApiError> {
//! let s = GeometryModelSettings::new("data/part".as_ref(), "models/part".as_ref());
//! let meta = geometry_model(&s)?;
//! assert!(meta.geometry_only());
//! # Ok(()) }
//! ```

use std::path::{Path, PathBuf};

use opde_data::bop::BopDataset;
use opde_geom::CandidateGrid;
use opde_model::checkpoint::{MODEL_FORMAT, WEIGHTS_FILE};
use opde_model::{AxisRefiner, EvidenceTerm, GeometricEvidence, ModelConfig, ModelMeta};

use crate::error::{ApiError, Result};

/// Where the part comes from and how its crops are taken.
#[derive(Debug, Clone, PartialEq)]
pub struct GeometryModelSettings {
    /// An `opde synth` dataset (its `models/` holds the part's mesh and spec).
    pub data: PathBuf,
    /// The model folder written (created; an existing model there is replaced).
    pub out: PathBuf,
    pub obj_id: Option<u32>,
    /// The model config whose crop, points and grid the model uses (`cpu` or `paper`): the same
    /// as a trained model's, so the two score the same crops.
    pub config: String,
}

impl GeometryModelSettings {
    pub fn new(data: &Path, out: &Path) -> Self {
        Self {
            data: data.to_path_buf(),
            out: out.to_path_buf(),
            obj_id: None,
            config: "cpu".into(),
        }
    }
}

/// Writes the model folder (`model.json`, `part.ply`, the evidence table) and returns its
/// metadata: the axis refined about the part's revolution-invariant body, the evidence alone,
/// uncalibrated (every rule decides at τ 0.99, uncertified, until `opde calibrate`).
pub fn geometry_model(s: &GeometryModelSettings) -> Result<ModelMeta> {
    let mut config = ModelConfig::by_name(&s.config)?;
    config.refine_axis = true;
    config.validate()?;
    let ds = BopDataset::new(&s.data);
    let (obj_id, spec) = ds.object(s.obj_id)?;
    let mesh = opde_data::read_mesh(&ds.model_path(obj_id))?;
    let body = AxisRefiner::from_mesh(&mesh, &spec.frame())?.profile();
    let grid = CandidateGrid::new(config.grid_step_deg)?;
    let term = EvidenceTerm::new(false, 1.0);
    let evidence = GeometricEvidence::new(&mesh, &spec, Some(&body), &grid, &term)?;
    let meta = ModelMeta {
        format: MODEL_FORMAT.into(),
        config,
        object: spec,
        obj_id: Some(obj_id),
        calibration: None,
        certification: None,
        revolution_body: Some(body),
        evidence: Some(term),
    };
    std::fs::create_dir_all(&s.out).map_err(|e| ApiError::write(&s.out, e))?;
    // Weights left from a trained model in the folder would be another model's.
    let weights = s.out.join(WEIGHTS_FILE);
    if weights.exists() {
        std::fs::remove_file(&weights).map_err(|e| ApiError::write(&weights, e))?;
    }
    evidence.save(&s.out, &mesh, &meta.object)?;
    meta.write(&s.out)?;
    Ok(meta)
}
