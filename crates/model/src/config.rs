//! The model configuration: saved as JSON beside the weights and used to rebuild the model.
//! Two named configurations: `paper` (the paper's network) and `cpu` (lighter, for this
//! machine). The input-stage fields are used by [`crate::input`], the rest by the network.

use serde::{Deserialize, Serialize};

use crate::ModelError;

/// Which per-point encoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EncoderKind {
    /// The paper's DGCNN (KeyMatchNet layout, k = 20, GroupNorm(32), LeakyReLU(0.2)).
    Dgcnn,
    /// A lighter DGCNN on a static xyz graph with fewer channels, for the CPU.
    StaticDgcnn,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    pub name: String,
    /// Points in the crop after resampling.
    pub points: usize,
    /// The crop is a sphere of `crop_factor × object radius` around the initial centre.
    pub crop_factor: f32,
    /// Keypoint offsets `x_i − x_j` (normalised units) are multiplied by this before h_x.
    pub offset_scale: f32,
    /// Revolution step of the candidate grid (degrees).
    pub grid_step_deg: f32,
    pub encoder: EncoderKind,
    /// Per-point feature size f.
    pub features: usize,
    /// Neighbours of the EdgeConv graphs.
    pub k: usize,
    /// Width of the keypoint vectors h_x, h_f, ĥ (paper: 64).
    pub key_width: usize,
    /// Width of the head's hidden layers (paper: 256).
    pub head_width: usize,
    /// Dropout after each hidden head layer, and keypoint dropout (training only).
    pub dropout: f32,
    pub keypoint_dropout: f32,
    /// Fewest points the crop must hold.
    pub min_points: usize,
    /// Ablations (the paper's Table III): drop the spatial term h_x or the feature term h_f.
    #[serde(default = "yes")]
    pub use_offsets: bool,
    #[serde(default = "yes")]
    pub use_features: bool,
    /// Candidates revolve about each reflection half's refined axis (docs/refinement.md);
    /// absent in models made before it existed, which revolve about the initial pose.
    #[serde(default)]
    pub refine_axis: bool,
}

/// Largest crop (the paper's is 4,096 points).
pub const MAX_POINTS: usize = 16_384;
/// Largest EdgeConv neighbourhood (the paper's is 20).
pub const MAX_K: usize = 64;
/// Largest feature, keypoint or head width (the paper's largest is 512).
pub const MAX_WIDTH: usize = 2_048;

fn yes() -> bool {
    true
}

impl ModelConfig {
    /// The paper's configuration: N = 4096, DGCNN with f = 512.
    pub fn paper() -> Self {
        Self {
            name: "paper".into(),
            points: 4096,
            crop_factor: 1.5,
            offset_scale: 10.0,
            grid_step_deg: 1.0,
            encoder: EncoderKind::Dgcnn,
            features: 512,
            k: 20,
            key_width: 64,
            head_width: 256,
            dropout: 0.1,
            keypoint_dropout: 0.1,
            min_points: 32,
            use_offsets: true,
            use_features: true,
            refine_axis: false,
        }
    }

    /// The CPU configuration: N = 1024, the static-graph DGCNN with f = 128, and keypoint
    /// vectors of 32 instead of 64 (the aggregator's 23k keypoint rows and the head's first
    /// layer cost half; docs/performance.md has the timings, docs/training.md the equal-budget
    /// comparison with 64).
    pub fn cpu() -> Self {
        Self {
            name: "cpu".into(),
            points: 1024,
            encoder: EncoderKind::StaticDgcnn,
            features: 128,
            key_width: 32,
            ..Self::paper()
        }
    }

    pub fn by_name(name: &str) -> Result<Self, ModelError> {
        match name {
            "paper" => Ok(Self::paper()),
            "cpu" => Ok(Self::cpu()),
            other => Err(ModelError::Config(format!(
                "unknown config {other:?}: expected cpu or paper"
            ))),
        }
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |m: String| Err(ModelError::Config(m));
        if self.points < self.min_points || self.min_points == 0 {
            return bad(format!(
                "points ({}) must be ≥ min_points ({}) ≥ 1",
                self.points, self.min_points
            ));
        }
        if !(self.crop_factor.is_finite() && self.crop_factor >= 1.0) {
            return bad(format!(
                "crop_factor must be ≥ 1 (the crop must hold the whole part), got {}",
                self.crop_factor
            ));
        }
        if !(self.offset_scale.is_finite() && self.offset_scale > 0.0) {
            return bad(format!(
                "offset_scale must be positive, got {}",
                self.offset_scale
            ));
        }
        if self.k == 0 || self.k > self.min_points {
            return bad(format!(
                "k ({}) must be within 1..=min_points ({})",
                self.k, self.min_points
            ));
        }
        if self.features == 0 || self.key_width == 0 || self.head_width == 0 {
            return bad("features, key_width and head_width must be positive".into());
        }
        // Bounds well above the paper's sizes: a model.json asking for more is damaged or
        // hostile, and would make inference allocate gigabytes.
        for (name, value, max) in [
            ("points", self.points, MAX_POINTS),
            ("k", self.k, MAX_K),
            ("features", self.features, MAX_WIDTH),
            ("key_width", self.key_width, MAX_WIDTH),
            ("head_width", self.head_width, MAX_WIDTH),
        ] {
            if value > max {
                return bad(format!("{name} is {value}; at most {max} is supported"));
            }
        }
        // The encoder's last block is GroupNorm(32) over `features` channels.
        if self.features > 32 && !self.features.is_multiple_of(32) {
            return bad(format!(
                "features is {}: above 32 it must be a multiple of 32 (GroupNorm's 32 groups)",
                self.features
            ));
        }
        if !(self.crop_factor <= 10.0 && self.offset_scale <= 1e4) {
            return bad(format!(
                "crop_factor {} (at most 10) or offset_scale {} (at most 10⁴) is out of range",
                self.crop_factor, self.offset_scale
            ));
        }
        for (name, p) in [
            ("dropout", self.dropout),
            ("keypoint_dropout", self.keypoint_dropout),
        ] {
            if !(0.0..1.0).contains(&p) {
                return bad(format!("{name} must be within [0, 1), got {p}"));
            }
        }
        opde_geom::CandidateGrid::new(self.grid_step_deg)?;
        Ok(())
    }

    /// The candidate grid the model scores (its `grid_step_deg`).
    pub fn grid(&self) -> Result<opde_geom::CandidateGrid, ModelError> {
        Ok(opde_geom::CandidateGrid::new(self.grid_step_deg)?)
    }
}
