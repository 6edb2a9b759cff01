//! Whether the crop's depth agrees with the part's body at a pose: each crop point's view ray is
//! met with the body's outer surface of revolution (the largest radius at each height), and
//! the observed depth compared with the body's there. The paper's previous system dropped a
//! pose whose median |observed − rendered| depth exceeded 2.5 mm ([`PAPER_DEPTH_CHECK_MM`]);
//! the share of rays that see *behind* the body (free space where the part should be) says
//! whether the part is there at all, and the share of each end's rays that meet the body's depth
//! ([`DepthAgreement::end_support`]) whether the whole part is there, not a body slid past one of
//! its ends.

use nalgebra::{Point3, Vector3};

use super::body::RevolutionBody;
use crate::Pose;

/// The paper's depth check: a pose is dropped beyond this median |observed − rendered| (mm).
pub const PAPER_DEPTH_CHECK_MM: f32 = 2.5;
/// A ray sees behind the body when its observed depth is this much beyond the body's (mm).
pub const BEHIND_MM: f32 = 2.5;
/// A ray supports the body when its observed depth lies within this of the body's (mm).
pub const SUPPORT_MM: f32 = 1.0;
/// Height bins of the radius table and the ray-march step (mm).
const BIN_MM: f32 = 0.25;
const STEP_MM: f32 = 0.1;

/// How the crop's depth agrees with the body's at a pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthAgreement {
    /// Crop points whose ray meets the body.
    pub rays: usize,
    /// Median |observed − body| depth over them (mm); infinite without rays.
    pub median_abs_mm: f32,
    /// Share of them whose observed depth lies [`BEHIND_MM`] or more beyond the body's.
    pub behind_share: f32,
    /// The worse-supported end's share of rays within [`SUPPORT_MM`] of the body's depth: the
    /// rays are split by the axial half of the body they meet (below or above the middle of
    /// its height), and the smaller half's share taken; an end no ray meets has 0.
    pub end_support: f32,
}

/// The body's largest radius per height bin (a bin and its neighbours).
fn radius_table(body: &RevolutionBody) -> Vec<f32> {
    let (z0, z1) = body.z_range;
    let n = (((z1 - z0) / BIN_MM).ceil() as usize).max(1);
    let mut r = vec![0.0f32; n];
    for p in body.points() {
        let i = (((p.z - z0) / BIN_MM) as usize).min(n - 1);
        r[i] = r[i].max(p.rho);
    }
    (0..n)
        .map(|i| {
            r[i.saturating_sub(1)..(i + 2).min(n)]
                .iter()
                .copied()
                .fold(0.0, f32::max)
        })
        .collect()
}

/// A body's radius table, built once, for many depth agreements.
#[derive(Debug, Clone)]
pub struct DepthProbe {
    table: Vec<f32>,
    z_range: (f32, f32),
    rho_max: f32,
}

/// The depth agreement of `points` (camera frame, mm) with `body` posed as `cam_from_sym`.
pub fn depth_agreement(
    body: &RevolutionBody,
    cam_from_sym: &Pose,
    points: &[Point3<f32>],
) -> DepthAgreement {
    DepthProbe::new(body).agreement(cam_from_sym, points)
}

impl DepthProbe {
    pub fn new(body: &RevolutionBody) -> Self {
        Self {
            table: radius_table(body),
            z_range: body.z_range,
            rho_max: body.rho_max,
        }
    }

    /// [`depth_agreement`] with this probe's body.
    pub fn agreement(&self, cam_from_sym: &Pose, points: &[Point3<f32>]) -> DepthAgreement {
        let table = &self.table;
        let (z0, z1) = self.z_range;
        let rho_max = self.rho_max;
        let sym_from_cam = cam_from_sym.inverse();
        let o = sym_from_cam * Point3::origin();
        let mut diffs = Vec::new();
        let mut behind = 0usize;
        // (rays, supporting rays) per end: below and above the body's middle height.
        let mut ends = [(0usize, 0usize); 2];
        let middle = 0.5 * (z0 + z1);
        for p in points {
            let Some(dir_cam) = p.coords.try_normalize(1e-9) else {
                continue;
            };
            let d: Vector3<f32> = sym_from_cam.rotation * dir_cam;
            // The ray's span inside the bounding cylinder ρ ≤ ρ_max, z ∈ [z0, z1].
            let (a, b, c) = (
                d.x * d.x + d.y * d.y,
                2.0 * (o.x * d.x + o.y * d.y),
                o.x * o.x + o.y * o.y - rho_max * rho_max,
            );
            let (mut t0, mut t1) = if a < 1e-12 {
                if c > 0.0 {
                    continue;
                }
                (0.0, f32::INFINITY)
            } else {
                let disc = b * b - 4.0 * a * c;
                if disc < 0.0 {
                    continue;
                }
                let s = disc.sqrt();
                ((-b - s) / (2.0 * a), (-b + s) / (2.0 * a))
            };
            if d.z.abs() > 1e-9 {
                let (za, zb) = ((z0 - o.z) / d.z, (z1 - o.z) / d.z);
                t0 = t0.max(za.min(zb));
                t1 = t1.min(za.max(zb));
            } else if o.z < z0 || o.z > z1 {
                continue;
            }
            t0 = t0.max(0.0);
            if t1 <= t0 {
                continue;
            }
            let mut t = t0;
            while t <= t1 {
                let q = o + d * t;
                let i = (((q.z - z0) / BIN_MM) as usize).min(table.len() - 1);
                if q.x * q.x + q.y * q.y <= table[i] * table[i] {
                    let body_depth = (dir_cam * t).z;
                    let diff = p.z - body_depth;
                    behind += usize::from(diff >= BEHIND_MM);
                    let end = &mut ends[usize::from(q.z > middle)];
                    end.0 += 1;
                    end.1 += usize::from(diff.abs() <= SUPPORT_MM);
                    diffs.push(diff.abs());
                    break;
                }
                t += STEP_MM;
            }
        }
        let rays = diffs.len();
        if rays == 0 {
            return DepthAgreement {
                rays,
                median_abs_mm: f32::INFINITY,
                behind_share: 0.0,
                end_support: 0.0,
            };
        }
        let mid = rays / 2;
        let (_, median, _) = diffs.select_nth_unstable_by(mid, f32::total_cmp);
        DepthAgreement {
            rays,
            median_abs_mm: *median,
            behind_share: behind as f32 / rays as f32,
            end_support: ends
                .iter()
                .map(|&(n, k)| if n == 0 { 0.0 } else { k as f32 / n as f32 })
                .fold(f32::INFINITY, f32::min),
        }
    }
}
