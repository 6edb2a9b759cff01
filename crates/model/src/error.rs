use opde_geom::GeomError;
use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    #[error(
        "no scene point lies within {radius_mm:.1} mm of the initial pose's centre ({centre_mm:?} mm): the pose is far from the cloud (wrong pose, wrong camera frame, or a cloud in metres?)"
    )]
    EmptyCrop { centre_mm: [f32; 3], radius_mm: f32 },
    #[error(
        "only {found} scene points lie within {radius_mm:.1} mm of the initial pose's centre; at least {needed} are needed for a distribution"
    )]
    TooFewPoints {
        found: usize,
        needed: usize,
        radius_mm: f32,
    },
    #[error(
        "degenerate crop: only {distinct} distinct points near the initial pose, at least {needed} are needed (copies of one point hold no shape)"
    )]
    DegenerateCrop { distinct: usize, needed: usize },
    #[error("{0}")]
    Geometry(#[from] GeomError),
    #[error("refinement failed: {0}")]
    RefinementFailed(#[from] opde_geom::refine::RefineError),
    /// The certificate's envelope: the part's geometry (the evidence) must favour the end the
    /// distribution makes likelier, as in every case the thresholds were certified on.
    #[error(
        "outside the certificate's envelope: the network reads one end and the crop's geometry favours the other (the part's mesh gives the network's end {margin_nats:.0} nats of log-odds; the thresholds were certified where the two agree): something against the part, such as a neighbour or clutter at its end, may look like its cue"
    )]
    EndsDisagree { margin_nats: f32 },
    #[error("the network produced unusable scores: {0} (damaged weights?)")]
    Numerics(String),
    /// The model config's values (from model.json, run.json or the settings) are out of range
    /// or unknown.
    #[error("invalid model config: {0}")]
    Config(String),
    /// An input that does not fit the model it is given to (the sizes are named): a caller's
    /// mistake, not a bad file.
    #[error("the input does not fit the model: {0}")]
    InputMismatch(String),
    /// The device asked for cannot be had.
    #[error("{0}")]
    Device(String),
    /// A model folder whose files disagree with each other (the message says which).
    #[error("the model folder is damaged: {0}")]
    DamagedModel(String),
    /// A network's scores asked of a model that scores by the geometry alone and has none.
    #[error(
        "this model has no network: it scores by the part's geometry alone (made by `opde onboard --minutes 0`); score it with its evidence, or train a network (`opde onboard --minutes N`)"
    )]
    NoNetwork,
    #[error("invalid training settings: {0}")]
    Training(String),
    /// A dataset file could not be used (the message names it).
    #[error("{0}")]
    Data(String),
    #[error("{path}: {message}")]
    Checkpoint { path: String, message: String },
    #[error(
        "the model was trained for object {model:?} but is used with {given:?} ({what} differ): use the model made for this part, or train one"
    )]
    WrongObject {
        model: String,
        given: String,
        what: &'static str,
    },
}

impl ModelError {
    /// Whether this is an answer about the view, not a failure: the crop holds too few (or only
    /// copies of a few) points, or the refinement found no axis (or none the certificate
    /// covers). A caller scoring many poses abstains on these, with this sentence as the
    /// reason, and stops on the rest.
    pub fn is_no_decision(&self) -> bool {
        matches!(
            self,
            ModelError::EmptyCrop { .. }
                | ModelError::TooFewPoints { .. }
                | ModelError::DegenerateCrop { .. }
                | ModelError::RefinementFailed(_)
                | ModelError::EndsDisagree { .. }
        )
    }

    /// The certificate's envelope gate that refused the pose, when one did (the view does not
    /// pin the axis, the crop does not look like the part, another sensor, or the geometry reads
    /// the other end): what a person needs to read, rather than "refinement failed".
    pub fn envelope_gate(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            ModelError::RefinementFailed(e) if e.is_envelope_gate() => Some(e),
            e @ ModelError::EndsDisagree { .. } => Some(e),
            _ => None,
        }
    }
}

impl From<opde_data::DataError> for ModelError {
    fn from(e: opde_data::DataError) -> Self {
        ModelError::Data(e.to_string())
    }
}
