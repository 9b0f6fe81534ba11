//! Which backend runs the models: the options, `KOALA_ONNX_BACKEND`, and finding and loading the
//! ONNX Runtime library (crate feature `onnxruntime`) once per process.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use crate::error::{LocalizeError, Result};

/// The environment variable that picks the backend: `auto` (default), `native`, `tract` or
/// `onnxruntime`.
pub const BACKEND_ENV: &str = "KOALA_ONNX_BACKEND";

/// The environment variable that names the ONNX Runtime library file (`libonnxruntime.so.*`).
pub const ORT_DYLIB_ENV: &str = "ORT_DYLIB_PATH";

/// The oldest ONNX Runtime koala accepts (`ort`'s `api-31`).
pub const ORT_MIN_VERSION: &str = "1.31";

/// The pip requirement that installs a suitable ONNX Runtime library.
const ORT_PIP: &str = "pip install onnxruntime==1.31.1";

/// The backend that runs a loaded model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// koala's own loops (pure Rust, always built in) for the graphs they cover: SIM's.
    Native,
    /// tract, pure Rust, always built in.
    Tract,
    /// ONNX Runtime through `ort`, loaded at run time (crate feature `onnxruntime`).
    OnnxRuntime,
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(match self {
            Self::Native => "native",
            Self::Tract => "tract",
            Self::OnnxRuntime => "onnxruntime",
        })
    }
}

/// Which backend to use, as asked for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendChoice {
    /// ONNX Runtime when the crate feature `onnxruntime` is on and a library is found (the
    /// fastest); else the native backend when it runs the graph (SEG's and SIM's do), else
    /// tract (see [`runtime_notice`]).
    #[default]
    Auto,
    /// Always the native backend; an error for a graph it does not run.
    Native,
    /// Always tract.
    Tract,
    /// Always ONNX Runtime; an error when it cannot be used.
    OnnxRuntime,
}

impl fmt::Display for BackendChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(match self {
            Self::Auto => "auto",
            Self::Native => "native",
            Self::Tract => "tract",
            Self::OnnxRuntime => "onnxruntime",
        })
    }
}

impl FromStr for BackendChoice {
    type Err = LocalizeError;

    /// Parses `auto`, `native`, `tract` or `onnxruntime` (any case, surrounding blanks
    /// ignored).
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" => Ok(Self::Auto),
            "native" => Ok(Self::Native),
            "tract" => Ok(Self::Tract),
            "onnxruntime" => Ok(Self::OnnxRuntime),
            _ => Err(LocalizeError::invalid(
                BACKEND_ENV,
                format!("`{s}` is not a backend; use `auto`, `native`, `tract` or `onnxruntime`"),
            )),
        }
    }
}

/// How models are run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct RuntimeOptions {
    /// Which backend. Default [`BackendChoice::Auto`].
    pub backend: BackendChoice,
    /// Intra-op threads of each ONNX Runtime session. Default 1: koala runs many models at once
    /// from rayon threads, and 2 threads per session measured slower than 1 on 2 cores. tract
    /// always runs a model on the calling thread.
    pub intra_threads: usize,
}

impl Default for RuntimeOptions {
    fn default() -> Self {
        Self { backend: BackendChoice::Auto, intra_threads: 1 }
    }
}

impl RuntimeOptions {
    /// The defaults with the backend parsed from a value of `KOALA_ONNX_BACKEND` (`None` or
    /// empty: `auto`), which only the CLI reads. An unknown value is an error.
    pub fn from_backend_name(value: Option<&str>) -> Result<Self> {
        let backend = match value {
            None => BackendChoice::Auto,
            Some(v) if v.trim().is_empty() => BackendChoice::Auto,
            Some(v) => v.parse()?,
        };
        Ok(Self { backend, ..Self::default() })
    }

    pub(crate) fn validate(&self) -> Result<()> {
        if self.intra_threads == 0 {
            return Err(LocalizeError::invalid("intra_threads", "must be at least 1"));
        }
        Ok(())
    }
}

/// The one-line notice to show when [`BackendChoice::Auto`] falls back to tract (the slower
/// backend) for a model the native backend does not run ([`super::native_refusal`]): why, and
/// how to get ONNX Runtime. `None` when ONNX Runtime is used, when a backend was asked for
/// explicitly, or when the options are an error (then [`OnnxModel::load`] says why).
///
/// This may load the ONNX Runtime library (once per process), as loading a model would.
///
/// [`OnnxModel::load`]: super::OnnxModel::load
pub fn runtime_notice(options: &RuntimeOptions) -> Option<String> {
    match select(options) {
        Ok(Selected::Tract { notice }) => notice,
        _ => None,
    }
}

/// The ONNX Runtime library this process uses, if one was loaded (by loading a model on it or
/// by [`runtime_notice`]).
pub fn onnxruntime_library() -> Option<PathBuf> {
    #[cfg(feature = "onnxruntime")]
    if let Some(Ok(rt)) = ORT.get() {
        return Some(rt.library.clone());
    }
    None
}

/// The backend [`select`] picked for a load.
pub(crate) enum Selected {
    /// tract, with the notice when `auto` fell back to it.
    Tract { notice: Option<String> },
    /// ONNX Runtime, initialised.
    #[cfg(feature = "onnxruntime")]
    OnnxRuntime(&'static OrtRuntime),
}

/// Picks the backend for `options`, initialising ONNX Runtime on first use.
pub(crate) fn select(options: &RuntimeOptions) -> Result<Selected> {
    options.validate()?;
    match options.backend {
        BackendChoice::Tract | BackendChoice::Native => Ok(Selected::Tract { notice: None }),
        BackendChoice::Auto => match onnxruntime() {
            #[cfg(feature = "onnxruntime")]
            Ok(rt) => Ok(Selected::OnnxRuntime(rt)),
            Err(why) if why.fatal_in_auto() => Err(LocalizeError::OnnxBackend { reason: why.message() }),
            Err(why) => Ok(Selected::Tract { notice: Some(why.notice()) }),
        },
        BackendChoice::OnnxRuntime => match onnxruntime() {
            #[cfg(feature = "onnxruntime")]
            Ok(rt) => Ok(Selected::OnnxRuntime(rt)),
            Err(why) => Err(LocalizeError::OnnxBackend {
                reason: format!("backend `onnxruntime` asked for, but {}", why.message()),
            }),
        },
    }
}

/// Why ONNX Runtime cannot be used.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Unavailable {
    /// Built without the crate feature `onnxruntime`.
    #[cfg_attr(feature = "onnxruntime", allow(dead_code))]
    FeatureOff,
    /// No library under any of the searched folders.
    #[cfg_attr(not(feature = "onnxruntime"), allow(dead_code))]
    NotFound { tried: Vec<PathBuf> },
    /// `ORT_DYLIB_PATH` names no file.
    #[cfg_attr(not(feature = "onnxruntime"), allow(dead_code))]
    EnvPathMissing { path: PathBuf },
    /// The library was found but does not load (e.g. older than 1.31).
    #[cfg_attr(not(feature = "onnxruntime"), allow(dead_code))]
    LoadFailed { path: PathBuf, reason: String, from_env: bool },
}

impl Unavailable {
    /// Whether `auto` must fail rather than fall back: the user pointed `ORT_DYLIB_PATH` at a
    /// library that cannot be used.
    fn fatal_in_auto(&self) -> bool {
        matches!(self, Self::EnvPathMissing { .. } | Self::LoadFailed { from_env: true, .. })
    }

    fn message(&self) -> String {
        match self {
            Self::FeatureOff => "koala-localize was built without its crate feature `onnxruntime` \
                 (build with `--features koala-localize/onnxruntime`)"
                .to_owned(),
            Self::NotFound { tried } => {
                let tried: Vec<String> = tried.iter().map(|p| p.display().to_string()).collect();
                format!(
                    "no ONNX Runtime library (libonnxruntime.so*) found; {ORT_DYLIB_ENV} is not set and the \
                     folders searched were: {}; `{ORT_PIP}` into a virtual environment there, or set {ORT_DYLIB_ENV}",
                    if tried.is_empty() { "none".to_owned() } else { tried.join(", ") }
                )
            }
            Self::EnvPathMissing { path } => {
                format!("{ORT_DYLIB_ENV} is `{}`, which is not a file", path.display())
            }
            Self::LoadFailed { path, reason, .. } => format!(
                "the ONNX Runtime library {} cannot be used (koala needs ONNX Runtime {ORT_MIN_VERSION} or newer: \
                 `{ORT_PIP}`): {reason}",
                path.display()
            ),
        }
    }

    pub(crate) fn notice(&self) -> String {
        format!(
            "ONNX models the native backend cannot run use tract (pure Rust, several times slower \
             than ONNX Runtime): {}",
            self.message()
        )
    }
}

#[cfg(not(feature = "onnxruntime"))]
fn onnxruntime() -> std::result::Result<std::convert::Infallible, Unavailable> {
    Err(Unavailable::FeatureOff)
}

/// The process's ONNX Runtime: the library and the environment that sessions are built in.
#[cfg(feature = "onnxruntime")]
pub(crate) struct OrtRuntime {
    /// The library file loaded.
    pub library: PathBuf,
    /// The `ort` environment.
    pub env: ort::environment::Environment,
}

#[cfg(feature = "onnxruntime")]
static ORT: std::sync::OnceLock<std::result::Result<OrtRuntime, Unavailable>> = std::sync::OnceLock::new();

/// Finds and loads ONNX Runtime the first time it is asked for; later calls get the same answer
/// (a process loads one library at most).
#[cfg(feature = "onnxruntime")]
fn onnxruntime() -> std::result::Result<&'static OrtRuntime, Unavailable> {
    ORT.get_or_init(|| {
        let (candidates, from_env) = locate_libraries(&SearchRoots::from_process())?;
        let mut failures: Vec<(PathBuf, String)> = Vec::new();
        for path in candidates {
            let loaded = ort::init_from(&path).map_err(|e| e.to_string()).and_then(|builder| {
                builder.with_name("koala").with_telemetry(false).build().map_err(|e| e.to_string())
            });
            match loaded {
                Ok(env) => return Ok(OrtRuntime { library: path, env }),
                Err(reason) => failures.push((path, reason)),
            }
        }
        let (path, mut reason) = failures.remove(0);
        for (other, why) in failures {
            reason.push_str(&format!("; {} cannot be used either: {why}", other.display()));
        }
        Err(Unavailable::LoadFailed { path, reason, from_env })
    })
    .as_ref()
    .map_err(Clone::clone)
}

/// Where to look for the ONNX Runtime library.
#[derive(Clone, Debug, Default)]
#[cfg_attr(not(feature = "onnxruntime"), allow(dead_code))]
pub(crate) struct SearchRoots {
    /// `ORT_DYLIB_PATH`, if set and not empty.
    pub dylib_env: Option<PathBuf>,
    /// Virtual environments, in order: `VIRTUAL_ENV`, `./.venv`, the workspace's `.venv`.
    pub venvs: Vec<PathBuf>,
    /// The home folder (for `~/.local/lib/python3*/site-packages`).
    pub home: Option<PathBuf>,
}

#[cfg_attr(not(feature = "onnxruntime"), allow(dead_code))]
impl SearchRoots {
    /// The roots of this process: its environment, working directory and workspace.
    pub fn from_process() -> Self {
        let non_empty = |key: &str| std::env::var_os(key).filter(|v| !v.is_empty()).map(PathBuf::from);
        let mut venvs = Vec::new();
        venvs.extend(non_empty("VIRTUAL_ENV"));
        if let Ok(cwd) = std::env::current_dir() {
            venvs.push(cwd.join(".venv"));
        }
        venvs.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(".venv"));
        Self { dylib_env: non_empty(ORT_DYLIB_ENV), venvs, home: non_empty("HOME") }
    }
}

/// The `onnxruntime/capi` folders of every `python3*` site-packages under the roots, in search
/// order, without duplicates.
#[cfg_attr(not(feature = "onnxruntime"), allow(dead_code))]
pub(crate) fn capi_folders(roots: &SearchRoots) -> Vec<PathBuf> {
    let mut lib_dirs: Vec<PathBuf> = roots.venvs.iter().map(|v| v.join("lib")).collect();
    lib_dirs.extend(roots.home.iter().map(|h| h.join(".local").join("lib")));
    let mut out: Vec<PathBuf> = Vec::new();
    for lib in lib_dirs {
        let mut pythons: Vec<PathBuf> = match std::fs::read_dir(&lib) {
            Ok(entries) => entries
                .filter_map(|e| e.ok())
                .filter(|e| e.file_name().to_string_lossy().starts_with("python3"))
                .map(|e| e.path())
                .collect(),
            Err(_) => Vec::new(),
        };
        pythons.sort();
        if pythons.is_empty() {
            // Name the folder a pip install would create, so the error shows where we looked.
            pythons.push(lib.join("python3*"));
        }
        for py in pythons {
            let capi = py.join("site-packages").join("onnxruntime").join("capi");
            let key = std::fs::canonicalize(&capi).unwrap_or_else(|_| capi.clone());
            if !out.iter().any(|o| std::fs::canonicalize(o).unwrap_or_else(|_| o.clone()) == key) {
                out.push(capi);
            }
        }
    }
    out
}

/// The ONNX Runtime library in one folder: the highest-named `libonnxruntime.so*` (not the
/// providers' libraries).
#[cfg_attr(not(feature = "onnxruntime"), allow(dead_code))]
pub(crate) fn library_in(folder: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(folder)
        .ok()?
        .filter_map(|e| e.ok())
        .filter(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            name.starts_with("libonnxruntime.so") && e.path().is_file()
        })
        .map(|e| e.path())
        .collect();
    found.sort();
    found.pop()
}

/// The libraries to try, in order (the first that loads is used), and whether they come from
/// `ORT_DYLIB_PATH` (then it is the only one).
#[cfg_attr(not(feature = "onnxruntime"), allow(dead_code))]
pub(crate) fn locate_libraries(
    roots: &SearchRoots,
) -> std::result::Result<(Vec<PathBuf>, bool), Unavailable> {
    if let Some(path) = &roots.dylib_env {
        return if path.is_file() {
            Ok((vec![path.clone()], true))
        } else {
            Err(Unavailable::EnvPathMissing { path: path.clone() })
        };
    }
    let folders = capi_folders(roots);
    let found: Vec<PathBuf> = folders.iter().filter_map(|f| library_in(f)).collect();
    if found.is_empty() { Err(Unavailable::NotFound { tried: folders }) } else { Ok((found, false)) }
}
