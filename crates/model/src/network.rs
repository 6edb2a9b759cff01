//! The pose-distribution network (paper § Method): a DGCNN per-point encoder, the keypoint
//! aggregator (h_x, h_f, ĥ) and the MLP head, scoring every candidate of the grid at once.
//! Backend-agnostic: burn picks the backend from the `Device`.

use burn::nn::{GroupNorm, GroupNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;
use burn::tensor::{Int, TensorData};
use rand::Rng;
use std::time::{Duration, Instant};

use crate::ModelError;
use crate::config::{EncoderKind, ModelConfig};
use crate::input::PreparedInput;

mod cpu;
pub use cpu::{CpuGrads, CpuNet, LossTerms};

const GROUPS: usize = 32;
const SLOPE: f64 = 0.2;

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
        self.activate(self.linear.forward(x))
    }

    /// GroupNorm + LeakyReLU of an already mapped `[rows, d_out]`.
    fn activate(&self, y: Tensor<2>) -> Tensor<2> {
        leaky(group_norm_rows(&self.norm, y))
    }
}

/// LeakyReLU(0.2) as `0.2·x + 0.8·relu(x)`: burn's `leaky_relu` goes through a masked select
/// forward and backward, which on the Flex backend costs ten times an elementwise op (a third of
/// a training step went there). Exact for x < 0, within an ulp of x for x ≥ 0.
/// # Shapes: any, elementwise.
fn leaky(x: Tensor<2>) -> Tensor<2> {
    x.clone().mul_scalar(SLOPE) + relu(x).mul_scalar(1.0 - SLOPE)
}

/// burn's `GroupNorm` on a `[rows, C]` layout, all rows one sample: the same statistics (mean
/// and biased variance over the rows and the group's channels, two passes) and the same
/// parameters, from column sums, without transposing the rows to burn's `[1, C, rows]` (on 20k
/// edge rows that transpose cost 5× the rest; pinned against burn's by `group_norm_rows_*`).
/// # Shapes: `[rows, C]` → `[rows, C]`.
fn group_norm_rows(norm: &GroupNorm, x: Tensor<2>) -> Tensor<2> {
    let [rows, c] = x.dims();
    let (g, per) = (norm.num_groups, c / norm.num_groups);
    let count = (rows * per) as f64;
    // [rows, C] → the group means or variances, repeated per channel: [1, C].
    let group_mean = |t: Tensor<2>| {
        t.sum_dim(0)
            .reshape([g, per])
            .sum_dim(1)
            .div_scalar(count)
            .expand([g as i64, per as i64])
            .reshape([1, c])
    };
    let centred = x.clone() - group_mean(x);
    let inv_std = group_mean(centred.clone().square())
        .add_scalar(norm.epsilon)
        .sqrt()
        .recip();
    match (&norm.gamma, &norm.beta) {
        (Some(gamma), Some(beta)) => {
            centred * (inv_std * gamma.val().unsqueeze_dim::<2>(0)) + beta.val().unsqueeze_dim(0)
        }
        _ => centred * inv_std,
    }
}

/// Abramowitz & Stegun, *Handbook of Mathematical Functions* (1964), eq. 7.1.28:
/// `erf(x) = 1 − (1 + a₁x + … + a₆x⁶)⁻¹⁶` for x ≥ 0, |error| ≤ 3·10⁻⁷.
const ERF_7_1_28: [f64; 6] = [
    0.070_523_078_4,
    0.042_282_012_3,
    0.009_270_527_2,
    0.000_152_014_3,
    0.000_276_567_2,
    0.000_043_063_8,
];

/// Beyond this |x|, GELU is `relu(x)` to within 10⁻¹⁹.
const GELU_TAIL: f64 = 10.0;

/// GELU, `x·Φ(x) = x·(1 + erf(x/√2))/2`, written as `relu(x) − |x|/2 · (1 − erf(|x|/√2))` with
/// the erf of [`ERF_7_1_28`]: only multiplies and adds, which burn's CPU backend vectorises,
/// where its own `gelu` calls libm's `erff` per element (30 ms vs 4.7 ms on 23k × 64 keypoint
/// rows here). Within 1e-6 of burn's `gelu` (`tests::gelu_matches_burn`).
/// # Shapes: any `[rows, C]`, elementwise.
fn gelu(x: Tensor<2>) -> Tensor<2> {
    let abs = x.clone().abs();
    // |x| clamped to 10, where 1 − erf(10/√2) < 10⁻²²: p¹⁶ stays finite (≤ 10²⁰), so neither the
    // value nor the gradient meets ∞ (an unclamped p¹⁶ overflows past |x| ≈ 19 and its backward
    // pass gives 0 · ∞ = NaN: `regression_gelu_backward_nan_far_out`).
    let t = abs.clone().clamp_max(GELU_TAIL);
    // The polynomial in |x|/√2, its coefficients scaled by (1/√2)ⁱ.
    let coef = |i: usize| ERF_7_1_28[i] * std::f64::consts::FRAC_1_SQRT_2.powi(i as i32 + 1);
    let mut p = t.clone().mul_scalar(coef(5));
    for i in (0..5).rev() {
        p = p.add_scalar(coef(i)) * t.clone();
    }
    let mut p = p.add_scalar(1.0);
    for _ in 0..4 {
        p = p.clone() * p; // p¹⁶
    }
    // (x + |x|)/2 = relu(x), written so that the gradient at 0 is GELU′(0) = 1/2.
    (x + abs - t / p).mul_scalar(0.5)
}

/// A per-point encoder: crop points (xyz + normal) and their xyz k-NN graph in, one feature
/// vector per point out. The seam where another PointNet-like encoder plugs in.
pub trait Encoder: Module + core::fmt::Debug {
    /// # Shapes: points `[N, 6]`, xyz graph `[N, k]` → features `[N, f]`.
    fn encode(&self, points: Tensor<2>, xyz_graph: Tensor<2, Int>) -> Tensor<2>;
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
}

impl Encoder for Dgcnn {
    /// # Shapes: points `[N, 6]` (xyz + normal), xyz graph `[N, k]` → features `[N, f]`.
    fn encode(&self, points: Tensor<2>, xyz_graph: Tensor<2, Int>) -> Tensor<2> {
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
        let global = self.global.forward(local.clone()).max_dim(0); // [1, g]
        // The last layer on [local, global] as W_l·local + W_g·global: the global half is one
        // row, broadcast, instead of a [N, g] copy through the matmul.
        let (w_local, w_global) = split_rows(self.out.linear.weight.val(), local.dims()[1]);
        self.out
            .activate(local.matmul(w_local) + global.matmul(w_global))
    }
}

/// EdgeConv: edge features `[x_j − x_i, x_i]` through the blocks, max over the k neighbours.
///
/// The first block's bias-free linear map is applied through the exact split
/// `W[x_j − x_i, x_i] = W₁x_j + (W₂ − W₁)x_i`: both halves are computed once per point and then
/// gathered, instead of once per edge. Edges are laid out neighbour-major (`[k, N]` rows), so
/// the max over the neighbours is a few elementwise maxima of whole slabs.
/// # Shapes: x `[N, C]`, graph `[N, k]` → `[N, C_out]`.
fn edge_conv(blocks: &[&ConvBlock], x: Tensor<2>, graph: Tensor<2, Int>) -> Tensor<2> {
    let [n, c] = x.dims();
    let k = graph.dims()[1];
    let (first, rest) = blocks.split_first().expect("at least one block");
    let (w1, w2) = split_rows(first.linear.weight.val(), c); // [C, C_out] each
    let c_out = w1.dims()[1];
    let per_j = x.clone().matmul(w1.clone()); // [N, C_out]
    let per_i = x.matmul(w2 - w1); // [N, C_out]
    let gathered = per_j
        .select(0, graph.transpose().reshape([k * n]))
        .reshape([k, n, c_out]); // [k, N, C_out]
    let e = gathered + per_i.unsqueeze_dim::<3>(0);
    let mut e = first.activate(e.reshape([k * n, c_out]));
    for b in rest {
        e = b.forward(e);
    }
    max_over_slabs(e, k)
}

/// A weight's input rows `0..at` and `at..` (the halves of a layer applied to a concatenation).
/// # Shapes: `[d_in, d_out]` → `[at, d_out]`, `[d_in − at, d_out]`.
fn split_rows(w: Tensor<2>, at: usize) -> (Tensor<2>, Tensor<2>) {
    let [rows, cols] = w.dims();
    (
        w.clone().slice([0..at, 0..cols]),
        w.slice([at..rows, 0..cols]),
    )
}

/// The elementwise max of `slabs` equal row blocks, by halving.
/// # Shapes: `[slabs · N, C]` → `[N, C]`.
fn max_over_slabs(mut e: Tensor<2>, mut slabs: usize) -> Tensor<2> {
    let [rows, c] = e.dims();
    let n = rows / slabs;
    while slabs > 1 {
        let half = slabs / 2;
        let low = e.clone().slice([0..half * n, 0..c]);
        let high = e.clone().slice([half * n..2 * half * n, 0..c]);
        // max(a, b) = b + relu(a − b): no masked select (see [`leaky`]).
        let mut m = high.clone() + relu(low - high);
        if slabs % 2 == 1 {
            m = Tensor::cat(vec![m, e.slice([2 * half * n..slabs * n, 0..c])], 0);
        }
        slabs = slabs.div_ceil(2);
        e = m;
    }
    e
}

/// The k nearest neighbours in feature space (the point itself included). On the CPU the
/// blocked search of [`cpu`] (the indices carry no gradient, so training takes them from there
/// too); elsewhere burn's `[N, N]` distances and top-k.
/// # Shapes: `[N, C]` → `[N, k]`.
fn feature_graph(x: Tensor<2>, k: usize) -> Tensor<2, Int> {
    let device = x.device();
    if device == Device::flex() {
        let [n, _] = x.dims();
        if let Ok(values) = x.clone().into_data().convert::<f32>().try_to_vec::<f32>() {
            let graph: Vec<i64> = cpu::feature_graph(&values, n, k)
                .into_iter()
                .map(i64::from)
                .collect();
            let k = graph.len() / n.max(1);
            return Tensor::from_data(TensorData::new(graph, [n, k]), &device);
        }
    }
    let sq = x.clone().powi_scalar(2).sum_dim(1); // [N, 1]
    let d2 = sq.clone() + sq.transpose() - x.clone().matmul(x.transpose()).mul_scalar(2.0); // [N, N]
    d2.neg().topk_with_indices(k, 1).1
}

/// The whole network.
///
/// The forward pass uses two exact rewrites of the paper's layers: h_f is computed once per
/// crop point and then gathered for every keypoint, and ĥ's weight is split as
/// `ĥ[h_x, h_f] = W_x h_x + W_f h_f + b`, so the `W_f h_f` half is also computed per point.
#[derive(Module, Debug)]
pub struct PoseNet<E: Encoder = Dgcnn> {
    encoder: E,
    h_x: Linear,
    h_f: Linear,
    /// ĥ's columns for h_x (with ĥ's bias) and for h_f.
    h_hat_x: Linear,
    h_hat_f: Linear,
    head1: Linear,
    head2: Linear,
    head3: Linear,
    head_out: Linear,
    /// Training-only dense head: each crop point's position in the symmetry frame
    /// (axial coordinate, cos and sin of its azimuth) from its feature.
    aux: Linear,
    #[module(skip)]
    keypoints: usize,
    #[module(skip)]
    key_width: usize,
    #[module(skip)]
    use_offsets: bool,
    #[module(skip)]
    use_features: bool,
}

/// burn draws initial weights from one process-wide generator: a seeded initialisation holds
/// this lock from the seed to its last draw, and every other initialisation here holds it too, so
/// networks initialised side by side (test threads, a service) cannot interleave their draws.
static INIT_DRAWS: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Touches every parameter, so that its lazy initial value is drawn now.
struct DrawNow;

impl burn::module::ModuleMapper for DrawNow {
    fn map_float<const D: usize>(
        &mut self,
        param: burn::module::Param<Tensor<D>>,
    ) -> burn::module::Param<Tensor<D>> {
        let _ = param.val();
        param
    }
}

fn init_draws() -> std::sync::MutexGuard<'static, ()> {
    // A panic while holding it leaves no state behind to protect.
    INIT_DRAWS
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl ModelConfig {
    /// Builds a freshly initialised network for `keypoints` keypoints on `device`.
    pub fn init(&self, keypoints: usize, device: &Device) -> Result<PoseNet, ModelError> {
        let _draws = init_draws();
        self.init_drawing(keypoints, device)
    }

    /// Seeds burn's generator with `seed`, then initialises with no other draw in between: the
    /// same seed gives the same weights whatever other threads initialise meanwhile.
    pub fn init_seeded(
        &self,
        keypoints: usize,
        device: &Device,
        seed: u64,
    ) -> Result<PoseNet, ModelError> {
        let _draws = init_draws();
        device.seed(seed);
        self.init_drawing(keypoints, device)
    }

    /// The network with every parameter drawn now (burn initialises lazily, on first access:
    /// a draw after the lock is released could interleave with another thread's).
    fn init_drawing(&self, keypoints: usize, device: &Device) -> Result<PoseNet, ModelError> {
        self.validate()?;
        let (kw, hw) = (self.key_width, self.head_width);
        let net = PoseNet {
            encoder: Dgcnn::new(self, device),
            h_x: LinearConfig::new(3, kw).init(device),
            h_f: LinearConfig::new(self.features, kw).init(device),
            h_hat_x: LinearConfig::new(kw, kw).init(device),
            h_hat_f: LinearConfig::new(kw, kw).with_bias(false).init(device),
            head1: LinearConfig::new(keypoints * kw, hw).init(device),
            head2: LinearConfig::new(hw, hw).init(device),
            head3: LinearConfig::new(hw, hw).init(device),
            head_out: LinearConfig::new(hw, 1).init(device),
            aux: LinearConfig::new(self.features, 3).init(device),
            keypoints,
            key_width: kw,
            use_offsets: self.use_offsets,
            use_features: self.use_features,
        };
        Ok(net.map(&mut DrawNow))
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
        let pts = cpu::point_rows(x);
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

/// Training-time dropout, drawn by the caller from its own seeded generator (so that a resumed
/// run draws the same masks): Dropout(p) after each hidden head layer, and keypoint dropout
/// (a whole keypoint's vector dropped for every candidate of the sample, survivors scaled).
#[derive(Debug, Clone)]
pub struct DropoutMasks {
    /// # Shapes: `[C, head_width]` × 3, entries 0 or 1/(1−p).
    pub head: [Vec<f32>; 3],
    /// # Shapes: `[K · key_width]`, constant within each keypoint's block.
    pub keypoints: Vec<f32>,
    pub candidates: usize,
}

impl DropoutMasks {
    pub fn sample(rng: &mut impl Rng, candidates: usize, net: &PoseNet, cfg: &ModelConfig) -> Self {
        let mut mask = |len: usize, p: f32| -> Vec<f32> {
            let keep = 1.0 / (1.0 - p);
            (0..len)
                .map(|_| if rng.random::<f32>() < p { 0.0 } else { keep })
                .collect()
        };
        let hw = cfg.head_width;
        let head = std::array::from_fn(|_| mask(candidates * hw, cfg.dropout));
        let per_key = mask(net.keypoints, cfg.keypoint_dropout);
        let keypoints = per_key
            .iter()
            .flat_map(|&m| std::iter::repeat_n(m, net.key_width))
            .collect();
        Self {
            head,
            keypoints,
            candidates,
        }
    }

    /// Head layer `i`'s mask as a tensor. # Shapes: `[C, head_width]`.
    fn head_tensor(&self, i: usize, device: &Device) -> Tensor<2> {
        let m = &self.head[i];
        let shape = [self.candidates, m.len() / self.candidates.max(1)];
        Tensor::from_data(TensorData::new(m.clone(), shape), device)
    }

    /// # Shapes: `[1, K · key_width]`.
    fn keypoint_tensor(&self, device: &Device) -> Tensor<2> {
        let m = &self.keypoints;
        Tensor::from_data(TensorData::new(m.clone(), [1, m.len()]), device)
    }
}

/// Wall time of the network's stages (the paper's Table IV rows).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct NetTimes {
    pub encoder: Duration,
    pub aggregator: Duration,
    pub head: Duration,
}

impl<E: Encoder> PoseNet<E> {
    /// The same weights with the spatial term h_x or the feature term h_f switched off (the
    /// paper's Table III ablations).
    pub fn ablated(mut self, use_offsets: bool, use_features: bool) -> Self {
        self.use_offsets = use_offsets;
        self.use_features = use_features;
        self
    }

    pub fn keypoints(&self) -> usize {
        self.keypoints
    }

    /// Scores every candidate of the input: logits `[C]`.
    pub fn forward(&self, x: &InputTensors) -> Tensor<1> {
        self.forward_with(x, None)
    }

    /// Scores with per-stage timings (each stage is synchronised before its clock stops).
    pub fn forward_timed(&self, x: &InputTensors) -> (Tensor<1>, NetTimes) {
        let mut times = NetTimes::default();
        let logits = self.forward_with(x, Some(&mut times));
        (logits, times)
    }

    /// Scores in training (with dropout), and with `dense`, the dense head's per-point
    /// prediction `[N, 3]`. Only what the loss uses is computed: a branch left out of the loss
    /// would stay in the autodiff graph, unreleased, every step
    /// (`regression_unused_encoder_branch_leaks_memory`).
    pub fn forward_train(
        &self,
        x: &InputTensors,
        masks: &DropoutMasks,
        dense: bool,
    ) -> (Tensor<1>, Option<Tensor<2>>) {
        let features = (self.use_features || dense).then(|| self.features(x));
        let aux = features
            .as_ref()
            .filter(|_| dense)
            .map(|f| self.aux.forward(f.clone()));
        let features = features.filter(|_| self.use_features);
        (self.score(features, x, Some(masks), None), aux)
    }

    /// Inference: the encoder (unless the feature term is ablated), then [`Self::score`]
    /// without dropout.
    fn forward_with(&self, x: &InputTensors, mut times: Option<&mut NetTimes>) -> Tensor<1> {
        let start = Instant::now();
        let features = self.use_features.then(|| self.features(x));
        if let Some(t) = times.as_deref_mut() {
            let _ = x.points.device().sync();
            t.encoder = start.elapsed();
        }
        self.score(features, x, None, times)
    }

    /// The encoder's per-point features.
    /// # Shapes: `[N, f]`.
    fn features(&self, x: &InputTensors) -> Tensor<2> {
        self.encoder.encode(x.points.clone(), x.xyz_graph.clone())
    }

    /// The aggregator and the head on the encoder's features `[N, f]` (`None` when the feature
    /// term is ablated).
    fn score(
        &self,
        features: Option<Tensor<2>>,
        x: &InputTensors,
        masks: Option<&DropoutMasks>,
        mut times: Option<&mut NetTimes>,
    ) -> Tensor<1> {
        let device = x.points.device();
        let mut clock = Instant::now();
        let mut lap = |t: Option<&mut Duration>| {
            if let Some(t) = t {
                let _ = device.sync();
                let now = Instant::now();
                *t = now - clock;
                clock = now;
            }
        };

        let kw = self.key_width;
        let ck = x.neighbours.dims()[0];
        // ĥ = GELU(W_x h_x + W_f h_f + b); W_f h_f per crop point, then gathered.
        let mut h = self.h_hat_x.forward(if self.use_offsets {
            gelu(self.h_x.forward(x.offsets.clone())) // [C·K, kw]
        } else {
            Tensor::zeros([ck, kw], &device)
        });
        if let Some(features) = features {
            let hf = self.h_hat_f.forward(gelu(self.h_f.forward(features))); // [N, kw]
            h = h + hf.select(0, x.neighbours.clone()); // [C·K, kw]
        }
        let h = gelu(h);
        let c = ck / self.keypoints;
        let mut h = h.reshape([c, self.keypoints * kw]); // [C, K·kw]
        if let Some(m) = masks {
            h = h * m.keypoint_tensor(&device);
        }
        lap(times.as_deref_mut().map(|t| &mut t.aggregator));

        // Linear → GELU → Dropout, three times: [C, K·kw] → [C, hw].
        for (i, layer) in [&self.head1, &self.head2, &self.head3]
            .into_iter()
            .enumerate()
        {
            h = gelu(layer.forward(h));
            if let Some(m) = masks {
                h = h * m.head_tensor(i, &device);
            }
        }
        let logits = self.head_out.forward(h).reshape([c]); // [C]
        lap(times.map(|t| &mut t.head));
        logits
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    /// The row-layout GroupNorm equals burn's on the transposed layout, with trained-looking
    /// (non-unit) affine parameters, for one channel per group and for eight.
    fn group_norm_rows_matches_burn(groups: usize, channels: usize) {
        let device = Device::flex();
        let mut norm = GroupNormConfig::new(groups, channels).init(&device);
        let param = |mean| {
            burn::module::Param::from_tensor(Tensor::<1>::random(
                [channels],
                Distribution::Normal(mean, 0.5),
                &device,
            ))
        };
        norm.gamma = Some(param(1.0));
        norm.beta = Some(param(0.0));
        let x = Tensor::<2>::random([2000, channels], Distribution::Normal(3.0, 2.0), &device);
        let burn = norm
            .forward(x.clone().swap_dims(0, 1).unsqueeze_dim::<3>(0))
            .squeeze_dim::<2>(0)
            .swap_dims(0, 1);
        let ours = group_norm_rows(&norm, x);
        let diff: f32 = (burn - ours).abs().max().into_scalar();
        assert!(diff < 1e-4, "max |burn − rows| = {diff}");
    }

    #[test]
    fn gelu_matches_burn() {
        let device = Device::flex();
        let x: Vec<f32> = (0..40_001).map(|i| (i as f32 - 20_000.0) * 5e-4).collect();
        let x = Tensor::<2>::from_data(TensorData::new(x, [40_001, 1]), &device);
        let burn = burn::tensor::activation::gelu(x.clone());
        let diff: f32 = (burn - gelu(x)).abs().max().into_scalar();
        assert!(diff < 1e-6, "max |burn − ours| = {diff} on [−10, 10]");
        let far = Tensor::<2>::from_data(
            TensorData::new(vec![-1e30f32, -80.0, 80.0, 1e30], [4, 1]),
            &device,
        );
        let far = gelu(far).into_data().try_to_vec::<f32>().expect("f32");
        let want = [0.0, 0.0, 80.0, 1e30];
        for (got, want) in far.iter().zip(want) {
            assert!((got - want).abs() <= 1e-6 * want.abs().max(1.0), "{far:?}");
        }
    }

    /// Training went NaN at lr 1e-3 after ~1,000 steps: p¹⁶ overflowed to ∞ for |x| > 19 and
    /// the backward pass multiplied 0 by ∞.
    #[test]
    fn regression_gelu_backward_nan_far_out() {
        let device = Device::flex().autodiff();
        let x = Tensor::<2>::from_data(
            TensorData::new(
                vec![-1e6f32, -40.0, -19.5, -3.0, 0.0, 3.0, 19.5, 40.0, 1e6],
                [9, 1],
            ),
            &device,
        )
        .require_grad();
        let grads = gelu(x.clone()).sum().backward();
        let g = x
            .grad(&grads)
            .expect("a gradient")
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32");
        assert!(g.iter().all(|v| v.is_finite()), "gradient {g:?}");
        // GELU′ → 0 far left and → 1 far right; GELU′(0) = 1/2.
        assert!(
            g[0].abs() < 1e-6 && (g[8] - 1.0).abs() < 1e-6 && (g[4] - 0.5).abs() < 1e-6,
            "{g:?}"
        );
    }

    #[test]
    fn max_over_slabs_is_the_max_over_neighbours() {
        let device = Device::flex();
        for k in [1usize, 2, 3, 5, 20] {
            let e = Tensor::<2>::random([k * 7, 4], Distribution::Normal(0.0, 1.0), &device);
            let want = e.clone().reshape([k, 7, 4]).max_dim(0).squeeze_dim::<2>(0);
            let got = max_over_slabs(e, k);
            assert_eq!(got.dims(), [7, 4]);
            // b + relu(a − b) is the max to within an ulp of the operands.
            let diff: f32 = (want - got).abs().max().into_scalar();
            assert!(diff <= 1e-6, "k = {k}: {diff}");
        }
    }

    #[test]
    fn group_norm_rows_one_channel_per_group() {
        group_norm_rows_matches_burn(32, 32);
    }

    #[test]
    fn group_norm_rows_eight_channels_per_group() {
        group_norm_rows_matches_burn(32, 256);
    }
}
