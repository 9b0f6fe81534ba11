//! Property tests of every reader koala has: given a valid file with random mutations
//! (truncation, bit flips, byte overwrites, extreme numbers spliced into text, swapped
//! regions), each reader returns a value or an error, and never panics, aborts or hangs.
//!
//! proptest runs each with a fixed seed and a bounded number of cases, so a CI run is
//! reproducible and its time bounded; a failure prints the smallest mutation list found, and a
//! case that runs over a minute ends the run as a hang (a watchdog thread).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};
use std::thread::ThreadId;
use std::time::{Duration, Instant};

use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use sha2::{Digest, Sha256};

use crate::util::{koala_ok, mapping_runs, tiny_scenario};

/// The seed of every suite: the same cases on every run.
const SEED: [u8; 32] = *b"koala reader properties, seed 1\0";

/// Texts spliced into files: numbers at and beyond every limit, and words that are not
/// numbers.
const EXTREMES: &[&str] = &[
    "0",
    "-0",
    "-1",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e999",
    "4294967296",
    "18446744073709551616",
    "99999999999999999999999",
    "9007199254740993",
    "\"\"",
    "[]",
    "{}",
    "null",
    ",",
    "\n",
    "\"",
    "'",
    "\u{0}",
    "\u{fffd}",
];

/// One edit of a file.
#[derive(Clone, Debug)]
enum Mutation {
    /// Keep this share of the bytes.
    Truncate(Index),
    /// Flip one bit.
    Flip(Index, u8),
    /// Overwrite one byte.
    Set(Index, u8),
    /// Replace the number or word at a position (up to the next delimiter) by an extreme.
    Splice(Index, usize),
    /// Swap two regions of up to 16 bytes.
    Swap(Index, Index, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        1 => any::<Index>().prop_map(Mutation::Truncate),
        3 => (any::<Index>(), 0u8..8).prop_map(|(i, b)| Mutation::Flip(i, b)),
        2 => (any::<Index>(), any::<u8>()).prop_map(|(i, b)| Mutation::Set(i, b)),
        3 => (any::<Index>(), 0..EXTREMES.len()).prop_map(|(i, e)| Mutation::Splice(i, e)),
        1 => (any::<Index>(), any::<Index>(), 1usize..16).prop_map(|(a, b, n)| Mutation::Swap(a, b, n)),
    ]
}

fn apply(valid: &[u8], edits: &[Mutation]) -> Vec<u8> {
    let mut b = valid.to_vec();
    for m in edits {
        if b.is_empty() {
            break;
        }
        match m {
            Mutation::Truncate(i) => b.truncate(i.index(b.len())),
            Mutation::Flip(i, bit) => {
                let at = i.index(b.len());
                b[at] ^= 1 << bit;
            }
            Mutation::Set(i, v) => {
                let at = i.index(b.len());
                b[at] = *v;
            }
            Mutation::Splice(i, e) => {
                let at = i.index(b.len());
                let end = b[at..]
                    .iter()
                    .position(|c| b",:; \n\t=[]{}()\"".contains(c))
                    .map_or(b.len(), |p| at + p.max(1));
                b.splice(at..end, EXTREMES[*e].bytes());
            }
            Mutation::Swap(x, y, n) => {
                let (x, y) = (x.index(b.len()), y.index(b.len()));
                let (lo, hi) = (x.min(y), x.max(y));
                let n = (*n).min(hi - lo).min(b.len() - hi);
                for k in 0..n {
                    b.swap(lo + k, hi + k);
                }
            }
        }
    }
    b
}

/// A case that runs longer than this is a hang: the watchdog ends the test binary, naming it.
const CASE_LIMIT: Duration = Duration::from_secs(60);

/// The case each thread is running, and since when, for the watchdog.
fn running() -> &'static Mutex<HashMap<ThreadId, (Instant, String)>> {
    static RUNNING: OnceLock<Mutex<HashMap<ThreadId, (Instant, String)>>> = OnceLock::new();
    RUNNING.get_or_init(|| {
        std::thread::spawn(|| {
            loop {
                std::thread::sleep(Duration::from_secs(1));
                let Ok(cases) = running().lock() else { return };
                if let Some((_, name)) = cases.values().find(|(t, _)| t.elapsed() > CASE_LIMIT) {
                    // The hung case cannot be stopped from here, and a hang must not pass.
                    eprintln!("property test {name}: a case ran over {CASE_LIMIT:?}: a reader hangs");
                    std::process::exit(101);
                }
            }
        });
        Mutex::new(HashMap::new())
    })
}

/// Runs `read` on `cases` mutations of `valid` (1 to 4 edits each); a panic in `read` fails
/// the test with the smallest edit list proptest finds, and a case that runs over
/// [`CASE_LIMIT`] ends the run as a hang.
fn check(name: &str, valid: &[u8], cases: u32, read: impl Fn(&[u8])) {
    let config = Config { cases, failure_persistence: None, ..Config::default() };
    let mut runner = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &SEED));
    let me = std::thread::current().id();
    let result = runner.run(&prop::collection::vec(mutation(), 1..5), |edits| {
        if let Ok(mut r) = running().lock() {
            r.insert(me, (Instant::now(), name.to_owned()));
        }
        read(&apply(valid, &edits));
        if let Ok(mut r) = running().lock() {
            r.remove(&me);
        }
        Ok(())
    });
    if let Ok(mut r) = running().lock() {
        r.remove(&me);
    }
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
}

/// The tiny scenario's datasets (MCAP and folder), and a sift-sift map of them, made once.
struct Fixture {
    _dir: tempfile::TempDir,
    mcap: PathBuf,
    /// The map in the compact format (`koala map compact`).
    compact: PathBuf,
    folder: PathBuf,
    map: PathBuf,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let tiny = tiny_scenario();
        let mcap_dir = dir.path().join("mcap");
        let folder_dir = dir.path().join("folder");
        koala_ok(&["synth", "--scenario", tiny.to_str().unwrap(), "--out", mcap_dir.to_str().unwrap()]);
        let args = ["synth", "--scenario", tiny.to_str().unwrap(), "--runs", "eval", "--format", "folder"];
        let mut args = args.to_vec();
        args.extend(["--out", folder_dir.to_str().unwrap()]);
        koala_ok(&args);
        let map = dir.path().join("map.koalamap");
        let datasets = mapping_runs(&mcap_dir);
        let mut args = vec!["map", "--method", "sift-sift", "--out", map.to_str().unwrap(), "--dataset"];
        args.extend(datasets.iter().map(String::as_str));
        koala_ok(&args);
        let compact = dir.path().join("compact.koalamap");
        koala_ok(&["map", "compact", "--map", map.to_str().unwrap(), "--out", compact.to_str().unwrap()]);
        Fixture { mcap: mcap_dir.join("eval.mcap"), folder: folder_dir.join("eval"), map, compact, _dir: dir }
    })
}

/// Writes `bytes` to a fresh temporary file named `name` and runs `read` on its path.
fn with_file(name: &str, bytes: &[u8], read: impl FnOnce(&Path)) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    read(&path);
}

#[test]
fn scenario_toml_mutations_are_an_error_or_a_scenario() {
    let valid = koala_scenarios::load("ci-small").unwrap().to_toml().unwrap();
    check("scenario TOML", valid.as_bytes(), 256, |bytes| match std::str::from_utf8(bytes) {
        Ok(text) => {
            if let Ok(s) = koala_scenarios::Scenario::from_toml_str(text, Path::new("m.toml")) {
                // A valid scenario's TOML loads back to it.
                let again =
                    koala_scenarios::Scenario::from_toml_str(&s.to_toml().unwrap(), Path::new("m.toml"));
                assert_eq!(again.unwrap(), s);
            }
        }
        Err(_) => with_file("m.toml", bytes, |p| {
            let e = koala_scenarios::load(p.to_str().unwrap()).unwrap_err().to_string();
            assert!(e.contains("m.toml"), "{e}");
        }),
    });
}

#[test]
fn npy_mutations_are_an_error_or_a_matrix() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.npy");
    let values: Vec<f32> = (0..40 * 6).map(|i| (i as f32 * 0.37).sin()).collect();
    koala_scenarios::npy::write(&path, &[40, 6], &values).unwrap();
    let valid = std::fs::read(&path).unwrap();
    check("npy", &valid, 256, |bytes| {
        with_file("d.npy", bytes, |p| {
            if let Ok((v, n, d)) = koala_scenarios::npy::read_f32_matrix(p) {
                assert_eq!(v.len(), n * d);
            }
        });
    });
}

#[test]
fn predictions_csv_mutations_are_an_error_or_rows() {
    use koala_localize::FailureReason;
    use koala_scenarios::localization::{PredictionRow, write_predictions};
    // Written by koala itself: four poses and two failures.
    let rows: Vec<PredictionRow> = (0..6u64)
        .map(|i| {
            let failed = i % 3 == 2;
            PredictionRow {
                run: "eval".into(),
                index: i,
                t_s: i as f64 / 60.0,
                predicted: (!failed).then(|| [0.1 * i as f64, 0.2, -1.5]),
                keypoints: 40,
                matches: 20,
                inliers: 9 + i as usize,
                failure: failed.then_some(FailureReason::TooFewMatches { required: 3, actual: 2 }),
                extract_ms: 1.25,
                knn_ms: 0.3,
                ransac_ms: 0.05,
                matched_map_points: Vec::new(),
                inlier_mask: Vec::new(),
                keypoints_in_camera_m: Vec::new(),
            }
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    write_predictions(&dir.path().join("p.csv"), &rows).unwrap();
    let text = std::fs::read_to_string(dir.path().join("p.csv")).unwrap();
    let valid = text.into_bytes();
    with_file("p.csv", &valid, |p| {
        assert_eq!(koala_scenarios::localization::read_predictions(p).unwrap().len(), 6)
    });
    check("predictions CSV", &valid, 256, |bytes| {
        with_file("p.csv", bytes, |p| {
            if let Ok(rows) = koala_scenarios::localization::read_predictions(p) {
                for r in rows {
                    assert!(r.t_s.is_finite() && r.predicted.is_none_or(|v| v.iter().all(|x| x.is_finite())));
                }
            }
        });
    });
}

/// `bytes` with its trailing SHA-256 recomputed on every second length (koala's binary files
/// end with one), so that half the cases reach the parser behind the checksum.
fn resealed(bytes: &[u8]) -> Vec<u8> {
    let mut sealed = bytes.to_vec();
    if sealed.len() > 32 && sealed.len().is_multiple_of(2) {
        let body = sealed.len() - 32;
        let sum = Sha256::digest(&sealed[..body]);
        sealed[body..].copy_from_slice(&sum);
    }
    sealed
}

#[test]
fn map_file_mutations_are_an_error_or_a_finite_map() {
    let valid = std::fs::read(&fixture().map).unwrap();
    // Half the cases re-seal the checksum, so that the parser behind it is reached too.
    check("map file", &valid, 128, |bytes| {
        let sealed = resealed(bytes);
        with_file("m.koalamap", &sealed, |p| {
            if let Ok(map) = koala_localize::Map::load(p) {
                assert!(map.descriptors.data.iter().all(|v| v.is_finite()));
            }
        });
    });
}

#[test]
fn compact_map_mutations_are_an_error_or_a_map_that_queries() {
    use koala_localize::geometry::KnnIndex;
    let valid = std::fs::read(&fixture().compact).unwrap();
    check("compact map file", &valid, 128, |bytes| {
        let sealed = resealed(bytes);
        with_file("c.koalamap", &sealed, |p| {
            if let Ok(koala_localize::AnyMap::Compact(map)) = koala_localize::AnyMap::open(p) {
                // Whatever passed the checks must query and read back without a panic.
                let dim = map.index().dim();
                let q: Vec<f32> = (0..2 * dim).map(|i| ((i * 7) % 5) as f32 - 2.0).collect();
                for list in map.index().search(&q, 20).unwrap() {
                    for (j, d) in list {
                        assert!(map.position(j as usize).iter().all(|v| v.is_finite()) && d.is_finite());
                    }
                }
            }
        });
    });
}

#[test]
fn map_part_mutations_are_an_error_or_a_valid_part() {
    use koala_localize::{MapPart, Method, PixelCalibration};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.koalapart");
    let dim = 128;
    let part = MapPart {
        method: Method::SiftSift,
        calibration: PixelCalibration::paper(),
        models: Vec::new(),
        provenance: "koala map part test 0/1".into(),
        frame_ids: vec![7, 1 << 40, 3],
        keypoint_frames: vec![0, 0, 1, 2, 2],
        positions_in_world_m: (0..5).map(|i| [0.01 * f64::from(i), -0.02]).collect(),
        descriptors: (0..5 * dim).map(|i| (i % 13) as f32 / 13.0).collect(),
    };
    part.save(&path).unwrap();
    let valid = std::fs::read(&path).unwrap();
    // Half the cases re-seal the checksum, so that the parser behind it is reached too.
    check("map part", &valid, 128, |bytes| {
        let sealed = resealed(bytes);
        with_file("p.koalapart", &sealed, |p| {
            if let Ok(part) = MapPart::load(p) {
                part.validate().unwrap();
            }
        });
    });
}

/// Opens a dataset and reads every record of it.
fn read_all(path: &Path) {
    let Ok(reader) = koala_synth::dataset::DatasetReader::open(path) else { return };
    let _ = reader.mocap();
    for frame in reader.frames() {
        if frame.is_err() {
            return;
        }
    }
}

#[test]
fn mcap_mutations_are_an_error_or_a_dataset() {
    let valid = std::fs::read(&fixture().mcap).unwrap();
    check("MCAP", &valid, 64, |bytes| with_file("eval.mcap", bytes, read_all));
}

#[test]
fn folder_dataset_mutations_are_an_error_or_a_dataset() {
    let folder = &fixture().folder;
    let mut files: Vec<PathBuf> = Vec::new();
    let mut stack = vec![folder.clone()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() { stack.push(p) } else { files.push(p) }
        }
    }
    files.sort();
    // Every text file, and the first frame's image, in turn.
    let targets: Vec<&PathBuf> = files
        .iter()
        .filter(|p| p.extension().is_none_or(|e| e != "png") || p.to_string_lossy().contains("000000"))
        .collect();
    assert!(targets.len() >= 4, "{targets:?}");
    for target in targets {
        let valid = std::fs::read(target).unwrap();
        let rel = target.strip_prefix(folder).unwrap().to_path_buf();
        check(&format!("folder dataset {}", rel.display()), &valid, 48, |bytes| {
            let dir = tempfile::tempdir().unwrap();
            let copy = dir.path().join("eval");
            for f in &files {
                let to = copy.join(f.strip_prefix(folder).unwrap());
                std::fs::create_dir_all(to.parent().unwrap()).unwrap();
                std::fs::copy(f, &to).unwrap();
            }
            std::fs::write(copy.join(&rel), bytes).unwrap();
            read_all(&copy);
        });
    }
}

#[test]
fn onnx_model_mutations_are_an_error_or_model_info() {
    let valid = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("models/seg.onnx")).unwrap();
    check("ONNX model info", &valid, 256, |bytes| {
        with_file("seg.onnx", bytes, |p| {
            let _ = koala_localize::model::read_info(p);
            let _ = koala_localize::model::native_refusal(p);
        });
    });
}
