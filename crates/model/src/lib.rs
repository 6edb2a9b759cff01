//! opde's pose-distribution network. So far: its configuration and its input stage (crop,
//! resample, normalise, candidate keypoints and their nearest crop points), which runs outside
//! autodiff. The burn network (encoder, aggregator, head) is the next step of issue 4.

mod config;
mod error;
pub mod input;

pub use config::{EncoderKind, ModelConfig};
pub use error::ModelError;
pub use input::{PreparedInput, candidate_keypoints, prepare};
