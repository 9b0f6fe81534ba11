//! Where the models are and how they run, from `--models` and the environment: the one place
//! the CLI reads `KOALA_MODELS` and `KOALA_ONNX_BACKEND`.

use std::path::{Path, PathBuf};

use koala_localize::model::{native_refusal, runtime_notice};
use koala_localize::{ExtractorOptions, Method};
use koala_scenarios::models::ModelsEnv;

use crate::cli::ModelArgs;

/// The extractor options of the CLI: `--models`, else `$KOALA_MODELS`, else `./models` when it
/// exists, else the source tree's `models/`; the backend from `KOALA_ONNX_BACKEND`. Prints the
/// one-line notice when a model of a learned method falls back to tract.
pub(super) fn extractor_options(
    args: &ModelArgs,
    method: Method,
    json: bool,
) -> anyhow::Result<ExtractorOptions> {
    methods_extractor_options(args, &[method], json)
}

/// [`extractor_options`] for a run of several methods: the notice is printed once when any
/// of them falls back to tract.
pub(super) fn methods_extractor_options(
    args: &ModelArgs,
    methods: &[Method],
    json: bool,
) -> anyhow::Result<ExtractorOptions> {
    let options = configured_extractor(args)?;
    // The native backend runs the shipped models; warn only when one falls back to tract (the
    // files are read for that only when tract is what `auto` falls back to).
    if !json
        && let Some(notice) = runtime_notice(&options.runtime)
        && methods
            .iter()
            .flat_map(|m| m.model_files())
            .any(|f| native_refusal(&options.models_dir.join(f)).is_ok_and(|why| why.is_some()))
    {
        eprintln!("{notice}");
    }
    Ok(options)
}

/// The extractor options `--models` and the environment configure: the one place the CLI
/// reads `KOALA_MODELS` and `KOALA_ONNX_BACKEND`, under the rule of
/// [`koala_scenarios::models::extractor_options`] (shared with the Python package).
pub fn configured_extractor(args: &ModelArgs) -> anyhow::Result<ExtractorOptions> {
    let (models_var, backend_var) = ModelsEnv::NAMES;
    let env = ModelsEnv { models_dir: std::env::var_os(models_var), backend: std::env::var_os(backend_var) };
    Ok(koala_scenarios::models::extractor_options(args.models.as_deref(), &env, &source_models())?)
}

/// The source tree's `models/`, the last place looked.
fn source_models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models")
}
