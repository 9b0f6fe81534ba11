//! Where the models are and how they run, from an explicit folder and the values of
//! `KOALA_MODELS` and `KOALA_ONNX_BACKEND`, which the front ends (the CLI and the Python
//! package) read and pass in: one rule for both, and no library reads the environment.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use koala_localize::model::{BACKEND_ENV, RuntimeOptions};
use koala_localize::{ExtractorOptions, MODELS_DIR_ENV};

use crate::error::{Result, ScenarioError};

/// The values of the environment variables that configure the models, as a front end read
/// them (`std::env::var_os`).
#[derive(Clone, Debug, Default)]
pub struct ModelsEnv {
    /// `KOALA_MODELS`: a models folder.
    pub models_dir: Option<OsString>,
    /// `KOALA_ONNX_BACKEND`: `auto`, `onnxruntime`, `native` or `tract`.
    pub backend: Option<OsString>,
}

impl ModelsEnv {
    /// The names of the variables, for a front end to read: `(KOALA_MODELS, KOALA_ONNX_BACKEND)`.
    pub const NAMES: (&'static str, &'static str) = (MODELS_DIR_ENV, BACKEND_ENV);
}

/// The models folder: `models` when given, else `KOALA_MODELS` when set and not empty, else
/// `./models` when it exists, else `source_tree` (the front end's `models/` in the source tree
/// it was built from).
pub fn models_dir(models: Option<&Path>, env: &ModelsEnv, source_tree: &Path) -> PathBuf {
    match (models, &env.models_dir) {
        (Some(dir), _) => dir.to_path_buf(),
        (None, Some(dir)) if !dir.is_empty() => PathBuf::from(dir),
        _ if Path::new("models").is_dir() => PathBuf::from("models"),
        _ => source_tree.to_path_buf(),
    }
}

/// The extractor options: the folder of [`models_dir`], the backend named by
/// `KOALA_ONNX_BACKEND` (`auto` when unset or empty).
pub fn extractor_options(
    models: Option<&Path>,
    env: &ModelsEnv,
    source_tree: &Path,
) -> Result<ExtractorOptions> {
    let backend = match &env.backend {
        None => None,
        Some(v) => Some(
            v.to_str().ok_or_else(|| ScenarioError::option(BACKEND_ENV, format!("{v:?} is not UTF-8")))?,
        ),
    };
    let runtime = RuntimeOptions::from_backend_name(backend)
        .map_err(|source| ScenarioError::Localize { context: BACKEND_ENV.to_owned(), source })?;
    Ok(ExtractorOptions {
        models_dir: models_dir(models, env, source_tree),
        runtime,
        ..ExtractorOptions::default()
    })
}
