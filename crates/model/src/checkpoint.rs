//! Model folders: `model.safetensors` (the weights) beside `model.json` (the model config, the
//! object spec it was trained for and its BOP obj_id), so a model can be rebuilt from the folder
//! alone and can never serve another part silently.

use std::path::Path;

use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use opde_data::ObjectSpec;
use opde_eval::Temperatures;
use serde::{Deserialize, Serialize};

use crate::certification::{Certification, DataRef};
use crate::network::PoseNet;
use crate::{ModelConfig, ModelError};

pub const MODEL_FORMAT: &str = "opde-model/1";
pub const WEIGHTS_FILE: &str = "model.safetensors";
pub const META_FILE: &str = "model.json";

/// What `model.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelMeta {
    pub format: String,
    pub config: ModelConfig,
    pub object: ObjectSpec,
    #[serde(default)]
    pub obj_id: Option<u32>,
    /// The temperatures that calibrate the logits, fitted on held-out data (`opde calibrate`);
    /// none: the raw softmax.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<Calibration>,
    /// Certified decision thresholds (`opde calibrate` on a `cal/` split); none: every rule
    /// decides at τ = 0.99, uncertified.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub certification: Option<Certification>,
    /// The part's revolution-invariant body, for a model whose config refines the axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub revolution_body: Option<crate::BodyProfile>,
    /// The geometric evidence term (`opde calibrate --evidence`), with the part's mesh in the
    /// folder as `part.ply`; none: the network alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub evidence: Option<crate::EvidenceTerm>,
}

/// How a model's temperatures were fitted (kept in `model.json` for provenance); see
/// `opde_eval::Temperatures` for what each divides.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub revolution_temperature: f32,
    pub reflection_temperature: f32,
    /// The held-out split the temperatures were fitted on, and how many cases it gave.
    pub data: DataRef,
    pub split: String,
    pub cases: usize,
    /// Mean −ln p(true bin) and −ln p(true reflection) of those cases, before and after.
    pub nll_before: f64,
    pub nll_after: f64,
    pub reflection_nll_before: f64,
    pub reflection_nll_after: f64,
}

impl ModelMeta {
    /// The temperatures the logits are calibrated with (1 and 1 uncalibrated).
    pub fn temperatures(&self) -> Temperatures {
        self.calibration
            .as_ref()
            .map_or(Temperatures::default(), |c| Temperatures {
                revolution: c.revolution_temperature,
                reflection: c.reflection_temperature,
            })
    }

    /// Whether the model scores by the part's geometry alone (the evidence term without the
    /// network): such a folder needs no weights.
    pub fn geometry_only(&self) -> bool {
        matches!(self.evidence, Some(t) if !t.network)
    }

    /// One line on the calibration, for output headers.
    pub fn calibration_note(&self) -> String {
        match &self.calibration {
            Some(c) => format!(
                "temperatures fitted on {}: T {:.2} revolution, {:.2} reflection",
                match &c.data {
                    DataRef::Legacy(path) => format!("{path}/{}", c.split),
                    d => d.describe(),
                },
                c.revolution_temperature,
                c.reflection_temperature
            ),
            None => "uncalibrated".into(),
        }
    }

    /// Writes `model.json` into a model folder (the weights stay as they are).
    pub fn write(&self, dir: &Path) -> Result<(), ModelError> {
        let json = serde_json::to_string_pretty(self).map_err(|e| err(dir, e.to_string()))?;
        let meta_path = dir.join(META_FILE);
        std::fs::write(&meta_path, json + "\n")
            .map_err(|e| err(&meta_path, format!("cannot write: {e}")))
    }
}

fn err(path: &Path, message: impl Into<String>) -> ModelError {
    ModelError::Checkpoint {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// Writes the weights and the metadata into `dir` (created when missing).
pub fn save_model(dir: &Path, net: &PoseNet, meta: &ModelMeta) -> Result<(), ModelError> {
    std::fs::create_dir_all(dir)
        .map_err(|e| err(dir, format!("cannot create the model folder: {e}")))?;
    let weights = dir.join(WEIGHTS_FILE);
    let mut store = SafetensorsStore::from_bytes(None);
    net.save_into(&mut store)
        .map_err(|e| err(&weights, format!("cannot encode the weights: {e}")))?;
    let bytes = store
        .get_bytes()
        .map_err(|e| err(&weights, format!("cannot encode the weights: {e}")))?;
    std::fs::write(&weights, sorted_header(&weights, bytes)?)
        .map_err(|e| err(&weights, format!("cannot write the weights: {e}")))?;
    meta.write(dir)
}

/// The safetensors bytes with their header's keys in sorted order (burn writes its metadata
/// from a hash map, so two saves of the same weights differed in their header bytes). The data
/// and the header's length stay as they are.
fn sorted_header(path: &Path, mut bytes: Vec<u8>) -> Result<Vec<u8>, ModelError> {
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n])
        .map_err(|e| err(path, format!("burn wrote an unreadable header: {e}")))?;
    // serde_json's map is ordered by key; pad with spaces to the same length.
    let mut sorted = serde_json::to_vec(&header).map_err(|e| err(path, e.to_string()))?;
    if sorted.len() > n {
        return Err(err(path, "the sorted header is longer than burn's"));
    }
    sorted.resize(n, b' ');
    bytes[8..8 + n].copy_from_slice(&sorted);
    Ok(bytes)
}

/// Reads a model folder: rebuilds the network from `model.json`'s config and loads the weights.
/// A model that scores by the part's geometry alone ([`ModelMeta::geometry_only`]) may come
/// without weights (`opde onboard --minutes 0` makes one): then no network.
pub fn load_model(dir: &Path, device: &Device) -> Result<(Option<PoseNet>, ModelMeta), ModelError> {
    let meta_path = dir.join(META_FILE);
    let text = std::fs::read(&meta_path).map_err(|e| {
        err(
            &meta_path,
            format!("cannot read the model metadata: {e} (is this a model folder?)"),
        )
    })?;
    let meta: ModelMeta = serde_json::from_slice(&text)
        .map_err(|e| err(&meta_path, format!("invalid model metadata: {e}")))?;
    let t = meta.temperatures();
    let (lo, hi) = opde_eval::TEMPERATURE_RANGE;
    if ![t.revolution, t.reflection]
        .iter()
        .all(|&t| (lo..=hi).contains(&(t as f64)))
    {
        return Err(err(
            &meta_path,
            format!(
                "the calibration temperatures are {} (revolution) and {} (reflection): opde calibrate fits them within {lo} to {hi}; rerun opde calibrate",
                t.revolution, t.reflection
            ),
        ));
    }
    if let Some(c) = &meta.certification
        && let Some(why) = c.invalid()
    {
        return Err(err(
            &meta_path,
            format!("its certification is not usable ({why}): rerun opde calibrate"),
        ));
    }
    if meta.format != MODEL_FORMAT {
        return Err(err(
            &meta_path,
            format!(
                "format is {:?}; this opde reads {MODEL_FORMAT:?}",
                meta.format
            ),
        ));
    }
    meta.config
        .validate()
        .map_err(|e| err(&meta_path, e.to_string()))?;
    meta.object
        .validate()
        .map_err(|m| err(&meta_path, format!("object: {m}")))?;
    let weights = dir.join(WEIGHTS_FILE);
    if !weights.exists() {
        if meta.geometry_only() {
            return Ok((None, meta));
        }
        return Err(err(
            &weights,
            "the weights file is missing (the model scores with its network, model.json's evidence says so)",
        ));
    }
    let mut net = meta.config.init(meta.object.keypoints_obj.len(), device)?;
    // Read once: checked here, then handed to burn.
    let bytes = std::fs::read(&weights)
        .map_err(|e| err(&weights, format!("cannot read the weights: {e}")))?;
    check_weights(&weights, &bytes)?;
    let mut store = SafetensorsStore::from_bytes(Some(bytes)).allow_partial(true);
    let result = net
        .load_from(&mut store)
        .map_err(|e| err(&weights, format!("cannot read the weights: {e}")))?;
    if !result.is_success() || !result.missing.is_empty() {
        return Err(err(
            &weights,
            format!(
                "the weights do not fit the config in {META_FILE} (a different config, an older opde, or a damaged file): {} tensors missing ({}), {} errors",
                result.missing.len(),
                result
                    .missing
                    .iter()
                    .take(3)
                    .map(|(name, _)| name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
                result.errors.len()
            ),
        ));
    }
    Ok((
        Some(net.ablated(meta.config.use_offsets, meta.config.use_features)),
        meta,
    ))
}

/// The largest safetensors header read (the shipped models' is 3 KiB).
const MAX_WEIGHTS_HEADER: u64 = 16 << 20;

/// Checks the bytes of a safetensors file (`path` names it in errors) before burn reads them:
/// the header length fits the file, the header is JSON, every tensor is F32 with a shape whose
/// size matches its byte range inside the data, and every weight is finite (NaN weights would
/// quietly turn every pose into "no decision").
pub fn check_weights(path: &Path, bytes: &[u8]) -> Result<(), ModelError> {
    let bad = |m: String| err(path, format!("not a usable safetensors file: {m}"));
    let Some(head) = bytes.get(..8) else {
        return Err(bad(format!(
            "{} bytes is shorter than the 8-byte header length",
            bytes.len()
        )));
    };
    let n = u64::from_le_bytes(head.try_into().expect("8 bytes"));
    if n > MAX_WEIGHTS_HEADER || n > bytes.len() as u64 - 8 {
        return Err(bad(format!(
            "the header length {n} runs past the file's {} bytes (truncated or damaged)",
            bytes.len()
        )));
    }
    let header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..8 + n as usize])
            .map_err(|e| bad(format!("the header is not a JSON object: {e}")))?;
    let data = &bytes[8 + n as usize..];
    for (name, t) in &header {
        if name == "__metadata__" {
            continue;
        }
        let dtype = t.get("dtype").and_then(|d| d.as_str()).unwrap_or("");
        if dtype != "F32" {
            return Err(bad(format!(
                "tensor {name} has dtype {dtype:?}; opde's weights are F32"
            )));
        }
        let shape: Option<Vec<u64>> = t
            .get("shape")
            .and_then(|s| s.as_array())
            .and_then(|s| s.iter().map(|d| d.as_u64()).collect());
        let elements = shape
            .as_deref()
            .and_then(|s| s.iter().try_fold(1u64, |a, &d| a.checked_mul(d)));
        let range: Option<Vec<u64>> = t
            .get("data_offsets")
            .and_then(|s| s.as_array())
            .and_then(|s| s.iter().map(|d| d.as_u64()).collect());
        let (Some(elements), Some([begin, end])) = (
            elements,
            range.as_deref().and_then(|r| <[u64; 2]>::try_from(r).ok()),
        ) else {
            return Err(bad(format!(
                "tensor {name} lacks a whole shape or data_offsets"
            )));
        };
        if begin > end || end > data.len() as u64 || elements.checked_mul(4) != Some(end - begin) {
            return Err(bad(format!(
                "tensor {name}: shape {:?} and bytes {begin}..{end} of {} do not agree",
                shape.unwrap_or_default(),
                data.len()
            )));
        }
        let values = &data[begin as usize..end as usize];
        if let Some(i) = values
            .chunks_exact(4)
            .position(|b| !f32::from_le_bytes(b.try_into().expect("4 bytes")).is_finite())
        {
            return Err(err(
                path,
                format!(
                    "tensor {name} holds a NaN or infinite weight (element {i}): the training diverged or the file is damaged; retrain or restore the model"
                ),
            ));
        }
    }
    Ok(())
}

/// Checks that `given` is the object the model was trained for: the same mesh, radius and
/// symmetry frame (the grid's bins are defined in it). Keypoints may differ: they are the
/// model's (kept in its `model.json`), not the part's.
pub fn check_object(meta: &ModelMeta, given: &ObjectSpec) -> Result<(), ModelError> {
    let m = &meta.object;
    let what = if m.mesh.sha256 != given.mesh.sha256 {
        Some("meshes")
    } else if m.obj_from_sym != given.obj_from_sym {
        Some("symmetry frames")
    } else if m.radius_mm != given.radius_mm {
        Some("radii")
    } else {
        None
    };
    match what {
        Some(what) => Err(ModelError::WrongObject {
            model: m.name.clone(),
            given: given.name.clone(),
            what,
        }),
        None => Ok(()),
    }
}
