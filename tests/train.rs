//! `koala train export seg|sim`: training data from synthetic datasets, and its bad inputs;
//! `koala train sim` end to end, a few steps (the trainer itself is tested in `train/tests`).

use std::path::{Path, PathBuf};

use crate::util::{koala_err, koala_ok, tiny_scenario};

/// The shape in a `.npy` header.
fn npy_shape(path: &Path) -> Vec<usize> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..6], b"\x93NUMPY", "{}", path.display());
    let len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = std::str::from_utf8(&bytes[10..10 + len]).unwrap();
    let dims = header.split("'shape': (").nth(1).unwrap().split(')').next().unwrap();
    dims.split(',').map(str::trim).filter(|d| !d.is_empty()).map(|d| d.parse().unwrap()).collect()
}

fn meta(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap()
}

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models")
}

/// Synthesises the `train-tiny` fixture into `dir/data` and returns its labelled mapping run.
fn synth_train_tiny(dir: &Path) -> PathBuf {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/train-tiny.toml");
    let data = dir.join("data");
    koala_ok(&["synth", "--scenario", fixture.to_str().unwrap(), "--out", data.to_str().unwrap()]);
    data.join("map.mcap")
}

#[test]
fn exports_seg_and_sim_data_from_a_labelled_mapping_run() {
    let dir = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    let map = synth_train_tiny(dir.path());

    // SEG: every 4th frame, every 5th of those for validation, frames and masks aligned.
    let seg = dir.path().join("seg");
    koala_ok(&["train", "export", "seg", "--every", "4", "--dataset", &s(&map), "--out", &s(&seg)]);
    let m = meta(&seg);
    assert_eq!(m["kind"], "seg");
    let (train, val) = (m["train"].as_u64().unwrap() as usize, m["val"].as_u64().unwrap() as usize);
    assert!(train >= 1 && val >= 1, "{m}");
    assert_eq!(npy_shape(&seg.join("train/images.npy")), vec![train, 480, 632, 3]);
    assert_eq!(npy_shape(&seg.join("train/masks.npy")), vec![train, 480, 632]);
    assert_eq!(npy_shape(&seg.join("val/masks.npy")), vec![val, 480, 632]);

    // SIM from SIFT clusters, and from the simulator's granule ids: 4 patches per label, mask
    // planes of 64 x 64, disjoint train and validation labels.
    for labels in ["clusters", "oracle"] {
        let sim = dir.path().join(format!("sim-{labels}"));
        koala_ok(&[
            "train",
            "export",
            "sim",
            "--from",
            "sift",
            "--labels",
            labels,
            "--dataset",
            &s(&map),
            "--models",
            &s(&models()),
            "--out",
            &s(&sim),
        ]);
        let m = meta(&sim);
        assert_eq!(
            (m["kind"].as_str(), m["input"].as_str(), m["rotation"].as_str()),
            (Some("sim"), Some("mask"), Some("ellipse"))
        );
        let (train, val) = (m["train"].as_u64().unwrap() as usize, m["val"].as_u64().unwrap() as usize);
        assert!(train >= 8 && val >= 4, "{labels}: {m}");
        assert_eq!(train % 4 + val % 4, 0, "{labels}: 4 patches per label");
        assert_eq!(npy_shape(&sim.join("train/patches.npy")), vec![train, 4, 64, 64]);
        assert_eq!(npy_shape(&sim.join("train/labels.npy")), vec![train]);
        assert_eq!(npy_shape(&sim.join("val/patches.npy")), vec![val, 4, 64, 64]);
    }
    // RGB patches for the ablation.
    let rgb = dir.path().join("sim-rgb");
    koala_ok(&[
        "train",
        "export",
        "sim",
        "--from",
        "sift",
        "--input",
        "rgb",
        "--dataset",
        &s(&map),
        "--models",
        &s(&models()),
        "--out",
        &s(&rgb),
    ]);
    let t = meta(&rgb)["train"].as_u64().unwrap() as usize;
    assert_eq!(npy_shape(&rgb.join("train/patches.npy")), vec![t, 3, 64, 64]);

    // Full-resolution patches (128 samples over the 64 px radius): the same patches as 64.
    let full = dir.path().join("sim-128");
    let export_sized = |size: &str, out: &Path| {
        [
            "train",
            "export",
            "sim",
            "--from",
            "sift",
            "--patch-size",
            size,
            "--dataset",
            &s(&map),
            "--models",
            &s(&models()),
            "--out",
            &s(out),
        ]
        .map(str::to_owned)
    };
    let args = export_sized("128", &full);
    koala_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let m = meta(&full);
    assert_eq!(m["patch_size"], 128, "{m}");
    assert_eq!(m["train"], meta(&dir.path().join("sim-clusters"))["train"], "the same labels as at 64");
    assert_eq!(npy_shape(&full.join("train/patches.npy"))[1..], [4, 128, 128]);
    // A side the net's two 2x2 poolings cannot take.
    let bad = dir.path().join("sim-bad");
    let args = export_sized("66", &bad);
    let err = koala_err(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(err.contains("patch_size") && err.contains("66"), "{err}");
    assert!(!bad.exists(), "nothing is left under the output name");

    // Bad inputs: an unknown source, a missing model.
    let err =
        koala_err(&["train", "export", "sim", "--from", "sim-7", "--dataset", &s(&map), "--out", &s(&rgb)]);
    assert!(err.contains("--from") && err.contains("sim-7"), "{err}");
    let err = koala_err(&[
        "train",
        "export",
        "sim",
        "--from",
        "sim-1",
        "--dataset",
        &s(&map),
        "--models",
        &s(dir.path()),
        "--out",
        &s(&rgb),
    ]);
    assert!(err.contains("seg.onnx"), "{err}");
}

#[test]
fn seg_export_refuses_a_dataset_without_class_masks() {
    let dir = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    // The tiny fixture without labels.
    let text = std::fs::read_to_string(tiny_scenario()).unwrap().replace("labels = true", "labels = false");
    let scenario = dir.path().join("nolabels.toml");
    std::fs::write(&scenario, text).unwrap();
    let data = dir.path().join("data");
    koala_ok(&["synth", "--scenario", &s(&scenario), "--out", &s(&data), "--runs", "eval"]);
    let out = dir.path().join("seg");
    let err =
        koala_err(&["train", "export", "seg", "--dataset", &s(&data.join("eval.mcap")), "--out", &s(&out)]);
    assert!(err.contains("eval.mcap") && err.contains("class mask"), "{err}");
    assert!(!out.exists(), "nothing is left under the output name");
}

/// The workspace's trainer Python (the one `koala train` picks by default). The test that
/// needs it is ignored by default; run with `--ignored` (CI does), a missing requirement fails.
fn trainer_python() -> PathBuf {
    let py = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    let ok = std::process::Command::new(&py)
        .args(["-c", "import jax, optax, onnx, onnxruntime"])
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(ok, "{} cannot import the trainer's requirements (train/requirements.txt)", py.display());
    py
}

#[test]
#[ignore = "needs the trainer's Python (.venv with train/requirements.txt); CI runs it with --ignored"]
fn train_sim_exports_trains_and_writes_a_model_koala_map_loads() {
    let py = trainer_python();
    let dir = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    let map = synth_train_tiny(dir.path());

    // --out in a folder that does not exist yet: koala creates it.
    let models_out = dir.path().join("new/models");
    let model = models_out.join("sim-1.onnx");
    koala_ok(&[
        "train",
        "sim",
        "--from",
        "sift",
        "--dataset",
        &s(&map),
        "--work",
        &s(&dir.path().join("work")),
        "--models",
        &s(&models()),
        "--python",
        &s(&py),
        "--steps",
        "4",
        "--out",
        &s(&model),
        "--",
        "--clusters-per-batch",
        "4",
        "--eval-every",
        "2",
        "--quiet",
    ]);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(models_out.join("sim-1.report.json")).unwrap())
            .unwrap();
    assert_eq!((report["kind"].as_str(), report["name"].as_str()), (Some("sim"), Some("sim-1")));
    assert_eq!(report["steps_run"], 4, "{report}");
    assert!(report["best_val_loss"].as_f64().is_some_and(f64::is_finite), "{report}");

    // The new model plugs in: a SEG-SIM-1 map is built with it.
    std::fs::copy(models().join("seg.onnx"), models_out.join("seg.onnx")).unwrap();
    let out = dir.path().join("m.koalamap");
    koala_ok(&[
        "map",
        "--dataset",
        &s(&map),
        "--method",
        "seg-sim-1",
        "--models",
        &s(&models_out),
        "--out",
        &s(&out),
    ]);
    assert!(out.is_file());
}

/// SIM labels are taken one floor at a time: two floors mapped at the same place (the same
/// seed, another recipe) give the labels of each exported alone, side by side, where one
/// clustering of both joined keypoints of different floors (1 413 labels against 477 + 1 035
/// when this test was written).
#[test]
fn sim_labels_are_taken_one_floor_at_a_time() {
    let dir = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    let a = synth_train_tiny(&dir.path().join("a"));
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/train-tiny.toml");
    let other = dir.path().join("other.toml");
    let text = std::fs::read_to_string(&fixture).unwrap();
    std::fs::write(&other, format!("{text}\n[floor]\ncoloured_fraction = 0.2\n")).unwrap();
    let data = dir.path().join("b/data");
    koala_ok(&["synth", "--scenario", &s(&other), "--out", &s(&data)]);
    let b = data.join("map.mcap");
    let export = |labels: &str, datasets: &[&Path], out: &str| {
        let out = dir.path().join(out);
        let mut args: Vec<String> =
            ["train", "export", "sim", "--from", "sift", "--labels", labels, "--models"]
                .map(str::to_owned)
                .to_vec();
        args.push(s(&models()));
        for d in datasets {
            args.extend(["--dataset".to_owned(), s(d)]);
        }
        args.extend(["--out".to_owned(), s(&out)]);
        koala_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
        let m = meta(&out);
        (m["label_count"].as_u64().unwrap(), m["floors"].as_u64().unwrap(), m["keypoints"].as_u64().unwrap())
    };
    // The training chain's labels (clusters of SIFT here); granule-id labels are grouped by
    // the same floors (`training/labels.rs`).
    let (la, fa, ka) = export("clusters", &[&a], "sim-a");
    let (lb, fb, kb) = export("clusters", &[&b], "sim-b");
    let (lab, fab, kab) = export("clusters", &[&a, &b], "sim-ab");
    assert_eq!((fa, fb, fab), (1, 1, 2));
    assert_eq!(kab, ka + kb);
    assert_eq!(lab, la + lb, "{la} + {lb} labels alone, {lab} together");
}
