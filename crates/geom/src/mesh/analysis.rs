//! Object onboarding: the symmetry frame of a mesh (principal axis of the surface inertia,
//! origin at the middle of the extent along it), the object radius, FPS keypoints, and residuals
//! that say how revolution- and reflection-symmetric the surface is.

use nalgebra::{Matrix3, Point3, SymmetricEigen, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::{MeshDistance, TriMesh, sample_surface};
use crate::{GeomError, SymmetryFrame, farthest_point_sampling};

/// Revolution angles (degrees) tried for the revolution residual: spread over the circle and
/// chosen off the common n-fold angles so that a part with a single cue cannot hide it.
const RESIDUAL_ANGLES_DEG: [f32; 6] = [29.0, 73.0, 131.0, 180.0, 227.0, 307.0];
/// Surface samples used for the residuals.
const RESIDUAL_SAMPLES: usize = 3000;
/// Surface samples from which keypoints are drawn.
const KEYPOINT_POOL: usize = 5000;

/// How the symmetry axis is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AxisChoice {
    /// The principal axis of the surface inertia that makes the surface most revolution-symmetric,
    /// then refined (tilt and offset) to minimise the surface's motion under revolution, so that
    /// a cue does not pull it off the true axis.
    Auto,
    /// This direction (object frame), through the surface centroid.
    Direction(Vector3<f32>),
    /// This exact line (object frame): a part whose axis is known by construction (the
    /// built-in parts, revolved about z) keeps it, whatever a cue does to the centroid.
    Line {
        point: Point3<f32>,
        direction: Vector3<f32>,
    },
}

/// How much the surface changes (mm, root mean square and maximum of the distance of moved
/// surface samples back to the surface) under a rotation about the axis and under the flip.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SymmetryResiduals {
    pub revolution_rms_mm: f32,
    pub revolution_max_mm: f32,
    /// Under the flip at the same revolution.
    pub reflection_rms_mm: f32,
    pub reflection_max_mm: f32,
    /// Under the flip at its best revolution; `None` in a spec made before it was measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twin: Option<FlipTwin>,
    /// The part's n-fold symmetry about its axis when it is not a surface of revolution;
    /// `None` for none (or a spec made before it was measured).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fold: Option<Fold>,
}

/// An n-fold symmetry about the axis: turned by `360°/n` the surface moves by at most `max_mm`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Fold {
    pub n: u32,
    pub max_mm: f32,
}

/// The most folds [`fold`] looks for: a 12-fold part's turns are 30° apart, two pose windows.
pub const MAX_FOLD: u32 = 12;

/// The flip at its best revolution: `S(1, φ) = Ry(180°)·Rz(φ)` of the symmetry frame (the
/// candidate grid's flipped candidate at revolution φ) moves the surface least at
/// `revolution_deg`, by `rms_mm` / `max_mm`. When that is near zero the ends look alike: the
/// flipped candidate at revolution `a` shows the same surface as the unflipped one at
/// `revolution_deg − a` (its twin), and only the revolution up to that twin can be known.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FlipTwin {
    pub revolution_deg: f32,
    pub rms_mm: f32,
    pub max_mm: f32,
}

/// The largest flip-twin residual (mm) of a part whose ends count as alike: the mesh's own
/// facetting and the sampling move a surface by about this much (a faceted Ø9 shaft's
/// revolution residual is 0.22 mm, `../shared/data/wrs2018/`).
pub const ENDS_ALIKE_MAX_MM: f32 = 0.3;

impl FlipTwin {
    /// Whether the flipped part at its twin revolution is the same surface.
    pub fn ends_alike(&self) -> bool {
        self.max_mm <= ENDS_ALIKE_MAX_MM
    }
}

/// Everything `opde object` learns from a mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshAnalysis {
    pub frame: SymmetryFrame,
    /// Largest distance of the mesh from the symmetry-frame origin (mm).
    pub radius_mm: f32,
    /// Extent along the axis, symmetry frame: (min z, max z), mm; symmetric about 0.
    pub axis_extent_mm: (f32, f32),
    /// Largest distance of the mesh from the axis (mm).
    pub axis_radius_mm: f32,
    pub residuals: SymmetryResiduals,
    /// Farthest-point-sampled surface keypoints, object frame (mm).
    pub keypoints_obj: Vec<Point3<f32>>,
}

/// Analyses a validated mesh. `seed` fixes the surface samples, so results are reproducible.
pub fn analyse_mesh(
    mesh: &TriMesh,
    axis: AxisChoice,
    keypoints: usize,
    seed: u64,
) -> Result<MeshAnalysis, GeomError> {
    mesh.validate()?;
    let distance = MeshDistance::new(mesh);
    let samples = sample_surface(mesh, RESIDUAL_SAMPLES, seed)?.points;
    let (centroid, covariance) = surface_moments(mesh);

    let checked = |d: Vector3<f32>| {
        if d.iter().all(|c| c.is_finite()) && d.norm() > 1e-9 {
            Ok(d.normalize())
        } else {
            Err(GeomError::BadAxis {
                axis: [d.x, d.y, d.z],
            })
        }
    };
    let (through, candidates): (Point3<f32>, Vec<Vector3<f32>>) = match axis {
        AxisChoice::Direction(d) => (centroid, vec![checked(d)?]),
        AxisChoice::Line { point, direction } => {
            if !point.coords.iter().all(|c| c.is_finite()) {
                return Err(GeomError::BadAxis {
                    axis: [point.x, point.y, point.z],
                });
            }
            (point, vec![checked(direction)?])
        }
        AxisChoice::Auto => (centroid, principal_axes_by_isolation(&covariance)),
    };
    let mut best: Option<(SymmetryFrame, SymmetryResiduals)> = None;
    for dir in candidates {
        let frame = frame_on_axis(mesh, &samples, through, dir)?;
        let residuals = symmetry_residuals(&samples, &distance, &frame);
        // Prefer the earlier (more isolated) axis unless another is clearly more symmetric.
        let better = best
            .as_ref()
            .is_none_or(|(_, b)| residuals.revolution_rms_mm < 0.8 * b.revolution_rms_mm);
        if better {
            best = Some((frame, residuals));
        }
    }
    let (mut frame, mut residuals) = best.expect("at least one axis candidate");
    if axis == AxisChoice::Auto {
        // A cue (recess, tack, flat) pulls the inertia axis off the true one; the true axis is
        // where rotating the surface moves it least.
        let dir = refine_axis(&samples, &distance, &frame);
        frame = frame_on_axis(mesh, &samples, dir.0, dir.1)?;
        residuals = symmetry_residuals(&samples, &distance, &frame);
    }
    residuals.twin = Some(flip_twin(&samples, &distance, &frame));
    residuals.fold = fold(&samples, &distance, &frame, &residuals);

    let sym_from_obj = frame.sym_from_obj();
    let in_sym: Vec<Point3<f32>> = mesh.vertices.iter().map(|v| sym_from_obj * v).collect();
    let radius_mm = in_sym.iter().map(|p| p.coords.norm()).fold(0.0, f32::max);
    let axis_radius_mm = in_sym
        .iter()
        .map(|p| p.xy().coords.norm())
        .fold(0.0, f32::max);
    let (lo, hi) = in_sym
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.z), hi.max(p.z))
        });

    let keypoints_obj = fps_points(&keypoint_pool(mesh, keypoints, seed)?, keypoints)?;

    Ok(MeshAnalysis {
        frame,
        radius_mm,
        axis_extent_mm: (lo, hi),
        axis_radius_mm,
        residuals,
        keypoints_obj,
    })
}

/// A surface sample is on a revolution cue when revolving it by one of the residual angles
/// takes it at least this far from the surface.
pub const CUE_MIN_MM: f32 = 0.3;

/// Keypoints for a part with a revolution cue: `total − on_cue` farthest-point-sampled over the
/// whole surface, then `on_cue` farthest-point-sampled among the surface samples that lie on the
/// cue (those that revolving about the axis moves off the surface by ≥ [`CUE_MIN_MM`]: the
/// recess and the face around it, a tack). With 32 keypoints spread evenly only 1–2 land near
/// a small cue, and only keypoints there tell revolutions apart. Returns the keypoints (object
/// frame) and how many lie on the cue: 0 when the part has no cue, and then all are spread.
pub fn cue_keypoints(
    mesh: &TriMesh,
    frame: &SymmetryFrame,
    total: usize,
    on_cue: usize,
    seed: u64,
) -> Result<(Vec<Point3<f32>>, usize), GeomError> {
    mesh.validate()?;
    let distance = MeshDistance::new(mesh);
    let pool = keypoint_pool(mesh, total, seed)?;
    let revolutions = residual_revolutions(frame);
    let cue: Vec<Point3<f32>> = pool
        .iter()
        .filter(|p| {
            revolutions
                .iter()
                .any(|t| distance.distance(&(t * *p)) >= CUE_MIN_MM)
        })
        .copied()
        .collect();
    let on_cue = on_cue.min(total).min(cue.len());
    let mut keypoints = fps_points(&pool, total - on_cue)?;
    keypoints.extend(fps_points(&cue, on_cue)?);
    Ok((keypoints, on_cue))
}

/// The seeded surface samples keypoints are drawn from.
fn keypoint_pool(
    mesh: &TriMesh,
    keypoints: usize,
    seed: u64,
) -> Result<Vec<Point3<f32>>, GeomError> {
    Ok(sample_surface(mesh, KEYPOINT_POOL.max(keypoints), seed ^ 0x6b65_7970)?.points)
}

/// `n` of `from` by farthest point sampling.
fn fps_points(from: &[Point3<f32>], n: usize) -> Result<Vec<Point3<f32>>, GeomError> {
    Ok(farthest_point_sampling(from, n)?
        .into_iter()
        .map(|i| from[i])
        .collect())
}

/// The revolutions the residual (and the cue test) move the surface by.
fn residual_revolutions(frame: &SymmetryFrame) -> Vec<crate::Pose> {
    RESIDUAL_ANGLES_DEG
        .iter()
        .map(|&a| frame.revolve_obj(a))
        .collect()
}

/// Angles (degrees) of the cheaper objective the axis refinement minimises.
const REFINE_ANGLES_DEG: [f32; 3] = [73.0, 180.0, 307.0];
/// Samples used by the refinement's objective.
const REFINE_SAMPLES: usize = 800;

/// Mean distance of the samples, rotated about the axis `(point, dir)`, back to the surface.
fn revolution_cost(
    samples: &[Point3<f32>],
    distance: &MeshDistance,
    point: Point3<f32>,
    dir: Vector3<f32>,
) -> f64 {
    let Ok(frame) = SymmetryFrame::from_axis(point, dir) else {
        return f64::INFINITY;
    };
    let mut sum = 0.0f64;
    for a in REFINE_ANGLES_DEG {
        let t = frame.revolve_obj(a);
        sum += samples
            .iter()
            .map(|p| distance.distance(&(t * p)) as f64)
            .sum::<f64>();
    }
    sum / (samples.len() * REFINE_ANGLES_DEG.len()) as f64
}

/// Pattern search over the axis' tilt (two angles) and offset (two lengths, perpendicular to
/// it) from `start`, minimising [`revolution_cost`]. Steps start at 2° and 0.5 mm and halve down
/// to 0.005° and 0.001 mm. Returns a point on the refined axis and its direction.
fn refine_axis(
    samples: &[Point3<f32>],
    distance: &MeshDistance,
    start: &SymmetryFrame,
) -> (Point3<f32>, Vector3<f32>) {
    let sub: Vec<Point3<f32>> = samples
        .iter()
        .step_by((samples.len() / REFINE_SAMPLES).max(1))
        .copied()
        .collect();
    let obj_from_sym = start.obj_from_sym();
    // Parameters in the start frame: tilt about x, tilt about y (radians), offset x, y (mm).
    let axis_of = |p: &[f32; 4]| {
        let dir_sym = Vector3::new(
            p[1].sin(),
            -p[0].sin() * p[1].cos(),
            p[0].cos() * p[1].cos(),
        );
        let point_sym = Point3::new(p[2], p[3], 0.0);
        (obj_from_sym * point_sym, obj_from_sym.rotation * dir_sym)
    };
    let cost = |p: &[f32; 4]| {
        let (pt, d) = axis_of(p);
        revolution_cost(&sub, distance, pt, d)
    };
    let mut p = [0.0f32; 4];
    let mut best = cost(&p);
    let mut step = [2.0f32.to_radians(), 2.0f32.to_radians(), 0.5, 0.5];
    while step[0] > 0.005f32.to_radians() || step[2] > 0.001 {
        let mut improved = false;
        for i in 0..4 {
            for sign in [1.0, -1.0] {
                let mut q = p;
                q[i] += sign * step[i];
                let c = cost(&q);
                if c < best {
                    (best, p, improved) = (c, q, true);
                }
            }
        }
        if !improved {
            step.iter_mut().for_each(|s| *s *= 0.5);
        }
    }
    axis_of(&p)
}

/// Residuals of `samples` (object frame, on the surface) under revolution and flip of `frame`.
pub fn symmetry_residuals(
    samples: &[Point3<f32>],
    distance: &MeshDistance,
    frame: &SymmetryFrame,
) -> SymmetryResiduals {
    let stats = |moved: &mut dyn Iterator<Item = Point3<f32>>| {
        let (mut sum2, mut max, mut n) = (0.0f64, 0.0f32, 0usize);
        for p in moved {
            let d = distance.distance(&p);
            sum2 += (d as f64) * (d as f64);
            max = max.max(d);
            n += 1;
        }
        (((sum2 / n.max(1) as f64).sqrt()) as f32, max)
    };
    let revolutions = residual_revolutions(frame);
    let (revolution_rms_mm, revolution_max_mm) = stats(
        &mut revolutions
            .iter()
            .flat_map(|t| samples.iter().map(move |p| t * p)),
    );
    let flip = frame.flip_obj();
    let (reflection_rms_mm, reflection_max_mm) = stats(&mut samples.iter().map(|p| flip * p));
    SymmetryResiduals {
        revolution_rms_mm,
        revolution_max_mm,
        reflection_rms_mm,
        reflection_max_mm,
        twin: None,
        fold: None,
    }
}

/// The part's n-fold symmetry ([`Fold`]): the largest `n` ≤ [`MAX_FOLD`] whose turn by `360°/n`
/// moves every sample back onto the surface within [`ENDS_ALIKE_MAX_MM`] (the facetting's own
/// residual). `None` for a surface of revolution (every `n` would do; no rule needs a fold) or
/// a part without one.
pub fn fold(
    samples: &[Point3<f32>],
    distance: &MeshDistance,
    frame: &SymmetryFrame,
    residuals: &SymmetryResiduals,
) -> Option<Fold> {
    if residuals.revolution_max_mm <= ENDS_ALIKE_MAX_MM {
        return None;
    }
    (2..=MAX_FOLD).rev().find_map(|n| {
        let turn = frame.revolve_obj(360.0 / n as f32);
        let mut max_mm = 0.0f32;
        for p in samples {
            max_mm = max_mm.max(distance.distance(&(turn * p)));
            if max_mm > ENDS_ALIKE_MAX_MM {
                return None;
            }
        }
        Some(Fold { n, max_mm })
    })
}

/// The flip's best revolution ([`FlipTwin`]): the mean distance back to the surface over
/// 2° steps on a subset of the samples, refined to 0.1° on all of them.
pub fn flip_twin(
    samples: &[Point3<f32>],
    distance: &MeshDistance,
    frame: &SymmetryFrame,
) -> FlipTwin {
    let flip = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f32::consts::PI);
    let moved = |deg: f32| {
        let s = crate::Pose::from_parts(
            Default::default(),
            flip * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians()),
        );
        frame.obj_from_sym() * s * frame.sym_from_obj()
    };
    let mean = |deg: f32, n: usize| {
        let t = moved(deg);
        let n = n.min(samples.len()).max(1);
        samples[..n]
            .iter()
            .map(|p| distance.distance(&(t * p)) as f64)
            .sum::<f64>()
            / n as f64
    };
    let argmin = |angles: &mut dyn Iterator<Item = f32>, n: usize| {
        angles
            .map(|a| (a, mean(a, n)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(0.0, |(a, _)| a)
    };
    let coarse = argmin(&mut (0..180).map(|k| 2.0 * k as f32), 600);
    let fine = argmin(
        &mut (-20..=20).map(|k| coarse + 0.1 * k as f32),
        samples.len(),
    );
    let t = moved(fine);
    let (mut sum2, mut max) = (0.0f64, 0.0f32);
    for p in samples {
        let d = distance.distance(&(t * p));
        sum2 += (d as f64) * (d as f64);
        max = max.max(d);
    }
    FlipTwin {
        revolution_deg: fine.rem_euclid(360.0),
        rms_mm: (sum2 / samples.len().max(1) as f64).sqrt() as f32,
        max_mm: max,
    }
}

/// Area-weighted centroid and covariance of the surface, exact per triangle:
/// `∫_T x xᵀ dA = A/12 · (Σ vₖvₖᵀ + s sᵀ)` with `s = Σ vₖ` (the standard triangle second moment).
fn surface_moments(mesh: &TriMesh) -> (Point3<f32>, Matrix3<f64>) {
    let mut area = 0.0f64;
    let mut first = Vector3::<f64>::zeros();
    let mut second = Matrix3::<f64>::zeros();
    for t in 0..mesh.triangles.len() {
        let a = mesh.triangle_area(t) as f64;
        let v = mesh.corners(t).map(|p| p.coords.cast::<f64>());
        let s = v[0] + v[1] + v[2];
        area += a;
        first += s * (a / 3.0);
        second += (v[0] * v[0].transpose()
            + v[1] * v[1].transpose()
            + v[2] * v[2].transpose()
            + s * s.transpose())
            * (a / 12.0);
    }
    let c = first / area;
    let cov = second / area - c * c.transpose();
    (Point3::from(c.cast::<f32>()), cov)
}

/// The three principal axes, the most isolated eigenvalue first: for a part of revolution two
/// eigenvalues are equal and the axis is the third (the largest for a shaft, the smallest for a
/// disc).
fn principal_axes_by_isolation(cov: &Matrix3<f64>) -> Vec<Vector3<f32>> {
    let eig = SymmetricEigen::new(*cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let l = order.map(|i| eig.eigenvalues[i]);
    let isolation = [l[1] - l[0], (l[1] - l[0]).min(l[2] - l[1]), l[2] - l[1]];
    let mut ranked = [0usize, 1, 2];
    ranked.sort_by(|&a, &b| isolation[b].total_cmp(&isolation[a]));
    ranked
        .iter()
        .map(|&r| {
            eig.eigenvectors
                .column(order[r])
                .into_owned()
                .cast::<f32>()
                .normalize()
        })
        .collect()
}

/// The symmetry frame with z along `dir` through `point_on_axis`, the origin moved to the middle of
/// the extent, and the sign of z fixed by the surface's skew along the axis (so it does not depend
/// on the eigen solver), falling back to the largest component being positive.
fn frame_on_axis(
    mesh: &TriMesh,
    samples: &[Point3<f32>],
    point_on_axis: Point3<f32>,
    dir: Vector3<f32>,
) -> Result<SymmetryFrame, GeomError> {
    let centroid = point_on_axis;
    let mut z = dir.normalize();
    let (lo, hi) = mesh
        .vertices
        .iter()
        .map(|v| (v - centroid).dot(&z))
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), t| {
            (lo.min(t), hi.max(t))
        });
    let origin = centroid + z * (0.5 * (lo + hi));
    let half = 0.5 * (hi - lo);
    let skew = samples
        .iter()
        .map(|p| ((p - origin).dot(&z) / half.max(1e-6)).powi(3) as f64)
        .sum::<f64>()
        / samples.len().max(1) as f64;
    let flip = if skew.abs() > 1e-3 {
        skew < 0.0
    } else {
        z[z.iamax()] < 0.0
    };
    if flip {
        z = -z;
    }
    SymmetryFrame::from_axis(origin, z)
}
