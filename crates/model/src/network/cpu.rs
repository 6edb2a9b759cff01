//! The network's forward pass in plain Rust on the CPU (issue 15): the same layers, weights and
//! rewrites as [`PoseNet`]'s burn forward pass, with the element-wise work fused into the passes
//! that have the data in hand — GroupNorm's statistics while a gather or a matrix product's
//! output is read, GroupNorm + LeakyReLU (+ the max over neighbours or rows) in one pass, GELU +
//! bias + the gathered `W_f h_f` in one pass — and the matrix products through `gemm` (the crate
//! burn's Flex backend uses), with no tensor allocated per operation. Exact up to the summation
//! order: logits within 1e-4 of burn's (`tests::network::the_cpu_forward_matches_burn_*`).
//!
//! Training on the CPU runs the same passes with what the backward pass needs kept, and that
//! backward pass by hand ([`backward`]).

use std::time::Instant;

use burn::nn::{GroupNorm, Linear};
use burn::prelude::*;

use super::{Dgcnn, ERF_7_1_28, GELU_TAIL, NetTimes, PoseNet, SLOPE};
use crate::ModelError;
use crate::input::PreparedInput;

/// Rows of a feature-distance block in the dynamic graph's k-NN (`[ROWS, N]` at a time).
const KNN_BLOCK_ROWS: usize = 64;
/// Work (m·n·k multiply-adds) above which a matrix product uses every rayon thread (burn's
/// Flex threshold).
const PARALLEL_WORK: usize = 192 * 192 * 192;

/// Hot loops, compiled twice: for the baseline and (chosen at run time) for AVX2, where the
/// compiler vectorises them 8 floats wide.
macro_rules! kernel {
    ($(#[$doc:meta])* fn $name:ident($($arg:ident: $ty:ty),*) $(-> $ret:ty)? $body:block) => {
        $(#[$doc])*
        fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                if std::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2 (checked just now).
                    return unsafe { avx2($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}

mod backward;
pub use backward::{CpuGrads, LossTerms};

fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, ModelError> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| ModelError::DamagedModel(format!("weights are not f32: {e:?}")))
}

/// A bias-optional linear layer, `[d_in, d_out]` row-major.
#[derive(Debug, Clone)]
struct Dense {
    w: Vec<f32>,
    b: Option<Vec<f32>>,
    d_in: usize,
    d_out: usize,
}

impl Dense {
    fn of(l: &Linear) -> Result<Self, ModelError> {
        let [d_in, d_out] = l.weight.val().dims();
        Ok(Self {
            w: to_vec(l.weight.val())?,
            b: l.bias.as_ref().map(|b| to_vec(b.val())).transpose()?,
            d_in,
            d_out,
        })
    }

    /// Input rows `from..to` of the weight (the part of a layer applied to a slice of a
    /// concatenated input), without the bias.
    fn rows(&self, from: usize, to: usize) -> Vec<f32> {
        self.w[from * self.d_out..to * self.d_out].to_vec()
    }

    /// `x · W (+ b)`. # Shapes: `[rows, d_in]` → `[rows, d_out]`.
    fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let mut y = vec![0.0; rows * self.d_out];
        match &self.b {
            Some(b) => {
                for r in y.chunks_exact_mut(self.d_out) {
                    r.copy_from_slice(b);
                }
                matmul(&mut y, x, &self.w, rows, self.d_in, self.d_out, true);
            }
            None => matmul(&mut y, x, &self.w, rows, self.d_in, self.d_out, false),
        }
        y
    }
}

/// GroupNorm(groups) over all rows as one sample + LeakyReLU(0.2), as per-channel
/// `scale · x + shift` once the statistics are known.
#[derive(Debug, Clone)]
struct Norm {
    gamma: Option<Vec<f32>>,
    beta: Option<Vec<f32>>,
    groups: usize,
    eps: f64,
}

impl Norm {
    fn of(n: &GroupNorm) -> Result<Self, ModelError> {
        Ok(Self {
            gamma: n.gamma.as_ref().map(|g| to_vec(g.val())).transpose()?,
            beta: n.beta.as_ref().map(|b| to_vec(b.val())).transpose()?,
            groups: n.num_groups,
            eps: n.epsilon,
        })
    }

    /// Per-channel `(scale, shift)` from column sums and sums of squares over `rows` rows.
    fn affine(&self, stats: &ColumnStats, rows: usize) -> (Vec<f32>, Vec<f32>) {
        let m = self.moments(stats, rows);
        (m.scale, m.shift)
    }

    /// The groups' statistics from column sums and sums of squares over `rows` rows.
    fn moments(&self, stats: &ColumnStats, rows: usize) -> Moments {
        let c = stats.sum.len();
        let per = c / self.groups;
        let count = (rows * per) as f64;
        let mut m = Moments {
            mean: vec![0.0; self.groups],
            inv_std: vec![0.0; self.groups],
            scale: vec![0.0; c],
            shift: vec![0.0; c],
        };
        for g in 0..self.groups {
            let cols = g * per..(g + 1) * per;
            let mean = stats.sum[cols.clone()].iter().sum::<f64>() / count;
            let var = (stats.sq[cols.clone()].iter().sum::<f64>() / count - mean * mean).max(0.0);
            let inv_std = 1.0 / (var + self.eps).sqrt();
            (m.mean[g], m.inv_std[g]) = (mean, inv_std);
            for ch in cols {
                let gamma = self.gamma_of(ch);
                let beta = self.beta.as_ref().map_or(0.0, |v| v[ch] as f64);
                m.scale[ch] = (gamma * inv_std) as f32;
                m.shift[ch] = (beta - mean * gamma * inv_std) as f32;
            }
        }
        m
    }

    fn gamma_of(&self, ch: usize) -> f64 {
        self.gamma.as_ref().map_or(1.0, |v| v[ch] as f64)
    }
}

/// A GroupNorm's statistics over its rows: per group the mean and `1/√(var + ε)`, and the
/// per-channel affine `scale · x + shift` they make with γ and β.
#[derive(Debug, Clone)]
struct Moments {
    mean: Vec<f64>,
    inv_std: Vec<f64>,
    scale: Vec<f32>,
    shift: Vec<f32>,
}

/// Column sums and sums of squares, accumulated in f32 over blocks of rows and in f64 across
/// blocks.
struct ColumnStats {
    sum: Vec<f64>,
    sq: Vec<f64>,
}

/// Rows summed in f32 before they are added into the f64 totals.
const STATS_BLOCK: usize = 64;

impl ColumnStats {
    fn of(x: &[f32], c: usize) -> Self {
        let mut s = Self {
            sum: vec![0.0; c],
            sq: vec![0.0; c],
        };
        let (mut bs, mut bq) = (vec![0.0f32; c], vec![0.0f32; c]);
        for block in x.chunks(STATS_BLOCK * c) {
            column_sums(block, &mut bs, &mut bq);
            s.add(&mut bs, &mut bq);
        }
        s
    }

    fn add(&mut self, bs: &mut [f32], bq: &mut [f32]) {
        for ((t, q), (s, sq)) in self
            .sum
            .iter_mut()
            .zip(&mut self.sq)
            .zip(bs.iter_mut().zip(bq))
        {
            *t += *s as f64;
            *q += *sq as f64;
            *s = 0.0;
            *sq = 0.0;
        }
    }
}

/// One ConvBlock: bias-free linear + GroupNorm + LeakyReLU.
#[derive(Debug, Clone)]
struct Block {
    lin: Dense,
    norm: Norm,
}

impl Block {
    fn of(b: &super::ConvBlock) -> Result<Self, ModelError> {
        Ok(Self {
            lin: Dense::of(&b.linear)?,
            norm: Norm::of(&b.norm)?,
        })
    }

    /// GroupNorm + LeakyReLU of an already mapped `[rows, c]`, in place.
    fn activate(&self, y: &mut [f32], c: usize) {
        let rows = y.len() / c;
        let (scale, shift) = self.norm.affine(&ColumnStats::of(y, c), rows);
        leaky_affine(y, &scale, &shift);
    }
}

/// EdgeConv's weights: the first block's split `W₁` (for x_j) and `W₂ − W₁` (for x_i).
#[derive(Debug, Clone)]
struct EdgeConv {
    w_j: Vec<f32>,
    w_i: Vec<f32>,
    c_in: usize,
    first: Block,
    rest: Vec<Block>,
}

impl EdgeConv {
    fn of(blocks: &[&super::ConvBlock]) -> Result<Self, ModelError> {
        let first = Block::of(blocks[0])?;
        let c_in = first.lin.d_in / 2;
        let w_j = first.lin.rows(0, c_in);
        let w_i: Vec<f32> = first
            .lin
            .rows(c_in, 2 * c_in)
            .iter()
            .zip(&w_j)
            .map(|(b, a)| b - a)
            .collect();
        Ok(Self {
            w_j,
            w_i,
            c_in,
            first,
            rest: blocks[1..]
                .iter()
                .map(|b| Block::of(b))
                .collect::<Result<_, _>>()?,
        })
    }

    /// # Shapes: x `[N, C]`, graph `[N, k]` → `[N, C_out]` (max over the k neighbours).
    fn forward(&self, x: &[f32], graph: &[u32], k: usize) -> Vec<f32> {
        let n = x.len() / self.c_in;
        let (mut e, stats) = self.edges(x, graph, k);
        let (scale, shift) = self.first.norm.affine(&stats, k * n);
        let Some((last, middle)) = self.rest.split_last() else {
            return leaky_affine_max(&e, &scale, &shift, k);
        };
        leaky_affine(&mut e, &scale, &shift);
        for b in middle {
            e = b.lin.forward(&e, k * n);
            b.activate(&mut e, b.lin.d_out);
        }
        let y = last.lin.forward(&e, k * n);
        let rows = k * n;
        let (scale, shift) = last.norm.affine(&ColumnStats::of(&y, last.lin.d_out), rows);
        leaky_affine_max(&y, &scale, &shift, k)
    }

    /// The first block's linear map of every edge, `W₁x_j + (W₂ − W₁)x_i`, and its column
    /// statistics. # Shapes: x `[N, C]`, graph `[N, k]` → neighbour-major `[k · N, C_out]`.
    fn edges(&self, x: &[f32], graph: &[u32], k: usize) -> (Vec<f32>, ColumnStats) {
        let (n, c_in, c) = (x.len() / self.c_in, self.c_in, self.first.lin.d_out);
        let mut per_j = vec![0.0; n * c];
        let mut per_i = vec![0.0; n * c];
        matmul(&mut per_j, x, &self.w_j, n, c_in, c, false);
        matmul(&mut per_i, x, &self.w_i, n, c_in, c, false);
        // Neighbour-major edges [k, N, C]: e = W₁x_j + (W₂ − W₁)x_i, statistics on the way.
        let mut e = vec![0.0; k * n * c];
        let mut stats = ColumnStats {
            sum: vec![0.0; c],
            sq: vec![0.0; c],
        };
        let (mut bs, mut bq) = (vec![0.0f32; c], vec![0.0f32; c]);
        for s in 0..k {
            for start in (0..n).step_by(STATS_BLOCK) {
                for i in start..(start + STATS_BLOCK).min(n) {
                    let j = graph[i * k + s] as usize;
                    let row = &mut e[(s * n + i) * c..][..c];
                    gather_add_row(
                        row,
                        &per_j[j * c..][..c],
                        &per_i[i * c..][..c],
                        &mut bs,
                        &mut bq,
                    );
                }
                stats.add(&mut bs, &mut bq);
            }
        }
        (e, stats)
    }
}

/// The whole network's weights for the plain-Rust forward pass.
#[derive(Debug, Clone)]
pub struct CpuNet {
    e1: EdgeConv,
    e2: EdgeConv,
    e3: EdgeConv,
    global: Block,
    /// The output block's weight rows for the local features `[3c, f]` and the global `[g, f]`.
    out_local: Vec<f32>,
    out_global: Vec<f32>,
    out: Block,
    k: usize,
    dynamic: bool,
    h_x: Dense,
    h_f: Dense,
    h_hat_x: Dense,
    h_hat_f: Dense,
    head: [Dense; 3],
    head_out: Dense,
    /// The training-only dense head.
    aux: Dense,
    keypoints: usize,
    key_width: usize,
    use_offsets: bool,
    use_features: bool,
}

impl CpuNet {
    /// The weights of `net`, copied out of its tensors.
    pub fn of(net: &PoseNet<Dgcnn>) -> Result<Self, ModelError> {
        let enc = &net.encoder;
        let out = Block::of(&enc.out)?;
        let local = enc.e1b.linear.weight.val().dims()[1] * 3;
        let out_local = out.lin.rows(0, local);
        let out_global = out.lin.rows(local, out.lin.d_in);
        Ok(Self {
            e1: EdgeConv::of(&[&enc.e1a, &enc.e1b])?,
            e2: EdgeConv::of(&[&enc.e2a, &enc.e2b])?,
            e3: EdgeConv::of(&[&enc.e3])?,
            global: Block::of(&enc.global)?,
            out_local,
            out_global,
            out,
            k: enc.k,
            dynamic: enc.dynamic,
            h_x: Dense::of(&net.h_x)?,
            h_f: Dense::of(&net.h_f)?,
            h_hat_x: Dense::of(&net.h_hat_x)?,
            h_hat_f: Dense::of(&net.h_hat_f)?,
            head: [
                Dense::of(&net.head1)?,
                Dense::of(&net.head2)?,
                Dense::of(&net.head3)?,
            ],
            head_out: Dense::of(&net.head_out)?,
            aux: Dense::of(&net.aux)?,
            keypoints: net.keypoints,
            key_width: net.key_width,
            use_offsets: net.use_offsets,
            use_features: net.use_features,
        })
    }

    /// Every candidate's logit `[C]` and the stages' times.
    pub fn forward(&self, x: &PreparedInput) -> Result<(Vec<f32>, NetTimes), ModelError> {
        let n = x.points_norm.len();
        let k = x.xyz_graph.len().checked_div(n).unwrap_or(0);
        let ck = x.neighbours.len();
        if n == 0 || k == 0 || k != self.k || ck != x.candidates * self.keypoints {
            return Err(ModelError::InputMismatch(format!(
                "the prepared input ({n} points, {k} neighbours, {ck} keypoint rows for {} candidates) does not fit the network (k {}, {} keypoints)",
                x.candidates, self.k, self.keypoints
            )));
        }
        let mut times = NetTimes::default();
        let start = Instant::now();
        let features = self.use_features.then(|| self.encode(x, n));
        times.encoder = start.elapsed();
        let start = Instant::now();
        let h = self.aggregate(x, features.as_deref(), n);
        times.aggregator = start.elapsed();
        let start = Instant::now();
        let logits = self.head(h, x.candidates);
        times.head = start.elapsed();
        Ok((logits, times))
    }

    /// The encoder's per-point features. # Shapes: `[N, f]`.
    fn encode(&self, x: &PreparedInput, n: usize) -> Vec<f32> {
        let points = point_rows(x);
        let k = self.k;
        let x1 = self.e1.forward(&points, &x.xyz_graph, k);
        let g2 = self.dynamic.then(|| feature_graph(&x1, n, k));
        let x2 = self
            .e2
            .forward(&x1, g2.as_deref().unwrap_or(&x.xyz_graph), k);
        let g3 = self.dynamic.then(|| feature_graph(&x2, n, k));
        let x3 = self
            .e3
            .forward(&x2, g3.as_deref().unwrap_or(&x.xyz_graph), k);
        let local = local_rows([&x1, &x2, &x3], n);
        // The global feature: GroupNorm + LeakyReLU, max over the rows, never stored per row.
        let g = self.global.lin.d_out;
        let y = self.global.lin.forward(&local, n);
        let (scale, shift) = self.global.norm.affine(&ColumnStats::of(&y, g), n);
        let global = leaky_affine_max(&y, &scale, &shift, n);
        let mut y = self.out_mapped(&local, &global, n);
        self.out.activate(&mut y, self.out.lin.d_out);
        y
    }

    /// The output block's linear map of `[local, global]` as `W_l·local + W_g·global`: the
    /// global half one row, added to every row. # Shapes: `[N, 3c]`, `[g]` → `[N, f]`.
    fn out_mapped(&self, local: &[f32], global: &[f32], n: usize) -> Vec<f32> {
        let (f, g) = (self.out.lin.d_out, global.len());
        let mut row = vec![0.0; f];
        matmul(&mut row, global, &self.out_global, 1, g, f, false);
        let mut y = vec![0.0; n * f];
        for r in y.chunks_exact_mut(f) {
            r.copy_from_slice(&row);
        }
        matmul(&mut y, local, &self.out_local, n, local.len() / n, f, true);
        y
    }

    /// ĥ = GELU(W_x GELU(h_x(offset)) + b + W_f GELU(h_f(feature of the neighbour))).
    /// # Shapes: → `[C, K · key width]`.
    fn aggregate(&self, x: &PreparedInput, features: Option<&[f32]>, n: usize) -> Vec<f32> {
        let (kw, ck) = (self.key_width, x.neighbours.len());
        let mut h = vec![0.0; ck * kw];
        if self.use_offsets {
            let off: Vec<f32> = x.offsets.iter().flat_map(|o| [o.x, o.y, o.z]).collect();
            let mut hx = self.h_x.forward(&off, ck);
            gelu_in_place(&mut hx);
            matmul(&mut h, &hx, &self.h_hat_x.w, ck, kw, kw, false);
        }
        let bias = self.h_hat_x.b.as_deref();
        match features {
            Some(f) => {
                let mut hf = self.h_f.forward(f, n);
                gelu_in_place(&mut hf);
                let hf = self.h_hat_f.forward(&hf, n); // [N, kw]
                add_gathered_gelu(&mut h, &hf, &x.neighbours, bias, kw);
            }
            None => add_bias_gelu(&mut h, bias, kw),
        }
        h
    }

    /// Linear → GELU three times, then the logit. # Shapes: `[C, K · kw]` → `[C]`.
    fn head(&self, mut h: Vec<f32>, c: usize) -> Vec<f32> {
        for layer in &self.head {
            h = layer.forward(&h, c);
            gelu_in_place(&mut h);
        }
        self.head_out.forward(&h, c)
    }
}

/// The encoder's input rows, xyz + normal. # Shapes: `[N, 6]`.
pub(super) fn point_rows(x: &PreparedInput) -> Vec<f32> {
    x.points_norm
        .iter()
        .zip(&x.normals)
        .flat_map(|(p, v)| [p.x, p.y, p.z, v.x, v.y, v.z])
        .collect()
}

/// The three edge convolutions' outputs side by side per point.
/// # Shapes: 3 × `[N, c]` → `[N, 3c]`.
fn local_rows(parts: [&[f32]; 3], n: usize) -> Vec<f32> {
    let c = parts[0].len() / n;
    let mut local = Vec::with_capacity(3 * c * n);
    for i in 0..n {
        for part in parts {
            local.extend_from_slice(&part[i * c..][..c]);
        }
    }
    local
}

/// `dst[m, n] (+)= lhs[m, k] · rhs[k, n]`, row-major, through `gemm`.
fn matmul(dst: &mut [f32], lhs: &[f32], rhs: &[f32], m: usize, k: usize, n: usize, add: bool) {
    product(dst, lhs, rhs, [m, k, n], [false, false], add);
}

/// `dst[m, n] (+)= lhs[k, m]ᵀ · rhs[k, n]` (a weight's gradient: inputᵀ · output gradient).
fn matmul_tn(dst: &mut [f32], lhs: &[f32], rhs: &[f32], m: usize, k: usize, n: usize, add: bool) {
    product(dst, lhs, rhs, [m, k, n], [true, false], add);
}

/// `dst[m, n] (+)= lhs[m, k] · rhs[n, k]ᵀ` (an input's gradient: output gradient · weightᵀ).
fn matmul_nt(dst: &mut [f32], lhs: &[f32], rhs: &[f32], m: usize, k: usize, n: usize, add: bool) {
    product(dst, lhs, rhs, [m, k, n], [false, true], add);
}

/// The product of row-major operands, either of them read transposed, through `gemm`.
fn product(
    dst: &mut [f32],
    lhs: &[f32],
    rhs: &[f32],
    [m, k, n]: [usize; 3],
    [lhs_t, rhs_t]: [bool; 2],
    add: bool,
) {
    assert!(dst.len() == m * n && lhs.len() == m * k && rhs.len() == k * n);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !add {
            dst.fill(0.0);
        }
        return;
    }
    let parallelism = if m * n * k >= PARALLEL_WORK && rayon::current_num_threads() > 1 {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    // (column stride, row stride) of an operand stored row-major as [rows, cols] and read as
    // its transpose or as it is.
    let (lhs_cs, lhs_rs) = if lhs_t { (m, 1) } else { (1, k) };
    let (rhs_cs, rhs_rs) = if rhs_t { (k, 1) } else { (1, n) };
    // SAFETY: the three buffers hold exactly m·n, m·k and k·n elements (asserted above); the
    // strides address [m, k] and [k, n] within them (read as stored or transposed) and dst
    // row-major; dst does not alias the inputs (&mut).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            add,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// The k nearest rows of `x` in feature space (itself included), blocked: the squared
/// distances `|x_i|² + |x_j|² − 2 x_i·x_j` of `KNN_BLOCK_ROWS` rows at a time, each row's k
/// smallest kept by insertion. # Shapes: `[N, C]` → `[N · k]`.
pub(super) fn feature_graph(x: &[f32], n: usize, k: usize) -> Vec<u32> {
    let c = x.len() / n;
    let k = k.min(n);
    let sq: Vec<f32> = x
        .chunks_exact(c)
        .map(|r| r.iter().map(|v| v * v).sum())
        .collect();
    let mut graph = vec![0u32; n * k];
    let mut dots = vec![0.0f32; KNN_BLOCK_ROWS * n];
    for start in (0..n).step_by(KNN_BLOCK_ROWS) {
        let rows = KNN_BLOCK_ROWS.min(n - start);
        let dots = &mut dots[..rows * n];
        // SAFETY: lhs = rows × c of x (row-major), rhs = xᵀ (c × n: column stride c, row
        // stride 1) within x, dst = rows × n row-major.
        unsafe {
            gemm::gemm(
                rows,
                n,
                c,
                dots.as_mut_ptr(),
                1,
                n as isize,
                false,
                x[start * c..].as_ptr(),
                1,
                c as isize,
                x.as_ptr(),
                c as isize,
                1,
                1.0,
                1.0,
                false,
                false,
                false,
                gemm::Parallelism::None,
            );
        }
        for r in 0..rows {
            let i = start + r;
            // A row's ranking key: |x_j|² − 2 x_i·x_j (|x_i|² is the same for every j).
            let keys = &mut dots[r * n..][..n];
            ranking_keys(keys, &sq);
            let best = k_smallest(keys, k);
            let row = &mut graph[i * k..][..k];
            // Fewer than k only where keys are NaN (damaged weights): the point itself fills.
            row.fill(i as u32);
            row[..best.len()].copy_from_slice(&best);
        }
    }
    graph
}

/// Keys per chunk in [`k_smallest`]: the chunks' minima bound the k-th smallest key.
const SCAN_CHUNK: usize = 64;

/// The indices of the `k` smallest of `keys`, ascending (ties: the lower index first; NaN keys
/// never chosen). The k-th smallest of the chunks' minima is at least the k-th smallest key
/// (those k minima are k distinct keys), so only keys up to it are candidates: two vectorised
/// passes and a sort of a few dozen candidates, instead of an insertion per key.
fn k_smallest(keys: &[f32], k: usize) -> Vec<u32> {
    let minima: Vec<f32> = keys.chunks(SCAN_CHUNK).map(chunk_min).collect();
    let bound = if minima.len() >= k && k > 0 {
        let mut m = minima.clone();
        *m.select_nth_unstable_by(k - 1, f32::total_cmp).1
    } else {
        f32::INFINITY
    };
    let mut found: Vec<(f32, u32)> = Vec::with_capacity(4 * k);
    for (c, (chunk, &min)) in keys.chunks(SCAN_CHUNK).zip(&minima).enumerate() {
        if min <= bound {
            for (o, &v) in chunk.iter().enumerate() {
                if v <= bound {
                    found.push((v, (c * SCAN_CHUNK + o) as u32));
                }
            }
        }
    }
    found.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    found.into_iter().take(k).map(|(_, j)| j).collect()
}

kernel! {
    /// `keys[j] = sq[j] − 2 · keys[j]` (the dot products in, the ranking keys out).
    fn ranking_keys(keys: &mut [f32], sq: &[f32]) {
        for (v, s) in keys.iter_mut().zip(sq) {
            *v = s - 2.0 * *v;
        }
    }
}

kernel! {
    /// The smallest of `v` (NaN ignored), in eight lanes.
    fn chunk_min(v: &[f32]) -> f32 {
        let mut m = [f32::INFINITY; 8];
        let mut lanes = v.chunks_exact(8);
        for c in &mut lanes {
            for (m, &x) in m.iter_mut().zip(c) {
                *m = if x < *m { x } else { *m };
            }
        }
        let tail = lanes.remainder().iter().fold(f32::INFINITY, |a, &x| if x < a { x } else { a });
        m.iter().fold(tail, |a, &x| if x < a { x } else { a })
    }
}

/// GELU of one value: the polynomial of [`super::gelu`], element by element.
#[inline(always)]
fn gelu1(x: f32, coef: &[f32; 6]) -> f32 {
    let abs = x.abs();
    let t = abs.min(GELU_TAIL as f32);
    let mut p = t * coef[5];
    for i in (0..5).rev() {
        p = (p + coef[i]) * t;
    }
    let mut p = p + 1.0;
    for _ in 0..4 {
        p *= p;
    }
    (x + abs - t / p) * 0.5
}

fn gelu_coefficients() -> [f32; 6] {
    std::array::from_fn(|i| {
        (ERF_7_1_28[i] * std::f64::consts::FRAC_1_SQRT_2.powi(i as i32 + 1)) as f32
    })
}

kernel! {
    /// Adds the column sums and sums of squares of `x` (`[rows, c]`) into `s` and `q`.
    fn column_sums(x: &[f32], s: &mut [f32], q: &mut [f32]) {
        let c = s.len();
        for row in x.chunks_exact(c) {
            for ((s, q), v) in s.iter_mut().zip(q.iter_mut()).zip(row) {
                *s += v;
                *q += v * v;
            }
        }
    }
}

kernel! {
    /// `row = a + b`, adding the row into the column sums `s` and sums of squares `q`.
    fn gather_add_row(row: &mut [f32], a: &[f32], b: &[f32], s: &mut [f32], q: &mut [f32]) {
        for ((((r, a), b), s), q) in row.iter_mut().zip(a).zip(b).zip(s.iter_mut()).zip(q.iter_mut()) {
            let v = a + b;
            *r = v;
            *s += v;
            *q += v * v;
        }
    }
}

kernel! {
    /// `y = leaky(scale · y + shift)` per channel, in place. # Shapes: `[rows, C]`.
    fn leaky_affine(y: &mut [f32], scale: &[f32], shift: &[f32]) {
        let slope = SLOPE as f32;
        for row in y.chunks_exact_mut(scale.len()) {
            for ((v, a), b) in row.iter_mut().zip(scale).zip(shift) {
                let t = a * *v + b;
                *v = if t >= 0.0 { t } else { slope * t };
            }
        }
    }
}

kernel! {
    /// `max over slabs of leaky(scale · y + shift)`. # Shapes: `[slabs · N, C]` → into
    /// `out` `[N, C]`.
    fn leaky_affine_max_into(y: &[f32], scale: &[f32], shift: &[f32], out: &mut [f32]) {
        let slope = SLOPE as f32;
        let c = scale.len();
        out.fill(f32::NEG_INFINITY);
        for slab in y.chunks_exact(out.len()) {
            for (row, o) in slab.chunks_exact(c).zip(out.chunks_exact_mut(c)) {
                for (((v, a), b), o) in row.iter().zip(scale).zip(shift).zip(o.iter_mut()) {
                    let t = a * v + b;
                    let t = if t >= 0.0 { t } else { slope * t };
                    *o = o.max(t);
                }
            }
        }
    }
}

kernel! {
    /// [`leaky_affine_max_into`], also writing which slab each maximum came from (the first
    /// of equal maxima) into `arg` `[N, C]`: where the backward pass sends the gradient.
    fn leaky_affine_argmax_into(y: &[f32], scale: &[f32], shift: &[f32], out: &mut [f32], arg: &mut [u32]) {
        let slope = SLOPE as f32;
        let c = scale.len();
        out.fill(f32::NEG_INFINITY);
        arg.fill(0);
        for (s, slab) in y.chunks_exact(out.len()).enumerate() {
            let s = s as u32;
            for ((row, o), a) in slab.chunks_exact(c).zip(out.chunks_exact_mut(c)).zip(arg.chunks_exact_mut(c)) {
                for ((((v, sc), sh), o), a) in row.iter().zip(scale).zip(shift).zip(o.iter_mut()).zip(a.iter_mut()) {
                    let t = sc * v + sh;
                    let t = if t >= 0.0 { t } else { slope * t };
                    if t > *o {
                        *o = t;
                        *a = s;
                    }
                }
            }
        }
    }
}

/// [`leaky_affine_max_into`] into a new `[rows / slabs, C]`.
fn leaky_affine_max(y: &[f32], scale: &[f32], shift: &[f32], slabs: usize) -> Vec<f32> {
    let mut out = vec![0.0; y.len() / slabs];
    leaky_affine_max_into(y, scale, shift, &mut out);
    out
}

kernel! {
    /// GELU in place.
    fn gelu_in_place(y: &mut [f32]) {
        let coef = gelu_coefficients();
        for v in y.iter_mut() {
            *v = gelu1(*v, &coef);
        }
    }
}

kernel! {
    /// `h = GELU(h + bias + hf[neighbour])` per row. # Shapes: h `[C·K, kw]`, hf `[N, kw]`.
    fn add_gathered_gelu(h: &mut [f32], hf: &[f32], neighbours: &[u32], bias: Option<&[f32]>, kw: usize) {
        let coef = gelu_coefficients();
        let zeros = vec![0.0; kw];
        let bias = bias.unwrap_or(&zeros);
        for (row, &j) in h.chunks_exact_mut(kw).zip(neighbours) {
            let f = &hf[j as usize * kw..][..kw];
            for ((v, f), b) in row.iter_mut().zip(f).zip(bias) {
                *v = gelu1(*v + b + f, &coef);
            }
        }
    }
}

kernel! {
    /// `h = GELU(h + bias)` per row.
    fn add_bias_gelu(h: &mut [f32], bias: Option<&[f32]>, kw: usize) {
        let coef = gelu_coefficients();
        let zeros = vec![0.0; kw];
        let bias = bias.unwrap_or(&zeros);
        for row in h.chunks_exact_mut(kw) {
            for (v, b) in row.iter_mut().zip(bias) {
                *v = gelu1(*v + b, &coef);
            }
        }
    }
}
