use thiserror::Error;

#[derive(Debug, Error)]
pub enum CellError {
    #[error("{what} must be within {range}, got {got}")]
    OutOfRange {
        what: &'static str,
        range: &'static str,
        got: f64,
    },
    #[error(transparent)]
    Synth(#[from] opde_synth::SynthError),
    #[error(transparent)]
    Model(#[from] opde_model::ModelError),
    #[error(transparent)]
    Eval(#[from] opde_eval::EvalError),
    #[error("{}: cannot write the picture: {message}", path.display())]
    Picture {
        path: std::path::PathBuf,
        message: String,
    },
}

/// `Ok` when `v` is finite and within `lo..=hi`.
pub(crate) fn check_range(
    v: f64,
    lo: f64,
    hi: f64,
    what: &'static str,
    range: &'static str,
) -> Result<(), CellError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(CellError::OutOfRange {
            what,
            range,
            got: v,
        })
    }
}
