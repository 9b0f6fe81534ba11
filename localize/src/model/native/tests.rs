//! The native backend against ONNX Runtime's committed outputs and against tract, on the
//! committed test models and the shipped SIM models; and its refusals.

use std::path::{Path, PathBuf};

use tract_onnx::pb;
use tract_onnx::prelude::Framework;

use super::NativeEngine;
use crate::model::tests::{hashed_input, model_path, tract_options};
use crate::model::{BackendChoice, ModelKind, ModelRequest, OnnxModel, RuntimeOptions, read_info};

fn native_options() -> RuntimeOptions {
    RuntimeOptions { backend: BackendChoice::Native, ..RuntimeOptions::default() }
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn proto(path: &Path) -> pb::ModelProto {
    let bytes = std::fs::read(path).unwrap();
    tract_onnx::onnx().proto_model_for_read(&mut bytes.as_slice()).unwrap()
}

#[test]
fn sim_tiny_matches_the_committed_onnxruntime_outputs() {
    let model = OnnxModel::load(
        &model_path("sim-tiny.onnx"),
        &ModelRequest::new(ModelKind::Sim, None),
        &native_options(),
    )
    .unwrap();
    assert_eq!(model.backend(), crate::model::Backend::Native);
    let desc = model.describe_patches(&hashed_input(8 * 4 * 64 * 64, 2), 8).unwrap();
    let bytes = std::fs::read(model_path("sim-tiny.ref.bin")).unwrap();
    let reference: Vec<f32> =
        bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    let diff = max_abs_diff(&desc, &reference);
    assert!(diff <= 1e-5, "native vs ONNX Runtime on sim-tiny: {diff}");
}

/// Every SIM model: the committed test ones and the shipped ones.
fn sim_models() -> Vec<PathBuf> {
    let mut paths = vec![model_path("sim-tiny.onnx"), model_path("sim-rgb-tiny.onnx")];
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let mut found: Vec<PathBuf> = std::fs::read_dir(&shipped)
        .map(|d| d.filter_map(|e| e.ok()).map(|e| e.path()).collect())
        .unwrap_or_default();
    found.retain(|p| {
        p.extension().is_some_and(|x| x == "onnx") && read_info(p).is_ok_and(|i| i.kind == ModelKind::Sim)
    });
    found.sort();
    paths.extend(found);
    paths
}

#[test]
fn every_sim_model_matches_tract_and_gives_the_same_bits_for_any_batch() {
    let models = sim_models();
    assert!(models.len() >= 2);
    for path in models {
        let request = ModelRequest::new(ModelKind::Sim, None);
        let native = OnnxModel::load(&path, &request, &native_options()).unwrap();
        let tract = OnnxModel::load(&path, &request, &tract_options()).unwrap();
        let info = native.info();
        let per = info.patch_channels().unwrap() * info.patch_size.unwrap().pow(2);
        let n = 19;
        // Mask-like inputs (0 or 1) as well as smooth ones.
        let mut patches = hashed_input(n * per, 77);
        patches[..per * 5].iter_mut().for_each(|v| *v = if *v > 0.7 { 1.0 } else { 0.0 });
        let ours = native.describe_patches(&patches, n).unwrap();
        let theirs = tract.describe_patches(&patches, n).unwrap();
        let diff = max_abs_diff(&ours, &theirs);
        println!("{}: native vs tract max |diff| {diff:e}", path.display());
        assert!(diff <= 1e-5, "{}: native vs tract max |diff| {diff}", path.display());
        let single: Vec<f32> =
            patches.chunks_exact(per).flat_map(|p| native.describe_patches(p, 1).unwrap()).collect();
        assert!(single.iter().zip(&ours).all(|(a, b)| a.to_bits() == b.to_bits()), "{}", path.display());
    }
}

#[test]
fn the_shipped_seg_matches_tract() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/seg.onnx");
    let request = ModelRequest::new(ModelKind::Seg, None);
    let native = OnnxModel::load(&path, &request, &native_options()).unwrap();
    let tract = OnnxModel::load(&path, &request, &tract_options()).unwrap();
    let (h, w) = native.seg_input_size().unwrap();
    let image = hashed_input(3 * h * w, 5);
    let ours = native.segment_logits(&image, h, w).unwrap();
    let theirs = tract.segment_logits(&image, h, w).unwrap();
    let diff = max_abs_diff(&ours, &theirs);
    let scale = theirs.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    println!("seg: native vs tract max |diff| {diff:e} (largest logit {scale})");
    assert!(diff <= 1e-4 * scale.max(1.0), "seg: native vs tract max |diff| {diff}");
    // Same bits again, and from another thread.
    let again =
        std::thread::scope(|s| s.spawn(|| native.segment_logits(&image, h, w).unwrap()).join().unwrap());
    assert!(again.iter().zip(&ours).all(|(a, b)| a.to_bits() == b.to_bits()));
}

#[test]
fn graphs_with_other_ops_are_refused_naming_the_node() {
    // seg-tiny resizes bilinearly and concatenates.
    let seg = proto(&model_path("seg-tiny.onnx"));
    let err = NativeEngine::new(&seg, [3, 480, 632]).err().expect("seg-tiny has a bilinear Resize");
    assert!(err.0.starts_with("node `up` (Resize)"), "{}", err.0);

    // Asking for the native backend then fails at load, naming the file and the node.
    let path = model_path("seg-tiny.onnx");
    let e = OnnxModel::load(&path, &ModelRequest::new(ModelKind::Seg, None), &native_options()).unwrap_err();
    let text = e.to_string();
    assert!(text.contains(&path.display().to_string()) && text.contains("node `"), "{text}");

    // `auto` without ONNX Runtime runs it on tract instead.
    if crate::model::runtime_notice(&RuntimeOptions::default()).is_some() {
        let auto =
            OnnxModel::load(&path, &ModelRequest::new(ModelKind::Seg, None), &RuntimeOptions::default())
                .unwrap();
        assert_eq!(auto.backend(), crate::model::Backend::Tract);
    }
}

#[test]
fn wrong_inputs_at_run_time_are_errors() {
    let model = OnnxModel::load(
        &model_path("sim-tiny.onnx"),
        &ModelRequest::new(ModelKind::Sim, None),
        &native_options(),
    )
    .unwrap();
    let e = model.describe_patches(&[0.0; 10], 1).unwrap_err().to_string();
    assert!(e.contains("describe_patches.patches.len"), "{e}");
    assert!(model.describe_patches(&[], 0).unwrap().is_empty());
}
