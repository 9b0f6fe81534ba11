//! ONNX models: the SEG (segmentation) and SIM (patch descriptor) networks of
//! docs/onnx-models.md, loaded and checked against that contract, and run on tract (pure Rust,
//! the default) or ONNX Runtime (crate feature `onnxruntime`, loaded at run time).
//!
//! This is the only module of the workspace that knows an ONNX runtime; everything else uses
//! [`OnnxModel`]. The main types:
//!
//! - [`OnnxModel`]: a loaded, checked model; [`OnnxModel::segment_logits`] and
//!   [`OnnxModel::describe_patches`] run it. It is `Send + Sync`: many rayon threads may run
//!   one model at once.
//! - [`ModelInfo`]: what the file says about itself (`koala.*` metadata) and its SHA-256.
//! - [`RuntimeOptions`]: which backend ([`BackendChoice`], `KOALA_ONNX_BACKEND`) and how many
//!   threads. [`runtime_notice`] is the line to show when `auto` falls back to tract.
//!
//! Finding ONNX Runtime (feature on): `ORT_DYLIB_PATH` when set (an error if it names no file);
//! otherwise the first `libonnxruntime.so*` under `lib/python3*/site-packages/onnxruntime/capi/`
//! of `$VIRTUAL_ENV`, `./.venv`, the workspace's `.venv`, then `~/.local`. The library is loaded
//! once per process and must be ONNX Runtime 1.31 or newer.

mod info;
pub(crate) mod native;
#[cfg(feature = "onnxruntime")]
mod ort_backend;
mod runtime;
mod tract_backend;

#[cfg(test)]
mod tests;

use std::fmt;
use std::path::Path;

use sha2::{Digest, Sha256};
use tract_onnx::prelude::Framework;

pub use info::{CONTRACT_FORMAT, ModelInfo, ModelKind, PatchInput, PatchRotation, SEG_CLASSES};
pub use runtime::{
    BACKEND_ENV, Backend, BackendChoice, ORT_DYLIB_ENV, ORT_MIN_VERSION, RuntimeOptions, onnxruntime_library,
    runtime_notice,
};

pub use native::native_isa;

use crate::error::{LocalizeError, Result};
use info::Layout;
use runtime::Selected;

/// Frame height a SEG model with a symbolic input size runs at: koala's corrected frames.
pub const SEG_FRAME_HEIGHT_PX: usize = 480;
/// Frame width a SEG model with a symbolic input size runs at.
pub const SEG_FRAME_WIDTH_PX: usize = 632;

/// Most patches ONNX Runtime runs in one inference of a SIM model with a symbolic batch; larger
/// calls are split (bounds memory: 256 mask patches of 64 x 64 are 16 MiB).
pub const MAX_SIM_BATCH: usize = 256;

/// Which model a caller needs: checked against the file's metadata at load.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ModelRequest {
    /// The kind, `koala.kind`.
    pub kind: ModelKind,
    /// The expected `koala.name`, e.g. `sim-3`; `None` accepts any name.
    pub name: Option<String>,
}

impl ModelRequest {
    /// A request for `kind` with an expected name (`None`: any).
    pub fn new(kind: ModelKind, name: Option<&str>) -> Self {
        Self { kind, name: name.map(str::to_owned) }
    }
}

/// Reads a model file's metadata and checks it, and its input and output names and shapes,
/// against the contract, without preparing it on a backend: for listing models. The errors are
/// those of [`OnnxModel::load`] that concern the file.
pub fn read_info(path: &Path) -> Result<ModelInfo> {
    let (_, proto, info) = read_model(path)?;
    let graph = proto.graph.as_ref().ok_or_else(|| LocalizeError::model_file(path, "no graph"))?;
    info::check_layout(path, graph, &info)?;
    Ok(info)
}

/// Whether the native backend runs the model at `path` ([`BackendChoice::Auto`] then does):
/// `Ok(None)` when it does, `Ok(Some(why))` when it does not (`auto` then uses ONNX Runtime or
/// tract). The errors are those of [`read_info`].
pub fn native_refusal(path: &Path) -> Result<Option<String>> {
    let (_, proto, info) = read_model(path)?;
    let graph = proto.graph.as_ref().ok_or_else(|| LocalizeError::model_file(path, "no graph"))?;
    let input = match info::check_layout(path, graph, &info)? {
        Layout::Seg { height, width } => {
            [3, height.unwrap_or(SEG_FRAME_HEIGHT_PX), width.unwrap_or(SEG_FRAME_WIDTH_PX)]
        }
        Layout::Sim { channels, patch, .. } => [channels, patch, patch],
    };
    Ok(native::NativeEngine::new(&proto, input).err().map(|native::Unsupported(why)| why))
}

/// The file's bytes, its decoded protobuf and its checked metadata.
fn read_model(path: &Path) -> Result<(Vec<u8>, tract_onnx::pb::ModelProto, ModelInfo)> {
    let bytes = std::fs::read(path)
        .map_err(|e| LocalizeError::model_file(path, format!("cannot read the file: {e}")))?;
    let proto = tract_onnx::onnx()
        .proto_model_for_read(&mut bytes.as_slice())
        .map_err(|e| LocalizeError::model_file(path, format!("not an ONNX model: {e:#}")))?;
    if proto.graph.is_none() || proto.ir_version <= 0 {
        return Err(LocalizeError::model_file(path, "not an ONNX model: no graph or no IR version"));
    }
    let sha256 = Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect();
    let props: Vec<(String, String)> =
        proto.metadata_props.iter().map(|e| (e.key.clone(), e.value.clone())).collect();
    let info = ModelInfo::from_metadata(path, sha256, &props)?;
    Ok((bytes, proto, info))
}

/// tract's batch for SIM files with a symbolic batch. tract runs a fully known shape faster
/// than a symbolic N: on sim-tiny, 2 busy cores, 0.15-0.23 ms/patch on plans for 1, 4 or 16
/// patches against 0.31-0.39 ms/patch with a symbolic N, at any batch.
const TRACT_SIM_BATCH: usize = 16;

enum Engine {
    /// koala's own loops (SIM graphs).
    Native(native::NativeEngine),
    /// tract with one plan: SEG, or SIM whose file fixes the batch.
    Tract(tract_backend::TractEngine),
    /// tract for a SIM with a symbolic batch: a plan for [`TRACT_SIM_BATCH`] patches and one
    /// for a single patch (the rest of a call).
    TractSim { full: tract_backend::TractEngine, single: tract_backend::TractEngine },
    #[cfg(feature = "onnxruntime")]
    OnnxRuntime(ort_backend::OrtEngine),
}

/// A loaded ONNX model that follows the contract, ready to run on one backend.
pub struct OnnxModel {
    info: ModelInfo,
    layout: Layout,
    /// (H, W) a SEG model runs at.
    seg_size: (usize, usize),
    engine: Engine,
}

impl fmt::Debug for OnnxModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("OnnxModel").field("info", &self.info).field("backend", &self.backend()).finish()
    }
}

impl OnnxModel {
    /// Loads `path`, checks it against the contract and `request`, and prepares it on the backend
    /// `options` select.
    ///
    /// Errors ([`LocalizeError::ModelFile`] unless said otherwise), each naming the file: it
    /// cannot be read or is not ONNX; `koala.*` metadata missing or invalid; another kind or name
    /// than asked ([`LocalizeError::ModelMismatch`]); input or output names or shapes that do not
    /// fit the metadata; a backend that cannot be used ([`LocalizeError::OnnxBackend`], see
    /// [`BackendChoice`]) or that refuses the graph.
    pub fn load(path: &Path, request: &ModelRequest, options: &RuntimeOptions) -> Result<Self> {
        #[cfg_attr(not(feature = "onnxruntime"), allow(unused_variables))]
        let (bytes, proto, info) = read_model(path)?;
        if info.kind != request.kind {
            return Err(LocalizeError::ModelMismatch {
                path: path.to_path_buf(),
                field: "koala.kind".to_owned(),
                expected: request.kind.to_string(),
                found: info.kind.to_string(),
            });
        }
        if let Some(name) = &request.name
            && *name != info.name
        {
            return Err(LocalizeError::ModelMismatch {
                path: path.to_path_buf(),
                field: "koala.name".to_owned(),
                expected: name.clone(),
                found: info.name.clone(),
            });
        }
        let graph = proto.graph.as_ref().ok_or_else(|| LocalizeError::model_file(path, "no graph"))?;
        let layout = info::check_layout(path, graph, &info)?;
        let seg_size = match layout {
            Layout::Seg { height, width } => {
                (height.unwrap_or(SEG_FRAME_HEIGHT_PX), width.unwrap_or(SEG_FRAME_WIDTH_PX))
            }
            Layout::Sim { .. } => (0, 0),
        };
        let native = || {
            let input = match layout {
                Layout::Seg { .. } => [3, seg_size.0, seg_size.1],
                Layout::Sim { channels, patch, .. } => [channels, patch, patch],
            };
            native::NativeEngine::new(&proto, input)
        };
        let runtime = || Self::runtime_engine(path, &proto, layout, seg_size, options, &bytes);
        let engine = match options.backend {
            BackendChoice::Native => Engine::Native(native().map_err(|native::Unsupported(why)| {
                LocalizeError::model_file(path, format!("the native backend cannot run it: {why}"))
            })?),
            BackendChoice::Tract | BackendChoice::OnnxRuntime => runtime()?,
            // ONNX Runtime when there is one (the fastest), else the native backend where it runs
            // the graph, else tract.
            BackendChoice::Auto => match runtime::select(options)? {
                Selected::Tract { .. } => match native() {
                    Ok(engine) => Engine::Native(engine),
                    Err(_) => runtime()?,
                },
                #[cfg(feature = "onnxruntime")]
                Selected::OnnxRuntime(_) => runtime()?,
            },
        };
        Ok(Self { info, layout, seg_size, engine })
    }

    /// The engine on tract or ONNX Runtime, as `options` select.
    #[cfg_attr(not(feature = "onnxruntime"), allow(unused_variables))]
    fn runtime_engine(
        path: &Path,
        proto: &tract_onnx::pb::ModelProto,
        layout: Layout,
        seg_size: (usize, usize),
        options: &RuntimeOptions,
        bytes: &[u8],
    ) -> Result<Engine> {
        Ok(match runtime::select(options)? {
            Selected::Tract { .. } => {
                let tract = |input: [usize; 4], output: &[usize], expected: &str| {
                    tract_backend::TractEngine::new(path, proto, input, output, expected)
                };
                match layout {
                    Layout::Seg { .. } => {
                        let (h, w) = seg_size;
                        Engine::Tract(tract([1, 3, h, w], &[1, 5, h, w], "[1, 5, H, W]")?)
                    }
                    Layout::Sim { channels: c, patch: p, dim, batch } => {
                        let expected = format!("[N, {dim}] (koala.dim = {dim})");
                        match batch {
                            Some(b) => Engine::Tract(tract([b, c, p, p], &[b, dim], &expected)?),
                            None => Engine::TractSim {
                                full: tract([TRACT_SIM_BATCH, c, p, p], &[TRACT_SIM_BATCH, dim], &expected)?,
                                single: tract([1, c, p, p], &[1, dim], &expected)?,
                            },
                        }
                    }
                }
            }
            #[cfg(feature = "onnxruntime")]
            Selected::OnnxRuntime(rt) => Engine::OnnxRuntime(ort_backend::OrtEngine::new(
                path,
                rt,
                std::sync::Arc::from(bytes),
                options.intra_threads,
            )?),
        })
    }

    /// What the file says about itself.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// The backend the model runs on.
    pub fn backend(&self) -> Backend {
        match self.engine {
            Engine::Native(_) => Backend::Native,
            Engine::Tract(_) | Engine::TractSim { .. } => Backend::Tract,
            #[cfg(feature = "onnxruntime")]
            Engine::OnnxRuntime(_) => Backend::OnnxRuntime,
        }
    }

    /// (H, W) of the images a SEG model takes: fixed by the file, or
    /// ([`SEG_FRAME_HEIGHT_PX`], [`SEG_FRAME_WIDTH_PX`]) when it is symbolic. `None` for SIM.
    pub fn seg_input_size(&self) -> Option<(usize, usize)> {
        matches!(self.layout, Layout::Seg { .. }).then_some(self.seg_size)
    }

    /// Runs the engine (`single`: tract's one-patch plan, where there is one) and checks the
    /// output's shape.
    fn run(&self, single: bool, shape: &[usize], data: &[f32], out_shape: &[usize]) -> Result<Vec<f32>> {
        let path = &self.info.path;
        let (shape, values) = match &self.engine {
            Engine::Native(e) => e.run(path, shape, data)?,
            Engine::Tract(e) => e.run(path, shape, data)?,
            Engine::TractSim { single: e, .. } if single => e.run(path, shape, data)?,
            Engine::TractSim { full: e, .. } => e.run(path, shape, data)?,
            #[cfg(feature = "onnxruntime")]
            Engine::OnnxRuntime(e) => e.run(path, shape, data)?,
        };
        if shape != out_shape || values.len() != out_shape.iter().product::<usize>() {
            return Err(LocalizeError::Inference {
                path: self.info.path.clone(),
                backend: self.backend().to_string(),
                reason: format!(
                    "the output has shape {shape:?} ({} values), expected {out_shape:?}",
                    values.len()
                ),
            });
        }
        Ok(values)
    }

    fn wrong_kind(&self, needed: ModelKind) -> LocalizeError {
        LocalizeError::ModelMismatch {
            path: self.info.path.clone(),
            field: "koala.kind".to_owned(),
            expected: needed.to_string(),
            found: self.info.kind.to_string(),
        }
    }

    /// SEG: the logits `[1, 5, H, W]` (flat, NCHW, class order [`SEG_CLASSES`]) of one image
    /// `chw` `[1, 3, H, W]` (RGB in [0, 1], NCHW). `height` and `width` must be
    /// [`Self::seg_input_size`].
    pub fn segment_logits(&self, chw: &[f32], height: usize, width: usize) -> Result<Vec<f32>> {
        if self.info.kind != ModelKind::Seg {
            return Err(self.wrong_kind(ModelKind::Seg));
        }
        let (h, w) = self.seg_size;
        if height != h {
            return Err(LocalizeError::shape("segment_logits.height", h, height));
        }
        if width != w {
            return Err(LocalizeError::shape("segment_logits.width", w, width));
        }
        if chw.len() != 3 * h * w {
            return Err(LocalizeError::shape("segment_logits.chw.len", 3 * h * w, chw.len()));
        }
        self.run(false, &[1, 3, h, w], chw, &[1, 5, h, w])
    }

    /// SIM: the descriptors `[n, dim]` (flat, row-major, L2-normalised by the model) of `n`
    /// patches `[n, C, P, P]` (flat, NCHW; C and P from [`ModelInfo`]). `n = 0` gives an empty
    /// vector.
    ///
    /// A file with a fixed batch runs in batches of that size, the last one padded with zeros.
    /// Otherwise ONNX Runtime runs up to [`MAX_SIM_BATCH`] patches at a time, and tract runs
    /// batches of 16 and then the rest one patch at a time (each on a plan for that shape). The
    /// result for a patch may differ in the last bits with its place in the call, never with
    /// the thread or the number of threads.
    pub fn describe_patches(&self, patches: &[f32], n: usize) -> Result<Vec<f32>> {
        let Layout::Sim { channels, patch, dim, batch } = self.layout else {
            return Err(self.wrong_kind(ModelKind::Sim));
        };
        let per_patch = channels * patch * patch;
        if patches.len() != n * per_patch {
            return Err(LocalizeError::shape("describe_patches.patches.len", n * per_patch, patches.len()));
        }
        let mut out = Vec::with_capacity(n * dim);
        let shape = |m: usize| [m, channels, patch, patch];
        match batch {
            Some(b) => {
                let mut padded = vec![0.0f32; b * per_patch];
                for chunk in patches.chunks(b * per_patch) {
                    let m = chunk.len() / per_patch;
                    let input = if m == b {
                        chunk
                    } else {
                        padded[..chunk.len()].copy_from_slice(chunk);
                        padded[chunk.len()..].fill(0.0);
                        &padded
                    };
                    let values = self.run(false, &shape(b), input, &[b, dim])?;
                    out.extend_from_slice(&values[..m * dim]);
                }
            }
            None if matches!(self.engine, Engine::TractSim { .. }) => {
                let mut full = patches.chunks_exact(TRACT_SIM_BATCH * per_patch);
                for chunk in &mut full {
                    out.extend(self.run(false, &shape(TRACT_SIM_BATCH), chunk, &[TRACT_SIM_BATCH, dim])?);
                }
                for one in full.remainder().chunks_exact(per_patch) {
                    out.extend(self.run(true, &shape(1), one, &[1, dim])?);
                }
            }
            None => {
                for chunk in patches.chunks(MAX_SIM_BATCH * per_patch) {
                    let m = chunk.len() / per_patch;
                    out.extend(self.run(false, &shape(m), chunk, &[m, dim])?);
                }
            }
        }
        Ok(out)
    }
}
