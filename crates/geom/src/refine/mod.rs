//! Axis refinement: the initial pose's symmetry axis corrected (position and tilt, never the
//! revolution) against the revolution-invariant body of the part and what the view shows of it.
//! DESIGN.md, "Axis refinement".

mod accuracy;
mod body;
mod depth_check;
mod fit;
mod halves;
mod view;

pub use accuracy::{AxisError, ViewClass};
pub use body::{BODY_REACH_MM, CUT_ANGLES, ProfilePoint, RevolutionBody};
pub use depth_check::{
    BEHIND_MM, DepthAgreement, DepthProbe, PAPER_DEPTH_CHECK_MM, SUPPORT_MM, depth_agreement,
};
pub use fit::{
    AxialSlide, AxisFit, CoarseStart, RefineConfig, RefineError, axial_slide, refine_axis,
};
pub use halves::AxisHalves;
pub use view::{EDGE_REACH_PX, EDGE_STEP_MM, EdgePoint, ObservedView, Pinhole};
