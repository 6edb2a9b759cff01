//! Training on the CPU without autodiff (issue 15): [`CpuNet`]'s forward pass with what the
//! backward pass needs kept (each GroupNorm's input and statistics, the argmax of each max, the
//! pre-GELU rows), the loss (InfoNCE with the truth first, plus the optional dense loss), and
//! the backward pass written out layer by layer into [`CpuGrads`], which become burn's
//! `GradientsParams` for its Adam. Gradients equal burn's autodiff of [`PoseNet`]'s training
//! forward pass up to the summation order (`tests::train::cpu_gradients_match_burn_*`).
//!
//! Per layer, for `y = x·W + b`: `dW = xᵀ·dy`, `db = Σ_rows dy`, `dx = dy·Wᵀ`. GroupNorm
//! (group mean μ, `σ̂ = 1/√(var + ε)`, `x̂ = (x − μ)·σ̂`, `y = γ·x̂ + β`, `M` values per group):
//! `dγ = Σ dy·x̂`, `dβ = Σ dy`, `dx = σ̂·(γ·dy − mean_g(γ·dy) − x̂·mean_g(γ·dy·x̂))`.

use burn::module::Param;
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::TensorData;

use super::{
    Block, ColumnStats, CpuNet, Dense, EdgeConv, Moments, Norm, STATS_BLOCK, feature_graph,
    gelu_coefficients, leaky_affine, leaky_affine_argmax_into, local_rows, matmul, matmul_nt,
    matmul_tn, point_rows,
};
use crate::ModelError;
use crate::input::PreparedInput;
use crate::network::{ConvBlock, DropoutMasks, GELU_TAIL, PoseNet, SLOPE};

/// What a sample's loss is made of besides its logits.
#[derive(Debug, Clone, Copy)]
pub struct LossTerms<'a> {
    /// Per candidate, the log of how many grid bins it stands for (the truth is candidate 0).
    pub log_weights: &'a [f32],
    /// The dense auxiliary loss: per-point targets and weights `[N, 3]`, and its weight.
    pub aux: Option<(&'a [f32], &'a [f32], f32)>,
}

/// Gradients of a linear layer: weight `[d_in, d_out]`, bias `[d_out]`.
#[derive(Debug, Clone)]
struct DenseGrad {
    w: Vec<f32>,
    b: Option<Vec<f32>>,
}

impl DenseGrad {
    fn zeros(d: &Dense) -> Self {
        Self {
            w: vec![0.0; d.w.len()],
            b: d.b.as_ref().map(|b| vec![0.0; b.len()]),
        }
    }

    /// Adds `xᵀ·dy` and `Σ_rows dy`. # Shapes: x `[rows, d_in]`, dy `[rows, d_out]`.
    fn add(&mut self, x: &[f32], dy: &[f32], d: &Dense) {
        let rows = dy.len() / d.d_out;
        matmul_tn(&mut self.w, x, dy, d.d_in, rows, d.d_out, true);
        if let Some(b) = &mut self.b {
            add_column_sums(b, dy);
        }
    }
}

/// Gradients of a GroupNorm's γ and β (absent where the norm has none).
#[derive(Debug, Clone)]
struct NormGrad {
    gamma: Option<Vec<f32>>,
    beta: Option<Vec<f32>>,
}

/// Gradients of a bias-free block and its GroupNorm.
#[derive(Debug, Clone)]
struct BlockGrad {
    w: Vec<f32>,
    norm: NormGrad,
}

impl BlockGrad {
    fn zeros(b: &Block) -> Self {
        Self {
            w: vec![0.0; b.lin.w.len()],
            norm: NormGrad {
                gamma: b.norm.gamma.as_ref().map(|g| vec![0.0; g.len()]),
                beta: b.norm.beta.as_ref().map(|g| vec![0.0; g.len()]),
            },
        }
    }
}

/// The gradient of every parameter of the network, laid out like [`CpuNet`]'s weights (the
/// edge convolutions' first weights whole, `[2 · C_in, C_out]`), summed over a batch.
#[derive(Debug, Clone)]
pub struct CpuGrads {
    e1: Vec<BlockGrad>,
    e2: Vec<BlockGrad>,
    e3: Vec<BlockGrad>,
    global: BlockGrad,
    out: BlockGrad,
    h_x: DenseGrad,
    h_f: DenseGrad,
    h_hat_x: DenseGrad,
    h_hat_f: DenseGrad,
    head: [DenseGrad; 3],
    head_out: DenseGrad,
    aux: DenseGrad,
    /// Which parts took part in the loss: burn's autodiff gives no gradient (and its Adam no
    /// update) to the others.
    used: Used,
}

#[derive(Debug, Clone, Copy, Default)]
struct Used {
    offsets: bool,
    features: bool,
    aux: bool,
}

impl CpuGrads {
    /// Zero gradients for `net`'s parameters.
    pub fn zeros(net: &CpuNet) -> Self {
        let edge = |e: &EdgeConv| {
            std::iter::once(&e.first)
                .chain(&e.rest)
                .map(BlockGrad::zeros)
                .collect()
        };
        Self {
            e1: edge(&net.e1),
            e2: edge(&net.e2),
            e3: edge(&net.e3),
            global: BlockGrad::zeros(&net.global),
            out: BlockGrad::zeros(&net.out),
            h_x: DenseGrad::zeros(&net.h_x),
            h_f: DenseGrad::zeros(&net.h_f),
            h_hat_x: DenseGrad::zeros(&net.h_hat_x),
            h_hat_f: DenseGrad::zeros(&net.h_hat_f),
            head: std::array::from_fn(|i| DenseGrad::zeros(&net.head[i])),
            head_out: DenseGrad::zeros(&net.head_out),
            aux: DenseGrad::zeros(&net.aux),
            used: Used::default(),
        }
    }

    /// burn's gradients of `net`'s parameters (the network these gradients were computed for),
    /// for its optimiser. `device`: where burn keeps gradients (the autodiff device's inner one).
    pub fn into_params(self, net: &PoseNet, device: &Device) -> GradientsParams {
        let mut g = GradientsParams::new();
        let used = self.used;
        let enc = &net.encoder;
        if used.features || used.aux {
            let blocks = [
                &enc.e1a,
                &enc.e1b,
                &enc.e2a,
                &enc.e2b,
                &enc.e3,
                &enc.global,
                &enc.out,
            ];
            let grads = self
                .e1
                .into_iter()
                .chain(self.e2)
                .chain(self.e3)
                .chain([self.global, self.out]);
            for (b, grad) in blocks.into_iter().zip(grads) {
                register_block(&mut g, b, grad, device);
            }
        }
        let [h1, h2, h3] = self.head;
        let dense = [
            (&net.h_x, self.h_x, used.offsets),
            (&net.h_f, self.h_f, used.features),
            (&net.h_hat_x, self.h_hat_x, true),
            (&net.h_hat_f, self.h_hat_f, used.features),
            (&net.head1, h1, true),
            (&net.head2, h2, true),
            (&net.head3, h3, true),
            (&net.head_out, self.head_out, true),
            (&net.aux, self.aux, used.aux),
        ];
        for (l, grad, _) in dense.into_iter().filter(|d| d.2) {
            register(&mut g, &l.weight, grad.w, device);
            if let (Some(p), Some(b)) = (&l.bias, grad.b) {
                register(&mut g, p, b, device);
            }
        }
        g
    }
}

fn register_block(g: &mut GradientsParams, b: &ConvBlock, grad: BlockGrad, device: &Device) {
    register(g, &b.linear.weight, grad.w, device);
    if let (Some(p), Some(v)) = (&b.norm.gamma, grad.norm.gamma) {
        register(g, p, v, device);
    }
    if let (Some(p), Some(v)) = (&b.norm.beta, grad.norm.beta) {
        register(g, p, v, device);
    }
}

fn register<const D: usize>(
    g: &mut GradientsParams,
    p: &Param<Tensor<D>>,
    v: Vec<f32>,
    device: &Device,
) {
    let shape = p.val().dims();
    g.register(
        p.id,
        Tensor::<D>::from_data(TensorData::new(v, shape), device),
    );
}

/// A GroupNorm + LeakyReLU's input `[rows, C]` and statistics.
struct NormTape {
    pre: Vec<f32>,
    m: Moments,
}

impl NormTape {
    /// The block's output, `leaky(scale · pre + shift)`.
    fn activated(&self) -> Vec<f32> {
        let mut a = self.pre.clone();
        leaky_affine(&mut a, &self.m.scale, &self.m.shift);
        a
    }
}

/// One edge convolution's tape.
struct EdgeTape {
    /// The first block's GroupNorm input: the edges, neighbour-major `[k · N, C]`.
    first: NormTape,
    /// Each later block's input (the block before's output) and its GroupNorm's tape.
    rest: Vec<(Vec<f32>, NormTape)>,
    /// Which neighbour gave each output's maximum. # Shapes: `[N, C_out]`.
    arg: Vec<u32>,
}

impl Norm {
    fn tape(&self, pre: Vec<f32>, c: usize) -> NormTape {
        let rows = pre.len() / c;
        let m = self.moments(&ColumnStats::of(&pre, c), rows);
        NormTape { pre, m }
    }

    /// From the gradient of the block's output (after the LeakyReLU) `d` to that of the
    /// GroupNorm's input, in place; adds γ's and β's gradients.
    fn backward(&self, t: &NormTape, d: &mut [f32], grad: &mut NormGrad) {
        let c = t.m.scale.len();
        let (groups, per) = (self.groups, c / self.groups);
        // Per-channel mean and 1/σ, for x̂ = (pre − mean)·inv.
        let mean: Vec<f32> = (0..c).map(|ch| t.m.mean[ch / per] as f32).collect();
        let inv: Vec<f32> = (0..c).map(|ch| t.m.inv_std[ch / per] as f32).collect();
        // Column sums of dy (`sum`) and of dy·x̂ (`sq`), in f32 per block and f64 across.
        let mut sums = ColumnStats {
            sum: vec![0.0; c],
            sq: vec![0.0; c],
        };
        let (mut bs, mut bq) = (vec![0.0f32; c], vec![0.0f32; c]);
        let affine = [t.m.scale.as_slice(), &t.m.shift, &mean, &inv];
        for (dd, pp) in d
            .chunks_mut(STATS_BLOCK * c)
            .zip(t.pre.chunks(STATS_BLOCK * c))
        {
            leaky_grad_sums(dd, pp, affine, &mut bs, &mut bq);
            sums.add(&mut bs, &mut bq);
        }
        let (sum_d, sum_dx) = (&sums.sum, &sums.sq);
        if let Some(g) = &mut grad.gamma {
            for (g, s) in g.iter_mut().zip(sum_dx) {
                *g += *s as f32;
            }
        }
        if let Some(b) = &mut grad.beta {
            for (b, s) in b.iter_mut().zip(sum_d) {
                *b += *s as f32;
            }
        }
        let count = (d.len() / c * per) as f64;
        let (mut a, mut b, mut z) = (vec![0.0f32; c], vec![0.0f32; c], vec![0.0f32; c]);
        for g in 0..groups {
            let cols = g * per..(g + 1) * per;
            let mean_dy: f64 = cols
                .clone()
                .map(|ch| self.gamma_of(ch) * sum_d[ch])
                .sum::<f64>()
                / count;
            let mean_dyx: f64 = cols
                .clone()
                .map(|ch| self.gamma_of(ch) * sum_dx[ch])
                .sum::<f64>()
                / count;
            let (mu, inv) = (t.m.mean[g], t.m.inv_std[g]);
            for ch in cols {
                a[ch] = (inv * self.gamma_of(ch)) as f32;
                b[ch] = (-inv * inv * mean_dyx) as f32;
                z[ch] = (-inv * mean_dy + inv * inv * mean_dyx * mu) as f32;
            }
        }
        // dx = a·dy + b·pre + z.
        affine_pair(d, &t.pre, &a, &b, &z);
    }
}

impl EdgeConv {
    /// [`EdgeConv::forward`] with its tape.
    fn forward_train(&self, x: &[f32], graph: &[u32], k: usize) -> (Vec<f32>, EdgeTape) {
        let n = x.len() / self.c_in;
        let (e, stats) = self.edges(x, graph, k);
        let m = self.first.norm.moments(&stats, k * n);
        let first = NormTape { pre: e, m };
        let mut rest: Vec<(Vec<f32>, NormTape)> = Vec::with_capacity(self.rest.len());
        for b in &self.rest {
            let input = rest.last().map_or(&first, |(_, t)| t).activated();
            let pre = b.lin.forward(&input, k * n);
            rest.push((input, b.norm.tape(pre, b.lin.d_out)));
        }
        let last = rest.last().map_or(&first, |(_, t)| t);
        let c = last.m.scale.len();
        let mut out = vec![0.0; n * c];
        let mut arg = vec![0; n * c];
        leaky_affine_argmax_into(&last.pre, &last.m.scale, &last.m.shift, &mut out, &mut arg);
        (out, EdgeTape { first, rest, arg })
    }

    /// The gradients of the weights from that of the output `dout` `[N, C_out]`, and that of
    /// the input x `[N, C_in]` (the first convolution's is not needed, but costs a
    /// `[N, C] × [C, 6]` product).
    fn backward(
        &self,
        x: &[f32],
        graph: &[u32],
        k: usize,
        t: &EdgeTape,
        dout: &[f32],
        grads: &mut [BlockGrad],
    ) -> Vec<f32> {
        let n = x.len() / self.c_in;
        let blocks: Vec<&Block> = std::iter::once(&self.first).chain(&self.rest).collect();
        let tapes: Vec<&NormTape> = std::iter::once(&t.first)
            .chain(t.rest.iter().map(|(_, t)| t))
            .collect();
        let c_last = blocks[blocks.len() - 1].lin.d_out;
        // The max sends each output's gradient to the neighbour that gave it.
        let mut d = vec![0.0; k * n * c_last];
        for (i, (dr, ar)) in dout
            .chunks_exact(c_last)
            .zip(t.arg.chunks_exact(c_last))
            .enumerate()
        {
            for (ch, (&g, &s)) in dr.iter().zip(ar).enumerate() {
                d[(s as usize * n + i) * c_last + ch] = g;
            }
        }
        for j in (0..blocks.len()).rev() {
            blocks[j]
                .norm
                .backward(tapes[j], &mut d, &mut grads[j].norm);
            if j > 0 {
                let (input, lin) = (&t.rest[j - 1].0, &blocks[j].lin);
                matmul_tn(&mut grads[j].w, input, &d, lin.d_in, k * n, lin.d_out, true);
                let mut da = vec![0.0; k * n * lin.d_in];
                matmul_nt(&mut da, &d, &lin.w, k * n, lin.d_out, lin.d_in, false);
                d = da;
            }
        }
        // The edges e[s, i] = W₁x_{graph[i, s]} + (W₂ − W₁)x_i.
        let (c_in, c) = (self.c_in, self.first.lin.d_out);
        let mut d_per_j = vec![0.0; n * c];
        let mut d_per_i = vec![0.0; n * c];
        for (s, slab) in d.chunks_exact(n * c).enumerate() {
            for (i, row) in slab.chunks_exact(c).enumerate() {
                let j = graph[i * k + s] as usize;
                add_into(&mut d_per_j[j * c..][..c], row);
                add_into(&mut d_per_i[i * c..][..c], row);
            }
        }
        // W₁ gets xᵀ·d_per_j − xᵀ·d_per_i, W₂ gets xᵀ·d_per_i.
        let mut dw_j = vec![0.0; c_in * c];
        let mut dw_i = vec![0.0; c_in * c];
        matmul_tn(&mut dw_j, x, &d_per_j, c_in, n, c, false);
        matmul_tn(&mut dw_i, x, &d_per_i, c_in, n, c, false);
        let (w1, w2) = grads[0].w.split_at_mut(c_in * c);
        for ((g1, g2), (a, b)) in w1.iter_mut().zip(w2).zip(dw_j.iter().zip(&dw_i)) {
            *g1 += a - b;
            *g2 += b;
        }
        let mut dx = vec![0.0; n * c_in];
        matmul_nt(&mut dx, &d_per_j, &self.w_j, n, c, c_in, false);
        matmul_nt(&mut dx, &d_per_i, &self.w_i, n, c, c_in, true);
        dx
    }
}

/// The encoder's tape.
struct EncoderTape {
    points: Vec<f32>,
    x1: Vec<f32>,
    x2: Vec<f32>,
    /// The dynamic graphs of the second and third edge convolutions (None: the xyz graph).
    g2: Option<Vec<u32>>,
    g3: Option<Vec<u32>>,
    t1: EdgeTape,
    t2: EdgeTape,
    t3: EdgeTape,
    /// `[x1, x2, x3]` per point. # Shapes: `[N, 3c]`.
    local: Vec<f32>,
    global_pre: NormTape,
    /// The row of each global feature's maximum. # Shapes: `[g]`.
    global_arg: Vec<u32>,
    global: Vec<f32>,
    out: NormTape,
}

/// The aggregator's and head's tape.
struct ScoreTape {
    /// `offset · W + b` of h_x (pre-GELU) and its GELU. # Shapes: `[C·K, kw]`.
    off: Vec<f32>,
    zx: Vec<f32>,
    hx: Vec<f32>,
    /// h_f's pre-GELU rows and GELU. # Shapes: `[N, kw]`.
    zf: Vec<f32>,
    hf: Vec<f32>,
    /// ĥ's pre-GELU rows. # Shapes: `[C·K, kw]`.
    pre: Vec<f32>,
    /// The head's input (after keypoint dropout) `[C, K·kw]`, each hidden layer's pre-GELU
    /// rows and its output after dropout `[C, hw]`.
    h: Vec<f32>,
    z: [Vec<f32>; 3],
    a: [Vec<f32>; 3],
}

impl CpuNet {
    /// One sample's loss and, times `scale` (1/batch in a batch's mean), its gradients added
    /// into `grads`. The same loss as burn's training forward pass with the same masks.
    pub fn learn(
        &self,
        x: &PreparedInput,
        masks: &DropoutMasks,
        terms: &LossTerms,
        scale: f32,
        grads: &mut CpuGrads,
    ) -> Result<f32, ModelError> {
        let n = x.points_norm.len();
        let k = x.xyz_graph.len().checked_div(n).unwrap_or(0);
        let (c, kk, kw) = (x.candidates, self.keypoints, self.key_width);
        let hw = self.head[0].d_out;
        let fits = n > 0
            && k == self.k
            && x.neighbours.len() == c * kk
            && terms.log_weights.len() == c
            && masks.keypoints.len() == kk * kw
            && masks.head.iter().all(|m| m.len() == c * hw)
            && terms
                .aux
                .is_none_or(|(t, w, _)| t.len() == 3 * n && w.len() == 3 * n);
        if !fits {
            return Err(ModelError::InputMismatch(format!(
                "a training sample ({n} points, {c} candidates, {} log-weights) does not fit the network or its masks",
                terms.log_weights.len()
            )));
        }
        let encoded = (self.use_features || terms.aux.is_some()).then(|| self.encode_train(x, n));
        let scored = encoded
            .as_ref()
            .map(|(f, _)| f.as_slice())
            .filter(|_| self.use_features);
        let (logits, st) = self.score_train(x, scored, masks);

        // InfoNCE: logsumexp(l) − l₀ with l = logits + log-weights; dl = softmax(l) − e₀.
        let l: Vec<f32> = logits
            .iter()
            .zip(terms.log_weights)
            .map(|(a, b)| a + b)
            .collect();
        let max = l.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
        let sum: f64 = l.iter().map(|&v| ((v - max) as f64).exp()).sum();
        let mut loss = (max as f64 + sum.ln() - l[0] as f64) as f32;
        let mut dlogits: Vec<f32> = l
            .iter()
            .map(|&v| (((v - max) as f64).exp() / sum) as f32 * scale)
            .collect();
        dlogits[0] -= scale;

        grads.used.offsets |= self.use_offsets;
        grads.used.features |= scored.is_some();
        grads.used.aux |= terms.aux.is_some();
        let mut d_features = self.score_backward(x, scored, masks, &st, &dlogits, grads);
        if let (Some((f, _)), Some((target, weight, w_aux))) = (&encoded, terms.aux) {
            // The dense loss Σ w·(aux − target)² / (points on the part).
            let pred = self.aux.forward(f, n);
            let on_part: f32 = weight.iter().step_by(3).sum::<f32>().max(1.0);
            let mut dense = 0.0f64;
            let mut d_pred = vec![0.0; 3 * n];
            for (((d, p), t), w) in d_pred.iter_mut().zip(&pred).zip(target).zip(weight) {
                let r = p - t;
                dense += (w * r * r) as f64;
                *d = 2.0 * w * r / on_part * w_aux * scale;
            }
            loss += w_aux * (dense as f32 / on_part);
            grads.aux.add(f, &d_pred, &self.aux);
            let df = d_features.get_or_insert_with(|| vec![0.0; f.len()]);
            matmul_nt(df, &d_pred, &self.aux.w, n, 3, self.aux.d_in, true);
        }
        if let (Some((_, tape)), Some(df)) = (&encoded, d_features) {
            self.encode_backward(x, tape, df, grads);
        }
        Ok(loss)
    }

    /// [`CpuNet::encode`] with its tape.
    fn encode_train(&self, x: &PreparedInput, n: usize) -> (Vec<f32>, EncoderTape) {
        let points = point_rows(x);
        let k = self.k;
        let (x1, t1) = self.e1.forward_train(&points, &x.xyz_graph, k);
        let g2 = self.dynamic.then(|| feature_graph(&x1, n, k));
        let (x2, t2) = self
            .e2
            .forward_train(&x1, g2.as_deref().unwrap_or(&x.xyz_graph), k);
        let g3 = self.dynamic.then(|| feature_graph(&x2, n, k));
        let (x3, t3) = self
            .e3
            .forward_train(&x2, g3.as_deref().unwrap_or(&x.xyz_graph), k);
        let local = local_rows([&x1, &x2, &x3], n);
        let g = self.global.lin.d_out;
        let global_pre = self.global.norm.tape(self.global.lin.forward(&local, n), g);
        let mut global = vec![0.0; g];
        let mut global_arg = vec![0; g];
        let m = &global_pre.m;
        leaky_affine_argmax_into(
            &global_pre.pre,
            &m.scale,
            &m.shift,
            &mut global,
            &mut global_arg,
        );
        let out = self
            .out
            .norm
            .tape(self.out_mapped(&local, &global, n), self.out.lin.d_out);
        let features = out.activated();
        let tape = EncoderTape {
            points,
            x1,
            x2,
            g2,
            g3,
            t1,
            t2,
            t3,
            local,
            global_pre,
            global_arg,
            global,
            out,
        };
        (features, tape)
    }

    /// The encoder's weights' gradients from that of its features `d` `[N, f]`.
    fn encode_backward(
        &self,
        x: &PreparedInput,
        t: &EncoderTape,
        mut d: Vec<f32>,
        grads: &mut CpuGrads,
    ) {
        let n = x.points_norm.len();
        let (f, g) = (self.out.lin.d_out, self.global.lin.d_out);
        let local_c = t.local.len() / n;
        // The output block: y = local·W_l + global·W_g (the global row added to every row).
        self.out.norm.backward(&t.out, &mut d, &mut grads.out.norm);
        let mut col = vec![0.0; f];
        add_column_sums(&mut col, &d);
        let (w_local, w_global) = grads.out.w.split_at_mut(local_c * f);
        matmul_tn(w_local, &t.local, &d, local_c, n, f, true);
        for (row, &gv) in w_global.chunks_exact_mut(f).zip(&t.global) {
            for (w, s) in row.iter_mut().zip(&col) {
                *w += gv * s;
            }
        }
        let mut d_global = vec![0.0; g];
        matmul_nt(&mut d_global, &col, &self.out_global, 1, f, g, false);
        let mut d_local = vec![0.0; n * local_c];
        matmul_nt(&mut d_local, &d, &self.out_local, n, f, local_c, false);
        // The global block: its max over the rows sends each gradient to one row.
        let mut dg = vec![0.0; n * g];
        for (ch, (&r, &v)) in t.global_arg.iter().zip(&d_global).enumerate() {
            dg[r as usize * g + ch] = v;
        }
        self.global
            .norm
            .backward(&t.global_pre, &mut dg, &mut grads.global.norm);
        matmul_tn(&mut grads.global.w, &t.local, &dg, local_c, n, g, true);
        matmul_nt(&mut d_local, &dg, &self.global.lin.w, n, g, local_c, true);
        // The three edge convolutions, last first, each passing its input's gradient back.
        let c = local_c / 3;
        let part = |p: usize| -> Vec<f32> {
            d_local
                .chunks_exact(local_c)
                .flat_map(|r| &r[p * c..(p + 1) * c])
                .copied()
                .collect()
        };
        let k = self.k;
        let xyz = &x.xyz_graph;
        let dx2_from_3 = self.e3.backward(
            &t.x2,
            t.g3.as_deref().unwrap_or(xyz),
            k,
            &t.t3,
            &part(2),
            &mut grads.e3,
        );
        let mut dx2 = part(1);
        add_into(&mut dx2, &dx2_from_3);
        let dx1_from_2 = self.e2.backward(
            &t.x1,
            t.g2.as_deref().unwrap_or(xyz),
            k,
            &t.t2,
            &dx2,
            &mut grads.e2,
        );
        let mut dx1 = part(0);
        add_into(&mut dx1, &dx1_from_2);
        self.e1
            .backward(&t.points, xyz, k, &t.t1, &dx1, &mut grads.e1);
    }

    /// The aggregator and head of the training forward pass (with dropout), with their tape.
    /// # Shapes: features `[N, f]` → logits `[C]`.
    fn score_train(
        &self,
        x: &PreparedInput,
        features: Option<&[f32]>,
        masks: &DropoutMasks,
    ) -> (Vec<f32>, ScoreTape) {
        let (kw, ck, c) = (self.key_width, x.neighbours.len(), x.candidates);
        let mut pre = vec![0.0; ck * kw];
        let (mut off, mut zx, mut hx) = (Vec::new(), Vec::new(), Vec::new());
        if self.use_offsets {
            off = x.offsets.iter().flat_map(|o| [o.x, o.y, o.z]).collect();
            zx = self.h_x.forward(&off, ck);
            hx = gelu_of(&zx);
            matmul(&mut pre, &hx, &self.h_hat_x.w, ck, kw, kw, false);
        }
        if let Some(b) = &self.h_hat_x.b {
            for row in pre.chunks_exact_mut(kw) {
                add_into(row, b);
            }
        }
        let (mut zf, mut hf) = (Vec::new(), Vec::new());
        if let Some(f) = features {
            let n = f.len() / self.h_f.d_in;
            zf = self.h_f.forward(f, n);
            hf = gelu_of(&zf);
            let q = self.h_hat_f.forward(&hf, n); // [N, kw]
            for (row, &j) in pre.chunks_exact_mut(kw).zip(&x.neighbours) {
                add_into(row, &q[j as usize * kw..][..kw]);
            }
        }
        // [C·K, kw] rows, candidate-major: row r is keypoint r mod K of candidate r / K.
        let mut h = gelu_of(&pre);
        for row in h.chunks_exact_mut(masks.keypoints.len()) {
            mul_into(row, &masks.keypoints);
        }
        let mut z: [Vec<f32>; 3] = Default::default();
        let mut a: [Vec<f32>; 3] = Default::default();
        for i in 0..3 {
            let input = if i == 0 { &h } else { &a[i - 1] };
            z[i] = self.head[i].forward(input, c);
            let mut out = gelu_of(&z[i]);
            mul_into(&mut out, &masks.head[i]);
            a[i] = out;
        }
        let logits = self.head_out.forward(&a[2], c);
        let tape = ScoreTape {
            off,
            zx,
            hx,
            zf,
            hf,
            pre,
            h,
            z,
            a,
        };
        (logits, tape)
    }

    /// The aggregator's and head's weights' gradients from the logits' `dl` `[C]`; returns the
    /// gradient of the features (None where the feature term is ablated).
    fn score_backward(
        &self,
        x: &PreparedInput,
        features: Option<&[f32]>,
        masks: &DropoutMasks,
        t: &ScoreTape,
        dl: &[f32],
        grads: &mut CpuGrads,
    ) -> Option<Vec<f32>> {
        let (kw, ck, c) = (self.key_width, x.neighbours.len(), x.candidates);
        let out = &self.head_out;
        grads.head_out.add(&t.a[2], dl, out);
        let mut da = vec![0.0; c * out.d_in];
        matmul_nt(&mut da, dl, &out.w, c, 1, out.d_in, false);
        for i in (0..3).rev() {
            // a = GELU(z) ⊙ mask: dz = da ⊙ mask ⊙ GELU′(z).
            let layer = &self.head[i];
            mul_into(&mut da, &masks.head[i]);
            gelu_back(&mut da, &t.z[i]);
            let input = if i == 0 { &t.h } else { &t.a[i - 1] };
            grads.head[i].add(input, &da, layer);
            let mut d_in = vec![0.0; c * layer.d_in];
            matmul_nt(&mut d_in, &da, &layer.w, c, layer.d_out, layer.d_in, false);
            da = d_in;
        }
        // The head's input [C, K·kw] → ĥ's pre-GELU rows [C·K, kw].
        for row in da.chunks_exact_mut(masks.keypoints.len()) {
            mul_into(row, &masks.keypoints);
        }
        gelu_back(&mut da, &t.pre);
        if let Some(b) = &mut grads.h_hat_x.b {
            add_column_sums(b, &da);
        }
        if self.use_offsets {
            matmul_tn(&mut grads.h_hat_x.w, &t.hx, &da, kw, ck, kw, true);
            let mut dhx = vec![0.0; ck * kw];
            matmul_nt(&mut dhx, &da, &self.h_hat_x.w, ck, kw, kw, false);
            gelu_back(&mut dhx, &t.zx);
            grads.h_x.add(&t.off, &dhx, &self.h_x);
        }
        let f = features?;
        let n = f.len() / self.h_f.d_in;
        // The gathered W_f·h_f: each row's gradient goes back to its crop point.
        let mut dq = vec![0.0; n * kw];
        for (row, &j) in da.chunks_exact(kw).zip(&x.neighbours) {
            add_into(&mut dq[j as usize * kw..][..kw], row);
        }
        grads.h_hat_f.add(&t.hf, &dq, &self.h_hat_f);
        let mut dhf = vec![0.0; n * kw];
        matmul_nt(&mut dhf, &dq, &self.h_hat_f.w, n, kw, kw, false);
        gelu_back(&mut dhf, &t.zf);
        grads.h_f.add(f, &dhf, &self.h_f);
        let mut df = vec![0.0; n * self.h_f.d_in];
        matmul_nt(&mut df, &dhf, &self.h_f.w, n, kw, self.h_f.d_in, false);
        Some(df)
    }
}

/// GELU of every value (a new buffer).
fn gelu_of(z: &[f32]) -> Vec<f32> {
    let mut a = z.to_vec();
    super::gelu_in_place(&mut a);
    a
}

kernel! {
    /// `a += b`.
    fn add_into(a: &mut [f32], b: &[f32]) {
        for (a, b) in a.iter_mut().zip(b) {
            *a += b;
        }
    }
}

kernel! {
    /// `a *= b`, elementwise.
    fn mul_into(a: &mut [f32], b: &[f32]) {
        for (a, b) in a.iter_mut().zip(b) {
            *a *= b;
        }
    }
}

kernel! {
    /// Adds the column sums of `x` `[rows, C]` into `s` `[C]`.
    fn add_column_sums(s: &mut [f32], x: &[f32]) {
        for row in x.chunks_exact(s.len()) {
            for (s, v) in s.iter_mut().zip(row) {
                *s += v;
            }
        }
    }
}

kernel! {
    /// Through the LeakyReLU, `d *= LeakyReLU′(scale · pre + shift)` (burn's `0.2·x +
    /// 0.8·relu(x)`: 1 above 0, 0.2 at and below), in place, and adds the column sums of that
    /// `d` and of `d · (pre − mean) · inv` into `s` and `q`. `affine`: scale, shift, mean, inv
    /// per channel.
    fn leaky_grad_sums(d: &mut [f32], pre: &[f32], affine: [&[f32]; 4], s: &mut [f32], q: &mut [f32]) {
        let slope = SLOPE as f32;
        let [scale, shift, mean, inv] = affine;
        let c = s.len();
        for (dr, pr) in d.chunks_exact_mut(c).zip(pre.chunks_exact(c)) {
            let per_channel = scale.iter().zip(shift).zip(mean.iter().zip(inv));
            let sums = s.iter_mut().zip(q.iter_mut());
            for (((g, p), ((a, b), (m, i))), (s, q)) in dr.iter_mut().zip(pr).zip(per_channel).zip(sums) {
                let v = if a * p + b <= 0.0 { *g * slope } else { *g };
                *g = v;
                *s += v;
                *q += v * (p - m) * i;
            }
        }
    }
}

kernel! {
    /// `d = a · d + b · pre + z` per channel.
    fn affine_pair(d: &mut [f32], pre: &[f32], a: &[f32], b: &[f32], z: &[f32]) {
        let c = a.len();
        for (dr, pr) in d.chunks_exact_mut(c).zip(pre.chunks_exact(c)) {
            for ((((d, p), a), b), z) in dr.iter_mut().zip(pr).zip(a).zip(b).zip(z) {
                *d = a * *d + b * p + z;
            }
        }
    }
}

/// GELU′ of the polynomial GELU `(x + |x| − t/p)/2`, `t = min(|x|, 10)`, `p = q(t)¹⁶`:
/// `(1 + s − s·(1/p − 16·t·q′/q¹⁷))/2` with s the sign of x (0 at 0, as burn's `abs`), and
/// `(1 + s)/2` past the clamp.
#[inline(always)]
fn gelu_grad1(x: f32, coef: &[f32; 6]) -> f32 {
    let s = if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    };
    let t = x.abs();
    if t >= GELU_TAIL as f32 {
        return 0.5 * (1.0 + s);
    }
    let mut q = t * coef[5];
    let mut dq = 6.0 * coef[5];
    for i in (0..5).rev() {
        q = (q + coef[i]) * t;
        dq = dq * t + (i + 1) as f32 * coef[i];
    }
    let q = q + 1.0;
    let mut p = q;
    for _ in 0..4 {
        p *= p;
    }
    let inner = 1.0 / p - 16.0 * t * dq / (p * q);
    0.5 * (1.0 + s - s * inner)
}

kernel! {
    /// `d *= GELU′(z)`.
    fn gelu_back(d: &mut [f32], z: &[f32]) {
        let coef = gelu_coefficients();
        for (d, z) in d.iter_mut().zip(z) {
            *d *= gelu_grad1(*z, &coef);
        }
    }
}
