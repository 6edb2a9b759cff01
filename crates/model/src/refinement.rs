//! The axis refinement stage of the input (docs/refinement.md): the part's revolution-invariant
//! body, kept in the model folder, fitted to the crop in each reflection half.

use std::time::{Duration, Instant};

use opde_geom::refine::{
    AxisFit, AxisHalves, DepthProbe, ObservedView, Pinhole, ProfilePoint, RefineConfig,
    RefineError, RevolutionBody,
};
use opde_geom::{PointCloud, Pose, SymmetryFrame, TriMesh};
use serde::{Deserialize, Serialize};

use crate::{Envelope, ModelError};

/// The body as `model.json` keeps it: profile points and the cell they were made on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyProfile {
    pub cell_mm: f32,
    pub points: Vec<ProfilePoint>,
}

/// A part's body with the fit's settings.
#[derive(Debug, Clone)]
pub struct AxisRefiner {
    body: RevolutionBody,
    /// The body's radius table for the depth agreement, built once.
    probe: DepthProbe,
    flip_symmetric: bool,
    pub config: RefineConfig,
    /// The certificate's envelope, whose gates ([`gate`]) refuse a fit unlike the certified
    /// cases (`RefineError::is_envelope_gate`): its axis or direction pinned more loosely, an
    /// end less supported, more rays seeing behind the part, a coarser or noisier view.
    pub envelope: Option<Envelope>,
}

/// Tolerance (mm) within which the flipped body is the body: one fit serves both halves.
const FLIP_TOLERANCE_MM: f32 = 0.1;

impl AxisRefiner {
    /// The body of `mesh` (object frame) about `frame`'s axis.
    pub fn from_mesh(mesh: &TriMesh, frame: &SymmetryFrame) -> Result<Self, ModelError> {
        Ok(Self::from_body(RevolutionBody::new(mesh, frame)?))
    }

    pub fn from_profile(profile: &BodyProfile) -> Result<Self, ModelError> {
        Ok(Self::from_body(RevolutionBody::from_profile(
            profile.points.clone(),
            profile.cell_mm,
        )?))
    }

    fn from_body(body: RevolutionBody) -> Self {
        let flip_symmetric = body.is_flip_symmetric(FLIP_TOLERANCE_MM);
        Self {
            probe: DepthProbe::new(&body),
            body,
            flip_symmetric,
            config: RefineConfig::default(),
            envelope: None,
        }
    }

    pub fn profile(&self) -> BodyProfile {
        BodyProfile {
            cell_mm: self.body.cell,
            points: self.body.points().to_vec(),
        }
    }

    /// Both halves' refined axes from the crop (`inside`: indices of the cloud's points within
    /// the crop around the initial pose), and the time it took. The pixel grid is found from
    /// the points; the cloud's normals are used when it has them.
    pub fn halves(
        &self,
        cloud: &PointCloud,
        inside: &[usize],
        cam_from_obj_init: &Pose,
        frame: &SymmetryFrame,
    ) -> Result<(AxisHalves, Duration), ModelError> {
        let (halves, _, time) = self.fit_halves(cloud, inside, cam_from_obj_init, frame)?;
        Ok((halves, time))
    }

    /// [`AxisRefiner::halves`] with what each successful fit rests on ([`FitMeasure`]).
    pub fn fit_halves(
        &self,
        cloud: &PointCloud,
        inside: &[usize],
        cam_from_obj_init: &Pose,
        frame: &SymmetryFrame,
    ) -> Result<(AxisHalves, Vec<FitMeasure>, Duration), ModelError> {
        let start = Instant::now();
        let points: Vec<_> = inside.iter().map(|&i| cloud.points[i]).collect();
        let normals: Option<Vec<_>> = cloud
            .normals
            .as_ref()
            .map(|n| inside.iter().map(|&i| n[i]).collect());
        let view = ObservedView::new(&points, normals.as_deref(), Pinhole::for_cloud(&points)?)?;
        let (halves, fits) = AxisHalves::refined(
            &view,
            &self.body,
            self.flip_symmetric,
            cam_from_obj_init,
            frame,
            &self.config,
        )?;
        let init = AxisHalves::unrefined(cam_from_obj_init, frame);
        let measures: Vec<FitMeasure> = fits
            .iter()
            .map(|f| FitMeasure::of(f, &init, &self.probe, &points, &view.pinhole))
            .collect();
        if let Some(e) = &self.envelope {
            gate(&measures, e)?;
        }
        Ok((halves, measures, start.elapsed()))
    }
}

/// What one half's axis fit did: how far it moved the axis from the initial pose, and how well
/// the part's body fits the crop there. Only what `opde predict` sees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitMeasure {
    /// The refined axis's origin from the initial pose's (mm).
    pub shift_mm: f32,
    /// The refined axis's direction from the initial pose's (degrees).
    pub tilt_deg: f32,
    /// Root mean square of the surface residuals (mm).
    pub rms_mm: f32,
    pub surface_points: usize,
    pub contour_points: usize,
    /// How well the crop alone pins the axis: the largest standard deviation of the fit's
    /// position (mm) and of its tilt (degrees) from the data's information, without the prior
    /// at the initial pose (infinite where the data leave a direction free).
    pub position_sd_mm: f32,
    pub tilt_sd_deg: f32,
    /// The crop's depth against the body's: the median |observed − body| at the initial pose
    /// (the paper's depth check, [`opde_geom::refine::PAPER_DEPTH_CHECK_MM`]) and the share of
    /// rays seeing behind the body at the refined pose.
    pub initial_depth_median_mm: f32,
    pub behind_share: f32,
    /// How finely the view samples the part: one pixel at the fitted axis's distance (mm;
    /// the depth over the pixel grid's focal length). 0 in a measure written before it.
    #[serde(default)]
    pub pitch_mm: f32,
    /// Whether the fit comes from the refinement's second try, the coarse start
    /// ([`opde_geom::refine::CoarseStart`]).
    #[serde(default)]
    pub coarse_start: bool,
    /// The support of the part's worse-supported end at the refined pose
    /// ([`opde_geom::refine::DepthAgreement::end_support`]): the share of its rays whose depth
    /// meets the body's. Low where the body hangs past the part (a fit slid along its axis onto
    /// clutter) or where something lies across one end. 0 in a measure written before it.
    #[serde(default)]
    pub end_support: f32,
}

impl FitMeasure {
    /// `fit` against the initial pose's half whose axis points the same way, and the crop
    /// (`points`, camera frame) against the body (`probe`) at both.
    pub fn of(
        fit: &AxisFit,
        init: &AxisHalves,
        probe: &DepthProbe,
        points: &[opde_geom::nalgebra::Point3<f32>],
        pinhole: &opde_geom::refine::Pinhole,
    ) -> Self {
        let z = |p: &Pose| p.rotation * opde_geom::nalgebra::Vector3::z();
        let (fz, fo) = (z(&fit.cam_from_sym), fit.cam_from_sym.translation.vector);
        let half = &init.cam_from_sym[usize::from(z(&init.cam_from_sym[0]).dot(&fz) < 0.0)];
        let (position_sd_mm, tilt_sd_rad) = data_sd(&fit.information);
        let fitted = probe.agreement(&fit.cam_from_sym, points);
        Self {
            shift_mm: (fo - half.translation.vector).norm(),
            tilt_deg: z(half).dot(&fz).clamp(-1.0, 1.0).acos().to_degrees(),
            rms_mm: fit.surface_rms_mm,
            surface_points: fit.surface_points,
            contour_points: fit.contour_points,
            position_sd_mm,
            tilt_sd_deg: tilt_sd_rad.to_degrees(),
            initial_depth_median_mm: probe.agreement(half, points).median_abs_mm,
            behind_share: fitted.behind_share,
            pitch_mm: fo.z / (0.5 * (pinhole.fx + pinhole.fy)),
            coarse_start: fit.coarse_start,
            end_support: fitted.end_support,
        }
    }
}

/// The share of the rays that see behind the part through the better-fitting half's body (the
/// smaller of the halves' `behind_share`; NaN when any is NaN, infinite without fits).
pub fn best_half_behind_share(measures: &[FitMeasure]) -> f32 {
    least(measures, |m| m.behind_share)
}

/// The better-supported half's end support (the larger of the halves' `end_support`; NaN when
/// any is NaN, 0 without fits): the envelope's lower bound gates it. Not the worse half's: the
/// wrong end's body of a part whose ends differ overhangs the view at one end whatever the fit.
pub fn best_half_end_support(measures: &[FitMeasure]) -> f32 {
    worse_half(measures, |m| m.end_support)
}

/// The better-fitting half's surface residuals (the smaller of the halves' `rms_mm`; NaN when
/// any is NaN, infinite without fits).
pub fn best_half_rms_mm(measures: &[FitMeasure]) -> f32 {
    least(measures, |m| m.rms_mm)
}

/// The smallest of the fits' measure `f`: NaN when any is NaN (`f32::min` would drop it),
/// infinite without fits.
fn least(measures: &[FitMeasure], f: fn(&FitMeasure) -> f32) -> f32 {
    fold_keeping_nan(measures, f, f32::INFINITY, f32::min)
}

/// The worse-fitting half's measure `f` (the largest of the fits'): NaN when any is NaN
/// (`f32::max` would drop it), 0 without fits. The envelope's gates and the cases it is fitted
/// on both take it.
pub fn worse_half(measures: &[FitMeasure], f: fn(&FitMeasure) -> f32) -> f32 {
    fold_keeping_nan(measures, f, 0.0, f32::max)
}

fn fold_keeping_nan(
    measures: &[FitMeasure],
    f: fn(&FitMeasure) -> f32,
    start: f32,
    pick: fn(f32, f32) -> f32,
) -> f32 {
    measures.iter().map(f).fold(start, |a, b| {
        if a.is_nan() || b.is_nan() {
            f32::NAN
        } else {
            pick(a, b)
        }
    })
}

/// The envelope's gates on a pose's fits (the worse half's measures, or the better half's where
/// the gate says so). A NaN measure is outside (`within` and `reaches` are false for it), and so
/// is an infinite one.
pub fn gate(measures: &[FitMeasure], e: &Envelope) -> Result<(), RefineError> {
    // A NaN anywhere makes the worst NaN, which is outside.
    let position_sd_mm = worse_half(measures, |m| m.position_sd_mm);
    let within = |x: f32, limit: f32| x.is_finite() && x <= limit;
    let reaches = |x: f32, limit: f32| x.is_finite() && x >= limit;
    if !within(position_sd_mm, e.position_sd_mm) {
        return Err(RefineError::Unpinned {
            position_sd_mm,
            limit_mm: e.position_sd_mm,
        });
    }
    if let Some(limit_deg) = e.tilt_sd_deg {
        let tilt_sd_deg = worse_half(measures, |m| m.tilt_sd_deg);
        if !within(tilt_sd_deg, limit_deg) {
            return Err(RefineError::TiltUnpinned {
                tilt_sd_deg,
                limit_deg,
            });
        }
    }
    if let Some(limit) = e.end_support {
        let support = best_half_end_support(measures);
        if !reaches(support, limit) {
            return Err(RefineError::EndUnsupported { support, limit });
        }
    }
    if let Some(limit) = e.behind_share {
        let share = worse_half(measures, |m| m.behind_share);
        if !within(share, limit) {
            return Err(RefineError::NotThere { share, limit });
        }
    }
    if let Some(limit) = e.best_half_behind_share {
        let share = best_half_behind_share(measures);
        if !within(share, limit) {
            return Err(RefineError::NeitherHalfThere { share, limit });
        }
    }
    if let Some(limit_mm) = e.pitch_mm {
        let pitch_mm = worse_half(measures, |m| m.pitch_mm);
        if !within(pitch_mm, limit_mm) {
            return Err(RefineError::Coarser { pitch_mm, limit_mm });
        }
    }
    if let Some(limit_mm) = e.rms_mm {
        let rms_mm = best_half_rms_mm(measures);
        if !within(rms_mm, limit_mm) {
            return Err(RefineError::Noisier { rms_mm, limit_mm });
        }
    }
    Ok(())
}

/// The largest standard deviation of the position block (x, y, z, mm) and of the tilt block
/// (swing x, y, radians) of the covariance `information⁻¹`; infinite when it is singular.
fn data_sd(information: &[[f32; 5]; 5]) -> (f32, f32) {
    use opde_geom::nalgebra::{Matrix2, Matrix3, SMatrix};
    let m = SMatrix::<f64, 5, 5>::from_fn(|r, c| f64::from(information[r][c]));
    let Some(cov) = m.try_inverse().filter(|c| c.iter().all(|v| v.is_finite())) else {
        return (f32::INFINITY, f32::INFINITY);
    };
    let position: Matrix3<f64> = cov.fixed_view::<3, 3>(0, 0).into_owned();
    let tilt: Matrix2<f64> = cov.fixed_view::<2, 2>(3, 3).into_owned();
    let largest = |e: &[f64]| e.iter().copied().fold(0.0f64, f64::max).max(0.0).sqrt() as f32;
    (
        largest(position.symmetric_eigenvalues().as_slice()),
        largest(tilt.symmetric_eigenvalues().as_slice()),
    )
}
