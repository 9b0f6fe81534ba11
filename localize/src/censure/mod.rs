//! CenSure, as OpenCV contrib's `StarDetector` (K. Konolige's "Star" variant of CenSure).
//!
//! [`Censure`] reproduces `cv2.xfeatures2d.StarDetector_create(...)` keypoint for keypoint on
//! 8-bit images: position, size and response agree exactly with OpenCV 5.1 on the committed
//! test frames (see the cross-check test below and `scripts/opencv_star_reference.py`). Its
//! settings, [`CensureConfig`], default to the paper's (`responseThreshold = 9`, the rest at
//! OpenCV's defaults).
//!
//! The stages:
//! 1. grayscale as `cv2.cvtColor(.., COLOR_RGB2GRAY)` (15-bit fixed point, [`gray_from_rgb`]);
//! 2. an upright and two 45°-tilted integral images;
//! 3. star shapes (a square plus a diamond, so an octagon-like disc) at half-sizes 1…46, and
//!    bi-level filters "inner star mean − ring mean" between pairs of them; per pixel the filter
//!    with the largest |response| gives the response and the scale;
//! 4. non-maximum suppression over `suppress_nonmax_size`, for bright (maxima) and dark
//!    (minima) blobs;
//! 5. two Harris-like line tests, on the response map and on the binarized scale map.
//!
//! Keypoints come with `angle_deg = −1` (no orientation), `octave = 0`, integer positions and
//! `size_px` equal to the winning filter's outer half-size (4, 6, 8, 12, 16, 22 or 32 with the
//! defaults), all as OpenCV reports them.
//!
//! ```
//! use koala_localize::censure::Censure;
//! use koala_localize::{Detector, RgbImageView};
//!
//! // A bright 7×7 square on a grey 632×480 frame is one keypoint, at its centre.
//! let (w, h) = (632usize, 480usize);
//! let mut rgb = vec![100u8; 3 * w * h];
//! for y in 237..244 {
//!     for x in 313..320 {
//!         rgb[3 * (y * w + x)..][..3].copy_from_slice(&[250, 250, 250]);
//!     }
//! }
//! let keypoints = Censure::paper().detect(RgbImageView::new(w as u32, h as u32, &rgb).unwrap());
//! assert_eq!(keypoints.len(), 1);
//! assert_eq!((keypoints[0].x_px, keypoints[0].y_px), (316.0, 240.0));
//! ```

pub(crate) mod integral;
pub(crate) mod response;
mod suppress;

use serde::{Deserialize, Serialize};

use crate::{Detector, Keypoint, RgbImageView};
use response::{FilterPlan, MAX_SIZE_LIMIT, MAX_SIZE_MIN};
use suppress::SuppressParams;

/// The largest threshold accepted by [`CensureConfig::validate`]: thresholds are converted to
/// `f32`, which is exact up to 2^24.
pub const THRESHOLD_LIMIT: u32 = 1 << 24;
/// The largest `line_threshold_binarized` accepted by [`CensureConfig::validate`]: OpenCV
/// multiplies it in 32-bit integers by a moment determinant of up to 81² = 6561, which
/// overflows above this (and OpenCV's results then depend on undefined behaviour).
pub const BINARIZED_THRESHOLD_LIMIT: u32 = i32::MAX as u32 / 6561;
/// The largest `suppress_nonmax_size` accepted by [`CensureConfig::validate`], pixels.
pub const SUPPRESS_NONMAX_LIMIT: u32 = 255;

/// Settings of the CenSure (Star) detector; the names follow OpenCV's `StarDetector_create`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CensureConfig {
    /// Largest filter scale: filters are used up to the first outer half-size ≥ this (that one
    /// is evaluated but never reported). Default 45, pixels; valid 3…128.
    pub max_size: u32,
    /// Minimum |response| of a keypoint (filter output, grey levels). Default 9 (the paper's
    /// setting; OpenCV's own default is 30); valid 0…2^24.
    pub response_threshold: u32,
    /// Line test on the response map: a point whose gradient-moment ratio trace²/det is at
    /// least this is dropped as lying on a line. Default 10 (dimensionless); valid 0…2^24.
    pub line_threshold_projected: u32,
    /// Line test on the binarized scale map, as `line_threshold_projected`. Default 8
    /// (dimensionless); valid 0…327310 ([`BINARIZED_THRESHOLD_LIMIT`]).
    pub line_threshold_binarized: u32,
    /// Non-maximum suppression window: a keypoint must be the strict extremum within
    /// ±`suppress_nonmax_size/2`. Default 5, pixels; valid 0…255.
    pub suppress_nonmax_size: u32,
}

impl Default for CensureConfig {
    fn default() -> Self {
        Self {
            max_size: 45,
            response_threshold: 9,
            line_threshold_projected: 10,
            line_threshold_binarized: 8,
            suppress_nonmax_size: 5,
        }
    }
}

impl CensureConfig {
    /// Checks every field; the error names the field's dotted path and its valid range.
    pub fn validate(&self) -> Result<(), String> {
        let check = |name: &str, value: u32, min: u32, max: u32| {
            if (min..=max).contains(&value) {
                Ok(())
            } else {
                Err(format!("censure.{name} = {value} is outside the valid range {min}..={max}"))
            }
        };
        check("max_size", self.max_size, MAX_SIZE_MIN, MAX_SIZE_LIMIT)?;
        check("response_threshold", self.response_threshold, 0, THRESHOLD_LIMIT)?;
        check("line_threshold_projected", self.line_threshold_projected, 0, THRESHOLD_LIMIT)?;
        check("line_threshold_binarized", self.line_threshold_binarized, 0, BINARIZED_THRESHOLD_LIMIT)?;
        check("suppress_nonmax_size", self.suppress_nonmax_size, 0, SUPPRESS_NONMAX_LIMIT)?;
        Ok(())
    }
}

/// The CenSure (Star) detector with a validated [`CensureConfig`].
#[derive(Clone, Debug)]
pub struct Censure {
    config: CensureConfig,
}

impl Censure {
    /// A detector with `config`, or the validation message (see [`CensureConfig::validate`]).
    pub fn new(config: CensureConfig) -> Result<Self, String> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The paper's detector (the default settings).
    pub fn paper() -> Self {
        Self { config: CensureConfig::default() }
    }

    /// The settings in use.
    pub fn config(&self) -> &CensureConfig {
        &self.config
    }

    /// Detects keypoints in an 8-bit grayscale image, row-major, `width` bytes per row; `None`
    /// when `gray` does not hold `width × height` bytes. Keypoints come in OpenCV's order.
    pub fn detect_gray(&self, width: u32, height: u32, gray: &[u8]) -> Option<Vec<Keypoint>> {
        let (w, h) = (width as usize, height as usize);
        if gray.len() != w.checked_mul(h)? {
            return None;
        }
        let Some(plan) = FilterPlan::new(self.config.max_size, w, h) else {
            return Some(Vec::new());
        };
        let maps = response::response_maps_best(&plan, w, h, gray);
        let params = SuppressParams {
            response_threshold: self.config.response_threshold,
            line_threshold_projected: self.config.line_threshold_projected,
            line_threshold_binarized: self.config.line_threshold_binarized,
            suppress_nonmax_size: self.config.suppress_nonmax_size,
        };
        Some(maps.keypoints(plan.border, &params))
    }
}

impl Default for Censure {
    fn default() -> Self {
        Self::paper()
    }
}

impl Detector for Censure {
    /// Converts to gray with [`gray_from_rgb`] and runs [`Censure::detect_gray`]; an image whose
    /// data does not match its size gives no keypoints.
    fn detect(&self, image: RgbImageView<'_>) -> Vec<Keypoint> {
        gray_from_rgb(image)
            .and_then(|gray| self.detect_gray(image.width, image.height, &gray))
            .unwrap_or_default()
    }
}

/// 8-bit grey exactly as `cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)` (the one definition, which
/// SIFT shares). `None` when the data does not match the size.
pub use crate::gray::gray_from_rgb;

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn data_path(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests").join("data").join(name)
    }

    fn load_rgb(name: &str) -> (u32, u32, Vec<u8>) {
        let img = image::open(data_path(name)).unwrap().to_rgb8();
        (img.width(), img.height(), img.into_raw())
    }

    /// OpenCV's keypoints from `scripts/opencv_star_reference.py`: (x, y, size, response).
    fn load_reference(name: &str) -> Vec<[f32; 4]> {
        let text = std::fs::read_to_string(data_path(name)).unwrap();
        text.lines()
            .filter(|l| !l.starts_with('#') && !l.starts_with('x'))
            .map(|l| {
                let v: Vec<f32> = l.split(',').map(|s| s.parse().unwrap()).collect();
                [v[0], v[1], v[2], v[3]]
            })
            .collect()
    }

    /// Fraction of `a` that has a keypoint of `b` within `tol_px` with the same size.
    fn matched_fraction(a: &[[f32; 4]], b: &[[f32; 4]], tol_px: f32) -> f64 {
        let hits = a
            .iter()
            .filter(|p| {
                b.iter().any(|q| (p[0] - q[0]).hypot(p[1] - q[1]) <= tol_px && (p[2] - q[2]).abs() < 1e-6)
            })
            .count();
        hits as f64 / a.len().max(1) as f64
    }

    fn as_rows(kps: &[Keypoint]) -> Vec<[f32; 4]> {
        kps.iter().map(|k| [k.x_px, k.y_px, k.size_px, k.response]).collect()
    }

    fn detect_frame(config: CensureConfig, frame: &str) -> Vec<Keypoint> {
        let (w, h, rgb) = load_rgb(&format!("{frame}.png"));
        let view = RgbImageView::new(w, h, &rgb).unwrap();
        Censure::new(config).unwrap().detect(view)
    }

    /// Minimum two-way matching fraction (within [`MATCH_TOL_PX`], same size).
    const MIN_MATCHED: f64 = 0.95;
    /// Position tolerance of the cross-check, pixels.
    const MATCH_TOL_PX: f32 = 0.5;

    #[test]
    fn matches_opencv_star_detector_on_committed_frames() {
        for frame in ["frame-a", "frame-b"] {
            let reference = load_reference(&format!("censure-{frame}.csv"));
            let ours = as_rows(&detect_frame(CensureConfig::default(), frame));
            assert!(reference.len() > 50, "{frame}: reference has {} keypoints", reference.len());
            let forward = matched_fraction(&ours, &reference, MATCH_TOL_PX);
            let backward = matched_fraction(&reference, &ours, MATCH_TOL_PX);
            assert!(
                forward >= MIN_MATCHED && backward >= MIN_MATCHED,
                "{frame}: {} ours vs {} OpenCV, matched {forward:.3} / {backward:.3}",
                ours.len(),
                reference.len()
            );
            // In fact the lists are identical, in OpenCV's order, responses bit for bit (the CSV
            // holds 9 significant digits, which round-trip an f32).
            assert_eq!(ours, reference, "{frame}");
        }
    }

    #[test]
    fn matches_opencv_with_other_settings_and_sizes() {
        // The extra cases of scripts/opencv_star_reference.py (CASES there): more scales,
        // other thresholds and window, and a 632×200 crop.
        let d = CensureConfig::default;
        let cases = [
            ("frame-a-max90", "frame-a", None, CensureConfig { max_size: 90, ..d() }),
            (
                "frame-b-tuned",
                "frame-b",
                None,
                CensureConfig {
                    response_threshold: 20,
                    line_threshold_projected: 5,
                    line_threshold_binarized: 12,
                    suppress_nonmax_size: 3,
                    ..d()
                },
            ),
            ("frame-a-rows200", "frame-a", Some(200u32), d()),
        ];
        for (tag, frame, rows, config) in cases {
            let reference = load_reference(&format!("censure-{tag}.csv"));
            let (w, h, rgb) = load_rgb(&format!("{frame}.png"));
            let view = RgbImageView::new(w, h, &rgb).unwrap();
            let gray = gray_from_rgb(view).unwrap();
            let h = rows.unwrap_or(h);
            let kps = Censure::new(config).unwrap().detect_gray(w, h, &gray[..(w * h) as usize]).unwrap();
            assert!(reference.len() > 10, "{tag}: reference has {} keypoints", reference.len());
            assert_eq!(as_rows(&kps), reference, "{tag}");
        }
    }

    #[test]
    fn a_different_threshold_fails_the_cross_check() {
        // responseThreshold 20 instead of the paper's 9 keeps 75 of frame-a's 125 keypoints
        // (60 % of OpenCV's matched), and a non-max window of 3 instead of 5 gives 260 (48 % of
        // ours matched): the two-way matching falls below the bar, so the cross-check above can
        // fail. (Threshold 10 keeps 120, 96 %: only the exact comparison catches that one.)
        let config = CensureConfig { response_threshold: 20, ..CensureConfig::default() };
        let reference = load_reference("censure-frame-a.csv");
        let ours = as_rows(&detect_frame(config, "frame-a"));
        let backward = matched_fraction(&reference, &ours, MATCH_TOL_PX);
        assert!(backward < MIN_MATCHED, "matched {backward:.3}");
        // And a different non-max window changes positions.
        let config = CensureConfig { suppress_nonmax_size: 3, ..CensureConfig::default() };
        let ours = as_rows(&detect_frame(config, "frame-a"));
        let forward = matched_fraction(&ours, &reference, MATCH_TOL_PX);
        assert!(forward < MIN_MATCHED, "matched {forward:.3}");
    }

    #[test]
    fn bright_and_dark_blobs_are_found_at_their_centres() {
        // A bright and a dark square blob (7×7) on mid gray.
        let (w, h) = (240u32, 200u32);
        let mut gray = vec![128u8; (w * h) as usize];
        for (cy, cx, v) in [(100usize, 90usize, 250u8), (100, 150, 5)] {
            for y in cy - 3..=cy + 3 {
                for x in cx - 3..=cx + 3 {
                    gray[y * w as usize + x] = v;
                }
            }
        }
        let kps = Censure::paper().detect_gray(w, h, &gray).unwrap();
        assert_eq!(kps.len(), 2, "{kps:?}");
        assert_eq!((kps[0].x_px, kps[0].y_px), (90.0, 100.0));
        assert_eq!((kps[1].x_px, kps[1].y_px), (150.0, 100.0));
        for k in &kps {
            assert_eq!(k.angle_deg, -1.0);
            assert!((4.0..=8.0).contains(&k.size_px), "{k:?}");
        }
        assert!(kps[0].response > 50.0);
        // OpenCV's quirk: the dark blob reports its tile's maximum, here the threshold.
        assert_eq!(kps[1].response, 9.0);
    }

    #[test]
    fn thin_line_is_suppressed_by_the_line_tests() {
        // A bright anti-aliased line of slope 1:3 through the centre of a 240×240 image. Its
        // responses ripple along it, so non-maximum suppression keeps many points on it; the
        // line tests remove all but the few at its cut ends by the border. The counts are
        // OpenCV 5.1's on the same image (made with the same formula in numpy): 6 with the
        // default thresholds, 68 with both at their limits (line tests practically off).
        // (At binarized 2^24 OpenCV's int product overflows and it keeps only 64.)
        let (w, h) = (240usize, 240usize);
        let gray: Vec<u8> = (0..w * h)
            .map(|i| {
                let (y, x) = ((i / w) as f64, (i % w) as f64);
                let d = ((x - 120.0) - 3.0 * (y - 120.0)).abs() / 10f64.sqrt();
                (40.0 + 180.0 * (1.0 - d / 2.0).max(0.0) + 0.5).floor() as u8
            })
            .collect();
        let kps = Censure::paper().detect_gray(w as u32, h as u32, &gray).unwrap();
        assert_eq!(kps.len(), 6, "{kps:?}");
        assert!(kps.iter().all(|k| k.x_px <= 72.0 || k.x_px >= 168.0), "{kps:?}");
        let lines_off = CensureConfig {
            line_threshold_projected: THRESHOLD_LIMIT,
            line_threshold_binarized: BINARIZED_THRESHOLD_LIMIT,
            ..CensureConfig::default()
        };
        let kps = Censure::new(lines_off).unwrap().detect_gray(w as u32, h as u32, &gray).unwrap();
        assert_eq!(kps.len(), 68);
    }

    #[test]
    fn small_or_mismatched_images_give_no_keypoints() {
        let c = Censure::paper();
        assert_eq!(c.detect_gray(5, 5, &[0; 25]), Some(vec![]));
        assert_eq!(c.detect_gray(100, 100, &[7; 10_000]), Some(vec![]));
        assert_eq!(c.detect_gray(10, 10, &[0; 99]), None);
        let rgb = [0u8; 30];
        assert!(c.detect(RgbImageView { width: 10, height: 10, data: &rgb }).is_empty());
    }

    #[test]
    fn config_defaults_serde_and_validation() {
        let d = CensureConfig::default();
        assert_eq!((d.max_size, d.response_threshold), (45, 9));
        assert_eq!(
            (d.line_threshold_projected, d.line_threshold_binarized, d.suppress_nonmax_size),
            (10, 8, 5)
        );
        let parsed: CensureConfig = serde_json::from_str(r#"{"response_threshold": 20}"#).unwrap();
        assert_eq!(parsed, CensureConfig { response_threshold: 20, ..d.clone() });
        assert!(serde_json::from_str::<CensureConfig>(r#"{"threshold": 20}"#).is_err());
        assert!(d.validate().is_ok());
        let err = CensureConfig { max_size: 2, ..d.clone() }.validate().unwrap_err();
        assert!(err.contains("censure.max_size") && err.contains("3..=128"), "{err}");
        let err = Censure::new(CensureConfig { suppress_nonmax_size: 1000, ..d.clone() }).unwrap_err();
        assert!(err.contains("censure.suppress_nonmax_size"), "{err}");
        assert!(
            CensureConfig { line_threshold_binarized: BINARIZED_THRESHOLD_LIMIT + 1, ..d.clone() }
                .validate()
                .is_err()
        );
        assert!(CensureConfig { line_threshold_projected: THRESHOLD_LIMIT + 1, ..d }.validate().is_err());
    }
}
