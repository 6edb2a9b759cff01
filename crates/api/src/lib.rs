//! opde as a library: what a Rust program, the `opde` command line, the Python package and the
//! service all call. Load a model folder ([`Model`]), make a [`Scene`] from points or a depth
//! image (checked for units and shape, indexed once), predict many initial poses against it in
//! one call ([`Model::predict`]) and read each result's distribution, decision and reason for any
//! abstention; evaluate a split ([`evaluate()`]), calibrate and certify ([`calibrate()`]), train
//! for a budget ([`train()`]) and onboard a part stage by stage ([`Onboard`]), each with typed
//! settings and a typed result.
//!
//! ```no_run
//! use opde_api::{Model, RuleChoice, Scene};
//! # fn main() -> Result<(), opde_api::ApiError> {
//! let model = Model::load_cpu("models/object-2".as_ref())?;
//! let scene = Scene::from_points(&[[0.0, 0.0, 500.0], [10.0, 0.0, 500.0]], None)?;
//! let rule = model.rule(&RuleChoice::default())?;
//! let poses = [opde_geom::Pose::translation(0.0, 0.0, 500.0)];
//! for r in model.predict(&scene, &poses, &rule, 0)? {
//!     match &r.scored {
//!         Ok(s) => println!("{:?}, reflection masses {:?}", s.outcome.action(), s.reflection_mass()),
//!         Err(no) => println!("no decision: {}", no.reason),
//!     }
//! }
//! # Ok(()) }
//! ```

pub mod bench;
pub mod calibrate;
pub mod cell;
pub mod demo;
mod error;
pub mod evaluate;
pub mod geometry_model;
pub mod info;
mod model;
pub mod object;
pub mod onboard;
pub mod report;
pub mod sample_bin;
pub mod scene;
pub mod shift;
pub mod train;

pub use calibrate::{CalibrateSettings, CalibrationRun, calibrate};
pub use error::{ApiError, Result, one_line};
pub use evaluate::{EvalReport, EvalSettings, evaluate};
pub use model::{Model, NoDecision, PoseResult, RuleChoice, Scored, TableNote};
pub use onboard::{Onboard, OnboardSettings, Stage};
pub use report::PredictReport;
pub use scene::{Scene, SceneError};
pub use train::{TrainEvent, TrainSettings, TrainSummary, train};
