//! `koala map --from-floor`: a map straight from the floor model, end to end.

use std::path::Path;

use koala_localize::{Map, MapSource};

use crate::util::{koala, koala_err, koala_ok, tiny_scenario};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The tiny scenario's mapping rectangle (0.1 × 0.05 m) as a floor map: every keypoint inside
/// it once, one member each, the map saying where it came from; the same bytes on one thread;
/// `koala localize` names the source, and localizes the tiny evaluation frames inside the region;
/// `--compact` writes the bytes of `koala map compact` on it.
#[test]
fn a_floor_map_covers_its_region_once_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = tiny_scenario();
    let out = dir.path().join("floor.koalamap");
    let run = koala(&["map", "--from-floor", "--scenario", s(&scenario), "--out", s(&out)]);
    let log = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{log}");
    assert!(log.contains("from the floor model of [0.000, 0.100] × [0.000, 0.050] m"), "{log}");
    let map = Map::load(&out).unwrap();
    let MapSource::Floor { region_m, view_step_m, heading_rad, speed_m_s } = map.stats.source.clone() else {
        panic!("{:?}", map.stats.source)
    };
    assert_eq!(region_m, [0.0, 0.0, 0.1, 0.05]);
    assert_eq!((heading_rad, speed_m_s), (0.0, 0.2), "the mapping run's speed");
    let views = (0.1 / view_step_m[0]).ceil() * (0.05 / view_step_m[1]).ceil();
    assert_eq!(map.stats.frames, views as u64);
    assert_eq!(map.stats.clusters, map.keypoints.len() as u64);
    assert!(map.stats.keypoints >= map.stats.clusters, "{:?}", map.stats);
    // SEG keeps about 3 keypoints a cm² of this floor: 50 cm² gives a hundred or more.
    assert!(map.keypoints.len() > 60, "{}", map.keypoints.len());
    for k in &map.keypoints {
        let [x, y] = k.position_in_world_m;
        assert!((0.0..0.1).contains(&x) && (0.0..0.05).contains(&y), "{k:?}");
        assert_eq!((k.member_count, k.spread_m), (1, 0.0));
    }
    // No two points of one granule: distinct keypoints lie apart (a duplicate from two
    // overlapping views would sit within a fraction of a millimetre of its twin).
    let mut xs: Vec<[f64; 2]> = map.keypoints.iter().map(|k| k.position_in_world_m).collect();
    xs.sort_by(|a, b| a[0].total_cmp(&b[0]));
    for (i, a) in xs.iter().enumerate() {
        for b in xs[i + 1..].iter().take_while(|b| b[0] - a[0] < 2e-4) {
            assert!((a[1] - b[1]).abs() >= 2e-4, "{a:?} and {b:?}");
        }
    }

    // The same bytes on one thread.
    let one = dir.path().join("one.koalamap");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_koala"))
        .args(["map", "--from-floor", "--scenario", s(&scenario), "--out", s(&one)])
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&one).unwrap());

    // `koala map compare`: against itself every keypoint has its partner, at no distance.
    let c = koala_ok(&["--json", "map", "compare", "--map", s(&out), "--with", s(&one)]);
    let c: serde_json::Value = serde_json::from_str(&c).unwrap();
    let n = map.keypoints.len() as u64;
    assert_eq!((c["keypoints"][0].as_u64(), c["matched"][1].as_u64()), (Some(n), Some(n)), "{c}");
    assert_eq!(c["position_error_m"][0], 0.0, "{c}");
    assert_eq!(c["sources"][0], "floor model", "{c}");

    // Localizing against it names the source.
    let data = dir.path().join("data");
    koala_ok(&["synth", "--scenario", s(&scenario), "--runs", "eval", "--out", s(&data)]);
    let pred = dir.path().join("pred.csv");
    let eval = data.join("eval.mcap");
    let run = koala(&["localize", "--map", s(&out), "--dataset", s(&eval), "--out", s(&pred)]);
    let log = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success() && log.contains("full map built from floor model"), "{log}");
    let json = koala_ok(&["--json", "localize", "--map", s(&out), "--dataset", s(&eval), "--out", s(&pred)]);
    let json: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(json["map_source"], "floor model", "{json}");

    // `--compact` streams the chunks into the bytes `koala map compact` makes of the full map,
    // its temporary chunks removed; with `--checkpoints` they are kept and read back.
    let compacted = dir.path().join("compacted.koalamap");
    koala_ok(&["map", "compact", "--map", s(&out), "--out", s(&compacted)]);
    let streamed = dir.path().join("out/streamed.koalamap");
    koala_ok(&["map", "--from-floor", "--compact", "--scenario", s(&scenario), "--out", s(&streamed)]);
    assert!(std::fs::read(&streamed).unwrap() == std::fs::read(&compacted).unwrap(), "the bytes differ");
    assert_eq!(std::fs::read_dir(dir.path().join("out")).unwrap().count(), 1, "no chunk folder left");
    let chunks = dir.path().join("chunks");
    for _ in 0..2 {
        let args = ["--checkpoints", s(&chunks), "--views-per-chunk", "4"];
        koala_ok(
            &[
                &["map", "--from-floor", "--compact", "--scenario", s(&scenario), "--out", s(&streamed)],
                &args[..],
            ]
            .concat(),
        );
        assert!(std::fs::read(&streamed).unwrap() == std::fs::read(&compacted).unwrap(), "the bytes differ");
    }
    assert!(std::fs::read_dir(&chunks).unwrap().count() > 2, "the chunks are kept");
    let run = koala(&["localize", "--map", s(&streamed), "--dataset", s(&eval), "--out", s(&pred)]);
    let log = String::from_utf8_lossy(&run.stderr);
    assert!(
        run.status.success() && log.contains("compact map (memory-mapped) built from floor model"),
        "{log}"
    );
}

#[test]
fn floor_map_flags_are_checked() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.koalamap");
    let out = s(&out);
    // --from-floor needs a scenario, and takes no datasets.
    let e = koala_err(&["map", "--from-floor", "--out", out]);
    assert!(e.contains("--scenario"), "{e}");
    let e =
        koala_err(&["map", "--from-floor", "--scenario", "ci-small", "--dataset", "x.mcap", "--out", out]);
    assert!(e.contains("--dataset") && e.contains("--from-floor"), "{e}");
    // --compact is for floor maps, and writes one file, not a shard's chunks.
    let e = koala_err(&["map", "--compact", "--dataset", "x.mcap", "--out", out]);
    assert!(e.contains("--compact") && e.contains("--from-floor"), "{e}");
    let e = koala_err(&[
        "map",
        "--from-floor",
        "--compact",
        "--scenario",
        "ci-small",
        "--shard",
        "0/2",
        "--out",
        out,
    ]);
    assert!(e.contains("--compact") && e.contains("--shard"), "{e}");
    // A region that is not a rectangle is refused, naming it.
    let e =
        koala_err(&["map", "--from-floor", "--scenario", "ci-small", "--region", "0,0,-1,1", "--out", out]);
    assert!(e.contains("--region") && e.contains("above"), "{e}");
    let e = koala_err(&["map", "--from-floor", "--scenario", "ci-small", "--region", "0,0,1", "--out", out]);
    assert!(e.contains("x_min,y_min,x_max,y_max"), "{e}");
    // A region too large for one map is refused before anything renders.
    let e = koala_err(&[
        "map",
        "--from-floor",
        "--scenario",
        "ci-small",
        "--region",
        "0,0,9000,9000",
        "--out",
        out,
    ]);
    assert!(e.contains("views, more than"), "{e}");
}

/// Sharded and resumed floor maps: two shards' chunks assemble into the one-process bytes; a
/// build killed (-9) mid-way goes on from its kept chunks to the same bytes; a folder or a chunk
/// made for another map, or a damaged chunk, is refused.
#[test]
fn floor_maps_shard_and_resume_to_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = tiny_scenario();
    let sc = s(&scenario);
    let whole = dir.path().join("whole.koalamap");
    koala_ok(&["map", "--from-floor", "--scenario", sc, "--out", s(&whole)]);
    let whole = std::fs::read(&whole).unwrap();

    // Two shards of 2-view chunks, then the assembly.
    let chunks = dir.path().join("chunks");
    for shard in ["0/2", "1/2"] {
        koala_ok(&[
            "map",
            "--from-floor",
            "--scenario",
            sc,
            "--views-per-chunk",
            "2",
            "--shard",
            shard,
            "--out",
            s(&chunks),
        ]);
    }
    let assembled = dir.path().join("assembled.koalamap");
    let args =
        ["map", "--from-floor", "--scenario", sc, "--views-per-chunk", "2", "--checkpoints", s(&chunks)];
    koala_ok(&[&args[..], &["--out", s(&assembled)]].concat());
    assert_eq!(std::fs::read(&assembled).unwrap(), whole);

    // Killed after a chunk or two, then the same command again.
    let resumed_dir = dir.path().join("resume");
    let resumed = dir.path().join("resumed.koalamap");
    let run_args = [
        "map",
        "--from-floor",
        "--scenario",
        sc,
        "--views-per-chunk",
        "1",
        "--checkpoints",
        s(&resumed_dir),
        "--out",
        s(&resumed),
    ];
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_koala"))
        .args(run_args)
        .env("RAYON_NUM_THREADS", "1")
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let chunk_files = || {
        std::fs::read_dir(&resumed_dir)
            .map(|d| {
                d.filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().ends_with(".koalachunk"))
                    .count()
            })
            .unwrap_or(0)
    };
    let t = std::time::Instant::now();
    while chunk_files() < 2 && t.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    let kept = chunk_files();
    assert!(kept >= 2, "{kept} chunks kept before the kill");
    let out = koala(&run_args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read(&resumed).unwrap(), whole, "resumed after {kept} of 9 chunks");
    // It says what it resumed from, and its rate leaves out the views read back.
    let log = String::from_utf8_lossy(&out.stderr);
    let said = format!(
        "resuming: {kept} of 9 views are in chunks kept from before and are read back; {} views to render",
        9 - kept
    );
    assert!(log.contains(&said), "{log}");
    assert!(log.contains(&format!("{kept} kept from before")), "{log}");

    // Another map's folder is refused, naming what differs.
    let e = koala_err(&[
        "map",
        "--from-floor",
        "--scenario",
        sc,
        "--views-per-chunk",
        "3",
        "--checkpoints",
        s(&chunks),
        "--out",
        s(&assembled),
    ]);
    assert!(e.contains("key.json") && e.contains("views_per_chunk"), "{e}");
    // A whole chunk (its checksum right) whose keypoints this binary does not give again, as
    // from a renderer changed since, is refused by the audit of every chunk read back, naming
    // the file.
    let first = chunks.join("views.00000000.koalachunk");
    let kept_bytes = std::fs::read(&first).unwrap();
    std::fs::write(&first, resigned_with_another_descriptor(&kept_bytes)).unwrap();
    let e = koala_err(&[&args[..], &["--out", s(&assembled)]].concat());
    assert!(e.contains("views.00000000.koalachunk") && e.contains("another renderer"), "{e}");
    assert!(e.contains("another descriptor"), "{e}");
    std::fs::write(&first, &kept_bytes).unwrap();
    // Every chunk read back is checked, not only the first: chunk 1, made by the other shard.
    let second = chunks.join("views.00000001.koalachunk");
    let second_bytes = std::fs::read(&second).unwrap();
    std::fs::write(&second, resigned_with_another_descriptor(&second_bytes)).unwrap();
    let e = koala_err(&[&args[..], &["--out", s(&assembled)]].concat());
    assert!(e.contains("views.00000001.koalachunk") && e.contains("another renderer"), "{e}");
    std::fs::write(&second, &second_bytes).unwrap();
    koala_ok(&[&args[..], &["--out", s(&assembled)]].concat());
    assert_eq!(std::fs::read(&assembled).unwrap(), whole);
    // A damaged chunk is refused, naming the file.
    let mut bytes = std::fs::read(&first).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 1;
    std::fs::write(&first, bytes).unwrap();
    let e = koala_err(&[&args[..], &["--out", s(&assembled)]].concat());
    assert!(e.contains("views.00000000.koalachunk") && e.contains("checksum"), "{e}");
}

/// A chunk file's bytes with the last bit of its first descriptor value flipped and its
/// checksum made right again (the layout of `ChunkStore::save`: magic, header length, JSON
/// header, f64 positions, f32 descriptors, SHA-256).
fn resigned_with_another_descriptor(bytes: &[u8]) -> Vec<u8> {
    use sha2::Digest;
    let header_len = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[16..16 + header_len]).unwrap();
    let kept = header["kept"].as_u64().unwrap() as usize;
    assert!(kept > 0, "chunk 0 keeps keypoints: {header}");
    let mut body = bytes[..bytes.len() - 32].to_vec();
    body[16 + header_len + kept * 16] ^= 1;
    let sum = sha2::Sha256::digest(&body);
    body.extend_from_slice(&sum);
    body
}

/// Several methods in one pass (`--method seg-sim-1,sift-sift,seg-sim-3`): one map each in the
/// `--out` folder, each the bytes of its build alone. With `--checkpoints`, each method keeps its
/// chunks in its own sub-folder, so the chunks of a method built before (here seg-sim-3's,
/// alone, moved into its sub-folder) are read back, not rendered again. `--compact` writes each
/// method's compact map, the bytes of its compact build alone. A map from datasets takes one
/// method.
#[test]
fn several_methods_map_in_one_pass_to_their_own_bytes() {
    use std::os::unix::fs::MetadataExt;
    let dir = tempfile::tempdir().unwrap();
    let scenario = tiny_scenario();
    let sc = s(&scenario);
    let methods = ["seg-sim-1", "sift-sift", "seg-sim-3"];
    let base = ["map", "--from-floor", "--scenario", sc, "--views-per-chunk", "4"];
    let alone: Vec<Vec<u8>> = methods
        .iter()
        .map(|m| {
            let out = dir.path().join(format!("{m}-alone.koalamap"));
            koala_ok(&[&base[..], &["--method", m, "--out", s(&out)]].concat());
            std::fs::read(out).unwrap()
        })
        .collect();

    // seg-sim-3's chunks from a build alone, moved where a several-method build keeps them.
    let chunks = dir.path().join("chunks");
    let sim3 = chunks.join("seg-sim-3");
    let once = dir.path().join("once.koalamap");
    koala_ok(&[&base[..], &["--checkpoints", s(&sim3), "--out", s(&once)]].concat());
    let first = sim3.join("views.00000000.koalachunk");
    let inode = std::fs::metadata(&first).unwrap().ino();

    let maps = dir.path().join("maps");
    let list = methods.join(",");
    let run = [&base[..], &["--method", &list, "--checkpoints", s(&chunks), "--out", s(&maps)]].concat();
    koala_ok(&run);
    for (m, want) in methods.iter().zip(&alone) {
        let got = std::fs::read(maps.join(format!("{m}.koalamap"))).unwrap();
        assert!(&got == want, "{m}: the one-pass map differs from its build alone");
        assert!(chunks.join(m).join("key.json").is_file(), "{m}'s chunk folder");
    }
    assert_eq!(std::fs::metadata(&first).unwrap().ino(), inode, "seg-sim-3's kept chunk was rendered again");

    // Compact maps of two of them from the same chunks, against each compact build alone.
    let compact = dir.path().join("compact");
    let two = "seg-sim-1,seg-sim-3";
    koala_ok(
        &[&base[..], &["--compact", "--method", two, "--checkpoints", s(&chunks), "--out", s(&compact)]]
            .concat(),
    );
    for m in ["seg-sim-1", "seg-sim-3"] {
        let one = dir.path().join(format!("{m}-compact-alone.koalamap"));
        koala_ok(&[&base[..], &["--compact", "--method", m, "--out", s(&one)]].concat());
        let got = std::fs::read(compact.join(format!("{m}.koalamap"))).unwrap();
        assert!(got == std::fs::read(&one).unwrap(), "{m}: compact maps differ");
    }

    let e = koala_err(&["map", "--dataset", "x.mcap", "--method", "seg-sim-1,seg-sim-3", "--out", s(&once)]);
    assert!(e.contains("--method") && e.contains("--from-floor"), "{e}");
    let e = koala_err(&[&base[..], &["--method", "seg-sim-3,seg-sim-3", "--out", s(&maps)]].concat());
    assert!(e.contains("--method") && e.contains("twice"), "{e}");
}
