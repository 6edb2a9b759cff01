//! opde's pose-distribution network: its configuration, its input stage (crop, resample,
//! normalise, candidate keypoints and their nearest crop points, outside autodiff) and the burn
//! network (DGCNN encoder, keypoint aggregator, head) that scores every candidate.

pub mod checkpoint;
mod config;
mod error;
pub mod input;
pub mod network;

pub use checkpoint::{ModelMeta, check_object, load_model, save_model};
pub use config::{EncoderKind, ModelConfig};
pub use error::ModelError;
pub use input::{PreparedInput, candidate_keypoints, prepare};
pub use network::{InputTensors, PoseNet};
