//! The predictions CSV: one row per localized frame (`koala localize --out`, `koala run`),
//! written atomically and read back with every field checked.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use koala_localize::{FailureReason, Prediction};
use koala_synth::SynthError;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::outputs::write_atomic;

/// One localized frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PredictionRow {
    /// Run name.
    pub run: String,
    /// Frame index.
    pub index: u64,
    /// Frame time, seconds.
    pub t_s: f64,
    /// Predicted `world_from_camera` [x_m, y_m, yaw_rad], if any.
    pub predicted: Option<[f64; 3]>,
    /// Keypoints found.
    pub keypoints: usize,
    /// Matches kept by the mode filter.
    pub matches: usize,
    /// RANSAC inliers.
    pub inliers: usize,
    /// Why there is no prediction, if there is none (written as [`FailureReason::code`]).
    pub failure: Option<FailureReason>,
    /// Detection and description time, milliseconds.
    pub extract_ms: f64,
    /// kNN time, milliseconds.
    pub knn_ms: f64,
    /// Mode and RANSAC time, milliseconds.
    pub ransac_ms: f64,
    /// World positions of the map keypoints this frame's matches point to (kept for plots;
    /// not written to the predictions CSV).
    #[serde(skip)]
    pub matched_map_points: Vec<[f64; 2]>,
    /// Which of `matched_map_points` RANSAC kept as inliers (for plots; not written).
    #[serde(skip)]
    pub inlier_mask: Vec<bool>,
    /// The frame's keypoints in the camera floor frame, metres (for plots; not written).
    #[serde(skip)]
    pub keypoints_in_camera_m: Vec<[f64; 2]>,
}

impl PredictionRow {
    pub(crate) fn new(run: &str, index: u64, t_s: f64, p: &Prediction) -> Self {
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        Self {
            run: run.to_owned(),
            index,
            t_s,
            predicted: p.world_from_camera.map(|w| [w.translation.x, w.translation.y, w.rotation.angle()]),
            keypoints: p.keypoints,
            matches: p.matches,
            inliers: p.inliers,
            failure: p.failure.clone(),
            extract_ms: ms(p.timing.extract),
            knn_ms: ms(p.timing.knn),
            ransac_ms: ms(p.timing.ransac),
            matched_map_points: p.matched_in_world_m.clone(),
            inlier_mask: p.inlier_mask.clone(),
            keypoints_in_camera_m: p.keypoints_in_camera_m.clone(),
        }
    }
}

/// The CSV header of a predictions file.
pub const PREDICTIONS_HEADER: &str =
    "run,index,t_s,predicted,x_m,y_m,yaw_rad,keypoints,matches,inliers,failure,extract_ms,knn_ms,ransac_ms";

/// Writes predictions as CSV (RFC 4180: a field with a comma, quote or line break is quoted,
/// so any run name reads back), atomically.
pub fn write_predictions(path: &Path, rows: &[PredictionRow]) -> Result<()> {
    let mut w = csv::WriterBuilder::new().terminator(csv::Terminator::Any(b'\n')).from_writer(Vec::new());
    let bad = |e: csv::Error| SynthError::dataset(path, format!("cannot write the predictions: {e}"));
    w.write_record(PREDICTIONS_HEADER.split(',')).map_err(bad)?;
    for r in rows {
        let (flag, [x, y, yaw]) = match r.predicted {
            Some(p) => ("1", p.map(|v| format!("{v:.9}"))),
            None => ("0", [String::new(), String::new(), String::new()]),
        };
        w.write_record([
            r.run.clone(),
            r.index.to_string(),
            format!("{:.9}", r.t_s),
            flag.to_owned(),
            x,
            y,
            yaw,
            r.keypoints.to_string(),
            r.matches.to_string(),
            r.inliers.to_string(),
            r.failure.as_ref().map(FailureReason::code).unwrap_or_default(),
            format!("{:.3}", r.extract_ms),
            format!("{:.3}", r.knn_ms),
            format!("{:.3}", r.ransac_ms),
        ])
        .map_err(bad)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| SynthError::dataset(path, format!("cannot write the predictions: {e}")))?;
    write_atomic(path, &bytes)
}

/// Reads a predictions CSV written by [`write_predictions`]. Errors name the file, the line
/// and the field.
pub fn read_predictions(path: &Path) -> Result<Vec<PredictionRow>> {
    let text = std::fs::read(path).map_err(|e| SynthError::io(path, e))?;
    let bad = |line: u64, what: &str| SynthError::dataset(path, format!("line {line}: {what}"));
    let mut reader = csv::ReaderBuilder::new().has_headers(false).flexible(true).from_reader(&text[..]);
    let mut records = reader.records();
    let header_ok = match records.next() {
        Some(Ok(h)) => h.iter().map(str::trim).eq(PREDICTIONS_HEADER.split(',')),
        _ => false,
    };
    if !header_ok {
        return Err(bad(1, &format!("expected the header `{PREDICTIONS_HEADER}`")).into());
    }
    let mut rows = Vec::new();
    let mut seen: BTreeMap<(String, u64), u64> = BTreeMap::new();
    for record in records {
        let record = record.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line());
            bad(line, &format!("not CSV text: {e}"))
        })?;
        let n = record.position().map_or(0, |p| p.line());
        let f: Vec<&str> = record.iter().collect();
        if f.len() == 1 && f[0].trim().is_empty() {
            continue;
        }
        if f.len() != 14 {
            return Err(bad(n, &format!("expected 14 fields, found {}", f.len())).into());
        }
        let num = |k: usize, name: &str| -> Result<f64> {
            let v = f[k]
                .trim()
                .parse::<f64>()
                .map_err(|_| bad(n, &format!("field `{name}` is not a number: `{}`", f[k])))?;
            if !v.is_finite() {
                return Err(bad(n, &format!("field `{name}` is not finite: `{}`", f[k])).into());
            }
            Ok(v)
        };
        let int = |k: usize, name: &str| -> Result<u64> {
            f[k].trim()
                .parse::<u64>()
                .map_err(|_| bad(n, &format!("field `{name}` is not an integer: `{}`", f[k])).into())
        };
        let predicted = match f[3].trim() {
            "1" => Some([num(4, "x_m")?, num(5, "y_m")?, num(6, "yaw_rad")?]),
            "0" => None,
            other => return Err(bad(n, &format!("field `predicted` must be 0 or 1, found `{other}`")).into()),
        };
        let failure = match f[10].trim() {
            "" => None,
            code => Some(FailureReason::from_code(code).ok_or_else(|| {
                bad(n, &format!("field `failure`: `{code}` is not a failure reason koala writes"))
            })?),
        };
        if predicted.is_some() == failure.is_some() {
            let why = if failure.is_some() {
                "a predicted pose with a failure"
            } else {
                "neither a pose nor a failure"
            };
            return Err(bad(n, &format!("fields `predicted` and `failure`: {why}")).into());
        }
        let (run, index) = (f[0].to_owned(), int(1, "index")?);
        if let Some(first) = seen.insert((run.clone(), index), n) {
            return Err(bad(
                n,
                &format!("a second row for run `{run}` frame {index} (the first is line {first})"),
            )
            .into());
        }
        rows.push(PredictionRow {
            run,
            index,
            t_s: num(2, "t_s")?,
            predicted,
            keypoints: int(7, "keypoints")? as usize,
            matches: int(8, "matches")? as usize,
            inliers: int(9, "inliers")? as usize,
            failure,
            extract_ms: num(11, "extract_ms")?,
            knn_ms: num(12, "knn_ms")?,
            ransac_ms: num(13, "ransac_ms")?,
            matched_map_points: Vec::new(),
            inlier_mask: Vec::new(),
            keypoints_in_camera_m: Vec::new(),
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(run: &str) -> PredictionRow {
        PredictionRow {
            run: run.into(),
            index: 0,
            t_s: 0.0,
            predicted: Some([1.0, 2.0, 0.5]),
            keypoints: 5,
            matches: 4,
            inliers: 3,
            failure: None,
            extract_ms: 1.0,
            knn_ms: 0.1,
            ransac_ms: 0.1,
            matched_map_points: Vec::new(),
            inlier_mask: Vec::new(),
            keypoints_in_camera_m: Vec::new(),
        }
    }

    #[test]
    fn any_run_name_reads_back_and_plain_rows_keep_their_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.csv");
        let odd = ["a,b", "say \"hi\"", "line\nbreak", " spaced "];
        let rows: Vec<PredictionRow> = odd.iter().map(|r| row(r)).collect();
        write_predictions(&path, &rows).unwrap();
        let back = read_predictions(&path).unwrap();
        assert_eq!(back.iter().map(|r| r.run.as_str()).collect::<Vec<_>>(), odd);
        // A name without a delimiter is written as before: no quotes, one line a row.
        write_predictions(&path, &[row("eval-a")]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(
            text,
            format!(
                "{PREDICTIONS_HEADER}\neval-a,0,0.000000000,1,1.000000000,2.000000000,0.500000000,5,4,3,,1.000,0.100,0.100\n"
            )
        );
        // A quote left open swallows the rest of the file into one field: a row of the wrong
        // width, an error naming the line, not a panic.
        std::fs::write(&path, format!("{PREDICTIONS_HEADER}\n\"eval,0\n")).unwrap();
        let e = read_predictions(&path).unwrap_err().to_string();
        assert!(e.contains("p.csv") && e.contains("line"), "{e}");
    }

    #[test]
    fn failures_are_typed_and_must_match_the_predicted_flag() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.csv");
        let failed = |f: FailureReason| PredictionRow { predicted: None, failure: Some(f), ..row("r") };
        let reasons = [
            FailureReason::NoKeypoints,
            FailureReason::TooFewMatches { required: 3, actual: 1 },
            FailureReason::RansacFailed,
            FailureReason::TooFewInliers { required: 10, actual: 4 },
        ];
        let rows: Vec<PredictionRow> = reasons
            .iter()
            .enumerate()
            .map(|(i, f)| PredictionRow { index: i as u64, ..failed(f.clone()) })
            .collect();
        write_predictions(&path, &rows).unwrap();
        let back = read_predictions(&path).unwrap();
        assert_eq!(back.iter().map(|r| r.failure.clone().unwrap()).collect::<Vec<_>>(), reasons);
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains(",too-few-matches(1<3),"), "{text}");
        // An unknown reason, a pose with a failure, and neither are refused, naming the line.
        let line = "r,0,0.000000000,X,1.000000000,2.000000000,0.500000000,5,4,3,F,1.000,0.100,0.100";
        for (predicted, failure, want) in [
            ("0", "too-many-cats", "too-many-cats"),
            ("1", "ransac-failed", "with a failure"),
            ("0", "", "neither"),
        ] {
            let bad = line.replace(",X,", &format!(",{predicted},")).replace(",F,", &format!(",{failure},"));
            std::fs::write(&path, format!("{PREDICTIONS_HEADER}\n{bad}\n")).unwrap();
            let e = read_predictions(&path).unwrap_err().to_string();
            assert!(e.contains("p.csv") && e.contains("line 2") && e.contains(want), "{e}");
        }
    }
}
