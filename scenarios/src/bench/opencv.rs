//! OpenCV's SIFT and StarDetector + SIFT timed on the bench's frames, through a Python with
//! `cv2` (a peer reference only: koala never needs it).

use std::collections::HashMap;
use std::path::Path;

use super::Frame;

/// The mean of two OpenCV measurements, key by key (keys missing from either are dropped).
pub(super) fn mean_times(a: &HashMap<String, f64>, b: &HashMap<String, f64>) -> HashMap<String, f64> {
    a.iter().filter_map(|(k, &x)| b.get(k).map(|&y| (k.clone(), 0.5 * (x + y)))).collect()
}

/// OpenCV's median milliseconds per frame (`sift`, `star_sift`) on the same frames, one
/// thread, from `python` with `cv2`.
pub(super) fn opencv_times(
    python: &Path,
    frames: &[Frame],
) -> std::result::Result<HashMap<String, f64>, String> {
    let Some(first) = frames.first() else { return Err("no frames".to_owned()) };
    // censure-sift's detector (Method::CensureSift uses the paper's settings).
    let star = koala_localize::censure::Censure::paper().config().clone();
    let dir = std::env::temp_dir().join(format!("koala-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let path = dir.join("frames.rgb");
    let bytes: Vec<u8> = frames.iter().flat_map(|f| f.rgb.iter().copied()).collect();
    std::fs::write(&path, bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    let out = std::process::Command::new(python)
        .args([
            "-c",
            OPENCV_SCRIPT,
            &path.to_string_lossy(),
            &first.width.to_string(),
            &first.height.to_string(),
            &star.max_size.to_string(),
            &star.response_threshold.to_string(),
            &star.line_threshold_projected.to_string(),
            &star.line_threshold_binarized.to_string(),
            &star.suppress_nonmax_size.to_string(),
        ])
        .output();
    let _ = std::fs::remove_dir_all(&dir);
    let out = out.map_err(|e| format!("cannot run {}: {e}", python.display()))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(format!("{} failed: {}", python.display(), err.lines().last().unwrap_or("")));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| format!("{} printed no JSON: {e}", python.display()))
}

/// Times OpenCV on the frames: SIFT as sift-sift configures it (70 features, contrast 0.03) on
/// the grey frame, and StarDetector (with censure-sift's settings, passed after the frame size,
/// so both find the same keypoints) + SIFT descriptors, one thread.
const OPENCV_SCRIPT: &str = r#"
import json, sys, time
import cv2, numpy as np
cv2.setNumThreads(1)
path, w, h = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
max_size, response, projected, binarized, nonmax = map(int, sys.argv[4:9])
frames = np.fromfile(path, dtype=np.uint8).reshape(-1, h, w, 3)
sift = cv2.SIFT_create(nfeatures=70, contrastThreshold=0.03)
star = cv2.xfeatures2d.StarDetector_create(maxSize=max_size, responseThreshold=response,
    lineThresholdProjected=projected, lineThresholdBinarized=binarized, suppressNonmaxSize=nonmax)
desc = cv2.SIFT_create()
def median(f):
    times, found = [], 0
    for rgb in frames:
        t = time.perf_counter()
        found += f(rgb)
        times.append((time.perf_counter() - t) * 1e3)
    times.sort()
    return times[len(times) // 2], found / len(frames)
def sift_one(rgb):
    return len(sift.detectAndCompute(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), None)[0])
def star_one(rgb):
    g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    return len(desc.compute(g, star.detect(g))[0])
sift_one(frames[0]); star_one(frames[0])
(s, sk), (c, ck) = median(sift_one), median(star_one)
print(json.dumps({"sift": s, "sift_keypoints": sk, "star_sift": c, "star_sift_keypoints": ck, "version": float(cv2.__version__.split(".")[0])}))
"#;
