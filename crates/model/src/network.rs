//! The pose-distribution network (paper § Method): a DGCNN per-point encoder, the keypoint
//! aggregator (h_x, h_f, ĥ) and the MLP head, scoring every candidate of the grid at once.
//! Backend-agnostic: burn picks the backend from the `Device`.

use burn::nn::{GroupNorm, GroupNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{gelu, leaky_relu};
use burn::tensor::{Int, TensorData};

use crate::ModelError;
use crate::config::{EncoderKind, ModelConfig};
use crate::input::PreparedInput;

const GROUPS: usize = 32;
const SLOPE: f64 = 0.2;
/// Width of the keypoint vectors (h_x, h_f, ĥ) and of the head.
const KEY: usize = 64;
const HEAD: usize = 256;

/// A bias-free 1×1 convolution (a Linear over the channel axis) + GroupNorm(32) + LeakyReLU(0.2).
#[derive(Module, Debug)]
struct ConvBlock {
    linear: Linear,
    norm: GroupNorm,
}

impl ConvBlock {
    fn new(d_in: usize, d_out: usize, device: &Device) -> Self {
        Self {
            linear: LinearConfig::new(d_in, d_out).with_bias(false).init(device),
            norm: GroupNormConfig::new(GROUPS.min(d_out), d_out).init(device),
        }
    }

    /// # Shapes: `[rows, d_in]` → `[rows, d_out]` (GroupNorm over all rows as one sample).
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let y = self.linear.forward(x); // [rows, C]
        let y = self.norm.forward(y.swap_dims(0, 1).unsqueeze_dim::<3>(0)); // [1, C, rows]
        leaky_relu(y.squeeze_dim::<2>(0).swap_dims(0, 1), SLOPE)
    }
}

/// The DGCNN per-point encoder (KeyMatchNet layout, channel widths scaled by `width`).
#[derive(Module, Debug)]
pub struct Dgcnn {
    e1a: ConvBlock,
    e1b: ConvBlock,
    e2a: ConvBlock,
    e2b: ConvBlock,
    e3: ConvBlock,
    global: ConvBlock,
    out: ConvBlock,
    #[module(skip)]
    k: usize,
    #[module(skip)]
    dynamic: bool,
}

impl Dgcnn {
    fn new(cfg: &ModelConfig, device: &Device) -> Self {
        let (c, g) = match cfg.encoder {
            EncoderKind::Dgcnn => (64, 1024),
            EncoderKind::StaticDgcnn => (32, 256),
        };
        Self {
            e1a: ConvBlock::new(12, c, device),
            e1b: ConvBlock::new(c, c, device),
            e2a: ConvBlock::new(2 * c, c, device),
            e2b: ConvBlock::new(c, c, device),
            e3: ConvBlock::new(2 * c, c, device),
            global: ConvBlock::new(3 * c, g, device),
            out: ConvBlock::new(3 * c + g, cfg.features, device),
            k: cfg.k,
            dynamic: cfg.encoder == EncoderKind::Dgcnn,
        }
    }

    /// # Shapes: points `[N, 6]` (xyz + normal), xyz graph `[N, k]` → features `[N, f]`.
    fn forward(&self, points: Tensor<2>, xyz_graph: Tensor<2, Int>) -> Tensor<2> {
        let x1 = edge_conv(&[&self.e1a, &self.e1b], points, xyz_graph.clone());
        let g2 = if self.dynamic {
            feature_graph(x1.clone(), self.k)
        } else {
            xyz_graph.clone()
        };
        let x2 = edge_conv(&[&self.e2a, &self.e2b], x1.clone(), g2);
        let g3 = if self.dynamic {
            feature_graph(x2.clone(), self.k)
        } else {
            xyz_graph
        };
        let x3 = edge_conv(&[&self.e3], x2.clone(), g3);
        let local = Tensor::cat(vec![x1, x2, x3], 1); // [N, 3c]
        let n = local.dims()[0];
        let global = self.global.forward(local.clone()).max_dim(0); // [1, g]
        let global = global.expand([n as i64, -1]); // [N, g]
        self.out.forward(Tensor::cat(vec![local, global], 1))
    }
}

/// EdgeConv: edge features `[x_j − x_i, x_i]` through the blocks, max over the k neighbours.
/// # Shapes: x `[N, C]`, graph `[N, k]` → `[N, C_out]`.
fn edge_conv(blocks: &[&ConvBlock], x: Tensor<2>, graph: Tensor<2, Int>) -> Tensor<2> {
    let [n, c] = x.dims();
    let k = graph.dims()[1];
    let xj = x
        .clone()
        .select(0, graph.reshape([n * k]))
        .reshape([n, k, c]);
    let xi = x
        .unsqueeze_dim::<3>(1)
        .expand([n as i64, k as i64, c as i64]);
    let mut e = Tensor::cat(vec![xj - xi.clone(), xi], 2).reshape([n * k, 2 * c]);
    for b in blocks {
        e = b.forward(e);
    }
    let c_out = e.dims()[1];
    e.reshape([n, k, c_out]).max_dim(1).squeeze_dim::<2>(1)
}

/// The k nearest neighbours in feature space (the point itself included).
/// # Shapes: `[N, C]` → `[N, k]`.
fn feature_graph(x: Tensor<2>, k: usize) -> Tensor<2, Int> {
    let sq = x.clone().powi_scalar(2).sum_dim(1); // [N, 1]
    let d2 = sq.clone() + sq.transpose() - x.clone().matmul(x.transpose()).mul_scalar(2.0); // [N, N]
    d2.neg().topk_with_indices(k, 1).1
}

/// The whole network.
#[derive(Module, Debug)]
pub struct PoseNet {
    encoder: Dgcnn,
    h_x: Linear,
    h_f: Linear,
    h_hat: Linear,
    head1: Linear,
    head2: Linear,
    head3: Linear,
    head_out: Linear,
    #[module(skip)]
    keypoints: usize,
    #[module(skip)]
    use_offsets: bool,
    #[module(skip)]
    use_features: bool,
}

impl ModelConfig {
    /// Builds a freshly initialised network for `keypoints` keypoints on `device`.
    pub fn init(&self, keypoints: usize, device: &Device) -> Result<PoseNet, ModelError> {
        self.validate()?;
        Ok(PoseNet {
            encoder: Dgcnn::new(self, device),
            h_x: LinearConfig::new(3, KEY).init(device),
            h_f: LinearConfig::new(self.features, KEY).init(device),
            h_hat: LinearConfig::new(2 * KEY, KEY).init(device),
            head1: LinearConfig::new(keypoints * KEY, HEAD).init(device),
            head2: LinearConfig::new(HEAD, HEAD).init(device),
            head3: LinearConfig::new(HEAD, HEAD).init(device),
            head_out: LinearConfig::new(HEAD, 1).init(device),
            keypoints,
            use_offsets: self.use_offsets,
            use_features: self.use_features,
        })
    }
}

/// The network's tensors for one prepared input.
pub struct InputTensors {
    /// `[N, 6]`
    pub points: Tensor<2>,
    /// `[N, k]`
    pub xyz_graph: Tensor<2, Int>,
    /// `[C · K]`
    pub neighbours: Tensor<1, Int>,
    /// `[C · K, 3]`
    pub offsets: Tensor<2>,
}

impl InputTensors {
    pub fn new(x: &PreparedInput, device: &Device) -> Self {
        let n = x.points_norm.len();
        let pts: Vec<f32> = x
            .points_norm
            .iter()
            .zip(&x.normals)
            .flat_map(|(p, v)| [p.x, p.y, p.z, v.x, v.y, v.z])
            .collect();
        let k = x.xyz_graph.len() / n.max(1);
        let graph: Vec<i64> = x.xyz_graph.iter().map(|&i| i as i64).collect();
        let nb: Vec<i64> = x.neighbours.iter().map(|&i| i as i64).collect();
        let off: Vec<f32> = x.offsets.iter().flat_map(|o| [o.x, o.y, o.z]).collect();
        Self {
            points: Tensor::from_data(TensorData::new(pts, [n, 6]), device),
            xyz_graph: Tensor::from_data(TensorData::new(graph, [n, k]), device),
            neighbours: Tensor::from_data(TensorData::new(nb, [x.neighbours.len()]), device),
            offsets: Tensor::from_data(TensorData::new(off, [x.offsets.len(), 3]), device),
        }
    }
}

impl PoseNet {
    /// The same weights with the spatial term h_x or the feature term h_f switched off (the
    /// paper's Table III ablations).
    pub fn ablated(mut self, use_offsets: bool, use_features: bool) -> Self {
        self.use_offsets = use_offsets;
        self.use_features = use_features;
        self
    }

    /// Scores every candidate: logits `[C]`.
    pub fn forward(&self, x: &InputTensors) -> Tensor<1> {
        let features = self.encoder.forward(x.points.clone(), x.xyz_graph.clone()); // [N, f]
        let hf = gelu(self.h_f.forward(features)); // [N, 64], once per scene point
        let hf = hf.select(0, x.neighbours.clone()); // [C·K, 64]
        let hf = if self.use_features {
            hf
        } else {
            hf.zeros_like()
        };
        let hx = gelu(self.h_x.forward(x.offsets.clone())); // [C·K, 64]
        let hx = if self.use_offsets {
            hx
        } else {
            hx.zeros_like()
        };
        let h = gelu(self.h_hat.forward(Tensor::cat(vec![hx, hf], 1))); // [C·K, 64]
        let ck = h.dims()[0];
        let c = ck / self.keypoints;
        let h = h.reshape([c, self.keypoints * KEY]); // [C, K·64]
        let h = gelu(self.head1.forward(h));
        let h = gelu(self.head2.forward(h));
        let h = gelu(self.head3.forward(h));
        self.head_out.forward(h).reshape([c]) // [C]
    }
}
