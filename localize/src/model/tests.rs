//! Tests of the model module on the committed test models (scripts/make_test_models.py): tract
//! against ONNX Runtime's committed outputs, every load-time refusal, run-time checks, thread
//! safety, the backend options and, with the feature `onnxruntime` and a library, ONNX Runtime
//! against tract.

use std::path::{Path, PathBuf};

use prost::Message;
use rayon::prelude::*;
use tract_onnx::pb;
use tract_onnx::prelude::Framework;

use super::runtime::{SearchRoots, Unavailable, capi_folders, library_in, locate_libraries};
use super::*;

/// Matches `SEG_REF_STRIDE` of scripts/make_test_models.py.
const SEG_REF_STRIDE: usize = 373;
/// Matches `SIM_REF_BATCH`.
const SIM_REF_BATCH: usize = 8;
/// Largest difference allowed between tract and ONNX Runtime on one output value.
const PARITY_TOLERANCE: f32 = 1e-4;

pub(super) fn model_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/models").join(name)
}

pub(super) fn tract_options() -> RuntimeOptions {
    RuntimeOptions { backend: BackendChoice::Tract, ..RuntimeOptions::default() }
}

/// `test_input` of scripts/make_test_models.py: (hash(i, seed) >> 8) / 2^24, exact in f32.
pub(super) fn hashed_input(count: usize, seed: u32) -> Vec<f32> {
    (0..count as u32)
        .map(|i| {
            let mut x = i.wrapping_mul(0x9E37_79B1) ^ seed;
            x ^= x >> 16;
            x = x.wrapping_mul(0x85EB_CA6B);
            x ^= x >> 13;
            x = x.wrapping_mul(0xC2B2_AE35);
            x ^= x >> 16;
            (x >> 8) as f32 / 16_777_216.0
        })
        .collect()
}

fn read_f32(path: &Path) -> Vec<f32> {
    let bytes = std::fs::read(path).expect("reference file");
    bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn load(name: &str, kind: ModelKind, expected_name: Option<&str>) -> Result<OnnxModel> {
    OnnxModel::load(&model_path(name), &ModelRequest::new(kind, expected_name), &tract_options())
}

fn load_err(path: &Path, kind: ModelKind, expected_name: Option<&str>) -> String {
    let err = OnnxModel::load(path, &ModelRequest::new(kind, expected_name), &tract_options())
        .expect_err("the load must fail");
    let text = err.to_string();
    assert!(text.contains(&path.display().to_string()), "the error must name the file: {text}");
    text
}

fn seg_image() -> Vec<f32> {
    hashed_input(3 * SEG_FRAME_HEIGHT_PX * SEG_FRAME_WIDTH_PX, 1)
}

// ---------------------------------------------------------------------------------------------
// tract against ONNX Runtime's committed numbers

#[test]
fn hashed_input_matches_the_generator() {
    // `test_input(4, 1) * 2**24` and `test_input(3, 7) * 2**24` in scripts/make_test_models.py.
    let scaled = |v: Vec<f32>| v.iter().map(|x| (x * 16_777_216.0) as u32).collect::<Vec<_>>();
    assert_eq!(scaled(hashed_input(4, 1)), [5328424, 11640810, 906929, 7494881]);
    assert_eq!(scaled(hashed_input(3, 7)), [1624494, 16168891, 11338996]);
}

#[test]
fn seg_tiny_on_tract_matches_onnxruntime_reference() {
    let model = load("seg-tiny.onnx", ModelKind::Seg, Some("seg-tiny")).unwrap();
    assert_eq!(model.backend(), Backend::Tract);
    let info = model.info();
    assert_eq!((info.kind, info.name.as_str()), (ModelKind::Seg, "seg-tiny"));
    assert_eq!(info.classes.as_deref(), Some(&SEG_CLASSES.map(String::from)[..]));
    assert_eq!(info.sha256.len(), 64);
    assert!(info.training.as_deref().unwrap().contains("make_test_models.py"));
    assert_eq!(model.seg_input_size(), Some((SEG_FRAME_HEIGHT_PX, SEG_FRAME_WIDTH_PX)));

    let (h, w) = (SEG_FRAME_HEIGHT_PX, SEG_FRAME_WIDTH_PX);
    let logits = model.segment_logits(&seg_image(), h, w).unwrap();
    assert_eq!(logits.len(), 5 * h * w);
    let reference = read_f32(&model_path("seg-tiny.ref.bin"));
    let (samples, sums) = reference.split_at(reference.len() - 5);
    let ours: Vec<f32> = logits.iter().step_by(SEG_REF_STRIDE).copied().collect();
    let diff = max_abs_diff(&ours, samples);
    println!("seg-tiny: tract vs ONNX Runtime max |diff| {diff:e}");
    assert!(diff <= PARITY_TOLERANCE, "tract vs ONNX Runtime on seg-tiny: max |diff| {diff}");
    for (c, &want) in sums.iter().enumerate() {
        let got: f64 = logits[c * h * w..(c + 1) * h * w].iter().map(|&v| f64::from(v)).sum();
        println!("seg-tiny: channel {c} sum {got} (ONNX Runtime {want})");
        // Per-value differences of ~1e-7 over 303,360 values; a wrong op moves a sum by far more.
        assert!((got - f64::from(want)).abs() <= 0.05, "channel {c} sum {got} vs {want}");
    }
}

#[test]
fn sim_models_on_tract_match_onnxruntime_reference() {
    for (name, channels, patch, seed, input, rotation) in [
        ("sim-tiny", 4, 64, 2, PatchInput::Mask, PatchRotation::Ellipse),
        ("sim-rgb-tiny", 3, 32, 3, PatchInput::Rgb, PatchRotation::Learned),
    ] {
        let model = load(&format!("{name}.onnx"), ModelKind::Sim, Some(name)).unwrap();
        let info = model.info();
        assert_eq!(info.input, Some(input));
        assert_eq!(info.rotation, Some(rotation));
        assert_eq!(info.patch_size, Some(patch));
        assert_eq!(info.patch_channels(), Some(channels));
        assert_eq!(info.patch_radius_px, Some(64.0));
        assert_eq!(info.dim, Some(30));
        assert_eq!(model.seg_input_size(), None);

        let patches = hashed_input(SIM_REF_BATCH * channels * patch * patch, seed);
        let desc = model.describe_patches(&patches, SIM_REF_BATCH).unwrap();
        let reference = read_f32(&model_path(&format!("{name}.ref.bin")));
        let diff = max_abs_diff(&desc, &reference);
        println!("{name}: tract vs ONNX Runtime max |diff| {diff:e}");
        assert!(diff <= PARITY_TOLERANCE, "tract vs ONNX Runtime on {name}: max |diff| {diff}");
        for row in desc.chunks_exact(30) {
            let norm: f32 = row.iter().map(|v| v * v).sum::<f32>().sqrt();
            assert!((norm - 1.0).abs() < 1e-5, "{name}: descriptor norm {norm}");
        }

        // One patch at a time gives the same descriptors as the batch.
        let per = channels * patch * patch;
        let single: Vec<f32> =
            patches.chunks_exact(per).flat_map(|p| model.describe_patches(p, 1).unwrap()).collect();
        assert!(max_abs_diff(&single, &desc) <= 1e-6, "{name}: batch 1 vs batch 8");
        assert!(model.describe_patches(&[], 0).unwrap().is_empty());
    }
}

#[test]
fn batches_and_single_patches_agree() {
    // tract runs 16-patch batches and then single patches, on two plans; a file with a
    // symbolic batch on ONNX Runtime splits at MAX_SIM_BATCH. Every split gives the
    // descriptors of the patches one at a time.
    let model = load("sim-rgb-tiny.onnx", ModelKind::Sim, None).unwrap();
    let per = 3 * 32 * 32;
    let n = 2 * TRACT_SIM_BATCH + 5;
    let patches = hashed_input(n * per, 9);
    let all = model.describe_patches(&patches, n).unwrap();
    assert_eq!(all.len(), n * 30);
    let single: Vec<f32> =
        patches.chunks_exact(per).flat_map(|p| model.describe_patches(p, 1).unwrap()).collect();
    let diff = max_abs_diff(&all, &single);
    assert!(diff <= 1e-6, "batched vs one at a time: {diff}");
    let tail = model.describe_patches(&patches[2 * TRACT_SIM_BATCH * per..], 5).unwrap();
    assert_eq!(&all[2 * TRACT_SIM_BATCH * 30..], &tail[..]);
}

// ---------------------------------------------------------------------------------------------
// Thread safety

#[test]
fn onnx_model_is_send_and_sync() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<OnnxModel>();
}

#[test]
fn many_threads_give_the_same_bytes_as_one() {
    let sim = load("sim-tiny.onnx", ModelKind::Sim, None).unwrap();
    let per = 4 * 64 * 64;
    let inputs: Vec<Vec<f32>> = (0..12).map(|s| hashed_input(19 * per, 100 + s)).collect();
    let serial: Vec<Vec<f32>> = inputs.iter().map(|p| sim.describe_patches(p, 19).unwrap()).collect();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap();
    let parallel: Vec<Vec<f32>> =
        pool.install(|| inputs.par_iter().map(|p| sim.describe_patches(p, 19).unwrap()).collect());
    for (a, b) in serial.iter().zip(&parallel) {
        assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()));
    }

    let seg = load("seg-tiny.onnx", ModelKind::Seg, None).unwrap();
    let (h, w) = (SEG_FRAME_HEIGHT_PX, SEG_FRAME_WIDTH_PX);
    let images: Vec<Vec<f32>> = (0..3).map(|s| hashed_input(3 * h * w, 200 + s)).collect();
    let serial: Vec<Vec<f32>> = images.iter().map(|i| seg.segment_logits(i, h, w).unwrap()).collect();
    let parallel: Vec<Vec<f32>> =
        pool.install(|| images.par_iter().map(|i| seg.segment_logits(i, h, w).unwrap()).collect());
    for (a, b) in serial.iter().zip(&parallel) {
        assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()));
    }
}

// ---------------------------------------------------------------------------------------------
// Load-time refusals

/// Writes `proto` with its metadata changed by `edit` into `dir`, returns the path.
fn mutated(dir: &Path, base: &str, out: &str, edit: impl FnOnce(&mut pb::ModelProto)) -> PathBuf {
    let bytes = std::fs::read(model_path(base)).unwrap();
    let mut proto = tract_onnx::onnx().proto_model_for_read(&mut bytes.as_slice()).unwrap();
    edit(&mut proto);
    let path = dir.join(out);
    std::fs::write(&path, proto.encode_to_vec()).unwrap();
    path
}

fn set_meta(proto: &mut pb::ModelProto, key: &str, value: Option<&str>) {
    proto.metadata_props.retain(|e| e.key != key);
    if let Some(value) = value {
        proto
            .metadata_props
            .push(pb::StringStringEntryProto { key: key.to_owned(), value: value.to_owned() });
    }
}

#[test]
fn unreadable_and_non_onnx_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.onnx");
    assert!(load_err(&missing, ModelKind::Seg, None).contains("cannot read the file"));

    let text = dir.path().join("text.onnx");
    std::fs::write(&text, "this is not a model\n").unwrap();
    assert!(load_err(&text, ModelKind::Seg, None).contains("not an ONNX model"));

    let empty = dir.path().join("empty.onnx");
    std::fs::write(&empty, b"").unwrap();
    assert!(load_err(&empty, ModelKind::Seg, None).contains("not an ONNX model: no graph"));
}

#[test]
fn committed_bad_models_are_refused() {
    let no_meta = load_err(&model_path("no-metadata.onnx"), ModelKind::Seg, None);
    assert!(no_meta.contains("missing metadata `koala.format`"), "{no_meta}");

    let kind = load_err(&model_path("bad-kind.onnx"), ModelKind::Sim, None);
    assert!(kind.contains("`koala.kind` is `seg`, the method needs `sim`"), "{kind}");
    // Asked for as SEG it passes the kind check but not the contract's input name.
    let as_seg = load_err(&model_path("bad-kind.onnx"), ModelKind::Seg, None);
    assert!(as_seg.contains("the input is named `patch`, expected `image`"), "{as_seg}");

    let dim = load_err(&model_path("bad-dim.onnx"), ModelKind::Sim, None);
    assert!(dim.contains("`descriptor` has shape [N, 16], expected [N, 30] (koala.dim = 30)"), "{dim}");
}

#[test]
fn another_name_than_asked_is_refused() {
    let path = model_path("sim-tiny.onnx");
    let err = OnnxModel::load(&path, &ModelRequest::new(ModelKind::Sim, Some("sim-3")), &tract_options())
        .unwrap_err();
    assert_eq!(
        err,
        LocalizeError::ModelMismatch {
            path: path.clone(),
            field: "koala.name".into(),
            expected: "sim-3".into(),
            found: "sim-tiny".into()
        }
    );
    assert!(err.to_string().ends_with("sim-tiny.onnx: `koala.name` is `sim-tiny`, the method needs `sim-3`"));
}

#[test]
fn missing_or_invalid_metadata_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cases: Vec<(&str, &str, Option<&str>, &str)> = vec![
        ("sim-tiny.onnx", "koala.kind", None, "missing metadata `koala.kind`"),
        (
            "sim-tiny.onnx",
            "koala.kind",
            Some("depth"),
            "metadata `koala.kind` is `depth`, expected `seg` or `sim`",
        ),
        ("sim-tiny.onnx", "koala.format", Some("2"), "metadata `koala.format` is `2`, expected `1`"),
        ("sim-tiny.onnx", "koala.name", None, "missing metadata `koala.name`"),
        ("sim-tiny.onnx", "koala.input", None, "missing metadata `koala.input`"),
        (
            "sim-tiny.onnx",
            "koala.input",
            Some("depth"),
            "metadata `koala.input` is `depth`, expected `mask` or `rgb`",
        ),
        ("sim-tiny.onnx", "koala.rotation", None, "missing metadata `koala.rotation`"),
        ("sim-tiny.onnx", "koala.patch_size", None, "missing metadata `koala.patch_size`"),
        (
            "sim-tiny.onnx",
            "koala.patch_size",
            Some("0"),
            "metadata `koala.patch_size` is `0`, expected a positive integer",
        ),
        ("sim-tiny.onnx", "koala.dim", None, "missing metadata `koala.dim`"),
        ("sim-tiny.onnx", "koala.patch_radius_px", Some("-3"), "`koala.patch_radius_px` is `-3`"),
        (
            "seg-tiny.onnx",
            "koala.classes",
            Some("red,black,green,blue,white"),
            "expected `black,red,green,blue,white`",
        ),
        // Metadata that disagrees with the graph.
        (
            "sim-tiny.onnx",
            "koala.input",
            Some("rgb"),
            "`patch` has shape [N, 4, 64, 64], expected [N, 3, 64, 64]",
        ),
        (
            "sim-tiny.onnx",
            "koala.patch_size",
            Some("32"),
            "expected [N, 4, 32, 32] (koala.input = mask, koala.patch_size = 32)",
        ),
        ("sim-tiny.onnx", "koala.dim", Some("64"), "`descriptor` has shape [N, 30], expected [N, 64]"),
    ];
    for (i, (base, key, value, expected)) in cases.into_iter().enumerate() {
        let kind = if base.starts_with("seg") { ModelKind::Seg } else { ModelKind::Sim };
        let path = mutated(d, base, &format!("case-{i}.onnx"), |p| set_meta(p, key, value));
        let text = load_err(&path, kind, None);
        assert!(text.contains(expected), "{key} = {value:?}: {text}");
    }
}

#[test]
fn wrong_graph_names_and_hidden_shapes_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let renamed = mutated(d, "seg-tiny.onnx", "renamed.onnx", |p| {
        p.graph.as_mut().unwrap().output[0].name = "scores".into();
    });
    assert!(
        load_err(&renamed, ModelKind::Seg, None).contains("the output is named `scores`, expected `logits`")
    );

    // bad-dim without declared shapes: tract's shape inference still finds the 16 values.
    let hidden = mutated(d, "bad-dim.onnx", "hidden.onnx", |p| {
        let g = p.graph.as_mut().unwrap();
        g.output[0].r#type = Some(pb::TypeProto {
            denotation: String::new(),
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: pb::tensor_proto::DataType::Float as i32,
                shape: None,
            })),
        });
    });
    let text = load_err(&hidden, ModelKind::Sim, None);
    assert!(text.contains("the output has shape") && text.contains("expected [N, 30]"), "{text}");

    let fixed_seg = mutated(d, "seg-tiny.onnx", "fixed.onnx", |p| {
        let g = p.graph.as_mut().unwrap();
        let Some(pb::type_proto::Value::TensorType(t)) = g.input[0].r#type.as_mut().unwrap().value.as_mut()
        else {
            unreachable!()
        };
        t.shape.as_mut().unwrap().dim[1].value = Some(pb::tensor_shape_proto::dimension::Value::DimValue(4));
    });
    let text = load_err(&fixed_seg, ModelKind::Seg, None);
    assert!(text.contains("`image` has shape [1, 4, H, W], expected [1, 3, H, W]"), "{text}");
}

#[test]
fn a_fixed_seg_size_and_a_fixed_sim_batch_are_honoured() {
    let dir = tempfile::tempdir().unwrap();
    let fix = |p: &mut pb::ModelProto, axis: usize, value: i64| {
        let g = p.graph.as_mut().unwrap();
        let Some(pb::type_proto::Value::TensorType(t)) = g.input[0].r#type.as_mut().unwrap().value.as_mut()
        else {
            unreachable!()
        };
        t.shape.as_mut().unwrap().dim[axis].value =
            Some(pb::tensor_shape_proto::dimension::Value::DimValue(value));
    };
    let seg_path = mutated(dir.path(), "seg-tiny.onnx", "seg-small.onnx", |p| {
        fix(p, 2, 48);
        fix(p, 3, 64);
    });
    let seg = OnnxModel::load(&seg_path, &ModelRequest::new(ModelKind::Seg, None), &tract_options()).unwrap();
    assert_eq!(seg.seg_input_size(), Some((48, 64)));
    assert_eq!(seg.segment_logits(&hashed_input(3 * 48 * 64, 4), 48, 64).unwrap().len(), 5 * 48 * 64);

    // A SIM exported with a fixed batch of 3: 8 patches run as 3 + 3 + 2 (padded).
    let sim_path = mutated(dir.path(), "sim-tiny.onnx", "sim-b3.onnx", |p| fix(p, 0, 3));
    let sim = OnnxModel::load(&sim_path, &ModelRequest::new(ModelKind::Sim, None), &tract_options()).unwrap();
    let patches = hashed_input(SIM_REF_BATCH * 4 * 64 * 64, 2);
    let desc = sim.describe_patches(&patches, SIM_REF_BATCH).unwrap();
    let diff = max_abs_diff(&desc, &read_f32(&model_path("sim-tiny.ref.bin")));
    assert!(diff <= PARITY_TOLERANCE, "{diff}");
}

// ---------------------------------------------------------------------------------------------
// Run-time checks

#[test]
fn wrong_inputs_at_run_time_are_errors() {
    let seg = load("seg-tiny.onnx", ModelKind::Seg, None).unwrap();
    let (h, w) = (SEG_FRAME_HEIGHT_PX, SEG_FRAME_WIDTH_PX);
    assert_eq!(
        seg.segment_logits(&[0.0; 10], h, w).unwrap_err(),
        LocalizeError::shape("segment_logits.chw.len", 3 * h * w, 10)
    );
    assert_eq!(
        seg.segment_logits(&vec![0.0; 3 * 240 * w], 240, w).unwrap_err(),
        LocalizeError::shape("segment_logits.height", h, 240)
    );
    assert!(matches!(seg.describe_patches(&[], 0), Err(LocalizeError::ModelMismatch { .. })));

    let sim = load("sim-tiny.onnx", ModelKind::Sim, None).unwrap();
    assert_eq!(
        sim.describe_patches(&[0.0; 100], 2).unwrap_err(),
        LocalizeError::shape("describe_patches.patches.len", 2 * 4 * 64 * 64, 100)
    );
    let err = sim.segment_logits(&[], 0, 0).unwrap_err();
    assert!(err.to_string().contains("`koala.kind` is `sim`, the method needs `seg`"), "{err}");
}

// ---------------------------------------------------------------------------------------------
// Backend options and ONNX Runtime discovery

#[test]
fn backend_env_values_parse() {
    let parse = |v: Option<&str>| RuntimeOptions::from_backend_name(v).map(|o| o.backend);
    assert_eq!(parse(None).unwrap(), BackendChoice::Auto);
    assert_eq!(parse(Some("")).unwrap(), BackendChoice::Auto);
    assert_eq!(parse(Some(" auto ")).unwrap(), BackendChoice::Auto);
    assert_eq!(parse(Some("tract")).unwrap(), BackendChoice::Tract);
    assert_eq!(parse(Some("Native")).unwrap(), BackendChoice::Native);
    assert_eq!(parse(Some("ONNXRuntime")).unwrap(), BackendChoice::OnnxRuntime);
    let err = parse(Some("ort")).unwrap_err();
    assert_eq!(
        err.to_string(),
        "invalid value for `KOALA_ONNX_BACKEND`: `ort` is not a backend; use `auto`, `native`, `tract` or `onnxruntime`"
    );
    assert_eq!(RuntimeOptions::default().intra_threads, 1);
    for c in [BackendChoice::Auto, BackendChoice::Native, BackendChoice::Tract, BackendChoice::OnnxRuntime] {
        assert_eq!(c.to_string().parse::<BackendChoice>().unwrap(), c);
    }
    assert_eq!(Backend::Tract.to_string(), "tract");
    assert_eq!(Backend::Native.to_string(), "native");
    assert_eq!(Backend::OnnxRuntime.to_string(), "onnxruntime");
}

#[test]
fn zero_threads_are_refused() {
    let options = RuntimeOptions { intra_threads: 0, ..tract_options() };
    let err =
        OnnxModel::load(&model_path("sim-tiny.onnx"), &ModelRequest::new(ModelKind::Sim, None), &options)
            .unwrap_err();
    assert_eq!(err, LocalizeError::invalid("intra_threads", "must be at least 1"));
}

#[test]
fn onnxruntime_library_discovery() {
    let dir = tempfile::tempdir().unwrap();
    let venv = dir.path().join("venv");
    let capi = venv.join("lib/python3.11/site-packages/onnxruntime/capi");
    std::fs::create_dir_all(&capi).unwrap();
    std::fs::write(capi.join("libonnxruntime_providers_shared.so"), b"").unwrap();
    std::fs::write(capi.join("libonnxruntime.so.1.31.1"), b"").unwrap();
    let empty_venv = dir.path().join("empty");
    let home = dir.path().join("home");
    let user_capi = home.join(".local/lib/python3.12/site-packages/onnxruntime/capi");
    std::fs::create_dir_all(&user_capi).unwrap();
    std::fs::write(user_capi.join("libonnxruntime.so.1.20.1"), b"").unwrap();

    // Every library found, in search order: the venvs, then ~/.local.
    let roots = SearchRoots {
        dylib_env: None,
        venvs: vec![empty_venv.clone(), venv.clone()],
        home: Some(home.clone()),
    };
    assert_eq!(
        locate_libraries(&roots),
        Ok((vec![capi.join("libonnxruntime.so.1.31.1"), user_capi.join("libonnxruntime.so.1.20.1")], false))
    );
    assert_eq!(library_in(&capi), Some(capi.join("libonnxruntime.so.1.31.1")));

    let env_file = capi.join("libonnxruntime_providers_shared.so");
    let roots_env = SearchRoots { dylib_env: Some(env_file.clone()), ..roots.clone() };
    assert_eq!(locate_libraries(&roots_env), Ok((vec![env_file], true)));
    let nowhere = dir.path().join("missing.so");
    let err =
        locate_libraries(&SearchRoots { dylib_env: Some(nowhere.clone()), ..roots.clone() }).unwrap_err();
    assert_eq!(err, Unavailable::EnvPathMissing { path: nowhere });

    let no_home = dir.path().join("no-home");
    let none = SearchRoots { dylib_env: None, venvs: vec![empty_venv.clone()], home: Some(no_home.clone()) };
    let tried = capi_folders(&none);
    assert_eq!(
        tried,
        [
            empty_venv.join("lib/python3*/site-packages/onnxruntime/capi"),
            no_home.join(".local/lib/python3*/site-packages/onnxruntime/capi")
        ]
    );
    let Err(err @ Unavailable::NotFound { .. }) = locate_libraries(&none) else {
        panic!("must not be found")
    };
    let notice = err.notice();
    assert!(notice.starts_with("ONNX models the native backend cannot run use tract"), "{notice}");
    assert!(
        notice.contains(&tried[0].display().to_string()) && notice.contains("ORT_DYLIB_PATH"),
        "{notice}"
    );
}

#[cfg(not(feature = "onnxruntime"))]
#[test]
fn without_the_feature_auto_is_native_or_tract_and_onnxruntime_an_error() {
    let auto = RuntimeOptions::default();
    let model =
        OnnxModel::load(&model_path("sim-tiny.onnx"), &ModelRequest::new(ModelKind::Sim, None), &auto)
            .unwrap();
    assert_eq!(model.backend(), Backend::Native);
    // seg-tiny has a bilinear Resize, which the native backend does not run.
    let model =
        OnnxModel::load(&model_path("seg-tiny.onnx"), &ModelRequest::new(ModelKind::Seg, None), &auto)
            .unwrap();
    assert_eq!(model.backend(), Backend::Tract);
    let notice = runtime_notice(&auto).unwrap();
    assert!(notice.contains("without its crate feature `onnxruntime`"), "{notice}");
    assert_eq!(runtime_notice(&tract_options()), None);

    let ort = RuntimeOptions { backend: BackendChoice::OnnxRuntime, ..auto };
    let err = OnnxModel::load(&model_path("sim-tiny.onnx"), &ModelRequest::new(ModelKind::Sim, None), &ort)
        .unwrap_err();
    let text = err.to_string();
    assert!(
        text.starts_with(
            "ONNX backend: backend `onnxruntime` asked for, but koala-localize was built without"
        ),
        "{text}"
    );
    assert_eq!(onnxruntime_library(), None);
}

// ---------------------------------------------------------------------------------------------
// ONNX Runtime against tract (feature `onnxruntime`)

/// The models to compare: the committed test models and every `models/*.onnx` of the workspace.
#[cfg(feature = "onnxruntime")]
fn parity_models() -> Vec<PathBuf> {
    let mut paths: Vec<PathBuf> =
        ["seg-tiny.onnx", "sim-tiny.onnx", "sim-rgb-tiny.onnx"].iter().map(|n| model_path(n)).collect();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    if let Ok(entries) = std::fs::read_dir(&shipped) {
        let mut found: Vec<PathBuf> = entries
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
            .collect();
        found.sort();
        paths.extend(found);
    }
    paths
}

/// A fixed random input for a model: ChaCha8 from a seed, uniform in [0, 1).
#[cfg(feature = "onnxruntime")]
fn random_input(count: usize, seed: u64) -> Vec<f32> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..count).map(|_| rng.random::<f32>()).collect()
}

#[cfg(feature = "onnxruntime")]
#[test]
#[ignore = "needs ONNX Runtime (pip install onnxruntime==1.31.1 into .venv, or ORT_DYLIB_PATH); CI runs it with --ignored"]
fn onnxruntime_matches_tract() {
    let ort_options = RuntimeOptions { backend: BackendChoice::OnnxRuntime, ..RuntimeOptions::default() };
    let probe =
        OnnxModel::load(&model_path("sim-tiny.onnx"), &ModelRequest::new(ModelKind::Sim, None), &ort_options);
    let probe = match probe {
        Ok(m) => m,
        // Asked for by name or with --ignored: a missing runtime fails, it is not a pass.
        Err(e) => panic!("ONNX Runtime cannot be used: {e}"),
    };
    assert_eq!(probe.backend(), Backend::OnnxRuntime);
    assert!(onnxruntime_library().is_some());
    assert_eq!(runtime_notice(&RuntimeOptions::default()), None);
    drop(probe);

    for path in parity_models() {
        let info = read_info(&path).unwrap_or_else(|e| panic!("{e}"));
        let request = ModelRequest::new(info.kind, None);
        let ort = OnnxModel::load(&path, &request, &ort_options).unwrap();
        let tract = OnnxModel::load(&path, &request, &tract_options()).unwrap();
        let (ours, theirs, what) = match info.kind {
            ModelKind::Seg => {
                let (h, w) = tract.seg_input_size().unwrap();
                let image = random_input(3 * h * w, 41);
                (
                    tract.segment_logits(&image, h, w).unwrap(),
                    ort.segment_logits(&image, h, w).unwrap(),
                    "logits",
                )
            }
            ModelKind::Sim => {
                let (c, p) = (info.patch_channels().unwrap(), info.patch_size.unwrap());
                let n = 17;
                let patches = random_input(n * c * p * p, 42);
                let pool = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap();
                // ONNX Runtime from several threads at once (its session pool) gives the bytes of one.
                let per = c * p * p;
                let one: Vec<f32> =
                    patches.chunks(per).flat_map(|x| ort.describe_patches(x, 1).unwrap()).collect();
                let many: Vec<f32> = pool.install(|| {
                    patches.par_chunks(per).flat_map_iter(|x| ort.describe_patches(x, 1).unwrap()).collect()
                });
                assert!(one.iter().zip(&many).all(|(a, b)| a.to_bits() == b.to_bits()), "{}", path.display());
                (
                    tract.describe_patches(&patches, n).unwrap(),
                    ort.describe_patches(&patches, n).unwrap(),
                    "descriptors",
                )
            }
        };
        let diff = max_abs_diff(&ours, &theirs);
        println!("{}: tract vs onnxruntime max |diff| of {what} {diff:e}", path.display());
        assert!(diff <= PARITY_TOLERANCE, "{}: tract vs onnxruntime max |diff| {diff}", path.display());
    }

    // ONNX Runtime in Rust reproduces the committed Python ONNX Runtime numbers.
    let sim =
        OnnxModel::load(&model_path("sim-tiny.onnx"), &ModelRequest::new(ModelKind::Sim, None), &ort_options)
            .unwrap();
    let desc = sim.describe_patches(&hashed_input(SIM_REF_BATCH * 4 * 64 * 64, 2), SIM_REF_BATCH).unwrap();
    assert!(max_abs_diff(&desc, &read_f32(&model_path("sim-tiny.ref.bin"))) <= 1e-6);
}
