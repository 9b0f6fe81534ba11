//! The one error type of koala-scenarios.

use std::path::PathBuf;

/// Errors from loading scenarios and running them.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// No built-in scenario has this name and no such file exists.
    #[error("unknown scenario `{name}`: not a built-in ({known}) and no such file")]
    Unknown {
        /// What was asked for.
        name: String,
        /// The built-in names, comma-separated.
        known: String,
    },
    /// The scenario file could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The scenario file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The TOML does not parse into a scenario: a syntax error, an unknown field or a wrong
    /// type. `message` names the field and the line.
    #[error("{}: {message}", path.display())]
    Parse {
        /// The scenario file (or `builtin:NAME`).
        path: PathBuf,
        /// The parser's message, naming the key and position.
        message: String,
    },
    /// A value is out of range or inconsistent.
    #[error("{}: invalid value for `{field}`: {reason}", path.display())]
    Invalid {
        /// The scenario file (or `builtin:NAME`).
        path: PathBuf,
        /// Dotted path of the field, e.g. `camera.timing.exposure_s`.
        field: String,
        /// Why it is refused.
        reason: String,
    },
    /// An output koala refuses to write: it would replace something that is not koala's own
    /// output of the same kind.
    #[error("{}: {reason}", path.display())]
    Output {
        /// The output path asked for.
        path: PathBuf,
        /// Why it is refused, and the way out.
        reason: String,
    },
    /// A run's frames cannot be used as asked: `origin` is the dataset, or the scenario and
    /// run rendered in memory.
    #[error("{}: {reason}", origin.display())]
    Run {
        /// The dataset path, or `scenario `NAME`, run `RUN``.
        origin: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// An option of a command (or of the library call behind it) is out of range, names
    /// something that does not exist, or cannot be honoured.
    #[error("{option}: {reason}")]
    Option {
        /// The option as the user gives it: `--runs`, `--jobs`, `seg export `every``.
        option: String,
        /// Why it is refused, and the way out where there is one.
        reason: String,
    },
    /// The inputs, each valid alone, cannot be used together or hold too little to work on.
    #[error("{input}: {reason}")]
    Input {
        /// What is at fault: `predictions`, `maps`, `scenario `NAME``, `sim export`.
        input: String,
        /// What is wrong.
        reason: String,
    },
    /// A file koala writes cannot be made as asked.
    #[error("{}: {reason}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A bench (`koala bench`, `koala bench knn`) cannot run as asked: the option or what is
    /// missing is named.
    #[error("{0}")]
    Bench(String),
    /// An error from the localization framework, with what was being done.
    #[error("{context}: {source}")]
    Localize {
        /// The stage or file, e.g. `map` or `MAP.koalamap`.
        context: String,
        /// The underlying error.
        source: koala_localize::LocalizeError,
    },
    /// An error from the simulator or the dataset I/O.
    #[error(transparent)]
    Synth(#[from] koala_synth::SynthError),
}

impl ScenarioError {
    /// [`ScenarioError::Option`].
    pub(crate) fn option(option: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Option { option: option.into(), reason: reason.into() }
    }

    /// [`ScenarioError::Input`].
    pub(crate) fn input(input: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Input { input: input.into(), reason: reason.into() }
    }
}

/// Result alias for koala-scenarios.
pub type Result<T, E = ScenarioError> = std::result::Result<T, E>;
