//! The API's error: which input was wrong, typed so a caller can match on it.

use opde_data::DataError;
use opde_eval::EvalError;
use opde_geom::GeomError;
use opde_model::ModelError;
use thiserror::Error;

use crate::scene::SceneError;

#[derive(Debug, Error)]
pub enum ApiError {
    /// The scene cannot be judged (units, a degenerate cloud).
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// A file could not be read or holds bad data (the message names it).
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Eval(#[from] EvalError),
    #[error(transparent)]
    Geometry(#[from] GeomError),
    #[error(transparent)]
    Synth(#[from] opde_synth::SynthError),
    #[error(transparent)]
    Plot(#[from] opde_eval::PlotError),
    /// The simulated cell failed (`at` names the strategy and bin, or the picture).
    #[error("{at}: {source}")]
    Cell {
        at: String,
        #[source]
        source: opde_cell::CellError,
    },
    /// A setting out of its range, or settings that do not fit together (the message names the
    /// setting and what it accepts).
    #[error("{0}")]
    Settings(String),
    /// A poses input for another part than the model's.
    #[error(
        "a pose is for obj_id {given} but the model is for obj_id {model}: keep only this part's poses or use its model"
    )]
    WrongPart { given: u32, model: u32 },
    /// The caller cancelled the work (a service's client disconnected).
    #[error("cancelled: the client went away")]
    Cancelled,
    /// Writing an output failed.
    #[error("{path}: cannot write: {message}")]
    Write { path: String, message: String },
}

impl ApiError {
    pub(crate) fn settings(message: impl Into<String>) -> Self {
        Self::Settings(message.into())
    }

    pub(crate) fn write(path: &std::path::Path, e: impl std::fmt::Display) -> Self {
        Self::Write {
            path: path.display().to_string(),
            message: e.to_string(),
        }
    }
}

pub type Result<T, E = ApiError> = std::result::Result<T, E>;

/// An error and its causes in one line, outermost first, leaving out a cause the message before
/// it already quotes: how every shell (the service, the Python package) words a refusal.
pub fn one_line(e: &dyn std::error::Error) -> String {
    let mut line = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !line.contains(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
        cause = c.source();
    }
    line
}
