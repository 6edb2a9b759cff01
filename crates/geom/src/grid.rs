//! The candidate grid `S(r, a) = Ry(r·180°) · Rz(a)` in the symmetry frame, and the ground-truth
//! bin of a pose relative to an initial pose (DESIGN.md § Conventions).

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::pose::{Pose, twist_about_z};
use crate::{GeomError, SymmetryFrame};

/// One cell of the grid: reflection `r ∈ {0, 1}` and revolution index `a ∈ 0..revolutions`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Bin {
    pub reflection: u8,
    pub revolution: u32,
}

/// 2 reflections × `revolutions` revolutions at `step_deg` degrees; bin index `r·revolutions + a`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CandidateGrid {
    step_deg: f32,
    revolutions: u32,
}

impl Default for CandidateGrid {
    /// 1° steps, 720 bins, as in the paper.
    fn default() -> Self {
        Self {
            step_deg: 1.0,
            revolutions: 360,
        }
    }
}

/// The finest revolution step a grid may have: 3,600 revolutions, 7,200 bins (a finer one is a
/// damaged config, and would ask for billions of candidates).
pub const MIN_GRID_STEP_DEG: f32 = 0.1;

impl CandidateGrid {
    /// A grid with the given revolution step; 360 / step must be a whole number.
    pub fn new(step_deg: f32) -> Result<Self, GeomError> {
        if !(step_deg.is_finite() && step_deg > 0.0 && step_deg <= 360.0) {
            return Err(GeomError::BadGridStep { step_deg });
        }
        if step_deg < MIN_GRID_STEP_DEG {
            return Err(GeomError::GridTooFine { step_deg });
        }
        let n = 360.0 / step_deg;
        let revolutions = n.round();
        if (n - revolutions).abs() > 1e-4 {
            return Err(GeomError::BadGridStep { step_deg });
        }
        Ok(Self {
            step_deg,
            revolutions: revolutions as u32,
        })
    }

    pub fn step_deg(&self) -> f32 {
        self.step_deg
    }

    pub fn revolutions(&self) -> u32 {
        self.revolutions
    }

    /// Total number of bins, `2 · revolutions`.
    pub fn len(&self) -> usize {
        2 * self.revolutions as usize
    }

    pub fn is_empty(&self) -> bool {
        false
    }

    pub fn index(&self, bin: Bin) -> usize {
        bin.reflection as usize * self.revolutions as usize + bin.revolution as usize
    }

    /// The bin at a flat index; `None` past the end.
    pub fn bin(&self, index: usize) -> Option<Bin> {
        (index < self.len()).then(|| Bin {
            reflection: (index / self.revolutions as usize) as u8,
            revolution: (index % self.revolutions as usize) as u32,
        })
    }

    /// Iterates over all bins in index order.
    pub fn bins(&self) -> impl Iterator<Item = Bin> + '_ {
        (0..self.len()).map(|i| self.bin(i).expect("index within grid"))
    }

    /// The revolution angle of a bin in degrees.
    pub fn revolution_deg(&self, bin: Bin) -> f32 {
        bin.revolution as f32 * self.step_deg
    }

    /// `S(r, a) = Ry(r·180°) · Rz(a)`, a rotation of the symmetry frame.
    pub fn sym_rotation(&self, bin: Bin) -> UnitQuaternion<f32> {
        let flip = UnitQuaternion::from_axis_angle(
            &Vector3::y_axis(),
            bin.reflection as f32 * std::f32::consts::PI,
        );
        let twist = UnitQuaternion::from_axis_angle(
            &Vector3::z_axis(),
            self.revolution_deg(bin).to_radians(),
        );
        flip * twist
    }

    /// The candidate pose `cam_from_obj_init · obj_from_sym · S(r, a) · sym_from_obj`.
    pub fn candidate(&self, cam_from_obj_init: &Pose, frame: &SymmetryFrame, bin: Bin) -> Pose {
        let obj_from_sym = frame.obj_from_sym();
        let s = Isometry3::from_parts(Default::default(), self.sym_rotation(bin));
        cam_from_obj_init * obj_from_sym * s * obj_from_sym.inverse()
    }

    /// The ground-truth bin of `cam_from_obj_gt` seen from `cam_from_obj_init`.
    ///
    /// With `D = sym_from_obj · cam_from_obj_init⁻¹ · cam_from_obj_gt · obj_from_sym`, `r = 1` iff
    /// `(D·e_z)·e_z < 0`, and `a` is the twist about z of `Ry(180°)^(−r) · D`, rounded to the
    /// nearest bin (wrapping at 360°). Tilt noise lands in the swing and is ignored.
    pub fn ground_truth_bin(
        &self,
        cam_from_obj_init: &Pose,
        cam_from_obj_gt: &Pose,
        frame: &SymmetryFrame,
    ) -> Bin {
        let (reflection, twist_deg) =
            self.ground_truth_twist(cam_from_obj_init, cam_from_obj_gt, frame);
        self.nearest_bin(reflection, twist_deg)
    }

    /// The bin of `reflection` nearest a revolution of `twist_deg` (wrapping at 360°).
    pub fn nearest_bin(&self, reflection: u8, twist_deg: f32) -> Bin {
        let n = self.revolutions as i64;
        let a = ((twist_deg / self.step_deg).round() as i64).rem_euclid(n);
        Bin {
            reflection,
            revolution: a as u32,
        }
    }

    /// The true reflection and revolution of `cam_from_obj_gt` seen from `cam_from_obj_init`,
    /// the revolution in degrees before it is rounded to a bin ([`Self::ground_truth_bin`]).
    pub fn ground_truth_twist(
        &self,
        cam_from_obj_init: &Pose,
        cam_from_obj_gt: &Pose,
        frame: &SymmetryFrame,
    ) -> (u8, f32) {
        let obj_from_sym = frame.obj_from_sym();
        let d =
            obj_from_sym.inverse() * cam_from_obj_init.inverse() * cam_from_obj_gt * obj_from_sym;
        let reflection = u8::from((d.rotation * Vector3::z()).z < 0.0);
        let unflip = UnitQuaternion::from_axis_angle(
            &Vector3::y_axis(),
            -(reflection as f32) * std::f32::consts::PI,
        );
        (
            reflection,
            twist_about_z(&(unflip * d.rotation)).to_degrees(),
        )
    }
}
