//! Tests of the checkpoint folder: keys, refusals and the predictions file.

use koala_localize::{EstimateConfig, Extractor, FailureReason, Method};

use super::*;
use crate::localization::MapOptions;

fn row(run: &str, index: u64, failure: Option<FailureReason>) -> PredictionRow {
    PredictionRow {
        run: run.into(),
        index,
        // Values the CSV's 9 decimals would round.
        t_s: 0.1 + index as f64 / 3.0,
        predicted: failure.is_none().then_some([1.0 / 3.0, -2.0 / 7.0, 0.123_456_789_012_345]),
        keypoints: 40,
        matches: 12,
        inliers: if failure.is_none() { 9 } else { 0 },
        failure,
        extract_ms: 1.0 / 9.0,
        knn_ms: 0.25,
        ransac_ms: 0.125,
        matched_map_points: vec![[0.1, 0.2], [1.0 / 3.0, 2.0 / 3.0]],
        inlier_mask: vec![true, false],
        keypoints_in_camera_m: vec![[0.01, -1.0 / 7.0]],
    }
}

fn rows(run: &str) -> Vec<Vec<PredictionRow>> {
    let fail = FailureReason::ExtractionFailed { reason: "a model, \"quoted\"".into() };
    vec![
        vec![row(run, 0, None), row(run, 1, Some(fail))],
        vec![row(run, 0, Some(FailureReason::RansacFailed))],
    ]
}

fn extractors(methods: &[Method]) -> Vec<Extractor> {
    let cal = koala_localize::PixelCalibration::paper();
    methods.iter().map(|m| m.extractor(&cal).unwrap()).collect()
}

fn open(dir: &Path, scenario: &Scenario, estimate: &EstimateConfig) -> Result<Checkpoints> {
    let methods = [Method::SiftSift, Method::CensureSift];
    let options = MapOptions::default();
    let key = CheckpointKey::new(scenario, true, &extractors(&methods), &options, estimate);
    Checkpoints::open(dir, &key, &methods)
}

#[test]
fn predictions_come_back_bit_for_bit_and_bad_bytes_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = crate::load("ci-small").unwrap();
    let c = open(dir.path(), &scenario, &EstimateConfig::default()).unwrap();
    assert!(!c.has_rows("eval-a") && c.load_rows("eval-a").unwrap().is_none());
    c.save_rows("eval-a", &rows("eval-a")).unwrap();
    assert!(c.has_rows("eval-a"));
    assert_eq!(c.load_rows("eval-a").unwrap().unwrap(), rows("eval-a"));
    // Corrupt or cut files are errors naming the file, never a panic or a silent reuse.
    let path = c.rows_path("eval-a");
    let bytes = std::fs::read(&path).unwrap();
    for cut in [0, 8, 30, bytes.len() / 2, bytes.len() - 1] {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let e = c.load_rows("eval-a").unwrap_err().to_string();
        assert!(e.contains("eval.eval-a.koalarows"), "cut {cut}: {e}");
    }
    // A file copied in under another run's name is refused.
    std::fs::write(&path, &bytes).unwrap();
    std::fs::copy(&path, c.rows_path("eval-b")).unwrap();
    let e = c.load_rows("eval-b").unwrap_err().to_string();
    assert!(e.contains("refused"), "{e}");
}

#[test]
fn a_folder_made_by_another_run_is_refused_with_the_fields_that_differ() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = crate::load("ci-small").unwrap();
    let estimate = EstimateConfig::default();
    open(dir.path(), &scenario, &estimate).unwrap();
    // The same key opens again.
    open(dir.path(), &scenario, &estimate).unwrap();
    let mut other = scenario.clone();
    other.seed += 1;
    let e = open(dir.path(), &other, &estimate).unwrap_err().to_string();
    assert!(e.contains("key.json") && e.contains("scenario.seed") && e.contains("--fresh"), "{e}");
    let k = EstimateConfig { k: estimate.k + 1, ..estimate.clone() };
    let e = open(dir.path(), &scenario, &k).unwrap_err().to_string();
    assert!(e.contains("estimate.k"), "{e}");
    let methods = [Method::SiftSift];
    let options = MapOptions::default();
    let key = CheckpointKey::new(&scenario, true, &extractors(&methods), &options, &estimate);
    let e = Checkpoints::open(dir.path(), &key, &methods).unwrap_err().to_string();
    assert!(e.contains("methods") && e.contains("models") && e.contains("backends"), "{e}");
    std::fs::write(dir.path().join(KEY_FILE), "{").unwrap();
    let e = open(dir.path(), &scenario, &estimate).unwrap_err().to_string();
    assert!(e.contains("not a key of koala"), "{e}");
}

#[test]
fn a_key_difference_names_the_real_fields_not_a_read_back_rounding() {
    let x = 2.173_913_043_478_260_8_f64;
    let ulp = f64::from_bits(x.to_bits() + 1);
    let old = serde_json::json!({"isp": {"white_balance": [1.0, ulp]}, "models": ["a"], "list": [1, 2]});
    let new = serde_json::json!({"isp": {"white_balance": [1.0, x]}, "models": ["b"], "list": [1, 2, 3]});
    let mut differ = Vec::new();
    differences("", &old, &new, &mut differ);
    assert_eq!(differ, vec!["list".to_owned(), "models[0]".to_owned()]);
}
