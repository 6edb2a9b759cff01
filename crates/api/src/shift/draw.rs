//! The initial poses of each condition of the shift suite, drawn from a case's own seeded stream:
//! the certificate's noise scaled, heavy tails, and decoys that are not on a part as given.

use std::f32::consts::PI;

use opde_geom::nalgebra::{Point3, Translation3, Unit, UnitQuaternion, Vector3};
use opde_geom::{Pose, PoseNoise, SymmetryFrame, random_initial_pose};
use rand::Rng;

use crate::error::{ApiError, Result};

/// Share of heavy-tailed poses and their extra errors (issue 27's strengths).
pub const HEAVY_TAIL_SHARE: f32 = 0.1;
pub const HEAVY_TAIL_MM: (f32, f32) = (3.0, 5.0);
pub const HEAVY_TAIL_DEG: (f32, f32) = (10.0, 30.0);
/// Decoys: the axis turned this far at a true centre.
pub const TURNED_DEG: (f32, f32) = (30.0, 90.0);
/// Decoys: this far beside a part, across the view ray.
pub const BESIDE_MM: (f32, f32) = (15.0, 30.0);
/// Decoys off every part: at least this far (mm) beyond the part's radius from every annotated
/// part's centre.
pub const OFF_PART_MARGIN_MM: f32 = 15.0;

/// A condition of the shift suite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shift {
    /// The certificate's initial-pose noise, every σ times the factor (1 = the certificate's).
    Noise(f32),
    /// The certificate's noise, and for 10 % of the poses an extra 3–5 mm shift or 10–30° tilt.
    HeavyTails,
    /// Decoy: at a part's true centre with the axis turned 30–90°.
    TurnedAxis,
    /// Decoy: a part's pose (with the certificate's noise) moved 15–30 mm across the view ray.
    Beside,
    /// Decoy: at a scene point 15 mm or more beyond every annotated part (the bin's floor or
    /// wall, or a distractor), oriented as a part of the scene is.
    OffPart,
}

impl Shift {
    /// Every named condition of the suite, in table order.
    pub const SUITE: [Shift; 7] = [
        Shift::Noise(1.0),
        Shift::Noise(2.0),
        Shift::Noise(3.0),
        Shift::HeavyTails,
        Shift::TurnedAxis,
        Shift::Beside,
        Shift::OffPart,
    ];

    /// `noise-x2` (any factor 0 < k ≤ 10), `heavy-tails`, `decoy-turned`, `decoy-beside`,
    /// `decoy-off-part`.
    pub fn from_name(name: &str) -> Result<Self> {
        let known = "noise-xK (0 < K ≤ 10), heavy-tails, decoy-turned, decoy-beside, decoy-off-part, or all";
        match name {
            "heavy-tails" => Ok(Shift::HeavyTails),
            "decoy-turned" => Ok(Shift::TurnedAxis),
            "decoy-beside" => Ok(Shift::Beside),
            "decoy-off-part" => Ok(Shift::OffPart),
            _ => match name.strip_prefix("noise-x").map(str::parse::<f32>) {
                Some(Ok(k)) if k > 0.0 && k <= 10.0 => Ok(Shift::Noise(k)),
                _ => Err(ApiError::settings(format!(
                    "--shift {name:?}: expected {known}"
                ))),
            },
        }
    }

    /// A list of names (`all` for the whole suite).
    pub fn parse_list(names: &[String]) -> Result<Vec<Self>> {
        let mut out = Vec::new();
        for n in names {
            if n == "all" {
                out.extend(Self::SUITE);
            } else {
                out.push(Self::from_name(n)?);
            }
        }
        if out.is_empty() {
            return Err(ApiError::settings("--shift needs at least one condition"));
        }
        Ok(out)
    }

    pub fn name(&self) -> String {
        match self {
            Shift::Noise(k) => format!("noise-x{k}"),
            Shift::HeavyTails => "heavy-tails".into(),
            Shift::TurnedAxis => "decoy-turned".into(),
            Shift::Beside => "decoy-beside".into(),
            Shift::OffPart => "decoy-off-part".into(),
        }
    }

    /// Whether the initial pose is not on the part as given: judged against the nearest part.
    pub fn is_decoy(&self) -> bool {
        matches!(self, Shift::TurnedAxis | Shift::Beside | Shift::OffPart)
    }

    /// The condition's strength in words.
    pub fn strength(&self, noise: &PoseNoise) -> String {
        let n = |k: f32| {
            format!(
                "σ {} mm, {}° tilt, {}° twist",
                noise.translation_mm * k,
                noise.tilt_deg * k,
                noise.twist_deg * k
            )
        };
        match self {
            Shift::Noise(k) => format!("the certificate's noise ×{k}: {}", n(*k)),
            Shift::HeavyTails => format!(
                "{}, and {:.0} % of the poses {}–{} mm or {}–{}° more",
                n(1.0),
                HEAVY_TAIL_SHARE * 100.0,
                HEAVY_TAIL_MM.0,
                HEAVY_TAIL_MM.1,
                HEAVY_TAIL_DEG.0,
                HEAVY_TAIL_DEG.1
            ),
            Shift::TurnedAxis => format!(
                "at a true centre, the axis turned {}–{}°",
                TURNED_DEG.0, TURNED_DEG.1
            ),
            Shift::Beside => format!(
                "{}–{} mm beside a part, across the view ray ({})",
                BESIDE_MM.0,
                BESIDE_MM.1,
                n(1.0)
            ),
            Shift::OffPart => format!(
                "at a scene point ≥ {OFF_PART_MARGIN_MM} mm beyond every part, a part's orientation"
            ),
        }
    }
}

/// What a draw may use about the scene: the annotated parts and the scene's points.
pub struct DrawScene<'a> {
    /// Every annotated instance of the part in the image, `cam_from_obj`.
    pub parts: &'a [Pose],
    pub points: &'a [Point3<f32>],
    pub radius_mm: f32,
}

/// A unit vector perpendicular to `v`, at a uniformly random angle about it.
fn perpendicular(v: &Vector3<f32>, rng: &mut impl Rng) -> Vector3<f32> {
    let a = if v.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = v.cross(&a).normalize();
    let w = v.normalize().cross(&u);
    let phi = rng.random::<f32>() * 2.0 * PI;
    u * phi.cos() + w * phi.sin()
}

fn uniform(range: (f32, f32), rng: &mut impl Rng) -> f32 {
    range.0 + (range.1 - range.0) * rng.random::<f32>()
}

/// A unit vector uniformly on the sphere.
fn direction(rng: &mut impl Rng) -> Vector3<f32> {
    let z = 2.0 * rng.random::<f32>() - 1.0;
    let phi = rng.random::<f32>() * 2.0 * PI;
    let r = (1.0 - z * z).max(0.0).sqrt();
    Vector3::new(r * phi.cos(), r * phi.sin(), z)
}

/// `pose` with its symmetry axis tilted by `deg` about a random axis perpendicular to it,
/// about the symmetry frame's origin.
pub fn tilt_axis(pose: &Pose, frame: &SymmetryFrame, deg: f32, rng: &mut impl Rng) -> Pose {
    let sym = pose * frame.obj_from_sym();
    let axis = sym.rotation * Vector3::z();
    let about = Unit::new_normalize(perpendicular(&axis, rng));
    let turn = UnitQuaternion::from_axis_angle(&about, deg.to_radians());
    let origin = sym.translation.vector;
    let turned = Translation3::from(origin) * turn * Translation3::from(-origin) * sym;
    turned * frame.sym_from_obj()
}

/// The initial pose for a case of `shift` whose annotated part is `cam_from_obj_gt`; `None`
/// when an off-part decoy finds no scene point away from every part.
pub fn draw_initial(
    shift: &Shift,
    cam_from_obj_gt: &Pose,
    frame: &SymmetryFrame,
    noise: &PoseNoise,
    scene: &DrawScene,
    rng: &mut impl Rng,
) -> Option<Pose> {
    let scaled = |k: f32| PoseNoise {
        translation_mm: noise.translation_mm * k,
        tilt_deg: noise.tilt_deg * k,
        twist_deg: noise.twist_deg * k,
    };
    Some(match shift {
        Shift::Noise(k) => random_initial_pose(cam_from_obj_gt, frame, &scaled(*k), rng),
        Shift::HeavyTails => {
            let init = random_initial_pose(cam_from_obj_gt, frame, noise, rng);
            if rng.random::<f32>() >= HEAVY_TAIL_SHARE {
                init
            } else if rng.random::<bool>() {
                Translation3::from(direction(rng) * uniform(HEAVY_TAIL_MM, rng)) * init
            } else {
                tilt_axis(&init, frame, uniform(HEAVY_TAIL_DEG, rng), rng)
            }
        }
        Shift::TurnedAxis => {
            let init = random_initial_pose(cam_from_obj_gt, frame, &PoseNoise::NONE, rng);
            tilt_axis(&init, frame, uniform(TURNED_DEG, rng), rng)
        }
        Shift::Beside => {
            let init = random_initial_pose(cam_from_obj_gt, frame, noise, rng);
            let centre = frame.centre_in(&init);
            let across = perpendicular(&centre.coords, rng);
            Translation3::from(across * uniform(BESIDE_MM, rng)) * init
        }
        Shift::OffPart => {
            let reach = scene.radius_mm + OFF_PART_MARGIN_MM;
            let centres: Vec<_> = scene.parts.iter().map(|p| frame.centre_in(p)).collect();
            // A part's orientation, placed with its centre one radius behind a far scene point.
            let init = random_initial_pose(cam_from_obj_gt, frame, &PoseNoise::NONE, rng);
            let mut found = None;
            for _ in 0..200 {
                if scene.points.is_empty() {
                    break;
                }
                let p = scene.points[rng.random_range(0..scene.points.len())];
                let centre = p + p.coords.normalize() * scene.radius_mm;
                if centres.iter().all(|c| (c - centre).norm() >= reach) {
                    found = Some(centre);
                    break;
                }
            }
            let centre = found?;
            let now = frame.centre_in(&init);
            Translation3::from(centre - now) * init
        }
    })
}
