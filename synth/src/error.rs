//! The one error type of koala-synth.

use std::path::PathBuf;

/// Everything that can go wrong in the simulator and its dataset I/O.
///
/// Each variant carries structured fields, so that callers (the CLI, the scenario loader) can
/// name the file and the field at fault without parsing a message.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A configuration value is out of its valid range or inconsistent with another value.
    #[error("invalid value for `{field}`: {reason}")]
    InvalidParameter {
        /// Dotted path of the field, e.g. `camera.sensor.full_well_e`.
        field: String,
        /// Why the value is refused, with the valid range.
        reason: String,
    },
    /// An I/O error on a named file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder that failed.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A dataset file is truncated, corrupt or inconsistent.
    #[error("{}: {reason}", path.display())]
    Dataset {
        /// The dataset file or folder at fault.
        path: PathBuf,
        /// What is wrong, naming the record, channel or field.
        reason: String,
    },
    /// Encoding or decoding an image failed.
    #[error("image codec: {0}")]
    Image(String),
}

impl SynthError {
    /// Shorthand for [`SynthError::InvalidParameter`].
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidParameter { field: field.into(), reason: reason.into() }
    }

    /// Shorthand for [`SynthError::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), source }
    }

    /// Shorthand for [`SynthError::Dataset`].
    pub fn dataset(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Self::Dataset { path: path.into(), reason: reason.into() }
    }
}

/// Result alias for koala-synth.
pub type Result<T, E = SynthError> = std::result::Result<T, E>;
