use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum EvalError {
    #[error("a distribution over this grid needs {expected} values, got {got}")]
    WrongLength { expected: usize, got: usize },
    #[error(
        "value {index} is {value}: probabilities and logits must be finite (and probabilities ≥ 0)"
    )]
    BadValue { index: usize, value: f32 },
    #[error("the probabilities sum to {sum}, not 1")]
    NotNormalised { sum: f32 },
    #[error("{what} must be within {range}, got {got}")]
    OutOfRange {
        what: &'static str,
        range: &'static str,
        got: f32,
    },
    #[error(
        "unknown policy {0:?}: expected reflection, pose, task:N, ends-alike, N-fold or N-fold+reflection (e.g. 4-fold)"
    )]
    UnknownPolicy(String),
    /// The ends-alike rule without the part's flip twin.
    #[error(
        "the ends-alike rule needs the part's flip twin, and this part has none: its ends differ (`opde object` says by how much), or its spec predates the flip test (remake it with `opde object`)"
    )]
    NoTwin,
    #[error("{0}")]
    Invalid(String),
    #[error("n-fold needs n ≥ 1 dividing the {revolutions} revolution bins evenly, got n = {n}")]
    BadFold { n: u32, revolutions: u32 },
}
