//! opde's pose-distribution network: its configuration, its input stage (crop, resample,
//! normalise, candidate keypoints and their nearest crop points, outside autodiff) and the burn
//! network (DGCNN encoder, keypoint aggregator, head) that scores every candidate.

mod allocator;
pub mod bop_views;
mod certification;
pub mod checkpoint;
mod config;
mod decision_rules;
mod device;
mod error;
mod evidence;
pub mod evidence_store;
pub mod input;
pub mod network;
mod predict;
mod refinement;
pub mod train;

pub use allocator::keep_freed_memory;
pub use certification::{Certification, CertifiedRule, DataRef, Envelope, not_certified_reason};
pub use checkpoint::{Calibration, ModelMeta, check_object, load_model, save_model};
pub use config::{EncoderKind, ModelConfig};
pub use device::{Device, device_by_name};
pub use error::ModelError;
pub use evidence::{
    EvidenceTerm, GeometricEvidence, PART_FILE, TableSource, ends_gate, ends_margin_nats,
};
pub use input::{Axes, InputTimes, PreparedInput, candidate_keypoints, prepare, prepare_for};
pub use network::{CpuGrads, CpuNet, DropoutMasks, InputTensors, LossTerms, NetTimes, PoseNet};
pub use predict::{Prediction, Predictor, StageTimes};
pub use refinement::{
    AxisRefiner, BodyProfile, FitMeasure, best_half_behind_share, best_half_end_support,
    best_half_rms_mm, gate, worse_half,
};
