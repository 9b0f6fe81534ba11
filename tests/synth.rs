//! `koala synth`: determinism over jobs and shards, resume, both formats, bad files.

use std::path::Path;

use koala_synth::dataset::{DatasetFormat, DatasetReader, RunKind};

use crate::util::{koala_err, koala_ok, mapping_runs, tiny_scenario, tree_digest};

fn synth(out: &Path, extra: &[&str]) -> serde_json::Value {
    let scenario = tiny_scenario();
    let mut args =
        vec!["--json", "synth", "--scenario", scenario.to_str().unwrap(), "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    serde_json::from_str(&koala_ok(&args)).expect("synth --json prints JSON")
}

#[test]
fn a_second_writer_into_a_locked_output_folder_is_refused_naming_the_holder() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let lock = koala_scenarios::outputs::OutputLock::acquire(&out).unwrap();
    let scenario = tiny_scenario();
    let (scenario, out_s) = (scenario.to_str().unwrap(), out.to_str().unwrap());
    let holder = format!("process {}", std::process::id());
    let err = koala_err(&["synth", "--scenario", scenario, "--out", out_s, "--runs", "map-0"]);
    assert!(err.contains(&holder) && err.contains("--out"), "{err}");
    let err = koala_err(&["run", "--scenario", scenario, "--out", out_s, "--method", "sift-sift"]);
    assert!(err.contains(&holder), "{err}");
    // Nothing was written, and once the holder is gone the folder is free.
    drop(lock);
    let names: Vec<_> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names, [koala_scenarios::outputs::LOCK_FILE]);
    synth(&out, &["--runs", "map-0"]);
}

#[test]
fn identical_bytes_for_any_jobs_and_shards_and_after_resume() {
    let dir = tempfile::tempdir().unwrap();
    let one = dir.path().join("jobs1");
    let two = dir.path().join("jobs2");
    let sharded = dir.path().join("sharded");
    let resumed = dir.path().join("resumed");

    let summary = synth(&one, &["--jobs", "1"]);
    assert_eq!(summary["runs"].as_array().unwrap().len(), 3);
    let baseline = tree_digest(&one);
    // Three runs and the released (empty) output lock.
    assert_eq!(baseline.len(), 4, "{baseline:?}");
    assert!(std::fs::read(one.join(koala_scenarios::outputs::LOCK_FILE)).unwrap().is_empty());

    // Twice, and with another thread count: the same bytes.
    synth(&two, &["--jobs", "2"]);
    assert_eq!(tree_digest(&two), baseline, "--jobs 2 differs from --jobs 1");

    // The union of the shards is the full run.
    let s0 = synth(&sharded, &["--shard", "0/2"]);
    let s1 = synth(&sharded, &["--shard", "1/2"]);
    assert_eq!(s0["runs"].as_array().unwrap().len() + s1["runs"].as_array().unwrap().len(), 3);
    assert_eq!(tree_digest(&sharded), baseline, "shards differ from the unsharded run");

    // An interrupted synth: one run finished, another left half-written under its temporary
    // name. The rerun skips the finished run, replaces the partial one, and ends identical.
    synth(&resumed, &["--runs", "map-0"]);
    std::fs::write(resumed.join(".map-1.mcap.partial"), b"half a file").unwrap();
    let again = synth(&resumed, &[]);
    let skipped: Vec<bool> =
        again["runs"].as_array().unwrap().iter().map(|r| r["skipped"].as_bool().unwrap()).collect();
    assert_eq!(skipped, [true, false, false]);
    assert_eq!(tree_digest(&resumed), baseline, "the resumed output differs");

    // Resume verifies what it skips: a 0-byte run at the final name, or a run written from
    // another scenario (another seed), is refused with --overwrite as the way out (both used
    // to be "complete, skipped"); --overwrite then redoes them.
    let scenario = tiny_scenario();
    let (scenario, out) = (scenario.to_str().unwrap(), resumed.to_str().unwrap());
    std::fs::write(resumed.join("map-1.mcap"), b"").unwrap();
    let err = koala_err(&["synth", "--scenario", scenario, "--out", out]);
    assert!(err.contains("map-1.mcap") && err.contains("--overwrite"), "{err}");
    let reseeded = dir.path().join("seed8.toml");
    let toml = std::fs::read_to_string(scenario).unwrap().replace("seed = 7", "seed = 8");
    std::fs::write(&reseeded, toml).unwrap();
    let seed8 = dir.path().join("seed8");
    koala_ok(&[
        "synth",
        "--scenario",
        reseeded.to_str().unwrap(),
        "--out",
        seed8.to_str().unwrap(),
        "--runs",
        "eval",
    ]);
    std::fs::copy(seed8.join("eval.mcap"), resumed.join("eval.mcap")).unwrap();
    synth(&resumed, &["--overwrite", "--runs", "map-1"]);
    let err = koala_err(&["synth", "--scenario", scenario, "--out", out]);
    assert!(err.contains("eval.mcap") && err.contains("seed"), "{err}");
    synth(&resumed, &["--overwrite"]);
    assert_eq!(tree_digest(&resumed), baseline, "the output after --overwrite differs");
}

/// A frame image cut short is found only when it is decoded, after the reader moved on: the
/// error must still name the dataset and the frame.
#[test]
fn a_truncated_frame_image_in_a_folder_dataset_names_the_dataset_and_frame() {
    let dir = tempfile::tempdir().unwrap();
    synth(dir.path(), &["--format", "folder"]);
    let run = dir.path().join("eval");
    let map = dir.path().join("m.koalamap");
    let mut args = vec!["map", "--method", "sift-sift", "--out", map.to_str().unwrap(), "--dataset"];
    let mapping = mapping_runs(dir.path());
    args.extend(mapping.iter().map(String::as_str));
    koala_ok(&args);
    let png = run.join("frames/000000.png");
    let bytes = std::fs::read(&png).unwrap();
    std::fs::write(&png, &bytes[..bytes.len() / 2]).unwrap();
    let out = dir.path().join("p.csv");
    let err = koala_err(&[
        "localize",
        "--map",
        map.to_str().unwrap(),
        "--dataset",
        run.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(err.contains(run.to_str().unwrap()) && err.contains("frame 0"), "{err}");
    assert!(!out.exists());
}

#[test]
fn folder_format_reads_back_with_poses_and_masks() {
    let dir = tempfile::tempdir().unwrap();
    synth(dir.path(), &["--format", "folder", "--runs", "eval"]);
    let run = dir.path().join("eval");
    for file in ["calibration.json", "frames.csv", "poses_tum.txt", "poses.csv", "exact.csv", "mocap_tum.txt"]
    {
        assert!(run.join(file).is_file(), "{file} missing from the folder layout");
    }
    let reader = DatasetReader::open(&run).unwrap();
    assert_eq!(reader.format(), DatasetFormat::Folder);
    assert_eq!(reader.meta().run_kind, RunKind::Evaluation);
    let cal = &reader.meta().calibration;
    assert_eq!((cal.width_px, cal.height_px), (632, 480));
    assert!((cal.m_per_px_x / cal.m_per_px_y - (0.0495 / 632.0) / (0.028 / 480.0)).abs() < 1e-9, "{cal:?}");
    let frames: Vec<_> = reader.frames().collect::<Result<_, _>>().unwrap();
    assert_eq!(frames.len(), 6);
    for f in &frames {
        let recorded = f.world_from_camera_recorded.expect("recorded pose");
        let exact = f.world_from_camera_exact;
        // Mocap noise and latency keep the recorded pose within a centimetre of the truth.
        assert!((recorded[0] - exact[0]).hypot(recorded[1] - exact[1]) < 0.01, "{recorded:?} vs {exact:?}");
        assert_eq!(f.class_mask.as_ref().map(Vec::len), Some(632 * 480));
        assert_eq!(f.index % 12, 0, "frame_stride 12 keeps every 12th frame");
    }
    assert!(!reader.mocap().unwrap().is_empty());
}

#[test]
fn truncated_mcap_gives_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    synth(dir.path(), &["--runs", "eval"]);
    let file = dir.path().join("eval.mcap");
    let bytes = std::fs::read(&file).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let err = match DatasetReader::open(&cut) {
        Ok(reader) => reader.frames().find_map(Result::err).expect("a truncated file must not read cleanly"),
        Err(e) => e,
    };
    // Said as what it is, naming the file.
    let err = err.to_string();
    assert!(err.contains("cut.mcap") && err.contains("truncated or unfinished MCAP file"), "{err}");
}

/// Fault injection: `koala synth` and `koala map` killed with SIGKILL at several points, then
/// run again, give the same bytes as an uninterrupted run, and no temporary file is left or
/// taken as complete.
#[test]
fn killed_synth_and_map_resume_to_the_uninterrupted_bytes() {
    use std::process::{Command, Stdio};
    use std::time::Duration;
    let dir = tempfile::tempdir().unwrap();
    let scenario = tiny_scenario();
    let synth_args = |out: &Path| -> Vec<String> {
        ["synth", "--scenario", scenario.to_str().unwrap(), "--out", out.to_str().unwrap(), "--jobs", "1"]
            .map(str::to_owned)
            .to_vec()
    };
    let map_args = |data: &Path, out: &Path| -> Vec<String> {
        let mut a: Vec<String> =
            ["map", "--method", "sift-sift", "--out", out.to_str().unwrap(), "--dataset"]
                .map(str::to_owned)
                .to_vec();
        a.extend(mapping_runs(data));
        a
    };
    let run = |args: &[String]| {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        koala_ok(&args);
    };
    // Whether the kill landed while the command still ran.
    let kill_after = |args: &[String], after: Duration| -> bool {
        let mut child = Command::new(env!("CARGO_BIN_EXE_koala"))
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(after);
        let running = child.try_wait().unwrap().is_none();
        // SIGKILL on Unix; an error only if it already exited, which is a valid point too.
        let _ = child.kill();
        child.wait().unwrap();
        running
    };
    let no_temporaries = |d: &Path| {
        let left: Vec<_> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains("partial") || n.contains(".tmp-"))
            .collect();
        assert!(left.is_empty(), "temporaries left in {}: {left:?}", d.display());
    };

    let clean = dir.path().join("clean");
    let clock = std::time::Instant::now();
    run(&synth_args(&clean));
    let synth_time = clock.elapsed();
    let want = tree_digest(&clean);
    let clean_map = dir.path().join("clean.koalamap");
    let clock = std::time::Instant::now();
    run(&map_args(&clean, &clean_map));
    let map_time = clock.elapsed();
    let want_map = std::fs::read(&clean_map).unwrap();

    // Kill points spread over each command's own run time, so that they land mid-run on a
    // fast machine as on a slow one.
    let (mut synth_hits, mut map_hits) = (0, 0);
    for (i, fraction) in [0.1, 0.35, 0.65, 0.9].into_iter().enumerate() {
        let out = dir.path().join(format!("killed-{i}"));
        let after = synth_time.mul_f64(fraction);
        synth_hits += usize::from(kill_after(&synth_args(&out), after));
        run(&synth_args(&out));
        assert_eq!(tree_digest(&out), want, "synth killed after {after:?}, then resumed");
        no_temporaries(&out);

        let map = dir.path().join(format!("killed-{i}.koalamap"));
        let after = map_time.mul_f64(fraction);
        map_hits += usize::from(kill_after(&map_args(&clean, &map), after));
        if map.exists() {
            assert_eq!(std::fs::read(&map).unwrap(), want_map, "a map file exists only complete");
        }
        run(&map_args(&clean, &map));
        assert_eq!(std::fs::read(&map).unwrap(), want_map, "map killed after {after:?}, then rerun");
    }
    // The test killed something: at least one kill of each command landed mid-run.
    assert!(synth_hits > 0 && map_hits > 0, "kills that landed: synth {synth_hits}, map {map_hits}");
    no_temporaries(dir.path());
}
