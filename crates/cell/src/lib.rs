//! The bin-picking cell, simulated: the paper's re-orientation strategy (its "Bin Picking Test"
//! and activity diagram) in closed loop on the physics, rendering and sensor noise of
//! `opde-synth`.
//!
//! One step: the cell renders the bin, a simulated pose estimator ([`Estimator`]) gives every
//! visible part an initial pose with its error rates, a [`Scorer`] turns each into a belief
//! (opde's distribution and decision, or the estimator's pose as it is for the baseline), and the
//! [`Strategy`] picks one grasp from the beliefs only: **insert** the most certain insertable
//! part, **align** a certain part that is not insertable, or **flip** the most visible part when
//! nothing is certain. The truth only judges: whether a grasp holds, whether an insertion is
//! right, and how a placed part falls.

mod approach;
mod cell;
mod error;
mod estimator;
mod gripper;
mod observation;
mod picture;
mod scorer;
mod spot;
mod strategy;
mod summary;

pub use approach::{Approach, HEADINGS, Obstacles};
pub use cell::{
    Cell, CellConfig, Contender, Episode, Executed, StepRecord, Stop, insertion_correct,
    run_episode, settle_pile,
};
pub use error::CellError;
pub use estimator::Estimator;
pub use gripper::{DepthView, GraspGeometry, Gripper, Insertability, Release, axis_world};
pub use observation::{Detection, Observation, StepResult};
pub use picture::{Panel, write_strip};
pub use scorer::{Belief, Scorer};
pub use spot::HeightMap;
pub use strategy::{
    Action, ActionKind, FollowUp, MAX_RELEASE_TILT_DEG, PLACE_DROP_MM, RECHECK_TWIST_DEG, Strategy,
    StrategyKind, gripper_turn,
};
pub use summary::{Summary, binomial_two_sided};
