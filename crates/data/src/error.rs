//! Typed errors for every file opde reads or writes: each names the file and what is wrong.

use std::path::{Path, PathBuf};

use opde_geom::GeomError;
use thiserror::Error;

/// An error about one file.
#[derive(Debug, Error)]
#[error("{}: {kind}", path.display())]
pub struct DataError {
    pub path: PathBuf,
    pub kind: DataErrorKind,
}

#[derive(Debug, Error)]
pub enum DataErrorKind {
    #[error("cannot {action}: {source}")]
    Io {
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("the file ends early: {0} (the file is truncated or its header is wrong)")]
    Truncated(String),
    #[error("malformed {format}: {message}")]
    Malformed {
        format: &'static str,
        message: String,
    },
    #[error("unsupported {format}: {message}")]
    Unsupported {
        format: &'static str,
        message: String,
    },
    #[error("unknown file type {extension:?}: expected one of {expected}")]
    UnknownExtension {
        extension: String,
        expected: &'static str,
    },
    #[error("invalid JSON: {0}")]
    Json(String),
    #[error("{0}")]
    Geometry(#[from] GeomError),
    #[error("{0}")]
    Invalid(String),
}

impl DataError {
    pub fn new(path: impl AsRef<Path>, kind: DataErrorKind) -> Self {
        Self {
            path: path.as_ref().to_path_buf(),
            kind,
        }
    }

    pub(crate) fn io(path: impl AsRef<Path>, action: &'static str, source: std::io::Error) -> Self {
        Self::new(path, DataErrorKind::Io { action, source })
    }

    pub(crate) fn malformed(
        path: impl AsRef<Path>,
        format: &'static str,
        message: impl Into<String>,
    ) -> Self {
        Self::new(
            path,
            DataErrorKind::Malformed {
                format,
                message: message.into(),
            },
        )
    }

    pub(crate) fn unsupported(
        path: impl AsRef<Path>,
        format: &'static str,
        message: impl Into<String>,
    ) -> Self {
        Self::new(
            path,
            DataErrorKind::Unsupported {
                format,
                message: message.into(),
            },
        )
    }

    pub(crate) fn truncated(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Self::new(path, DataErrorKind::Truncated(message.into()))
    }

    pub(crate) fn geometry(path: impl AsRef<Path>, e: GeomError) -> Self {
        Self::new(path, DataErrorKind::Geometry(e))
    }

    pub fn invalid(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Self::new(path, DataErrorKind::Invalid(message.into()))
    }
}

pub type Result<T, E = DataError> = std::result::Result<T, E>;

/// Reads a whole file, naming it in the error.
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| DataError::io(path, "read the file", e))
}

/// Writes a whole file, naming it in the error.
pub(crate) fn write_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|e| DataError::io(path, "write the file", e))
}

/// Parses JSON, naming the file; serde's message says which field is missing and where.
pub(crate) fn parse_json<T: serde::de::DeserializeOwned>(path: &Path, bytes: &[u8]) -> Result<T> {
    serde_json::from_slice(bytes)
        .map_err(|e| DataError::new(path, DataErrorKind::Json(e.to_string())))
}

pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    parse_json(path, &read_bytes(path)?)
}

pub(crate) fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value)
        .map_err(|e| DataError::new(path, DataErrorKind::Json(e.to_string())))?;
    text.push('\n');
    write_bytes(path, text.as_bytes())
}
