//! The axis fit: Gauss–Newton on five parameters (translation and the swing about x and y of the
//! symmetry frame; the twist about the axis, the revolution, is never moved), from the initial
//! pose, against two kinds of evidence the view offers:
//!
//! - **surface**: crop points near the revolution-invariant body, point to profile line (robust,
//!   normals compatible), which pins depth and tilt and, for a part on its side, its position;
//! - **contour**: the body's occluding contour (where the view ray grazes the surface, and rims
//!   where a facing and a turned-away face meet) against the view's occluding edges at the same
//!   depth, point to edge line: what pins the position of a part seen end-on, whose top face
//!   says nothing about where it is sideways.
//!
//! A Gaussian prior at the initial pose (σ of the estimator's noise) keeps each direction the view
//! cannot constrain where it was.

use nalgebra::{Isometry3, SMatrix, SVector, Translation3, UnitQuaternion, Vector2, Vector3};
use thiserror::Error;

use super::body::{ProfilePoint, RevolutionBody};
use super::view::ObservedView;
use crate::pose::{Pose, twist_about_z};

type Mat5 = SMatrix<f64, 5, 5>;
type Vec5 = SVector<f64, 5>;

/// Settings of the fit (defaults for a structured-light sensor and the paper's initial noise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineConfig {
    pub iterations: usize,
    /// Robust scale of the surface and the contour residuals (mm).
    pub surface_sigma_mm: f32,
    pub contour_sigma_mm: f32,
    /// The prior: σ of the initial pose's position (mm) and tilt (degrees).
    pub prior_mm: f32,
    pub prior_deg: f32,
    /// Surface points used at most (spread evenly over the crop).
    pub max_surface_points: usize,
    /// Fewer surface points than this near the body: the fit fails.
    pub min_surface_points: usize,
    /// Fewer of the body's contour points than this meeting the view's occluding edges: the fit
    /// fails (the view does not outline the part there; at the paper's noise every fit of the
    /// built-in parts has 27 or more).
    pub min_contour_points: usize,
    /// A fit that moves the axis farther (mm, degrees) from the initial pose has failed.
    pub max_shift_mm: f32,
    pub max_tilt_deg: f32,
    /// A fit whose surface residuals stay above this (mm, root mean square) has not found the
    /// part (typically 0.1–0.16 mm with the simulated Zivid's noise).
    pub max_rms_mm: f32,
    /// After the fit, the body is slid along its axis up to this far each way (mm, 0: not at
    /// all), and fitted again from where the crop's surface supports it best ([`axial_slide`]):
    /// the prior holds the axial position where the initial pose put it, which on a stepped or
    /// long part the surface fit alone does not correct.
    pub axial_search_mm: f32,
    /// A second try from a coarse fit that assumes a worse estimator ([`CoarseStart`];
    /// [`refine_axis`] says which try stands); `None`: the first try alone.
    pub coarse: Option<CoarseStart>,
}

/// The second try of [`refine_axis`] for an initial pose farther off than the fit's prior
/// assumes: a fit with the prior's σ, the capture distance and the residuals' first cut-offs
/// `scale` times wider, then the fit as configured from where that one settled, held to the
/// wider limits. Only what the view shows decides where the axis goes; the certificate's
/// envelope (the view must pin the axis) judges the result as it judges every fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoarseStart {
    pub scale: f32,
    /// A fit that moves the axis farther (mm, degrees) from the initial pose has failed.
    pub max_shift_mm: f32,
    pub max_tilt_deg: f32,
}

impl Default for CoarseStart {
    /// An estimator up to three times worse than the paper's (σ 3 mm, 9°): its position errors
    /// stay within 10 mm in about 99 % of poses (3.4 σ of the χ with three degrees of freedom),
    /// its tilts within 18° in 86 % (2 σ of the χ with two); a pose turned 30° or more, or put
    /// 15 mm or more beside a part, is beyond them. (25° kept 97 % of the tilts, but on the
    /// development splits 4 of object-1's 5 wrong decisions under three times the noise were
    /// fits the coarse start had swung 19–24°, onto a neighbouring pin or its other end.)
    fn default() -> Self {
        Self {
            scale: 3.0,
            max_shift_mm: 10.0,
            max_tilt_deg: 18.0,
        }
    }
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            iterations: 12,
            surface_sigma_mm: 0.25,
            contour_sigma_mm: 0.15,
            prior_mm: 1.0,
            prior_deg: 3.0,
            max_surface_points: 2000,
            min_surface_points: 40,
            min_contour_points: 10,
            max_shift_mm: 5.0,
            max_tilt_deg: 12.0,
            max_rms_mm: 0.25,
            axial_search_mm: 6.0,
            coarse: Some(CoarseStart::default()),
        }
    }
}

/// Why a fit gave no pose.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RefineError {
    #[error("only {found} crop points lie near the part's surface (at least {needed} needed)")]
    TooFewPoints { found: usize, needed: usize },
    #[error(
        "the fit moved the axis {shift_mm:.1} mm and {tilt_deg:.1}° from the initial pose: more than an initial pose can be off"
    )]
    Diverged { shift_mm: f32, tilt_deg: f32 },
    /// The crop's surface supports the body elsewhere along its axis, farther from the initial
    /// pose than an initial pose can be off: the pose is not on this part as given.
    #[error(
        "the view shows the part's body {slid_mm:+.1} mm along its axis from where the fit put it, {shift_mm:.1} mm from the initial pose: more than an initial pose can be off"
    )]
    Slid {
        slid_mm: f32,
        shift_mm: f32,
        /// The crop points supporting the body there ([`AxisFit::support`]).
        support: usize,
    },
    #[error(
        "only {found} points of the part's outline meet the view's edges (at least {needed} needed): the view does not outline the part where the fit puts it"
    )]
    Unoutlined { found: usize, needed: usize },
    #[error("the fit's equations are singular")]
    Singular,
    #[error(
        "the surface residuals stay at {rms_mm:.2} mm (at most {limit_mm:.2} mm): the view does not show the part's body where the initial pose puts it"
    )]
    PoorFit { rms_mm: f32, limit_mm: f32 },
    /// The certificate's envelope: the view must pin the fitted axis as well as it did for the
    /// cases the thresholds were certified on.
    #[error(
        "outside the certificate's envelope: the view pins the fitted axis only to ±{position_sd_mm:.4} mm, looser than the ±{limit_mm:.4} mm the thresholds were certified for, so the initial pose rather than the view would place the axis"
    )]
    Unpinned { position_sd_mm: f32, limit_mm: f32 },
    /// The certificate's envelope: the view must pin the fitted axis's direction as well as it
    /// did for the cases the thresholds were certified on.
    #[error(
        "outside the certificate's envelope: the view pins the fitted axis's direction only to ±{tilt_sd_deg:.2}°, looser than the ±{limit_deg:.2}° the thresholds were certified for: the body was fitted to what does not hold it, such as clutter or parts across one another"
    )]
    TiltUnpinned { tilt_sd_deg: f32, limit_deg: f32 },
    /// The certificate's envelope: both ends of the fitted part must meet the view's depth as
    /// they did in the cases the thresholds were certified on.
    #[error(
        "outside the certificate's envelope: only {:.0} % of the rays through one end of the fitted part meet it, at least {:.0} % in the cases the thresholds were certified for: the part's body reaches past what the view shows of it (a fit slid along a part onto clutter, or something lying across one end)",
        support * 100.0,
        limit * 100.0
    )]
    EndUnsupported { support: f32, limit: f32 },
    /// The certificate's envelope: the crop must show the part where the fit puts it.
    #[error(
        "outside the certificate's envelope: the crop does not look like this part at this pose ({:.0} % of the rays through the fitted part see behind it, at most {:.0} % in the cases the thresholds were certified for)",
        share * 100.0,
        limit * 100.0
    )]
    NotThere { share: f32, limit: f32 },
    /// The certificate's envelope: the crop must show the part, one way up or the other, where
    /// the fit puts it (the better-fitting half's rays; a part with distinct ends shows
    /// background behind its wrong end's body).
    #[error(
        "outside the certificate's envelope: the crop does not look like this part at this pose either way up ({:.0} % of the rays through the better-fitting half's part see behind it, at most {:.0} % in the cases the thresholds were certified for)",
        share * 100.0,
        limit * 100.0
    )]
    NeitherHalfThere { share: f32, limit: f32 },
    /// The certificate's envelope: the view must sample the part as finely as the camera the
    /// thresholds were certified with (mm per pixel at the part's distance).
    #[error(
        "outside the certificate's envelope: the view samples the part every {pitch_mm:.3} mm (one pixel at its distance), coarser than the {limit_mm:.3} mm the thresholds were certified for: another camera, the part farther away, or a thinned cloud"
    )]
    Coarser { pitch_mm: f32, limit_mm: f32 },
    /// The certificate's envelope: the crop's surface must be as clean as the sensor's the
    /// thresholds were certified with (the better-fitting half's residuals).
    #[error(
        "outside the certificate's envelope: the crop's surface residuals are {rms_mm:.3} mm RMS even about the better-fitting half's part, beyond the {limit_mm:.3} mm of the cases the thresholds were certified for: a noisier sensor than certified, or not this part"
    )]
    Noisier { rms_mm: f32, limit_mm: f32 },
}

impl RefineError {
    /// Whether a certificate envelope's gate refused the fit (the view does not pin the axis or
    /// its direction, an end is unsupported, the crop does not look like the part, another
    /// camera or a noisier sensor), rather than the fit failing.
    pub fn is_envelope_gate(&self) -> bool {
        matches!(
            self,
            RefineError::Unpinned { .. }
                | RefineError::TiltUnpinned { .. }
                | RefineError::EndUnsupported { .. }
                | RefineError::NotThere { .. }
                | RefineError::NeitherHalfThere { .. }
                | RefineError::Coarser { .. }
                | RefineError::Noisier { .. }
        )
    }
}

/// The refined symmetry frame and what it rests on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisFit {
    /// `cam_from_sym` refined: same twist about the axis as the initial one.
    pub cam_from_sym: Pose,
    pub surface_points: usize,
    pub contour_points: usize,
    /// Gauss–Newton iterations run.
    pub iterations: usize,
    /// Root mean square of the surface residuals of the points used (mm).
    pub surface_rms_mm: f32,
    /// Crop points on the body's surface, facing like it ([`axial_slide`]): at the fitted pose,
    /// or, when the fit ran again from a slid pose, at that pose; 0 without the axial search.
    pub support: usize,
    /// Whether the fit comes from the second try, the coarse start ([`CoarseStart`]).
    pub coarse_start: bool,
    /// The information of the data alone (Gauss–Newton JᵀWJ, order x, y, z in mm, swing x, y in
    /// radians; symmetry frame), whose inverse is the fit's covariance.
    pub information: [[f32; 5]; 5],
}

/// Crop points within this distance (mm) of the body at the initial pose take part.
const NEAR_BODY_MM: f32 = 2.5;
/// The surface residual is cut off beyond this (mm), narrowing per iteration to the last value.
const SURFACE_CUT_MM: [f32; 2] = [2.0, 0.75];
/// The contour's search radius (pixels), narrowing likewise.
const CONTOUR_CUT_PX: [f32; 2] = [8.0, 2.5];
/// An edge matches a contour point within this depth difference (mm).
const CONTOUR_DEPTH_MM: f32 = 3.0;
/// Rim contours are sampled this far apart along the rim (mm).
const RIM_STEP_MM: f32 = 0.3;
/// Observed normals at more than 60° from the body's are not on it.
const NORMAL_COS: f32 = 0.5;

fn schedule(range: [f32; 2], it: usize, iterations: usize) -> f32 {
    let t = (it as f32 / (iterations.max(2) - 1) as f32 * 2.0).min(1.0);
    range[0] + (range[1] - range[0]) * t
}

/// Refines `cam_from_sym_init` (the initial pose's symmetry frame, for one reflection half):
/// the fit, then (with `cfg.axial_search_mm`) the fit again from the axial position the crop's
/// surface supports best when that is elsewhere; the shift and tilt limits are measured from the
/// initial pose. With `cfg.coarse` a second try starts from a coarse fit ([`CoarseStart`]):
/// when the first fit moved too far ([`RefineError::Diverged`]) or the view's edges do not
/// outline it ([`RefineError::Unoutlined`]), and when it succeeded, in case it stalled short of
/// the part. When both fail the error is the first try's; when both succeed, the first fit
/// stands unless the second settled elsewhere with more of the outline on the view's edges.
pub fn refine_axis(
    view: &ObservedView,
    body: &RevolutionBody,
    cam_from_sym_init: &Pose,
    cfg: &RefineConfig,
) -> Result<AxisFit, RefineError> {
    let first = refine_from(view, body, cam_from_sym_init, cfg, None);
    let Some(coarse) = cfg.coarse else {
        return first;
    };
    match first {
        // Only where the fit found the body, but beyond the limits or not outlined by the view's
        // edges: the part is there, farther off than the prior assumed. Where the view does not
        // show the body near the initial pose (too few points, a poor fit), a wider search
        // would find whatever lies nearby, a neighbour's axis first.
        Err(e @ (RefineError::Diverged { .. } | RefineError::Unoutlined { .. })) => {
            refine_from(view, body, cam_from_sym_init, cfg, Some(coarse)).map_err(|_| e)
        }
        // A fit from farther off than the prior assumes can stall short of the part and still
        // pass every test (an upright part seen end-on, 4 mm or more across its axis: only the
        // rim says where it is, and a robust fit ignores a rim that far away): where the coarse
        // start settles elsewhere and the view's edges outline it better there, it is taken.
        Ok(fit) => Ok(
            match refine_from(view, body, cam_from_sym_init, cfg, Some(coarse)) {
                Ok(other) if stalled(&fit, &other) => other,
                _ => fit,
            },
        ),
        Err(e) => Err(e),
    }
}

/// Two fits farther apart than this (mm, degrees) settled on different places.
const APART_MM: f32 = 1.0;
const APART_DEG: f32 = 2.0;

/// `fit` stalled short of where `coarse` settled: they are apart, and more of the body's outline
/// meets the view's edges at `coarse`.
fn stalled(fit: &AxisFit, coarse: &AxisFit) -> bool {
    let d = fit.cam_from_sym.inverse() * coarse.cam_from_sym;
    let tilt_deg = (d.rotation * Vector3::z())
        .angle(&Vector3::z())
        .to_degrees();
    (d.translation.vector.norm() > APART_MM || tilt_deg > APART_DEG)
        && coarse.contour_points > fit.contour_points
}

/// [`refine_axis`]'s one try: from the initial pose, or (`coarse`) from where a coarse fit
/// settled, held to its limits.
fn refine_from(
    view: &ObservedView,
    body: &RevolutionBody,
    cam_from_sym_init: &Pose,
    cfg: &RefineConfig,
    coarse: Option<CoarseStart>,
) -> Result<AxisFit, RefineError> {
    let (start, max_shift_mm, max_tilt_deg) = match coarse {
        None => (*cam_from_sym_init, cfg.max_shift_mm, cfg.max_tilt_deg),
        Some(c) => {
            let wide = RefineConfig {
                prior_mm: cfg.prior_mm * c.scale,
                prior_deg: cfg.prior_deg * c.scale,
                ..*cfg
            };
            let coarse_fit = fit_from(view, body, cam_from_sym_init, &wide, c.scale)?;
            (coarse_fit.cam_from_sym, c.max_shift_mm, c.max_tilt_deg)
        }
    };
    let mut fit = fit_from(view, body, &start, cfg, 1.0)?;
    let mut slid_mm = None;
    let slide = axial_slide(view, body, &fit.cam_from_sym, cfg.axial_search_mm);
    fit.support = slide.support;
    if let Some(delta) = slide.better_at {
        let start = fit.cam_from_sym * Translation3::new(0.0, 0.0, delta);
        fit = fit_from(view, body, &start, cfg, 1.0)?;
        fit.support = slide.best;
        slid_mm = Some(delta);
    }
    fit.coarse_start = coarse.is_some();
    // No twist: the revolution stays the initial pose's.
    let d = cam_from_sym_init.inverse() * fit.cam_from_sym;
    let twist = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), twist_about_z(&d.rotation));
    let d = Isometry3::from_parts(d.translation, d.rotation * twist.inverse());
    fit.cam_from_sym = cam_from_sym_init * d;
    let shift_mm = d.translation.vector.norm();
    let tilt_deg = d.rotation.angle().to_degrees();
    if shift_mm > max_shift_mm || tilt_deg > max_tilt_deg {
        return Err(match slid_mm {
            Some(slid_mm) => RefineError::Slid {
                slid_mm,
                shift_mm,
                support: fit.support,
            },
            None => RefineError::Diverged { shift_mm, tilt_deg },
        });
    }
    Ok(fit)
}

/// Axial offsets tried by [`axial_slide`] are this far apart (mm).
const AXIAL_STEP_MM: f32 = 0.5;
/// A crop point supports the body at an offset when it lies this close to its surface (mm)
/// and faces like it.
const AXIAL_SUPPORT_MM: f32 = 0.5;
/// An offset is taken only when it gains this share of the fitted pose's support, and at least
/// [`AXIAL_MIN_GAIN`] points.
const AXIAL_GAIN: f32 = 0.15;
const AXIAL_MIN_GAIN: usize = 20;

/// What sliding the body along its axis found ([`axial_slide`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxialSlide {
    /// Crop points on the body's surface, facing like it, at the pose given.
    pub support: usize,
    /// The most of them at any offset, and that offset when it beats the pose given by a clear
    /// margin ([`AXIAL_GAIN`], [`AXIAL_MIN_GAIN`]).
    pub best: usize,
    pub better_at: Option<f32>,
}

/// The offset along the axis (mm, within ±`reach_mm`) at which the most crop points lie on the
/// body's surface and face like it; `better_at` only when it is elsewhere than `cam_from_sym` by
/// a clear margin (never for `reach_mm` below one step).
pub fn axial_slide(
    view: &ObservedView,
    body: &RevolutionBody,
    cam_from_sym: &Pose,
    reach_mm: f32,
) -> AxialSlide {
    let steps = (reach_mm / AXIAL_STEP_MM).floor() as i32;
    if steps <= 0 {
        return AxialSlide {
            support: 0,
            best: 0,
            better_at: None,
        };
    }
    let sym_from_cam = cam_from_sym.inverse();
    // The crop points (symmetry frame) with their normals, in the image box of the body slid
    // either way.
    let local: Vec<_> = candidates_within(view, body, cam_from_sym, NEAR_BODY_MM, reach_mm)
        .into_iter()
        .map(|i| {
            (
                sym_from_cam * view.points[i],
                sym_from_cam.rotation * view.normals[i],
            )
        })
        .collect();
    let support = |delta: f32| -> usize {
        local
            .iter()
            .filter(|(q, n_obs)| {
                let rho = q.xy().coords.norm();
                let z = q.z - delta;
                let Some(b) = body.nearest(rho, z) else {
                    return false;
                };
                let (c, s) = if rho > 1e-6 {
                    (q.x / rho, q.y / rho)
                } else {
                    (1.0, 0.0)
                };
                let d = Vector2::new(rho - b.rho, z - b.z);
                let faces = |n: &Vector2<f32>| {
                    ProfilePoint::normal_turned(n, c, s).dot(n_obs) >= NORMAL_COS
                };
                match b.crease {
                    Some(nb) => d.norm() <= AXIAL_SUPPORT_MM && (faces(&b.normal) || faces(&nb)),
                    None => d.dot(&b.normal).abs() <= AXIAL_SUPPORT_MM && faces(&b.normal),
                }
            })
            .count()
    };
    let here = support(0.0);
    let (best, at) = (-steps..=steps)
        .map(|k| {
            let delta = k as f32 * AXIAL_STEP_MM;
            (support(delta), delta)
        })
        // The largest support; of equal ones the smallest offset.
        .max_by(|a, b| a.0.cmp(&b.0).then(b.1.abs().total_cmp(&a.1.abs())))
        .unwrap_or((here, 0.0));
    let needed = here + ((here as f32 * AXIAL_GAIN).ceil() as usize).max(AXIAL_MIN_GAIN);
    AxialSlide {
        support: here,
        best,
        better_at: (best >= needed).then_some(at),
    }
}

/// The fit from `cam_from_sym_init` (the prior centred there), its twist kept; no limit on how
/// far it moved. `reach` widens the capture distance and the residuals' first cut-offs (1: as
/// the constants say).
fn fit_from(
    view: &ObservedView,
    body: &RevolutionBody,
    cam_from_sym_init: &Pose,
    cfg: &RefineConfig,
    reach: f32,
) -> Result<AxisFit, RefineError> {
    let sym_from_cam = cam_from_sym_init.inverse();
    let near_mm = NEAR_BODY_MM * reach;
    let near: Vec<usize> = candidates_within(view, body, cam_from_sym_init, near_mm, 0.0)
        .into_iter()
        .filter(|&i| {
            let q = sym_from_cam * view.points[i];
            body.nearest(q.xy().coords.norm(), q.z).is_some_and(|b| {
                (Vector2::new(q.xy().coords.norm(), q.z) - Vector2::new(b.rho, b.z)).norm()
                    <= near_mm
            })
        })
        .collect();
    if near.len() < cfg.min_surface_points {
        return Err(RefineError::TooFewPoints {
            found: near.len(),
            needed: cfg.min_surface_points,
        });
    }
    let stride = near.len().div_ceil(cfg.max_surface_points.max(1));
    let used: Vec<usize> = near.iter().copied().step_by(stride).collect();

    let prior = {
        let t = 1.0 / (cfg.prior_mm as f64).powi(2);
        let r = 1.0 / (cfg.prior_deg as f64).to_radians().powi(2);
        Vec5::new(t, t, t, r, r)
    };
    let mut cam_from_sym = *cam_from_sym_init;
    let mut last = (0usize, 0usize, 0.0f32, Mat5::zeros());
    let mut iterations = 0;
    for it in 0..cfg.iterations {
        iterations = it + 1;
        let wide = |[first, last]: [f32; 2]| [first * reach, last];
        let surface_cut = schedule(wide(SURFACE_CUT_MM), it, cfg.iterations);
        let contour_cut = schedule(wide(CONTOUR_CUT_PX), it, cfg.iterations);
        let mut h = Mat5::zeros();
        let mut g = Vec5::zeros();
        let (ns, ss) = surface_terms(
            view,
            body,
            &cam_from_sym,
            &used,
            surface_cut,
            cfg,
            &mut h,
            &mut g,
        );
        let nc = contour_terms(view, body, &cam_from_sym, contour_cut, cfg, &mut h, &mut g);
        last = (ns, nc, (ss / ns.max(1) as f64).sqrt() as f32, h);
        // The prior on the deviation from the initial pose.
        let dev = deviation(cam_from_sym_init, &cam_from_sym);
        let mut hp = h;
        for k in 0..5 {
            hp[(k, k)] += prior[k] * (1.0 + 1e-3);
            g[k] += prior[k] * dev[k];
        }
        let Some(step) = hp.cholesky().map(|c| c.solve(&(-g))) else {
            return Err(RefineError::Singular);
        };
        cam_from_sym *= increment(&step);
        if step.fixed_rows::<3>(0).norm() < 2e-3 && step.fixed_rows::<2>(3).norm() < 3e-5 {
            break;
        }
    }
    let (surface_points, contour_points, surface_rms_mm, h) = last;
    if surface_points < cfg.min_surface_points {
        return Err(RefineError::TooFewPoints {
            found: surface_points,
            needed: cfg.min_surface_points,
        });
    }
    if surface_rms_mm > cfg.max_rms_mm {
        return Err(RefineError::PoorFit {
            rms_mm: surface_rms_mm,
            limit_mm: cfg.max_rms_mm,
        });
    }
    if contour_points < cfg.min_contour_points {
        return Err(RefineError::Unoutlined {
            found: contour_points,
            needed: cfg.min_contour_points,
        });
    }
    // No twist: the revolution stays the initial pose's.
    let d = cam_from_sym_init.inverse() * cam_from_sym;
    let twist = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), twist_about_z(&d.rotation));
    let d = Isometry3::from_parts(d.translation, d.rotation * twist.inverse());
    let cam_from_sym = cam_from_sym_init * d;
    Ok(AxisFit {
        cam_from_sym,
        surface_points,
        contour_points,
        iterations,
        surface_rms_mm,
        support: 0,
        coarse_start: false,
        information: std::array::from_fn(|r| std::array::from_fn(|c| h[(r, c)] as f32)),
    })
}

/// The view's points whose pixels fall in the image box of the body's bounding cylinder at
/// `cam_from_sym`, grown by `near_mm` and also by `axial_mm` along the axis each way (a box:
/// cheaper than testing every crop point).
fn candidates_within(
    view: &ObservedView,
    body: &RevolutionBody,
    cam_from_sym: &Pose,
    near_mm: f32,
    axial_mm: f32,
) -> Vec<usize> {
    let r = body.rho_max + near_mm;
    let grow = near_mm + axial_mm;
    let (z0, z1) = (body.z_range.0 - grow, body.z_range.1 + grow);
    let mut lo = nalgebra::Point2::new(f32::INFINITY, f32::INFINITY);
    let mut hi = nalgebra::Point2::new(f32::NEG_INFINITY, f32::NEG_INFINITY);
    for (x, y, z) in box_corners(r, z0, z1) {
        let p = cam_from_sym * nalgebra::Point3::new(x, y, z);
        if p.z <= 1e-3 {
            return (0..view.points.len()).collect();
        }
        let uv = view.pinhole.project(&p);
        lo = lo.inf(&uv);
        hi = hi.sup(&uv);
    }
    view.points_in_box(lo, hi)
}

/// The eight corners of the box `[−r, r]² × [z0, z1]`.
fn box_corners(r: f32, z0: f32, z1: f32) -> impl Iterator<Item = (f32, f32, f32)> {
    (0..8).map(move |k| {
        (
            if k & 1 == 0 { -r } else { r },
            if k & 2 == 0 { -r } else { r },
            if k & 4 == 0 { z0 } else { z1 },
        )
    })
}

/// The five parameters of `init⁻¹ · now` (translation, swing x and y as a rotation vector).
fn deviation(init: &Pose, now: &Pose) -> Vec5 {
    let d = init.inverse() * now;
    let t = d.translation.vector;
    let w = d.rotation.scaled_axis();
    Vec5::new(t.x as f64, t.y as f64, t.z as f64, w.x as f64, w.y as f64)
}

/// The symmetry-frame increment of a step: translation, then the swing.
fn increment(step: &Vec5) -> Pose {
    let s = step.map(|v| v as f32);
    Isometry3::from_parts(
        Translation3::new(s[0], s[1], s[2]),
        UnitQuaternion::from_scaled_axis(Vector3::new(s[3], s[4], 0.0)),
    )
}

#[inline]
fn cauchy(r: f64, sigma: f64) -> f64 {
    let u = r / sigma;
    1.0 / (sigma * sigma * (1.0 + u * u))
}

#[inline]
fn accumulate(h: &mut Mat5, g: &mut Vec5, j: &Vec5, r: f64, w: f64) {
    for a in 0..5 {
        g[a] += w * r * j[a];
        for b in a..5 {
            h[(a, b)] += w * j[a] * j[b];
        }
    }
    for a in 0..5 {
        for b in 0..a {
            h[(a, b)] = h[(b, a)];
        }
    }
}

/// Point-to-profile-line terms; returns how many points took part and their squared residuals.
#[allow(clippy::too_many_arguments)]
fn surface_terms(
    view: &ObservedView,
    body: &RevolutionBody,
    cam_from_sym: &Pose,
    used: &[usize],
    cut_mm: f32,
    cfg: &RefineConfig,
    h: &mut Mat5,
    g: &mut Vec5,
) -> (usize, f64) {
    let sym_from_cam = cam_from_sym.inverse();
    let mut hs = Mat5::zeros();
    let mut count = 0;
    let mut squares = 0.0;
    for &i in used {
        let q = sym_from_cam * view.points[i];
        let rho = q.xy().coords.norm();
        let Some(b) = body.nearest(rho, q.z) else {
            continue;
        };
        let (c, s) = if rho > 1e-6 {
            (q.x / rho, q.y / rho)
        } else {
            (1.0, 0.0)
        };
        let n_obs = sym_from_cam.rotation * view.normals[i];
        let (r, n3) = match b.crease {
            // At a crease: point to point, the normal test against either face.
            Some(nb) => {
                let d = Vector2::new(rho - b.rho, q.z - b.z);
                let len = d.norm();
                let facing = [b.normal, nb]
                    .iter()
                    .any(|n| ProfilePoint::normal_turned(n, c, s).dot(&n_obs) >= NORMAL_COS);
                if !facing || len < 1e-6 {
                    continue;
                }
                (len, ProfilePoint::normal_turned(&(d / len), c, s))
            }
            None => {
                let n3 = ProfilePoint::normal_turned(&b.normal, c, s);
                if n3.dot(&n_obs) < NORMAL_COS {
                    continue;
                }
                ((rho - b.rho) * b.normal.x + (q.z - b.z) * b.normal.y, n3)
            }
        };
        if r.abs() > cut_mm {
            continue;
        }
        let jw = n3.cross(&q.coords);
        let j = Vec5::new(
            -n3.x as f64,
            -n3.y as f64,
            -n3.z as f64,
            jw.x as f64,
            jw.y as f64,
        );
        let w = cauchy(r as f64, cfg.surface_sigma_mm as f64);
        accumulate(&mut hs, g, &j, r as f64, w);
        count += 1;
        squares += (r * r) as f64;
    }
    *h += hs;
    (count, squares)
}

/// The face with profile normal `n` at profile point `p` faces a camera at `camera_sym` (at
/// distance `lateral` from the axis, in the direction φ₀) where `cos(φ − φ₀) > ` the value
/// returned: below −1 everywhere, above 1 nowhere.
fn facing_arc(
    n: &Vector2<f32>,
    p: &ProfilePoint,
    camera_sym: &nalgebra::Point3<f32>,
    lateral: f32,
) -> f32 {
    // n · (x − camera) < 0 ⇔ n_ρ·(ρ − A·cos(φ − φ₀)) + n_z·(z − c_z) < 0.
    let k = n.x * p.rho + n.y * (p.z - camera_sym.z);
    let a = n.x * lateral;
    if a.abs() < 1e-9 {
        return if k < 0.0 { -2.0 } else { 2.0 };
    }
    // k − a·cos < 0 ⇔ cos > k / a when a > 0; for a < 0 the face faces where cos < k / a,
    // which this one-sided form cannot say: such faces (turned toward the axis) are treated
    // as facing nowhere.
    if a > 0.0 {
        (k / a).clamp(-2.0, 2.0)
    } else {
        2.0
    }
}

/// Contour-to-edge terms; returns how many contour points matched an edge.
fn contour_terms(
    view: &ObservedView,
    body: &RevolutionBody,
    cam_from_sym: &Pose,
    cut_px: f32,
    cfg: &RefineConfig,
    h: &mut Mat5,
    g: &mut Vec5,
) -> usize {
    let camera_sym = cam_from_sym.inverse() * nalgebra::Point3::origin();
    let lateral = camera_sym.xy().coords.norm();
    let phi0 = camera_sym.y.atan2(camera_sym.x);
    let rot = cam_from_sym.rotation;
    let f = view.pinhole.fx;
    let mut count = 0;
    let mut add = |p: &ProfilePoint, phi: f32, n_out: &Vector2<f32>| {
        let (sin, cos) = phi.sin_cos();
        let c = nalgebra::Point3::new(p.rho * cos, p.rho * sin, p.z);
        let x = cam_from_sym * c;
        if x.z <= 1e-3 {
            return;
        }
        let n = rot * ProfilePoint::normal_turned(n_out, cos, sin);
        let (a, b) = (x.x / x.z, x.y / x.z);
        let Some(n_img) = Vector2::new(n.x - a * n.z, n.y - b * n.z).try_normalize(1e-6) else {
            return;
        };
        let uv = view.pinhole.project(&x);
        let Some(e) = view.nearest_edge(&uv) else {
            return;
        };
        let d = uv - e.at;
        if d.norm() > cut_px
            || (e.depth - x.z).abs() > CONTOUR_DEPTH_MM
            || n_img.dot(&e.outward) < 0.5
        {
            return;
        }
        let r = n_img.dot(&d) * x.z / f;
        let jx = Vector3::new(n_img.x, n_img.y, -(n_img.x * a + n_img.y * b));
        let w3 = rot.inverse() * jx;
        let jw = c.coords.cross(&w3);
        let j = Vec5::new(
            w3.x as f64,
            w3.y as f64,
            w3.z as f64,
            jw.x as f64,
            jw.y as f64,
        );
        let w = cauchy(r as f64, cfg.contour_sigma_mm as f64);
        accumulate(h, g, &j, r as f64, w);
        count += 1;
    };
    for p in body.contour_points() {
        match p.crease {
            None => {
                // Where the view ray grazes the surface: n · (p − camera) = 0.
                if p.normal.x.abs() < 1e-3 || lateral < 1e-6 {
                    continue;
                }
                let cpos = (p.normal.x * p.rho + p.normal.y * (p.z - camera_sym.z)) / p.normal.x;
                if cpos.abs() > lateral {
                    continue;
                }
                let delta = (cpos / lateral).acos();
                for phi in [phi0 + delta, phi0 - delta] {
                    add(p, phi, &p.normal);
                }
            }
            Some(nb) => {
                // A rim: one face turned toward the camera, the other away. Each face faces the
                // camera on an arc about φ₀; the rim is a contour on their difference.
                let arc_a = facing_arc(&p.normal, p, &camera_sym, lateral);
                let arc_b = facing_arc(&nb, p, &camera_sym, lateral);
                if arc_a == arc_b {
                    continue;
                }
                let steps =
                    ((std::f32::consts::TAU * p.rho / RIM_STEP_MM).ceil() as usize).clamp(8, 720);
                let step = std::f32::consts::TAU / steps as f32;
                let (sd, cd) = step.sin_cos();
                // Angles relative to φ₀, by a rotation recurrence (no sin/cos per sample).
                let (mut s_rel, mut c_rel) = (0.0f32, 1.0f32);
                for _ in 0..steps {
                    let in_a = c_rel > arc_a;
                    let in_b = c_rel > arc_b;
                    if in_a != in_b {
                        let phi = phi0 + s_rel.atan2(c_rel);
                        let away = if in_a { nb } else { p.normal };
                        add(p, phi, &away);
                    }
                    (c_rel, s_rel) = (c_rel * cd - s_rel * sd, s_rel * cd + c_rel * sd);
                }
            }
        }
    }
    count
}
