//! The axes the candidates revolve about, one per reflection half, and the ground-truth bin
//! measured from them (DESIGN.md, "Axis refinement": half r's candidates revolve about its
//! refined pose `T_r`; labels come from the one ground-truth function with `T_init` replaced
//! by the refined pose of the true half).

use nalgebra::{Isometry3, UnitQuaternion, Vector3};

use super::body::RevolutionBody;
use super::fit::{AxisFit, RefineConfig, RefineError, refine_axis};
use super::view::ObservedView;
use crate::{Bin, CandidateGrid, Pose, SymmetryFrame};

fn flip() -> UnitQuaternion<f32> {
    UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f32::consts::PI)
}

/// `cam_from_sym` of each reflection half: candidate `(r, a)` is `cam_from_sym[r] · Rz(a)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisHalves {
    pub cam_from_sym: [Pose; 2],
}

impl AxisHalves {
    /// The initial pose's own halves: `T_init · obj_from_sym · Ry(r·180°)` (no refinement).
    pub fn unrefined(cam_from_obj_init: &Pose, frame: &SymmetryFrame) -> Self {
        let s = cam_from_obj_init * frame.obj_from_sym();
        Self {
            cam_from_sym: [s, s * Isometry3::from_parts(Default::default(), flip())],
        }
    }

    /// Both halves refined against `body` (one fit when the body is flip-symmetric: the other
    /// half is the same axis turned end for end; the same when one half's fit fails). An error
    /// only when no half can be fitted. Returns the fits that succeeded.
    pub fn refined(
        view: &ObservedView,
        body: &RevolutionBody,
        flip_symmetric: bool,
        cam_from_obj_init: &Pose,
        frame: &SymmetryFrame,
        cfg: &RefineConfig,
    ) -> Result<(Self, Vec<AxisFit>), RefineError> {
        let init = Self::unrefined(cam_from_obj_init, frame);
        let flip = Isometry3::from_parts(Default::default(), flip());
        let fit = |r: usize| refine_axis(view, body, &init.cam_from_sym[r], cfg);
        if flip_symmetric {
            let first = fit(0)?;
            let halves = [first.cam_from_sym, first.cam_from_sym * flip];
            return Ok((
                Self {
                    cam_from_sym: halves,
                },
                vec![first],
            ));
        }
        // The two fits are independent: side by side where a second thread is free.
        let (first, second) = rayon::join(|| fit(0), || fit(1));
        // A half whose body the view supports better beyond the limits along the axis than
        // the other half's body at its fit says the pose is not on this part as given,
        // whichever end is which. (A wrong end's body slid to where its larger end meets the
        // part's is supported less than the right end's, and only costs that half.)
        let support = |r: &Result<AxisFit, RefineError>| r.as_ref().map_or(0, |f| f.support);
        for (r, other) in [(&first, &second), (&second, &first)] {
            if let Err(e @ RefineError::Slid { support: s, .. }) = r
                && *s > support(other)
            {
                return Err(e.clone());
            }
        }
        // The axis is one line whichever end is which: when one half's body cannot be fitted
        // (the wrong end's body often fits poorly — itself evidence against that reflection),
        // it revolves about the other half's refined axis turned end for end.
        match (first, second) {
            (Ok(a), Ok(b)) => Ok((
                Self {
                    cam_from_sym: [a.cam_from_sym, b.cam_from_sym],
                },
                vec![a, b],
            )),
            (Ok(a), Err(_)) => Ok((
                Self {
                    cam_from_sym: [a.cam_from_sym, a.cam_from_sym * flip],
                },
                vec![a],
            )),
            (Err(_), Ok(b)) => Ok((
                Self {
                    cam_from_sym: [b.cam_from_sym * flip, b.cam_from_sym],
                },
                vec![b],
            )),
            (Err(e), Err(_)) => Err(e),
        }
    }

    /// The candidate pose of `bin` as `cam_from_sym`.
    pub fn candidate(&self, grid: &CandidateGrid, bin: Bin) -> Pose {
        let twist = UnitQuaternion::from_axis_angle(
            &Vector3::z_axis(),
            grid.revolution_deg(bin).to_radians(),
        );
        self.cam_from_sym[bin.reflection as usize]
            * Isometry3::from_parts(Default::default(), twist)
    }

    /// The ground-truth bin: the true half from the unrefined geometry (a refinement tilts by
    /// degrees, never by the 180° between halves), then `ground_truth_bin` with the initial pose
    /// replaced by that half's refined pose, expressed as the pose whose half it is.
    pub fn ground_truth_bin(
        &self,
        grid: &CandidateGrid,
        cam_from_obj_gt: &Pose,
        frame: &SymmetryFrame,
    ) -> Bin {
        let (reflection, twist_deg) = self.ground_truth_twist(grid, cam_from_obj_gt, frame);
        grid.nearest_bin(reflection, twist_deg)
    }

    /// The true reflection and revolution (degrees, not rounded to a bin) about these halves,
    /// as [`Self::ground_truth_bin`] finds them.
    pub fn ground_truth_twist(
        &self,
        grid: &CandidateGrid,
        cam_from_obj_gt: &Pose,
        frame: &SymmetryFrame,
    ) -> (u8, f32) {
        let half = grid
            .ground_truth_bin(&self.base(0, frame), cam_from_obj_gt, frame)
            .reflection as usize;
        grid.ground_truth_twist(&self.base(half, frame), cam_from_obj_gt, frame)
    }

    /// Half `r` expressed as the pose whose half it is.
    fn base(&self, r: usize, frame: &SymmetryFrame) -> Pose {
        let unflip = if r == 1 {
            Isometry3::from_parts(Default::default(), flip().inverse())
        } else {
            Pose::identity()
        };
        self.cam_from_sym[r] * unflip * frame.sym_from_obj()
    }
}
