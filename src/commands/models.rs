//! Where the models are and how they run, from `--models` and the environment: the one place
//! the CLI reads `KOALA_MODELS` and `KOALA_ONNX_BACKEND`.

use std::path::{Path, PathBuf};

use koala_localize::model::{BACKEND_ENV, RuntimeOptions, native_refusal, runtime_notice};
use koala_localize::{ExtractorOptions, Method};

use crate::cli::ModelArgs;

/// The extractor options of the CLI: `--models`, else `$KOALA_MODELS`, else `./models` when it
/// exists, else the source tree's `models/`; the backend from `KOALA_ONNX_BACKEND`. Prints the
/// one-line notice when a model of a learned method falls back to tract.
pub(super) fn extractor_options(
    args: &ModelArgs,
    method: Method,
    json: bool,
) -> anyhow::Result<ExtractorOptions> {
    let options = configured_extractor(args)?;
    // The native backend runs the shipped models; warn only when one falls back to tract (the
    // files are read for that only when tract is what `auto` falls back to).
    if !json
        && let Some(notice) = runtime_notice(&options.runtime)
        && method
            .model_files()
            .iter()
            .any(|f| native_refusal(&options.models_dir.join(f)).is_ok_and(|why| why.is_some()))
    {
        eprintln!("{notice}");
    }
    Ok(options)
}

/// The extractor options the environment and `--models` configure: the one place koala reads
/// `KOALA_MODELS` ([`models_dir`]) and `KOALA_ONNX_BACKEND`; the libraries take the result.
pub fn configured_extractor(args: &ModelArgs) -> anyhow::Result<ExtractorOptions> {
    let backend = match std::env::var(BACKEND_ENV) {
        Ok(v) => Some(v),
        Err(std::env::VarError::NotPresent) => None,
        Err(std::env::VarError::NotUnicode(v)) => anyhow::bail!("{BACKEND_ENV}: {v:?} is not UTF-8"),
    };
    let runtime = RuntimeOptions::from_backend_name(backend.as_deref())?;
    Ok(ExtractorOptions { models_dir: models_dir(args), runtime, ..ExtractorOptions::default() })
}

/// The models folder: `--models`, else `$KOALA_MODELS`, else `./models` when it exists, else
/// the source tree's `models/`.
pub fn models_dir(args: &ModelArgs) -> PathBuf {
    match &args.models {
        Some(dir) => dir.clone(),
        None => match std::env::var_os(koala_localize::MODELS_DIR_ENV) {
            Some(dir) if !dir.is_empty() => PathBuf::from(dir),
            _ if Path::new("models").is_dir() => PathBuf::from("models"),
            _ => Path::new(env!("CARGO_MANIFEST_DIR")).join("models"),
        },
    }
}
