//! The predictions checkpoint file: an evaluation run's rows for every method, bit-exact
//! (unlike the predictions CSV, which rounds), matched map points included (for the plots).
//!
//! Layout, little-endian: magic `KOALAROW`, version u32, provenance length u32 and its UTF-8
//! bytes, method count u32, then per method a row count u64 and its rows, then the SHA-256 of
//! every byte before it. A row: run name (u32 length, UTF-8), index u64, t_s f64, a predicted
//! flag u8 and x, y, yaw f64 (zeros without a prediction), keypoints, matches, inliers u64,
//! failure as JSON (u32 length, UTF-8, empty without a failure), extract, kNN and RANSAC ms f64,
//! matched map point count u64 and x, y f64 each; since version 2 then the inlier mask (count
//! u64, a u8 each) and the keypoints in the camera frame (count u64, x, y f64 each). Version 1
//! files still read, with neither (their plots show no inliers or keypoints).

use std::path::Path;

use koala_localize::FailureReason;
use koala_synth::SynthError;
use sha2::{Digest, Sha256};

use crate::error::Result;
use crate::predictions::PredictionRow;

const MAGIC: &[u8; 8] = b"KOALAROW";
const VERSION: u32 = 2;

pub(super) fn encode(provenance: &str, rows: &[Vec<PredictionRow>]) -> Vec<u8> {
    encode_as(VERSION, provenance, rows)
}

/// [`encode`] in the layout of `version` (1 leaves out the inlier masks and the keypoints; the
/// tests write it to check that such files still read).
fn encode_as(version: u32, provenance: &str, rows: &[Vec<PredictionRow>]) -> Vec<u8> {
    let mut w = Vec::new();
    w.extend_from_slice(MAGIC);
    w.extend_from_slice(&version.to_le_bytes());
    text(&mut w, provenance);
    w.extend_from_slice(&(rows.len() as u32).to_le_bytes());
    for method in rows {
        w.extend_from_slice(&(method.len() as u64).to_le_bytes());
        for r in method {
            text(&mut w, &r.run);
            w.extend_from_slice(&r.index.to_le_bytes());
            w.extend_from_slice(&r.t_s.to_le_bytes());
            w.push(u8::from(r.predicted.is_some()));
            for v in r.predicted.unwrap_or_default() {
                w.extend_from_slice(&v.to_le_bytes());
            }
            for n in [r.keypoints, r.matches, r.inliers] {
                w.extend_from_slice(&(n as u64).to_le_bytes());
            }
            // JSON, not the CSV's code, which drops an extraction failure's reason.
            let failure = r.failure.as_ref().and_then(|f| serde_json::to_string(f).ok()).unwrap_or_default();
            text(&mut w, &failure);
            for v in [r.extract_ms, r.knn_ms, r.ransac_ms] {
                w.extend_from_slice(&v.to_le_bytes());
            }
            w.extend_from_slice(&(r.matched_map_points.len() as u64).to_le_bytes());
            for p in &r.matched_map_points {
                w.extend_from_slice(&p[0].to_le_bytes());
                w.extend_from_slice(&p[1].to_le_bytes());
            }
            if version < 2 {
                continue;
            }
            w.extend_from_slice(&(r.inlier_mask.len() as u64).to_le_bytes());
            w.extend(r.inlier_mask.iter().map(|&k| u8::from(k)));
            w.extend_from_slice(&(r.keypoints_in_camera_m.len() as u64).to_le_bytes());
            for p in &r.keypoints_in_camera_m {
                w.extend_from_slice(&p[0].to_le_bytes());
                w.extend_from_slice(&p[1].to_le_bytes());
            }
        }
    }
    let digest = Sha256::digest(&w);
    w.extend_from_slice(&digest);
    w
}

fn text(w: &mut Vec<u8>, s: &str) {
    w.extend_from_slice(&(s.len() as u32).to_le_bytes());
    w.extend_from_slice(s.as_bytes());
}

/// The provenance and the rows per method. Errors name the file and the fault.
pub(super) fn decode(bytes: &[u8], path: &Path) -> Result<(String, Vec<Vec<PredictionRow>>)> {
    let bad = |what: &str| SynthError::dataset(path, format!("predictions checkpoint: {what}"));
    if bytes.len() < 12 + 32 || &bytes[..8] != MAGIC {
        return Err(bad("not a koala predictions checkpoint (bad magic or too short)").into());
    }
    let body = &bytes[..bytes.len() - 32];
    if Sha256::digest(body).as_slice() != &bytes[body.len()..] {
        return Err(bad("checksum mismatch: the file is corrupt or truncated").into());
    }
    let mut r = Reader { bytes: body, at: 8, version: 0 };
    let overrun = || bad("shorter than its counts say");
    let version = r.u32().ok_or_else(overrun)?;
    r.version = version;
    if !(1..=VERSION).contains(&version) {
        return Err(bad(&format!("unknown version {version} (this build reads 1 to {VERSION})")).into());
    }
    let provenance = r.text().ok_or_else(overrun)?;
    let methods = r.u32().ok_or_else(overrun)?;
    let mut out = Vec::new();
    for _ in 0..methods {
        let n = r.u64().ok_or_else(overrun)?;
        let mut rows = Vec::new();
        for _ in 0..n {
            rows.push(r.row(&bad)?.ok_or_else(overrun)?);
        }
        out.push(rows);
    }
    if r.at != body.len() {
        return Err(bad("trailing bytes after the rows").into());
    }
    Ok((provenance, out))
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
    /// The file's version (rows of version 1 have no inlier mask and no keypoints).
    version: u32,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let end = self.at.checked_add(N)?;
        let out = self.bytes.get(self.at..end)?.try_into().ok()?;
        self.at = end;
        Some(out)
    }
    fn u32(&mut self) -> Option<u32> {
        self.take().map(u32::from_le_bytes)
    }
    fn u64(&mut self) -> Option<u64> {
        self.take().map(u64::from_le_bytes)
    }
    fn f64(&mut self) -> Option<f64> {
        self.take().map(f64::from_le_bytes)
    }
    fn count(&mut self) -> Option<usize> {
        usize::try_from(self.u64()?).ok()
    }
    fn text(&mut self) -> Option<String> {
        let n = self.u32()? as usize;
        let end = self.at.checked_add(n)?;
        let s = std::str::from_utf8(self.bytes.get(self.at..end)?).ok()?.to_owned();
        self.at = end;
        Some(s)
    }

    /// One row; `None` when the bytes end early, an error when a value is out of range.
    fn row(&mut self, bad: &dyn Fn(&str) -> SynthError) -> Result<Option<PredictionRow>> {
        let Some(run) = self.text() else { return Ok(None) };
        let (Some(index), Some(t_s), Some([flag])) = (self.u64(), self.f64(), self.take::<1>()) else {
            return Ok(None);
        };
        let (Some(x), Some(y), Some(yaw)) = (self.f64(), self.f64(), self.f64()) else { return Ok(None) };
        let (Some(keypoints), Some(matches), Some(inliers)) = (self.count(), self.count(), self.count())
        else {
            return Ok(None);
        };
        let Some(code) = self.text() else { return Ok(None) };
        let (Some(extract_ms), Some(knn_ms), Some(ransac_ms)) = (self.f64(), self.f64(), self.f64()) else {
            return Ok(None);
        };
        let Some(matched) = self.count() else { return Ok(None) };
        if matched > self.bytes.len() / 16 {
            return Ok(None);
        }
        let mut matched_map_points = Vec::with_capacity(matched);
        for _ in 0..matched {
            let (Some(px), Some(py)) = (self.f64(), self.f64()) else { return Ok(None) };
            matched_map_points.push([px, py]);
        }
        let (mut inlier_mask, mut keypoints_in_camera_m) = (Vec::new(), Vec::new());
        if self.version >= 2 {
            let Some(n) = self.count().filter(|&n| n <= self.bytes.len()) else { return Ok(None) };
            for _ in 0..n {
                match self.take::<1>() {
                    Some([k @ (0 | 1)]) => inlier_mask.push(k == 1),
                    Some([k]) => {
                        return Err(bad(&format!("run `{run}` frame {index}: inlier flag {k}")).into());
                    }
                    None => return Ok(None),
                }
            }
            let Some(n) = self.count().filter(|&n| n <= self.bytes.len() / 16) else { return Ok(None) };
            for _ in 0..n {
                let (Some(x), Some(y)) = (self.f64(), self.f64()) else { return Ok(None) };
                keypoints_in_camera_m.push([x, y]);
            }
        }
        let failure = match code.as_str() {
            "" => None,
            c => Some(
                serde_json::from_str::<FailureReason>(c)
                    .map_err(|e| bad(&format!("run `{run}` frame {index}: failure `{c}`: {e}")))?,
            ),
        };
        let predicted = match flag {
            0 => None,
            1 => Some([x, y, yaw]),
            f => return Err(bad(&format!("run `{run}` frame {index}: predicted flag {f}")).into()),
        };
        if predicted.is_some() == failure.is_some() {
            return Err(bad(&format!(
                "run `{run}` frame {index}: a prediction needs exactly one of a pose and a failure"
            ))
            .into());
        }
        Ok(Some(PredictionRow {
            run,
            index,
            t_s,
            predicted,
            keypoints,
            matches,
            inliers,
            failure,
            extract_ms,
            knn_ms,
            ransac_ms,
            matched_map_points,
            inlier_mask,
            keypoints_in_camera_m,
        }))
    }
}

#[cfg(test)]
#[test]
fn version_1_files_read_without_masks_and_keypoints() {
    let row = |i: u64| PredictionRow {
        run: "eval".into(),
        index: i,
        t_s: i as f64 / 3.0,
        predicted: Some([1.0 / 3.0, 0.5, -0.25]),
        keypoints: 40,
        matches: 2,
        inliers: 1,
        failure: None,
        extract_ms: 1.0,
        knn_ms: 0.5,
        ransac_ms: 0.25,
        matched_map_points: vec![[0.1, 0.2], [0.3, 0.4]],
        inlier_mask: vec![true, false],
        keypoints_in_camera_m: vec![[0.01, 0.02]],
    };
    let rows = vec![vec![row(0), row(1)]];
    let path = Path::new("eval.koalarows");
    let (_, now) = decode(&encode("p", &rows), path).unwrap();
    assert_eq!(now, rows);
    let (provenance, old) = decode(&encode_as(1, "p", &rows), path).unwrap();
    let want: Vec<Vec<PredictionRow>> = vec![
        rows[0]
            .iter()
            .map(|r| PredictionRow {
                inlier_mask: Vec::new(),
                keypoints_in_camera_m: Vec::new(),
                ..r.clone()
            })
            .collect(),
    ];
    assert_eq!((provenance.as_str(), old), ("p", want));
    let err = decode(&encode_as(3, "p", &rows), path).unwrap_err().to_string();
    assert!(err.contains("unknown version 3"), "{err}");
}
