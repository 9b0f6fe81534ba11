//! The one error type of koala-localize.

/// Everything that can go wrong in the localization framework.
///
/// Each variant carries structured fields, so that callers can name the field or the input at
/// fault without parsing a message.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LocalizeError {
    /// A configuration value is out of its valid range or inconsistent with another value.
    #[error("invalid value for `{field}`: {reason}")]
    InvalidParameter {
        /// Dotted path of the field, e.g. `ransac.residual_threshold_m`.
        field: String,
        /// Why the value is refused, with the valid range.
        reason: String,
    },
    /// An estimator got fewer correspondences than its minimal sample.
    #[error("too few matches: {required} required, {actual} given")]
    TooFewMatches {
        /// The minimum needed.
        required: usize,
        /// How many were given.
        actual: usize,
    },
    /// Inputs that must agree in length or dimension do not.
    #[error("shape mismatch in `{what}`: expected {expected}, got {actual}")]
    ShapeMismatch {
        /// Which input, e.g. `descriptors.len`.
        what: String,
        /// The expected length or dimension.
        expected: usize,
        /// The actual one.
        actual: usize,
    },
    /// A map file cannot be read or written, or its bytes are not a valid map.
    #[error("map file {}: {reason}", path.display())]
    MapFile {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong, e.g. `checksum mismatch` or `truncated: 10 bytes, at least 52 needed`.
        reason: String,
    },
    /// A map file was built with another method than the one asked for.
    #[error("map file {} was built with `{found}`, not `{expected}`", path.display())]
    MethodMismatch {
        /// The file.
        path: std::path::PathBuf,
        /// The method asked for, by name (`Method::name`).
        expected: String,
        /// The method the map was built with, by name.
        found: String,
    },
    /// An ONNX model file cannot be read, is not ONNX, or does not follow the model contract
    /// (docs/onnx-models.md): missing or invalid metadata, input or output names and shapes.
    #[error("model file {}: {reason}", path.display())]
    ModelFile {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong, with what was expected and what was found.
        reason: String,
    },
    /// An ONNX model is valid but not the one asked for: another kind or another name.
    #[error("model file {}: `{field}` is `{found}`, the method needs `{expected}`", path.display())]
    ModelMismatch {
        /// The file.
        path: std::path::PathBuf,
        /// The metadata key that differs, e.g. `koala.name`.
        field: String,
        /// The value asked for.
        expected: String,
        /// The value in the file.
        found: String,
    },
    /// The ONNX backend asked for cannot be used: the crate feature is off, the ONNX Runtime
    /// library is not found or too old.
    #[error("ONNX backend: {reason}")]
    OnnxBackend {
        /// Why, with the paths tried and what to do.
        reason: String,
    },
    /// Running an ONNX model failed.
    #[error("model file {}: inference on {backend} failed: {reason}", path.display())]
    Inference {
        /// The model file.
        path: std::path::PathBuf,
        /// The backend that ran it, `tract` or `onnxruntime`.
        backend: String,
        /// The runtime's message.
        reason: String,
    },
}

impl LocalizeError {
    /// Shorthand for [`LocalizeError::InvalidParameter`].
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidParameter { field: field.into(), reason: reason.into() }
    }

    /// Shorthand for [`LocalizeError::MapFile`].
    pub fn map_file(path: &std::path::Path, reason: impl Into<String>) -> Self {
        Self::MapFile { path: path.to_path_buf(), reason: reason.into() }
    }

    /// Shorthand for [`LocalizeError::ModelFile`].
    pub fn model_file(path: &std::path::Path, reason: impl Into<String>) -> Self {
        Self::ModelFile { path: path.to_path_buf(), reason: reason.into() }
    }

    /// Shorthand for [`LocalizeError::ShapeMismatch`].
    pub fn shape(what: impl Into<String>, expected: usize, actual: usize) -> Self {
        Self::ShapeMismatch { what: what.into(), expected, actual }
    }
}

/// Result alias for koala-localize.
pub type Result<T, E = LocalizeError> = std::result::Result<T, E>;
