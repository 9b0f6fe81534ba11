//! Helpers shared by the end-to-end tests.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use sha2::{Digest, Sha256};

/// The scenario fixture small enough to synthesise several times.
pub fn tiny_scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny.toml")
}

/// The mapping datasets (`map-…`) `koala synth` wrote into `dir`, sorted, as strings for
/// `koala map --dataset`.
pub fn mapping_runs(dir: &Path) -> Vec<String> {
    let mut runs: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("map-"))
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    runs.sort();
    runs
}

/// The repository's `golden/` folder.
pub fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("golden")
}

/// Runs `koala ARGS…` and returns its output, whatever the exit status.
pub fn koala(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_koala")).args(args).output().expect("the koala binary runs")
}

/// Runs `koala ARGS…` and returns stdout, failing the test with stderr on a non-zero exit.
pub fn koala_ok(args: &[&str]) -> String {
    let out = koala(args);
    assert!(
        out.status.success(),
        "koala {args:?} failed ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("stdout is UTF-8")
}

/// Runs `koala ARGS…`, expects failure, and returns stderr.
pub fn koala_err(args: &[&str]) -> String {
    let out = koala(args);
    assert!(!out.status.success(), "koala {args:?} unexpectedly succeeded");
    String::from_utf8(out.stderr).expect("stderr is UTF-8")
}

/// sha256 of every file under `dir`, keyed by its path relative to `dir`.
pub fn tree_digest(dir: &Path) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).expect("readable folder") {
            let path = entry.expect("folder entry").path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let rel = path.strip_prefix(dir).expect("inside dir").to_string_lossy().into_owned();
                out.insert(rel, sha256_hex(&std::fs::read(&path).expect("readable file")));
            }
        }
    }
    out
}

/// Hex sha256.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// True when goldens should be rewritten (`KOALA_BLESS=1`).
pub fn blessing() -> bool {
    std::env::var("KOALA_BLESS").is_ok_and(|v| v == "1")
}

/// predictions.csv without its timing columns (`extract_ms`, `knn_ms`, `ransac_ms`).
pub fn predictions_without_timing(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let timing: Vec<usize> =
        header.iter().enumerate().filter(|(_, h)| h.ends_with("_ms")).map(|(i, _)| i).collect();
    assert_eq!(timing.len(), 3, "{header:?}");
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            cells
                .iter()
                .enumerate()
                .filter(|(i, _)| !timing.contains(i))
                .map(|(_, c)| *c)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}
