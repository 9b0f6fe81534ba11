//! `koala._koala`, the extension module behind the Python package `koala` (python/py/koala):
//! scenarios, still frames and runs rendered in memory, datasets read back, maps, localization
//! and the paper's metrics, each a thin call into the workspace's crates.
//!
//! The module hands Python plain values: bytes for images and masks (the package turns them
//! into numpy arrays without copying), JSON text for structured results (reports, summaries,
//! scenario fields), tuples for poses. Long calls release the interpreter's lock. Every error
//! is a `koala.KoalaError` carrying the library's message, which names the file and the field.

use pyo3::prelude::*;

mod data;
mod frames;
mod pipeline;
mod scenario;

pyo3::create_exception!(
    _koala,
    KoalaError,
    pyo3::exceptions::PyException,
    "An error from koala: bad input (naming the file and the field), or a failed step."
);

/// Any library error as a [`KoalaError`], with its chain of causes.
pub(crate) fn koala_err(e: impl std::error::Error) -> PyErr {
    let mut message = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let text = s.to_string();
        if !message.contains(&text) {
            message = format!("{message}: {text}");
        }
        source = s.source();
    }
    KoalaError::new_err(message)
}

/// The source tree's `models/`, the last place the models are looked for
/// ([`koala_scenarios::models::models_dir`]).
pub(crate) fn source_models() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

/// `KOALA_NATIVE_SIMD=off` when the module is imported: every AVX2 loop on its baseline copy
/// (the same results), as the CLI reads it.
fn native_simd_off() -> bool {
    koala_localize::baseline_simd_requested(std::env::var(koala_localize::NATIVE_SIMD_ENV).ok().as_deref())
}

/// The instruction set koala's inner loops run with: `"avx2"`, or `"baseline"` on a CPU without
/// AVX2 or with `KOALA_NATIVE_SIMD=off`.
#[pyfunction]
fn native_simd() -> &'static str {
    koala_synth::simd::isa()
}

#[pymodule]
fn _koala(m: &Bound<'_, PyModule>) -> PyResult<()> {
    if native_simd_off() {
        koala_synth::simd::force_baseline(true);
        koala_localize::force_baseline_simd(true);
    }
    m.add("KoalaError", m.py().get_type::<KoalaError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<scenario::Scenario>()?;
    m.add_class::<frames::RunFrames>()?;
    m.add_class::<data::Dataset>()?;
    m.add_class::<data::DatasetFrames>()?;
    m.add_class::<pipeline::Map>()?;
    m.add_class::<pipeline::Localizer>()?;
    m.add_class::<pipeline::Predictions>()?;
    m.add_function(wrap_pyfunction!(native_simd, m)?)?;
    m.add_function(wrap_pyfunction!(scenario::builtins, m)?)?;
    m.add_function(wrap_pyfunction!(frames::render, m)?)?;
    m.add_function(wrap_pyfunction!(pipeline::synthesize, m)?)?;
    m.add_function(wrap_pyfunction!(pipeline::build_map, m)?)?;
    m.add_function(wrap_pyfunction!(pipeline::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(pipeline::run_scenario, m)?)?;
    Ok(())
}
