//! `koala bench knn` end to end, and the `[estimate] index` / `min_inliers` settings of a
//! scenario file.

use std::path::Path;

use crate::util::{koala_err, koala_ok, tiny_scenario};

/// Writes a float32 `[n, d]` `.npy` file (format 1.0) with `descr`.
fn write_npy(path: &Path, descr: &str, n: usize, d: usize, value: impl Fn(usize, usize) -> f32) {
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': ({n}, {d}), }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for i in 0..n {
        for j in 0..d {
            bytes.extend_from_slice(&value(i, j).to_le_bytes());
        }
    }
    std::fs::write(path, bytes).unwrap();
}

fn rows(report: &serde_json::Value, data: &str) -> Vec<serde_json::Value> {
    report["rows"].as_array().unwrap().iter().filter(|r| r["data"] == data).cloned().collect()
}

/// The exact row has recall 1; the IVF row probing every list finds exactly the exact answers.
fn check_set(rows: &[serde_json::Value], n: u64, dim: u64, queries: u64) {
    assert!(rows.len() >= 3, "{rows:?}");
    for r in rows {
        assert_eq!(
            (r["n"].as_u64(), r["dim"].as_u64(), r["queries"].as_u64()),
            (Some(n), Some(dim), Some(queries))
        );
        let recall = r["recall"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&recall));
        assert!(r["median_us"].as_f64().unwrap() > 0.0);
        assert!(r["p95_us"].as_f64().unwrap() >= r["median_us"].as_f64().unwrap());
    }
    assert_eq!(rows[0]["index"], "exact");
    assert_eq!(rows[0]["recall"], 1.0);
    let all =
        rows.iter().find(|r| r["index"] == "ivf" && r["nprobe"] == r["nlist"]).expect("an all-lists row");
    assert_eq!((all["recall"].as_f64(), all["top1"].as_f64()), (Some(1.0), Some(1.0)));
    // Probing more lists of IVF-Flat scans a superset of the rows, with exact distances, so
    // recall cannot fall as nprobe grows.
    let mut flat: Vec<(u64, f64)> = rows
        .iter()
        .filter(|r| r["index"] == "ivf" && r["nprobe"].is_u64())
        .map(|r| (r["nprobe"].as_u64().unwrap(), r["recall"].as_f64().unwrap()))
        .collect();
    flat.sort_by_key(|&(p, _)| p);
    assert!(flat.first().is_some_and(|&(p, _)| p == 1), "an nprobe 1 row: {flat:?}");
    assert!(flat.windows(2).all(|w| w[1].1 >= w[0].1 - 1e-12), "recall falls with nprobe: {flat:?}");
}

#[test]
fn bench_knn_reports_random_and_npy_data() {
    let dir = tempfile::tempdir().unwrap();
    let npy = dir.path().join("desc.npy");
    // Clustered rows: 20 directions, small per-row wiggles.
    write_npy(&npy, "<f4", 3000, 16, |i, j| {
        ((i % 20 * 7 + j) as f32 * 0.9).sin() + 0.05 * ((i * 31 + j) as f32).cos()
    });
    let out = dir.path().join("report");
    let text = koala_ok(&[
        "--json",
        "bench",
        "knn",
        "--sizes",
        "3000",
        "--dims",
        "8",
        "--queries",
        "40",
        "--k",
        "5",
        "--nprobe",
        "1,4,100000",
        "--descriptors",
        npy.to_str().unwrap(),
        "--no-scenario",
        "--no-peer",
        "--out",
        out.to_str().unwrap(),
    ]);
    let report: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(report["k"], 5);
    check_set(&rows(&report, "random"), 3000, 8, 40);
    // The file's 3000 rows: 40 held out as queries.
    check_set(&rows(&report, "desc.npy"), 2960, 16, 40);
    // Written atomically beside each other, the same report.
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("bench-knn.json")).unwrap()).unwrap();
    assert_eq!(written["rows"], report["rows"]);
    let md = std::fs::read_to_string(out.join("bench-knn.md")).unwrap();
    assert!(md.contains("| random | 3000 | 8 | **exact (auto)** |"), "{md}");
    assert!(md.contains("| desc.npy | 2960 | 16 | ivf "), "{md}");
    assert!(
        std::fs::read_dir(&out).unwrap().all(|e| !e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .contains("partial"))
    );
}

#[test]
fn bench_knn_measures_the_sift_descriptors_of_a_scenario() {
    let dir = tempfile::tempdir().unwrap();
    let text = koala_ok(&[
        "--json",
        "bench",
        "knn",
        "--sizes",
        "200",
        "--dims",
        "4",
        "--queries",
        "30",
        "--nprobe",
        "1,100000",
        "--scenario",
        tiny_scenario().to_str().unwrap(),
        "--no-peer",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    let report: serde_json::Value = serde_json::from_str(&text).unwrap();
    let real = rows(&report, "tiny SIFT");
    assert!(!real.is_empty(), "{report}");
    let n = real[0]["n"].as_u64().unwrap();
    assert!(n > 100, "{n} mapping descriptors");
    check_set(&real, n, 128, 30);
    assert!(real.iter().all(|r| r["source"] == "real"));
}

/// The SIM-3 rows of a scenario, saved and measured again from the files, with a bootstrap
/// extension, a prefix, and usearch's rows when the reference Python (`KOALA_PYREF`, as CI
/// sets it) is given.
#[test]
fn bench_knn_measures_sim3_descriptors_saves_them_and_runs_the_peer() {
    let dir = tempfile::tempdir().unwrap();
    let saved = dir.path().join("saved");
    let tiny = tiny_scenario();
    let common = [
        "--json",
        "bench",
        "knn",
        "--sizes",
        "100",
        "--dims",
        "4",
        "--queries",
        "30",
        "--nprobe",
        "1,4,100000",
    ];
    let mut args: Vec<&str> = common.to_vec();
    args.extend(["--no-scenario", "--no-peer", "--sim-scenario", tiny.to_str().unwrap()]);
    args.extend(["--save-descriptors", saved.to_str().unwrap(), "--out", dir.path().to_str().unwrap()]);
    let report: serde_json::Value = serde_json::from_str(&koala_ok(&args)).unwrap();
    let real = rows(&report, "tiny SIM-3");
    let n = real[0]["n"].as_u64().unwrap();
    assert!(n > 30, "{n} SIM-3 rows");
    check_set(&real, n, 30, real[0]["queries"].as_u64().unwrap());
    let rows_file = saved.join("tiny-SIM-3-rows.npy");
    let queries_file = saved.join("tiny-SIM-3-queries.npy");
    assert!(rows_file.is_file() && queries_file.is_file());

    // Again from the files: the same rows and recall, plus a prefix and a bootstrap to 3n.
    let three_n = (3 * n).to_string();
    let half = (n / 2).to_string();
    let mut args: Vec<&str> = common.to_vec();
    args.extend(["--no-scenario", "--descriptors", rows_file.to_str().unwrap()]);
    args.extend(["--query-descriptors", queries_file.to_str().unwrap()]);
    args.extend(["--real-prefixes", &half, "--extend-to", &three_n, "--peer-ef", "16,64"]);
    args.extend(["--out", dir.path().to_str().unwrap()]);
    let pyref = std::env::var_os("KOALA_PYREF").filter(|v| !v.is_empty());
    if pyref.is_none() {
        args.push("--no-peer");
    }
    let again: serde_json::Value = serde_json::from_str(&koala_ok(&args)).unwrap();
    let from_file = rows(&again, "tiny-SIM-3");
    let full: Vec<_> = from_file.iter().filter(|r| r["n"] == n).collect();
    let recalls = |rs: &[&serde_json::Value]| {
        rs.iter()
            .filter(|r| r["index"] != "exact" && r["nprobe"].is_u64())
            .map(|r| r["recall"].clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(recalls(&full), recalls(&real.iter().collect::<Vec<_>>()));
    assert!(from_file.iter().any(|r| r["n"] == n / 2), "the prefix set");
    let boot = rows(&again, "tiny-SIM-3 + bootstrap");
    assert!(!boot.is_empty() && boot.iter().all(|r| r["n"] == 3 * n && r["source"] == "real + bootstrap"));
    let notes = again["notes"].to_string();
    if pyref.is_some() {
        // CI installs usearch (scripts/requirements.txt): its rows must be there, with recall.
        let peer: Vec<_> =
            from_file.iter().chain(&boot).filter(|r| r["index"] == "usearch-hnsw-i8").collect();
        assert_eq!(peer.len(), 2 * 3, "two ef values on each of the three sets: {again}");
        assert!(
            peer.iter().all(|r| r["recall"].as_f64().unwrap() > 0.5 && r["batch_us"].as_f64().unwrap() > 0.0)
        );
        assert!(notes.contains("usearch 2."), "{notes}");
    } else {
        assert!(notes.contains("usearch not measured"), "{notes}");
    }
}

#[test]
fn bench_knn_names_the_bad_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let npy = dir.path().join("f64.npy");
    write_npy(&npy, "<f8", 10, 2, |_, _| 0.0);
    let args = ["bench", "knn", "--sizes", "10", "--dims", "2", "--no-scenario", "--descriptors"];
    let mut with_file: Vec<&str> = args.to_vec();
    with_file.push(npy.to_str().unwrap());
    with_file.extend(["--out", dir.path().to_str().unwrap()]);
    let err = koala_err(&with_file);
    assert!(err.contains("f64.npy") && err.contains("`descr`"), "{err}");
    let err = koala_err(&["bench", "knn", "--sizes", "0", "--no-scenario"]);
    assert!(err.contains("--sizes"), "{err}");
}

#[test]
fn scenario_files_carry_the_index_and_min_inliers() {
    let dir = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string(tiny_scenario()).unwrap();
    let good = dir.path().join("ivf.toml");
    std::fs::write(
        &good,
        format!(
            "{base}\n[estimate]\nmin_inliers = 12\nindex = {{ kind = \"ivf\", nlist = 64, nprobe = 8 }}\n"
        ),
    )
    .unwrap();
    let shown = koala_ok(&["scenario", "show", good.to_str().unwrap()]);
    assert!(shown.contains("min_inliers = 12"), "{shown}");
    assert!(
        shown.contains("kind = \"ivf\"") && shown.contains("nlist = 64") && shown.contains("nprobe = 8"),
        "{shown}"
    );
    // Without the keys: the defaults (auto index, no inlier threshold).
    let shown = koala_ok(&["scenario", "show", tiny_scenario().to_str().unwrap()]);
    assert!(shown.contains("kind = \"auto\"") && shown.contains("min_inliers = 0"), "{shown}");
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        format!("{base}\n[estimate]\nindex = {{ kind = \"ivf\", nlist = 4, nprobe = 5 }}\n"),
    )
    .unwrap();
    let err = koala_err(&["scenario", "show", bad.to_str().unwrap()]);
    assert!(err.contains("bad.toml") && err.contains("estimate.index.nprobe"), "{err}");
}

/// `koala bench`: every stage has a row with a positive time, on every backend available, and
/// the report names the frames it timed.
#[test]
fn bench_times_every_stage_of_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench");
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    koala_ok(&[
        "bench",
        "--frames",
        "2",
        "--map-points",
        "2000",
        "--no-opencv",
        "--jobs",
        "2",
        "--out",
        &s(&out),
    ]);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("bench.json")).unwrap()).unwrap();
    assert_eq!(report["frames"], 2);
    let rows = report["rows"].as_array().unwrap();
    let has = |stage: &str, backend: &str| {
        rows.iter().any(|r| r["stage"].as_str().unwrap().starts_with(stage) && r["backend"] == backend)
    };
    for backend in ["native", "tract"] {
        assert!(has("seg-sim-3 extraction", backend), "{backend}: {rows:?}");
        assert!(has("SEG network", backend) && has("SIM-3", backend), "{backend}: {rows:?}");
    }
    for stage in [
        "camera model",
        "koala synth end to end: run eval-a, 301 frames",
        "sift-sift",
        "censure-sift",
        "kNN, k = 20, 2000",
        "kNN, k = 20, 2000 SIFT map points, compact map",
        "mode + RANSAC",
        "localize one frame, seg-sim-3 end to end, compact map",
        "localize one frame, sift-sift end to end, compact map",
        "map building",
    ] {
        assert!(rows.iter().any(|r| r["stage"].as_str().unwrap().starts_with(stage)), "{stage}: {rows:?}");
    }
    for r in rows {
        let t = r["ms_per_frame"].as_f64().unwrap();
        assert!(t > 0.0 && t.is_finite(), "{r}");
        assert!((r["budget_ratio"].as_f64().unwrap() - t / (1000.0 / 60.0)).abs() < 1e-9, "{r}");
    }
    // The same map as a compact file, opened memory-mapped and searched with its stored index.
    assert!(has("kNN, k = 20, 2000 map points, compact map (IVF, 89 lists, 64 probed)", "-"), "{rows:?}");
    // Issue 12's targets, every item, each set against this run's rows: the map targets need
    // the 144 m² map, so at 2000 points they give no verdict but say how to get one.
    let targets = report["targets"].as_array().unwrap();
    for item in 1..=7 {
        assert!(targets.iter().any(|t| t["item"] == item), "item {item}: {targets:?}");
    }
    let target = |item: u64, name: &str| {
        targets.iter().find(|t| t["item"] == item && t["target"].as_str().unwrap().contains(name)).unwrap()
    };
    // A verdict, whichever it is (speed is measured here, never asserted).
    assert!(["met", "missed"].contains(&target(1, "camera")["status"].as_str().unwrap()), "{targets:?}");
    assert!(target(1, "camera")["where_time_goes"].as_str().unwrap().contains("exposure + rolling shutter"));
    assert_eq!(target(4, "kNN")["status"], "not-measured");
    assert!(target(4, "kNN")["where_time_goes"].as_str().unwrap().contains("--map-points 5000000"));
    assert_eq!(target(5, "SIFT against")["status"], "not-measured", "no OpenCV in this run");
    assert!(target(2, "koala synth")["factor"].as_f64().unwrap() > 0.0);
    let md = std::fs::read_to_string(out.join("bench.md")).unwrap();
    assert!(md.contains("| seg-sim-3 extraction | native |"), "{md}");
    assert!(md.contains("as a compact map") && md.contains("bytes a point on disk"), "{md}");
    assert!(md.contains("OpenCV not measured"), "{md}");
    assert!(
        md.contains("## Issue 12's targets") && md.contains("| 1 | camera model, full, one core |"),
        "{md}"
    );

    // An unknown scenario is refused, naming it.
    let e = koala_err(&["bench", "--scenario", "no-such-scenario", "--frames", "1", "--out", &s(&out)]);
    assert!(e.contains("no-such-scenario"), "{e}");
}
