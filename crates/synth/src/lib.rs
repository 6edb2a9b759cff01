//! opde's synthetic bin-picking data: procedural benchmark parts, a physics drop into a bin,
//! a simulated depth sensor with realistic noise, and BOP output.

pub mod bin;
pub mod camera;
pub mod dataset;
mod error;
pub mod noise;
pub mod object;
pub mod parts;
pub mod physics;
pub mod preview;
pub mod render;
pub mod scene;
pub mod writer;

pub use dataset::{SceneReport, Summary, SynthConfig, generate, generate_scene};
pub use error::SynthError;
