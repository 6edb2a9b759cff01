//! Sensor noise on depth images, after the paper's ArrowPose-style augmentation. Each effect has
//! a probability and a size; sizes in pixels scale with the image (given for a 1944 × 1200 image).
//! The same functions serve the generator (test splits) and the trainer (noise on the fly).

use opde_data::depth::DepthImage;
use rand::Rng;
use serde::{Deserialize, Serialize};

use opde_geom::gaussian;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NoiseConfig {
    /// Gaussian depth noise: probability and σ (mm).
    pub gaussian_p: f32,
    pub gaussian_sigma_mm: f32,
    /// Drop-out along depth discontinuities (a Canny-like edge test on the depth): probability,
    /// the depth step (mm) that makes an edge, and the share of edge pixels dropped.
    pub edge_p: f32,
    pub edge_step_mm: f32,
    pub edge_drop: f32,
    /// Small holes (radius 1–4 px at full size): probability and how many per megapixel.
    pub small_holes_p: f32,
    pub small_holes_per_mpx: f32,
    /// Large holes (radius 2–8 % of the image height): probability and up to how many.
    pub large_holes_p: f32,
    pub large_holes_max: u32,
    /// 3 × 3 median blur of the valid depths: probability.
    pub median_p: f32,
    /// Missing data beyond a random line, up to this share of the image: probability and share.
    pub half_plane_p: f32,
    pub half_plane_max_share: f32,
    /// Depth-scale jitter: probability and σ of the relative scale.
    pub scale_p: f32,
    pub scale_sigma: f32,
    /// A miscalibrated sensor: the relative scale's offset from 1 whenever it is applied
    /// (0: none; 0.005 reads every depth 0.5 % too far). Not written when 0, so a dataset's
    /// `opde_synth.json` is byte for byte what it was before the setting existed.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub scale_bias: f32,
}

fn is_zero(v: &f32) -> bool {
    *v == 0.0
}

impl NoiseConfig {
    /// No noise at all.
    pub fn none() -> Self {
        Self {
            gaussian_p: 0.0,
            gaussian_sigma_mm: 0.0,
            edge_p: 0.0,
            edge_step_mm: 3.0,
            edge_drop: 0.0,
            small_holes_p: 0.0,
            small_holes_per_mpx: 0.0,
            large_holes_p: 0.0,
            large_holes_max: 0,
            median_p: 0.0,
            half_plane_p: 0.0,
            half_plane_max_share: 0.0,
            scale_p: 0.0,
            scale_sigma: 0.0,
            scale_bias: 0.0,
        }
    }

    pub fn is_none(&self) -> bool {
        [
            self.gaussian_p,
            self.edge_p,
            self.small_holes_p,
            self.large_holes_p,
            self.median_p,
            self.half_plane_p,
            self.scale_p,
        ]
        .iter()
        .all(|&p| p <= 0.0)
    }
}

impl NoiseConfig {
    /// A sensor by name: `default` (Zivid-like), `none`, `xK` (the default sensor K times as
    /// bad, 0 < K ≤ 10: [`Self::scaled`]) or `scale+P` / `scale-P` (the default sensor with
    /// every depth read P % too far or too near, 0 < P ≤ 5: [`Self::scale_off`]).
    pub fn from_name(name: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "{name:?}: expected default, none, xK (the default sensor K times as bad, 0 < K ≤ 10) or scale+P / scale-P (every depth P % off, 0 < P ≤ 5)"
            )
        };
        match name {
            "default" => Ok(Self::default()),
            "none" => Ok(Self::none()),
            _ => {
                if let Some(k) = name.strip_prefix('x') {
                    let k: f32 = k.parse().map_err(|_| bad())?;
                    return (k > 0.0 && k <= 10.0)
                        .then(|| Self::default().scaled(k))
                        .ok_or_else(bad);
                }
                let (sign, p) = match (name.strip_prefix("scale+"), name.strip_prefix("scale-")) {
                    (Some(p), _) => (1.0, p),
                    (_, Some(p)) => (-1.0, p),
                    _ => return Err(bad()),
                };
                let p: f32 = p.trim_end_matches('%').parse().map_err(|_| bad())?;
                (p > 0.0 && p <= 5.0)
                    .then(|| Self::scale_off(sign * p / 100.0))
                    .ok_or_else(bad)
            }
        }
    }

    /// The default sensor miscalibrated: every image's depth scale `1 + bias` (the jitter
    /// replaced), so that every point lies `bias` of its depth off along its ray while the
    /// annotated poses stay where the parts are (the shift suite's "depth scale off").
    pub fn scale_off(bias: f32) -> Self {
        Self {
            scale_p: 1.0,
            scale_sigma: 0.0,
            scale_bias: bias,
            ..Self::default()
        }
    }

    /// The sensor `k` times as bad (the shift suite's "sensor noise ×k"): the Gaussian σ, the
    /// share of edge pixels dropped (at most all) and the small-hole rate times `k`, large holes
    /// up to `k` times as many.
    pub fn scaled(&self, k: f32) -> Self {
        Self {
            gaussian_sigma_mm: self.gaussian_sigma_mm * k,
            edge_drop: (self.edge_drop * k).min(1.0),
            small_holes_per_mpx: self.small_holes_per_mpx * k,
            large_holes_max: (self.large_holes_max as f32 * k).round() as u32,
            ..*self
        }
    }
}

impl Default for NoiseConfig {
    /// A structured-light sensor like the Zivid: sub-mm noise, edge drop-out, some holes.
    fn default() -> Self {
        Self {
            gaussian_p: 1.0,
            gaussian_sigma_mm: 0.15,
            edge_p: 0.8,
            edge_step_mm: 3.0,
            edge_drop: 0.5,
            small_holes_p: 0.7,
            small_holes_per_mpx: 40.0,
            large_holes_p: 0.3,
            large_holes_max: 3,
            median_p: 0.3,
            half_plane_p: 0.2,
            half_plane_max_share: 0.3,
            scale_p: 0.5,
            scale_sigma: 0.002,
            scale_bias: 0.0,
        }
    }
}

/// Applies noise in place to a depth image in mm (0 = no data), `width × height`, row-major.
/// Returns the depth-scale factor applied (1 when the scale jitter did not fire): it moves every
/// point along its ray, which no fit to the image can see, so evaluations of pose refinement
/// measure against the truth moved the same way.
pub fn apply_noise(
    depth: &mut [f32],
    width: u32,
    height: u32,
    cfg: &NoiseConfig,
    rng: &mut impl Rng,
) -> f32 {
    let (w, h) = (width as i32, height as i32);
    let size = height as f32 / 1200.0;
    let mut factor = 1.0;
    if rng.random::<f32>() < cfg.scale_p {
        let s = 1.0 + cfg.scale_bias + gaussian(rng, cfg.scale_sigma);
        depth.iter_mut().filter(|z| **z > 0.0).for_each(|z| *z *= s);
        factor = s;
    }
    if rng.random::<f32>() < cfg.edge_p {
        let edges: Vec<usize> = (0..depth.len())
            .filter(|&i| {
                let (x, y) = ((i as i32) % w, (i as i32) / w);
                let z = depth[i];
                z > 0.0
                    && [(1, 0), (-1, 0), (0, 1), (0, -1)].iter().any(|&(dx, dy)| {
                        let (nx, ny) = (x + dx, y + dy);
                        nx >= 0 && ny >= 0 && nx < w && ny < h && {
                            let n = depth[(ny * w + nx) as usize];
                            n == 0.0 || (n - z).abs() > cfg.edge_step_mm
                        }
                    })
            })
            .collect();
        for i in edges {
            if rng.random::<f32>() < cfg.edge_drop {
                depth[i] = 0.0;
            }
        }
    }
    if rng.random::<f32>() < cfg.small_holes_p {
        let n = (cfg.small_holes_per_mpx * (width * height) as f32 / 1e6).round() as u32;
        for _ in 0..n {
            let r = rng.random_range(1.0..4.0) * size;
            disc(
                depth,
                w,
                h,
                rng.random_range(0..w),
                rng.random_range(0..h),
                r.max(0.7),
            );
        }
    }
    if rng.random::<f32>() < cfg.large_holes_p && cfg.large_holes_max > 0 {
        for _ in 0..rng.random_range(1..=cfg.large_holes_max) {
            let r = rng.random_range(0.02..0.08) * height as f32;
            disc(
                depth,
                w,
                h,
                rng.random_range(0..w),
                rng.random_range(0..h),
                r,
            );
        }
    }
    if rng.random::<f32>() < cfg.median_p {
        median3(depth, w, h);
    }
    if rng.random::<f32>() < cfg.half_plane_p && cfg.half_plane_max_share > 0.0 {
        // A line at a random angle, placed so that at most the given share lies beyond it.
        let th = rng.random_range(0.0..std::f32::consts::TAU);
        let (nx, ny) = (th.cos(), th.sin());
        let proj = |x: f32, y: f32| nx * x + ny * y;
        let corners = [
            (0.0, 0.0),
            (w as f32, 0.0),
            (0.0, h as f32),
            (w as f32, h as f32),
        ];
        let max = corners
            .iter()
            .map(|&(x, y)| proj(x, y))
            .fold(f32::NEG_INFINITY, f32::max);
        let min = corners
            .iter()
            .map(|&(x, y)| proj(x, y))
            .fold(f32::INFINITY, f32::min);
        let cut = max - (max - min) * rng.random_range(0.0..cfg.half_plane_max_share);
        for y in 0..h {
            for x in 0..w {
                if proj(x as f32, y as f32) > cut {
                    depth[(y * w + x) as usize] = 0.0;
                }
            }
        }
    }
    if rng.random::<f32>() < cfg.gaussian_p && cfg.gaussian_sigma_mm > 0.0 {
        depth
            .iter_mut()
            .filter(|z| **z > 0.0)
            .for_each(|z| *z = (*z + gaussian(rng, cfg.gaussian_sigma_mm)).max(f32::MIN_POSITIVE));
    }
    factor
}

/// Noise on a 16-bit depth image (`value × depth_scale` = mm), for the trainer; returns the
/// depth-scale factor applied, as [`apply_noise`].
pub fn apply_noise_u16(
    image: &mut DepthImage,
    depth_scale: f32,
    cfg: &NoiseConfig,
    rng: &mut impl Rng,
) -> f32 {
    let mut mm: Vec<f32> = image.data.iter().map(|&d| d as f32 * depth_scale).collect();
    let factor = apply_noise(&mut mm, image.width, image.height, cfg, rng);
    image.data = quantise(&mm, depth_scale);
    factor
}

/// Depths in mm to 16-bit values (`round(z / depth_scale)`, saturating; 0 stays 0).
pub fn quantise(depth_mm: &[f32], depth_scale: f32) -> Vec<u16> {
    depth_mm
        .iter()
        .map(|&z| {
            if z > 0.0 {
                (z / depth_scale).round().clamp(1.0, u16::MAX as f32) as u16
            } else {
                0
            }
        })
        .collect()
}

fn disc(depth: &mut [f32], w: i32, h: i32, cx: i32, cy: i32, r: f32) {
    let ri = r.ceil() as i32;
    for y in (cy - ri).max(0)..=(cy + ri).min(h - 1) {
        for x in (cx - ri).max(0)..=(cx + ri).min(w - 1) {
            let (dx, dy) = ((x - cx) as f32, (y - cy) as f32);
            if dx * dx + dy * dy <= r * r {
                depth[(y * w + x) as usize] = 0.0;
            }
        }
    }
}

/// 3 × 3 median over the valid neighbours of each valid pixel.
fn median3(depth: &mut [f32], w: i32, h: i32) {
    let src = depth.to_vec();
    let mut buf = [0.0f32; 9];
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            if src[i] == 0.0 {
                continue;
            }
            let mut n = 0;
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx >= 0 && ny >= 0 && nx < w && ny < h {
                        let v = src[(ny * w + nx) as usize];
                        if v > 0.0 {
                            buf[n] = v;
                            n += 1;
                        }
                    }
                }
            }
            let s = &mut buf[..n];
            s.sort_by(f32::total_cmp);
            depth[i] = s[n / 2];
        }
    }
}
